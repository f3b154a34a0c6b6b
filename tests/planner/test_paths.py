"""Shortest paths on the floor grid (planning model, section 2).

The reference is a plain Dijkstra written here: heapq over the 8-connected
grid of (i, j) cells, a diagonal step only when both cells it passes by are
free, diagonal length cell * sqrt(2).
"""

from __future__ import annotations

import ast
import heapq
import math
from pathlib import Path

import numpy as np
import pytest

from planner import floor as floor_module
from planner.floor import Grid, shortest_paths
from planner.scenario import Floor, Rect, parse_scenario
from planner.samples import build_world

SQRT2 = math.sqrt(2.0)
STEPS = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]


def paths_of(scenario):
    """Shortest paths between all of the scenario's locations."""
    return shortest_paths(scenario.floor, scenario.locations)


def ref_dijkstra(free: np.ndarray, cell: float, src: tuple[int, int]) -> dict:
    nx, ny = free.shape
    best = {src: 0.0}
    heap = [(0.0, src)]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if d > best[(i, j)]:
            continue
        for di, dj in STEPS:
            ti, tj = i + di, j + dj
            if not (0 <= ti < nx and 0 <= tj < ny) or not free[ti, tj]:
                continue
            if di and dj and not (free[i + di, j] and free[i, j + dj]):
                continue
            nd = d + (cell * SQRT2 if di and dj else cell)
            if nd < best.get((ti, tj), math.inf):
                best[(ti, tj)] = nd
                heapq.heappush(heap, (nd, (ti, tj)))
    return best


def random_case(seed: int):
    """A random floor (cell 5 m, 6..11 x 5..10 cells, ~25 % blocked single
    cells) with 3..6 locations at random points of free cells that are
    connected to the first one; returns (doc, free, location cells)."""
    rng = np.random.default_rng(seed)
    cell = 5.0
    nx, ny = int(rng.integers(6, 12)), int(rng.integers(5, 11))
    free = rng.random((nx, ny)) > 0.25
    free_cells = np.argwhere(free)
    start = tuple(int(v) for v in free_cells[rng.integers(len(free_cells))])
    reach = sorted(ref_dijkstra(free, cell, start))
    reach.remove(start)
    k = int(rng.integers(2, 6))
    picked = [start] + [reach[int(t)] for t in rng.choice(len(reach), size=k, replace=False)]
    obstacles = [{"x0": i * cell + 1, "y0": j * cell + 1, "x1": i * cell + 4, "y1": j * cell + 4}
                 for i, j in np.argwhere(~free)]
    locations = []
    for n, (i, j) in enumerate(picked):
        # any point of the cell, its lower edges included
        x = i * cell + float(rng.choice([0.0, rng.uniform(0, cell * 0.999)]))
        y = j * cell + float(rng.uniform(0, cell * 0.999))
        locations.append({"id": f"L{n}", "x": x, "y": y})
    doc = {
        "floor": {"width_m": nx * cell, "height_m": ny * cell, "cell_m": cell,
                  "obstacles": obstacles},
        "locations": locations,
        "robot": {"start": "L0"},
        "items": [{"id": "i1", "location": "L1"}],
        "goals": [{"id": "g1", "item": "i1", "destination": "L2", "t_min": 0, "t_max": 10}],
    }
    return doc, free, picked


SEEDS = list(range(8))


@pytest.mark.parametrize("seed", SEEDS)
def test_lengths_equal_a_plain_dijkstra(seed):
    doc, free, picked = random_case(seed)
    paths = paths_of(parse_scenario(doc))
    cell = doc["floor"]["cell_m"]
    for a, ca in enumerate(picked):
        ref = ref_dijkstra(free, cell, ca)
        for b, cb in enumerate(picked):
            assert paths.dist[a, b] == pytest.approx(ref[cb], rel=1e-12, abs=1e-12), (a, b)


@pytest.mark.parametrize("seed", SEEDS)
def test_paths_are_connected_free_and_add_up(seed):
    doc, free, picked = random_case(seed)
    paths = paths_of(parse_scenario(doc))
    cell = doc["floor"]["cell_m"]
    for a, ca in enumerate(picked):
        for b, cb in enumerate(picked):
            xy = paths.path_xy(a, b)
            ij = [(int(x // cell), int(y // cell)) for x, y in xy]
            # centres of the cells
            for (x, y), (i, j) in zip(xy, ij):
                assert (x, y) == pytest.approx(((i + 0.5) * cell, (j + 0.5) * cell))
            assert ij[0] == ca and ij[-1] == cb
            total = 0.0
            for (i, j), (ti, tj) in zip(ij, ij[1:]):
                assert free[i, j] and free[ti, tj]
                di, dj = ti - i, tj - j
                assert max(abs(di), abs(dj)) == 1, "not a neighbour step"
                if di and dj:
                    assert free[i + di, j] and free[i, j + dj], "corner cut"
                    total += cell * SQRT2
                else:
                    total += cell
            assert total == pytest.approx(paths.dist[a, b], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_dist_is_symmetric_with_zero_diagonal(seed):
    doc, _, _ = random_case(seed)
    d = paths_of(parse_scenario(doc)).dist
    np.testing.assert_allclose(d, d.T, rtol=1e-12, atol=0)
    assert np.all(np.diag(d) == 0)


def test_path_around_a_wall_is_longer_than_the_straight_line():
    # 5 x 5 cells of 10 m, a wall over the cells (2, 0..3): the robot must go
    # over the top row, and cannot cut the corners of the wall's end (2, 3)
    doc = {
        "floor": {"width_m": 50, "height_m": 50, "cell_m": 10,
                  "obstacles": [{"x0": 24, "y0": 0, "x1": 26, "y1": 40}]},
        "locations": [{"id": "W", "x": 5, "y": 5}, {"id": "E", "x": 45, "y": 5}],
        "robot": {"start": "W"},
        "items": [{"id": "i1", "location": "W"}],
        "goals": [{"id": "g1", "item": "i1", "destination": "E", "t_min": 0, "t_max": 10}],
    }
    paths = paths_of(parse_scenario(doc))
    # (0,0) -diag-> (1,1) -> (1,4) -> (2,4) -> (3,4) -> (3,1) -diag-> (4,0)
    assert paths.dist[0, 1] == pytest.approx(80 + 20 * SQRT2)
    assert paths.dist[0, 1] > 40
    ij = [(int(x // 10), int(y // 10)) for x, y in paths.path_xy(0, 1)]
    assert (2, 4) in ij


def test_open_floor_distance_is_octile():
    doc = {
        "floor": {"width_m": 50, "height_m": 30, "cell_m": 10},
        "locations": [{"id": "P", "x": 1, "y": 1}, {"id": "Q", "x": 49, "y": 21}],
        "robot": {"start": "P"},
        "items": [{"id": "i1", "location": "P"}],
        "goals": [{"id": "g1", "item": "i1", "destination": "Q", "t_min": 0, "t_max": 10}],
    }
    # cells (0, 0) -> (4, 2): two diagonal steps and two straight ones
    assert paths_of(parse_scenario(doc)).dist[0, 1] == pytest.approx(20 * SQRT2 + 20)


@pytest.mark.parametrize("x, expected", [(9.999, 0.0), (10.0, 10.0), (19.99, 10.0),
                                         (20.0, 20.0), (49.99, 40.0)])
def test_a_location_lies_in_the_half_open_cell_containing_it(corridor_doc, x, expected):
    doc = corridor_doc()
    doc["locations"][1]["x"] = x  # A moves along the corridor; S is in cell 0
    assert paths_of(parse_scenario(doc)).dist[0, 1] == pytest.approx(expected)


def _covered(grid: Grid, rect: dict) -> set[tuple[float, float]]:
    return {grid.centre(int(c)) for c in grid.cells_in(Rect(**rect))}


def test_coverage_is_by_cell_centre_edges_included(parse, make_doc):
    grid = Grid(parse(make_doc()).floor)  # 3 x 3 cells of 10 m, centres 5, 15, 25
    assert _covered(grid, {"x0": 5, "y0": 15, "x1": 15, "y1": 25}) == {
        (5, 15), (5, 25), (15, 15), (15, 25)}
    assert _covered(grid, {"x0": 5.01, "y0": 0, "x1": 14.99, "y1": 30}) == set()
    assert _covered(grid, {"x0": 0, "y0": 0, "x1": 4.99, "y1": 30}) == set()
    assert _covered(grid, {"x0": 25, "y0": 25, "x1": 25, "y1": 25}) == {(25, 25)}
    assert _covered(grid, {"x0": 0, "y0": 0, "x1": 30, "y1": 30}) == {
        (x, y) for x in (5, 15, 25) for y in (5, 15, 25)}


def test_obstacle_blocks_by_cell_centre(make_doc, parse, problems_of):
    # a sliver obstacle that misses every centre blocks nothing ...
    doc = make_doc(floor={"width_m": 30, "height_m": 30, "cell_m": 10,
                          "obstacles": [{"x0": 16, "y0": 0, "x1": 24, "y1": 30}]})
    s = parse(doc)
    assert paths_of(s).dist[0, 1] == pytest.approx(20)
    # ... one whose edge touches the centres of the middle column is a wall
    doc["floor"]["obstacles"] = [{"x0": 15, "y0": 0, "x1": 15, "y1": 30}]
    assert [p.path for p in problems_of(doc)] == ["locations[1]", "locations[2]"]


def test_zone_covers_cells_by_centre(corridor_doc, parse):
    # a degenerate zone rectangle on the centre of cell 2 covers that cell
    doc = corridor_doc(zones=[{"id": "z", "x0": 25, "y0": 5, "x1": 25, "y1": 5,
                               "v_avg": 1.0, "v_maxdelay": 0}])
    w = build_world(parse(doc))
    centres = {w.paths.grid.centre(int(c)) for c in w.zone_cells[0]}
    assert centres == {(25, 5)}
    # S -> B passes cell 2 at 1 m/s instead of 2 m/s for two half steps
    assert w.T[0, 2, 0] == pytest.approx(20 + 5)


def test_paths_are_deterministic(make_doc, parse):
    doc = make_doc()  # open 3 x 3 floor: many equal-length paths S -> B
    doc["locations"].append({"id": "C", "x": 5, "y": 25})
    p1 = paths_of(parse(doc))
    p2 = paths_of(parse(doc))
    for a in range(4):
        for b in range(4):
            assert p1.path_xy(a, b) == p2.path_xy(a, b)


# ---------------------------------------------------------------------------
# the cell lookup tolerates floating-point rounding only


@pytest.mark.parametrize("cell, x, i", [
    (5.0, 4.999999996, 0),  # 4 nm short of the boundary: still cell 0
    (5.0, 5.0, 1),  # exactly on a boundary: the upper cell (half-open cells)
    (5.0, 0.0, 0),
    (0.1, 0.3, 3),  # 0.3 / 0.1 is 2.9999999999999996: rounding, so cell 3
    (0.1, 0.7, 7),  # 6.999999999999999
    (0.1, 0.29999999, 2),  # 1e-8 m short: a real distance, cell 2
])
def test_cell_lookup_tolerates_rounding_only(cell, x, i):
    n = 20
    grid = Grid(Floor(width_m=n * cell, height_m=n * cell, cell_m=cell))
    assert grid.ij(grid.cell_of(x, x)) == (i, i)


def test_a_location_just_short_of_a_blocked_cell_is_accepted(parse, problems_of):
    # 5 m cells, cell 1 blocked; x = 4.999999996 lies in cell 0
    doc = {
        "floor": {"width_m": 15, "height_m": 5, "cell_m": 5,
                  "obstacles": [{"x0": 6, "y0": 0, "x1": 9, "y1": 5}]},
        "locations": [{"id": "P", "x": 4.999999996, "y": 2}, {"id": "Q", "x": 1, "y": 1}],
        "robot": {"start": "Q"},
        "items": [{"id": "i1", "location": "P"}],
        "goals": [{"id": "g1", "item": "i1", "destination": "Q", "t_min": 0, "t_max": 10}],
    }
    s = parse(doc)
    assert paths_of(s).dist[0, 1] == 0  # same cell
    doc["locations"][0]["x"] = 5.0  # on the boundary: the blocked cell 1
    assert [p.path for p in problems_of(doc)] == ["locations[0]"]


def test_floor_imports_nothing_from_the_planner():
    # the scenario's checks use the grid, so the grid must not need the scenario
    tree = ast.parse(Path(floor_module.__file__).read_text())
    planner_imports = [n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                       and (n.level > 0 or (n.module or "").startswith("planner"))]
    planner_imports += [n for n in ast.walk(tree) if isinstance(n, ast.Import)
                        and any(a.name.startswith("planner") for a in n.names)]
    assert not planner_imports


def test_cells_of_a_path_match_its_steps():
    doc, _, picked = random_case(3)
    paths = paths_of(parse_scenario(doc))
    m = len(picked)
    a, b = np.divmod(np.arange(m * m), m)
    k, c0, c1 = paths.steps(a, b)
    for p in range(m * m):
        seq = paths.cells(int(a[p]), int(b[p]))
        mine = k == p
        # steps come last step first
        assert list(c0[mine][::-1]) == list(seq[:-1]) and list(c1[mine][::-1]) == list(seq[1:])
