"""Best-first branch and bound over action sequences (paper Alg. 1, model section 6).

A node is a partial action sequence: where the robot stands, which goals are
picked and placed, the time in every sample, and the cost that is already
final (human cost of placed goals, robot legs driven so far).  Every node
whose load is empty is itself a complete plan (the rest skipped), so an
incumbent exists from the first step.

Exactness-preserving pruning:

* the lower bound: final costs so far, plus for every open goal the cheaper
  of skipping it and attempting it with the success it would have if the
  robot went for it straight away along the fastest chain of legs of each
  sample, each stop on the way costing the shorter of a pick and a place
  (``leg_bounds``; time only grows, so no plan does better), and the least
  robot distance its legs can have;
* failed goals: a child whose placed goal misses its ``min_success``, or
  whose carried or required goal cannot reach it any more, is dropped;
* dominance: two nodes at the same location with the same picked and placed
  goals (and, while the band is collected, the same placement order), where
  one is no later in every sample and no costlier, make the other redundant.
"""

from __future__ import annotations

import heapq
import os
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from ..plan import EPS, Evaluation, Instance, evaluate
from . import dpbound
from .partner import STATUS_EVERY_S, Partner
from .stop import (
    AnyOf,
    Callbacks,
    Cancelled,
    Clock,
    MaxNodes,
    Progress,
    SolveResult,
    Status,
    StoppingCriterion,
)

REPORT_EVERY_S = 0.25  # progress reports: at least twice a second
STOP_EVERY = 16  # expansions between two looks at the stopping criteria
DIVE_EVERY = 200  # best-first expansions between two dives for incumbents
POLL_IDLE_S = 0.02  # a parent done with its half waits this long for its partner's word
PARTNER_MEMORY_SHARE = 0.5  # with a partner each keeps within this share of the memory limit
DOMINANCE_LIST = 24  # entries kept per dominance key (more: no check; still exact)
MAX_OPEN_BYTES = 5 * 2**28  # nodes' sample times: shed open nodes beyond this (1.25 GiB)
SHED_TO = 0.6  # shedding at the memory limit goes down to this share of it
DP_SHARE = 0.5  # the DP bound is kept when its root value is this share of the incumbent
DP_AFTER_NODES = 2000  # a search still running after this many expansions builds the DP bound
DP_NODES_PER_S = 5000  # expansions a second, to weigh the table's build time in expansions
FULL_TABLE_BYTES = 256 * 2**20  # at most this much for the full-load rows (see _full_rows)
FULL_EPS = 1e-7  # s: the full-load rows are widened by this (never tighter than exact)
STOP_EPS = 1e-6  # s: a stop on a chain of legs counts this much less than a pick or a place
SH_CACHE = 200_000  # states whose shares are kept (at most about 90 MiB at 8 locations)
LEG_SUMS_BYTES = 64 * 2**20  # legs with an action's time added that LegSums keeps, per kind
COMPACT_FROM = 256 * 2**20  # beyond this many bytes of times, open nodes keep 16-bit copies (_pack)
_min, _max = np.minimum.reduce, np.maximum.reduce
try:  # np.count_nonzero(a) without its Python wrapper (the same C function; the
    # bound and the local search call it for every goal of every candidate)
    from numpy._core.multiarray import count_nonzero as _count_nonzero
except ImportError:  # pragma: no cover - another numpy layout
    _count_nonzero = np.count_nonzero
QUANT_STEPS = 65535.0  # a compact copy's points from a node's least to its greatest time, less one


class _Node:
    # t: the exact (float64) sample times, kept by the root and by expanded
    # nodes while some child of theirs is open (``pending``: children are
    # rebuilt from them); every other node keeps only tq, its times rounded
    # to 16 bits (_pack), and tmin/tmax (exact), and gets t back from its
    # ancestors' when needed (_exact_t).  settled: no longer open
    __slots__ = ("loc", "picked", "placed", "load", "t", "accrued", "parent",
                 "action", "order", "bound", "depth", "dead", "expanded", "dive",
                 "tq", "tmin", "tmax", "pending", "settled", "in_dom")

    def __init__(self, loc, picked, placed, load, t, accrued, parent, action, order, bound, depth,
                 tmin=None, tmax=None):
        self.loc = loc
        self.picked = picked
        self.placed = placed
        self.load = load
        self.t = t
        self.accrued = accrued
        self.parent = parent
        self.action = action
        self.order = order
        self.bound = bound
        self.depth = depth
        self.dead = False
        self.expanded = False
        self.dive = False
        self.tq = None
        self.pending = 0
        self.settled = False
        self.in_dom = False  # an entry of a dominance list (its times are compared)
        if tmin is not None:
            self.tmin, self.tmax = tmin, tmax
        elif t is not None:
            self.tmin = float(t.min())
            self.tmax = float(t.max())

    def actions(self) -> list[tuple[int, int]]:
        out = []
        n = self
        while n is not None and n.action is not None:
            out.append(n.action)
            n = n.parent
        out.reverse()
        return out


@dataclass
class _Band:
    """Cheapest complete plan per attempted order, within the band."""

    band: float
    limit: int

    def __post_init__(self) -> None:
        self.plans: dict[tuple[int, ...], tuple[float, _Node]] = {}
        self._kth: Optional[float] = None

    def offer(self, order: tuple[int, ...], cost: float, node: _Node) -> None:
        old = self.plans.get(order)
        if old is None or cost < old[0] - 1e-12:
            self.plans[order] = (cost, node)
            if len(self.plans) > 2 * self.limit:
                self._trim()

    def _trim(self) -> None:
        kept = sorted(self.plans.items(), key=lambda kv: (kv[1][0], kv[0]))[: self.limit]
        self.plans = dict(kept)
        self._kth = kept[-1][1][0]

    def threshold(self, incumbent: float) -> float:
        th = (1.0 + self.band) * incumbent
        if self._kth is not None and len(self.plans) >= self.limit:
            th = min(th, self._kth)
        return th

    def final(self, optimum: float) -> list[tuple[float, _Node]]:
        lim = (1.0 + self.band) * optimum + 1e-9
        items = sorted(((c, o, n) for o, (c, n) in self.plans.items() if c <= lim),
                       key=lambda x: (x[0], x[1]))
        return [(c, n) for c, _, n in items[: self.limit]]


def leg_bounds(inst: Instance, stops: bool = True) -> np.ndarray:
    """L[a, b, s]: no sequence of the robot's actions takes it from a to b
    in sample s in less time than this (from the end of the action at a to
    its arrival at b).

    The robot drives only between the locations of consecutive actions, on
    each leg's one route (``T``), and every action takes at least the
    shorter of ``pick_s`` and ``place_s`` (waits only add).  So between the
    instance's locations L is the fastest chain of legs in which every
    location it stops at on the way adds that time (less STOP_EPS, so that
    no rounding makes it tighter than exact); between other locations, and
    with ``stops`` False, it is ``T_lb``, the fastest chain of legs.  On
    the random instances a leg's time in a sample is above T_lb in 30 % of
    the cases (by 83 s where it is; 24.6 s a leg on average): a faster
    chain through other locations; with stops of 50 s, L is 12.5 s a leg
    above T_lb on average (half of that, 10 % of a leg)."""
    L = inst.world.T_lb
    if not stops:
        return L
    ix = np.array(sorted({int(inst.start), *inst.item_loc.tolist(), *inst.dest.tolist()}))
    sub = inst.world.T[np.ix_(ix, ix)]  # a copy: (m, m, N)
    stop = max(0.0, min(inst.pick_s, inst.place_s) - STOP_EPS)
    for k in range(len(ix)):
        np.minimum(sub, (sub[:, k:k + 1, :] + stop) + sub[k:k + 1, :, :], out=sub)
    L = L.copy()
    L[np.ix_(ix, ix)] = sub
    return L


class LegSums:
    """A move and the action after it in one addition: ``T[a, b] + pick_s``
    and ``T[a, b] + place_s`` in every sample.  Section 4's rules then run as
    pick ``t = max(t + (T[a, b] + pick_s), available_at + pick_s)`` and place
    ``t = max(t + (T[a, b] + place_s), t_min)``, which equal ``max(t + T,
    available_at) + pick_s`` and ``max(t + T + place_s, t_min)`` up to
    rounding (max commutes with adding a constant), with one array
    operation fewer per action.  The branch and bound and the local search
    both use this order, so that their times, successes and costs are the
    same to the last bit (``planner.plan.simulate`` keeps the rules' own
    order, as section 4 states them: it agrees to rounding).  A pair's sum
    is kept once made (``picks``, ``places``: callers on a hot path look
    there first), up to LEG_SUMS_BYTES of them per kind, then made at each
    use: the same values.  A wait for an item available no later than the
    start is no operation (every time is at least the start's, and rounding
    is monotone), so callers may skip it."""

    def __init__(self, inst: Instance):
        self.T = inst.world.T
        self.pick_s, self.place_s = inst.pick_s, inst.place_s
        self.picks: dict[tuple[int, int], np.ndarray] = {}
        self.places: dict[tuple[int, int], np.ndarray] = {}
        self.room = LEG_SUMS_BYTES // (8 * max(1, inst.n_samples))  # pairs kept per kind

    def pick(self, a: int, b: int) -> np.ndarray:
        return self._sum(self.picks, a, b, self.pick_s)

    def place(self, a: int, b: int) -> np.ndarray:
        return self._sum(self.places, a, b, self.place_s)

    def _sum(self, kept: dict, a: int, b: int, action_s: float) -> np.ndarray:
        x = kept.get((a, b))
        if x is None:
            x = self.T[a, b] + action_s
            if len(kept) < self.room:
                kept[(a, b)] = x
        return x


def success_limits(inst: Instance, L: Optional[np.ndarray] = None) -> np.ndarray:
    """Q[c, row, s]: the latest time in sample s at which a robot standing
    at location c can still deliver a goal in time, along the fastest chain
    of legs with its stops (``leg_bounds``, or L) (rows 0..G-1: the goal is
    carried; G..2G-1: still to be picked); a success is only possible where
    t <= Q."""
    G, N = inst.n_goals, inst.n_samples
    if L is None:
        L = leg_bounds(inst)
    il, de = inst.item_loc, inst.dest
    D = inst.t_max[:, None] - inst.pick_s - inst.place_s - L[il, de]  # (G, N)
    avail_ok = inst.avail[:, None] <= D
    Q = np.empty((L.shape[0], 2 * G, N))
    for c in range(L.shape[0]):
        Q[c, :G] = inst.t_max[:, None] - inst.place_s - L[c, de]
        Q[c, G:] = np.where(avail_ok, D - L[c, il], -np.inf)
    return Q


class BranchAndBound:
    def __init__(self, inst: Instance, max_open_bytes: int = MAX_OPEN_BYTES,
                 compact_from: int = COMPACT_FROM, stops: bool = True):
        self.inst = inst
        self.max_open_bytes = max_open_bytes
        self.compact_from = compact_from
        G = inst.n_goals
        self.G = G
        self.N = inst.n_samples
        w = inst.world
        dist = w.dist
        il, de = inst.item_loc, inst.dest
        # stops False: the fastest chains of legs without the stops' times
        # (T_lb), as before they counted (tests/planner/test_bnb_memory.py)
        self.L = leg_bounds(inst, stops)
        self.Q = success_limits(inst, self.L)
        self.Qmin = self.Q.min(axis=2).tolist()
        self.Qmax = self.Q.max(axis=2).tolist()
        skip = inst.must_skip
        act_items = [(g, int(il[g])) for g in range(G) if not skip[g] and not inst.in_payload[g]]
        act_dests = [(g, int(de[g])) for g in range(G) if not skip[g]]

        def static_lb(target: int, g: int) -> float:
            locs = [l for h, l in act_items if h != g] + [l for h, l in act_dests if h != g]
            return min((float(dist[l, target]) for l in locs), default=np.inf)

        spick = np.array([static_lb(int(il[g]), g) for g in range(G)])
        splace = np.array([static_lb(int(de[g]), g) for g in range(G)])
        # per-goal constants as plain Python lists: the per-node loops index
        # them one goal at a time, which lists do faster than numpy arrays
        # least robot distance of the legs still to come, by where the robot stands
        self.pick_lb = np.minimum(dist[:, il].T, spick[:, None]).tolist()  # [g][loc]
        self.place_lb_carried = np.minimum(dist[:, de].T, splace[:, None]).tolist()  # [g][loc]
        self.place_lb_open = np.minimum(dist[il, de], splace).tolist()  # [g]
        self.skipc = inst.skip_cost.tolist()
        self.avail_wait = (inst.avail > inst.start_time).tolist()
        self.avail_ps = (inst.avail + inst.pick_s).tolist()  # a waited-for item's pick ends then
        self.legs = LegSums(inst)
        self.leg_picks, self.leg_places = self.legs.picks, self.legs.places
        self.rw = inst.robot_weight.tolist()
        self.ms = (inst.min_success - EPS).tolist()
        self.must = inst.must_attempt.tolist()
        self.base = float(inst.skip_cost[skip].sum())  # must-skip goals always cost this
        self.allowed = [g for g in range(G) if not skip[g]]
        # the bound's goals by deadline: the first to fail come first, so
        # that a node to be pruned passes the cut early
        self.bound_order = sorted(self.allowed, key=lambda g: (inst.t_max[g], g))
        self.dist = dist
        self._shares_init(act_items, act_dests)
        # the dynamic-programming bound (dpbound.py): built by a search still
        # running after dp_after_nodes expansions (a count, not a time, so
        # that the same inputs give the same search), kept where it pays
        self.dp = None
        self.use_dp = True
        self.dp_after_nodes = DP_AFTER_NODES
        # the full-load bound (see _full_rows)
        self.use_full = True
        self.full_table: dict = {}
        self.full_bytes = 0
        self.full_D = None
        self.inv_n = 1.0 / self.N
        self.stats_dominated = 0
        self.stats_pruned = 0
        self.stats_open = self.stats_open_bytes = 0

    def _shares_init(self, act_items, act_dests) -> None:
        """Tables of the shared-location distance bound (see ``shares``).

        Where several goals have an action at the same location, the bound
        above gives each of them no distance (one of the others may come just
        before it).  But a location with open actions that is not where the
        robot stands must be driven into at least once, on a leg at least as
        long as its nearest other location with open actions, and that leg
        belongs to one of those actions, whose goal drives at no less than
        the least robot weight among them.  Dividing that least cost by the
        number k of open actions there gives each a share that no set of
        them can sum past.  An action's distance bound is the larger of the
        two; this stays admissible location by location: at a location of
        two or more goals the own bound is 0, and at a location of one
        action both bound the same leg."""
        G = self.G
        dist = self.dist
        locs = sorted({l for _, l in act_items} | {l for _, l in act_dests})
        item = {l: sum(1 << g for g, x in act_items if x == l) for l in locs}
        # a goal picked and placed at the same location enters it once for
        # both actions: its place is counted there only once it is picked
        self.same_loc = [False] * G
        for g, x in act_items:
            self.same_loc[g] = int(self.inst.dest[g]) == x
        dest = {l: sum(1 << g for g, x in act_dests if x == l and not self.same_loc[g])
                for l in locs}
        same = {l: sum(1 << g for g, x in act_items if x == l and self.same_loc[g]) for l in locs}
        # per location: (l, item mask, dest mask, least robot weight, other
        # locations nearest first as (distance into l, location))
        self.sh_table = [(l, item[l], dest[l] | same[l],
                          min(self.rw[g] for g in range(G) if (item[l] | dest[l]) >> g & 1),
                          sorted((float(dist[x, l]), x) for x in locs if x != l), same[l])
                         for l in locs]
        self.sh_m = dist.shape[0]
        self.sh_dist = dist.tolist()
        self.item_at = [int(x) for x in self.inst.item_loc]
        self.dest_at = [int(x) for x in self.inst.dest]
        self.use_shares = any((item[l] | dest[l]).bit_count() > 1 for l in locs)
        # shares by (loc, picked, placed): the same state is reached by many
        # orders (SH_CACHE entries at most, then no more are kept)
        self.sh_cache: dict = {}

    def shares(self, loc: int, picked: int, placed: int) -> list[float]:
        """Each open action's share of the least cost of driving into its
        location (0 where the robot stands), by location."""
        nopick, noplace = ~picked, ~placed
        k = [0] * self.sh_m
        open_ = []
        for row in self.sh_table:
            # a same-location goal counts once: its pick while open, else its place
            n = (row[1] & nopick).bit_count() + (row[2] & noplace & ~(row[5] & nopick)).bit_count()
            if n:
                k[row[0]] = n
                open_.append(row)
        out = [0.0] * self.sh_m
        into = self.sh_dist[loc]
        for l, _, _, w, near, _ in open_:
            if l == loc:
                continue
            d = into[l]
            for dl, x in near:
                if dl >= d:
                    break
                if k[x]:
                    d = dl
                    break
            out[l] = w * d / k[l]
        return out

    # ------------------------------------------------------------------
    def bound(self, loc: int, t: np.ndarray, picked: int, placed: int, accrued: float,
              tmin: Optional[float] = None, tmax: Optional[float] = None,
              cut: float = np.inf) -> Optional[float]:
        """Lower bound on every complete plan below the node, or None when no
        feasible plan is below it (tmin, tmax: t's least and greatest, if known).

        ``cut``: once the sum passes it, the sum so far is returned (every
        term is non-negative, so it is a lower bound too, and above cut: the
        caller prunes the node without the rest)."""
        # a goal's success bound is the share of samples with t <= its row of
        # Q[loc] (carried: row g, open: row G + g); counted only where the
        # row's least and greatest limits leave it open (else it is 1 or 0,
        # exactly: about half the rows on wide-window instances)
        if tmin is None:
            tmin, tmax = float(t.min()), float(t.max())
        qmin, qmax, Qloc = self.Qmin[loc], self.Qmax[loc], self.Q[loc]
        inv_n = self.inv_n
        G = self.G
        lb = accrued + self.base
        skipc, rw, ms, must = self.skipc, self.rw, self.ms, self.must
        if self.use_shares:
            key = (loc, picked, placed)
            sh = self.sh_cache.get(key)
            if sh is None:
                sh = self.shares(loc, picked, placed)
                if len(self.sh_cache) < SH_CACHE:
                    self.sh_cache[key] = sh
            il, de = self.item_at, self.dest_at
        full = None
        if self.use_full:
            carrying = picked & ~placed
            if carrying.bit_count() >= self.inst.capacity:
                # no goal can be picked before a carried one is placed
                full = self._full_rows(loc, carrying)
                if full is not None:
                    fQ, fmin, fmax = full
        for g in self.bound_order:
            if lb > cut:
                return lb
            carried = (picked >> g) & 1
            if carried and (placed >> g) & 1:
                continue
            if full is not None and not carried:
                # its pick comes after the place of a carried goal
                row, lo, hi = fQ[g], fmin[g], fmax[g]
            else:
                r = g if carried else G + g
                row, lo, hi = Qloc[r], qmin[r], qmax[r]
            if tmax <= lo:
                p = 1.0
            elif tmin > hi:
                p = 0.0
            else:
                p = _count_nonzero(t <= row) * inv_n
            if carried:
                if p < ms[g]:
                    return None
                d = rw[g] * self.place_lb_carried[g][loc]
                if self.use_shares:
                    d = max(d, sh[de[g]])
                lb += skipc[g] * (1.0 - p) + d
            else:
                if p < ms[g]:
                    if must[g]:
                        return None
                    lb += skipc[g]
                    continue
                if self.use_shares:
                    d = max(rw[g] * self.pick_lb[g][loc], sh[il[g]]) + (
                        rw[g] * self.place_lb_open[g] if self.same_loc[g]  # its one entry: the pick's
                        else max(rw[g] * self.place_lb_open[g], sh[de[g]]))
                else:
                    d = rw[g] * (self.pick_lb[g][loc] + self.place_lb_open[g])
                att = skipc[g] * (1.0 - p) + d
                lb += att if must[g] or att < skipc[g] else skipc[g]
        if self.dp is not None:
            v = self.dp.value(loc, picked, placed, accrued)
            if v == np.inf:
                return None
            if v > lb:
                return v
        return lb

    def _full_rows(self, loc: int, carrying: int):
        """For a robot at loc carrying the goals of mask ``carrying``, with no
        room for more: per goal g still to be picked, the latest time in each
        sample at which placing one of the carried goals first (waiting for
        its t_min if early) and then fetching g can still deliver g in time,
        along the fastest legs (widened by FULL_EPS: never tighter than
        exact), with each row's least and greatest.  A full robot must place
        one of its goals before any pick, and whatever it does in between
        only delays it, so an open goal succeeds in a sample only where the
        node's time is at most its row.  Made on first use; None once the
        table is full (the per-goal rows apply)."""
        key = (loc, carrying)
        e = self.full_table.get(key)
        if e is not None or self.full_bytes >= FULL_TABLE_BYTES:
            return e
        inst = self.inst
        L = self.L
        il = inst.item_loc
        if self.full_D is None:  # (G, N) the latest time at g's item
            self.full_D = self.Q[il, self.G + np.arange(self.G)]
        D = self.full_D
        F = None
        for c in range(self.G):
            if not carrying >> c & 1:
                continue
            d = self.dest_at[c]
            a = L[loc, d] + inst.place_s  # (N,) c's place ends at max(t + a, t_min(c))
            leg = L[d][il]  # (G, N) from c's destination to g's item
            Fc = np.where(inst.t_min[c] + leg <= D, D - a - leg + FULL_EPS, -np.inf)
            F = Fc if F is None else np.maximum(F, Fc)
        e = (F, F.min(axis=1).tolist(), F.max(axis=1).tolist())
        self.full_table[key] = e
        self.full_bytes += F.nbytes
        return e

    def complete_cost(self, node: _Node) -> Optional[float]:
        """Cost of the node as a complete plan (the rest skipped), if valid."""
        if node.load:
            return None
        placed = node.placed
        if any(self.must[g] and not (placed >> g) & 1 for g in range(self.G)):
            return None
        rest = sum(self.skipc[g] for g in self.allowed if not (placed >> g) & 1)
        return node.accrued + self.base + float(rest)

    # ------------------------------------------------------------------
    def solve(self, *, stop: Optional[StoppingCriterion] = None,
              callbacks: Optional[Callbacks] = None,
              band: float = 0.0, band_limit: int = 1,
              collect_band: bool = False,
              incumbent_actions: Optional[list[tuple[int, int]]] = None,
              incumbents: Sequence[Sequence[tuple[int, int]]] = (),
              interlude: Optional[tuple[float, Callable[[Progress], Sequence]]] = None,
              beside: Optional[Callable[[float, bool], Sequence]] = None,
              split: Optional[Callable[[float], Optional[Sequence]]] = None,
              clock: Optional[Clock] = None) -> SolveResult:
        """Best first from the root; ``incumbent_actions`` and ``incumbents``
        are plans (coded actions) offered before the first expansion, e.g. a
        greedy plan or plans known to be feasible (an invalid one is ignored).

        ``interlude`` (seconds, fn): once the search has run that long and is
        not done, ``fn(progress)`` is called once (e.g. a local search) and
        every plan it returns is offered as an incumbent; the search then goes
        on with its open list as it was (no restart).  ``beside``: a search
        running beside this one (e.g. a local search in another process):
        ``beside(elapsed, False)`` is called every STOP_EVERY expansions and
        ``beside(elapsed, True)`` once at the end (it is to stop then), and
        every plan it returns (those found since the last call) is offered
        as an incumbent.  ``split``: asked ``split(elapsed)`` every
        STOP_EVERY expansions once no interlude is pending; when it returns
        plans (offered first) instead of None, the search forks a partner
        (``partner.Partner``) that takes every other open node by bound, and
        the two search their halves at once, sharing their incumbents; the
        answer, counts and bounds are those of both (never with a node
        limit, which is exact only in one process).  ``clock``: the caller's,
        so that times and time limits count from its start (default: a new one)."""
        inst = self.inst
        clock = clock or Clock()
        cb = callbacks or Callbacks()
        G, N = self.G, self.N
        cap = inst.capacity
        bandrec = _Band(band, band_limit) if collect_band else None
        self.stats_dominated = self.stats_pruned = 0
        self.dp = None
        dp_pending = self.use_dp and dpbound.DPBound.fits(inst)
        dp_from = None  # heap entries pushed before the DP bound have only the plain bound
        dp_idle = None  # (table, the incumbent's cost at or below which it is kept)
        # the table is built once the search has run a while: at least
        # dp_after_nodes expansions, and twice its estimated build time
        dp_at = max(self.dp_after_nodes,
                    2.0 * dpbound.build_seconds(inst) * DP_NODES_PER_S) if dp_pending else 0
        self.stats_dp = None

        picked0 = 0
        for g in range(G):
            if inst.in_payload[g]:
                picked0 |= 1 << g
        t0 = np.full(N, inst.start_time)
        root_bound = self.bound(inst.start, t0, picked0, 0, 0.0)
        nodes = 0
        best_cost = np.inf
        best_node: Optional[_Node] = None
        first_inc_s: Optional[float] = None
        open_heap: list = []
        counter = 0
        dom: dict = {}
        held = 0  # bytes of time vectors the nodes hold now (the memory guard's measure)
        compact_from = self.compact_from
        fresh: dict = {}  # exact times of the last expansion's children (not counted: one expansion)
        peak = 0
        exact_t = self._exact_t
        shed_lb = np.inf  # least bound of the open nodes shed at the memory limit
        lb_seen = -np.inf
        band_seen = False  # a report said "band" (the phase stays so)
        expanding = np.inf
        finished = False
        self.stats_shed = 0
        self.stats_partner = None  # (parent) when the partner was forked, and why taken back
        partner = None  # the forked partner (see split), in both processes
        at_fork = (0, 0, 0, 0)  # (child) nodes, dominated, pruned, shed when it was forked
        pair_peak = 0  # the most bytes of times the parent and its partner held at once (about)
        inherited = 0  # (child) bytes held at the fork: shared with the parent, counted there
        before_split = 0  # (parent) its peak until the fork; peak is then that of the split on
        max_open_bytes = self.max_open_bytes

        def threshold() -> float:
            if bandrec is not None and np.isfinite(best_cost):
                return bandrec.threshold(best_cost) + 1e-9
            return best_cost - 1e-9

        def progress() -> Progress:
            nonlocal lb_seen, band_seen  # expanding, finished: read only
            theirs = partner is not None and not partner.child
            if open_heap or not finished:
                # the least bound of what is open (the node being expanded is
                # off the heap; before the root is pushed, the root's bound;
                # with a partner, what it has open too)
                lb = open_heap[0][0] if open_heap else (
                    np.inf if root_bound is None or partner is not None else root_bound)
                lb = min(lb, shed_lb, expanding)
                if theirs:
                    lb = min(lb, partner.lower_bound)
            else:
                lb = min(best_cost, shed_lb)  # the search is over
            # any bound proven so far holds: the reported one never goes down
            lb_seen = max(lb_seen, lb)
            lb = min(lb_seen, best_cost)
            # the optimum is proven and the search goes on only for the band
            # (and once it has, until the end: also while the parent waits
            # for its partner's half with its own list empty, and in the
            # last report)
            band_phase = band_seen or bool(
                bandrec is not None and open_heap and np.isfinite(best_cost)
                and lb >= best_cost - 1e-9 * max(1.0, abs(best_cost)))
            band_seen = band_phase
            return Progress(nodes=nodes + (partner.nodes if theirs else 0),
                            elapsed_s=clock.elapsed(),
                            incumbent=None if not np.isfinite(best_cost) else float(best_cost),
                            lower_bound=float(lb if np.isfinite(lb) else (root_bound or 0.0)),
                            open_nodes=len(open_heap) + (partner.open_nodes if theirs else 0),
                            phase="band" if band_phase else "search")

        def offer(node: _Node) -> None:
            nonlocal best_cost, best_node, first_inc_s
            c = self.complete_cost(node)
            if c is None:
                return
            if bandrec is not None:
                bandrec.offer(node.order, c, node)
            if c < best_cost - 1e-12:
                best_cost = c
                best_node = node
                if first_inc_s is None:
                    first_inc_s = clock.elapsed()
                if partner is not None:  # the other half prunes with it
                    partner.send(("inc", float(c)) if not partner.child
                                 else ("inc", float(c), node.actions()))
                cb.on_incumbent(float(c), progress())

        def dominated(node: _Node) -> bool:
            key = (node.loc, node.picked, node.placed, node.order) if bandrec is not None \
                else (node.loc, node.picked, node.placed)
            lst = dom.get(key)
            t, acc = node.t, node.accrued + 1e-12
            if lst is None:
                dom[key] = [node]
                node.in_dom = True
                return False
            # the same tests as on exact times: tmin/tmax are a necessary
            # condition, tq decides unless a time lies within its rounding
            tmin, tmax = node.tmin, node.tmax
            for other in lst:
                if other.accrued <= acc and other.tmin <= tmin and other.tmax <= tmax:
                    o = other.t
                    if o is not None:
                        if (o <= t).all():
                            return True
                    else:
                        c, d = _unpack(other)
                        if (c - d > t).any():  # some time surely later than t
                            continue
                        if (c + d <= t).all() or (exact_t(other) <= t).all():
                            return True
            keep = []
            acc = node.accrued
            for other in lst:
                if acc <= other.accrued + 1e-12 and tmin <= other.tmin and tmax <= other.tmax \
                        and self._leq(t, other):
                    other.dead = True
                    other.in_dom = False
                    release(other)
                else:
                    keep.append(other)
            if len(keep) < DOMINANCE_LIST:
                keep.append(node)
                node.in_dom = True
            dom[key] = keep
            return False

        def push(node: _Node) -> None:
            nonlocal counter
            counter += 1
            heapq.heappush(open_heap, (node.bound, -node.depth, counter, node))

        def store(node: _Node) -> None:
            """An open node keeps its times only as a 16-bit copy (_pack; see
            _exact_t), once the nodes hold more than compact_from bytes
            (before: its exact times, which is faster)."""
            nonlocal held, peak
            if held <= compact_from:
                held += node.t.nbytes
                if held > peak:
                    peak = held
                return
            node.tq = _pack(node.t, node.tmin, node.tmax)
            fresh[node] = node.t  # the last expansion's children: no replay if expanded next
            node.t = None
            held += node.tq.nbytes
            if held > peak:
                peak = held

        def settle(node: _Node) -> None:
            """The node is no longer open; its parent keeps exact times only
            while some child is open."""
            if node.settled:
                return
            node.settled = True
            if node.parent is not None:
                unhold(node.parent)

        def unhold(p: _Node) -> None:
            nonlocal held
            p.pending -= 1
            if p.pending == 0 and (p.dead or not p.in_dom):
                drop(p)  # no open child, and no dominance test needs its times
            elif p.pending == 0 and p.parent is not None and p.t is not None \
                    and held > compact_from:
                p.tq = _pack(p.t, p.tmin, p.tmax)
                held += p.tq.nbytes - p.t.nbytes
                p.t = None

        def drop(node: _Node) -> None:
            """Times no test needs any more (the node left its dominance list
            and has no open child; descendants replay through its parent)."""
            nonlocal held
            if node.parent is None:
                return
            if node.t is not None:
                held -= node.t.nbytes
                node.t = None
            if node.tq is not None:
                held -= node.tq.nbytes
                node.tq = None

        def release(node: _Node) -> None:
            """A node just found dominated (dead)."""
            if not node.expanded or node.pending == 0:
                drop(node)
            settle(node)

        def discard(node: _Node) -> None:
            """A node leaving the open list unexpanded (pruned, dead, or met
            again after its expansion): its times go unless a dominance list
            compares them or its children are rebuilt from them."""
            settle(node)
            if not (node.expanded or node.in_dom):
                drop(node)

        def restore(node: _Node) -> None:
            """The exact times of an open node about to be expanded; it keeps
            them from now on (its children are rebuilt from them)."""
            nonlocal held, peak
            if node.t is None:
                t = fresh.get(node)
                node.t = t if t is not None else exact_t(node)
                held += node.t.nbytes - node.tq.nbytes
                node.tq = None
                if held > peak:
                    peak = held
            settle(node)

        def shed() -> None:
            """At the memory limit, down to SHED_TO of it: drop the worse half
            (by bound) of the open nodes, keeping the least bound among them
            as a cap on the proven lower bound (their subtrees are not
            searched; the answer is still proven when the incumbent is no
            costlier than that cap); then, if that is not enough, forget all
            dominance entries of expanded nodes and the exact times of the
            open nodes' ancestors (more nodes, and longer replays from the
            root: never a wrong answer); then halve the open nodes again."""
            nonlocal open_heap
            target = SHED_TO * max_open_bytes
            live = [e for e in open_heap if not (e[3].dead or e[3].expanded)]
            live.sort(key=lambda e: (e[0], -e[1], e[2]))

            def halve() -> None:
                nonlocal live
                half = (len(live) + 1) // 2
                for b, _, _, node in live[half:]:
                    shed_lb_min(b)
                    node.dead = True
                    node.in_dom = False
                    release(node)
                self.stats_shed += len(live) - half
                live = live[:half]

            halve()
            forgot = False
            while held > target and len(live) > 1:
                if not forgot:
                    forgot = True
                    for key, lst in list(dom.items()):
                        for o in lst:
                            if o.expanded:
                                o.in_dom = False
                                drop(o)
                        keep = [o for o in lst if not (o.dead or o.expanded)]
                        if keep:
                            dom[key] = keep
                        else:
                            del dom[key]
                    for e in live:  # replays now start further up (the root keeps its times)
                        p = e[3].parent
                        while p is not None and p.parent is not None and (
                                p.t is not None or p.tq is not None):
                            drop(p)
                            p = p.parent
                    continue
                halve()
            for key, lst in list(dom.items()):
                keep = [o for o in lst if not o.dead]
                if keep:
                    dom[key] = keep
                else:
                    del dom[key]
            open_heap = live
            heapq.heapify(open_heap)

        def shed_lb_min(b: float) -> None:
            nonlocal shed_lb
            if b < shed_lb:
                shed_lb = b

        if root_bound is not None:
            root = _Node(inst.start, picked0, 0, bin(picked0).count("1"), t0, 0.0,
                         None, None, (), root_bound, 0)
            offer(root)
            push(root)
            held = peak = t0.nbytes
        for seed in ([incumbent_actions] if incumbent_actions else []) + list(incumbents):
            self._seed(seed, offer)

        status = None
        stopped_by: Optional[str] = None
        cb.on_progress(progress())
        last_report = 0.0
        def expand(node: _Node) -> list[_Node]:
            """Push the node's children that survive bound and dominance."""
            restore(node)
            fresh.clear()
            node.expanded = True
            node.pending += 1  # held until all children are made
            loc, t, picked, placed, load = node.loc, node.t, node.picked, node.placed, node.load
            acc = node.accrued
            depth = node.depth + 1
            children = []
            # places first, then picks, each in goal order: deterministic
            for g in self.allowed:
                bit = 1 << g
                if picked & bit and not placed & bit:
                    c = self._step(loc, t, picked, placed, load, acc, node.order, 1, g)
                    if c is not None:  # None: a failed goal, nothing below is feasible
                        children.append(c)
            if load < cap:
                for g in self.allowed:
                    if not (picked >> g) & 1:
                        children.append(self._step(loc, t, picked, placed, load, acc,
                                                   node.order, 0, g))
            th = threshold()
            kept = []
            for (cl, cp, cpl, cload, tn, a, action, order) in children:
                lo, hi = float(_min(tn)), float(_max(tn))  # (no method wrappers: 2x faster)
                bd = self.bound(cl, tn, cp, cpl, a, lo, hi, th)
                if bd is None or bd > th:
                    self.stats_pruned += 1
                    continue
                child = _Node(cl, cp, cpl, cload, tn, a, node, action, order, bd, depth, lo, hi)
                if dominated(child):
                    self.stats_dominated += 1
                    continue
                if cload == 0:
                    offer(child)
                    th = threshold()
                store(child)
                push(child)
                node.pending += 1
                kept.append(child)
            unhold(node)  # the hold above
            return kept

        next_dive = 0
        diving: Optional[_Node] = None
        # the criteria are asked every STOP_EVERY expansions (building the
        # progress and asking a shared cancel flag cost ~10 % when done on
        # every node), and exactly at a node limit
        node_cap = _node_cap(stop)
        next_check = 0
        next_talk = 0  # the partner's messages are read every STOP_EVERY expansions

        def talk(el: float, wait: float = 0.0) -> None:
            """Read the partner's messages: the child's plans are offered
            here, the parent's costs prune there."""
            nonlocal best_cost
            for msg in partner.receive(wait):
                if msg[0] != "inc":
                    continue
                if partner.child:
                    best_cost = min(best_cost, msg[1])
                else:
                    self._seed(msg[2], offer)
            if partner.child and el - partner.last_status >= STATUS_EVERY_S:
                partner.last_status = el
                lb = min(open_heap[0][0] if open_heap else np.inf, shed_lb, expanding)
                partner.send(("status", nodes - at_fork[0], float(lb), len(open_heap)))

        def merge(fin: dict) -> None:
            """The child's last word: its plans offered, its counts added."""
            nonlocal nodes, pair_peak
            for seed in fin["plans"]:
                self._seed(seed, offer)
            nodes += fin["nodes"]
            self.stats_dominated += fin["dominated"]
            self.stats_pruned += fin["pruned"]
            self.stats_shed += fin["shed"]
            pair_peak = max(pair_peak, peak + fin["peak"])

        def take_back() -> None:
            """Search the child's half here again (it is gone, or it gave its
            half back at its share of the memory), alone within the whole
            limit from now on."""
            nonlocal partner, splitting, max_open_bytes
            self.stats_partner["taken_back"] = "lost" if partner.lost and partner.final is None \
                else "memory"
            if partner.final is None and not partner.lost:
                partner.close()  # asked to stop: its last word, then it is gone
            else:
                partner.close(0.0)
            if partner.final is not None:
                merge(partner.final)
            for e in partner.theirs:
                if not (e[3].dead or e[3].expanded):
                    heapq.heappush(open_heap, e)
            partner, splitting = None, False
            max_open_bytes = self.max_open_bytes

        def fork(plans: Sequence) -> bool:
            """Split the open list with a forked partner (False: no split)."""
            nonlocal partner, open_heap, diving, cb, stop, beside, at_fork, max_open_bytes
            nonlocal peak, inherited, before_split
            for seed in plans:
                self._seed(seed, offer)
            live = sorted(e for e in open_heap if not (e[3].dead or e[3].expanded))
            if len(live) < 2:
                return False
            try:
                partner = Partner.fork()
            except OSError:  # no process to be had: the search goes on alone
                return True
            # each of the two keeps within a share of the memory limit
            max_open_bytes = int(max_open_bytes * PARTNER_MEMORY_SHARE)
            self.stats_partner = {"forked_at_nodes": nodes, "forked_at_s": clock.elapsed(),
                                  "taken_back": None}
            diving = None
            if partner.child:
                open_heap = live[1::2]
                cb, stop, beside = Callbacks(), None, None  # the parent's to run
                at_fork = (nodes, self.stats_dominated, self.stats_pruned, self.stats_shed)
                # its peak is what it adds to the pages it shares with the
                # parent (the parent's own peak counts those)
                inherited = peak = held
            else:
                open_heap, partner.theirs = live[0::2], live[1::2]
                partner.lower_bound = partner.theirs[0][0]
                # the pair's peak is (about) the sum of the two peaks while
                # both run: the parent's from the fork on
                before_split, peak = peak, held
            heapq.heapify(open_heap)
            return True

        splitting = split is not None and not np.isfinite(node_cap)
        try:
            while open_heap or diving is not None or (
                    partner is not None and not partner.child and partner.final is None):
                el = clock.elapsed()
                idle = not open_heap and diving is None  # (parent) waiting for its partner
                if partner is not None and (nodes >= next_talk or idle):
                    next_talk = nodes + STOP_EVERY
                    talk(el, POLL_IDLE_S if idle else 0.0)
                    if partner.child and (partner.lost or partner.stop_asked):
                        stopped_by = "limit"
                        break
                    fin = partner.final
                    if (partner.lost and fin is None) or (
                            fin is not None and fin["stopped_by"] == "memory"):
                        take_back()  # gone, or it gave its half back: searched here again
                        continue
                    el = clock.elapsed()
                if dp_pending and nodes >= dp_at:
                    dp_pending = False
                    dp_idle = self._build_dp(root_bound, picked0, best_cost)
                    if self.dp is not None:
                        dp_from = counter + 1
                if dp_idle is not None and best_cost <= dp_idle[1]:
                    # the incumbent came down to where the table pays: kept from here
                    self.dp, dp_idle = dp_idle[0], None
                    self.stats_dp["used"] = True
                    self.stats_dp["used_from_nodes"] = nodes
                    dp_from = counter + 1
                if interlude is not None and el >= interlude[0] and nodes >= next_check:
                    fn, interlude = interlude[1], None
                    for seed in fn(progress()):
                        self._seed(seed, offer)
                    el = clock.elapsed()
                if beside is not None and nodes >= next_check:
                    for seed in beside(el, False):
                        self._seed(seed, offer)
                    if stop is None:
                        next_check = nodes + STOP_EVERY
                if splitting and interlude is None and partner is None and nodes >= next_check:
                    plans = split(el)
                    if plans is not None:
                        splitting = not fork(plans)  # (fewer than two open: asked again)
                    if stop is None:
                        next_check = nodes + STOP_EVERY
                if stop is not None and (nodes >= next_check or nodes >= node_cap or idle):
                    next_check = nodes + STOP_EVERY
                    pr = progress()
                    if stop(pr):
                        cancelled = isinstance(stop, Cancelled) or (
                            isinstance(stop, AnyOf) and stop.cancelled(pr))
                        status = Status.CANCELLED if cancelled else None
                        stopped_by = "cancelled" if cancelled else "limit"
                        break
                if held > max_open_bytes and partner is not None:
                    # at its share of the memory: the search goes on in one
                    # process within the whole limit (the child gives its
                    # half back; the parent takes the child's back)
                    if partner.child:
                        stopped_by = "memory"
                        break
                    take_back()
                    continue
                if held > max_open_bytes:
                    shed()
                    if held > max_open_bytes:
                        stopped_by = "memory"
                        break
                    if not open_heap and diving is None and partner is None:
                        break
                if el - last_report >= REPORT_EVERY_S:
                    last_report = el
                    cb.on_progress(progress())
                if idle:
                    continue
                if diving is not None:
                    # a dive: depth first into the child of least bound, so that
                    # complete plans (incumbents) come early on large problems
                    node, diving = diving, None
                    if node.dead or node.expanded or node.bound > threshold():
                        discard(node)
                        continue
                else:
                    b, _, k, node = heapq.heappop(open_heap)
                    if node.dead or node.expanded:
                        continue
                    if b > threshold():
                        self.stats_pruned += 1
                        discard(node)
                        continue
                    if dp_from is not None and k < dp_from and self.dp is not None:
                        # made before the DP bound: bound it again, back in line
                        v = self.dp.value(node.loc, node.picked, node.placed, node.accrued)
                        if v > threshold():
                            self.stats_pruned += 1
                            discard(node)
                            continue
                        if v > b:
                            node.bound = v
                            counter += 1
                            heapq.heappush(open_heap, (v, -node.depth, counter, node))
                            continue
                nodes += 1
                expanding = node.bound  # off the heap while its children are made
                kids = expand(node)
                expanding = np.inf
                if kids and (node.dive or nodes >= next_dive):
                    if not node.dive:
                        next_dive = nodes + DIVE_EVERY
                    diving = min(kids, key=lambda c: (c.bound, -c.depth))
                    diving.dive = True

        except BaseException:
            if partner is not None:
                if partner.child:
                    os._exit(1)  # the child never returns into the caller
                partner.close(0.0)  # (e.g. Ctrl-C): the child ends with the parent's search
            raise
        if partner is not None and partner.child:
            try:
                final = self._partner_final(at_fork, nodes, open_heap, shed_lb, stopped_by,
                                            best_node, bandrec, peak - inherited)
            except BaseException:
                os._exit(1)
            partner.finish(final)  # (never returns)
        if beside is not None:  # what it found until it stopped
            for seed in beside(clock.elapsed(), True):
                self._seed(seed, offer)
        their_lb = np.inf  # the least bound the partner left open
        if partner is not None:
            partner.close()
            fin = partner.final
            if fin is None:  # gone without its last word: what it last said holds
                their_lb = partner.lower_bound
                stopped_by = stopped_by or "limit"
            else:
                merge(fin)
                their_lb = fin["lower_bound"]
            partner = None
        finished = True
        if status is None:
            unproven = bool(open_heap) or min(shed_lb, their_lb) < best_cost - 1e-9 * max(
                1.0, abs(best_cost))
            status = Status.FEASIBLE if unproven else Status.OPTIMAL
            if not open_heap and unproven and stopped_by is None:
                stopped_by = "memory"  # what was shed kept it from a proof
        # what the open nodes (not expanded, not dominated) hold when it stops
        live = [e[3] for e in open_heap if not (e[3].dead or e[3].expanded)]
        self.stats_open = len(live)
        self.stats_open_bytes = sum((n.tq if n.t is None else n.t).nbytes for n in live)
        pr = progress()
        if status == Status.OPTIMAL:
            lower = best_cost if np.isfinite(best_cost) else np.inf
            if not np.isfinite(best_cost):
                status = Status.INFEASIBLE
        else:
            lower = min(pr.lower_bound, their_lb)
            if not np.isfinite(best_cost) and status != Status.CANCELLED:
                status = Status.UNKNOWN
        cb.on_progress(pr)

        best_eval: Optional[Evaluation] = None
        band_evals: list[Evaluation] = []
        if best_node is not None:
            best_eval = evaluate(inst, _to_actions(inst, best_node.actions()))
            if bandrec is not None:
                for c, n in bandrec.final(best_cost):
                    band_evals.append(best_eval if n is best_node else
                                      evaluate(inst, _to_actions(inst, n.actions())))
            else:
                band_evals = [best_eval]
            if status == Status.FEASIBLE and lower >= best_eval.cost - 1e-9 * max(1.0, best_eval.cost):
                # stopped while the band was still being filled, but nothing
                # open can beat the plan: the optimum itself is proven
                status = Status.OPTIMAL
            if status == Status.OPTIMAL:
                lower = best_eval.cost
            else:
                lower = min(lower, best_eval.cost)
        band_complete = bandrec is not None and stopped_by is None and not self.stats_shed
        return SolveResult(
            status=status, best=best_eval, nodes=nodes, elapsed_s=clock.elapsed(),
            lower_bound=float(lower),  # +inf when proven infeasible
            band=band_evals, first_incumbent_s=first_inc_s, stopped_by=stopped_by,
            band_complete=band_complete,
            dominated=self.stats_dominated, pruned=self.stats_pruned,
            peak_time_bytes=max(peak, pair_peak, before_split),
        )

    def _partner_final(self, at_fork, nodes, open_heap, shed_lb, stopped_by, best_node,
                       bandrec, peak) -> dict:
        """The child's last word: its counts since the fork, the least bound
        it left open (inf: its half is done), its best plan and its band."""
        live = [e for e in open_heap if not (e[3].dead or e[3].expanded)]
        plans = [] if best_node is None else [best_node.actions()]
        if bandrec is not None:
            plans += [n.actions() for _, n in bandrec.plans.values() if n is not best_node]
        return {"nodes": nodes - at_fork[0], "dominated": self.stats_dominated - at_fork[1],
                "pruned": self.stats_pruned - at_fork[2], "shed": self.stats_shed - at_fork[3],
                "peak": peak, "stopped_by": stopped_by, "plans": plans,
                "lower_bound": float(min(min((e[0] for e in live), default=np.inf), shed_lb))}

    def _build_dp(self, root_bound: Optional[float], picked0: int,
                  incumbent: float) -> Optional[tuple]:
        """Build the DP bound; keep it where robot driving dominates: its root
        value at least DP_SHARE of the incumbent's cost (measured on both
        families, bench/bnb_nodes.py: elsewhere the plain bound, which knows
        each node's times, prunes the same nodes and the table only costs).
        A table above the root's plain bound that fails only for the
        incumbent is returned to wait, with the cost at which it is kept:
        the incumbent of the moment depends on the search's order (its dives)
        more than on the instance."""
        clock = Clock()
        dp = dpbound.DPBound(self.inst, self.Q)
        root_dp = dp.value(self.inst.start, picked0, 0, 0.0)
        above = bool(root_bound is not None and root_dp > root_bound + 1e-9)
        keep = above and bool(not np.isfinite(incumbent) or root_dp >= DP_SHARE * incumbent)
        self.stats_dp = {"build_s": clock.elapsed(), "root_plain": root_bound,
                         "root_dp": root_dp, "used": keep}
        self.dp = dp if keep else None
        return (dp, root_dp / DP_SHARE) if above and not keep else None

    def _exact_t(self, node: _Node) -> np.ndarray:
        """The node's exact times: its own, or its parent's (an expanded node,
        which keeps them) carried through its action by the same arithmetic
        as when the node was made, so bit for bit the same."""
        chain = []
        while node.t is None:
            chain.append(node)
            node = node.parent
        t = node.t
        for n in reversed(chain):
            p = n.parent
            kind, g = n.action
            t = self._step(p.loc, t, p.picked, p.placed, p.load, p.accrued, p.order, kind, g)[4]
        return t

    def _leq(self, t: np.ndarray, other: _Node) -> bool:
        """t <= other's exact times in every sample."""
        o = other.t
        if o is not None:
            return bool((t <= o).all())
        c, d = _unpack(other)
        if (t > c + d).any():  # some time of t surely later
            return False
        return bool((t <= c - d).all() or (t <= self._exact_t(other)).all())


    def _step(self, loc: int, t: np.ndarray, picked: int, placed: int, load: int,
              acc: float, order: tuple, kind: int, g: int) -> Optional[tuple]:
        """The state after one more action (section 4's execution rules), or
        None when it places a goal below its minimum success."""
        inst = self.inst
        # a move and its action in one addition (LegSums, the local
        # search's order of operations too)
        if kind == 0:
            i = self.item_at[g]
            x = self.leg_picks.get((loc, i))
            tn = t + (x if x is not None else self.legs.pick(loc, i))
            if self.avail_wait[g]:  # else no operation: every time is at least the start's
                np.maximum(tn, self.avail_ps[g], out=tn)
            return (i, picked | (1 << g), placed, load + 1, tn,
                    acc + self.rw[g] * self.dist[loc, i], (0, g), order)
        d = self.dest_at[g]
        x = self.leg_places.get((loc, d))
        tn = t + (x if x is not None else self.legs.place(loc, d))
        np.maximum(tn, inst.t_min[g], out=tn)
        P = _count_nonzero(tn <= inst.t_max[g]) / self.N
        if P < self.ms[g]:
            return None
        return (d, picked, placed | (1 << g), load - 1, tn,
                acc + self.skipc[g] * (1.0 - P) + self.rw[g] * self.dist[loc, d], (1, g),
                order + (g,))

    def _seed(self, actions, offer) -> None:
        """Offer a known plan (e.g. a greedy one) as an incumbent, if it is
        valid here (section 4's rules; ``offer`` checks must_attempt)."""
        inst = self.inst
        picked = sum(1 << g for g in range(self.G) if inst.in_payload[g])
        state = (inst.start, picked, 0, bin(picked).count("1"), np.full(self.N, inst.start_time),
                 0.0, None, ())
        node = None
        for kind, g in actions:
            loc, picked, placed, load, t, acc, _, order = state
            bit = 1 << g
            if inst.must_skip[g] or (kind == 0 and (picked & bit or load >= inst.capacity)) \
                    or (kind == 1 and (not picked & bit or placed & bit)):
                return
            state = self._step(loc, t, picked, placed, load, acc, order, kind, g)
            if state is None:
                return
            node = _Node(*state[:6], node, state[6], state[7], 0.0, 0)
        if node is not None:
            offer(node)


def _pack(t: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The times t (exact least lo and greatest hi) as 16 bits a sample: each
    one's nearest of 65,536 evenly spaced points from lo to hi (a quarter of
    float64's bytes, half of float32's).  _unpack gives back, per sample, a
    centre c and a half-width d with every exact time within [c - d, c + d]."""
    step = (hi - lo) / QUANT_STEPS
    if not step > 0.0:
        return np.zeros(t.shape, dtype=np.uint16)
    return np.rint((t - lo) / step).astype(np.uint16)


def _unpack(node: _Node) -> tuple[np.ndarray, float]:
    """(c, d) of a node's 16-bit copy (see _pack): its exact time x in each
    sample has |x - c| <= d.  The rounding to the nearest point errs by at
    most half a step; d adds a margin far above the floating-point error of
    packing and unpacking (a few units in the last place of the times), so
    that the comparisons with c - d and c + d decide only what the exact
    times decide (a looser d only sends more tests to the exact times)."""
    lo, hi = node.tmin, node.tmax
    step = (hi - lo) / QUANT_STEPS
    d = 0.5 * step * (1.0 + 1e-9) + 1e-9 * (abs(lo) + abs(hi) + 1.0)
    if not step > 0.0:
        return np.full(node.tq.shape, lo), d
    return lo + node.tq * step, d


def _node_cap(stop: Optional[StoppingCriterion]) -> float:
    """The node limit among the criteria (inf: none), so that it stays exact."""
    if isinstance(stop, MaxNodes):
        return stop.nodes
    if isinstance(stop, AnyOf):
        return min((_node_cap(c) for c in stop.criteria), default=np.inf)
    return np.inf


def _to_actions(inst: Instance, coded: list[tuple[int, int]]) -> list[tuple[str, str]]:
    return [("pick" if k == 0 else "place", inst.goal_ids[g]) for k, g in coded]


def greedy_plan(inst: Instance) -> list[tuple[int, int]]:
    """The paper's heuristic order: goals by deadline, each delivered straight
    away when it meets its minimum success and lowers the cost."""
    G, N = inst.n_goals, inst.n_samples
    T, dist = inst.world.T, inst.world.dist
    order = sorted(range(G), key=lambda g: (inst.t_max[g], inst.t_min[g], g))
    loc, t = inst.start, np.full(N, inst.start_time)
    seq: list[tuple[int, int]] = []
    ms = inst.min_success - EPS
    # deliver what is already on board first, by deadline
    for g in order:
        if inst.in_payload[g]:
            d = int(inst.dest[g])
            t = np.maximum(t + T[loc, d] + inst.place_s, inst.t_min[g])
            loc = d
            seq.append((1, g))
    for g in order:
        if inst.in_payload[g] or inst.must_skip[g]:
            continue
        i, d = int(inst.item_loc[g]), int(inst.dest[g])
        tp = np.maximum(t + T[loc, i], inst.avail[g]) + inst.pick_s
        tn = np.maximum(tp + T[i, d] + inst.place_s, inst.t_min[g])
        P = np.count_nonzero(tn <= inst.t_max[g]) / N
        gain = inst.skip_cost[g] * P - inst.robot_weight[g] * (dist[loc, i] + dist[i, d])
        if P >= ms[g] and (gain > 0 or inst.must_attempt[g]):
            seq += [(0, g), (1, g)]
            loc, t = d, tn
    return seq
