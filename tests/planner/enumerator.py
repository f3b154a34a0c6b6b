"""Test-only exhaustive enumerator: every valid action sequence, evaluated.

Independent of the search and of ``planner.plan``: it walks the tree of all
valid action sequences (section 4: each goal picked at most once, placed only
after it is picked, load within the capacity, no must-skip goal) with its own
arithmetic on the world's leg-time bank, and keeps the cheapest feasible
complete plan (load empty, every must-attempt goal placed, every placed goal
at or above its minimum success).  The only shortcut is exact: a placed goal
below its minimum success can never be part of a feasible plan, so that
branch stops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.scenario import Scenario


@dataclass
class Enumerated:
    cost: float  # inf when no feasible plan exists
    actions: list[tuple[str, str]] | None
    plans: dict[tuple[str, ...], float]  # cheapest feasible cost per attempted order
    nodes: int


def enumerate_plans(scenario: Scenario, world) -> Enumerated:
    s = scenario
    T, dist = world.T, world.dist
    N = T.shape[2]
    loc = {lid: k for k, lid in enumerate(world.location_ids)}
    items = {it.id: it for it in s.items}
    goals = list(s.goals)
    G = len(goals)
    item_loc = [loc[items[g.item].location] for g in goals]
    dest = [loc[g.destination] for g in goals]
    avail = [items[g.item].available_at for g in goals]
    payload = set(s.robot.payload)
    in_payload = [g.item in payload for g in goals]
    must = [g.id in s.constraints.must_attempt for g in goals]
    skip = [g.id in s.constraints.must_skip for g in goals]
    ms = [s.cost.min_success if g.min_success is None else g.min_success for g in goals]
    eh = []
    for g, il, d in zip(goals, item_loc, dest):
        dh = dist[d, il] + dist[il, d]
        eh.append(g.human_effort if g.human_effort is not None else s.cost.human_coef * dh * dh)
    skipc = [s.cost.A * g.importance * e for g, e in zip(goals, eh)]
    rw = [s.cost.B * g.importance * s.cost.robot_coef for g in goals]
    cap = s.robot.capacity
    ps, pl = s.robot.pick_s, s.robot.place_s
    best = [np.inf, None]
    plans: dict[tuple[str, ...], float] = {}
    count = [0]

    def visit(l, t, picked, placed, order, human, robot, acts):
        count[0] += 1
        load = sum(1 for g in range(G) if picked[g] and not placed[g])
        if load == 0 and all(placed[g] or not must[g] for g in range(G)):
            cost = robot + human + sum(skipc[g] for g in range(G) if not placed[g])
            key = tuple(goals[g].id for g in order)
            if cost < plans.get(key, np.inf):
                plans[key] = cost
            if cost < best[0] - 1e-12:
                best[0], best[1] = cost, list(acts)
        for g in range(G):
            if skip[g]:
                continue
            if picked[g] and not placed[g]:
                d = dest[g]
                tn = np.maximum(t + T[l, d] + pl, goals[g].t_min)
                P = np.count_nonzero(tn <= goals[g].t_max) / N
                if P < ms[g] - 1e-9:
                    continue
                placed2 = list(placed)
                placed2[g] = True
                visit(d, tn, picked, placed2, order + [g],
                      human + skipc[g] * (1 - P) - 0.0, robot + rw[g] * dist[l, d],
                      acts + [("place", goals[g].id)])
            elif not picked[g] and load < cap:
                i = item_loc[g]
                tn = np.maximum(t + T[l, i], avail[g]) + ps
                picked2 = list(picked)
                picked2[g] = True
                visit(i, tn, picked2, placed, order, human, robot + rw[g] * dist[l, i],
                      acts + [("pick", goals[g].id)])

    visit(loc[s.robot.start], np.full(N, float(s.robot.start_time)), list(in_payload),
          [False] * G, [], 0.0, 0.0, [])
    return Enumerated(best[0], best[1], plans, count[0])
