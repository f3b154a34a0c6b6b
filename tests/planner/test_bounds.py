"""Every lower bound of the branch and bound is admissible: at every node of
the exhaustive enumeration tree it never exceeds the true optimum of the
node's sub-problem (the cheapest feasible complete plan below it), and it
says "nothing feasible below" only where the enumeration finds nothing.

Each bound is tested on its own and together: the per-goal bound (success
as if served next, own leg distances) alone, with the shared-location
distance shares (``BranchAndBound.use_shares``), with the full-load rows
(``BranchAndBound.use_full``: a robot with no room places a carried goal
before any pick), the time-free dynamic-programming table
(``planner.search.dpbound``) alone, and all of them as the search combines
them."""

from __future__ import annotations

import numpy as np
import pytest

from planner.plan import Instance
from planner.presets import random_document
from planner.scenario import parse_scenario
from planner.search import Status, solve
from planner.search import bnb as bnb_module
from planner.search.bnb import BranchAndBound
from planner.search.dpbound import DPBound

from .enumerator import subtree_optima
from .test_enumerate import CASES, small_instance


def shared_instance(k: int):
    """Goals whose items and destinations share few locations (the case the
    shared-location bound is for), capacity 1 to 3."""
    doc = random_document(3 + k % 3, seed=500 + k, samples=48, capacity=1 + k % 3,
                          minutes_per_goal=3.0, window_minutes=(6.0, 20.0))
    items = doc["items"]
    dests = sorted({g["destination"] for g in doc["goals"]})
    for j, it in enumerate(items):
        it["location"] = items[0]["location"] if j % 2 == 0 else items[-1]["location"]
    for j, g in enumerate(doc["goals"]):
        g["destination"] = dests[j % min(2, len(dests))]
    return parse_scenario(doc)


def same_location_instance(k: int):
    """Two items at one location, and a goal picked and placed at the same
    location of its own (its one entry there serves both actions), with a
    human effort so that attempting it counts."""
    doc = random_document(3, seed=500 + k, samples=16, capacity=1 + k % 2,
                          minutes_per_goal=3.0, window_minutes=(6.0, 20.0))
    items = doc["items"]
    items[1]["location"] = items[0]["location"]
    g = doc["goals"][2]
    g["destination"] = next(it["location"] for it in items if it["id"] == g["item"])
    g["human_effort"] = 5000.0
    return parse_scenario(doc)


INSTANCES = [("small", k) for k in CASES if 3 <= 1 + k % 6] + [("shared", k) for k in range(12)] \
    + [("same", k) for k in range(6)]


def build(which: str, k: int):
    sc = {"small": small_instance, "shared": shared_instance,
          "same": same_location_instance}[which](k)
    return sc, Instance.build(sc)


def check(bnb: BranchAndBound, nodes) -> None:
    """Asserts admissibility at every node with a feasible plan below it."""
    for nd in nodes:
        b = bnb.bound(nd.loc, nd.t, nd.picked, nd.placed, nd.accrued)
        if not np.isfinite(nd.best):
            continue
        assert b is not None, f"bound says infeasible below a node with a plan of cost {nd.best}"
        assert b <= nd.best + 1e-9 * max(1.0, abs(nd.best)), (b, nd.best)


@pytest.mark.parametrize("which,k", INSTANCES)
def test_bounds_never_exceed_the_subtree_optimum(which, k):
    sc, inst = build(which, k)
    nodes = subtree_optima(sc, inst.world)
    for shares in (False, True):
        for dp in (False, True):
            for full in (False, True):
                bnb = BranchAndBound(inst)
                bnb.use_shares = shares and bnb.use_shares
                bnb.use_full = full
                if dp:
                    bnb.dp = DPBound(inst, bnb.Q)
                check(bnb, nodes)
    table = DPBound(inst, BranchAndBound(inst).Q)
    for nd in nodes:  # the table alone
        v = table.value(nd.loc, nd.picked, nd.placed, nd.accrued)
        assert v <= nd.best + 1e-9 * max(1.0, abs(nd.best)), (v, nd.best)


def test_a_cut_bound_prunes_exactly_what_the_full_bound_prunes():
    # bound(..., cut=c) stops summing once past c: what it returns is never
    # above the full bound, and it is above c exactly when the full bound is
    # (or when the full bound says nothing feasible is below)
    early = checked = 0
    for which, k in INSTANCES[::4]:
        sc, inst = build(which, k)
        bnb = BranchAndBound(inst)
        for nd in subtree_optima(sc, inst.world):
            full = bnb.bound(nd.loc, nd.t, nd.picked, nd.placed, nd.accrued)
            f = 0.0 if full is None else full
            for c in (0.0, 0.5 * f, f - 1e-6, f, nd.best if np.isfinite(nd.best) else 1.0):
                cut = bnb.bound(nd.loc, nd.t, nd.picked, nd.placed, nd.accrued, cut=c)
                checked += 1
                if full is None:
                    assert cut is None or cut > c
                    continue
                assert cut is not None and cut <= full + 1e-9 * max(1.0, full)
                assert (cut > c) == (full > c), (which, k, cut, full, c)
                early += cut < full - 1e-9
    assert early > checked // 20, (early, checked)  # cut short often (else this tests nothing)


def test_the_shared_location_bound_is_exercised_and_raises_bounds():
    # so that the test above could fail: on the shared-location instances the
    # shares are on, raise the bound at many nodes, and reach the optimum at some
    raised = total = 0
    best_tight = 0.0
    for k in range(12):
        sc, inst = build("shared", k)
        nodes = [nd for nd in subtree_optima(sc, inst.world) if np.isfinite(nd.best)]
        on = BranchAndBound(inst)
        assert on.use_shares, f"shared-{k}: no location with two actions"
        off = BranchAndBound(inst)
        off.use_shares = False
        for nd in nodes:
            a = off.bound(nd.loc, nd.t, nd.picked, nd.placed, nd.accrued)
            b = on.bound(nd.loc, nd.t, nd.picked, nd.placed, nd.accrued)
            assert b >= a - 1e-9 * max(1.0, a)  # the larger of two bounds per action
            raised += b > a + 1e-9
            total += 1
            if nd.best > 1e-9:
                best_tight = max(best_tight, b / nd.best)
    assert raised >= total // 10, (raised, total)
    assert best_tight > 0.999


def test_the_full_load_bound_is_exercised_and_raises_bounds():
    # a robot with no room left must place a carried goal before any pick:
    # the goals still to be picked succeed less often than if served next.
    # It raises the bound at many full-load nodes and reaches the optimum at
    # some, so a wrong row would fail the test above
    raised = total = 0
    best_tight = 0.0
    for which, k in INSTANCES:
        sc, inst = build(which, k)
        on = BranchAndBound(inst)
        off = BranchAndBound(inst)
        off.use_full = False
        for nd in subtree_optima(sc, inst.world):
            if not np.isfinite(nd.best) or (nd.picked & ~nd.placed).bit_count() < inst.capacity \
                    or nd.picked | nd.placed == (1 << inst.n_goals) - 1:
                continue
            a = off.bound(nd.loc, nd.t, nd.picked, nd.placed, nd.accrued)
            b = on.bound(nd.loc, nd.t, nd.picked, nd.placed, nd.accrued)
            assert b is None or a is not None and b >= a - 1e-9 * max(1.0, a)
            raised += b is None or b > a + 1e-9
            total += 1
            if b is not None and nd.best > 1e-9:
                best_tight = max(best_tight, b / nd.best)
    print(f"full-load bound above the per-goal bound at {raised} of {total} full-load nodes")
    assert raised >= total // 20, (raised, total)
    assert best_tight > 0.999


def test_the_dp_bound_is_exercised_and_raises_bounds():
    # the table is above the plain bound at many nodes of these instances and
    # equal to the optimum at some (so a wrong table would fail the test above)
    raised = total = 0
    best_tight = 0.0
    for which, k in INSTANCES[::3]:
        sc, inst = build(which, k)
        nodes = [nd for nd in subtree_optima(sc, inst.world) if np.isfinite(nd.best)]
        plain = BranchAndBound(inst)
        table = DPBound(inst, plain.Q)
        for nd in nodes:
            a = plain.bound(nd.loc, nd.t, nd.picked, nd.placed, nd.accrued)
            v = table.value(nd.loc, nd.picked, nd.placed, nd.accrued)
            raised += v > a + 1e-9
            total += 1
            if nd.best > 1e-9 and nd.picked:
                best_tight = max(best_tight, v / nd.best)
    assert raised >= total // 20, (raised, total)
    assert best_tight > 0.999


@pytest.mark.parametrize("k", CASES[::2])
def test_search_with_the_dp_bound_from_the_start_is_exact(monkeypatch, k):
    # the table built at once and always kept: the same optimum as the
    # enumeration-checked search without it
    sc = small_instance(k)
    inst = Instance.build(sc)
    ref = solve(inst, local_search=False)
    monkeypatch.setattr(bnb_module, "DP_AFTER_NODES", 0)
    monkeypatch.setattr(bnb_module, "DP_SHARE", 0.0)
    monkeypatch.setattr(bnb_module.dpbound, "NS_PER_CELL_GOAL", 0.0)
    got = solve(inst, local_search=False)
    assert got.status == ref.status
    if ref.status == Status.OPTIMAL:
        assert got.best.cost == pytest.approx(ref.best.cost, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("k", CASES[::3])
def test_search_with_the_full_load_table_at_its_limit_is_exact(monkeypatch, k):
    # once the full-load rows reach their byte limit the plain rows apply to
    # new (location, carried set) keys: the same optimum as without them
    sc = small_instance(k)
    inst = Instance.build(sc)
    off = BranchAndBound(inst)
    off.use_full = False
    ref = off.solve()
    monkeypatch.setattr(bnb_module, "FULL_TABLE_BYTES", 1)  # one table entry, then none
    capped = BranchAndBound(inst)
    got = capped.solve()
    assert len(capped.full_table) <= 1
    assert got.status == ref.status
    if ref.status == Status.OPTIMAL:
        assert got.best.cost == pytest.approx(ref.best.cost, rel=1e-9, abs=1e-9)
