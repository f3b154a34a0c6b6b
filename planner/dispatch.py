"""The dispatch document of an approved plan: what the robot does, what the
person does, and where the plan came from.

One JSON-ready dict, the same for the command line's approval and the web
service's, so that an MES, a robot controller and a person read one thing:

* ``robot``: the goals it attempts, in place order, with their success and
  its 95 % interval, and its timed steps (move / wait / pick / place, with
  item and location names, start and end times at the 10th, 50th and 90th
  percentile of the sampled worlds);
* ``person``: the goals the robot skips, with window, item and the
  locations to fetch from and bring to: the person's share of the work;
* ``source``: scenario name, samples, seed, revision, plan choice, tool
  version and a timestamp.  The planner reads no clock, so the caller
  passes the timestamp (and the version).
"""

from __future__ import annotations

from typing import Any, Optional

from .plan import Evaluation, Instance, task_plan

KIND = "fetchwise.dispatch"


def dispatch_document(inst: Instance, plan: Evaluation, *, created_at: str, version: str,
                      revision: Optional[int] = None, choice: Optional[int] = None,
                      steps: Optional[list[dict[str, Any]]] = None) -> dict[str, Any]:
    """``steps`` is the plan's task plan when the caller has it already (a
    review computes every diverse plan's); else it is computed here."""
    s = inst.scenario
    loc_name = {loc.id: loc.name for loc in s.locations}
    items = {it.id: it for it in s.items}
    goals = {g.id: g for g in s.goals}
    k_of = {gid: k for k, gid in enumerate(inst.goal_ids)}
    payload = set(s.robot.payload)

    def goal_part(gid: str) -> dict[str, Any]:
        g = goals[gid]
        it = items[g.item]
        src = s.robot.start if g.item in payload else it.location
        return {"goal": gid, "item": it.id, "item_name": it.name,
                "from": src, "from_name": loc_name[src],
                "to": g.destination, "to_name": loc_name[g.destination],
                "t_min": g.t_min, "t_max": g.t_max, "importance": g.importance}

    robot_goals = []
    for pos, gid in enumerate(plan.attempted, 1):
        lo, hi = plan.success_interval.get(gid, (0.0, 0.0))
        robot_goals.append({"position": pos, **goal_part(gid),
                            "success": plan.success[gid], "success_interval": [lo, hi],
                            "median_late": gid in plan.median_late})
    person_goals = []
    for gid in plan.skipped:
        k = k_of[gid]
        person_goals.append({**goal_part(gid),
                             "human_cost": float(inst.skip_cost[k]),
                             "taken_over": bool(inst.must_skip[k])})
    return {
        "kind": KIND,
        "source": {"scenario": s.name, "samples": inst.n_samples, "seed": s.simulation.seed,
                   "revision": revision, "choice": choice, "version": version,
                   "created_at": created_at},
        "cost": {"total": plan.cost, "human": plan.human_cost, "robot": plan.robot_cost},
        "robot": {"start": s.robot.start, "start_name": loc_name[s.robot.start],
                  "start_time": s.robot.start_time, "goals": robot_goals,
                  "steps": task_plan(inst, plan.actions) if steps is None else steps},
        "person": {"goals": person_goals},
        "plan": plan.to_dict(),
    }
