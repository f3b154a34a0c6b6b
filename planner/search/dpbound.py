"""A time-free dynamic-programming lower bound for the branch and bound (issue 10, point 2).

The bound of ``bnb.BranchAndBound.bound`` treats every open goal on its own:
each is served next, and its robot distance is one leg into each of its
actions.  Where robot driving dominates the cost this is far below the
optimum, since the robot's route through all the goals is what costs.

This table is the exact optimum of a relaxation over all the goals at once:
forget time, and give every attempted goal the human cost it would have at
its best possible success (``P_static``: the share of samples in which the
goal could succeed from the start time from the best place to start from;
times only grow, so no node does better).  What is left is a pickup and
delivery problem on the distances, with the capacity, the must-attempt goals
and the choice to skip, solved by dynamic programming over (open goals,
carried goals, where the robot stands), every state at once with numpy:

    V(O, C, l) = min(  skip g in O (not must-attempt):  skipc g + V(O-g, C, l),
                       pick g in O (|C| < capacity):    rw g d(l, item g) + V(O-g, C+g, item g),
                       place g in C:                    rw g d(l, dest g) + h g + V(O, C-g, dest g) )

with V(none, none, l) = 0.  At a node, ``accrued + must-skip cost + V`` is a
lower bound on every completion (the node's actions so far are final; every
completion is a plan of the relaxation, at no less cost), so the search uses
the larger of it and its own bound.

States are coded in base 3 over the goals that are not must-skip (digit 0:
done, placed or skipped; 1: carried; 2: open), so 3**G of them for each
relevant location: the table is built only when it is small (``MAX_GOALS``),
and only for a search that has not ended early (the search asks for it after
a short while), where it costs a fraction of a second.
"""

from __future__ import annotations

import numpy as np

from ..plan import EPS, Instance

MAX_GOALS = 12  # 3**12 states x locations: ~40 MB and about a second to build
MAX_CELLS = 8_000_000  # states x locations, the table's size limit


class DPBound:
    """The table V and how to look a node up in it."""

    def __init__(self, inst: Instance, Q: np.ndarray):
        G = inst.n_goals
        skip = inst.must_skip
        self.goals = [g for g in range(G) if not skip[g]]  # digit j is goal goals[j]
        n = len(self.goals)
        self.pow3 = [3 ** j for j in range(n)]
        il, de = inst.item_loc, inst.dest
        rel = sorted({int(inst.start)} | {int(de[g]) for g in self.goals}
                     | {int(il[g]) for g in self.goals if not inst.in_payload[g]})
        m = inst.world.dist.shape[0]
        self.loc_index = np.full(m, -1, dtype=np.int64)
        self.loc_index[rel] = np.arange(len(rel))
        self.li = self.loc_index.tolist()
        d = inst.world.dist[np.ix_(rel, rel)]  # from, to
        N = inst.n_samples
        t0 = inst.start_time
        # best possible success of each goal, open (rows G..) or carried (rows ..G)
        p_open = (np.count_nonzero(t0 <= Q[:, G:, :], axis=2) / N).max(axis=0)
        p_carried = (np.count_nonzero(t0 <= Q[:, :G, :], axis=2) / N).max(axis=0)
        p = np.maximum(p_open, p_carried)
        ms = inst.min_success - EPS
        skipc, rw = inst.skip_cost, inst.robot_weight
        S = 3 ** n
        digits = (np.arange(S)[:, None] // np.array(self.pow3, dtype=np.int64)[None, :]) % 3
        carried = (digits == 1).sum(axis=1)
        layer = 2 * (digits == 2).sum(axis=1) + carried
        V = np.full((S, len(rel)), np.inf)
        V[0] = 0.0
        order = np.argsort(layer, kind="stable")
        bounds = np.searchsorted(layer[order], np.arange(2 * n + 2))
        cap = inst.capacity
        for L in range(1, 2 * n + 1):
            states = order[bounds[L]:bounds[L + 1]]
            if states.size == 0:
                continue
            best = np.full((states.size, len(rel)), np.inf)
            dg = digits[states]
            for j, g in enumerate(self.goals):
                ok = p[g] >= ms[g]  # can it be attempted at all
                # place g (carried)
                sel = np.nonzero(dg[:, j] == 1)[0]
                if sel.size and ok:
                    to = self.loc_index[de[g]]
                    c = rw[g] * d[:, to][None, :] + skipc[g] * (1.0 - p[g]) \
                        + V[states[sel] - self.pow3[j], to][:, None]
                    best[sel] = np.minimum(best[sel], c)
                if inst.in_payload[g]:
                    continue  # never open
                # pick g (open, room on the robot)
                sel = np.nonzero((dg[:, j] == 2) & (carried[states] < cap))[0]
                if sel.size and ok:
                    to = self.loc_index[il[g]]
                    c = rw[g] * d[:, to][None, :] + V[states[sel] - self.pow3[j], to][:, None]
                    best[sel] = np.minimum(best[sel], c)
                # skip g (open, not required)
                if not inst.must_attempt[g]:
                    sel = np.nonzero(dg[:, j] == 2)[0]
                    if sel.size:
                        c = skipc[g] + V[states[sel] - 2 * self.pow3[j]]
                        best[sel] = np.minimum(best[sel], c)
            V[states] = best
        self.V = V
        self.base = float(inst.skip_cost[skip].sum())

    @staticmethod
    def fits(inst: Instance) -> bool:
        n, locs = _size(inst)
        return n <= MAX_GOALS and 3 ** n * locs <= MAX_CELLS

    def index(self, picked: int, placed: int) -> int:
        """The state's row: digit 2 for open goals, 1 for carried ones."""
        i = 0
        for j, g in enumerate(self.goals):
            if not (placed >> g) & 1:
                i += self.pow3[j] * (1 if (picked >> g) & 1 else 2)
        return i

    def value(self, loc: int, picked: int, placed: int, accrued: float) -> float:
        """The bound at a node (inf: nothing feasible below it)."""
        return accrued + self.base + float(self.V[self.index(picked, placed), self.li[loc]])


NS_PER_CELL_GOAL = 10.0  # measured build time: about 9 ns per state, location and goal


def _size(inst: Instance) -> tuple[int, int]:
    """Goals in the table (not must-skip) and locations (at most: all the
    goals' items and destinations, and the start)."""
    n = int(np.count_nonzero(~inst.must_skip))
    return n, len({int(inst.start)} | set(inst.dest.tolist()) | set(inst.item_loc.tolist()))


def build_seconds(inst: Instance) -> float:
    """The table's estimated build time."""
    n, locs = _size(inst)
    return 3 ** n * locs * max(1, n) * NS_PER_CELL_GOAL * 1e-9
