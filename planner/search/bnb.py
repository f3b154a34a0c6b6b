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
  sample (``T_lb``; time only grows, so no plan does better), and the least
  robot distance its legs can have;
* failed goals: a child whose placed goal misses its ``min_success``, or
  whose carried or required goal cannot reach it any more, is dropped;
* dominance: two nodes at the same location with the same picked and placed
  goals (and, while the band is collected, the same placement order), where
  one is no later in every sample and no costlier, make the other redundant.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ..plan import EPS, Evaluation, Instance, evaluate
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
DOMINANCE_LIST = 24  # entries kept per dominance key (more: no check; still exact)
MAX_OPEN_BYTES = 6 * 2**30  # open nodes' time vectors: stop (with the gap) beyond this


class _Node:
    __slots__ = ("loc", "picked", "placed", "load", "t", "accrued", "parent",
                 "action", "order", "bound", "depth", "dead", "expanded", "dive")

    def __init__(self, loc, picked, placed, load, t, accrued, parent, action, order, bound, depth):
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


class BranchAndBound:
    def __init__(self, inst: Instance, max_open_bytes: int = MAX_OPEN_BYTES):
        self.inst = inst
        self.max_open_bytes = max_open_bytes
        G = inst.n_goals
        self.G = G
        self.N = inst.n_samples
        w = inst.world
        T, L = w.T, w.T_lb
        self.T = T
        dist = w.dist
        m = dist.shape[0]
        il, de = inst.item_loc, inst.dest
        ps, pl = inst.pick_s, inst.place_s
        # success of an open goal in sample s is only possible if the time t at
        # the node satisfies t <= Q[c, G + g, s] (c: where the robot stands)
        D = inst.t_max[:, None] - ps - pl - L[il, de]  # (G, N)
        avail_ok = inst.avail[:, None] <= D
        # one table: rows 0..G-1 for goals carried (Qplace), G..2G-1 for goals
        # still to pick (Qpick), so that one comparison bounds them all
        self.Q = np.empty((m, 2 * G, self.N))
        for c in range(m):
            self.Q[c, :G] = inst.t_max[:, None] - pl - L[c, de]
            self.Q[c, G:] = np.where(avail_ok, D - L[c, il], -np.inf)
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
        self.rw = inst.robot_weight.tolist()
        self.ms = (inst.min_success - EPS).tolist()
        self.must = inst.must_attempt.tolist()
        self.base = float(inst.skip_cost[skip].sum())  # must-skip goals always cost this
        self.allowed = [g for g in range(G) if not skip[g]]
        self.dist = dist
        self.inv_n = 1.0 / self.N
        self.stats_dominated = 0
        self.stats_pruned = 0

    # ------------------------------------------------------------------
    def bound(self, loc: int, t: np.ndarray, picked: int, placed: int, accrued: float) -> Optional[float]:
        """Lower bound on every complete plan below the node, or None when no
        feasible plan is below it."""
        # success bound of every goal as carried (rows 0..G-1) and as open
        # (rows G..2G-1) in one comparison, then a plain loop over the goals
        P = ((t <= self.Q[loc]).sum(axis=1) * self.inv_n).tolist()
        G = self.G
        lb = accrued + self.base
        skipc, rw, ms, must = self.skipc, self.rw, self.ms, self.must
        for g in self.allowed:
            if (picked >> g) & 1:
                if (placed >> g) & 1:
                    continue
                p = P[g]
                if p < ms[g]:
                    return None
                lb += skipc[g] * (1.0 - p) + rw[g] * self.place_lb_carried[g][loc]
            else:
                p = P[G + g]
                if p < ms[g]:
                    if must[g]:
                        return None
                    lb += skipc[g]
                    continue
                att = skipc[g] * (1.0 - p) + rw[g] * (self.pick_lb[g][loc] + self.place_lb_open[g])
                lb += att if must[g] or att < skipc[g] else skipc[g]
        return lb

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
              incumbents: Sequence[Sequence[tuple[int, int]]] = ()) -> SolveResult:
        """Best first from the root; ``incumbent_actions`` and ``incumbents``
        are plans (coded actions) offered before the first expansion, e.g. a
        greedy plan or plans known to be feasible (an invalid one is ignored)."""
        inst = self.inst
        clock = Clock()
        cb = callbacks or Callbacks()
        G, N = self.G, self.N
        cap = inst.capacity
        bandrec = _Band(band, band_limit) if collect_band else None
        self.stats_dominated = self.stats_pruned = 0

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

        def threshold() -> float:
            if bandrec is not None and np.isfinite(best_cost):
                return bandrec.threshold(best_cost) + 1e-9
            return best_cost - 1e-9

        def progress() -> Progress:
            lb = open_heap[0][0] if open_heap else best_cost
            lb = min(lb, best_cost)
            # the optimum is proven and the search goes on only for the band
            band_phase = bandrec is not None and open_heap and np.isfinite(best_cost) \
                and lb >= best_cost - 1e-9 * max(1.0, abs(best_cost))
            return Progress(nodes=nodes, elapsed_s=clock.elapsed(),
                            incumbent=None if not np.isfinite(best_cost) else float(best_cost),
                            lower_bound=float(lb if np.isfinite(lb) else (root_bound or 0.0)),
                            open_nodes=len(open_heap), phase="band" if band_phase else "search")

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
                cb.on_incumbent(float(c), progress())

        def dominated(node: _Node) -> bool:
            key = (node.loc, node.picked, node.placed, node.order) if bandrec is not None \
                else (node.loc, node.picked, node.placed)
            lst = dom.get(key)
            t, acc = node.t, node.accrued + 1e-12
            if lst is None:
                dom[key] = [node]
                return False
            for other in lst:
                if other.accrued <= acc and (other.t <= t).all():
                    return True
            keep = []
            for other in lst:
                if node.accrued <= other.accrued + 1e-12 and (t <= other.t).all():
                    other.dead = True
                else:
                    keep.append(other)
            if len(keep) < DOMINANCE_LIST:
                keep.append(node)
            dom[key] = keep
            return False

        def push(node: _Node) -> None:
            nonlocal counter
            counter += 1
            heapq.heappush(open_heap, (node.bound, -node.depth, counter, node))

        if root_bound is not None:
            root = _Node(inst.start, picked0, 0, bin(picked0).count("1"), t0, 0.0,
                         None, None, (), root_bound, 0)
            offer(root)
            push(root)
        for seed in ([incumbent_actions] if incumbent_actions else []) + list(incumbents):
            self._seed(seed, offer)

        status = None
        stopped_by: Optional[str] = None
        cb.on_progress(progress())
        last_report = 0.0
        def expand(node: _Node) -> list[_Node]:
            """Push the node's children that survive bound and dominance."""
            node.expanded = True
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
                bd = self.bound(cl, tn, cp, cpl, a)
                if bd is None or bd > th:
                    self.stats_pruned += 1
                    continue
                child = _Node(cl, cp, cpl, cload, tn, a, node, action, order, bd, depth)
                if dominated(child):
                    self.stats_dominated += 1
                    continue
                if cload == 0:
                    offer(child)
                    th = threshold()
                push(child)
                kept.append(child)
            return kept

        next_dive = 0
        diving: Optional[_Node] = None
        # the criteria are asked every STOP_EVERY expansions (building the
        # progress and asking a shared cancel flag cost ~10 % when done on
        # every node), and exactly at a node limit
        node_cap = _node_cap(stop)
        next_check = 0
        while open_heap or diving is not None:
            el = clock.elapsed()
            if stop is not None and (nodes >= next_check or nodes >= node_cap):
                next_check = nodes + STOP_EVERY
                pr = progress()
                if stop(pr):
                    cancelled = isinstance(stop, Cancelled) or (
                        isinstance(stop, AnyOf) and stop.cancelled(pr))
                    status = Status.CANCELLED if cancelled else None
                    stopped_by = "cancelled" if cancelled else "limit"
                    break
            if counter * self.N * 8 > self.max_open_bytes:
                stopped_by = "memory"
                break
            if el - last_report >= REPORT_EVERY_S:
                last_report = el
                cb.on_progress(progress())
            if diving is not None:
                # a dive: depth first into the child of least bound, so that
                # complete plans (incumbents) come early on large problems
                node, diving = diving, None
                if node.dead or node.expanded or node.bound > threshold():
                    continue
            else:
                b, _, _, node = heapq.heappop(open_heap)
                if node.dead or node.expanded:
                    continue
                if b > threshold():
                    self.stats_pruned += 1
                    continue
            nodes += 1
            kids = expand(node)
            if kids and (node.dive or nodes >= next_dive):
                if not node.dive:
                    next_dive = nodes + DIVE_EVERY
                diving = min(kids, key=lambda c: (c.bound, -c.depth))
                diving.dive = True

        if status is None:
            status = Status.FEASIBLE if open_heap else Status.OPTIMAL
        pr = progress()
        if status == Status.OPTIMAL:
            lower = best_cost if np.isfinite(best_cost) else np.inf
            if not np.isfinite(best_cost):
                status = Status.INFEASIBLE
        else:
            lower = pr.lower_bound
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
        band_complete = bandrec is not None and stopped_by is None
        return SolveResult(
            status=status, best=best_eval, nodes=nodes, elapsed_s=clock.elapsed(),
            lower_bound=float(lower),  # +inf when proven infeasible
            band=band_evals, first_incumbent_s=first_inc_s, stopped_by=stopped_by,
            band_complete=band_complete,
            dominated=self.stats_dominated, pruned=self.stats_pruned,
        )

    def _step(self, loc: int, t: np.ndarray, picked: int, placed: int, load: int,
              acc: float, order: tuple, kind: int, g: int) -> Optional[tuple]:
        """The state after one more action (section 4's execution rules), or
        None when it places a goal below its minimum success."""
        inst = self.inst
        if kind == 0:
            i = int(inst.item_loc[g])
            tn = np.maximum(t + self.T[loc, i], inst.avail[g]) + inst.pick_s
            return (i, picked | (1 << g), placed, load + 1, tn,
                    acc + self.rw[g] * self.dist[loc, i], (0, g), order)
        d = int(inst.dest[g])
        tn = np.maximum(t + self.T[loc, d] + inst.place_s, inst.t_min[g])
        P = np.count_nonzero(tn <= inst.t_max[g]) / self.N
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
