"""World samples of the congestion model and the leg-time bank (section 3).

Sample s is one possible world: each zone is congested with probability
``p_congested``; every cell of a congested zone gets the speed
``clip(v_max - d, v_min, v_max)`` with ``d ~ Normal(v_max - v_avg,
v_maxdelay / 2)``, the lowest where zones overlap; every other cell is at
``v_max``.  A step c -> c' of length ``len`` takes ``len * (1/v(c) + 1/v(c')) / 2``.

The bank covers the locations a plan can visit: the robot's start, the items'
locations and the goals' destinations, in the order of ``scenario.locations``.
The robot moves only between those, so ``T`` and ``T_lb`` over them are exact
for planning, and each pair's leg times are the same whichever other
locations the scenario lists.

The random numbers are drawn from ``numpy.random.default_rng(seed)`` in a
fixed order (zone by zone: N congestion draws, then N x cells speed draws).
A path's time is ``sum_c w(c) / v(c)`` over its cells, ``w(c)`` the half
steps touching c: the weights of all paths form one sparse matrix W (pairs x
zone cells, plus one column for all free-flow cells) and ``T = W @ (1/v)``;
only the speeds of the zone cells on some path are kept (every draw is made
all the same).  That product runs in scipy's plain C loops in a fixed order
(no BLAS), so ``T`` is bit-identical for the same scenario, seed
and N in every process.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix

from .floor import Grid, Paths, shortest_paths
from .scenario import Scenario, planned_locations

# values handled at once: the leg times and path steps of a block of pairs (the
# step arrays and one block of T), and the speed draws of a block of samples
_BLOCK_VALUES = 2**23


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
        """The locations of the bank (see scenario.planned_locations), not all of the scenario's."""
        return self.paths.location_ids

    def loc_index(self, loc_id: str) -> int:
        return self.paths.location_ids.index(loc_id)


def cell_inverse_speeds(scenario: Scenario, grid: Grid, n: int, seed: int,
                        cells: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """(zcells, inv, zone_cells): zcells are the zone cells (sorted), inv[k, s]
    is 1/speed of cell zcells[k] in sample s, zone_cells[z] are the cells zone
    z covers.  With ``cells`` (a boolean mask over the grid) only the zone
    cells it marks are kept; every draw is made all the same, so a cell's
    speeds never depend on which others are kept.

    A zone's N x cells speed draws are made a few sample rows at a time (about
    _BLOCK_VALUES at once) and only the kept cells of each block stay: the
    generator's stream is sequential, so the values are those of one N x cells
    draw, and the memory does not grow with the zone."""
    v_max = scenario.robot.v_max
    v_min = scenario.simulation.v_min
    rng = np.random.default_rng(seed)
    zone_cells = tuple(grid.cells_in(z) for z in scenario.zones)
    zcells = np.unique(np.concatenate(zone_cells)) if zone_cells else np.zeros(0, np.int64)
    if cells is not None:
        zcells = zcells[cells[zcells]]
    speed = np.full((zcells.size, n), v_max)
    for z, zc in zip(scenario.zones, zone_cells):
        congested = rng.random(n) < z.p_congested
        keep = np.nonzero(np.isin(zc, zcells))[0]  # columns of the draws that stay
        rows = np.searchsorted(zcells, zc[keep])
        step = max(1, _BLOCK_VALUES // max(zc.size, 1))
        for s0 in range(0, n if zc.size else 0, step):
            s1 = min(n, s0 + step)
            d = rng.normal(v_max - z.v_avg, z.v_maxdelay / 2.0, size=(s1 - s0, zc.size))
            v = np.minimum(np.maximum(v_max - d[:, keep].T, v_min), v_max)  # (kept cells, block)
            v = np.where(congested[None, s0:s1], v, v_max)
            speed[rows, s0:s1] = np.minimum(speed[rows, s0:s1], v)
    return zcells, np.divide(1.0, speed, out=speed), zone_cells


def _pair_blocks(paths: Paths, n: int):
    """(a, b) location-index arrays of all m x m pairs in row-major order, in
    consecutive blocks of about _BLOCK_VALUES leg times plus path steps (a
    single pair may be more).  A path a -> b has at most dist[a, b] / cell_m
    steps (each step is at least a cell long), so a block's step arrays and
    its rows of T are bounded whatever the shape of the floor."""
    m = len(paths.location_ids)
    steps = np.floor(paths.dist.ravel() / paths.grid.cell_m * (1 + 1e-9)).astype(np.int64)
    ends = np.cumsum(n + steps)  # leg times and steps of the pairs up to each one
    p0 = 0
    while p0 < m * m:
        done = ends[p0 - 1] if p0 else 0
        p1 = max(p0 + 1, int(np.searchsorted(ends, done + _BLOCK_VALUES, side="right")))
        pairs = np.arange(p0, p1)
        yield pairs // m, pairs % m
        p0 = p1


def leg_times(paths: Paths, zcells: np.ndarray, inv: np.ndarray, v_max: float) -> np.ndarray:
    """T[a, b, s]: seconds of the path a -> b in sample s, for every pair of
    the paths' locations.  zcells and inv as cell_inverse_speeds returns them
    (they must hold every zone cell on the paths); every other cell is at v_max.

    W[pair, k] is the sum of the half steps of the pair's path touching zone
    cell zcells[k], its last column those touching any other cell, so that
    T = W @ (1/v with a last row 1/v_max)."""
    m = len(paths.location_ids)
    n = inv.shape[1]
    free = zcells.size  # the row of inv1 for every cell outside the zones
    lut = np.full(paths.grid.nx * paths.grid.ny, free, dtype=np.int32)
    lut[zcells] = np.arange(zcells.size)
    inv1 = np.vstack([inv, np.full((1, n), 1.0 / v_max)])
    T = np.empty((m * m, n))
    done = 0
    for a, b in _pair_blocks(paths, n):
        k, c0, c1 = paths.steps(a, b)
        half = paths.grid.step_lengths(c0, c1) / 2.0
        # each half step weighs on one of its two cells
        W = csr_matrix((np.concatenate([half, half]),
                        (np.concatenate([k, k]), lut[np.concatenate([c0, c1])])),
                       shape=(a.size, free + 1))
        T[done:done + a.size] = W @ inv1
        done += a.size
    return T.reshape(m, m, n)


def build_world(scenario: Scenario, samples: int | None = None, seed: int | None = None) -> World:
    n = scenario.simulation.samples if samples is None else samples
    sd = scenario.simulation.seed if seed is None else seed
    paths = shortest_paths(scenario.floor, planned_locations(scenario))
    on_paths = np.zeros(paths.grid.nx * paths.grid.ny, dtype=bool)
    for a, b in _pair_blocks(paths, n):
        _, c0, c1 = paths.steps(a, b)
        on_paths[c0] = True
        on_paths[c1] = True
    zcells, inv, zone_cells = cell_inverse_speeds(scenario, paths.grid, n, sd, cells=on_paths)
    T = leg_times(paths, zcells, inv, scenario.robot.v_max)
    return World(paths, T, leg_lower_bounds(T), zone_cells, n)


def leg_lower_bounds(T: np.ndarray) -> np.ndarray:
    """Per sample, the fastest chain of legs between each pair (Floyd-Warshall).

    Any sequence of moves from a to b in sample s takes at least T_lb[a, b, s],
    and it is never above T (the search's bounds add the time of the actions
    at the stops on the way: planner.search.bnb.leg_bounds)."""
    L = T.copy()
    m = T.shape[0]
    for k in range(m):
        np.minimum(L, L[:, k:k + 1, :] + L[k:k + 1, :, :], out=L)
    return L
