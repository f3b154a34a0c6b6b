#!/usr/bin/env python
"""Benchmark of the full review (planner.review.review) and of the parallel
deadline sensitivity (planner.sensitivity.sensitivity).

Run from the repository root:

    .venv/bin/python bench/review.py [--quick] [--seeds 3] [--repeat 3] [--sizes 8,10]

Rows: the three case-study presets and seeded random instances
(``planner.presets.random_scenario``).  For each row the scenario is compiled
once (``Instance.build``, N world samples) OUTSIDE every timing; all timed
calls work on that same instance.  Every time shown is wall-clock
(``time.perf_counter``), the best of ``--repeat`` runs; the runs of the
variants being compared (e.g. serial and parallel) are interleaved, so a
change in the background load hits both alike.

Tables:

* full review: ``review(inst)`` with the default workers (``workers=None``:
  min(re-solves, usable_cpus())), broken down into the optimum with its band
  (``solve(inst, collect_band=True)`` timed on its own), the band size, the
  diverse plans, the re-solves (a sensitivity row per goal + a counterfactual
  per skipped goal), and the same review with ``workers=1`` (serial);
* parallel sensitivity: ``sensitivity(inst, base, workers=1)`` against
  ``workers=2`` on a precomputed base result (``solve(inst)``, not timed), both
  with a pool started for the call (cold) and with the pool that
  ``planner.sensitivity`` keeps between calls on the same world (warm);
* targets (PASS/MISS) and, when the speed-up target is missed, a breakdown
  of where the parallel time goes: per-task solve times, pool start-up, task
  imbalance (list scheduling in task order vs longest-first), the solve time
  inside the workers vs alone, and how two plain CPU-bound processes scale
  on this machine;
* schedules (``--schedule``): one warm parallel sensitivity per 8-goal
  random row with each task's start and end stamped in the process that
  ran it, drawn as a text timeline (idle time between tasks, the tail);
* A/B (``--base-rev REV``, instead of the tables above): the warm parallel
  sensitivity of ``planner/sensitivity.py`` at git revision REV (loaded
  as a module of its own, with its own pool) against the working tree's,
  and the serial one, interleaved ``--repeat`` times on each 8-goal row:
  the speed-ups of both from the best and from the median runs.

A report, not a test: it always exits 0.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Optional

from tables import f_num, table  # bench/tables.py
from planner.plan import Instance
from planner.presets import load_preset, random_scenario
from planner.review import review
from planner.samples import build_world
from planner.scenario import replace_goal
from planner.search import SolveResult, solve, usable_cpus
from planner.sensitivity import SensitivityReport, close_pool, relax_tasks, sensitivity

PRESETS = ("case-loose", "case-tight", "case-mixed")
REVIEW_TARGET_S = 1.5  # full review of each case-study assignment
SPEEDUP_TARGET = 1.8  # parallel sensitivity on 2 cores, 8 goals (issue 10, point 5)
SPEEDUP_GOALS = 8
COST_EPS = 1e-9


# ---------------------------------------------------------------------------
# Timing helpers


def timed_runs(repeat: int, fns: dict[str, Callable[[], object]]) -> tuple[dict[str, list[float]], dict[str, object]]:
    """Run every function ``repeat`` times, interleaved (a, b, a, b, ...);
    return the wall times of each and its last result."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    last: dict[str, object] = {}
    for _ in range(repeat):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            last[k] = fn()
            times[k].append(time.perf_counter() - t0)
    return times, last


def best_of(repeat: int, fns: dict[str, Callable[[], object]]) -> tuple[dict[str, float], dict[str, object]]:
    """``timed_runs``, with the least wall time of each."""
    times, last = timed_runs(repeat, fns)
    return {k: min(v) for k, v in times.items()}, last


def build(sc, samples: int) -> Instance:
    return Instance.build(sc, build_world(sc, samples=samples))


# ---------------------------------------------------------------------------
# Table 1: the full review


@dataclass
class ReviewRow:
    name: str
    kind: str  # "preset" or "random"
    goals: int
    workers: int = 0  # what workers=None resolves to
    review_s: float = 0.0
    band_s: float = 0.0
    band: int = 0
    diverse: int = 0
    resolves: int = 0
    sens_rows: int = 0
    counterfactuals: int = 0
    serial_s: float = 0.0
    status: str = ""
    notes: list[str] = field(default_factory=list)


def same_report(a: Optional[SensitivityReport], b: Optional[SensitivityReport]) -> bool:
    if a is None or b is None:
        return a is b
    ca = [(r.goal, r.cost) for r in a.rows]
    cb = [(r.goal, r.cost) for r in b.rows]
    return len(ca) == len(cb) and all(
        ga == gb and ((x is None and y is None) or
                      (x is not None and y is not None and abs(x - y) <= COST_EPS * max(1.0, abs(x))))
        for (ga, x), (gb, y) in zip(ca, cb))


def run_review_row(row: ReviewRow, inst: Instance, args) -> ReviewRow:
    t, res = best_of(args.repeat, {
        "band": lambda: solve(inst, collect_band=True),
        "review": lambda: review(inst),
        "serial": lambda: review(inst, workers=1),
    })
    row.band_s, row.review_s, row.serial_s = t["band"], t["review"], t["serial"]
    band: SolveResult = res["band"]  # type: ignore[assignment]
    rv = res["review"]
    rs = res["serial"]
    row.band = len(band.band)
    row.status = rv.result.status.value
    row.diverse = len(rv.diverse)
    row.sens_rows = len(rv.sensitivity.rows) if rv.sensitivity is not None else 0
    row.counterfactuals = len(rv.skipped)
    row.resolves = row.sens_rows + row.counterfactuals
    row.workers = max(1, min(row.resolves, usable_cpus()))
    if not same_report(rv.sensitivity, rs.sensitivity):
        row.notes.append("serial and parallel reviews give different sensitivity tables")
    if [c.cost for c in rv.skipped] != [c.cost for c in rs.skipped]:
        row.notes.append("serial and parallel reviews give different counterfactuals")
    if rv.best is None:
        row.notes.append(f"no plan (status {row.status})")
    return row


# ---------------------------------------------------------------------------
# Table 2: parallel sensitivity


@dataclass
class SensRow:
    name: str
    kind: str
    goals: int
    tasks: int = 0
    serial_s: float = 0.0
    parallel_s: float = 0.0  # warm: the pool kept from an earlier call (every re-plan after the first)
    cold_s: float = 0.0  # cold: the pool started for this call
    workers: int = 2
    notes: list[str] = field(default_factory=list)
    diag: Optional["Diagnosis"] = None

    @property
    def speedup(self) -> float:
        return self.serial_s / self.parallel_s if self.parallel_s > 0 else math.nan

    @property
    def cold_speedup(self) -> float:
        return self.serial_s / self.cold_s if self.cold_s > 0 else math.nan


def run_sens_row(row: SensRow, inst: Instance, args) -> SensRow:
    base = solve(inst)  # precomputed, not timed
    row.tasks = len(relax_tasks(inst))
    row.workers = args.workers
    def cold():
        close_pool()
        return sensitivity(inst, base, workers=args.workers)

    t, res = best_of(args.repeat, {
        "serial": lambda: sensitivity(inst, base, workers=1),
        "cold": cold,
        "parallel": lambda: sensitivity(inst, base, workers=args.workers),
    })
    row.serial_s, row.parallel_s, row.cold_s = t["serial"], t["parallel"], t["cold"]
    if not same_report(res["serial"], res["parallel"]):  # type: ignore[arg-type]
        row.notes.append("serial and parallel sensitivity tables differ")
    return row


# ---------------------------------------------------------------------------
# Diagnosis of the parallel speed-up

_DIAG_INST: Optional[Instance] = None


def _diag_init(inst: Instance) -> None:
    global _DIAG_INST
    _DIAG_INST = inst


def _relax_solve(inst: Instance, task: tuple) -> SolveResult:
    """What one sensitivity task does (planner.sensitivity), through the
    public API: the goal's t_max raised, solved again on the same samples."""
    _, gid, t_max = task[:3]
    seeds = task[3] if len(task) > 3 else ()
    return solve(inst.with_scenario(replace_goal(inst.scenario, gid, t_max=t_max)),
                 incumbents=seeds)


def _timed_in_worker(task: tuple) -> tuple[int, float, float, float]:
    """(pid, start, end, cpu seconds) of one task solved in a worker."""
    assert _DIAG_INST is not None
    c0 = time.process_time()
    t0 = time.perf_counter()
    _relax_solve(_DIAG_INST, task)
    return os.getpid(), t0, time.perf_counter(), time.process_time() - c0


def _noop(_: int) -> int:
    return os.getpid()


def _burn(n: int) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i * i
    return time.perf_counter() - t0


def list_schedule(durations: list[float], workers: int) -> float:
    """Makespan when each task, in the given order, goes to the first free
    worker (what ProcessPoolExecutor.map with chunksize=1 does)."""
    free = [0.0] * workers
    for d in durations:
        k = min(range(workers), key=free.__getitem__)
        free[k] += d
    return max(free)


@dataclass
class Diagnosis:
    task_s: list[float]  # each task alone, serial, in task order (best of repeat)
    task_cpu_s: list[float]  # their CPU times (same runs)
    pool_s: float  # start a pool (fork, initializer) + one no-op per worker + shut down
    in_order_s: float  # list-scheduling makespan, task order
    lpt_s: float  # list-scheduling makespan, longest first
    pool_wall_s: float  # own pool running the tasks (incl. start-up)
    first_start_s: float  # pool creation -> first task starts in a worker
    worker_task_s: float  # sum of the task wall times inside the workers
    worker_cpu_s: float  # sum of their CPU times
    worker_busy: list[float]  # busy seconds per worker
    tail_s: float  # last worker finishes - first worker finishes

    @property
    def sum_s(self) -> float:
        return sum(self.task_s)

    @property
    def bound_in_order(self) -> float:
        """Best possible speed-up given the imbalance and the pool start-up."""
        return self.sum_s / (self.in_order_s + self.pool_s)

    @property
    def bound_lpt(self) -> float:
        """The same bound with the tasks dispatched longest first."""
        return self.sum_s / (self.lpt_s + self.pool_s)

    @property
    def inflation(self) -> float:
        """Solve wall time inside the (concurrent) workers / the same tasks alone."""
        return self.worker_task_s / self.sum_s if self.sum_s > 0 else math.nan

    @property
    def cpu_share(self) -> float:
        """CPU time the workers got while solving / their wall time (1.00: a
        full core each; 0.50: sharing the cores with as many other processes)."""
        return self.worker_cpu_s / self.worker_task_s if self.worker_task_s > 0 else math.nan

    @property
    def cpu_inflation(self) -> float:
        """CPU seconds per task in the workers / alone: the cost of running
        two solves at once that time-slicing does not explain (caches, SMT)."""
        c = sum(self.task_cpu_s)
        return self.worker_cpu_s / c if c > 0 else math.nan


def diagnose(inst: Instance, args) -> Diagnosis:
    tasks = relax_tasks(inst)
    w = args.workers
    task_s = [math.inf] * len(tasks)
    task_cpu_s = [math.inf] * len(tasks)
    for _ in range(args.repeat):
        for k, task in enumerate(tasks):
            c0 = time.process_time()
            t0 = time.perf_counter()
            _relax_solve(inst, task)
            task_s[k] = min(task_s[k], time.perf_counter() - t0)
            task_cpu_s[k] = min(task_cpu_s[k], time.process_time() - c0)
    ctx = multiprocessing.get_context("fork")
    pool_s = math.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=w, mp_context=ctx, initializer=_diag_init,
                                 initargs=(inst,)) as ex:
            list(ex.map(_noop, range(w), chunksize=1))
        pool_s = min(pool_s, time.perf_counter() - t0)
    best: Optional[tuple] = None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=w, mp_context=ctx, initializer=_diag_init,
                                 initargs=(inst,)) as ex:
            out = list(ex.map(_timed_in_worker, tasks, chunksize=1))
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, t0, out)
    assert best is not None
    wall, t0, out = best
    busy: dict[int, float] = {}
    ends: dict[int, float] = {}
    for pid, s, e, _ in out:
        busy[pid] = busy.get(pid, 0.0) + (e - s)
        ends[pid] = max(ends.get(pid, 0.0), e)
    return Diagnosis(
        task_s=task_s, task_cpu_s=task_cpu_s, pool_s=pool_s,
        in_order_s=list_schedule(task_s, w),
        lpt_s=list_schedule(sorted(task_s, reverse=True), w),
        pool_wall_s=wall,
        first_start_s=min(s for _, s, _, _ in out) - t0,
        worker_task_s=sum(e - s for _, s, e, _ in out),
        worker_cpu_s=sum(c for *_, c in out),
        worker_busy=sorted(busy.values(), reverse=True),
        tail_s=(max(ends.values()) - min(ends.values())) if len(ends) > 1 else 0.0,
    )


_TRACE = None  # a fork SimpleQueue while schedule() runs: (pid, goal, start, end) per task


def _traced_run(task, inst, *args, **kwargs):
    t0 = time.perf_counter()
    r = _ORIG_RUN(task, inst, *args, **kwargs)
    if _TRACE is not None:
        _TRACE.put((os.getpid(), task[1], t0, time.perf_counter()))
    return r


_ORIG_RUN = None


def schedule(inst: Instance, args) -> str:
    """One warm parallel sensitivity() with every task's start and end
    stamped in the process that ran it (planner.sensitivity._run wrapped
    before the pool forks), drawn as a text timeline: one line per process,
    a letter per task (its goal's last character), '.' idle; the fastest of
    ``--repeat`` runs is drawn."""
    global _TRACE, _ORIG_RUN
    import planner.sensitivity as sens
    base = solve(inst)
    close_pool()
    _ORIG_RUN = sens._run
    _TRACE = multiprocessing.get_context("fork").SimpleQueue()
    sens._run = _traced_run
    try:
        sensitivity(inst, base, workers=args.workers)  # the pool is up (warm)
        while not _TRACE.empty():
            _TRACE.get()
        best = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            sensitivity(inst, base, workers=args.workers)
            wall = time.perf_counter() - t0
            ev = []
            while not _TRACE.empty():
                ev.append(_TRACE.get())
            if best is None or wall < best[0]:
                best = (wall, t0, ev)
    finally:
        sens._run = _ORIG_RUN
        _TRACE = None
        close_pool()
    assert best is not None
    wall, t0, ev = best
    width = 100
    ms = wall * 1000.0 / width
    me = os.getpid()
    lines = []
    for pid in sorted({e[0] for e in ev}, key=lambda p: (p != me, p)):
        row = ["."] * width
        mine = sorted((e for e in ev if e[0] == pid), key=lambda e: e[2])
        for _, g, a, b in mine:
            for c in range(int((a - t0) * 1000 / ms), min(width, int((b - t0) * 1000 / ms) + 1)):
                row[c] = str(g)[-1]
        busy = sum(b - a for _, _, a, b in mine)
        gaps = [(b2 - a1) * 1000 for (_, _, _, a1), (_, _, b2, _) in zip(mine, mine[1:])]
        lines.append(f"  {'this' if pid == me else 'pool'} |{''.join(row)}| busy "
                     f"{busy * 1000:.1f} ms, idle between tasks "
                     f"{sum(gaps):.1f} ms, last end {(mine[-1][3] - t0) * 1000:.1f} ms")
    tasks = " ".join(f"{g}:{(a - t0) * 1000:.1f}-{(b - t0) * 1000:.1f}"
                     for _, g, a, b in sorted(ev, key=lambda e: e[2]))
    return (f"  wall {wall * 1000:.1f} ms, {ms:.2f} ms per column\n" + "\n".join(lines)
            + f"\n  tasks (start-end ms): {tasks}")


@dataclass
class MachineCheck:
    one_s: float  # one CPU-bound burn alone
    two_s: float  # two of them in two processes at once

    @property
    def scaling(self) -> float:
        return 2 * self.one_s / self.two_s


def machine_check(repeat: int, n: int = 4_000_000) -> MachineCheck:
    """How two plain CPU-bound Python processes scale here (no planner code);
    the best of at least 5 runs each (one burn takes ~0.2 s)."""
    repeat = max(repeat, 5)
    ctx = multiprocessing.get_context("fork")
    one = two = math.inf
    with ProcessPoolExecutor(max_workers=2, mp_context=ctx) as ex:
        list(ex.map(_noop, range(2)))  # pool already up: only the burns are timed
        for _ in range(repeat):
            t0 = time.perf_counter()
            ex.submit(_burn, n).result()
            one = min(one, time.perf_counter() - t0)
            t0 = time.perf_counter()
            list(ex.map(_burn, [n, n], chunksize=1))
            two = min(two, time.perf_counter() - t0)
    return MachineCheck(one, two)


# ---------------------------------------------------------------------------
# Formatting: bench/tables.py


def review_table(rows: list[ReviewRow]) -> str:
    headers = ["instance", "goals", "status", "review s", "workers", "opt+band s", "band",
               "diverse", "re-solves", "(sens+cf)", "rest s", "serial review s",
               "serial/review"]
    body = []
    for r in rows:
        body.append([
            r.name, str(r.goals), r.status, f_num(r.review_s, ".3f"), str(r.workers),
            f_num(r.band_s, ".3f"), str(r.band), str(r.diverse), str(r.resolves),
            f"{r.sens_rows}+{r.counterfactuals}", f_num(r.review_s - r.band_s, ".3f"),
            f_num(r.serial_s, ".3f"), f_num(r.serial_s / r.review_s if r.review_s else None, ".2f"),
        ])
    return table(headers, body, right={1, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12})


def sens_table(rows: list[SensRow]) -> str:
    headers = ["instance", "goals", "tasks", "serial s", "cold parallel s", "cold speed-up",
               "warm parallel s", "warm speed-up", "workers"]
    body = [[r.name, str(r.goals), str(r.tasks), f_num(r.serial_s, ".3f"),
             f_num(r.cold_s, ".3f"), f_num(r.cold_speedup, ".2f"),
             f_num(r.parallel_s, ".3f"), f_num(r.speedup, ".2f"), str(r.workers)]
            for r in rows]
    return table(headers, body, right={1, 2, 3, 4, 5, 6, 7, 8})


def diag_tables(rows: list[SensRow], workers: int) -> str:
    """Two tables: the schedule (imbalance, start-up) and the workers (contention)."""
    h1 = ["instance", "tasks", "sum s", "sum cpu s", "min task s", "max task s", "pool s",
          "in-order s", "longest-first s", "bound", "bound LPT", "measured"]
    h2 = ["instance", "own pool s", "1st task at s", "in-worker sum s", "in-worker cpu s",
          "inflation", "cpu share", "cpu inflation", "busy per worker s", "tail s"]
    b1, b2 = [], []
    for r in rows:
        d = r.diag
        if d is None:
            continue
        b1.append([
            r.name, str(len(d.task_s)), f_num(d.sum_s, ".3f"), f_num(sum(d.task_cpu_s), ".3f"),
            f_num(min(d.task_s), ".3f"), f_num(max(d.task_s), ".3f"), f_num(d.pool_s, ".3f"),
            f_num(d.in_order_s, ".3f"), f_num(d.lpt_s, ".3f"), f_num(d.bound_in_order, ".2f"),
            f_num(d.bound_lpt, ".2f"), f_num(r.speedup, ".2f"),
        ])
        b2.append([
            r.name, f_num(d.pool_wall_s, ".3f"), f_num(d.first_start_s, ".3f"),
            f_num(d.worker_task_s, ".3f"), f_num(d.worker_cpu_s, ".3f"),
            f_num(d.inflation, ".2f"), f_num(d.cpu_share, ".2f"), f_num(d.cpu_inflation, ".2f"),
            "/".join(f"{x:.3f}" for x in d.worker_busy), f_num(d.tail_s, ".3f"),
        ])
    return (table(h1, b1, right=set(range(1, len(h1)))) + "\n\n"
            + table(h2, b2, right=set(range(1, len(h2)))))


def summary(rrows: list[ReviewRow], srows: list[SensRow], machines: list[MachineCheck]) -> str:
    out: list[list[str]] = []

    def add(target: str, measured: str, ok: Optional[bool]) -> None:
        out.append([target, measured, "n/a" if ok is None else ("PASS" if ok else "MISS")])

    for r in rrows:
        if r.kind == "preset":
            add(f"full review of {r.name} <= {REVIEW_TARGET_S:g} s",
                f"{r.review_s:.3f} s ({r.workers} workers; serial {r.serial_s:.3f} s)",
                r.review_s <= REVIEW_TARGET_S)
    rs = [r for r in srows if r.kind == "random" and r.goals == SPEEDUP_GOALS]
    target = (f"parallel sensitivity >= {SPEEDUP_TARGET:g}x serial on 2 cores "
              f"for {SPEEDUP_GOALS} goals")
    if not rs:
        add(target, "not run", None)
    else:
        worst = min(rs, key=lambda r: r.speedup)
        each = ", ".join(f"{r.name} {r.speedup:.2f}x ({r.serial_s:.3f}/{r.parallel_s:.3f} s, "
                         f"cold {r.cold_speedup:.2f}x)" for r in rs)
        scaling = "/".join(f"{m.scaling:.2f}x" for m in machines)
        add(target, f"warm pool: worst {worst.speedup:.2f}x ({worst.name}); {each}; two plain "
                    f"CPU-bound processes scale {scaling} here (start/end)",
            all(r.speedup >= SPEEDUP_TARGET for r in rs))
    return table(["target", "measured", "result"], out, right=set())


# ---------------------------------------------------------------------------


def parse_args(argv: Optional[list[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="smoke run: 8-goal random rows only, one seed, 2 repeats (presets included)")
    p.add_argument("--sizes", default="8,10",
                   help="goal counts of the random rows of the full-review table (default 8,10)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per size: 0..SEEDS-1 (default 3)")
    p.add_argument("--repeat", type=int, default=None,
                   help="runs of each timed call; the best is shown (default 3; 2 with --quick)")
    p.add_argument("--sens-sizes", default=str(SPEEDUP_GOALS),
                   help=f"goal counts of the random rows of the parallel-sensitivity table "
                        f"(default {SPEEDUP_GOALS}; the target is judged on {SPEEDUP_GOALS})")
    p.add_argument("--workers", type=int, default=2,
                   help="workers of the parallel sensitivity (default 2)")
    p.add_argument("--samples", type=int, default=1000, help="world samples N (default 1000)")
    p.add_argument("--no-presets", action="store_true", help="skip the case-study rows")
    p.add_argument("--diagnose", choices=("auto", "always", "never"), default="auto",
                   help="speed-up breakdown: when the target is missed (auto), always, never")
    p.add_argument("--base-rev", default=None, metavar="REV",
                   help="only an A/B of the warm parallel sensitivity: planner/sensitivity.py "
                        "at git revision REV against the working tree's (use --repeat 15)")
    p.add_argument("--schedule", action="store_true",
                   help="draw the task schedule of one warm parallel sensitivity per "
                        f"{SPEEDUP_GOALS}-goal random row (per-task start/end in each process)")
    a = p.parse_args(argv)
    a.size_list = [int(s) for s in a.sizes.split(",") if s.strip()]
    a.sens_list = [int(s) for s in a.sens_sizes.split(",") if s.strip()]
    if a.quick:
        a.size_list = [SPEEDUP_GOALS]
        a.sens_list = [SPEEDUP_GOALS]
        a.seeds = 1
    if a.repeat is None:
        a.repeat = 2 if a.quick else 3
    a.repeat = max(1, a.repeat)
    return a


def ab_parallel(args) -> int:
    """--base-rev: the two versions' warm parallel sensitivity and the
    serial one, interleaved, on the same instance and base result."""
    import importlib.util
    import statistics

    import planner.sensitivity as new
    from bnb_nodes import base_file  # bench/bnb_nodes.py

    path = base_file(args.base_rev, "planner/sensitivity.py")
    try:
        spec = importlib.util.spec_from_file_location("planner._sensitivity_base", path)
        old = importlib.util.module_from_spec(spec)
        old.__package__ = "planner"
        sys.modules[spec.name] = old
        spec.loader.exec_module(old)
    finally:
        os.unlink(path)
    rows = []
    for n in args.sens_list:
        for seed in range(args.seeds):
            name = f"random-{n}-{seed}"
            print(f"[a/b] {name} ...", file=sys.stderr, flush=True)
            inst = build(random_scenario(n, seed, samples=args.samples), args.samples)
            base = solve(inst)
            fns = {"serial": lambda: new.sensitivity(inst, base, workers=1),
                   "base": lambda: old.sensitivity(inst, base, workers=args.workers),
                   "new": lambda: new.sensitivity(inst, base, workers=args.workers)}
            fns["base"](), fns["new"]()  # both pools up (warm)
            t, _ = timed_runs(args.repeat, fns)
            old.close_pool()
            new.close_pool()
            best = {k: min(v) for k, v in t.items()}
            med = {k: statistics.median(v) for k, v in t.items()}
            rows.append([name, str(len(relax_tasks(inst))), f_num(best["serial"], ".3f"),
                         f_num(best["base"], ".3f"), f_num(best["new"], ".3f"),
                         f"{best['serial'] / best['base']:.2f}", f"{best['serial'] / best['new']:.2f}",
                         f"{med['serial'] / med['base']:.2f}", f"{med['serial'] / med['new']:.2f}"])
    print(f"Parallel sensitivity A/B: planner/sensitivity.py at {args.base_rev} (base) vs the "
          f"working tree (new), workers={args.workers}, warm pools, N = {args.samples}; serial, "
          f"base and new interleaved {args.repeat} times; speed-up = serial / parallel, from the "
          f"best runs and from the medians")
    print()
    print(table(["instance", "tasks", "serial s", "base s", "new s", "base x (best)",
                 "new x (best)", "base x (median)", "new x (median)"], rows,
                right=set(range(1, 9))))
    return 0


def main(argv: Optional[list[str]] = None) -> int:
    args = parse_args(argv)
    if args.base_rev:
        return ab_parallel(args)
    t_all = time.perf_counter()
    load0 = os.getloadavg()
    machine0 = machine_check(args.repeat)

    # instances, built once each (outside all timings)
    insts: dict[str, tuple[str, Instance]] = {}
    order_review: list[str] = []
    order_sens: list[str] = []
    if not args.no_presets:
        for name in PRESETS:
            insts[name] = ("preset", build(load_preset(name), args.samples))
            order_review.append(name)
            order_sens.append(name)
    for n in sorted(set(args.size_list) | set(args.sens_list)):
        for seed in range(args.seeds):
            name = f"random-{n}-{seed}"
            insts[name] = ("random", build(random_scenario(n, seed, samples=args.samples),
                                           args.samples))
            if n in args.size_list:
                order_review.append(name)
            if n in args.sens_list:
                order_sens.append(name)

    rrows: list[ReviewRow] = []
    for k, name in enumerate(order_review, 1):
        kind, inst = insts[name]
        print(f"[review {k}/{len(order_review)}] {name} ...", file=sys.stderr, flush=True)
        r = run_review_row(ReviewRow(name, kind, inst.n_goals), inst, args)
        rrows.append(r)
        print(f"    review {r.review_s:.3f} s, serial {r.serial_s:.3f} s", file=sys.stderr,
              flush=True)

    srows: list[SensRow] = []
    for k, name in enumerate(order_sens, 1):
        kind, inst = insts[name]
        print(f"[sensitivity {k}/{len(order_sens)}] {name} ...", file=sys.stderr, flush=True)
        r = run_sens_row(SensRow(name, kind, inst.n_goals), inst, args)
        srows.append(r)
        print(f"    serial {r.serial_s:.3f} s, parallel {r.parallel_s:.3f} s, "
              f"{r.speedup:.2f}x", file=sys.stderr, flush=True)

    target_rows = [r for r in srows if r.kind == "random" and r.goals == SPEEDUP_GOALS]
    missed = any(r.speedup < SPEEDUP_TARGET for r in target_rows)
    do_diag = args.diagnose == "always" or (args.diagnose == "auto" and missed)
    if do_diag:
        for r in srows:
            print(f"[diagnose] {r.name} ...", file=sys.stderr, flush=True)
            r.diag = diagnose(insts[r.name][1], args)
    schedules: list[tuple[str, str]] = []
    if args.schedule:
        for r in target_rows:
            print(f"[schedule] {r.name} ...", file=sys.stderr, flush=True)
            schedules.append((r.name, schedule(insts[r.name][1], args)))
    machine = machine_check(args.repeat)  # again at the end: the load may have changed

    print(f"Fetchwise review benchmark: N = {args.samples} samples; each Instance built once "
          f"per row, outside the timings; every time is wall-clock, the best of "
          f"{args.repeat} run(s), the compared variants interleaved; usable CPUs "
          f"{usable_cpus()} (os.cpu_count() {os.cpu_count()}); load average at start "
          f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    print()
    print("Full review: review(inst) with the default workers (workers=None -> "
          "min(re-solves, usable CPUs)); opt+band s = solve(inst, collect_band=True) alone; "
          "re-solves = sensitivity rows + counterfactuals (sens+cf); rest s = review s - "
          "opt+band s (diverse selection, re-solves, pool start-up); serial review s = "
          "review(inst, workers=1)")
    print()
    print(review_table(rrows))
    print()
    print(f"Parallel sensitivity: sensitivity(inst, base, workers=1) vs workers={args.workers} "
          "on a precomputed base = solve(inst) (not timed); cold = the worker pool started "
          "for the call (close_pool() first: what the first review of a world waits for), "
          "warm = the pool kept from the call before (every re-plan after the first); "
          "speed-up = serial s / parallel s; the target is judged on the warm pool")
    print()
    print(sens_table(srows))
    print()
    print("Targets")
    print()
    print(summary(rrows, srows, [machine0, machine]))
    if do_diag:
        print()
        print(f"Where the parallel time goes ({args.workers} workers; relax tasks only, the same "
              "tasks as sensitivity(); times are the best of the repeats)")
        print("  sum s = the tasks solved one after the other in this process; pool s = start "
              "a fork pool with the instance in its initializer, one no-op per worker, shut "
              "down; in-order s / longest-first s = makespan of the measured task times on "
              f"{args.workers} workers dispatched in task order (what ex.map(chunksize=1) "
              "does) / longest first; bound = sum / (in-order + pool), the best speed-up "
              "possible from imbalance and start-up alone (bound LPT: dispatched longest "
              "first); own pool s = the same tasks in a "
              "fresh pool of this script, timed inside the workers: 1st task at s = pool "
              "creation to the first task start, in-worker sum/cpu s = the tasks' wall/CPU "
              "time there, inflation = in-worker sum / sum (1.00: the workers solve as fast "
              "as one process alone), cpu share = in-worker cpu / in-worker sum (1.00: each "
              "worker had a full core; 0.50: the cores were shared with other processes), "
              "cpu inflation = in-worker cpu / sum cpu (above 1.00: a solve costs more CPU "
              "when two run at once), tail s = last worker done - first worker done; "
              "measured = the speed-up of the table above")
        print()
        print(diag_tables(srows, args.workers))
    if schedules:
        print()
        print(f"Schedules: one warm sensitivity(inst, base, workers={args.workers}), the "
              "fastest of the repeats; each task stamped where it ran (this = the calling "
              "process, which solves too; pool = a worker); letter = the task's goal")
        for name, text in schedules:
            print()
            print(name)
            print(text)
    print()
    for when, m in (("start", machine0), ("end", machine)):
        print(f"Machine check at the {when} (no planner code): one CPU-bound Python loop alone "
              f"{m.one_s:.3f} s, two at once in two processes {m.two_s:.3f} s: 2 processes "
              f"deliver {m.scaling:.2f}x the throughput of one (2.00 = two full cores; lower: "
              f"other processes share the cores)")
    notes = [(r.name, n) for r in [*rrows, *srows] for n in r.notes]
    if notes:
        print()
        print("Notes")
        for name, n in notes:
            print(f"  {name}: {n}")
    load1 = os.getloadavg()
    print()
    print(f"total wall time {time.perf_counter() - t_all:.1f} s; load average at end "
          f"{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
