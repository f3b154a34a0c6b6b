"""Iterated local search over action sequences (issue 10, point 1).

A plan is a list of coded actions ``(0, g)`` (pick) and ``(1, g)`` (place),
the branch and bound's own coding.  Every candidate is scored exactly on the
N samples with the same arithmetic as the branch and bound's ``_step`` and
``complete_cost`` (so the cost of a plan here is the cost the search would
give it, and ``planner.plan.evaluate`` agrees to rounding), under all the
constraints of section 4 and 5: capacity, each goal picked before placed,
payload goals delivered, ``must_attempt`` goals always placed, ``must_skip``
goals never touched, every placed goal at or above its minimum success.

Moves: remove a goal (its pick and place), insert a skipped goal (every pick
position, the place within a few positions after it), move one action to
another position, swap two goals placed within ``SWAP_NEAR`` of each other
(each takes the other's pick and place positions), relocate a goal (remove
and best reinsertion).  The
descent takes the first improving move in a seeded random order (the
relocations, the costliest scan, last) until none improves (a local
optimum); a perturbation then removes a few goals (1-3 at random, or half
the time a string of 3-5 goals placed one after the other, so that an
exchange of a few related goals for another can happen in one round),
relocates one at random, reinserts skipped goals greedily and descends
again; the new local optimum replaces the current one when it is
no costlier (or, now and then, anyway: a random walk), and the search goes
back to the best plan after a run of rounds without improvement.

Candidates known without a run to fail or to repeat are not made: moves
only where the plan stays valid; insertions only at pick positions from
which the goal can still meet its minimum success (the branch and bound's
success limits); relocations that keep the pick or the place where it was
(moves, tried in the same scan).

Incremental evaluation: the time vectors after every prefix of the current
plan are kept, so a candidate is run only from its first changed action;
a candidate is dropped as soon as the cost already final, plus the robot
distance of its actions still to come (known without the samples, so it is
counted before any time is computed), plus the skip cost of the goals it
never places (looked up by the goals it places, which each move passes
along) exceeds the cost to beat.

Everything random comes from one ``random.Random(seed)``: the same inputs
and the same number of rounds give the same plan.  The search stops at its
time budget, its round limit, after ``stagnation`` rounds without
improvement, or when the stopping criterion says so (asked about every
2 ms, with the progress of phase ``search``).
"""

from __future__ import annotations

import multiprocessing
import os
import random
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from ..plan import EPS, Instance
from .bnb import LegSums, _count_nonzero, success_limits
from .partner import as_search_child, signals_held
from .stop import Clock, Progress, StoppingCriterion

_maximum = np.maximum

Coded = tuple[int, int]

INSERT_WINDOW = 6  # a place is inserted at most this many actions after its pick
CHECK_EVERY = 32  # evaluations between two looks at the stopping criterion and clock
SWAP_NEAR = 4  # a goal's actions are swapped with those of the next this many goals placed
LIMIT_SLACK = 1e-6  # s: the success limits that skip insertions are widened by this


@dataclass
class LocalResult:
    actions: Optional[list[Coded]]  # best plan found (None: no feasible plan found)
    cost: float  # its cost (inf when none)
    improvements: list[tuple[float, float]] = field(default_factory=list)  # (elapsed s, cost)
    rounds: int = 0
    evaluations: int = 0
    elapsed_s: float = 0.0
    stopped_by: Optional[str] = None  # "time", "stop", "rounds", "stagnation"


class _Stopped(Exception):
    pass


class LocalSearch:
    @staticmethod
    def default_seed(inst: Instance) -> int:
        """The scenario's simulation seed: the same inputs, the same search."""
        return int(getattr(inst.scenario.simulation, "seed", 0))

    def __init__(self, inst: Instance, *, seed: Optional[int] = None):
        self.inst = inst
        G = inst.n_goals
        self.G, self.N = G, inst.n_samples
        self.dist = inst.world.dist
        self.il = [int(x) for x in inst.item_loc]
        self.de = [int(x) for x in inst.dest]
        self.avail = inst.avail.tolist()
        # every time is at least the start time: an earlier item never waits
        self.avail_wait = [a > inst.start_time for a in self.avail]
        self.dl = self.dist.tolist()
        self.tmin = inst.t_min.tolist()
        self.tmax = inst.t_max.tolist()
        self.skipc = inst.skip_cost.tolist()
        self.rw = inst.robot_weight.tolist()
        self.ms = (inst.min_success - EPS).tolist()
        self.must = inst.must_attempt.tolist()
        self.mskip = inst.must_skip.tolist()
        self.payload = inst.in_payload.tolist()
        self.cap = inst.capacity
        skip = inst.must_skip
        self.base = float(inst.skip_cost[skip].sum())
        self.allowed = [g for g in range(G) if not skip[g]]
        self.required = [g for g in range(G) if self.must[g] or self.payload[g]]
        if seed is None:
            seed = self.default_seed(inst)
        self.seed = seed
        self.rng = random.Random(seed)
        self.t0 = np.full(self.N, inst.start_time)
        self.evaluations = 0
        self._skips: dict[int, float] = {}  # _skipped's
        # Q_open[loc, g]: in each sample, the latest time at loc from which g
        # can still be picked and delivered in time (success_limits, widened
        # by LIMIT_SLACK s so that rounding never makes it tighter than the
        # exact run); need[g]: the fewest samples in time that meet g's
        # minimum success (a P below ms fails: count < ms * N)
        self.Q_open = success_limits(inst)[:, G:] + LIMIT_SLACK
        self.need = [int(np.ceil(m * self.N - 1e-9)) if m > 0 else 0 for m in self.ms]
        # for _steps: each leg with its action's time added, as one array
        # per pair (LegSums: the branch and bound's order of operations),
        # and per goal what its pick (a waited-for item's pick ends at its
        # time plus pick_s) and its place need
        self._legs = LegSums(inst)
        self._pick = [(self.il[g], self.avail_wait[g], float(inst.avail[g] + inst.pick_s))
                      for g in range(G)]
        self._place = [(self.de[g], self.tmin[g], self.tmax[g], self.ms[g], self.skipc[g])
                       for g in range(G)]

    # ------------------------------------------------------------------
    # validity and exact cost

    def valid(self, seq: Sequence[Coded], complete: bool = True) -> bool:
        """Section 4's rules and the constraints that do not need the samples
        (``complete=False``: a part of a plan, whose load need not end empty
        and which need not place the required goals yet)."""
        picked = [bool(p) for p in self.payload]
        placed = [False] * self.G
        load = sum(picked)
        for kind, g in seq:
            if self.mskip[g]:
                return False
            if kind == 0:
                if picked[g]:
                    return False
                picked[g] = True
                load += 1
                if load > self.cap:
                    return False
            else:
                if not picked[g] or placed[g]:
                    return False
                placed[g] = True
                load -= 1
        if not complete:
            return True
        if load:
            return False
        return all(placed[g] for g in self.required)

    def _final(self, acc: float, seq: Sequence[Coded]) -> float:
        """The branch and bound's ``complete_cost`` of a complete plan."""
        return acc + self.base + self._skipped(self._mask(seq))

    def states(self, seq: Sequence[Coded], start: int = 0, prefix=None):
        """(loc, t, acc) before the first action and after each action; None
        when a placed goal misses its minimum success."""
        out = list(prefix[: start + 1]) if prefix is not None else [(self.inst.start, self.t0, 0.0)]
        loc, t, acc = out[start]
        acts = seq[start:]
        if self._run(loc, t, acc, acts, self._robot(loc, acts), out=out) is None:
            return None
        return out

    def _robot(self, loc: int, actions: Sequence[Coded]) -> list[float]:
        """Each action's robot cost (``robot_weight`` times the distance of
        its leg), from loc: known without the samples."""
        il, de, rw, dl = self.il, self.de, self.rw, self.dl
        out = []
        for kind, g in actions:
            y = il[g] if kind == 0 else de[g]
            out.append(rw[g] * dl[loc][y])
            loc = y
        return out

    def _run(self, loc, t, acc, actions, robot: list[float], rest: float = 0.0,
             above: float = np.inf, out: Optional[list] = None) -> Optional[float]:
        """The accrued cost after the actions, run from (loc, t, acc) (robot:
        their ``_robot`` costs); None where a placed goal misses its minimum
        success, or as soon as that cost, plus the robot costs still to
        come, plus ``rest`` is above ``above`` (every term only grows).
        ``out`` gets (loc, t, acc) after each action.  The branch and bound's
        _step, operation for operation (one new array, the rest in place; a
        wait for an item available no later than the start is no operation,
        and skipped), on one array per pair of locations, the leg with its
        action's time added (LegSums), and each goal's numbers as Python
        values; one loop, not a generator (whose resume per action was a
        tenth of the local search's time)."""
        ahead = sum(robot)
        if acc + ahead + rest > above:
            return None
        pick, place, N = self._pick, self._place, self.N
        picks, places, legs = self._legs.picks, self._legs.places, self._legs
        k = 0
        for kind, g in actions:
            d = robot[k]
            k += 1
            if kind == 0:
                loc2, wait, av = pick[g]
                x = picks.get((loc, loc2))
                t = t + (x if x is not None else legs.pick(loc, loc2))
                if wait:
                    _maximum(t, av, out=t)
                acc = acc + d
            else:
                loc2, lo, hi, ms, sc = place[g]
                x = places.get((loc, loc2))
                t = t + (x if x is not None else legs.place(loc, loc2))
                _maximum(t, lo, out=t)
                P = _count_nonzero(t <= hi) / N
                if P < ms:
                    return None
                acc = acc + sc * (1.0 - P) + d
            loc = loc2
            if out is not None:
                out.append((loc, t, acc))
            ahead -= d
            if acc + (ahead if ahead > 0.0 else 0.0) + rest > above:
                return None
        return acc

    def cost(self, seq: Sequence[Coded]) -> Optional[float]:
        """Exact cost of a plan (None: not valid or not feasible)."""
        if not self.valid(seq):
            return None
        st = self.states(seq)
        if st is None:
            return None
        return self._final(st[-1][2], seq)

    # ------------------------------------------------------------------
    # the search

    def run(self, initial: Sequence[Sequence[Coded]] = (), *, time_limit: Optional[float] = None,
            stop: Optional[StoppingCriterion] = None, max_rounds: Optional[int] = None,
            stagnation: Optional[int] = None,
            on_improve: Optional[Callable[[float, list[Coded], float], None]] = None,
            clock: Optional[Clock] = None, progress_every: float = 0.25,
            on_progress: Optional[Callable[[float, float], None]] = None) -> LocalResult:
        """Improve the best of ``initial`` (and of the empty plan).  Calls
        ``on_improve(cost, actions, elapsed)`` at each new best plan and
        ``on_progress(cost, elapsed)`` at least every ``progress_every`` s."""
        clock = clock or Clock()
        t_start = clock.elapsed()
        res = LocalResult(None, np.inf)
        self.evaluations = 0
        self._clock, self._stop, self._deadline = clock, stop, (
            None if time_limit is None else t_start + time_limit)
        self._next_check = 0
        self._best_cost = np.inf
        self._on_progress, self._progress_every = on_progress, progress_every
        self._last_report = clock.elapsed()

        best_seq: Optional[list[Coded]] = None
        best_cost = np.inf
        for seq in [[]] + [list(s) for s in initial]:
            c = self.cost(seq)
            if c is not None and c < best_cost - 1e-12:
                best_seq, best_cost = seq, c
        stopped = None
        if best_seq is None:
            try:
                best_seq, best_cost = self._repair()
            except _Stopped as e:  # the budget ran out while looking for a start
                stopped = str(e)
        if best_seq is None:
            res.elapsed_s = clock.elapsed() - t_start
            res.stopped_by = stopped or "infeasible start"
            return res

        def improved(c: float, seq: list[Coded]) -> None:
            self._best_cost = c
            res.improvements.append((clock.elapsed() - t_start, c))
            if on_improve is not None:
                on_improve(c, list(seq), clock.elapsed())

        improved(best_cost, best_seq)
        cur, cur_cost = list(best_seq), best_cost
        since = 0
        try:
            cur, cur_cost = self._descend(cur, cur_cost)
            if cur_cost < best_cost - 1e-12:
                best_seq, best_cost = list(cur), cur_cost
                improved(best_cost, best_seq)
            while True:
                if max_rounds is not None and res.rounds >= max_rounds:
                    res.stopped_by = "rounds"
                    break
                if stagnation is not None and since >= stagnation:
                    res.stopped_by = "stagnation"
                    break
                res.rounds += 1
                cand = self._perturb(cur)
                c = self.cost(cand)
                if c is None:
                    since += 1
                    continue
                cand, c = self._descend(cand, c)
                if c < best_cost - 1e-12:
                    best_seq, best_cost = list(cand), c
                    improved(best_cost, best_seq)
                    since = 0
                else:
                    since += 1
                if c <= cur_cost + 1e-12 or self.rng.random() < 0.05:
                    cur, cur_cost = cand, c
                if since and since % 20 == 0:
                    cur, cur_cost = list(best_seq), best_cost
        except _Stopped as e:
            res.stopped_by = str(e)
        res.actions, res.cost = best_seq, best_cost
        res.evaluations = self.evaluations
        res.elapsed_s = clock.elapsed() - t_start
        return res

    def _tick(self) -> None:
        self.evaluations += 1
        if self.evaluations < self._next_check:
            return
        self._next_check = self.evaluations + CHECK_EVERY
        el = self._clock.elapsed()
        if self._deadline is not None and el >= self._deadline:
            raise _Stopped("time")
        inc = None if not np.isfinite(self._best_cost) else float(self._best_cost)
        if self._on_progress is not None and el - self._last_report >= self._progress_every:
            self._last_report = el
            self._on_progress(inc, el)
        if self._stop is not None and self._stop(Progress(
                nodes=0, elapsed_s=el, incumbent=inc, lower_bound=0.0, open_nodes=0)):
            raise _Stopped("stop")

    def _repair(self) -> tuple[Optional[list[Coded]], float]:
        """A feasible plan when no start is: the required goals (must-attempt
        and payload) inserted one by one, each at its cheapest feasible
        position, in every order of them (up to 120 orders)."""
        import itertools

        best: tuple[Optional[list[Coded]], float] = (None, np.inf)
        for order in itertools.islice(itertools.permutations(self.required), 120):
            plan: list[Coded] = []
            for g in order:
                choice = None
                for cand in self._insertions(plan, g, window=len(plan) + 1):
                    self._tick()
                    if not self.valid(cand, complete=False):
                        continue
                    st = self.states(cand)
                    if st is not None and (choice is None or st[-1][2] < choice[1]):
                        choice = (cand, st[-1][2])
                if choice is None:
                    break
                plan = choice[0]
            else:
                c = self.cost(plan)
                if c is not None and c < best[1]:
                    best = (plan, c)
        return best

    # ------------------------------------------------------------------
    def _loads(self, seq: Sequence[Coded]) -> list[int]:
        load = sum(self.payload)
        out = [load]
        for kind, _ in seq:
            load += 1 if kind == 0 else -1
            out.append(load)
        return out

    def _insertions(self, seq: list[Coded], g: int, window: int = INSERT_WINDOW, states=None,
                    besides: Optional[tuple[int, int]] = None):
        """Every way to insert goal g (not in seq) with its place at most
        ``window`` actions after its pick, within the capacity.

        ``states`` (seq's, from ``states``): then no pick position is tried
        where g would miss its minimum success even if delivered straight
        from there (the branch and bound's success limits, along the fastest
        legs: whatever comes between its pick and place only delays it), so
        every insertion left out is one that would fail.  ``besides`` (i, j):
        none with the pick at i or the place at j (indices in the result)."""
        loads = self._loads(seq)  # the payload counts as carried from the start
        if self.payload[g]:  # carried until its place at j
            for j in range(len(seq) + 1):
                if loads[j] > self.cap:
                    break
                yield seq[:j] + [(1, g)] + seq[j:]
            return
        L = len(seq)
        Q, need = self.Q_open, self.need[g]
        p0, q0 = besides if besides is not None else (-1, -1)
        for i in range(L + 1):
            if loads[i] >= self.cap or i == p0:
                continue
            if states is not None and need:
                loc, t, _ = states[i]
                if _count_nonzero(t <= Q[loc, g]) < need:
                    continue
            for j in range(i, min(L, i + window) + 1):
                if j > i and loads[j] >= self.cap:
                    break
                if j + 1 != q0:  # the place lands at j + 1
                    yield seq[:i] + [(0, g)] + seq[i:j] + [(1, g)] + seq[j:]

    def _move_targets(self, cur: list[Coded], a: int, loads: list[int]) -> list[int]:
        """The positions b (in cur without its action a) where that action
        can go with a valid plan as the result, ascending (b == a, cur
        itself, left out): a pick stays before its place, a place after its
        pick, and where the move carries the goal longer (a pick earlier, a
        place later) the load it adds stays within the capacity
        (``loads[i]``: the load before cur[i])."""
        kind, g = cur[a]
        L, cap = len(cur), self.cap
        if kind == 0:
            j = next(i for i in range(a + 1, L) if cur[i] == (1, g))  # its place
            out = []
            # earlier: the load before cur[b..a] grows by one
            top = loads[a]
            for b in range(a - 1, -1, -1):
                top = max(top, loads[b])
                if top >= cap:
                    break
                out.append(b)
            out.reverse()
            return out + list(range(a + 1, j))  # later: before its place (at j - 1 in rest)
        i = -1 if self.payload[g] else next(i for i in range(a) if cur[i] == (0, g))  # its pick
        out = list(range(i + 1, a))  # earlier: after its pick
        # later: after cur[b], the load after cur[a + 1 .. b] grows by one
        top = -1
        for b in range(a + 1, L):
            top = max(top, loads[b + 1])
            if top >= cap:
                break
            out.append(b)
        return out

    def _skipped(self, placed: int) -> float:
        """The skip costs of the allowed goals not in the mask ``placed``
        (in goal order: the branch and bound's complete_cost sum)."""
        v = self._skips.get(placed)
        if v is None:
            v = self._skips[placed] = float(sum(self.skipc[g] for g in self.allowed
                                                if not placed >> g & 1))
        return v

    @staticmethod
    def _mask(seq: Sequence[Coded]) -> int:
        """The goals placed in seq, as a bit mask."""
        m = 0
        for k, g in seq:
            if k == 1:
                m |= 1 << g
        return m

    def _try(self, cur: list[Coded], prefix, cand: list[Coded], limit: float,
             placed: int) -> Optional[float]:
        """Exact cost of cand if it is feasible and below limit (else None),
        run from its first action that differs from cur (``placed``: the
        goals cand places, ``_mask``).  cand must be valid (every move builds
        valid plans only)."""
        self._tick()
        p = 0
        m = min(len(cur), len(cand))
        while p < m and cur[p] == cand[p]:
            p += 1
        skipped = self._skipped(placed)
        rest = self.base + skipped
        if rest > limit:
            return None
        loc, t, acc = prefix[p]
        # the robot distance still to come is known without the samples:
        # costed first, a candidate too long to win is dropped before any
        # time is computed (with a margin far above rounding, so that no
        # candidate the exact check would keep is dropped)
        acts = cand[p:]
        acc = self._run(loc, t, acc, acts, self._robot(loc, acts), rest,
                        limit + 1e-9 * max(1.0, abs(limit)))
        if acc is None:
            return None
        c = acc + self.base + skipped  # complete_cost's sum, to the last bit
        return c if c < limit else None

    def _neighbours(self, cur: list[Coded], prefix):
        """All moves of the neighbourhood, in a random order of kinds and
        goals, each as (candidate, base, placed): base None, or a plan and
        its states (``states``) the candidate is to be run from instead of
        cur (it shares a longer prefix with the candidate); placed: the
        goals the candidate places (``_mask``)."""
        rng = self.rng
        placed = [g for k, g in cur if k == 1]
        inplan = set(placed)
        mask = self._mask(cur)
        optional = [g for g in placed if not self.must[g] and not self.payload[g]]
        skipped = [g for g in self.allowed if g not in inplan]
        loads = self._loads(cur)
        kinds = ["remove", "insert", "move", "swap"]
        rng.shuffle(kinds)
        kinds.append("relocate")  # the costliest scan last
        for kind in kinds:
            if kind == "remove":
                gs = optional[:]
                rng.shuffle(gs)
                for g in gs:
                    yield [a for a in cur if a[1] != g], None, mask & ~(1 << g)
            elif kind == "insert":
                gs = skipped[:]
                rng.shuffle(gs)
                for g in gs:
                    for cand in self._insertions(cur, g, states=prefix):
                        yield cand, None, mask | 1 << g
            elif kind == "relocate":
                gs = placed[:]
                rng.shuffle(gs)
                for g in gs:
                    if self.payload[g]:
                        continue  # its place alone: every relocation is a move (tried above)
                    rest = [a for a in cur if a[1] != g]
                    # run from the states of the plan without g: a candidate
                    # then starts at its pick, not at g's old pick
                    p0 = next(i for i, a in enumerate(cur) if a[1] == g)
                    q0 = next(i for i in range(p0 + 1, len(cur)) if cur[i][1] == g)
                    base = (rest, self.states(rest, p0, prefix))
                    if base[1] is None:  # without g a later goal fails: from cur
                        base = None
                    # a relocation that keeps the pick or the place where it
                    # was is a move of the other action, tried in this scan
                    for cand in self._insertions(rest, g, states=base and base[1],
                                                 besides=(p0, q0)):
                        yield cand, base, mask
            elif kind == "swap":
                # two goals placed near each other trade places: each takes
                # the other's pick and place positions (the loads, and so
                # validity, are unchanged); as two relocations it can need a
                # worse plan in between, which a descent never takes.  Near:
                # 20-goal rows, 288 runs of 5 s, within 1 % of the best known
                # in 202 against 163 without swaps; all pairs: no better
                # than none (each scan costs more); docs/model.md, section 6
                gs = [g for g in placed if not self.payload[g]]
                pairs = [(a, b) for i, a in enumerate(gs) for b in gs[i + 1:i + 1 + SWAP_NEAR]]
                rng.shuffle(pairs)
                for a, b in pairs:
                    yield [(k, b if g == a else a if g == b else g) for k, g in cur], None, mask
            else:
                L = len(cur)
                pos = list(range(L))
                rng.shuffle(pos)
                for a in pos:
                    act = cur[a]
                    rest = cur[:a] + cur[a + 1:]
                    for b in self._move_targets(cur, a, loads):
                        yield rest[:b] + [act] + rest[b:], None, mask

    def _descend(self, cur: list[Coded], cost: float) -> tuple[list[Coded], float]:
        """First improvement until no move improves."""
        prefix = self.states(cur)
        while True:
            for cand, base, placed in self._neighbours(cur, prefix):
                c = self._try(*(base or (cur, prefix)), cand, cost - 1e-9 * max(1.0, abs(cost)),
                              placed)
                if c is not None:
                    p = 0
                    while p < min(len(cur), len(cand)) and cur[p] == cand[p]:
                        p += 1
                    cur, cost = cand, c
                    prefix = self.states(cur, p, prefix)
                    break
            else:
                return cur, cost

    def _perturb(self, cur: list[Coded]) -> list[Coded]:
        rng = self.rng
        seq = list(cur)
        optional = [g for k, g in seq if k == 1 and not self.must[g] and not self.payload[g]]
        k = rng.randint(1, 3) if optional else 0
        if optional and rng.random() < 0.5:
            # a string: goals placed one after the other (related by time
            # and place), so that a compound exchange can happen in one go
            # (normal-20-3: out of a basin 9.4 % above the best known, two
            # neighbouring goals out and one other in; twelve 20-goal rows,
            # RNG seeds 0-7, 5 s each: within 1 % of the best known in 75 of
            # 96 runs, against 58 with random removals only)
            a = rng.randrange(len(optional))
            k = min(k + 2, len(optional))
            lo = max(0, min(a - rng.randrange(k), len(optional) - k))
            optional = optional[lo:lo + k] + optional[:lo] + optional[lo + k:]
        else:
            rng.shuffle(optional)
        for g in optional[:k]:
            seq = [a for a in seq if a[1] != g]
        placed = [g for kk, g in seq if kk == 1]
        if placed and rng.random() < 0.7:
            g = rng.choice(placed)
            rest = [a for a in seq if a[1] != g]
            opts = list(self._insertions(rest, g, window=3))
            if opts:
                seq = rng.choice(opts)
        # greedy reinsertion of skipped goals (random order), best position each
        inplan = {g for kk, g in seq if kk == 1}
        skipped = [g for g in self.allowed if g not in inplan and g not in optional[:k]]
        rng.shuffle(skipped)
        cost = self.cost(seq)
        if cost is None:
            return seq
        for g in skipped:
            prefix = self.states(seq)
            placed = self._mask(seq) | 1 << g
            best = None
            for cand in self._insertions(seq, g, states=prefix):
                c = self._try(seq, prefix, cand, cost if best is None else best[1], placed)
                if c is not None:
                    best = (cand, c)
            if best is not None:
                seq, cost = best
        return seq


class Helper:
    """A second local search in a forked process, with another seed, beside
    the caller's (issue 10: the machine's second core, which the caller's
    search leaves idle): every plan it improves to comes back through a pipe
    (``poll``).  It stops at its budget, at its stagnation, when ``close``
    ends it, or when its parent is gone (a parent killed outright leaves no
    search running past the next evaluations).  Ctrl-C is the parent's to
    handle: the helper ignores it, and ``close`` ends it."""

    def __init__(self, inst: Instance, initial: Sequence[Sequence[Coded]], *, seed: int,
                 time_limit: Optional[float], stagnation: Optional[int]):
        ctx = multiprocessing.get_context("fork")
        self._recv, send = ctx.Pipe(duplex=False)
        self.best: Optional[tuple[float, list[Coded]]] = None  # (cost, actions)
        self.done = False
        args = (inst, [list(a) for a in initial], seed, time_limit, stagnation, send,
                self._recv, os.getpid())
        self._proc = ctx.Process(target=_helper_main, args=args, daemon=True)
        # (a Ctrl-C that came while it forked is raised here, and ends it too)
        try:
            try:
                with signals_held():
                    self._proc.start()
            finally:
                send.close()
        except BaseException:
            self.close()
            raise

    @property
    def pid(self) -> Optional[int]:
        return self._proc.pid

    def poll(self) -> list[tuple[float, list[Coded]]]:
        """The improvements sent since the last call, in order."""
        out: list[tuple[float, list[Coded]]] = []
        try:
            while not self.done and self._recv.poll():
                msg = self._recv.recv()
                if msg is None:
                    self.done = True
                    break
                out.append(msg)
                if self.best is None or msg[0] < self.best[0]:
                    self.best = msg
        except (EOFError, OSError):  # it died: what came before stays
            self.done = True
        return out

    def close(self) -> list[tuple[float, list[Coded]]]:
        """End it (the improvements still in the pipe are read first): it
        has nothing to clean up, so it is killed outright."""
        out = self.poll() if not self._recv.closed else []
        if self._proc.pid is not None:
            if self._proc.exitcode is None:
                self._proc.kill()
            self._proc.join()
        self._recv.close()
        return out


class _ParentGone:
    """A stopping criterion: the process that started this one is gone."""

    def __init__(self, parent: int):
        self.parent = parent

    def __call__(self, progress: Progress) -> bool:
        return os.getppid() != self.parent


def _helper_main(inst, initial, seed, time_limit, stagnation, conn, theirs, parent) -> None:
    as_search_child()
    # the parent's end closed here: with the parent gone, a send fails
    # (EPIPE) instead of waiting for a reader that no longer exists
    theirs.close()
    try:
        LocalSearch(inst, seed=seed).run(
            initial, time_limit=time_limit, stagnation=stagnation, stop=_ParentGone(parent),
            on_improve=lambda cost, actions, elapsed: conn.send((float(cost), actions)))
        conn.send(None)
    except (BrokenPipeError, OSError):  # the parent closed its end
        pass
    finally:
        conn.close()


def local_search(inst: Instance, initial: Sequence[Sequence[Coded]] = (), **kw) -> LocalResult:
    """Run :class:`LocalSearch` with the scenario's seed (see ``LocalSearch.run``)."""
    seed = kw.pop("seed", None)
    return LocalSearch(inst, seed=seed).run(initial, **kw)
