"""The iterated local search (planner.search.local): exact costs, constraints,
determinism, cancellation, and the exact optimum of solve() with it."""

from __future__ import annotations

import time

import numpy as np
import pytest

from planner.plan import Instance, evaluate
from planner.presets import random_document, random_scenario
from planner.scenario import parse_scenario
from planner.search import Callbacks, Cancelled, FunctionCallbacks, Status, solve
from planner.search.bnb import _to_actions, greedy_plan
from planner.search.local import LocalSearch, local_search

from .enumerator import enumerate_plans

ROUNDS = 40


def instance(k: int):
    """4 to 6 goals, N 100 to 200, capacity 1 or 2, and the model's
    constraints (must-attempt, must-skip, minimum success, availability,
    a payload)."""
    rng = np.random.default_rng(5000 + k)
    n = 4 + k % 3
    cap = 1 + (k // 3) % 2
    doc = random_document(n, seed=100 + k, samples=100 + 50 * (k % 3), capacity=cap,
                          minutes_per_goal=3.0)
    goals = doc["goals"]
    ids = [g["id"] for g in goals]
    for g in goals:
        if rng.random() < 0.4:
            g["min_success"] = float(np.round(rng.uniform(0.3, 0.9), 2))
    for it in doc["items"]:
        if rng.random() < 0.3:
            it["available_at"] = float(np.round(rng.uniform(0, 600)))
    must, skip = [], []
    if rng.random() < 0.4:
        must.append(ids[int(rng.integers(n))])
    if rng.random() < 0.4:
        cand = [i for i in ids if i not in must]
        skip.append(cand[int(rng.integers(len(cand)))])
    if rng.random() < 0.2:
        cand = [g for g in goals if g["id"] not in skip]
        doc["robot"]["payload"] = [cand[int(rng.integers(len(cand)))]["item"]]
    doc["constraints"] = {"must_attempt": must, "must_skip": skip}
    return parse_scenario(doc)


CASES = list(range(36))


def _run(inst, rounds=ROUNDS, **kw):
    return local_search(inst, [greedy_plan(inst)], max_rounds=rounds, **kw)


def _quiet(ls):
    """A LocalSearch whose moves can be tried outside run(): no clock, no stop."""
    ls._clock, ls._stop, ls._deadline, ls._next_check = None, None, None, 10**9
    ls.evaluations = 0
    return ls


def _check_constraints(inst, actions):
    ev = evaluate(inst, actions)
    assert ev.feasible, ev.violations
    ids = inst.goal_ids
    for g in range(inst.n_goals):
        if inst.must_attempt[g] or inst.in_payload[g]:
            assert ids[g] in ev.attempted
        if inst.must_skip[g]:
            assert all(a[1] != ids[g] for a in actions)
    load = int(inst.in_payload.sum())
    for kind, _ in actions:
        load += 1 if kind == "pick" else -1
        assert 0 <= load <= inst.capacity
    for gid in ev.attempted:
        g = ids.index(gid)
        assert ev.success[gid] >= inst.min_success[g] - 1e-9
    return ev


def test_family_covers_constraints():
    scs = [instance(k) for k in CASES]
    assert {len(s.goals) for s in scs} == {4, 5, 6}
    assert {s.robot.capacity for s in scs} == {1, 2}
    assert any(s.constraints.must_attempt for s in scs)
    assert any(s.constraints.must_skip for s in scs)
    assert any(s.robot.payload for s in scs)
    assert any(g.min_success is not None for s in scs for g in s.goals)


@pytest.fixture(scope="module")
def outcomes():
    out = {}
    for k in CASES:
        sc = instance(k)
        inst = Instance.build(sc)
        ref = enumerate_plans(sc, inst.world)
        out[k] = (inst, ref, _run(inst))
    return out


@pytest.mark.parametrize("k", CASES)
def test_local_search_plan_is_feasible_and_exact(outcomes, k):
    inst, ref, r = outcomes[k]
    if not np.isfinite(ref.cost):
        assert r.actions is None or not evaluate(inst, _to_actions(inst, r.actions)).feasible
        return
    assert r.actions is not None
    ev = _check_constraints(inst, _to_actions(inst, r.actions))
    assert r.cost == pytest.approx(ev.cost, rel=1e-9, abs=1e-9)
    assert r.cost >= ref.cost - 1e-9 * max(1.0, ref.cost)
    # every reported improvement is a real plan's cost, decreasing
    costs = [c for _, c in r.improvements]
    assert costs == sorted(costs, reverse=True)
    assert costs[-1] == r.cost


def test_local_search_finds_most_optima(outcomes):
    feasible = [k for k in CASES if np.isfinite(outcomes[k][1].cost)]
    hits = [k for k in feasible
            if outcomes[k][2].cost <= outcomes[k][1].cost + 1e-9 * max(1.0, outcomes[k][1].cost)]
    print(f"local search found the enumerator's optimum on {len(hits)}/{len(feasible)}")
    assert len(hits) >= 0.8 * len(feasible), (len(hits), len(feasible))


def test_cost_function_matches_evaluate_on_random_plans():
    inst = Instance.build(random_scenario(7, 3, samples=150))
    ls = LocalSearch(inst, seed=1)
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(200):
        goals = rng.permutation(inst.n_goals)[: rng.integers(0, inst.n_goals + 1)]
        seq = []
        for g in goals:
            seq += [(0, int(g)), (1, int(g))]
        if len(seq) > 2 and rng.random() < 0.5:  # carry two at once
            seq[1], seq[2] = seq[2], seq[1]
        c = ls.cost(seq)
        ev = evaluate(inst, _to_actions(inst, seq))
        if c is None:
            assert not ev.feasible
        else:
            assert ev.feasible
            assert c == pytest.approx(ev.cost, rel=1e-12, abs=1e-9)
            checked += 1
    assert checked > 20


def _bnb_cost(bb, seq):
    """The branch and bound's own cost of a complete plan (its _step chain)."""
    from planner.search.bnb import _Node
    inst = bb.inst
    picked = sum(1 << g for g in range(inst.n_goals) if inst.in_payload[g])
    state = (inst.start, picked, 0, bin(picked).count("1"), np.full(inst.n_samples, inst.start_time),
             0.0, None, ())
    for kind, g in seq:
        loc, picked, placed, load, t, acc, _, order = state
        state = bb._step(loc, t, picked, placed, load, acc, order, kind, g)
        if state is None:
            return None
    return bb.complete_cost(_Node(*state[:6], None, state[6], state[7], 0.0, 0))


@pytest.mark.parametrize("k", [1, 4, 7, 10, 13])
def test_costs_and_early_exits_are_those_of_the_branch_and_bound(k):
    """The local search's cost of a plan is the branch and bound's to the
    last bit, and a candidate tried against a limit comes back exactly when
    its full cost is below the limit (the early exits on distance and on
    time never drop a winner), on instances with items available late; the
    same from the plan a relocation is run from (the plan without the goal)."""
    from planner.search.bnb import BranchAndBound

    inst = Instance.build(instance(k))
    ls, bb = LocalSearch(inst, seed=k), BranchAndBound(inst)
    _quiet(ls)
    rng = np.random.default_rng(k)
    best = _run(inst, rounds=5).actions
    starts = [best] + [p for p in (ls._perturb(best) for _ in range(8)) if ls.cost(p) is not None]
    tried = kept = based = 0
    for cur in starts:
        prefix = ls.states(cur)
        for cand, base, placed in ls._neighbours(cur, prefix):
            assert placed == ls._mask(cand)
            c = ls.cost(cand)
            ref = _bnb_cost(bb, cand)
            assert (c is None) == (ref is None or not ls.valid(cand))
            froms = [(cur, prefix)] + ([base] if base is not None else [])
            based += base is not None
            if c is None:
                assert all(ls._try(*b, cand, np.inf, placed) is None for b in froms)
                continue
            assert c == ref
            for limit in (c * (1 + rng.uniform(-0.05, 0.05)), c + 1e-7, c, np.nextafter(c, np.inf)):
                for b in froms:
                    got = ls._try(*b, cand, limit, placed)
                    assert got == (c if c < limit else None), (cand, c, limit, got)
                    tried += 1
                    kept += got is not None
    assert tried > 40 and 0 < kept < tried and based > 1


def test_moves_are_exactly_the_valid_single_action_moves():
    """The move neighbourhood (one action to another position) yields every
    valid plan one moved action away and nothing else, in the order of a
    filter over all positions: random valid plans, capacity 1 to 3, with
    payload goals (placed without a pick)."""
    import random

    seen = 0
    for k in range(12):
        doc = random_document(5, seed=300 + k, samples=8, capacity=1 + k % 3)
        if k % 2:
            doc["robot"]["payload"] = [doc["items"][0]["id"]]
        inst = Instance.build(parse_scenario(doc))
        ls = LocalSearch(inst, seed=k)
        rng = random.Random(k)
        for _ in range(30):
            # a random valid plan: random actions while the rules allow
            seq, picked, placed, load = [], set(), set(), int(k % 2)
            if k % 2:
                picked.add(0)
            while True:
                opts = [(1, g) for g in sorted(picked - placed)]
                if load < inst.capacity:
                    opts += [(0, g) for g in range(inst.n_goals) if g not in picked]
                if not opts or (not (picked - placed) and rng.random() < 0.15):
                    break
                kind, g = rng.choice(opts)
                seq.append((kind, g))
                (picked.add if kind == 0 else placed.add)(g)
                load += 1 if kind == 0 else -1
            assert ls.valid(seq)
            loads = ls._loads(seq)
            for a in range(len(seq)):
                rest = seq[:a] + seq[a + 1:]
                want = [b for b in range(len(seq)) if b != a
                        and ls.valid(rest[:b] + [seq[a]] + rest[b:])]
                assert ls._move_targets(seq, a, loads) == want, (seq, a)
                seen += len(want)
    assert seen > 500


@pytest.mark.parametrize("k", [0, 3, 5, 8, 11])
def test_insertions_left_out_by_the_success_limits_all_fail(k):
    """With the plan's states, _insertions leaves out only insertions whose
    goal misses its minimum success (every one left out is infeasible):
    plans from the search and perturbations of them, minimum successes up to
    0.9 (that some are left out: the test after the next)."""
    inst = Instance.build(instance(k))
    ls = LocalSearch(inst, seed=k)
    _quiet(ls)
    best = _run(inst, rounds=5).actions
    plans = [best] + [p for p in (ls._perturb(best) for _ in range(10)) if ls.cost(p) is not None]
    for plan in plans:
        inplan = {g for _, g in plan}
        st = ls.states(plan)
        for g in ls.allowed:
            if g in inplan:
                continue
            kept = list(ls._insertions(plan, g, states=st))
            every = list(ls._insertions(plan, g))
            assert all(c in every for c in kept)
            for c in every:
                if c not in kept:
                    assert ls.cost(c) is None, (plan, c)


def test_relocations_left_out_are_moves_of_the_same_scan():
    """A relocation that keeps its pick or its place where it was is left
    out of the scan: every relocation (under the scan's success filter) is
    in the scan, as a relocation or as a move, or is the plan itself, so no
    candidate is lost; and the plan itself (a goal put back where it was),
    which the scan would otherwise try once per goal, is left out."""
    left = 0
    for k in range(0, 36, 5):
        inst = Instance.build(instance(k))
        ls = LocalSearch(inst, seed=k)
        cur = _run(inst, rounds=3).actions
        prefix = ls.states(cur)
        scan = [tuple(c) for c, _, _ in ls._neighbours(cur, prefix)]
        for g in {g for _, g in cur}:
            rest = [a for a in cur if a[1] != g]
            for c in ls._insertions(rest, g, states=ls.states(rest)):  # as the scan filters
                if tuple(c) not in scan:
                    left += 1
                    assert c == cur, (cur, c)
    assert left > 20


def test_the_success_limit_filter_leaves_insertions_out():
    total = 0
    for k in range(12):
        inst = Instance.build(instance(k))
        ls = LocalSearch(inst, seed=k)
        best = _run(inst, rounds=3).actions
        st = ls.states(best)
        inplan = {g for _, g in best}
        for g in ls.allowed:
            if g not in inplan:
                total += len(list(ls._insertions(best, g))) - len(list(
                    ls._insertions(best, g, states=st)))
    assert total > 0


def _near_swaps(ls, plan):
    """Every exchange of two goals placed within SWAP_NEAR places of each
    other (payload goals, which have no pick, left out), made here from the
    plan's place order."""
    from planner.search import local

    placed = [g for k, g in plan if k == 1 and not ls.payload[g]]
    out = set()
    for i, a in enumerate(placed):
        for b in placed[i + 1:i + 1 + local.SWAP_NEAR]:
            out.add(tuple((k, {a: b, b: a}.get(g, g)) for k, g in plan))
    return out


@pytest.mark.parametrize("capacity", [1, 2, 3])
def test_the_neighbourhood_holds_every_near_swap_and_each_is_valid(capacity):
    """Each goal's actions swap places with those of each of the next
    SWAP_NEAR goals placed: all of them in the scan, all valid (the loads do
    not change), with and without a payload goal, which is never swapped."""
    seen = 0
    for k in range(4):
        doc = random_document(12, seed=700 + k, samples=20, capacity=capacity,
                              minutes_per_goal=6.0)
        if k % 2:
            doc["robot"]["payload"] = [doc["items"][0]["id"]]
        inst = Instance.build(parse_scenario(doc))
        ls = _quiet(LocalSearch(inst, seed=k))
        plan = greedy_plan(inst)
        assert ls.cost(plan) is not None
        scan = {tuple(c) for c, _, _ in ls._neighbours(plan, ls.states(plan))}
        swaps = _near_swaps(ls, plan)
        assert swaps <= scan
        assert all(ls.valid(list(c)) for c in swaps)
        n_placed = sum(1 for kind, g in plan if kind == 1 and not ls.payload[g])
        if n_placed > 5:  # the far pairs are not in the scan unless they are other moves
            assert len(swaps) < n_placed * (n_placed - 1) // 2
        seen += len(swaps)
    assert seen > 40


def test_a_descent_ends_where_no_near_swap_improves_and_swaps_reach_further(monkeypatch):
    """A descent's local optimum has no cheaper near swap; a descent without
    swaps (SWAP_NEAR 0) ends, on some 12-goal instances, where a swap is
    cheaper: the swap finds what the other moves cannot."""
    from planner.search import local

    further = 0
    for seed in range(6):
        inst = Instance.build(random_scenario(12, seed, samples=100, window_minutes=(10.0, 25.0)))
        start = greedy_plan(inst)
        ends = {}
        for near in (local.SWAP_NEAR, 0):
            monkeypatch.setattr(local, "SWAP_NEAR", near)
            ls = _quiet(LocalSearch(inst, seed=seed))
            ends[near] = (ls,) + ls._descend(list(start), ls.cost(start))
        monkeypatch.undo()
        ls, cur, c = ends[local.SWAP_NEAR]
        assert all(ls.cost(list(s)) is None or ls.cost(list(s)) >= c - 1e-9 * max(1.0, c)
                   for s in _near_swaps(ls, cur))
        ls, cur, c = ends[0]
        further += any(ls.cost(list(s)) is not None and ls.cost(list(s)) < c - 1e-6
                       for s in _near_swaps(ls, cur))
    assert further > 0


def test_capacity_one_never_carries_two():
    doc = random_document(6, seed=4, samples=120, capacity=1, minutes_per_goal=3.0)
    inst = Instance.build(parse_scenario(doc))
    r = _run(inst)
    _check_constraints(inst, _to_actions(inst, r.actions))


def test_must_attempt_and_must_skip_and_min_success_respected():
    doc = random_document(6, seed=9, samples=150, capacity=2, minutes_per_goal=3.0)
    doc["constraints"] = {"must_attempt": ["g2"], "must_skip": ["g1", "g4"]}
    for g in doc["goals"]:
        g["min_success"] = 0.8
    sc = parse_scenario(doc)
    inst = Instance.build(sc)
    ref = enumerate_plans(sc, inst.world)
    r = _run(inst)
    if not np.isfinite(ref.cost):
        pytest.skip("no feasible plan for this draw")
    ev = _check_constraints(inst, _to_actions(inst, r.actions))
    assert "g2" in ev.attempted and "g1" not in ev.attempted and "g4" not in ev.attempted
    assert r.cost >= ref.cost - 1e-9


def test_deterministic_for_a_seed():
    inst = Instance.build(random_scenario(12, 2, samples=200, window_minutes=(10.0, 25.0)))
    a = _run(inst, rounds=15)
    b = _run(inst, rounds=15)
    assert a.actions == b.actions and a.cost == b.cost
    assert [c for _, c in a.improvements] == [c for _, c in b.improvements]
    assert a.evaluations == b.evaluations


def test_stops_on_cancel():
    inst = Instance.build(random_scenario(20, 0, samples=200))
    calls = []

    def requested():
        calls.append(1)
        return len(calls) > 3

    r = local_search(inst, [greedy_plan(inst)], stop=Cancelled(requested))
    assert r.stopped_by == "stop"
    assert r.actions is not None and r.cost == pytest.approx(
        evaluate(inst, _to_actions(inst, r.actions)).cost, rel=1e-9)


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_solve_with_local_search_is_exact(monkeypatch, seed, workers):
    # a probe too short to prove anything: the local search runs (one
    # worker: in the interlude; two: in a helper process beside the branch
    # and bound), then the branch and bound proves the same optimum as
    # without it
    import planner.search as search

    import planner.search.local as local

    monkeypatch.setattr(search, "LOCAL_PROBE_S", 1e-6)
    monkeypatch.setattr(search, "LOCAL_BESIDE_AFTER_S", 0.0)
    runs, made = [], []
    run = local.LocalSearch.run
    monkeypatch.setattr(local.LocalSearch, "run",
                        lambda self, *a, **kw: runs.append(1) or run(self, *a, **kw))

    class Recorded(local.Helper):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append((self, kw))

    monkeypatch.setattr(local, "Helper", Recorded)
    inst = Instance.build(random_scenario(9, seed, samples=150))
    seen = []
    a = solve(inst, callbacks=FunctionCallbacks(seen.append), workers=workers)
    if workers == 1:
        assert runs == [1] and not made, "the local search runs once, in the interlude"
    else:
        # (the helper's own run is in its process: not counted here)
        assert not runs, "no interlude"
        (h, kw), = made
        assert kw["seed"] == LocalSearch(inst).seed
        assert kw["stagnation"] == search.LOCAL_BESIDE_STAGNATION * search.local_stagnation(inst)
        assert kw["time_limit"] is None, "no time limit: it runs as long as the B&B or stagnates"
        assert h._proc.exitcode is not None, "closed and reaped"
    b = solve(inst, local_search=False)
    assert a.status == b.status == Status.OPTIMAL
    assert a.best.cost == pytest.approx(b.best.cost, rel=1e-9)
    assert a.lower_bound == pytest.approx(b.lower_bound, rel=1e-9)
    # one search: elapsed time and nodes never go back, the bound never down
    assert all(x.elapsed_s <= y.elapsed_s + 1e-9 for x, y in zip(seen, seen[1:]))
    assert all(x.nodes <= y.nodes for x, y in zip(seen, seen[1:]))
    assert seen[-1].nodes == a.nodes


def test_on_two_cores_no_helper_is_made_for_a_solve_done_before_its_delay(monkeypatch):
    # most instances of up to a dozen goals are proven before
    # LOCAL_BESIDE_AFTER_S: those fork nothing (a helper is made only by a
    # solve that ran past it, which a slow machine may do)
    import planner.search as search
    import planner.search.local as local

    made = []

    class Recorded(local.Helper):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append(self)

    monkeypatch.setattr(local, "Helper", Recorded)
    for seed in range(3):
        r = solve(Instance.build(random_scenario(9, seed, samples=150)), workers=2)
        assert r.status == Status.OPTIMAL
        assert not made or r.elapsed_s >= search.LOCAL_BESIDE_AFTER_S, (seed, r.elapsed_s)
        made.clear()


def test_solve_probe_proves_small_instances_without_local_search(monkeypatch):
    import planner.search.local as local

    calls = []
    run = local.LocalSearch.run
    monkeypatch.setattr(local.LocalSearch, "run",
                        lambda self, *a, **kw: calls.append(1) or run(self, *a, **kw))
    inst = Instance.build(random_scenario(9, 0, samples=150))
    r = solve(inst)
    assert r.status == Status.OPTIMAL
    assert not calls, "the probe proved it: no local search"


def test_solve_keeps_the_node_limit_exact(monkeypatch):
    import planner.search as search

    monkeypatch.setattr(search, "LOCAL_PROBE_S", 1e-6)
    inst = Instance.build(random_scenario(12, 0, samples=150, window_minutes=(10.0, 25.0)))
    r = solve(inst, node_limit=300, local_search=True)
    assert r.nodes <= 300
    assert r.best is not None and r.best.feasible


def test_solve_answer_is_at_least_as_good_as_local_search_at_a_cap(monkeypatch):
    import planner.search.local as local

    inst = Instance.build(random_scenario(15, 1, samples=200, window_minutes=(10.0, 25.0)))
    found = []
    run = local.LocalSearch.run

    def recorded(self, *args, **kwargs):
        # the local search's own result (its progress reports carry the
        # probe's node count, so they cannot be told apart from the B&B's)
        res = run(self, *args, **kwargs)
        if res.actions is not None:
            found.append(res.cost)
        return res

    monkeypatch.setattr(local.LocalSearch, "run", recorded)
    monkeypatch.setattr(__import__("planner.search", fromlist=["x"]), "LOCAL_PROBE_S", 1e-6)
    r = solve(inst, local_search=True, time_limit=3.0, workers=1)  # (the interlude's)
    assert found, "the local search reported no plan"
    assert r.best is not None and r.best.feasible
    assert r.best.cost <= min(found) + 1e-9 * min(found)
    assert r.lower_bound <= r.best.cost + 1e-9


def test_solve_cancel_during_local_search():
    inst = Instance.build(random_scenario(15, 0, samples=200))
    r = solve(inst, stop=Cancelled(lambda: True), local_search=True)
    assert r.status == Status.CANCELLED
    assert r.best is not None and r.best.feasible


def test_solve_cancel_inside_a_combined_criterion():
    # a cancellation nested in the caller's AnyOf is still a cancellation
    from planner.search import AnyOf, MaxRuntime

    inst = Instance.build(random_scenario(15, 0, samples=200))
    for ls in (True, False):
        r = solve(inst, stop=AnyOf(Cancelled(lambda: True), MaxRuntime(30.0)), time_limit=30.0,
                  local_search=ls)
        assert r.status == Status.CANCELLED and r.stopped_by == "cancelled"
        assert r.best is not None and r.best.feasible


def test_a_budget_that_runs_out_while_repairing_the_start_is_a_result():
    # no feasible start plan (a required goal the greedy plan cannot place):
    # the repair is cut short by the time limit; a result, not an exception
    from .test_resolves import _infeasible_twelve

    inst = Instance.build(_infeasible_twelve())
    r = LocalSearch(inst).run([greedy_plan(inst)], time_limit=1e-9)
    assert r.actions is None and r.stopped_by == "time"


# ---------------------------------------------------------------------------
# The helper: a second local search in a forked process (solve, >= 16 goals)


def _gone(pid: int, within: float) -> bool:
    """The process pid (not a child of this one) has exited, or is a zombie,
    within ``within`` s."""
    import time

    end = time.monotonic() + within
    while time.monotonic() < end:
        try:
            with open(f"/proc/{pid}/status") as f:
                if any(line.startswith("State:") and "Z" in line.split()[1] for line in f):
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.02)
    return False


def test_a_helper_runs_the_same_search_as_in_process_with_its_seed():
    # stopped by its stagnation, long before its budget: deterministic, so
    # the forked search sends the plans the same search finds here, then
    # ends by itself
    import time

    from planner.search.local import Helper

    inst = Instance.build(random_scenario(10, 4, samples=150, window_minutes=(10.0, 25.0)))
    greedy = greedy_plan(inst)
    here = LocalSearch(inst, seed=7).run([greedy], time_limit=60.0, stagnation=3)
    assert here.stopped_by == "stagnation"
    h = Helper(inst, [greedy], seed=7, time_limit=60.0, stagnation=3)
    sent = []
    end = time.monotonic() + 60.0
    while not h.done and time.monotonic() < end:
        sent += h.poll()
        time.sleep(0.01)
    assert h.done, "the helper never said it was done"
    sent += h.close()
    assert h._proc.exitcode == 0
    assert [c for c, _ in sent] == [c for _, c in here.improvements]
    assert h.best == (here.cost, here.actions)
    assert LocalSearch(inst).cost(h.best[1]) == here.cost


def test_a_helper_closed_early_is_ended_with_what_it_found():
    import signal
    import time

    from planner.search.local import Helper

    inst = Instance.build(random_scenario(16, 0, samples=150, window_minutes=(10.0, 25.0)))
    h = Helper(inst, [greedy_plan(inst)], seed=1, time_limit=60.0, stagnation=None)
    end = time.monotonic() + 30.0
    while h.best is None and time.monotonic() < end:
        h.poll()
        time.sleep(0.01)
    h.close()
    assert h._proc.exitcode == -signal.SIGKILL, "close ended it, and it was still running"
    assert h.best is not None and LocalSearch(inst).cost(h.best[1]) == h.best[0]


def test_a_helper_whose_parent_is_killed_stops(tmp_path):
    # the parent SIGKILLed (no close, no atexit): the helper sees it is gone
    # at its next look at the stopping criterion and exits
    import os
    import select
    import signal
    import subprocess
    import sys

    script = tmp_path / "parent.py"
    script.write_text(
        "import sys, time\n"
        "from planner.plan import Instance\n"
        "from planner.presets import random_scenario\n"
        "from planner.search.bnb import greedy_plan\n"
        "from planner.search.local import Helper\n"
        "inst = Instance.build(random_scenario(16, 0, samples=150, window_minutes=(10.0, 25.0)))\n"
        "h = Helper(inst, [greedy_plan(inst)], seed=1, time_limit=120.0, stagnation=None)\n"
        "print(h.pid, flush=True)\n"
        "time.sleep(120)\n")
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    pid = None
    try:
        assert select.select([p.stdout], [], [], 60.0)[0], "no helper started in 60 s"
        pid = int(p.stdout.readline())
        assert not _gone(pid, 0.5), "the helper runs while its parent does"
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
        assert _gone(pid, 5.0), "the helper outlived its killed parent"
    finally:
        if p.poll() is None:
            p.kill()
        if pid is not None and not _gone(pid, 0.0):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.parametrize("workers,cpus", [(1, 2), (2, 1), (None, 1), (None, 2)])
def test_solve_runs_a_helper_from_16_goals_on_two_cores_and_keeps_its_plans(monkeypatch, workers,
                                                                            cpus):
    """workers None: the CPUs this process may use (usable_cpus) decide."""
    import planner.search as search
    import planner.search.local as local
    from planner.search import MaxRuntime

    monkeypatch.setattr(search, "usable_cpus", lambda: cpus)

    made = []

    class Recorded(local.Helper):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append((self, kw["seed"], kw["time_limit"], time.monotonic()))

    monkeypatch.setattr(local, "Helper", Recorded)
    monkeypatch.setattr(search, "LOCAL_BIG_PROBE_S", 1e-6)  # the interlude comes
    inst = Instance.build(random_scenario(16, 2, samples=150, window_minutes=(10.0, 25.0)))
    incumbents = []
    cb = Callbacks()
    cb.on_incumbent = lambda cost, progress: incumbents.append(cost)
    # a local search of 2 s (a tenth of the limit), the whole solve 3 s
    r = solve(inst, time_limit=20.0, stop=MaxRuntime(3.0), callbacks=cb, workers=workers)
    assert r.best is not None and r.best.feasible
    if (workers if workers is not None else cpus) == 1:
        assert not made
        return
    (h, seed, budget, _), = made
    assert seed == LocalSearch(inst).seed + 1 and budget == pytest.approx(2.0)
    assert h._proc.exitcode is not None, "closed and reaped"
    assert h.best is not None, "nothing came back from it in 2 s"
    # its plans were offered: the answer is no costlier than its best nor
    # than anything reported
    assert r.best.cost <= h.best[0] + 1e-9 * h.best[0]
    assert r.best.cost <= min(incumbents) + 1e-9 * min(incumbents)
    # below 16 goals, no interlude: the local search runs in the helper
    # alone, beside the branch and bound, with the interlude's seed, for
    # what is left of the time limit (or until it stagnates)
    made.clear()
    monkeypatch.setattr(search, "LOCAL_PROBE_S", 1e-6)
    runs = []
    run = local.LocalSearch.run
    monkeypatch.setattr(local.LocalSearch, "run",
                        lambda self, *a, **kw: runs.append(1) or run(self, *a, **kw))
    small = Instance.build(random_scenario(15, 2, samples=150, window_minutes=(10.0, 25.0)))
    started = time.monotonic()
    r = solve(small, time_limit=2.0, workers=workers)
    if (workers if workers is not None else cpus) == 1:
        assert runs and not made
        return
    assert not runs
    (h, seed, budget, made_at), = made
    assert seed == LocalSearch(small).seed
    # made at the branch and bound's first look after the delay (when that
    # comes depends on the machine), with the time left then: no less than
    # what was left once it was made
    assert made_at - started >= search.LOCAL_BESIDE_AFTER_S
    assert 2.0 - (made_at - started) <= budget <= 2.0 - search.LOCAL_BESIDE_AFTER_S
    assert h._proc.exitcode is not None, "closed and reaped"
    assert h.best is not None, "nothing came back from it"
    assert r.best.cost <= h.best[0] + 1e-9 * h.best[0]
