"""Deadline sensitivity (paper VI, Table II) and why skipped goals were skipped.

Both are sets of independent exact re-solves on the same world samples
(common random numbers), so they run in parallel across processes.  The
worker processes receive the world samples once (at fork) and then, per
call, the scenario and the list of tasks (with the plans known for each).
"""

from __future__ import annotations

import atexit
import contextlib
import multiprocessing
import signal
import threading
import weakref
from concurrent.futures import Future, ProcessPoolExecutor, wait
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

from .plan import Evaluation, Instance, compare, evaluate
from .scenario import MAX_DEADLINE_S
from .search import (Callbacks, PhaseCallbacks, Progress, SolveResult, StoppingCriterion, solve,
                     usable_cpus)
from .search.stop import Cancelled, Clock, Status

REPORT_EVERY_S = 0.25  # progress while waiting for the pool: at least twice a second

# ---------------------------------------------------------------------------
# The tasks (module level, so that worker processes can run them).  A task is
# (kind, goal, value, seeds): kind "relax" (t_max = value) or "require"; seeds
# are plans (action tuples) known to be feasible in the variant.

_WORKER_WORLD = None  # the world samples, set once per worker process
_WORKER_CANCEL = None  # the pool's cancel event, set by the parent
_WORKER_CLAIMS = None  # the pool's shared task counter (see _Claims)

CLAIM_TIMEOUT_S = 1.0  # a claim waits this long for the counter's lock (its holder died)


def _init_worker(world, cancel, claims) -> None:
    global _WORKER_WORLD, _WORKER_CANCEL, _WORKER_CLAIMS
    # Ctrl-C goes to the whole process group: the parent decides what it
    # means (it cancels through the event); a worker must not die of it
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER_WORLD = world
    _WORKER_CANCEL = cancel
    _WORKER_CLAIMS = claims


class _Claims:
    """The tasks of one run_tasks call, claimed one at a time from the front
    of one list by every process (the pool's workers and the caller), through
    a counter in shared memory: a process that finishes a task takes the next
    at once, with no round trip through the caller's threads.  ``gen`` tells
    the calls apart (a batch of an earlier call claims nothing of a later
    one); ``done`` counts the tasks the workers have finished in this call."""

    def __init__(self, ctx) -> None:
        self.lock = ctx.Lock()
        self.state = ctx.Array("q", 4, lock=False)  # gen, next, total, done

    def start(self, total: int) -> Optional[int]:
        """A new call of ``total`` tasks; its generation (None: lock lost)."""
        if not self.lock.acquire(timeout=CLAIM_TIMEOUT_S):
            return None
        try:
            st = self.state
            st[0] += 1
            st[1], st[2], st[3] = 0, total, 0
            return int(st[0])
        finally:
            self.lock.release()

    def claim(self, gen: int, finished: int = 0, take: bool = True) -> Optional[int]:
        """The next task's position (None: none left, another call's, or the
        lock not had within CLAIM_TIMEOUT_S: its holder died, or the machine
        is badly overloaded; the caller then solves what is left), counting
        ``finished`` tasks done by a worker first (``take`` False: only that)."""
        if not self.lock.acquire(timeout=CLAIM_TIMEOUT_S):
            return None
        try:
            st = self.state
            if st[0] != gen:
                return None
            st[3] += finished
            i = st[1]
            if not take or i >= st[2]:
                return None
            st[1] = i + 1
            return int(i)
        finally:
            self.lock.release()

    def done(self, gen: int) -> int:
        st = self.state
        return int(st[3]) if st[0] == gen else 0


def _variant(inst: Instance, task: tuple) -> Instance:
    """The instance of a task on the same samples.  A relaxed deadline is a
    later ``t_max`` (capped by relax_tasks at the largest one allowed), so the
    variant is valid without validating the whole scenario again."""
    kind, gid, value = task[:3]
    s = inst.scenario
    if kind == "relax":
        goals = tuple(g.model_copy(update={"t_max": float(value)}) if g.id == gid else g
                      for g in s.goals)
        return inst.with_scenario(s.model_copy(update={"goals": goals}))
    if kind == "require":
        cons = s.constraints.model_copy(update={
            "must_attempt": tuple(sorted(set(s.constraints.must_attempt) | {gid}))})
        return inst.with_scenario(s.model_copy(update={"constraints": cons}))
    raise ValueError(kind)


def _run(task: tuple, inst: Instance, time_limit: Optional[float] = None,
         stop: Optional[StoppingCriterion] = None,
         callbacks: Optional[Callbacks] = None) -> SolveResult:
    """The re-solve of one task, seeded with its known plans (no local
    search and no partner: the re-solves share the cores among themselves)."""
    seeds = task[3] if len(task) > 3 else ()
    return solve(_variant(inst, task), time_limit=time_limit, stop=stop, callbacks=callbacks,
                 explain=task[0] == "require", incumbents=seeds, local_search=False,
                 partner=False)


def _run_batch(args: tuple) -> dict[int, SolveResult]:
    """A worker's share of a call: tasks claimed one after the other until
    none is left (or the call is cancelled); their results by position."""
    scenario, tasks, time_limit, gen = args
    assert _WORKER_WORLD is not None and _WORKER_CLAIMS is not None
    cancel = _WORKER_CANCEL
    stop = Cancelled(cancel.is_set) if cancel is not None else None
    inst = Instance.build(scenario, _WORKER_WORLD)
    out: dict[int, SolveResult] = {}
    finished = 0
    while cancel is None or not cancel.is_set():
        i = _WORKER_CLAIMS.claim(gen, finished)
        if i is None:
            break
        out[i] = _run(tasks[i], inst, time_limit, stop)
        finished = 1
    else:
        _WORKER_CLAIMS.claim(gen, finished, take=False)  # cancelled: only counted as done
    return out


class _Pool:
    """One process pool per world, kept between calls: a refinement loop or a
    worker re-plans many revisions on the same samples, and a warm pool costs
    neither the start-up nor the first-touch slowness of new processes.  The
    world reaches the workers once, when they fork, with an event the parent
    sets to cancel the tasks they are running and the shared task counter."""

    def __init__(self) -> None:
        self.executor: Optional[ProcessPoolExecutor] = None
        self.world_ref = None
        self.workers = 0
        self.cancel = None
        self.claims: Optional[_Claims] = None
        self.busy = threading.Lock()  # one call at a time uses the pool

    def get(self, world, workers: int) -> ProcessPoolExecutor:
        if (self.executor is not None and self.workers >= workers
                and not getattr(self.executor, "_broken", False)
                and self.world_ref is not None and self.world_ref() is world):
            return self.executor
        self.close()
        ctx = multiprocessing.get_context("fork")
        self.cancel = ctx.Event()
        self.claims = _Claims(ctx)
        self.executor = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                            initializer=_init_worker,
                                            initargs=(world, self.cancel, self.claims))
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


PHASES = {"relax": "sensitivity", "require": "counterfactuals"}


@contextlib.contextmanager
def _sigint_blocked():
    """SIGINT blocked in this thread meanwhile, so that the threads started
    meanwhile (the executor's, which inherit the mask) never take a Ctrl-C:
    the kernel may hand a process's signal to any thread that does not block
    it, and Python only acts on it in the main thread, so one taken by a
    helper thread would leave a command waiting at a prompt deaf to Ctrl-C
    (shown by sending SIGINT to a helper thread with tgkill)."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def run_tasks(inst: Instance, tasks: Sequence[tuple], *, workers: Optional[int] = None,
              time_limit: Optional[float] = None, stop: Optional[StoppingCriterion] = None,
              callbacks: Optional[Callbacks] = None,
              clock: Optional[Clock] = None,
              base: Optional[SolveResult] = None) -> list[SolveResult]:
    """Solve each variant, on ``workers`` processes in all (default:
    ``usable_cpus()``, the CPUs this process may use): this one and a pool of ``workers - 1``.  The tasks
    are taken likeliest longest first, one at a time, by every process from
    a counter they share (see _Claims), so no process idles while a task is
    left and the last tasks to start are the shortest.  The results come
    back in the order of ``tasks``; a task whose worker died is solved here.
    A second call while one runs (another thread) solves here alone.

    ``stop`` ends every re-solve, here and in the pool (a cancelled task
    returns its best plan so far, which its seeds guarantee); progress goes
    to ``callbacks`` at least twice a second, with the phase of the task, the
    count done and the scenario's own plan and bound (``base``'s)."""
    if not tasks:
        return []
    clock = clock or Clock()
    results: list[Optional[SolveResult]] = [None] * len(tasks)
    last = [clock.elapsed()]
    gen: Optional[int] = None
    claims: Optional[_Claims] = None

    mine, pooled, shown = [0], [0], [0]  # solved here; returned by the pool; reported

    def done() -> int:
        # the workers' count while they run, then what they returned (fewer
        # when one died: its tasks are solved again here); never shown lower
        n = mine[0] + (claims.done(gen) if gen is not None else pooled[0])
        shown[0] = max(shown[0], min(n, len(tasks)))
        return shown[0]

    def phase(i: int) -> str:
        return PHASES.get(tasks[i][0], tasks[i][0])

    # the plan and bound shown are those of the scenario's own solve
    # (``base``), where the job stands, and between re-solves its nodes too
    base_best = base.best.cost if base is not None and base.best is not None else None
    base_nodes = base.nodes if base is not None else 0
    base_bound = base.lower_bound if base is not None and base.best is not None else 0.0
    standing = None if base is None else (base_best, base_bound)

    def report(i: int) -> None:
        if callbacks is None:
            return
        last[0] = clock.elapsed()
        pr = Progress(nodes=base_nodes, elapsed_s=last[0], incumbent=base_best,
                      lower_bound=base_bound, open_nodes=0)
        callbacks.on_progress(PhaseCallbacks(None, phase(i), clock=clock, tasks_done=done(),
                                             tasks_total=len(tasks)).relabel(pr))

    def here(i: int) -> None:
        cb = None if callbacks is None else PhaseCallbacks(
            callbacks, phase(i), clock=clock, tasks_done=done(), tasks_total=len(tasks),
            standing=standing)
        results[i] = _run(tasks[i], inst, time_limit, stop, cb)
        mine[0] += 1
        report(i)

    total = workers if workers is not None else usable_cpus()
    if total <= 1 or len(tasks) == 1 or not _POOL.busy.acquire(blocking=False):
        for i in range(len(tasks)):
            here(i)
        return results  # type: ignore[return-value]

    broken = False
    finished = False
    cancel = None
    futures: list[Future] = []

    def waiting() -> int:  # a task still without its result, for the phase shown
        return next((i for i in range(len(tasks)) if results[i] is None), len(tasks) - 1)

    try:
        ex = _POOL.get(inst.world, total - 1)
        cancel, claims = _POOL.cancel, _POOL.claims

        def stopped() -> bool:
            if stop is None:
                return False
            pr = Progress(nodes=0, elapsed_s=clock.elapsed(), incumbent=None, lower_bound=0.0,
                          open_nodes=0)
            if stop(pr):
                cancel.set()
            return cancel.is_set()

        # likely longest first: a goal with an early deadline, relaxed or
        # required, opens more of the search tree than a late one
        deadline = {g.id: g.t_max for g in inst.scenario.goals}
        order = sorted(range(len(tasks)), key=lambda i: (deadline.get(tasks[i][1], 0.0), i))
        # a new generation first: a batch left from an earlier call cut short
        # claims nothing of this one, then the event clears for this call
        gen = claims.start(len(order))
        cancel.clear()
        broken = gen is None  # the counter's lock was lost: a new pool next time
        if gen is not None and not stopped():
            batch = (inst.scenario, [tasks[i] for i in order], time_limit, gen)
            try:
                with _sigint_blocked():  # the pool's threads start here (first submit)
                    for _ in range(total - 1):
                        futures.append(ex.submit(_run_batch, batch))
            except (BrokenProcessPool, RuntimeError):
                broken = True
        while gen is not None and not stopped():
            k = claims.claim(gen)
            if k is None:
                break
            here(order[k])
        for f in futures:
            while True:
                try:
                    for k, r in f.result(timeout=REPORT_EVERY_S).items():
                        results[order[k]] = r
                        pooled[0] += 1
                    break
                except FutureTimeout:
                    stopped()
                    if clock.elapsed() - last[0] >= REPORT_EVERY_S:
                        report(waiting())
                except BrokenProcessPool:  # a worker died (killed, out of memory)
                    broken = True
                    break
        gen = None  # from here on done() counts what the pool returned
        # what no worker returned (one died, or a cancel came first): here,
        # after a cancel at once, with its seeded plan
        for i in range(len(tasks)):
            if results[i] is None:
                here(i)
        report(len(tasks) - 1)  # the last word: every task done
        finished = True
    finally:
        if not finished and cancel is not None:
            # cut short (an error, Ctrl-C): the pool's running tasks stop,
            # claim nothing more, and are waited for (they stop at once)
            cancel.set()
            if claims is not None:
                claims.start(0)
            wait(futures, timeout=CLAIM_TIMEOUT_S)
        if broken:
            _POOL.close()
        elif finished and cancel is not None:
            cancel.clear()
        _POOL.busy.release()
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
    base_proven: bool = True  # the optimum it is compared with is proven

    @property
    def proven(self) -> bool:
        """Both optima of the reduction are proven: the relaxed one (not cut
        short by a limit or a cancel) and the base one."""
        return self.base_proven and self.status in (Status.OPTIMAL.value, Status.INFEASIBLE.value)

    def to_dict(self) -> dict[str, Any]:
        return {"goal": self.goal, "relaxed_t_max": self.relaxed_t_max, "cost": self.cost,
                "reduction_pct": self.reduction_pct, "plan_changed": self.plan_changed,
                "status": self.status, "proven": self.proven}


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


def _known_plans(base: Optional[SolveResult]) -> list[tuple]:
    """The plans a solve found feasible (its optimum and its band), as action tuples."""
    if base is None or base.best is None:
        return []
    plans = [base.best] + [p for p in base.band if p is not base.best]
    return list(dict.fromkeys(tuple(p.actions) for p in plans))


def relax_tasks(inst: Instance, base: Optional[SolveResult] = None) -> list[tuple]:
    """One re-solve per goal not in must_skip: its t_max raised by relax_s,
    seeded with every plan ``base`` found feasible (a later deadline keeps
    them feasible and only raises their success, so the relaxed optimum is
    never costlier than the base, even when a limit stops the re-solve)."""
    s = inst.scenario
    relax = s.sensitivity.relax_s
    seeds = tuple(_known_plans(base))
    # a deadline already near the largest one allowed is relaxed up to it
    return [("relax", g.id, min(g.t_max + relax, MAX_DEADLINE_S), seeds) for g in s.goals
            if g.id not in s.constraints.must_skip]


def sensitivity(inst: Instance, base: Optional[SolveResult] = None, *,
                workers: Optional[int] = None, time_limit: Optional[float] = None,
                stop: Optional[StoppingCriterion] = None,
                callbacks: Optional[Callbacks] = None) -> SensitivityReport:
    """Relax each goal's deadline by ``sensitivity.relax_s`` (every goal not in
    must_skip) and solve again exactly on the same samples."""
    if base is None:
        base = solve(inst, time_limit=time_limit, stop=stop, callbacks=callbacks,
                     collect_band=True, workers=workers)
    tasks = relax_tasks(inst, base)
    return sensitivity_from(inst, base, tasks, run_tasks(
        inst, tasks, workers=workers, time_limit=time_limit, stop=stop, callbacks=callbacks))


def sensitivity_from(inst: Instance, base: SolveResult, tasks: Sequence[tuple],
                     results: Sequence[SolveResult]) -> SensitivityReport:
    base_cost = base.best.cost if base.best is not None else None
    base_proven = base.status in (Status.OPTIMAL, Status.INFEASIBLE)
    rows = []
    for task, r in zip(tasks, results):
        kind, gid, t_max = task[:3]
        cost = r.best.cost if r.best is not None else None
        red = reduction(base_cost, cost)
        changed = (r.best is None) != (base.best is None)
        if r.best is not None and base.best is not None and r.best.actions != base.best.actions:
            # a tied optimum is no change: the current plan, run under the
            # relaxed deadline, is still as good as the relaxed optimum
            again = evaluate(_variant(inst, task), base.best.actions)
            changed = not (again.feasible and again.cost <= r.best.cost + 1e-9 * max(1.0, abs(cost)))
        rows.append(SensitivityRow(gid, t_max, cost, red, changed, r.status.value, r.best,
                                   base_proven))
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
    base_proven: bool = True  # the optimum it is compared with is proven

    @property
    def proven(self) -> bool:
        return self.base_proven and self.status in (Status.OPTIMAL.value, Status.INFEASIBLE.value)

    def to_dict(self) -> dict[str, Any]:
        return {"goal": self.goal, "status": self.status, "proven": self.proven,
                "cost": self.cost, "cost_change": self.cost_change, "success": self.success,
                "drops": self.drops, "dropped_goals": self.dropped_goals,
                "reason": self.reason, "infeasibility": self.infeasibility,
                "plan": self.plan.to_dict() if self.plan is not None else None}


def counterfactuals(inst: Instance, base: SolveResult, *, workers: Optional[int] = None,
                    time_limit: Optional[float] = None,
                    stop: Optional[StoppingCriterion] = None) -> list[Counterfactual]:
    """For each goal the optimum skips (and the person has not taken over):
    solve with that goal required, and say what it costs and who pays."""
    tasks = require_tasks(inst, base)
    return counterfactuals_from(base, tasks, run_tasks(inst, tasks, workers=workers,
                                                       time_limit=time_limit, stop=stop))


def require_tasks(inst: Instance, base: SolveResult) -> list[tuple]:
    """One re-solve per goal the optimum skips (not taken over by the person),
    seeded with the plans of ``base``'s band that do that goal."""
    if base.best is None:
        return []
    skip = inst.scenario.constraints.must_skip
    plans = [base.best] + [p for p in base.band if p is not base.best]
    out = []
    for g in base.best.skipped:
        if g in skip:
            continue
        seeds = tuple(dict.fromkeys(tuple(p.actions) for p in plans if g in p.attempted))
        out.append(("require", g, None, seeds))
    return out


def counterfactuals_from(base: SolveResult, tasks: Sequence[tuple],
                         results: Sequence[SolveResult]) -> list[Counterfactual]:
    if base.best is None:
        return []
    out = [explain_skip(base.best, task[1], r) for task, r in zip(tasks, results)]
    for c in out:
        c.base_proven = base.status == Status.OPTIMAL
    return out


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
    lowered = [d for d in drops if d["goal"] not in dropped
               and f"{d['before']:.2f}" != f"{d['after']:.2f}"]
    if lowered:
        parts.append(("and lower the success of " if dropped else "it would lower the success of ")
                     + ", ".join(
            f"{d['goal']} {d['before']:.2f} -> {d['after']:.2f}" for d in lowered))
    if r.status != Status.OPTIMAL:
        parts.append(f"not proven: the search stopped early ({r.status.value})")
    return Counterfactual(gid, r.status.value, p, p.cost, change, p.success[gid], drops,
                          dropped, "; ".join(parts))
