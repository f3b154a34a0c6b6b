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
A path's time is ``free + sum_c w(c) / v(c)`` over its zone cells, ``w(c)``
the half steps touching c: the weights of all paths form one sparse matrix W
(pairs x zone cells) and ``T = free + W @ (1/v)``.  That product and the sums
run in plain C loops in a fixed order (scipy's sparse kernels, numpy's
``bincount``; no BLAS), so ``T`` is bit-identical for the same scenario, seed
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


def cell_inverse_speeds(scenario: "Scenario", grid: Grid, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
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


def leg_times(paths: Paths, zcells: np.ndarray, inv: np.ndarray, v_max: float) -> np.ndarray:
    """T[a, b, s]: seconds of the path a -> b in sample s, for every pair of
    the paths' locations; zcells (sorted) and inv as cell_inverse_speeds
    returns them, every other cell at v_max."""
    m = len(paths.location_ids)
    n = inv.shape[0]
    T = np.zeros((m, m, n))
    if m == 0:
        return T
    inv_t = np.ascontiguousarray(inv.T)  # (zone cells, N)
    inv_free = 1.0 / v_max
    rows = max(1, _BLOCK_VALUES // (m * max(n, 1)))  # location rows per block
    for a0 in range(0, m, rows):
        a1 = min(m, a0 + rows)
        aa, bb = np.meshgrid(np.arange(a0, a1), np.arange(m), indexing="ij")
        k, c0, c1 = paths.steps(aa.ravel(), bb.ravel())
        half = paths.grid.step_lengths(c0, c1) / 2.0
        # each half step is the weight of one of its two cells
        kk = np.concatenate([k, k])
        cc = np.concatenate([c0, c1])
        ww = np.concatenate([half, half])
        col = np.minimum(np.searchsorted(zcells, cc), max(zcells.size - 1, 0))
        in_zone = zcells[col] == cc if zcells.size else np.zeros(cc.size, dtype=bool)
        pairs = aa.size
        free = np.bincount(kk[~in_zone], weights=ww[~in_zone], minlength=pairs) * inv_free
        if in_zone.any():
            W = csr_matrix((ww[in_zone], (kk[in_zone], col[in_zone])), shape=(pairs, zcells.size))
            block = W @ inv_t
        else:
            block = np.zeros((pairs, n))
        block += free[:, None]
        T[a0:a1] = block.reshape(a1 - a0, m, n)
    return T


def build_world(scenario: "Scenario", samples: int | None = None, seed: int | None = None) -> World:
    n = scenario.simulation.samples if samples is None else samples
    sd = scenario.simulation.seed if seed is None else seed
    paths = shortest_paths(scenario.floor, planned_locations(scenario))
    zcells, inv, zone_cells = cell_inverse_speeds(scenario, paths.grid, n, sd)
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
