#!/usr/bin/env python
"""A/B of the branch and bound's node cost and memory (issue 10, points 3 and 4).

Run from the repository root:

    .venv/bin/python bench/bnb_nodes.py [--quick] [--base-rev 0efdbf4] [--time-limit 60]

For each row both versions of ``planner/search/bnb.py`` (the working tree's
and the one at ``--base-rev``) solve the same instance (same seed, N = 1000
samples) with the greedy incumbent, each in a fresh child process, the two
alternating, so that each reports its own peak resident memory
(``ru_maxrss``) besides nodes, seconds and cost.  Exactness shows as "same":
both versions must expand the same nodes and return the same plan and cost
("same cost": both proven, the same optimal cost, other nodes; what a change
of the bound gives).
The seconds ratio is base / new (above 1: the new version is faster).

``peak_rss_mib``, ``PeakMemory`` and ``time_bytes_mib`` are small helpers
for other benches (bench/search.py): the process's peak resident memory so
far, the most memory a process and its children held at once while a search
ran, and the most bytes of sample times a search's nodes held at once
(``peak_time_bytes``).

A report, not a test: it always exits 0.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional

from tables import f_num, table  # bench/tables.py

ROOT = Path(__file__).resolve().parent.parent


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far plus that of the largest
    of its children that ended (the search's partner and local-search
    helpers run beside it), MiB (Linux: ru_maxrss in KiB)."""
    return (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            + resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024.0


class PeakMemory:
    """The most memory this process and its descendants (the search's
    partner and local-search helpers) held at once while it was entered:
    the sum of their proportional set sizes (Linux ``Pss`` of
    /proc/PID/smaps_rollup: a page they share after a fork counts once,
    split among them), sampled by a process of its own (``python -c``, not
    a fork, so that it shares no pages; left out of the sum): a thread of
    the measured process slowed the search it measured, wide-20-1 within
    1 % at 5.53-5.62 s against 4.99-5.13 s without it.  The kernel walks
    every mapped page for it: a sample of wide-20-1's processes took
    4-23 ms of CPU (about 15 ms a GiB), so sampling every 50 ms took
    20-30 % of a core from the search measured (a full run of
    bench/search.py: 21-23 % while wide-20-1's two local searches ran on
    the two cores, 27-30 % late in the wide-20 rows).  So a sample waits at
    least ``interval`` s and at least ``1 / DUTY - 1`` times the CPU the
    last one took (the sampler takes at most ``DUTY`` of a core: 0.5 s
    apart at 10 ms a sample, 1.1 s at 23 ms); a peak shorter than that
    may be missed, or read low by what the search added since (its memory
    grows up to about 100 MiB/s as the branch and bound starts on 20
    goals, about 15 MiB/s later).  Entering it first gives the heap the process
    freed back to the system (``trim_heap``), so that an earlier search's
    garbage does not count.  ``mib``: the peak in MiB (None: /proc not
    readable); ``added_mib``: the peak over what the process held when
    entered."""

    DUTY = 0.02  # the most of a core the sampler takes

    def __init__(self, interval: float = 0.05):
        self.interval = interval
        self.peak_kib: Optional[int] = None
        self.before_kib: Optional[int] = None  # when entered (after trim_heap)
        self._sampler: Optional[subprocess.Popen] = None

    @staticmethod
    def _tree(pid: int) -> list[int]:
        out, todo = [], [pid]
        while todo:
            p = todo.pop()
            out.append(p)
            try:
                for tid in os.listdir(f"/proc/{p}/task"):
                    with open(f"/proc/{p}/task/{tid}/children") as f:
                        todo.extend(int(c) for c in f.read().split())
            except OSError:  # it ended meanwhile
                pass
        return out

    @classmethod
    def sample_kib(cls, pid: Optional[int] = None, leave_out: int = -1) -> Optional[int]:
        """The summed Pss of process ``pid`` (this one) and its descendants
        now, but ``leave_out`` (the sampler), KiB."""
        total, seen = 0, False
        for p in cls._tree(os.getpid() if pid is None else pid):
            if p == leave_out:
                continue
            try:
                with open(f"/proc/{p}/smaps_rollup") as f:
                    for line in f:
                        if line.startswith("Pss:"):
                            total += int(line.split()[1])
                            seen = True
                            break
            except OSError:  # it ended meanwhile, or no such file (not Linux)
                pass
        return total if seen else None

    @classmethod
    def serve(cls, pid: int, interval: float) -> None:
        """The sampler's loop: the peak of ``pid``'s tree (without this
        process) until its standard input closes, then the peak on its
        standard output (KiB, or nothing)."""
        import select

        me, peak = os.getpid(), None
        while True:
            cpu = time.process_time()
            k = cls.sample_kib(pid, me)
            took = time.process_time() - cpu  # the kernel's page walk counts here
            if k is not None and (peak is None or k > peak):
                peak = k
            wait = max(interval, took * (1.0 / cls.DUTY - 1.0))
            if select.select([sys.stdin], [], [], wait)[0]:
                break  # closed (or written to): the caller samples the end itself
        print("" if peak is None else peak, flush=True)

    def _note(self, k: Optional[int]) -> None:
        if k is not None and (self.peak_kib is None or k > self.peak_kib):
            self.peak_kib = k

    def __enter__(self) -> "PeakMemory":
        trim_heap()
        self.before_kib = self.sample_kib()
        self._note(self.before_kib)
        here = os.path.dirname(os.path.abspath(__file__))
        code = (f"import sys; sys.path.insert(0, {here!r}); import bnb_nodes; "
                f"bnb_nodes.PeakMemory.serve({os.getpid()}, {self.interval!r})")
        self._sampler = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, text=True)
        return self

    def __exit__(self, *exc) -> None:
        sp, self._sampler = self._sampler, None
        if sp is not None:
            self._note(self.sample_kib(leave_out=sp.pid))  # the end (its last sample may be older)
            out, _ = sp.communicate()  # closes its input: it answers with its peak
            if out.strip():
                self._note(int(out))

    @property
    def mib(self) -> Optional[float]:
        return None if self.peak_kib is None else self.peak_kib / 1024.0

    @property
    def added_mib(self) -> Optional[float]:
        """The peak over what the process held when entered: the search's own."""
        if self.peak_kib is None or self.before_kib is None:
            return None
        return (self.peak_kib - self.before_kib) / 1024.0


def trim_heap() -> None:
    """Give the memory the process freed back to the system (glibc's
    malloc_trim), so that what an earlier search freed does not count in the
    next one's peak; nothing where there is no glibc."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def time_bytes_mib(result) -> Optional[float]:
    """The most MiB of sample times the search's nodes held at once."""
    b = getattr(result, "peak_time_bytes", None)
    return None if not b else b / 2**20


CHILD = r"""
import importlib.util, json, resource, sys, time
sys.path.insert(0, sys.argv[1])
from planner.plan import Instance
from planner.presets import random_scenario
from planner.samples import build_world
from planner.search.stop import MaxRuntime
kind, n, seed, N, limit, path = sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), float(sys.argv[6]), sys.argv[7]
if path == "-":
    from planner.search import bnb as mod
else:
    spec = importlib.util.spec_from_file_location("planner.search._bnb_base", path)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "planner.search"
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
kw = {"window_minutes": (10.0, 25.0)} if kind == "wide" else {}
sc = random_scenario(n, seed, samples=N, **kw)
inst = Instance.build(sc, build_world(sc, samples=N))
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
kw = {} if path != "-" or sys.argv[8] == "-" else {"compact_from": int(sys.argv[8])}
r = mod.BranchAndBound(inst, **kw).solve(stop=MaxRuntime(limit), incumbent_actions=mod.greedy_plan(inst))
s = time.perf_counter() - t
print(json.dumps({"nodes": r.nodes, "s": s, "cost": r.best.cost, "status": r.status.value,
                  "plan": [list(a) for a in r.best.actions],
                  "rss0": rss0 / 1024, "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "times_mib": getattr(r, "peak_time_bytes", 0) / 2**20}))
"""


def run_json(code: str, *args) -> dict:
    """Run ``code`` in a fresh interpreter with the repository root and
    ``args`` as its argv; its last line of output is a JSON object."""
    out = subprocess.run([sys.executable, "-c", code, str(ROOT), *map(str, args)],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def base_file(rev: str, path: str) -> str:
    """The file ``path`` at git revision ``rev``, written to a temporary file
    (the caller unlinks it)."""
    src = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    with tempfile.NamedTemporaryFile("w", suffix="_" + Path(path).name, delete=False) as f:
        f.write(src)
    return f.name


def run_child(kind: str, n: int, seed: int, N: int, limit: float, path: str,
              compact_from: Optional[int] = None) -> dict:
    return run_json(CHILD, kind, n, seed, N, limit, path,
                    "-" if compact_from is None else compact_from)


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="normal 10 and wide 8, one seed")
    p.add_argument("--base-rev", default="0efdbf4", help="git revision of the baseline bnb.py")
    p.add_argument("--rows", default="normal-10,normal-12,wide-10",
                   help="family-goals, comma separated (default normal-10,normal-12,wide-10)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--samples", type=int, default=1000)
    p.add_argument("--time-limit", type=float, default=60.0)
    p.add_argument("--compact-from", type=int, default=None,
                   help="the new version's compact_from (bytes; default: its COMPACT_FROM)")
    args = p.parse_args(argv)
    rows = [r.split("-") for r in ("normal-10,wide-8" if args.quick else args.rows).split(",")]
    seeds = 1 if args.quick else args.seeds
    base_path = base_file(args.base_rev, "planner/search/bnb.py")
    out = []
    for kind, n in rows:
        for seed in range(seeds):
            name = f"{kind}-{n}-{seed}"
            print(f"{name} ...", file=sys.stderr, flush=True)
            base = run_child(kind, int(n), seed, args.samples, args.time_limit, base_path)
            new = run_child(kind, int(n), seed, args.samples, args.time_limit, "-",
                            args.compact_from)
            same_cost = abs(base["cost"] - new["cost"]) <= 1e-9 * max(1.0, base["cost"])
            same = base["nodes"] == new["nodes"] and base["plan"] == new["plan"] and same_cost
            out.append([name, base["status"], new["status"], str(base["nodes"]), str(new["nodes"]),
                        f_num(base["s"], ".2f"), f_num(new["s"], ".2f"),
                        f_num(base["s"] / new["s"], ".2f"),
                        f_num(base["rss"] - base["rss0"], ".0f"), f_num(new["rss"] - new["rss0"], ".0f"),
                        f_num(new["times_mib"], ".0f"),
                        "yes" if same else "cut (time limit)"
                        if not base["status"] == new["status"] == "optimal"
                        else "same cost" if same_cost else "NO"])
    Path(base_path).unlink()
    print(f"branch and bound A/B: base {args.base_rev} vs working tree, N = {args.samples}, "
          f"limit {args.time_limit:g} s, greedy incumbent, each run in its own process"
          + ("" if args.compact_from is None else f", new compact_from {args.compact_from}"))
    print()
    print(table(["row", "base", "new", "base nodes", "new nodes", "base s", "new s", "ratio",
                 "base +MiB", "new +MiB", "new times MiB", "same"], out, set(range(3, 11))))
    print()
    print("+MiB: peak resident memory of the solve above the process's before it "
          "(ru_maxrss); times MiB: the most the nodes' sample times held at once")
    return 0


if __name__ == "__main__":
    sys.exit(main())
