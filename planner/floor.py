"""The floor grid and shortest paths between locations (planning model, section 2).

Cell (i, j) covers ``[i*cell, (i+1)*cell) x [j*cell, (j+1)*cell)``; an obstacle
or a zone covers the cells whose centres lie inside its rectangle, edges
included.  The graph is 8-connected without corner cutting: a diagonal step is
allowed only when both cells it passes by are free.  Shortest paths come from
scipy's Dijkstra, which is deterministic, so ties are broken the same way in
every run.

This module imports nothing from the rest of the planner: a floor, its
rectangles and the locations are read duck-typed (the protocols below), so
``scenario`` can use the grid in its checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order, dijkstra

SQRT2 = math.sqrt(2.0)

# a location this close to a cell boundary (relative to x / cell_m) is on it:
# floating-point rounding only (0.3 / 0.1 is 2.9999999999999996), never a
# real distance (4.999999996 m with 5 m cells is in cell 0)
CELL_ROUNDING = 1e-12

# neighbour offsets (di, dj) in a fixed order: the edge list, and so the
# tie-breaking of the shortest paths, never depends on anything else
_STEPS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


class RectLike(Protocol):
    @property
    def x0(self) -> float: ...
    @property
    def y0(self) -> float: ...
    @property
    def x1(self) -> float: ...
    @property
    def y1(self) -> float: ...


class FloorLike(Protocol):
    @property
    def width_m(self) -> float: ...
    @property
    def height_m(self) -> float: ...
    @property
    def cell_m(self) -> float: ...
    @property
    def obstacles(self) -> Sequence[RectLike]: ...


class LocationLike(Protocol):
    @property
    def id(self) -> str: ...
    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...


class Grid:
    """The cells of a floor, which are blocked, and the 8-connected graph."""

    def __init__(self, floor: FloorLike):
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
        """The cell containing the point (x >= 0, y >= 0); see CELL_ROUNDING."""
        up = 1.0 + CELL_ROUNDING
        i = min(int(math.floor(x / self.cell_m * up)), self.nx - 1)
        j = min(int(math.floor(y / self.cell_m * up)), self.ny - 1)
        return self.index(i, j)

    def centre(self, c: int) -> tuple[float, float]:
        i, j = self.ij(c)
        return ((i + 0.5) * self.cell_m, (j + 0.5) * self.cell_m)

    def cells_in(self, r: RectLike) -> np.ndarray:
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

    def step_lengths(self, c0: np.ndarray, c1: np.ndarray) -> np.ndarray:
        """Length in metres of each step c0[k] -> c1[k] between neighbour cells."""
        c0, c1 = np.asarray(c0), np.asarray(c1)
        dj = c1 % self.ny - c0 % self.ny
        # a step changes j by dj and i by at most 1, so i changes iff c1 - c0 != dj
        diag = (dj != 0) & (c1 - c0 != dj)
        return np.where(diag, self.cell_m * SQRT2, self.cell_m)


@dataclass(frozen=True)
class Paths:
    """Shortest paths between all pairs of some locations.

    The cell sequences are not stored: ``pred[source_row[a]]`` is the
    shortest-path tree from the cell of location a (scipy's predecessors), and
    ``cells``/``steps`` walk it on demand."""

    grid: Grid
    location_ids: tuple[str, ...]
    location_cells: np.ndarray  # (n,) cell index of each location
    dist: np.ndarray  # (n, n) metres
    source_row: np.ndarray  # (n,) row of pred for the cell of each location
    pred: np.ndarray  # (distinct location cells, grid cells) predecessor on the path

    def steps(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every step of the paths a[k] -> b[k] (location indices), as arrays
        (k, from cell, to cell); each path's steps come last step first."""
        a = np.asarray(a, dtype=np.int64)
        k = np.arange(a.size, dtype=np.int32)
        row = self.source_row[a]
        src = self.location_cells[a].astype(np.int32)
        cur = self.location_cells[np.asarray(b, dtype=np.int64)].astype(np.int32)
        ks, c0s, c1s = [], [], []
        live = cur != src
        k, row, src, cur = k[live], row[live], src[live], cur[live]
        while k.size:  # one round per step of the longest path, all pairs at once
            prev = self.pred[row, cur]
            ks.append(k)
            c0s.append(prev)
            c1s.append(cur)
            live = prev != src
            k, row, src, cur = k[live], row[live], src[live], prev[live]
        if not ks:
            empty = np.zeros(0, dtype=np.int32)
            return empty, empty, empty
        return np.concatenate(ks), np.concatenate(c0s), np.concatenate(c1s)

    def cells(self, a: int, b: int) -> np.ndarray:
        """The cell sequence of the path a -> b, both ends included."""
        _, c0, _ = self.steps(np.array([a]), np.array([b]))
        return np.append(c0[::-1], self.location_cells[b]).astype(np.int64)

    def path_xy(self, a: int, b: int) -> list[tuple[float, float]]:
        return [self.grid.centre(c) for c in self.cells(a, b)]


def shortest_paths(floor: FloorLike, locations: Sequence[LocationLike]) -> Paths:
    """Shortest paths between all pairs of the locations, in their order."""
    grid = Grid(floor)
    ids = tuple(l.id for l in locations)
    loc_cells = np.array([grid.cell_of(l.x, l.y) for l in locations], dtype=np.int64)
    sources, inverse = np.unique(loc_cells, return_inverse=True)
    inverse = inverse.ravel()
    d, pred = dijkstra(grid.graph, directed=True, indices=sources, return_predecessors=True)
    dist = d[inverse[:, None], loc_cells[None, :]]
    bad = np.argwhere(~np.isfinite(dist))
    if bad.size:
        a, b = bad[0]
        raise ValueError(f"location {ids[b]!r} cannot be reached from {ids[a]!r}")
    return Paths(grid, ids, loc_cells, dist, inverse.astype(np.int64), pred)
