"""Deadline sensitivity (paper VI, Table II) and why skipped goals were skipped.

Both are sets of independent exact re-solves on the same world samples
(common random numbers), so they run in parallel across processes.  The
worker processes receive the world samples once (at fork) and then only the
scenario and a small task tuple.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import threading
import weakref
from collections import deque
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

from .plan import Evaluation, Instance, evaluate
from .review import compare
from .scenario import replace_goal
from .search import SolveResult, solve

# ---------------------------------------------------------------------------
# The tasks (module level, so that worker processes can run them)

_WORKER_WORLD = None  # the world samples, set once per worker process


def _init_worker(world) -> None:
    global _WORKER_WORLD
    _WORKER_WORLD = world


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


def _run(task: tuple, inst: Instance, time_limit: Optional[float] = None) -> SolveResult:
    return solve(_variant(inst, task), time_limit=time_limit, explain=task[0] == "require")


def _run_in_worker(args: tuple) -> SolveResult:
    scenario, task, time_limit = args
    assert _WORKER_WORLD is not None
    return _run(task, Instance.build(scenario, _WORKER_WORLD), time_limit)


class _Pool:
    """One process pool per world, kept between calls: a refinement loop or a
    worker re-plans many revisions on the same samples, and a warm pool costs
    neither the start-up nor the first-touch slowness of new processes.  The
    world reaches the workers once, when they fork."""

    def __init__(self) -> None:
        self.executor: Optional[ProcessPoolExecutor] = None
        self.world_ref = None
        self.workers = 0

    def get(self, world, workers: int) -> ProcessPoolExecutor:
        if (self.executor is not None and self.workers >= workers
                and not getattr(self.executor, "_broken", False)
                and self.world_ref is not None and self.world_ref() is world):
            return self.executor
        self.close()
        ctx = multiprocessing.get_context("fork")
        self.executor = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                            initializer=_init_worker, initargs=(world,))
        self.world_ref = weakref.ref(world)
        self.workers = workers
        return self.executor

    def close(self) -> None:
        if self.executor is not None:
            self.executor.shutdown(wait=True, cancel_futures=True)
        self.executor = None
        self.world_ref = None


_POOL = _Pool()
atexit.register(_POOL.close)


def close_pool() -> None:
    """Stop the worker processes (they are started again when needed)."""
    _POOL.close()


def run_tasks(inst: Instance, tasks: Sequence[tuple], *, workers: Optional[int] = None,
              time_limit: Optional[float] = None) -> list[SolveResult]:
    """Solve each variant, on ``workers`` processes in all (default: the
    machine's cores): this one and a pool of ``workers - 1``.  Each pool
    worker gets the next task from the front of the list the moment it
    finishes one (a done-callback submits it); this process solves from the
    back in the meantime, so no process idles while tasks are left.  The
    results come back in the order of ``tasks``."""
    if not tasks:
        return []
    total = workers if workers is not None else (os.cpu_count() or 1)
    if total <= 1 or len(tasks) == 1:
        return [_run(t, inst, time_limit) for t in tasks]
    ex = _POOL.get(inst.world, total - 1)
    results: list[Optional[SolveResult]] = [None] * len(tasks)
    # likely longest first: a goal with an early deadline, relaxed or
    # required, opens more of the search tree than a late one
    deadline = {g.id: g.t_max for g in inst.scenario.goals}
    queue = deque(sorted(range(len(tasks)), key=lambda i: (deadline.get(tasks[i][1], 0.0), i)))
    cond = threading.Condition()
    futures: list[tuple[int, Future]] = []
    state = {"claimed": 0, "broken": False}  # claimed: taken for the pool, not yet submitted

    def feed(_done: Optional[Future] = None) -> None:
        with cond:
            if state["broken"] or not queue:
                return
            i = queue.popleft()
            state["claimed"] += 1
        try:
            f = ex.submit(_run_in_worker, (inst.scenario, tasks[i], time_limit))
        except (BrokenProcessPool, RuntimeError):
            with cond:
                state["broken"] = True
                queue.appendleft(i)
                state["claimed"] -= 1
                cond.notify_all()
            return
        with cond:
            futures.append((i, f))
            state["claimed"] -= 1
            cond.notify_all()
        f.add_done_callback(feed)

    try:
        for _ in range(total - 1):
            feed()
        while True:
            with cond:
                if not queue:
                    break
                i = queue.pop()
            results[i] = _run(tasks[i], inst, time_limit)
        with cond:  # the queue is empty: no callback can claim a task any more
            cond.wait_for(lambda: state["claimed"] == 0)
            pending = list(futures)
        for i, f in pending:
            try:
                results[i] = f.result()
            except BrokenProcessPool:  # a worker died (killed, out of memory): run it here
                state["broken"] = True
                results[i] = _run(tasks[i], inst, time_limit)
        for i, r in enumerate(results):  # what a broken pool never took
            if r is None:
                results[i] = _run(tasks[i], inst, time_limit)
    finally:
        with cond:
            queue.clear()  # on an error here, stop feeding the pool
        if state["broken"]:
            _POOL.close()
    assert all(r is not None for r in results)
    return results  # type: ignore[return-value]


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
    red = (base - relaxed) / base * 100.0
    return 0.0 if abs(red) < 1e-9 else red  # equal costs up to rounding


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
    diff = compare(best, p, list(best.success))
    drops = sorted(({"goal": c["goal"], "before": c["before"], "after": c["after"],
                     "drop": -c["change"]} for c in diff.success_changes if c["change"] < 0),
                   key=lambda d: (-d["drop"], d["goal"]))
    dropped = diff.person_takes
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
