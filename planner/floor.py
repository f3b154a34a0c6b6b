"""The floor grid and shortest paths between locations (planning model, section 2).

Cell (i, j) covers ``[i*cell, (i+1)*cell) x [j*cell, (j+1)*cell)``; an obstacle
or a zone covers the cells whose centres lie inside its rectangle, edges
included.  The graph is 8-connected without corner cutting: a diagonal step is
allowed only when both cells it passes by are free.  Shortest paths come from
scipy's Dijkstra, which is deterministic, so ties are broken the same way in
every run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order, dijkstra

if TYPE_CHECKING:  # pragma: no cover
    from .scenario import Floor, Rect, Scenario

SQRT2 = math.sqrt(2.0)

# neighbour offsets (di, dj) in a fixed order: the edge list, and so the
# tie-breaking of the shortest paths, never depends on anything else
_STEPS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


class Grid:
    """The cells of a floor, which are blocked, and the 8-connected graph."""

    def __init__(self, floor: "Floor"):
        self.cell_m = float(floor.cell_m)
        self.nx = int(round(floor.width_m / floor.cell_m))
        self.ny = int(round(floor.height_m / floor.cell_m))
        self.blocked = np.zeros(self.nx * self.ny, dtype=bool)
        for r in floor.obstacles:
            self.blocked[self.cells_in(r)] = True
        self._graph: csr_matrix | None = None

    # cells are numbered i * ny + j
    def index(self, i: int, j: int) -> int:
        return i * self.ny + j

    def ij(self, c: int) -> tuple[int, int]:
        return divmod(int(c), self.ny)

    def cell_of(self, x: float, y: float) -> int:
        # a hair of tolerance: 0.3 / 0.1 is 2.9999999999999996 in floating point
        i = min(int(math.floor(x / self.cell_m + 1e-9)), self.nx - 1)
        j = min(int(math.floor(y / self.cell_m + 1e-9)), self.ny - 1)
        return self.index(i, j)

    def centre(self, c: int) -> tuple[float, float]:
        i, j = self.ij(c)
        return ((i + 0.5) * self.cell_m, (j + 0.5) * self.cell_m)

    def cells_in(self, r: "Rect") -> np.ndarray:
        """Cells whose centres lie inside the rectangle, edges included."""
        ci = (np.arange(self.nx) + 0.5) * self.cell_m
        cj = (np.arange(self.ny) + 0.5) * self.cell_m
        i_ok = np.nonzero((ci >= r.x0) & (ci <= r.x1))[0]
        j_ok = np.nonzero((cj >= r.y0) & (cj <= r.y1))[0]
        return (i_ok[:, None] * self.ny + j_ok[None, :]).ravel()

    @property
    def graph(self) -> csr_matrix:
        if self._graph is None:
            self._graph = self._build_graph()
        return self._graph

    def _build_graph(self) -> csr_matrix:
        nx, ny = self.nx, self.ny
        free = ~self.blocked.reshape(nx, ny)
        ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        rows, cols, w = [], [], []
        for di, dj in _STEPS:
            ti, tj = ii + di, jj + dj
            ok = (ti >= 0) & (ti < nx) & (tj >= 0) & (tj < ny) & free
            ok &= free[np.clip(ti, 0, nx - 1), np.clip(tj, 0, ny - 1)]
            if di and dj:  # no corner cutting past a blocked cell
                ok &= free[np.clip(ii + di, 0, nx - 1), jj]
                ok &= free[ii, np.clip(jj + dj, 0, ny - 1)]
            src = (ii * ny + jj)[ok]
            dst = (ti * ny + tj)[ok]
            rows.append(src)
            cols.append(dst)
            w.append(np.full(src.size, self.cell_m * (SQRT2 if di and dj else 1.0)))
        n = nx * ny
        return csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(n, n))

    def reachable_from(self, c: int) -> np.ndarray:
        order = breadth_first_order(self.graph, c, directed=True, return_predecessors=False)
        out = np.zeros(self.nx * self.ny, dtype=bool)
        out[order] = True
        return out


@dataclass(frozen=True)
class Paths:
    """Shortest paths between all pairs of locations."""

    grid: Grid
    location_ids: tuple[str, ...]
    location_cells: np.ndarray  # (n,) cell index of each location
    dist: np.ndarray  # (n, n) metres
    cells: tuple[tuple[np.ndarray, ...], ...]  # cells[a][b]: cell sequence a -> b

    def path_xy(self, a: int, b: int) -> list[tuple[float, float]]:
        return [self.grid.centre(c) for c in self.cells[a][b]]


def shortest_paths(scenario: "Scenario") -> Paths:
    grid = Grid(scenario.floor)
    ids = tuple(l.id for l in scenario.locations)
    loc_cells = np.array([grid.cell_of(l.x, l.y) for l in scenario.locations], dtype=np.int64)
    sources, inverse = np.unique(loc_cells, return_inverse=True)
    d, pred = dijkstra(grid.graph, directed=True, indices=sources, return_predecessors=True)
    n = len(ids)
    dist = np.zeros((n, n))
    cells: list[list[np.ndarray]] = []
    for a in range(n):
        row = []
        ka = inverse[a]
        for b in range(n):
            target = loc_cells[b]
            if not np.isfinite(d[ka, target]):
                raise ValueError(f"location {ids[b]!r} cannot be reached from {ids[a]!r}")
            dist[a, b] = d[ka, target]
            row.append(_walk(pred[ka], int(loc_cells[a]), int(target)))
        cells.append(row)
    return Paths(grid, ids, loc_cells, dist, tuple(tuple(r) for r in cells))


def _walk(pred: np.ndarray, src: int, dst: int) -> np.ndarray:
    seq = [dst]
    c = dst
    while c != src:
        c = int(pred[c])
        seq.append(c)
    seq.reverse()
    return np.array(seq, dtype=np.int64)


def step_lengths(grid: Grid, seq: Sequence[int]) -> np.ndarray:
    """Length in metres of each step of a cell sequence."""
    if len(seq) < 2:
        return np.zeros(0)
    ij = np.array([grid.ij(c) for c in seq])
    diag = np.abs(np.diff(ij, axis=0)).sum(axis=1) == 2
    return np.where(diag, grid.cell_m * SQRT2, grid.cell_m)
