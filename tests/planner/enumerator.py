"""Test-only exhaustive enumerator and plan simulator, independent of the
search and of ``planner.plan``.

Both read only the scenario's fields and the world's leg-time bank ``T`` and
distances ``dist`` (``planner.samples.build_world``), and apply the rules of
the planning model with their own arithmetic (:class:`Rules`):

- section 4, execution in every sample from ``start_time`` at ``start``:
  move ``t += T[a, b]``; pick ``t = max(t, available_at) + pick_s``;
  place ``t = max(t + place_s, t_min)``, the arrival; a goal succeeds when
  its arrival is ``<= t_max``; P(g) is the share of samples, 0 when skipped;
- section 5, cost ``A * sum I(g) e_h(g) (1 - P(g)) + B * sum over attempted
  I(g) robot_coef d_r(g)``, with ``e_h = human_coef * (dist(dest, item) +
  dist(item, dest))^2`` unless ``human_effort`` is given, and ``d_r(g)`` the
  moves right before g's pick and g's place.

:func:`enumerate_plans` walks the tree of all valid action sequences (each
goal picked at most once, placed only after it is picked, load within the
capacity, no must-skip goal) and keeps the cheapest feasible complete plan
(load empty, every must-attempt goal placed, every placed goal at or above
its minimum success).  The only shortcut is exact: a placed goal below its
minimum success can never be part of a feasible plan, so that branch stops.

:func:`run_plan` runs one given plan by the same rules.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.scenario import Scenario

MIN_TOL = 1e-9  # a success this close below a minimum still meets it


@dataclass
class Enumerated:
    cost: float  # inf when no feasible plan exists
    actions: list[tuple[str, str]] | None
    plans: dict[tuple[str, ...], float]  # cheapest feasible cost per attempted order
    nodes: int


class Rules:
    """The scenario's numbers, by goal index, and the execution rules."""

    def __init__(self, scenario: Scenario, world) -> None:
        s = scenario
        self.T, self.dist = world.T, world.dist
        self.N = self.T.shape[2]
        loc = {lid: k for k, lid in enumerate(world.location_ids)}
        items = {it.id: it for it in s.items}
        self.goals = list(s.goals)
        self.ids = [g.id for g in self.goals]
        self.item_loc = [loc[items[g.item].location] for g in self.goals]
        self.dest = [loc[g.destination] for g in self.goals]
        self.avail = [items[g.item].available_at for g in self.goals]
        payload = set(s.robot.payload)
        self.in_payload = [g.item in payload for g in self.goals]
        self.must = [g.id in s.constraints.must_attempt for g in self.goals]
        self.skip = [g.id in s.constraints.must_skip for g in self.goals]
        self.min_success = [s.cost.min_success if g.min_success is None else g.min_success
                            for g in self.goals]
        self.skip_cost = []
        for g, il, d in zip(self.goals, self.item_loc, self.dest):
            dh = self.dist[d, il] + self.dist[il, d]
            eh = g.human_effort if g.human_effort is not None else s.cost.human_coef * dh * dh
            self.skip_cost.append(s.cost.A * g.importance * eh)
        self.metre_cost = [s.cost.B * g.importance * s.cost.robot_coef for g in self.goals]
        self.capacity = s.robot.capacity
        self.pick_s, self.place_s = s.robot.pick_s, s.robot.place_s
        self.start = loc[s.robot.start]
        self.start_time = float(s.robot.start_time)

    def pick(self, here: int, t: np.ndarray, g: int) -> tuple[int, np.ndarray]:
        there = self.item_loc[g]
        return there, np.maximum(t + self.T[here, there], self.avail[g]) + self.pick_s

    def place(self, here: int, t: np.ndarray, g: int) -> tuple[int, np.ndarray]:
        there = self.dest[g]
        return there, np.maximum(t + self.T[here, there] + self.place_s, self.goals[g].t_min)

    def success(self, arrival: np.ndarray, g: int) -> float:
        return np.count_nonzero(arrival <= self.goals[g].t_max) / self.N


def _walk(R: Rules, at_node=None, after_node=None) -> float:
    """Every node of the enumeration tree, depth first.  ``at_node(t, order,
    acts, cost)`` on reaching a node (``cost``: its cost as a feasible
    complete plan, inf if it is not one); ``after_node(l, t, picked, placed,
    accrued, best)`` after its subtree, with the least such cost at or below
    the node.  Returns that least cost for the root."""
    G = len(R.goals)

    def visit(l, t, picked, placed, order, human, robot, acts) -> float:
        load = sum(1 for g in range(G) if picked[g] and not placed[g])
        best = np.inf
        if load == 0 and all(placed[g] or not R.must[g] for g in range(G)):
            best = robot + human + sum(R.skip_cost[g] for g in range(G) if not placed[g])
        if at_node is not None:
            at_node(t, order, acts, best)
        for g in range(G):
            if R.skip[g]:
                continue
            if picked[g] and not placed[g]:
                there, tn = R.place(l, t, g)
                P = R.success(tn, g)
                if P < R.min_success[g] - MIN_TOL:
                    continue
                placed2 = list(placed)
                placed2[g] = True
                best = min(best, visit(there, tn, picked, placed2, order + [g],
                                       human + R.skip_cost[g] * (1 - P),
                                       robot + R.metre_cost[g] * R.dist[l, there],
                                       acts + [("place", R.ids[g])]))
            elif not picked[g] and load < R.capacity:
                there, tn = R.pick(l, t, g)
                picked2 = list(picked)
                picked2[g] = True
                best = min(best, visit(there, tn, picked2, placed, order, human,
                                       robot + R.metre_cost[g] * R.dist[l, there],
                                       acts + [("pick", R.ids[g])]))
        if after_node is not None:
            after_node(l, t, picked, placed, human + robot, best)
        return best

    return visit(R.start, np.full(R.N, R.start_time), list(R.in_payload), [False] * G, [],
                 0.0, 0.0, [])


def enumerate_plans(scenario: Scenario, world) -> Enumerated:
    R = Rules(scenario, world)
    best = [np.inf, None]
    plans: dict[tuple[str, ...], float] = {}
    count = [0]

    def at_node(t, order, acts, cost) -> None:
        count[0] += 1
        if not np.isfinite(cost):
            return
        key = tuple(R.ids[g] for g in order)
        if cost < plans.get(key, np.inf):
            plans[key] = cost
        if cost < best[0] - 1e-12:
            best[0], best[1] = cost, list(acts)

    _walk(R, at_node=at_node)
    return Enumerated(best[0], best[1], plans, count[0])


@dataclass
class Run:
    """One valid plan run on every sample."""

    attempted: list[str]  # in place order
    skipped: list[str]
    success: dict[str, float]
    human_cost: float
    robot_cost: float
    feasible: bool  # every must-attempt goal placed, every minimum success met

    @property
    def cost(self) -> float:
        return self.human_cost + self.robot_cost


def run_plan(scenario: Scenario, world, actions) -> Run:
    """Run a plan given as (kind, goal) pairs; an invalid plan (section 4) is an
    AssertionError, since the tests only run valid ones."""
    R = Rules(scenario, world)
    G = len(R.goals)
    picked, placed = list(R.in_payload), [False] * G
    here, t = R.start, np.full(R.N, R.start_time)
    success = [0.0] * G
    legs = [0.0] * G
    order: list[int] = []
    for kind, gid in actions:
        g = R.ids.index(gid)
        assert not R.skip[g], f"{gid} is in must_skip"
        if kind == "pick":
            assert not picked[g], f"{gid} is picked twice"
            picked[g] = True
            load = sum(1 for k in range(G) if picked[k] and not placed[k])
            assert load <= R.capacity, f"picking {gid} exceeds the capacity"
            there, t = R.pick(here, t, g)
        else:
            assert kind == "place" and picked[g] and not placed[g], f"{kind} {gid} is invalid"
            placed[g] = True
            there, t = R.place(here, t, g)
            success[g] = R.success(t, g)
            order.append(g)
        legs[g] += R.dist[here, there]
        here = there
    assert all(placed[g] or not picked[g] for g in range(G)), "a picked goal is never placed"
    human = sum(R.skip_cost[g] * (1.0 - success[g]) for g in range(G))
    robot = sum(R.metre_cost[g] * legs[g] for g in order)
    feasible = (all(placed[g] or not R.must[g] for g in range(G))
                and all(success[g] >= R.min_success[g] - MIN_TOL for g in order))
    return Run([R.ids[g] for g in order], [R.ids[g] for g in range(G) if not placed[g]],
               {R.ids[g]: success[g] for g in range(G)}, human, robot, feasible)


@dataclass
class Subtree:
    """A node of the enumeration tree and the cheapest feasible complete plan
    at or below it (inf: none)."""

    loc: int
    t: np.ndarray
    picked: int  # bit g: goal g is picked (payload items count as picked)
    placed: int
    accrued: float  # human cost of the placed goals plus the robot legs so far
    best: float


def subtree_optima(scenario: Scenario, world) -> list[Subtree]:
    """Every node of the enumeration tree (as in :func:`enumerate_plans`) with
    the true optimum of its sub-problem: what a lower bound at that node may
    never exceed."""
    R = Rules(scenario, world)
    out: list[Subtree] = []

    def bits(flags) -> int:
        return sum(1 << g for g, f in enumerate(flags) if f)

    def after_node(l, t, picked, placed, accrued, best) -> None:
        out.append(Subtree(l, t, bits(picked), bits(placed), accrued, best))

    _walk(R, after_node=after_node)
    return out
