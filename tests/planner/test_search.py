"""Anytime behaviour, stopping criteria, progress, determinism, infeasibility."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from planner.plan import Instance, evaluate
from planner.presets import random_scenario
from planner.scenario import parse_scenario
from planner.search import (
    AnyOf,
    Callbacks,
    Cancelled,
    MaxNodes,
    MaxRuntime,
    Status,
    solve,
)

from .enumerator import run_plan


@pytest.fixture(scope="module")
def big():
    return Instance.build(random_scenario(15, 3, samples=300, minutes_per_goal=3.0))


def test_incumbent_from_the_first_step(big):
    r = solve(big, node_limit=1)
    assert r.status == Status.FEASIBLE
    assert r.best is not None and evaluate(big, r.best.actions).feasible
    assert r.lower_bound <= r.best.cost + 1e-9
    assert 0.0 <= r.gap <= 1.0


def test_more_nodes_never_give_a_worse_plan(big):
    """The branch and bound's own anytime property.  Without local_search=False
    the local search's interlude starts after a probe measured in seconds,
    so which node limits see its plan depends on the machine's speed: a
    smaller limit on a stalled machine can get the local search's plan and a
    larger one not (the likeliest cause of its one failure, in a CI run
    of a fresh clone on a loaded machine; it passed in every other run)."""
    costs = [solve(big, node_limit=n, local_search=False).best.cost for n in (1, 30, 300, 3000)]
    assert all(b <= a + 1e-9 for a, b in zip(costs, costs[1:]))
    assert costs[-1] < costs[0]
    bounds = [solve(big, node_limit=n, local_search=False).lower_bound for n in (1, 300)]
    assert bounds[0] <= bounds[1] + 1e-9


def test_time_limit_stops_with_bound_and_gap(big):
    """A solve of 15 goals needs about 1,000 nodes (0.2 s here) to prove its
    optimum; stopped after 0.02 s it must come back within the limit (the
    test's own clock, with slack for a loaded machine), as ``feasible``, with a
    plan the test simulator finds feasible at the cost reported, and with a
    lower bound that is no more than the proven optimum of an unlimited solve,
    and the gap (cost - bound) / cost."""
    t0 = time.perf_counter()
    r = solve(big, time_limit=0.02)
    wall = time.perf_counter() - t0
    assert wall < 0.02 + 0.5
    assert r.status == Status.FEASIBLE and r.stopped_by == "limit"
    ran = run_plan(big.scenario, big.world, r.best.actions)
    assert ran.feasible and r.best.cost == pytest.approx(ran.cost, rel=1e-12)
    full = solve(big)
    assert full.status == Status.OPTIMAL
    assert r.lower_bound <= full.best.cost + 1e-9 <= r.best.cost + 2e-9
    assert r.gap == pytest.approx((r.best.cost - r.lower_bound) / r.best.cost, rel=1e-12)
    assert r.gap > 0


def test_cancellation_keeps_a_valid_result(big):
    asked = {"n": 0}

    def requested():
        asked["n"] += 1
        return asked["n"] > 3

    r = solve(big, stop=Cancelled(requested))
    assert r.status == Status.CANCELLED
    assert r.best is not None and evaluate(big, r.best.actions).feasible
    r2 = solve(big, stop=AnyOf(MaxRuntime(60), Cancelled(lambda: True)))
    assert r2.status == Status.CANCELLED


SLACK_S = 0.75  # twice a second, plus scheduling noise


def test_progress_is_reported_at_least_twice_a_second():
    inst = Instance.build(random_scenario(15, 1, samples=1000, minutes_per_goal=3.0))

    def run():
        stamps, cpu = [], []

        class Rec(Callbacks):
            def on_progress(self, p):
                stamps.append((p.elapsed_s, p.nodes, p.incumbent, p.lower_bound))
                cpu.append(time.thread_time())

        cpu0 = time.thread_time()
        solve(inst, callbacks=Rec(), time_limit=1.6)
        cpu_end = time.thread_time()
        gaps = [cpu[0] - cpu0] + list(np.diff(cpu)) + [cpu_end - cpu[-1]] if cpu else [np.inf]
        return stamps, gaps

    # the search reports every 0.25 s of wall time.  The gaps are measured in
    # the CPU time of this thread, which runs the search and its callbacks:
    # it stands still while a loaded 2-core CI machine runs something else
    # (a wall-clock gap then says nothing about the search).  On this shared
    # host a full CI run still showed, twice, one gap of 0.8-0.9 s of the
    # thread's CPU time that neither alone nor beside CPU and memory hogs
    # ever came back (at most 0.25 s); the likeliest cause is time the host
    # took from this virtual machine counted as the thread's (not proven).
    # A silent phase, the defect this guards
    # against, is in the code and shows in every run, so the search gets
    # three tries to report without a gap
    for attempt in range(3):
        stamps, gaps = run()
        if max(gaps) <= SLACK_S:
            break
    assert max(gaps) <= SLACK_S, gaps
    assert len(stamps) >= 3
    assert gaps[0] < 0.5
    nodes = [s[1] for s in stamps]
    assert nodes == sorted(nodes)
    inc = [s[2] for s in stamps if s[2] is not None]
    assert inc == sorted(inc, reverse=True)


def test_same_inputs_same_plan(big):
    a = solve(big, node_limit=500)
    b = solve(Instance.build(big.scenario), node_limit=500)
    assert a.best.actions == b.best.actions
    assert a.nodes == b.nodes
    assert a.best.cost == b.best.cost


def test_node_limit_criterion_and_runtime_validation():
    with pytest.raises(ValueError):
        MaxRuntime(0)
    with pytest.raises(ValueError):
        MaxNodes(0)


def _two_goal_doc(**goal_updates):
    doc = {
        "floor": {"width_m": 60, "height_m": 20, "cell_m": 5},
        "locations": [{"id": "A", "x": 2.5, "y": 2.5}, {"id": "B", "x": 57.5, "y": 2.5},
                      {"id": "C", "x": 2.5, "y": 17.5}],
        "robot": {"start": "A", "capacity": 1},
        "items": [{"id": "i1", "location": "A"}, {"id": "i2", "location": "C"}],
        "goals": [{"id": "g1", "item": "i1", "destination": "B", "t_min": 0, "t_max": 100},
                  {"id": "g2", "item": "i2", "destination": "B", "t_min": 0, "t_max": 100}],
        "simulation": {"samples": 20},
    }
    for gid, upd in goal_updates.items():
        next(g for g in doc["goals"] if g["id"] == gid).update(upd)
    return doc


def test_each_goal_alone_is_fine_but_not_both():
    """Times by hand.  The floor is 12 x 4 cells of 5 m without zones, so
    every leg takes its length / 1.3 m/s in every sample.  A is cell (0, 0), B
    (11, 0), C (0, 3): A-B is 11 straight steps (55 m), A-C 3 steps (15 m), C-B
    3 diagonal and 8 straight steps.  Capacity 1, pick and place 10 s, both
    windows 0..100 s, minimum success 0.1 (the default)."""
    v = 1.3
    ab, ac, cb = 55.0, 15.0, 3 * 5 * math.sqrt(2) + 8 * 5
    g1_alone = 10 + ab / v + 10  # pick at A, drive to B, place: 62.3 s
    g2_alone = ac / v + 10 + cb / v + 10  # to C, pick, to B, place: 78.6 s
    g1_then_g2 = g1_alone + cb / v + 10 + cb / v + 10
    g2_then_g1 = g2_alone + ab / v + 10 + ab / v + 10
    assert max(g1_alone, g2_alone) <= 100 < min(g1_then_g2, g2_then_g1)
    # so the second goal of either order fails in every sample (success 0 <
    # 0.1): with both required nothing is feasible, yet each alone succeeds
    # in every sample
    doc = _two_goal_doc()
    doc["constraints"] = {"must_attempt": ["g1", "g2"]}
    r = solve(parse_scenario(doc))
    assert r.status == Status.INFEASIBLE and r.best is None
    inf = r.infeasibility
    assert set(inf.goals) == {"g1", "g2"}
    assert any("must_attempt g1" in c for c in inf.constraints)
    assert any("g2" in c for c in inf.constraints)
    assert inf.best_success == {"g1": 1.0, "g2": 1.0}
    # with g1 alone required, the optimum does g1 only: g2's human effort
    # 0.01 * (C-B and back)^2, plus 0.1 per metre of the robot's 55 m for g1
    doc["constraints"] = {"must_attempt": ["g1"]}
    r = solve(parse_scenario(doc))
    assert r.status == Status.OPTIMAL
    assert r.best.actions == [("pick", "g1"), ("place", "g1")]
    assert r.best.cost == pytest.approx(0.01 * (2 * cb) ** 2 + 0.1 * ab, rel=1e-12)
    assert r.best.success == {"g1": 1.0, "g2": 0.0}


def test_a_required_goal_that_cannot_reach_its_minimum():
    doc = _two_goal_doc(g1={"t_max": 30, "min_success": 0.5})
    doc["constraints"] = {"must_attempt": ["g1"]}
    r = solve(parse_scenario(doc))
    assert r.status == Status.INFEASIBLE
    assert r.infeasibility.best_success == {"g1": 0.0}
    assert "g1" in r.infeasibility.message and "0.50" in r.infeasibility.message
    assert r.infeasibility.constraints == ["must_attempt g1", "min_success g1 >= 0.50"]


def test_memory_guard_stops_with_a_valid_result(big):
    from planner.search.bnb import BranchAndBound, greedy_plan

    r = BranchAndBound(big, max_open_bytes=1).solve(incumbent_actions=greedy_plan(big))
    assert r.status == Status.FEASIBLE and r.stopped_by == "memory"
    assert r.best is not None and r.lower_bound <= r.best.cost + 1e-9


def test_interlude_offers_plans_mid_search_without_restarting():
    # the branch and bound's interlude (where solve() runs the local search):
    # called once, after the given time; the plans it returns become the
    # incumbent at once, and the search goes on to the same proven optimum
    from planner.search.bnb import BranchAndBound

    inst = Instance.build(random_scenario(9, 4, samples=150))
    plain = BranchAndBound(inst).solve()
    assert plain.status == Status.OPTIMAL
    coded = [(0 if k == "pick" else 1, inst.goal_ids.index(g)) for k, g in plain.best.actions]
    calls, seen = [], []

    class Rec(Callbacks):
        def on_incumbent(self, cost, progress):
            seen.append((progress.nodes, cost))

    def fn(progress):
        calls.append(progress.nodes)
        return [coded, [(1, 0)]]  # the optimum, and a plan that is not valid (ignored)

    r = BranchAndBound(inst).solve(callbacks=Rec(), interlude=(0.0, fn))
    assert len(calls) == 1
    assert r.status == Status.OPTIMAL
    assert r.best.cost == pytest.approx(plain.best.cost, rel=1e-12)
    # the optimum was the incumbent from the interlude on: no later improvement
    assert seen[-1][1] == pytest.approx(plain.best.cost, rel=1e-12)
    assert seen[-1][0] == calls[0]
    # with the optimum known from the start, fewer nodes (here; not a theorem:
    # dominance lists differ)
    assert r.nodes <= plain.nodes


def test_a_search_beside_is_asked_every_few_expansions_and_its_plans_become_incumbents():
    # BranchAndBound.solve(beside=fn), where solve() polls the local search
    # of its second process: fn(elapsed, False) every STOP_EVERY expansions,
    # fn(elapsed, True) once at the end; a plan it returns is the incumbent from that call on, and
    # the search (which never waits for it) proves the same optimum
    from planner.search.bnb import STOP_EVERY, BranchAndBound

    inst = Instance.build(random_scenario(9, 4, samples=150))
    plain = BranchAndBound(inst).solve()
    assert plain.status == Status.OPTIMAL and plain.nodes > 4 * STOP_EVERY
    coded = [(0 if k == "pick" else 1, inst.goal_ids.index(g)) for k, g in plain.best.actions]
    calls, seen = [], []

    class Rec(Callbacks):
        def on_incumbent(self, cost, progress):
            seen.append((progress.nodes, cost))

    ends = []

    def fn(elapsed, last):
        ends.append(last)
        calls.append(elapsed)
        return [coded, [(1, 0)]] if len(calls) == 3 else []  # and a plan that is not valid

    r = BranchAndBound(inst).solve(callbacks=Rec(), beside=fn)
    assert r.status == Status.OPTIMAL
    assert r.best.cost == pytest.approx(plain.best.cost, rel=1e-12)
    # asked before the first expansion and every STOP_EVERY after it (once
    # more if the heap's last entries are popped at a multiple), and at the end
    assert (r.nodes - 1) // STOP_EVERY + 2 <= len(calls) <= r.nodes // STOP_EVERY + 2
    assert all(a <= b for a, b in zip(calls, calls[1:])), "elapsed never goes back"
    assert ends == [False] * (len(calls) - 1) + [True], "told to stop at the last call only"
    # the optimum was the incumbent from the third call on: found at the
    # expansions of that call, never improved on
    assert seen[-1][1] == pytest.approx(plain.best.cost, rel=1e-12)
    assert seen[-1][0] == 2 * STOP_EVERY
    assert all(c > plain.best.cost for _, c in seen[:-1])


@pytest.mark.parametrize("how", ["plain", "local search", "shedding"])
def test_reported_lower_bound_never_goes_down_nor_past_the_optimum(how, monkeypatch):
    import planner.search as search

    inst = Instance.build(random_scenario(10, 1, samples=300, window_minutes=(10.0, 25.0)))
    opt = solve(inst, local_search=False).best.cost
    kw = {"local_search": False}
    if how == "local search":
        monkeypatch.setattr(search, "LOCAL_PROBE_S", 1e-6)
        kw = {"local_search": True}
    elif how == "shedding":
        kw["max_open_bytes"] = 2**20
    seen = []

    class Rec(Callbacks):  # progress reports and those of each new incumbent
        def on_progress(self, progress):
            seen.append(progress)

        def on_incumbent(self, cost, progress):
            seen.append(progress)

    r = solve(inst, callbacks=Rec(), **kw)
    lbs = [p.lower_bound for p in seen]
    assert len(lbs) > 2
    assert all(a <= b + 1e-9 * max(1.0, abs(b)) for a, b in zip(lbs, lbs[1:])), lbs
    assert max(lbs) <= opt + 1e-9 * opt
    assert all(x.elapsed_s <= y.elapsed_s for x, y in zip(seen, seen[1:]))
    assert r.lower_bound <= opt + 1e-9 * opt <= r.best.cost + 2e-9 * opt
