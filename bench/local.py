#!/usr/bin/env python
"""A/B of the local search's speed (issue 10, point 1: planner/search/local.py).

Run from the repository root:

    .venv/bin/python bench/local.py [--quick] [--base-rev dea13fb] [--rounds 40] [--repeat 3]

For each row both versions of ``planner/search/local.py`` (the working
tree's and the one at ``--base-rev``) run the same number of rounds from the
greedy plan on the same instance (same seed, N = 1000 samples), each in a
fresh child process, the two alternating, ``--repeat`` times; the fastest run
of each is shown.  A round count, not a time, fixes the work: the search is
deterministic, so two versions that make the same moves show the same
evaluations and the same plan ("same": yes; "same plan": the same plan
after fewer evaluations, e.g. candidates that would fail no longer tried);
the seconds ratio is base / new
(above 1: the new version is faster).

A report, not a test: it always exits 0.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional

from bnb_nodes import base_file, run_json  # bench/bnb_nodes.py
from tables import f_num, table  # bench/tables.py

CHILD = r"""
import importlib.util, json, sys, time
sys.path.insert(0, sys.argv[1])
from planner.plan import Instance
from planner.presets import random_scenario
from planner.samples import build_world
from planner.search.bnb import greedy_plan
kind, n, seed, N, rounds, path = sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6]), sys.argv[7]
if path == "-":
    from planner.search import local as mod
else:
    spec = importlib.util.spec_from_file_location("planner.search._local_base", path)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "planner.search"
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
kw = {"window_minutes": (10.0, 25.0)} if kind == "wide" else {}
sc = random_scenario(n, seed, samples=N, **kw)
inst = Instance.build(sc, build_world(sc, samples=N))
start = greedy_plan(inst)
t = time.perf_counter()
r = mod.LocalSearch(inst).run([start], max_rounds=rounds)
s = time.perf_counter() - t
print(json.dumps({"s": s, "evaluations": r.evaluations, "rounds": r.rounds, "cost": r.cost,
                  "plan": [list(a) for a in r.actions]}))
"""


def run_child(kind: str, n: int, seed: int, N: int, rounds: int, path: str) -> dict:
    return run_json(CHILD, kind, n, seed, N, rounds, path)


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="normal 10 and wide 10, one seed, 10 rounds")
    p.add_argument("--base-rev", default="dea13fb", help="git revision of the baseline local.py")
    p.add_argument("--rows", default="normal-15,wide-15,normal-20,wide-20",
                   help="family-goals, comma separated (default normal-15,wide-15,normal-20,wide-20)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--samples", type=int, default=1000)
    p.add_argument("--rounds", type=int, default=40)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    rows = [r.split("-") for r in ("normal-10,wide-10" if args.quick else args.rows).split(",")]
    seeds = 1 if args.quick else args.seeds
    rounds = 10 if args.quick else args.rounds
    base_path = base_file(args.base_rev, "planner/search/local.py")
    out, ratios = [], []
    for kind, n in rows:
        for seed in range(seeds):
            name = f"{kind}-{n}-{seed}"
            print(f"{name} ...", file=sys.stderr, flush=True)
            base = new = None
            for _ in range(max(1, args.repeat)):
                b = run_child(kind, int(n), seed, args.samples, rounds, base_path)
                w = run_child(kind, int(n), seed, args.samples, rounds, "-")
                base = b if base is None or b["s"] < base["s"] else base
                new = w if new is None or w["s"] < new["s"] else new
            plan = (base["plan"] == new["plan"]
                    and abs(base["cost"] - new["cost"]) <= 1e-9 * max(1.0, base["cost"]))
            same = "yes" if plan and base["evaluations"] == new["evaluations"] else (
                "same plan" if plan else "NO")
            ratios.append(base["s"] / new["s"])
            out.append([name, str(new["rounds"]), str(base["evaluations"]), str(new["evaluations"]),
                        f_num(base["s"], ".2f"), f_num(new["s"], ".2f"),
                        f_num(base["s"] / new["s"], ".2f"),
                        f_num(new["evaluations"] / new["s"], ".0f"),
                        f_num(new["cost"], ".3f"), same])
    Path(base_path).unlink()
    print(f"local search A/B: base {args.base_rev} vs working tree, N = {args.samples}, "
          f"{rounds} rounds from the greedy plan, each run in its own process, "
          f"fastest of {max(1, args.repeat)}")
    print()
    print(table(["row", "rounds", "base evals", "new evals", "base s", "new s", "ratio",
                 "new evals/s", "cost", "same"], out, set(range(1, 9))))
    print()
    print(f"ratio base s / new s: {min(ratios):.2f}-{max(ratios):.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
