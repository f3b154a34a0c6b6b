"""Deadline sensitivity and skipped-goal counterfactuals (section 8)."""

from __future__ import annotations

import pytest

from planner.plan import Instance, evaluate
from planner.presets import load_preset, random_scenario
from planner.scenario import parse_scenario
from planner.search import Status, solve
from planner.sensitivity import counterfactuals, sensitivity


@pytest.fixture(scope="module")
def mixed():
    inst = Instance.build(load_preset("case-mixed").model_copy(
        update={"simulation": load_preset("case-mixed").simulation.model_copy(update={"samples": 400})}))
    return inst, solve(inst)


def test_every_reduction_is_non_negative_and_equals_a_separate_solve(mixed):
    inst, base = mixed
    rep = sensitivity(inst, base, workers=2)
    s = inst.scenario
    assert [r.goal for r in rep.rows] == [g.id for g in s.goals]
    for row in rep.rows:
        g = s.goal(row.goal)
        assert row.relaxed_t_max == g.t_max + s.sensitivity.relax_s
        assert row.reduction_pct >= 0.0
        # an independent solve: a new document, a new world built from the same seed
        doc = s.model_dump(mode="json")
        next(x for x in doc["goals"] if x["id"] == row.goal)["t_max"] = row.relaxed_t_max
        alone = solve(parse_scenario(doc))
        assert row.cost == pytest.approx(alone.best.cost, rel=1e-12)
        assert row.reduction_pct == pytest.approx((base.best.cost - alone.best.cost) / base.best.cost * 100)
        still = evaluate(inst.with_scenario(parse_scenario(doc)), base.best.actions)
        tied = still.feasible and still.cost <= alone.best.cost + 1e-9
        assert row.plan_changed == (alone.best.actions != base.best.actions and not tied)


def test_parallel_and_serial_agree(mixed):
    inst, base = mixed
    a = sensitivity(inst, base, workers=1).to_dict()
    b = sensitivity(inst, base, workers=2).to_dict()
    assert a == b


def test_must_skip_goals_are_not_relaxed():
    s = random_scenario(5, 2, samples=200)
    s = parse_scenario({**s.model_dump(mode="json"), "constraints": {"must_skip": ["g2"]}})
    rep = sensitivity(Instance.build(s), workers=1)
    assert "g2" not in [r.goal for r in rep.rows] and len(rep.rows) == 4


def test_relaxing_never_costs_more_on_random_instances():
    for seed in range(4):
        inst = Instance.build(random_scenario(6, seed, samples=300))
        base = solve(inst)
        for row in sensitivity(inst, base, workers=1).rows:
            assert row.cost <= base.best.cost + 1e-9


def test_counterfactual_for_each_skipped_goal(mixed):
    inst, base = mixed
    assert base.best.skipped
    cfs = counterfactuals(inst, base, workers=1)
    assert [c.goal for c in cfs] == base.best.skipped
    for c in cfs:
        assert c.status == Status.OPTIMAL.value
        assert c.goal in c.plan.attempted
        assert evaluate(inst, c.plan.actions).feasible
        # the optimum is optimal: forcing a goal never costs less
        assert c.cost_change >= -1e-9
        s = inst.scenario
        forced = parse_scenario({**s.model_dump(mode="json"),
                                 "constraints": {"must_attempt": [c.goal], "must_skip": []}})
        assert c.cost == pytest.approx(solve(forced).best.cost, rel=1e-12)
        for d in c.drops:
            assert d["after"] < d["before"]
            assert d["after"] == c.plan.success[d["goal"]]
        assert c.goal in c.reason


def test_counterfactual_explains_a_goal_the_robot_cannot_do():
    s = load_preset("case-mixed")
    doc = s.model_dump(mode="json")
    doc["simulation"]["samples"] = 200
    doc["goals"][0].update({"t_min": 0, "t_max": 30, "min_success": 0.5})  # g1: half a minute
    inst = Instance.build(parse_scenario(doc))
    base = solve(inst)
    assert "g1" in base.best.skipped
    cf = next(c for c in counterfactuals(inst, base, workers=1) if c.goal == "g1")
    assert cf.status == "infeasible" and cf.plan is None
    assert "cannot do g1" in cf.reason
    assert cf.infeasibility["best_success"]["g1"] == 0.0


def test_a_dead_worker_costs_no_result(mixed):
    import os
    import signal

    from planner.sensitivity import _POOL, relax_tasks, run_tasks

    inst, base = mixed
    tasks = relax_tasks(inst)
    serial = [r.best.cost for r in run_tasks(inst, tasks, workers=1)]
    run_tasks(inst, tasks[:2], workers=2)  # the pool is up
    for pid in list(_POOL.executor._processes):
        os.kill(pid, signal.SIGKILL)
    again = run_tasks(inst, tasks, workers=2)
    assert [r.best.cost for r in again] == serial
    # and the next call gets a working pool again
    assert [r.best.cost for r in run_tasks(inst, tasks, workers=2)] == serial
