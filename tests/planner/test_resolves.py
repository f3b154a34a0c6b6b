"""The re-solves of a review: seeded with the plans known to be feasible
(so a limit or a cancel never makes a relaxed deadline look costlier),
cancellable, reporting progress in every phase; and the single inputs that
would make an infeasible problem feasible."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from planner.plan import Instance, evaluate, wilson_interval
from planner.presets import load_preset, random_scenario
from planner.refine import HumanInput, apply_inputs
from planner.review import review
from planner.search import Cancelled, FunctionCallbacks, Status, bnb, solve
from planner.sensitivity import _POOL, relax_tasks, require_tasks, run_tasks, sensitivity


# a cancel requested before anything starts: every solve is cut short at once
_never_again = Cancelled(lambda: True)


@pytest.fixture(scope="module")
def wide():
    """Ten goals with wide windows: the exact re-solves take a while, so a
    tiny limit cuts them short."""
    inst = Instance.build(random_scenario(10, 1, window_minutes=(10, 25), samples=200))
    return inst, solve(inst, collect_band=True)


def test_a_relaxed_deadline_never_costs_more_even_when_the_resolve_is_cut_short(wide):
    inst, base = wide
    assert base.status == Status.OPTIMAL
    rep = sensitivity(inst, base, workers=1, stop=_never_again)
    assert rep.rows
    for row in rep.rows:
        assert row.status == "cancelled" and not row.proven
        # the base plan, still feasible with a later deadline, bounds the re-solve:
        # its cost under the relaxed deadline (an independent evaluation)
        relaxed = inst.with_scenario(inst.scenario.model_copy(update={"goals": tuple(
            g.model_copy(update={"t_max": row.relaxed_t_max}) if g.id == row.goal else g
            for g in inst.scenario.goals)}))
        again = evaluate(relaxed, base.best.actions)
        assert row.cost <= again.cost + 1e-9
        assert row.reduction_pct >= 0.0


def test_sensitivity_under_a_time_limit_is_never_negative_and_says_what_is_proven(wide):
    inst, base = wide
    rep = sensitivity(inst, base, workers=2, time_limit=0.01)
    for row in rep.rows:
        assert row.reduction_pct is not None and row.reduction_pct >= 0.0
        assert row.proven == (row.status == "optimal")
        assert row.to_dict()["proven"] == row.proven


def test_relaxed_and_required_resolves_carry_the_known_plans(wide):
    inst, base = wide
    seeds = relax_tasks(inst, base)[0][3]
    assert tuple(base.best.actions) == seeds[0]
    assert len(seeds) == len({tuple(p.actions) for p in base.band})
    for kind, gid, _, plans in require_tasks(inst, base):
        assert kind == "require"
        band_doing_it = {tuple(p.actions) for p in base.band if gid in p.attempted}
        assert set(plans) == band_doing_it


def test_a_counterfactual_cut_short_is_no_worse_than_a_known_plan_doing_the_goal():
    inst = Instance.build(load_preset("case-mixed"))
    base = solve(inst, collect_band=True)
    tasks = require_tasks(inst, base)
    with_known = [t for t in tasks if t[3]]
    assert with_known, "the band should hold a plan that does a skipped goal"
    results = run_tasks(inst, with_known, workers=1, stop=_never_again)
    for (kind, gid, _, plans), r in zip(with_known, results):
        cheapest = min(evaluate(inst, list(p)).cost for p in plans)
        assert r.best is not None and gid in r.best.attempted
        assert r.best.cost <= cheapest + 1e-9


def test_a_cancelled_review_returns_what_it_has():
    inst = Instance.build(load_preset("case-mixed"))
    rv = review(inst, workers=2, stop=_never_again)
    assert rv.result.status == Status.CANCELLED
    assert rv.best is not None  # the greedy plan at least
    assert rv.sensitivity is not None
    assert all(r.status == "cancelled" and r.reduction_pct >= 0 for r in rv.sensitivity.rows)
    assert rv.to_dict()["task_plans"] and len(rv.to_dict()["task_plans"]) == len(rv.diverse)


def _infeasible_twelve():
    s = random_scenario(12, 0)
    ids = [g.id for g in s.goals]
    goals = tuple(g.model_copy(update={"min_success": 0.6}) for g in s.goals)
    cons = s.constraints.model_copy(update={"must_attempt": tuple(ids[:8])})
    return s.model_copy(update={"goals": goals, "constraints": cons})


def test_progress_reaches_the_callback_twice_a_second_in_every_phase():
    stamps = []
    t0 = time.monotonic()
    r = solve(_infeasible_twelve(),
              callbacks=FunctionCallbacks(lambda p: stamps.append((time.monotonic(), p.phase))))
    t1 = time.monotonic()
    assert r.status == Status.INFEASIBLE
    phases = [ph for _, ph in stamps]
    assert "search" in phases and "explain" in phases
    times = [t0] + [t for t, _ in stamps] + [t1]
    # reports come every 0.25 s; 0.75 s leaves room for a loaded CI machine's
    # scheduling, and still catches a phase that goes silent for seconds
    assert max(b - a for a, b in zip(times, times[1:])) < 0.75


@pytest.mark.parametrize("workers", [1, 2])
def test_progress_during_a_review_names_the_resolve_phases(workers):
    seen = []
    review(Instance.build(load_preset("case-mixed")), workers=workers,
           callbacks=FunctionCallbacks(lambda p: seen.append(p)))
    phases = {p.phase for p in seen}
    assert {"search", "sensitivity", "counterfactuals"} <= phases
    last = [p for p in seen if p.phase not in ("search", "band")][-1]
    assert last.tasks_done == last.tasks_total > 0
    # between re-solves the numbers are the scenario's own solve's, not blanks
    base = solve(Instance.build(load_preset("case-mixed")))
    assert last.incumbent == pytest.approx(base.best.cost)
    assert last.lower_bound == pytest.approx(base.lower_bound) and last.nodes > 0
    assert all(b.elapsed_s >= a.elapsed_s - 1e-9 for a, b in zip(seen, seen[1:]))


@pytest.mark.parametrize("workers", [1, 2])
def test_the_resolves_report_the_revisions_plan_and_bound_not_their_own(workers, monkeypatch):
    """During the re-solves the job stands at the scenario's own plan: a
    relaxed deadline's cheaper plan or a required goal's dearer one, shown
    as "best plan so far" with its gap, would read as the revision's (the
    page showed 273.5 and a gap of 56 % after 322.6 was proven)."""
    monkeypatch.setattr(bnb, "REPORT_EVERY_S", 0.0)  # a report at every expansion
    inst = Instance.build(load_preset("case-mixed"))
    base = solve(inst)
    seen = []
    review(inst, workers=workers, callbacks=FunctionCallbacks(seen.append))
    resolves = [p for p in seen if p.phase in ("sensitivity", "counterfactuals")]
    assert {p.phase for p in resolves} == {"sensitivity", "counterfactuals"}
    assert len({p.nodes for p in resolves}) > 2  # the re-solves' own node counts
    for p in resolves:
        assert p.incumbent == pytest.approx(base.best.cost)
        assert p.lower_bound == pytest.approx(base.lower_bound) and p.gap == pytest.approx(0.0)


def test_each_single_input_suggested_makes_the_problem_feasible():
    s = load_preset("case-mixed")
    s = apply_inputs(s, [HumanInput(kind="x2", goal="g1"),
                         HumanInput(kind="x4", goal="g1", min_success=0.99),
                         HumanInput(kind="x2", goal="g2"),
                         HumanInput(kind="x4", goal="g2", min_success=0.95)])
    inst = Instance.build(s)
    r = solve(inst)
    assert r.status == Status.INFEASIBLE
    sugg = r.infeasibility.suggestions
    assert {x["inputs"][0]["kind"] for x in sugg} >= {"x3", "x4"}
    assert r.infeasibility.minimal  # every test ran to its answer
    for x in sugg:
        inp = HumanInput(**x["inputs"][0])
        fixed = inst.with_scenario(apply_inputs(s, [inp]))
        assert solve(fixed, explain=False).best is not None, x["text"]
        if inp.kind == "x4":  # the highest minimum that works, to two decimals
            higher = inp.model_copy(update={"min_success": inp.min_success + 0.01})
            assert solve(inst.with_scenario(apply_inputs(s, [higher])),
                         explain=False).best is None


def test_pool_workers_survive_ctrl_c():
    """Ctrl-C reaches every process of the group: the pool's workers ignore it
    (no traceback from them); the parent decides."""
    inst = Instance.build(load_preset("case-mixed"))
    tasks = relax_tasks(inst)
    run_tasks(inst, tasks[:2], workers=2)  # the pool is up
    pids = list(_POOL.executor._processes)
    assert pids
    for pid in pids:
        os.kill(pid, signal.SIGINT)
    time.sleep(0.2)
    for pid in pids:
        os.kill(pid, 0)  # still alive
    again = run_tasks(inst, tasks, workers=2)
    assert list(_POOL.executor._processes) == pids
    assert [r.best.cost for r in again] == [r.best.cost for r in run_tasks(inst, tasks, workers=1)]


@pytest.mark.parametrize("k,n", [(0, 10), (10, 10), (5, 10), (780, 1000), (1, 1)])
def test_wilson_interval_against_its_formula_and_coverage(k, n):
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    # the interval's ends are the shares p where the z-test of k/n is at 1.96
    z = 1.959963984540054
    for p in (lo, hi):
        if 0 < p < 1:
            assert abs(abs(k / n - p) / np.sqrt(p * (1 - p) / n) - z) < 1e-6


def test_wilson_interval_covers_the_true_share_95_percent_of_the_time():
    rng = np.random.default_rng(7)
    p, n, runs = 0.78, 200, 4000
    ks = rng.binomial(n, p, size=runs)
    covered = sum(lo <= p <= hi for lo, hi in (wilson_interval(int(k), n) for k in ks))
    share = covered / runs
    assert 0.93 <= share <= 0.97


def test_a_reduction_against_a_base_cut_short_is_not_proven():
    inst = Instance.build(load_preset("case-mixed"))
    base = solve(inst, node_limit=1, collect_band=True)
    assert base.status == Status.FEASIBLE
    rep = sensitivity(inst, base, workers=1)
    assert all(r.status == "optimal" for r in rep.rows)  # each re-solve ran to its end
    assert not any(r.proven or r.to_dict()["proven"] for r in rep.rows)
    assert all(r.reduction_pct >= 0 for r in rep.rows)


def test_suggestions_cut_short_by_a_limit_say_so():
    r = solve(_infeasible_twelve(), time_limit=0.05)
    assert r.status == Status.INFEASIBLE
    assert not r.infeasibility.minimal
    assert "cut" in r.infeasibility.message


def test_a_plan_difference_shows_offsetting_parts_and_ignores_rounding():
    from planner.plan import Evaluation, compare

    def ev(cost, human, robot):
        return Evaluation([], [], ["g1"], cost, human, robot, {"g1": 0.0}, True, [])

    offset = compare(ev(100.0, 60.0, 40.0), ev(100.0, 65.0, 35.0))
    assert offset.lines() == ["cost unchanged (human +5.0, robot -5.0)"]
    big = 1e9
    assert compare(ev(big, big, 0.0), ev(big * (1 + 1e-12), big * (1 + 1e-12), 0.0)).same
    assert not compare(ev(100.0, 100.0, 0.0), ev(100.5, 100.5, 0.0)).same


def test_a_dispatch_from_the_reviews_task_plans_equals_one_computed_afresh():
    from planner.dispatch import dispatch_document

    inst = Instance.build(load_preset("case-mixed"))
    rv = review(inst, workers=1)
    for k, (plan, steps) in enumerate(zip(rv.diverse, rv.task_plans), 1):
        kw = dict(created_at="2026-12-15T00:00:00Z", version="0", revision=0, choice=k)
        assert dispatch_document(inst, plan, steps=steps, **kw) == dispatch_document(inst, plan, **kw)
