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
from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import csr_matrix

from .floor import Grid, Paths, shortest_paths

if TYPE_CHECKING:  # pragma: no cover
    from .scenario import Location, Scenario

# pairs of locations whose steps are walked and multiplied at once: bounds the
# memory of the step arrays and of one block of T (pairs x N floats)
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
        """The locations of the bank (see planned_locations), not all of the scenario's."""
        return self.paths.location_ids

    def loc_index(self, loc_id: str) -> int:
        return self.paths.location_ids.index(loc_id)


def planned_locations(scenario: "Scenario") -> list["Location"]:
    """The locations a plan can visit (the start, the items' locations, the
    goals' destinations), in the order of scenario.locations."""
    used = {scenario.robot.start}
    used.update(it.location for it in scenario.items)
    used.update(g.destination for g in scenario.goals)
    return [l for l in scenario.locations if l.id in used]


def cell_inverse_speeds(scenario: "Scenario", grid: Grid, n: int, seed: int,
                        cells: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """(zcells, inv, zone_cells): zcells are the zone cells (sorted), inv[k, s]
    is 1/speed of cell zcells[k] in sample s, zone_cells[z] are the cells zone
    z covers.  With ``cells`` (a boolean mask over the grid) only the zone
    cells it marks are kept; every draw is made all the same, so a cell's
    speeds never depend on which others are kept."""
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
        d = rng.normal(v_max - z.v_avg, z.v_maxdelay / 2.0, size=(n, zc.size))
        keep = np.isin(zc, zcells)
        v = np.minimum(np.maximum(v_max - d[:, keep].T, v_min), v_max)  # (kept cells of z, N)
        v = np.where(congested[None, :], v, v_max)
        rows = np.searchsorted(zcells, zc[keep])
        speed[rows] = np.minimum(speed[rows], v)
    return zcells, 1.0 / speed, zone_cells


def _pair_blocks(paths: Paths, n: int):
    """(a, b) location-index arrays of all m x m pairs, a few location rows at
    a time (row-major): about _BLOCK_VALUES leg times or path steps at once."""
    m = len(paths.location_ids)
    per_pair = max(n, paths.grid.nx + paths.grid.ny)  # leg times, or steps of a typical path
    rows = max(1, _BLOCK_VALUES // (max(m, 1) * per_pair))
    for a0 in range(0, m, rows):
        aa, bb = np.meshgrid(np.arange(a0, min(m, a0 + rows)), np.arange(m), indexing="ij")
        yield aa.ravel(), bb.ravel()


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


def build_world(scenario: "Scenario", samples: int | None = None, seed: int | None = None) -> World:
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

    Any sequence of moves from a to b in sample s takes at least T_lb[a, b, s];
    it is what the search's bound uses, and it is never above T."""
    L = T.copy()
    m = T.shape[0]
    for k in range(m):
        np.minimum(L, L[:, k:k + 1, :] + L[k:k + 1, :, :], out=L)
    return L
