#!/usr/bin/env python
"""Benchmark of the leg-time bank (planner.samples.build_world) on floors with
many locations, against the former per-pair Python loop.

Run from the repository root:

    .venv/bin/python bench/bank.py [--quick] [--sizes 50,200,1000] [--samples 1000]

Rows: seeded random floors of 120 x 120 m with 1 m cells (14,400 cells), eight
racks (obstacles), four overlapping congestion zones and n locations at random
free points; the robot starts at L0 and there is one goal (item at L1, to L2).

The BASELINE is the former implementation, kept here (``old_bank``) only to be
measured: Dijkstra from every location cell, then for every pair of ALL the
scenario's locations a Python walk of the predecessor chain and a per-pair sum
of the step times, then Floyd-Warshall over all the locations.  It runs in the
same process as the current code, on the same scenario and samples.

Tables:

* one-goal solve: ``build_world(sc)`` (the bank over the planned locations
  only: start, item locations, destinations) plus ``solve``, against the
  baseline's bank plus ``solve`` on it; both optima must cost the same;
* the bank over all locations: ``shortest_paths`` + ``leg_times`` for every
  location (as if every location were planned; the vectorised pair sums)
  against the baseline's paths and loop (without Floyd-Warshall), and the
  largest relative difference between the two banks (float rounding only).

N is ``--samples`` where the baseline's bank (T and T_lb over all n
locations, 16 n^2 N bytes) fits in ``--old-bank-mb``; otherwise N is cut to fit
and the row says so (the current code alone at the full N is then shown in an
extra row).  The baseline is skipped beyond ``--old-up-to`` locations.  Every
time is wall-clock (``time.perf_counter``), one run.  A report, not a test: it
always exits 0.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from tables import f_num, table  # bench/tables.py
from planner.floor import Grid, Paths, shortest_paths
from planner.plan import Instance
from planner.samples import (World, build_world, cell_inverse_speeds, leg_lower_bounds,
                             leg_times)
from planner.scenario import parse_scenario
from planner.search import solve

FLOOR_M = 120.0
CELL_M = 1.0


# ---------------------------------------------------------------------------
# The scenario


def bank_document(n_locations: int, seed: int, samples: int) -> dict:
    """120 x 120 m, 1 m cells, eight racks, four zones, n random free locations."""
    rng = np.random.default_rng(seed)
    racks = [{"x0": x, "y0": y, "x1": x + 4.0, "y1": y + 30.0}
             for x in (20.0, 45.0, 70.0, 95.0) for y in (15.0, 70.0)]
    zones = [{"id": f"z{k}", "x0": x0, "y0": y0, "x1": x0 + 50.0, "y1": y0 + 50.0,
              "v_avg": 0.4 + 0.2 * k, "v_maxdelay": 0.6, "p_congested": 0.5}
             for k, (x0, y0) in enumerate([(10.0, 10.0), (60.0, 10.0), (10.0, 60.0), (40.0, 40.0)])]
    floor = {"width_m": FLOOR_M, "height_m": FLOOR_M, "cell_m": CELL_M, "obstacles": racks}

    class _F:  # the floor, duck-typed for the grid
        width_m, height_m, cell_m = FLOOR_M, FLOOR_M, CELL_M
        obstacles = [type("R", (), r) for r in racks]

    grid = Grid(_F())
    locations: list[dict] = []
    while len(locations) < n_locations:
        x, y = (float(v) for v in np.round(rng.uniform(0, FLOOR_M - 0.01, size=2), 2))
        if not grid.blocked[grid.cell_of(x, y)]:
            locations.append({"id": f"L{len(locations)}", "x": x, "y": y})
    return {
        "name": f"bank-{n_locations}-{seed}",
        "floor": floor,
        "zones": zones,
        "locations": locations,
        "robot": {"start": "L0", "v_max": 1.5},
        "items": [{"id": "i1", "location": "L1"}],
        "goals": [{"id": "g1", "item": "i1", "destination": "L2", "t_min": 0, "t_max": 3600}],
        "simulation": {"samples": samples, "seed": seed},
    }


# ---------------------------------------------------------------------------
# BASELINE: the former implementation (per-pair Python loops), measured only


def _old_walk(pred: np.ndarray, src: int, dst: int) -> np.ndarray:
    seq = [dst]
    c = dst
    while c != src:
        c = int(pred[c])
        seq.append(c)
    seq.reverse()
    return np.array(seq, dtype=np.int64)


def _old_step_lengths(grid: Grid, seq: np.ndarray) -> np.ndarray:
    if len(seq) < 2:
        return np.zeros(0)
    ij = np.array([grid.ij(c) for c in seq])
    diag = np.abs(np.diff(ij, axis=0)).sum(axis=1) == 2
    return np.where(diag, grid.cell_m * math.sqrt(2.0), grid.cell_m)


def old_cells(paths: Paths) -> list[list[np.ndarray]]:
    """BASELINE: every pair's cell sequence, walked in Python (the former
    shortest_paths did this for all pairs of all locations)."""
    m = len(paths.location_ids)
    return [[_old_walk(paths.pred[paths.source_row[a]], int(paths.location_cells[a]),
                       int(paths.location_cells[b])) for b in range(m)] for a in range(m)]


def old_leg_times(sc, paths: Paths, cells: list[list[np.ndarray]], n: int) -> np.ndarray:
    """BASELINE: the former build_world loop over location pairs."""
    grid = paths.grid
    zcells, inv_kn, _ = cell_inverse_speeds(sc, grid, n, sc.simulation.seed)
    inv = inv_kn.T  # the former layout: inv[s, k]
    inv_free = 1.0 / sc.robot.v_max
    col_of = {int(c): k for k, c in enumerate(zcells)}
    m = len(paths.location_ids)
    T = np.zeros((m, m, n))
    for a in range(m):
        for b in range(m):
            seq = cells[a][b]
            if seq.size < 2:
                continue
            lens = _old_step_lengths(grid, seq)
            w = np.zeros(seq.size)
            w[:-1] += lens / 2.0
            w[1:] += lens / 2.0
            in_zone = np.array([int(c) in col_of for c in seq])
            free_time = float(np.sum(w[~in_zone])) * inv_free
            if in_zone.any():
                cols = np.array([col_of[int(c)] for c in seq[in_zone]])
                T[a, b] = free_time + (inv[:, cols] * w[in_zone]).sum(axis=1)
            else:
                T[a, b] = free_time
    return T


# ---------------------------------------------------------------------------
# Rows


@dataclass
class Row:
    n: int
    samples: int
    cut: bool  # N cut so that the baseline's bank fits
    bank_locs: int = 0
    new_build_s: float = math.nan
    new_solve_s: float = math.nan
    old_paths_s: float = math.nan  # Dijkstra + the Python walk of every pair
    old_T_s: float = math.nan  # the per-pair loop
    old_lb_s: float = math.nan  # Floyd-Warshall over all locations
    old_solve_s: float = math.nan
    all_bank_s: float = math.nan  # current code, every location in the bank
    max_rel: float = math.nan  # current vs baseline bank, all locations
    same_cost: Optional[bool] = None
    cost: float = math.nan

    @property
    def new_s(self) -> float:
        return self.new_build_s + self.new_solve_s

    @property
    def old_s(self) -> float:
        return self.old_paths_s + self.old_T_s + self.old_lb_s + self.old_solve_s


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def run_row(n: int, samples: int, cut: bool, seed: int, with_old: bool) -> Row:
    """One row; the banks over all locations (current and baseline) only
    with_old, i.e. when they fit in memory."""
    row = Row(n, samples, cut)
    sc = parse_scenario(bank_document(n, seed, samples))
    world, row.new_build_s = timed(lambda: build_world(sc))
    row.bank_locs = len(world.location_ids)
    res, row.new_solve_s = timed(lambda: solve(Instance.build(sc, world)))
    row.cost = res.best.cost if res.best is not None else math.nan

    # the current code with every location in the bank (no Floyd-Warshall)
    def all_bank():
        p = shortest_paths(sc.floor, sc.locations)
        zc, inv, _ = cell_inverse_speeds(sc, p.grid, samples, sc.simulation.seed)
        return p, leg_times(p, zc, inv, sc.robot.v_max)

    if not with_old:
        return row
    (p_all, T_all), row.all_bank_s = timed(all_bank)
    t0 = time.perf_counter()
    p_old = shortest_paths(sc.floor, sc.locations)
    cells = old_cells(p_old)
    row.old_paths_s = time.perf_counter() - t0
    T_old, row.old_T_s = timed(lambda: old_leg_times(sc, p_old, cells, samples))
    del cells
    rel = np.abs(T_all - T_old) / np.maximum(np.abs(T_old), 1e-300)
    row.max_rel = float(rel.max()) if T_old.size else 0.0
    del rel, T_all
    T_lb, row.old_lb_s = timed(lambda: leg_lower_bounds(T_old))
    old_world = World(p_old, T_old, T_lb, world.zone_cells, samples)
    res_old, row.old_solve_s = timed(lambda: solve(Instance.build(sc, old_world)))
    if res.best is not None and res_old.best is not None:
        row.same_cost = abs(res.best.cost - res_old.best.cost) <= 1e-9 * max(1.0, abs(res.best.cost))
    else:
        row.same_cost = res.best is None and res_old.best is None
    return row


# ---------------------------------------------------------------------------


def parse_args(argv: Optional[list[str]]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="sizes 50,200 and the baseline up to 200 (~1 min)")
    ap.add_argument("--sizes", default="50,200,1000", help="numbers of locations")
    ap.add_argument("--samples", type=int, default=1000, help="N (default 1000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--old-up-to", type=int, default=1000,
                    help="run the baseline only up to this many locations")
    ap.add_argument("--old-bank-mb", type=float, default=400.0,
                    help="memory for the baseline's T and T_lb (N is cut to fit)")
    args = ap.parse_args(argv)
    args.size_list = [int(x) for x in args.sizes.split(",") if x]
    if args.quick:
        args.size_list = [n for n in args.size_list if n <= 200] or [50, 200]
        args.old_up_to = min(args.old_up_to, 200)
    return args


def main(argv: Optional[list[str]] = None) -> int:
    args = parse_args(argv)
    load0 = os.getloadavg()
    rows: list[Row] = []
    for n in args.size_list:
        fit = int(args.old_bank_mb * 2**20 // (16 * n * n))
        with_old = n <= args.old_up_to
        plan = [(args.samples, False)]
        if with_old and fit < args.samples:
            plan = [(max(1, fit), True), (args.samples, False)]
        for samples, cut in plan:
            old_here = with_old and (cut or fit >= samples)
            print(f"[bank] {n} locations, N = {samples}"
                  f"{' (baseline too)' if old_here else ''} ...", file=sys.stderr, flush=True)
            rows.append(run_row(n, samples, cut, args.seed, old_here))

    print(f"Fetchwise leg-time bank benchmark: {FLOOR_M:.0f} x {FLOOR_M:.0f} m floor, "
          f"{CELL_M:g} m cells, 8 racks, 4 zones, one goal; seed {args.seed}; one run each, "
          f"wall-clock; os.cpu_count() = {os.cpu_count()}; load average at start "
          f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    print("BASELINE = the former per-pair Python loop over ALL locations (kept in "
          "bench/bank.py), in this process, same scenario and samples.")
    print()
    print("One-goal solve: new = build_world (bank over the planned locations) + solve; "
          "old = the baseline's bank (paths walk + T loop + Floyd-Warshall) + solve; "
          "ratio = old / new; same cost = both optima agree.")
    hdr = ["locations", "N", "bank locs", "new build s", "new solve s", "new s",
           "old paths s", "old T s", "old T_lb s", "old solve s", "old s", "ratio", "same cost"]
    out = []
    for r in rows:
        has_old = not math.isnan(r.old_s)
        out.append([str(r.n), f"{r.samples}{'*' if r.cut else ''}", str(r.bank_locs),
                    f_num(r.new_build_s, ".3f"), f_num(r.new_solve_s, ".3f"), f_num(r.new_s, ".3f"),
                    f_num(r.old_paths_s, ".2f"), f_num(r.old_T_s, ".2f"), f_num(r.old_lb_s, ".2f"),
                    f_num(r.old_solve_s, ".3f"), f_num(r.old_s, ".2f"),
                    f_num(r.old_s / r.new_s, ".0f") if has_old else "-",
                    "-" if r.same_cost is None else ("yes" if r.same_cost else "NO")])
    print(table(hdr, out, right=set(range(1, 12))))
    if any(r.cut for r in rows):
        print(f"* N cut so that the baseline's bank fits in {args.old_bank_mb:g} MB.")
    print()
    print("Bank over all locations (every location planned; no Floyd-Warshall): new = "
          "shortest_paths + leg_times (vectorised), old = the baseline's paths walk + T loop; "
          "max rel diff = largest |T_new - T_old| / T_old.")
    hdr2 = ["locations", "N", "pairs", "new s", "old s", "ratio", "max rel diff"]
    out2 = []
    for r in rows:
        old = r.old_paths_s + r.old_T_s
        out2.append([str(r.n), f"{r.samples}{'*' if r.cut else ''}", f"{r.n * r.n:,}",
                     f_num(r.all_bank_s, ".3f"), f_num(old, ".2f"),
                     f_num(old / r.all_bank_s, ".0f") if not math.isnan(old) else "-",
                     f_num(r.max_rel, ".1e")])
    print(table(hdr2, out2, right=set(range(1, 7))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
