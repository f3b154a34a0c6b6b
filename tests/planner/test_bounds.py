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
them; each on the chains of legs with the stops' times (``leg_bounds``, the
search's) and without them (``stops=False``: ``T_lb``)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.plan import Instance, evaluate
from planner.presets import random_document, random_scenario
from planner.samples import build_world
from planner.scenario import parse_scenario
from planner.search import Status, solve
from planner.search import bnb as bnb_module
from planner.search.bnb import STOP_EPS, BranchAndBound, _to_actions, leg_bounds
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


def raised_bounds(instances, make_off, where=lambda inst, nd: True):
    """Over the enumerated nodes with a plan below them (and ``where``): the
    search's bound against ``make_off(inst)``'s, never below it; how many
    nodes it raises, of how many, and its best ratio to the subtree optimum."""
    raised = total = 0
    best_tight = 0.0
    for which, k in instances:
        sc, inst = build(which, k)
        on, off = BranchAndBound(inst), make_off(inst)
        for nd in subtree_optima(sc, inst.world):
            if not np.isfinite(nd.best) or not where(inst, nd):
                continue
            a = off.bound(nd.loc, nd.t, nd.picked, nd.placed, nd.accrued)
            b = on.bound(nd.loc, nd.t, nd.picked, nd.placed, nd.accrued)
            assert b is None or a is not None and b >= a - 1e-9 * max(1.0, a)
            raised += b is None or b > a + 1e-9
            total += 1
            if b is not None and nd.best > 1e-9:
                best_tight = max(best_tight, b / nd.best)
    return raised, total, best_tight


@pytest.mark.parametrize("which,k", INSTANCES)
def test_bounds_never_exceed_the_subtree_optimum(which, k):
    sc, inst = build(which, k)
    nodes = subtree_optima(sc, inst.world)
    for shares in (False, True):
        for dp in (False, True):
            for full in (False, True):
                for stops in (False, True):
                    bnb = BranchAndBound(inst, stops=stops)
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
    def without_full(inst):
        off = BranchAndBound(inst)
        off.use_full = False
        return off

    raised, total, best_tight = raised_bounds(
        INSTANCES, without_full,
        lambda inst, nd: (nd.picked & ~nd.placed).bit_count() >= inst.capacity
        and nd.picked | nd.placed != (1 << inst.n_goals) - 1)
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


def test_no_sequence_of_actions_is_faster_than_leg_bounds():
    # the definition, on random plans of random instances (pick_s and place_s
    # from 0 to 60 s): after any action i, the end of a later action j is at
    # least L[loc_i, loc_j] plus the shorter of a pick and a place later, in
    # every sample; and L lies between T_lb and T on the instance's locations
    rng = np.random.default_rng(7)
    tighter = 0
    for k in range(24):
        doc = random_document(4 + k % 5, seed=300 + k, samples=200, capacity=1 + k % 3)
        doc["robot"]["pick_s"] = float(rng.choice([0.0, 5.0, 30.0, 60.0]))
        doc["robot"]["place_s"] = float(rng.choice([0.0, 10.0, 45.0]))
        inst = Instance.build(parse_scenario(doc))
        L, T, Tlb = leg_bounds(inst), inst.world.T, inst.world.T_lb
        ix = np.array(sorted({int(inst.start), *inst.item_loc.tolist(), *inst.dest.tolist()}))
        sub = np.ix_(ix, ix)
        assert (L[sub] >= Tlb[sub]).all() and (L[sub] <= T[sub]).all()
        tighter += int((L[sub] > Tlb[sub] + 1e-9).sum())
        assert (leg_bounds(inst, stops=False) == Tlb).all()
        bnb = BranchAndBound(inst)
        stop = min(inst.pick_s, inst.place_s) - STOP_EPS
        for _ in range(20):
            # a random valid full plan: every goal picked and placed, in a random order
            picked = placed = load = 0
            loc, t, acc, order = inst.start, np.full(inst.n_samples, inst.start_time), 0.0, ()
            trail = []
            while placed != (1 << inst.n_goals) - 1:
                moves = [(1, g) for g in range(inst.n_goals) if picked >> g & 1 and not placed >> g & 1]
                if load < inst.capacity:
                    moves += [(0, g) for g in range(inst.n_goals) if not picked >> g & 1]
                kind, g = moves[rng.integers(len(moves))]
                bnb.ms = [-1.0] * inst.n_goals  # no minimum success: every plan runs to its end
                loc, picked, placed, load, t, acc, _, order = bnb._step(
                    loc, t, picked, placed, load, acc, order, kind, g)
                trail.append((loc, t))
            for i, (li, ti) in enumerate(trail):
                for lj, tj in trail[i + 1:]:
                    assert (tj >= ti + L[li, lj] + stop - 1e-9).all()
    assert tighter > 0, "the stops' times never raised a chain: this tests nothing"


def test_the_stops_times_are_exercised_and_raise_bounds():
    # on the enumerated instances the bound on chains with the stops' times
    # is never below the one on T_lb, above it at many nodes, and equal to
    # the optimum at some (so a wrong chain would fail the test above)
    raised, total, best_tight = raised_bounds(
        INSTANCES[::2], lambda inst: BranchAndBound(inst, stops=False))
    print(f"stops' times raise the bound at {raised} of {total} nodes")
    assert raised >= total // 50, (raised, total)
    assert best_tight > 0.999


def test_a_dp_table_turned_down_for_the_incumbent_is_kept_once_it_comes_down():
    # wide-10-1 (98 % robot driving): the table built at once meets the
    # greedy incumbent, more than twice its root value, and waits; once the
    # search's incumbent is at most twice the root value it is kept, with
    # fewer nodes and the optimum of the search without it
    sc = random_scenario(10, 1, samples=200, window_minutes=(10.0, 25.0))
    inst = Instance.build(sc, build_world(sc, samples=200))
    greedy = bnb_module.greedy_plan(inst)
    on = BranchAndBound(inst)
    on.dp_after_nodes = 0
    r = on.solve(incumbent_actions=greedy)
    off = BranchAndBound(inst)
    off.use_dp = False
    r0 = off.solve(incumbent_actions=greedy)
    g_cost = evaluate(inst, _to_actions(inst, greedy)).cost
    st = on.stats_dp
    assert st["root_dp"] > st["root_plain"] and st["root_dp"] < bnb_module.DP_SHARE * g_cost
    assert st["used"] and st["used_from_nodes"] > 0
    assert r.status == r0.status == Status.OPTIMAL
    assert r.best.cost == pytest.approx(r0.best.cost, rel=1e-12)
    assert r.nodes < r0.nodes
