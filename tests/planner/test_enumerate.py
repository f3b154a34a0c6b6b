"""The search agrees with an exhaustive enumeration on small random instances."""

from __future__ import annotations

import numpy as np
import pytest

from planner.plan import Instance, evaluate
from planner.presets import random_document
from planner.scenario import parse_scenario
from planner.search import Status, solve

from .enumerator import enumerate_plans


def small_instance(k: int):
    """Instance k of the seeded family: 1 to 6 goals, capacity 1 to 3, and the
    constraints the model has (must-attempt, must-skip, per-goal minimum
    success, items not yet available, an initial payload, infeasible cases)."""
    rng = np.random.default_rng(1000 + k)
    n = 1 + k % 6
    cap = 1 + (k // 6) % 3
    doc = random_document(n, seed=k, samples=64, capacity=cap, minutes_per_goal=3.0)
    if k % 4 == 1:
        doc["cost"] = {"min_success": 0.0}  # no failed-goal pruning at all
    goals = doc["goals"]
    ids = [g["id"] for g in goals]
    for g in goals:
        if rng.random() < 0.4:
            g["min_success"] = float(np.round(rng.uniform(0.3, 0.95), 2))
        if rng.random() < 0.2:
            g["human_effort"] = float(np.round(rng.uniform(10, 300), 1))
    for it in doc["items"]:
        if rng.random() < 0.3:
            it["available_at"] = float(np.round(rng.uniform(0, 600)))
    must, skip = [], []
    if n >= 2 and rng.random() < 0.4:
        must.append(ids[int(rng.integers(n))])
    if n >= 2 and rng.random() < 0.3:
        cand = [i for i in ids if i not in must]
        skip.append(cand[int(rng.integers(len(cand)))])
    if rng.random() < 0.3:
        cand = [g for g in goals if g["id"] not in skip]
        g = cand[int(rng.integers(len(cand)))]
        doc["robot"]["payload"] = [g["item"]]
    if k % 10 == 7:  # infeasible by construction: a required goal at certain success in no time
        g = goals[0]
        g.update({"t_min": 0, "t_max": 1, "min_success": 1.0})
        skip = [x for x in skip if x != g["id"]]
        must = sorted(set(must) | {g["id"]})
    doc["constraints"] = {"must_attempt": must, "must_skip": skip}
    return parse_scenario(doc)


CASES = list(range(66))


@pytest.mark.parametrize("k", CASES)
def test_search_matches_exhaustive_enumeration(k):
    sc = small_instance(k)
    inst = Instance.build(sc)
    ref = enumerate_plans(sc, inst.world)
    res = solve(inst)
    if not np.isfinite(ref.cost):
        assert res.status == Status.INFEASIBLE
        assert res.best is None
        assert res.infeasibility is not None and res.infeasibility.constraints
        return
    assert res.status == Status.OPTIMAL
    assert res.best is not None
    check = evaluate(inst, res.best.actions)
    assert check.feasible, check.violations
    assert check.cost == pytest.approx(ref.cost, rel=1e-9, abs=1e-9)
    assert res.lower_bound == pytest.approx(ref.cost, rel=1e-9, abs=1e-9)
    assert res.gap == pytest.approx(0.0, abs=1e-9)


def test_family_covers_what_it_claims():
    scs = [small_instance(k) for k in CASES]
    assert {len(s.goals) for s in scs} == {1, 2, 3, 4, 5, 6}
    assert {s.robot.capacity for s in scs} == {1, 2, 3}
    assert any(s.constraints.must_attempt for s in scs)
    assert any(s.constraints.must_skip for s in scs)
    assert any(g.min_success is not None for s in scs for g in s.goals)
    assert any(it.available_at > 0 for s in scs for it in s.items)
    assert any(s.robot.payload for s in scs)
