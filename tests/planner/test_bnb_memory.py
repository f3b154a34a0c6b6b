"""Cheaper nodes and bounded memory (issue 10, points 3 and 4) change nothing the
search decides: the same nodes, bounds, dominance, plans and costs as the
search with float64 times everywhere, recorded before the change; the open
nodes hold half the bytes; at the memory limit the search sheds open nodes
and stays honest, and stops only when shedding cannot help."""

from __future__ import annotations

import numpy as np
import pytest

from planner.plan import Instance
from planner.presets import load_preset, random_scenario
from planner.samples import build_world
from planner import search
from planner.search import Status, solve
from planner.search.bnb import COMPACT_FROM, BranchAndBound, _Node, _pack, _unpack, greedy_plan
from planner.search.stop import MaxNodes

# (family, goals, seed, N, node limit, nodes, dominated, pruned, status, cost,
#  lower bound, plan): BranchAndBound(inst).solve(incumbent_actions=greedy)
# at commit 0efdbf4, before this change (float64 times in every node);
# recorded again when a move and its action became one addition (LegSums:
# the same times to rounding, so ties of bounds and dominance fall
# otherwise): the same optima, plans and costs on every row proven, other
# counts on random-8-1, wide-8-0 and random-10-2, and another incumbent at
# wide-10-1's node limit; the three layouts agreed with each other before
# the values were written here
RECORDED = [
    ('case-loose', None, 0, 200, None, 410, 82, 715, 'optimal', 465.3476831437798, 465.3476831437798,
     'pi:g3,pi:g2,pl:g2,pl:g3,pi:g4,pi:g5,pl:g4,pl:g5,pi:g6,pl:g6'),
    ('case-tight', None, 0, 200, None, 125, 29, 223, 'optimal', 676.5582847595424, 676.5582847595424,
     'pi:g3,pi:g2,pl:g2,pl:g3,pi:g4,pi:g5,pl:g4,pl:g5,pi:g6,pl:g6'),
    ('random', 8, 0, 200, None, 202, 86, 414, 'optimal', 496.16756826189703, 496.16756826189703,
     'pi:g4,pi:g8,pl:g4,pi:g5,pl:g8,pl:g5,pi:g6,pl:g6,pi:g7,pi:g2,pl:g2,pl:g7'),
    ('random', 8, 1, 200, None, 302, 75, 680, 'optimal', 327.7689103967956, 327.7689103967956,
     'pi:g4,pi:g8,pl:g8,pi:g7,pl:g7,pi:g3,pl:g4,pl:g3,pi:g1,pi:g6,pl:g6,pl:g1'),
    ('wide', 8, 0, 200, None, 12382, 5209, 22622, 'optimal', 213.18124086713192, 213.18124086713192,
     'pi:g4,pi:g8,pl:g4,pi:g5,pl:g5,pi:g7,pl:g8,pl:g7,pi:g3,pl:g3,pi:g6,pi:g2,pl:g6,pl:g2'),
    ('random', 10, 2, 300, 4000, 833, 146, 2212, 'optimal', 1509.1082604829626, 1509.1082604829626,
     'pi:g1,pi:g5,pl:g1,pi:g9,pl:g5,pl:g9,pi:g10,pi:g4,pl:g10,pl:g4,pi:g6,pi:g8,pl:g6,pl:g8'),
    ('wide', 10, 1, 300, 4000, 4000, 2144, 5959, 'feasible', 210.95158384865854, 76.09796679068484,
     'pi:g10,pi:g4,pl:g10,pi:g7,pl:g7,pi:g8,pl:g4,pl:g8,pi:g2,pi:g5,pl:g5,pi:g6,pl:g2,pl:g6,pi:g3,pi:g1,pl:g3,pl:g1,pi:g9,pl:g9'),
]


def _instance(kind, n, seed, N):
    if n is None:
        sc = load_preset(kind)
    elif kind == "wide":
        sc = random_scenario(n, seed, samples=N, window_minutes=(10.0, 25.0))
    else:
        sc = random_scenario(n, seed, samples=N)
    return Instance.build(sc, build_world(sc, samples=N))


def _plan(actions) -> str:
    return ",".join(f"{k[0:2]}:{g}" for k, g in actions)


@pytest.mark.parametrize("compact_from", [0, 2**20, COMPACT_FROM],
                         ids=["16-bit-copies", "mixed", "float64"])
@pytest.mark.parametrize("case", RECORDED, ids=[f"{c[0]}-{c[1]}-{c[2]}" for c in RECORDED])
def test_nodes_costs_and_plans_are_the_recorded_ones(case, compact_from):
    kind, n, seed, N, limit, nodes, dominated, pruned, status, cost, lower, plan = case
    inst = _instance(kind, n, seed, N)
    bnb = BranchAndBound(inst, compact_from=compact_from, stops=False)
    # the bound of the recording (the shared-location shares, the DP table,
    # the full-load rows and the stops' times on chains of legs came later;
    # they are compared across layouts below)
    bnb.use_shares = bnb.use_dp = bnb.use_full = False
    r = bnb.solve(stop=MaxNodes(limit) if limit else None, incumbent_actions=greedy_plan(inst))
    assert (r.nodes, r.dominated, r.pruned, r.status.value) == (nodes, dominated, pruned, status)
    assert _plan(r.best.actions) == plan
    assert r.best.cost == pytest.approx(cost, rel=1e-12, abs=1e-12)
    assert r.lower_bound == pytest.approx(lower, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("case", RECORDED[::2], ids=[f"{c[0]}-{c[1]}-{c[2]}" for c in RECORDED[::2]])
def test_compact_copies_change_nothing_with_todays_bounds(case):
    # with the shared-location shares and the DP table built at once
    kind, n, seed, N, limit = case[:5]
    inst = _instance(kind, n, seed, N)
    out = []
    for compact_from in (0, COMPACT_FROM):
        bnb = BranchAndBound(inst, compact_from=compact_from)
        bnb.dp_after_nodes = 0
        r = bnb.solve(stop=MaxNodes(limit) if limit else None, incumbent_actions=greedy_plan(inst))
        out.append((r.nodes, r.dominated, r.pruned, r.status, _plan(r.best.actions), r.best.cost,
                    r.lower_bound))
    assert out[0] == out[1]


def test_open_nodes_hold_16_bit_times_only():
    inst = _instance("wide", 10, 1, 300)
    fast = BranchAndBound(inst)  # below COMPACT_FROM: float64, as before
    fast.solve(stop=MaxNodes(2000), incumbent_actions=greedy_plan(inst))
    assert fast.stats_open_bytes == fast.stats_open * 8 * inst.n_samples
    bnb = BranchAndBound(inst, compact_from=0)
    r = bnb.solve(stop=MaxNodes(2000), incumbent_actions=greedy_plan(inst))
    assert bnb.stats_open == fast.stats_open > 100
    # before: N float64 (8 N bytes) per open node, then N float32; now 16 bits a sample
    assert bnb.stats_open_bytes == bnb.stats_open * 2 * inst.n_samples
    assert 0 < r.peak_time_bytes < 8 * inst.n_samples * (r.nodes + bnb.stats_open)


def _open_child(bnb, inst):
    """A child of the root stored as the search stores an open node."""
    t0 = np.full(bnb.N, inst.start_time)
    root = _Node(inst.start, 0, 0, 0, t0, 0.0, None, None, (), 0.0, 0)
    g = bnb.allowed[0]
    st = bnb._step(root.loc, t0, 0, 0, 0, 0.0, (), 0, g)
    child = _Node(*st[:6], root, st[6], st[7], 0.0, 1)
    exact = child.t
    child.tq, child.t = _pack(exact, child.tmin, child.tmax), None
    return child, exact


def test_compact_copies_bracket_the_exact_times():
    rng = np.random.default_rng(3)
    for lo, span in ((0.0, 1e-3), (120.0, 0.0), (3600.0, 2400.0), (1e6, 5.0)):
        t = lo + span * rng.random(1000)
        t[0], t[-1] = lo, lo + span
        node = _Node(0, 0, 0, 0, t, 0.0, None, None, (), 0.0, 0)
        node.tq = _pack(t, node.tmin, node.tmax)
        assert node.tq.dtype == np.uint16 and node.tq.nbytes == 2 * t.size
        c, d = _unpack(node)
        assert np.all(c - d <= t) and np.all(t <= c + d)  # every exact time within
        assert d <= span * 1e-4 + 1e-8 * (2 * lo + span + 1.0)  # and the bracket narrow


def test_dominance_on_compact_copies_decides_as_on_exact_times():
    inst = _instance("random", 6, 0, 200)
    bnb = BranchAndBound(inst)
    child, exact = _open_child(bnb, inst)
    assert np.array_equal(bnb._exact_t(child), exact)  # bit for bit
    assert not np.array_equal(_unpack(child)[0], exact)  # the copy is inexact
    up, down = np.nextafter(exact, np.inf), np.nextafter(exact, -np.inf)
    assert bnb._leq(exact, child)  # a tie within the copy's rounding: exact answer
    assert bnb._leq(down, child)
    assert not bnb._leq(up, child)
    one_later = down.copy()
    one_later[7] = up[7]
    assert not bnb._leq(one_later, child)
    assert bnb._leq(exact - 1.0, child) and not bnb._leq(exact + 1.0, child)


@pytest.mark.parametrize("kind,n,seed,N", [("wide", 10, 1, 300), ("random", 12, 0, 300),
                                           ("wide", 8, 0, 200)])
def test_shedding_at_the_memory_limit_keeps_the_answer_honest(kind, n, seed, N):
    # below the unbounded search's peak the search sheds open nodes instead
    # of stopping: the bytes stay within the limit (plus one expansion's
    # children), the plan is feasible, the lower bound is below the true
    # optimum, and "optimal" is claimed only for the true optimum
    inst = _instance(kind, n, seed, N)
    full = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst))
    assert full.status == Status.OPTIMAL
    opt = full.best.cost
    slack = 2 * inst.n_goals * N * 8
    proven = []
    for share in (0.6, 0.3, 0.1, 0.05):
        limit = int(share * full.peak_time_bytes)
        bnb = BranchAndBound(inst, max_open_bytes=limit, compact_from=limit // 2)
        r = bnb.solve(incumbent_actions=greedy_plan(inst))
        # 60 % of the float64 search's bytes hold it in 16-bit copies; from 30 % it sheds
        assert (bnb.stats_shed > 0) == (share <= 0.3)
        assert r.peak_time_bytes <= limit + slack
        assert r.best is not None and r.best.feasible
        assert r.lower_bound <= opt + 1e-9 * opt and opt <= r.best.cost + 1e-9 * opt
        if r.status == Status.OPTIMAL:
            assert r.best.cost == pytest.approx(opt, rel=1e-12)
            proven.append(share)
        else:
            assert r.status == Status.FEASIBLE and r.stopped_by == "memory" and r.gap > 0
    assert 0.6 in proven  # 60 % of the bytes: still proven (compact copies, no shedding)


def test_memory_guard_stops_when_shedding_cannot_help():
    # one byte: nothing can be shed below it; the search stops at once
    inst = _instance("wide", 10, 1, 300)
    r = BranchAndBound(inst, max_open_bytes=1).solve(incumbent_actions=greedy_plan(inst))
    assert r.stopped_by == "memory" and r.status == Status.FEASIBLE
    assert r.best is not None and r.best.feasible and r.gap is not None


@pytest.mark.parametrize("fork_at", [None, 20], ids=["default", "partner-late"])
def test_solve_takes_the_memory_limit(fork_at, monkeypatch):
    inst = _instance("wide", 8, 0, 200)
    free = solve(inst, local_search=False)
    assert free.peak_time_bytes > 2**20
    if fork_at is not None:
        # the partner forked at the 20th look (320 expansions, as a loaded
        # machine may reach its 0.5 s), holding more than its half of the
        # limit: the split ends at once, and the bytes the two shared count
        # once in the peak (they counted twice: 2,112,000)
        looks = [0]

        def late(elapsed: float):
            looks[0] += 1
            return [] if looks[0] >= fork_at else None

        monkeypatch.setattr(search, "_split_after", late)
    r = solve(inst, max_open_bytes=2**20, local_search=False)
    assert r.peak_time_bytes <= 2**20 + 2 * inst.n_goals * 200 * 8
    assert r.best is not None and r.best.feasible
    assert r.lower_bound <= free.best.cost + 1e-9 <= r.best.cost + 2e-9


def test_the_service_setting_reaches_the_review(tmp_path, monkeypatch):
    from app.config import Settings

    monkeypatch.setenv("FETCHWISE_SEARCH_MEMORY_BYTES", "123456")
    assert Settings(data_dir=tmp_path).search_memory_bytes == 123456
    from planner.review import review

    rv = review(_instance("wide", 8, 0, 200), workers=1, max_open_bytes=1,
                with_sensitivity=False, with_skipped=False)
    assert rv.result.stopped_by == "memory"


def test_leg_sums_beyond_their_room_are_the_same_values(monkeypatch):
    # a move and its action in one addition (LegSums): past LEG_SUMS_BYTES
    # the sums are made at each use instead of kept, with the same values,
    # so the search and the local search decide exactly the same
    import planner.search.bnb as bnb_module
    from planner.search.bnb import LegSums
    from planner.search.local import LocalSearch

    inst = _instance("wide", 8, 0, 200)
    kept = LegSums(inst)
    a, b = int(inst.start), int(inst.item_loc[0])
    assert np.array_equal(kept.pick(a, b), inst.world.T[a, b] + inst.pick_s)
    assert np.array_equal(kept.place(a, b), inst.world.T[a, b] + inst.place_s)
    assert (a, b) in kept.picks and (a, b) in kept.places

    def run():
        r = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst))
        ls = LocalSearch(inst, seed=3).run([greedy_plan(inst)], max_rounds=5)
        return r.nodes, r.dominated, r.pruned, r.best.cost, ls.evaluations, ls.cost, ls.actions

    with_room = run()
    monkeypatch.setattr(bnb_module, "LEG_SUMS_BYTES", 0)
    none_kept = LegSums(inst)
    none_kept.pick(a, b)
    assert not none_kept.picks and not none_kept.places
    assert run() == with_room
