"""World samples of the congestion model and the leg-time bank (section 3).

Sample s is one possible world: each zone is congested with probability
``p_congested``; every cell of a congested zone gets the speed
``clip(v_max - d, v_min, v_max)`` with ``d ~ Normal(v_max - v_avg,
v_maxdelay / 2)``, the lowest where zones overlap; every other cell is at
``v_max``.  A step c -> c' of length ``len`` takes ``len * (1/v(c) + 1/v(c')) / 2``.

The random numbers are drawn from ``numpy.random.default_rng(seed)`` in a
fixed order (zone by zone: N congestion draws, then N x cells speed draws),
and all sums run in numpy's own loops (no BLAS), so ``T`` is bit-identical for
the same scenario, seed and N in every process.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .floor import Paths, shortest_paths, step_lengths

if TYPE_CHECKING:  # pragma: no cover
    from .scenario import Scenario


@dataclass(frozen=True)
class World:
    """Everything about the floor the planner needs, for N samples."""

    paths: Paths
    T: np.ndarray  # (n, n, N) seconds of the path a -> b in sample s
    T_lb: np.ndarray  # (n, n, N) fastest chain of legs a -> ... -> b in sample s
    zone_cells: tuple[np.ndarray, ...]
    n_samples: int

    @property
    def dist(self) -> np.ndarray:
        return self.paths.dist

    @property
    def location_ids(self) -> tuple[str, ...]:
        return self.paths.location_ids

    def loc_index(self, loc_id: str) -> int:
        return self.paths.location_ids.index(loc_id)


def cell_inverse_speeds(scenario: "Scenario", grid, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """(cells, inv, zone_cells): inv[s, k] is 1/speed of zone cell cells[k] in
    sample s; zone_cells[z] are the cells zone z covers."""
    v_max = scenario.robot.v_max
    v_min = scenario.simulation.v_min
    rng = np.random.default_rng(seed)
    zone_cells = tuple(grid.cells_in(z) for z in scenario.zones)
    all_cells = np.unique(np.concatenate(zone_cells)) if zone_cells else np.zeros(0, np.int64)
    speed = np.full((n, all_cells.size), v_max)
    for z, zc in zip(scenario.zones, zone_cells):
        congested = rng.random(n) < z.p_congested
        d = rng.normal(v_max - z.v_avg, z.v_maxdelay / 2.0, size=(n, zc.size))
        v = np.clip(v_max - d, v_min, v_max)
        v = np.where(congested[:, None], v, v_max)
        cols = np.searchsorted(all_cells, zc)
        speed[:, cols] = np.minimum(speed[:, cols], v)
    return all_cells, 1.0 / speed, zone_cells


def build_world(scenario: "Scenario", samples: int | None = None, seed: int | None = None) -> World:
    n = scenario.simulation.samples if samples is None else samples
    sd = scenario.simulation.seed if seed is None else seed
    paths = shortest_paths(scenario)
    grid = paths.grid
    zcells, inv, zone_cells = cell_inverse_speeds(scenario, grid, n, sd)
    inv_free = 1.0 / scenario.robot.v_max
    col_of = {int(c): k for k, c in enumerate(zcells)}
    m = len(paths.location_ids)
    T = np.zeros((m, m, n))
    for a in range(m):
        for b in range(m):
            seq = paths.cells[a][b]
            if seq.size < 2:
                continue
            lens = step_lengths(grid, seq)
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
    return World(paths, T, leg_lower_bounds(T), zone_cells, n)


def leg_lower_bounds(T: np.ndarray) -> np.ndarray:
    """Per sample, the fastest chain of legs between each pair (Floyd-Warshall).

    Any sequence of moves from a to b in sample s takes at least T_lb[a, b, s];
    it is what the search's bound uses, and it is never above T."""
    L = T.copy()
    m = T.shape[0]
    for k in range(m):
        np.minimum(L, L[:, k:k + 1, :] + L[k:k + 1, :, :], out=L)
    return L
