"""Deadline sensitivity (paper VI, Table II) and why skipped goals were skipped.

Both are sets of independent exact re-solves on the same world samples
(common random numbers), so they run in parallel across processes.  The
worker processes receive the compiled instance once (at fork) and then only
small task tuples.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

from .plan import SUCCESS_TOL, Evaluation, Instance, evaluate
from .scenario import replace_goal
from .search import SolveResult, solve

# ---------------------------------------------------------------------------
# The tasks (module level, so that worker processes can run them)

_WORKER_INST: Optional[Instance] = None


def _init_worker(inst: Instance) -> None:
    global _WORKER_INST
    _WORKER_INST = inst


def _variant(inst: Instance, task: tuple) -> Instance:
    kind, gid, value = task
    s = inst.scenario
    if kind == "relax":
        return inst.with_scenario(replace_goal(s, gid, t_max=value))
    if kind == "require":
        cons = s.constraints.model_copy(update={
            "must_attempt": tuple(sorted(set(s.constraints.must_attempt) | {gid}))})
        return inst.with_scenario(s.model_copy(update={"constraints": cons}))
    raise ValueError(kind)


def _run(task: tuple, inst: Optional[Instance] = None, time_limit: Optional[float] = None) -> SolveResult:
    inst = inst if inst is not None else _WORKER_INST
    assert inst is not None
    return solve(_variant(inst, task), time_limit=time_limit, explain=task[0] == "require")


def _run_in_worker(args: tuple) -> SolveResult:
    task, time_limit = args
    return _run(task, None, time_limit)


def run_tasks(inst: Instance, tasks: Sequence[tuple], *, workers: Optional[int] = None,
              time_limit: Optional[float] = None) -> list[SolveResult]:
    """Solve each variant; in ``workers`` processes when more than one."""
    if not tasks:
        return []
    n = workers if workers is not None else min(len(tasks), os.cpu_count() or 1)
    n = max(1, min(n, len(tasks)))
    if n == 1:
        return [_run(t, inst, time_limit) for t in tasks]
    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_worker,
                             initargs=(inst,)) as ex:
        return list(ex.map(_run_in_worker, [(t, time_limit) for t in tasks], chunksize=1))


# ---------------------------------------------------------------------------
# Deadline relaxation


@dataclass
class SensitivityRow:
    goal: str
    relaxed_t_max: float
    cost: Optional[float]
    reduction_pct: Optional[float]
    plan_changed: bool
    status: str
    plan: Optional[Evaluation] = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {"goal": self.goal, "relaxed_t_max": self.relaxed_t_max, "cost": self.cost,
                "reduction_pct": self.reduction_pct, "plan_changed": self.plan_changed,
                "status": self.status}


@dataclass
class SensitivityReport:
    base_cost: Optional[float]
    relax_s: float
    rows: list[SensitivityRow]

    def ranked(self) -> list[SensitivityRow]:
        """Rows by reduction, largest first (goal order breaks ties)."""
        order = {r.goal: k for k, r in enumerate(self.rows)}
        return sorted(self.rows, key=lambda r: (-(r.reduction_pct or 0.0), order[r.goal]))

    def to_dict(self) -> dict[str, Any]:
        return {"base_cost": self.base_cost, "relax_s": self.relax_s,
                "rows": [r.to_dict() for r in self.rows]}


def reduction(base: Optional[float], relaxed: Optional[float]) -> Optional[float]:
    if base is None or relaxed is None:
        return None
    if base <= 1e-12:
        return 0.0
    return (base - relaxed) / base * 100.0


def relax_tasks(inst: Instance) -> list[tuple]:
    """One re-solve per goal not in must_skip: its t_max raised by relax_s."""
    s = inst.scenario
    relax = s.sensitivity.relax_s
    return [("relax", g.id, g.t_max + relax) for g in s.goals
            if g.id not in s.constraints.must_skip]


def sensitivity(inst: Instance, base: Optional[SolveResult] = None, *,
                workers: Optional[int] = None, time_limit: Optional[float] = None) -> SensitivityReport:
    """Relax each goal's deadline by ``sensitivity.relax_s`` (every goal not in
    must_skip) and solve again exactly on the same samples."""
    if base is None:
        base = solve(inst, time_limit=time_limit)
    tasks = relax_tasks(inst)
    return sensitivity_from(inst, base, tasks, run_tasks(inst, tasks, workers=workers,
                                                         time_limit=time_limit))


def sensitivity_from(inst: Instance, base: SolveResult, tasks: Sequence[tuple],
                     results: Sequence[SolveResult]) -> SensitivityReport:
    base_cost = base.best.cost if base.best is not None else None
    rows = []
    for (kind, gid, t_max), r in zip(tasks, results):
        cost = r.best.cost if r.best is not None else None
        red = reduction(base_cost, cost)
        if red is not None and abs(red) < 1e-9:
            red = 0.0
        changed = (r.best is None) != (base.best is None)
        if r.best is not None and base.best is not None and r.best.actions != base.best.actions:
            # a tied optimum is no change: the current plan, run under the
            # relaxed deadline, is still as good as the relaxed optimum
            again = evaluate(_variant(inst, (kind, gid, t_max)), base.best.actions)
            changed = not (again.feasible and again.cost <= r.best.cost + 1e-9 * max(1.0, abs(cost)))
        rows.append(SensitivityRow(gid, t_max, cost, red, changed, r.status.value, r.best))
    return SensitivityReport(base_cost, inst.scenario.sensitivity.relax_s, rows)


# ---------------------------------------------------------------------------
# Why a goal was skipped


@dataclass
class Counterfactual:
    """The best plan in which the robot must do a goal the optimum skips."""

    goal: str
    status: str
    plan: Optional[Evaluation] = field(repr=False)
    cost: Optional[float]
    cost_change: Optional[float]
    success: Optional[float]  # the goal's own success in that plan
    drops: list[dict[str, Any]]  # goals whose success drops: goal, before, after, drop
    dropped_goals: list[str]  # attempted in the optimum, skipped in this plan
    reason: str
    infeasibility: Optional[dict[str, Any]] = None

    def to_dict(self) -> dict[str, Any]:
        return {"goal": self.goal, "status": self.status, "cost": self.cost,
                "cost_change": self.cost_change, "success": self.success,
                "drops": self.drops, "dropped_goals": self.dropped_goals,
                "reason": self.reason, "infeasibility": self.infeasibility,
                "plan": self.plan.to_dict() if self.plan is not None else None}


def counterfactuals(inst: Instance, base: SolveResult, *, workers: Optional[int] = None,
                    time_limit: Optional[float] = None) -> list[Counterfactual]:
    """For each goal the optimum skips (and the person has not taken over):
    solve with that goal required, and say what it costs and who pays."""
    tasks = require_tasks(inst, base)
    return counterfactuals_from(base, tasks, run_tasks(inst, tasks, workers=workers,
                                                       time_limit=time_limit))


def require_tasks(inst: Instance, base: SolveResult) -> list[tuple]:
    """One re-solve per goal the optimum skips (not taken over by the person)."""
    if base.best is None:
        return []
    skip = inst.scenario.constraints.must_skip
    return [("require", g, None) for g in base.best.skipped if g not in skip]


def counterfactuals_from(base: SolveResult, tasks: Sequence[tuple],
                         results: Sequence[SolveResult]) -> list[Counterfactual]:
    if base.best is None:
        return []
    return [explain_skip(base.best, gid, r) for (_, gid, _), r in zip(tasks, results)]


def explain_skip(best: Evaluation, gid: str, r: SolveResult) -> Counterfactual:
    if r.best is None:
        inf = r.infeasibility.to_dict() if r.infeasibility is not None else None
        why = (f"the robot cannot do {gid} under the current constraints"
               + (f": {r.infeasibility.message}" if r.infeasibility is not None else ""))
        return Counterfactual(gid, r.status.value, None, None, None, None, [], [], why, inf)
    p = r.best
    drops = []
    for g, before in best.success.items():
        if g == gid:
            continue
        after = p.success.get(g, 0.0)
        if before - after >= SUCCESS_TOL:
            drops.append({"goal": g, "before": before, "after": after, "drop": before - after})
    drops.sort(key=lambda d: (-d["drop"], d["goal"]))
    dropped = [g for g in best.attempted if g not in p.attempted]
    change = p.cost - best.cost
    parts = [f"doing {gid} (success {p.success[gid]:.2f}) costs {change:+.1f}"]
    if dropped:
        parts.append("the robot would then skip " + ", ".join(dropped))
    lowered = [d for d in drops if d["goal"] not in dropped]
    if lowered:
        parts.append("and lower the success of " + ", ".join(
            f"{d['goal']} {d['before']:.2f} -> {d['after']:.2f}" for d in lowered))
    return Counterfactual(gid, r.status.value, p, p.cost, change, p.success[gid], drops,
                          dropped, "; ".join(parts))
