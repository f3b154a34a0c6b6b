"""The near-optimal band holds exactly the plans an exhaustive enumeration
finds within the band, with the cheapest action plan each (section 7)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.plan import Instance, evaluate
from planner.search import Status, solve

from .enumerator import enumerate_plans
from .test_enumerate import small_instance


def with_band(sc, band, limit=1000):
    return sc.model_copy(update={"diversity": sc.diversity.model_copy(
        update={"band": band, "band_limit": limit})})


@pytest.mark.parametrize("k", [k for k in range(40) if k % 10 != 7])
def test_band_equals_enumerated_band(k):
    sc = with_band(small_instance(k), band=[0.1, 0.25, 0.6][k % 3])
    inst = Instance.build(sc)
    ref = enumerate_plans(sc, inst.world)
    res = solve(inst, collect_band=True, explain=False)
    if not np.isfinite(ref.cost):
        assert res.status == Status.INFEASIBLE and res.band == []
        return
    assert res.status == Status.OPTIMAL
    limit = (1 + sc.diversity.band) * ref.cost + 1e-9
    expect = {key: c for key, c in ref.plans.items() if c <= limit}
    got = {tuple(p.attempted): p.cost for p in res.band}
    assert set(got) == set(expect)
    for key, c in got.items():
        assert c == pytest.approx(expect[key], rel=1e-9, abs=1e-9)
    assert res.band[0].cost == pytest.approx(ref.cost, rel=1e-9, abs=1e-9)
    assert [p.cost for p in res.band] == sorted(p.cost for p in res.band)
    for p in res.band:
        assert evaluate(inst, p.actions).feasible


def test_band_limit_keeps_the_cheapest():
    sc = with_band(small_instance(29), band=5.0, limit=7)
    inst = Instance.build(sc)
    ref = enumerate_plans(sc, inst.world)
    res = solve(inst, collect_band=True)
    cheapest = sorted(ref.plans.values())[:7]
    assert len(res.band) == 7
    assert [p.cost for p in res.band] == pytest.approx(cheapest, rel=1e-9)


def test_collecting_the_band_keeps_the_optimum_exact():
    for k in (5, 11, 16, 29, 35):
        sc = small_instance(k)
        inst = Instance.build(sc)
        a = solve(inst)
        b = solve(inst, collect_band=True)
        assert b.best.cost == pytest.approx(a.best.cost, rel=1e-12)
        assert np.isfinite(b.lower_bound)
