"""World samples and the leg-time bank T (planning model, section 3).

Most cases use the corridor of conftest.py: five 10 m cells in a row
(centres x = 5, 15, 25, 35, 45), v_max 2 m/s, S in cell 0, A in cell 2,
B in cell 4.  A step c -> c' of 10 m takes 10 * (1/v(c) + 1/v(c')) / 2.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from planner import samples
from planner.floor import shortest_paths
from planner.samples import build_world, cell_inverse_speeds, leg_times
from planner.scenario import parse_scenario

S, A, B = 0, 1, 2
Z999 = 3.29  # two-sided 99.9 %


def zone(cells: tuple[int, int], v_avg: float, v_maxdelay: float = 0.0, p: float = 1.0,
         zid: str = "z") -> dict:
    """A zone over the corridor cells first..last (by centre)."""
    first, last = cells
    return {"id": zid, "x0": first * 10 + 5, "y0": 5, "x1": last * 10 + 5, "y1": 5,
            "v_avg": v_avg, "v_maxdelay": v_maxdelay, "p_congested": p}


def step(v1: float, v2: float, length: float = 10.0) -> float:
    return length * (1 / v1 + 1 / v2) / 2


def wilson(p: float, n: int, z: float = Z999) -> tuple[float, float]:
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return centre - half, centre + half


def phi(x: float) -> float:
    return 0.5 * (1 + math.erf(x / math.sqrt(2)))


# ---------------------------------------------------------------------------
# (a) free flow, (b) hand-computed legs


def test_legs_without_zones_take_dist_over_v_max(make_doc):
    doc = make_doc(floor={"width_m": 30, "height_m": 30, "cell_m": 10,
                          "obstacles": [{"x0": 10, "y0": 10, "x1": 20, "y1": 30}]},
                   robot={"start": "S", "v_max": 1.3})
    doc["locations"].append({"id": "C", "x": 5, "y": 25})
    doc["items"].append({"id": "iC", "location": "C"})  # so that the bank has C
    w = build_world(parse_scenario(doc))
    assert w.T.shape == (4, 4, 16)
    expected = w.dist / 1.3
    # the hand-checked distance S (0,0) -> C (0,2) is 20 m
    assert w.dist[0, 3] == pytest.approx(20)
    for s in range(16):
        np.testing.assert_allclose(w.T[:, :, s], expected, rtol=1e-12, atol=1e-12)


def test_corridor_free_flow_times(corridor_doc):
    w = build_world(parse_scenario(corridor_doc()))
    assert w.T[S, A] == pytest.approx(np.full(8, 10.0))
    assert w.T[S, B] == pytest.approx(np.full(8, 20.0))
    assert np.all(w.T[B, B] == 0)


@pytest.mark.parametrize("cells, leg, expected", [
    # zone on cell 2 at 0.5 m/s: 5 + 12.5 + 12.5 + 5
    ((2, 2), (S, B), 5 + step(2, 0.5) + step(0.5, 2) + 5),
    # the same zone at the end of a leg S -> A: only the last half step
    ((2, 2), (S, A), 5 + step(2, 0.5)),
    # zone on cells 1..3: 12.5 + 20 + 20 + 12.5
    ((1, 3), (S, B), step(2, 0.5) + 2 * step(0.5, 0.5) + step(0.5, 2)),
    ((1, 3), (B, S), 65.0),
    # zone on the destination cell 4
    ((4, 4), (S, B), 15 + step(2, 0.5)),
])
def test_hand_computed_leg_through_a_zone(corridor_doc, cells, leg, expected):
    doc = corridor_doc(zones=[zone(cells, v_avg=0.5)])
    w = build_world(parse_scenario(doc))
    np.testing.assert_allclose(w.T[leg], expected, rtol=1e-12)


def test_hand_computed_diagonal_step_through_a_zone():
    doc = {
        "floor": {"width_m": 20, "height_m": 20, "cell_m": 10},
        "zones": [{"id": "z", "x0": 10, "y0": 10, "x1": 20, "y1": 20,
                   "v_avg": 0.5, "v_maxdelay": 0}],
        "locations": [{"id": "P", "x": 5, "y": 5}, {"id": "Q", "x": 15, "y": 15}],
        "robot": {"start": "P", "v_max": 2.0},
        "items": [{"id": "i1", "location": "P"}],
        "goals": [{"id": "g1", "item": "i1", "destination": "Q", "t_min": 0, "t_max": 9}],
        "simulation": {"samples": 4},
    }
    w = build_world(parse_scenario(doc))
    np.testing.assert_allclose(w.T[0, 1], step(2, 0.5, 10 * math.sqrt(2)), rtol=1e-12)


def test_a_sample_holds_for_the_whole_plan(corridor_doc):
    # cell speeds persist: S -> A -> B crosses exactly the cells of S -> B,
    # so in every sample the two legs add up to the direct one
    doc = corridor_doc(zones=[zone((1, 3), v_avg=0.6, v_maxdelay=0.8, p=0.5)],
                       simulation={"samples": 400, "seed": 3})
    T = build_world(parse_scenario(doc)).T
    assert np.ptp(T[S, B]) > 1  # really random
    np.testing.assert_allclose(T[S, A] + T[A, B], T[S, B], rtol=1e-12)
    np.testing.assert_allclose(T[B, S], T[S, B], rtol=1e-12)


def test_speeds_are_clipped_to_v_min_and_v_max(corridor_doc):
    # a wide spread: many draws fall below v_min 0.1 or above v_max 2
    doc = corridor_doc(zones=[zone((2, 2), v_avg=0.3, v_maxdelay=3.0)],
                       simulation={"samples": 2000, "v_min": 0.1})
    T = build_world(parse_scenario(doc)).T[S, B]  # = 15 + 10 / v(cell 2)
    assert T.min() == pytest.approx(20.0)  # v clipped to v_max
    assert T.max() == pytest.approx(15 + 10 / 0.1)  # v clipped to v_min
    assert np.count_nonzero(np.isclose(T, 115)) > 100
    assert np.count_nonzero(np.isclose(T, 20)) > 100


# ---------------------------------------------------------------------------
# (c) statistics


def test_success_matches_the_analytic_probability(corridor_doc):
    # one zone cell: T = 15 + 10 / v, v = clip(2 - d), d ~ N(1.5, 0.25);
    # P(T <= 40) = (1 - p) + p * P(v >= 0.4) = 0.5 + 0.5 * Phi((0.5 - 0.4) / 0.25)
    doc = corridor_doc(zones=[zone((2, 2), v_avg=0.5, v_maxdelay=0.5, p=0.5)],
                       simulation={"seed": 11})
    # more samples than a scenario may ask for (100 000): build_world's argument
    T = build_world(parse_scenario(doc), samples=200_000).T[S, B]
    n = T.size
    for thr, expected in [(40.0, 0.5 + 0.5 * phi(0.4)),
                          (35.0, 0.5 + 0.5 * phi(0.0)),
                          (20.0, 0.5),  # free flow: exactly the uncongested share
                          (55.0, 0.5 + 0.5 * phi((0.5 - 0.25) / 0.25))]:
        p_hat = np.count_nonzero(T <= thr + 1e-9) / n
        half = Z999 * math.sqrt(expected * (1 - expected) / n)
        assert abs(p_hat - expected) <= half, (thr, p_hat, expected)


@pytest.mark.parametrize("p_congested, free_share", [(0.0, 1.0), (1.0, 0.0)])
def test_p_congested_extremes(corridor_doc, p_congested, free_share):
    doc = corridor_doc(zones=[zone((1, 3), v_avg=0.5, v_maxdelay=0.4, p=p_congested)],
                       simulation={"samples": 500})
    T = build_world(parse_scenario(doc)).T[S, B]
    assert np.count_nonzero(np.isclose(T, 20.0)) / T.size == free_share


def test_monte_carlo_success_within_confidence_of_a_large_reference(corridor_doc):
    zones = [zone((1, 3), v_avg=0.5, v_maxdelay=1.0, p=0.5)]
    threshold = 55.0

    def success(n: int, seed: int) -> float:
        doc = corridor_doc(zones=zones)
        T = build_world(parse_scenario(doc), samples=n, seed=seed).T[S, B]
        return np.count_nonzero(T <= threshold) / n

    p_ref = success(200_000, 987)
    assert 0.55 < p_ref < 0.95  # a threshold that discriminates
    ref_half = Z999 * math.sqrt(p_ref * (1 - p_ref) / 200_000)
    for seed in (0, 1, 2):
        lo, hi = wilson(success(1000, seed), 1000)
        assert lo - ref_half <= p_ref <= hi + ref_half, (seed, lo, hi, p_ref)


# ---------------------------------------------------------------------------
# (d) determinism


_SCRIPT = """
import hashlib, json, sys
from planner.samples import build_world
from planner.scenario import parse_scenario
w = build_world(parse_scenario(json.loads(sys.stdin.read())))
print(hashlib.sha256(w.T.tobytes()).hexdigest(), hashlib.sha256(w.T_lb.tobytes()).hexdigest())
"""


def _bank_doc(make_doc, seed: int) -> dict:
    doc = make_doc(zones=[
        {"id": "z1", "x0": 10, "y0": 0, "x1": 30, "y1": 20, "v_avg": 0.5, "v_maxdelay": 0.6,
         "p_congested": 0.6},
        {"id": "z2", "x0": 0, "y0": 15, "x1": 20, "y1": 30, "v_avg": 0.3, "v_maxdelay": 0.4,
         "p_congested": 0.8},
    ], simulation={"samples": 500, "seed": seed})
    doc["locations"].append({"id": "C", "x": 5, "y": 25})
    doc["items"].append({"id": "iC", "location": "C"})
    return doc


def _hash_in_subprocess(doc: dict, hashseed: str) -> str:
    env = dict(os.environ, PYTHONHASHSEED=hashseed, OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", _SCRIPT], input=json.dumps(doc),
                         capture_output=True, text=True, env=env, check=True, timeout=60)
    return out.stdout.strip()


def test_bank_is_bit_identical_across_processes(make_doc):
    doc = _bank_doc(make_doc, seed=5)
    first = _hash_in_subprocess(doc, "1")
    second = _hash_in_subprocess(doc, "2")
    w = build_world(parse_scenario(doc))
    here = hashlib.sha256(w.T.tobytes()).hexdigest() + " " + hashlib.sha256(w.T_lb.tobytes()).hexdigest()
    assert first == second == here


def test_bank_differs_for_another_seed(make_doc):
    t5 = build_world(parse_scenario(_bank_doc(make_doc, seed=5))).T
    t6 = build_world(parse_scenario(_bank_doc(make_doc, seed=6))).T
    assert t5.tobytes() != t6.tobytes()


def test_seed_and_samples_arguments_match_the_scenario(make_doc):
    doc = _bank_doc(make_doc, seed=7)
    by_scenario = build_world(parse_scenario(doc)).T
    doc["simulation"] = {"samples": 3, "seed": 0}
    by_args = build_world(parse_scenario(doc), samples=500, seed=7).T
    assert by_args.shape == (4, 4, 500)
    assert by_args.tobytes() == by_scenario.tobytes()


# ---------------------------------------------------------------------------
# (e) lower bounds


def _detour_doc() -> dict:
    # 5 x 5 cells of 10 m, a slow zone over the middle 3 x 3 cells: the
    # diagonal between opposite corners crosses it, the way round the edges
    # through another corner does not
    return {
        "floor": {"width_m": 50, "height_m": 50, "cell_m": 10},
        "zones": [{"id": "z", "x0": 10, "y0": 10, "x1": 40, "y1": 40,
                   "v_avg": 0.2, "v_maxdelay": 0.2, "p_congested": 0.7}],
        "locations": [{"id": "SW", "x": 5, "y": 5}, {"id": "NE", "x": 45, "y": 45},
                      {"id": "SE", "x": 45, "y": 5}, {"id": "NW", "x": 5, "y": 45},
                      {"id": "S", "x": 25, "y": 5}],
        "robot": {"start": "SW"},
        "items": [{"id": "i1", "location": "SW"}, {"id": "i2", "location": "SE"},
                  {"id": "i3", "location": "NW"}, {"id": "i4", "location": "S"}],
        "goals": [{"id": "g1", "item": "i1", "destination": "NE", "t_min": 0, "t_max": 9}],
        "simulation": {"samples": 200, "seed": 4},
    }


def test_lower_bound_is_at_most_T_and_obeys_the_triangle_inequality():
    w = build_world(parse_scenario(_detour_doc()))
    T, L = w.T, w.T_lb
    assert np.all(L <= T)
    m = T.shape[0]
    for a, b, c in itertools.product(range(m), repeat=3):
        assert np.all(L[a, c] <= L[a, b] + L[b, c] + 1e-9), (a, b, c)
    assert np.any(L < T - 1e-6)  # the bound is not just T


def test_lower_bound_is_the_fastest_chain_of_legs():
    w = build_world(parse_scenario(_detour_doc()))
    T, L = w.T, w.T_lb
    m = T.shape[0]
    for a, b in itertools.product(range(m), repeat=2):
        others = [k for k in range(m) if k not in (a, b)]
        best = T[a, b].copy()
        for r in range(1, len(others) + 1):
            for mid in itertools.permutations(others, r):
                chain = (a, *mid, b)
                best = np.minimum(best, sum(T[x, y] for x, y in zip(chain, chain[1:])))
        np.testing.assert_allclose(L[a, b], best, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------
# (f) overlapping zones


@pytest.mark.parametrize("swap", [False, True])
def test_overlapping_zones_use_the_lowest_speed(corridor_doc, swap):
    # cell 2 is in both zones (1.0 and 0.5 m/s), cell 3 only in the slow one
    zones = [zone((2, 2), v_avg=1.0, zid="fast"), zone((2, 3), v_avg=0.5, zid="slow")]
    if swap:
        zones.reverse()
    T = build_world(parse_scenario(corridor_doc(zones=zones))).T[S, B]
    expected = 5 + step(2, 0.5) + step(0.5, 0.5) + step(0.5, 2)
    np.testing.assert_allclose(T, expected, rtol=1e-12)


def test_an_uncongested_overlapping_zone_does_not_slow_down(corridor_doc):
    zones = [zone((2, 2), v_avg=1.0, zid="fast"), zone((2, 3), v_avg=0.5, p=0.0, zid="slow")]
    T = build_world(parse_scenario(corridor_doc(zones=zones))).T[S, B]
    expected = 5 + step(2, 1.0) + step(1.0, 2) + 5
    np.testing.assert_allclose(T, expected, rtol=1e-12)


# ---------------------------------------------------------------------------
# (g) the bank against a plain reference, and which locations it covers


def _reference_bank(doc: dict, paths, n: int, seed: int) -> np.ndarray:
    """T[a, b, s] per pair and sample from the model's words: zone cells by
    centre (i-major), the draws in document order, the lowest speed where
    zones overlap, and per step len * (1/v(c) + 1/v(c')) / 2."""
    f = doc["floor"]
    cell = f["cell_m"]
    nx, ny = round(f["width_m"] / cell), round(f["height_m"] / cell)
    v_max = doc["robot"].get("v_max", 1.0)
    v_min = doc["simulation"].get("v_min", 0.05)
    rng = np.random.default_rng(seed)
    speed: dict[tuple[int, int], np.ndarray] = {}
    for z in doc.get("zones", []):
        covered = [(i, j) for i in range(nx) for j in range(ny)
                   if z["x0"] <= (i + 0.5) * cell <= z["x1"]
                   and z["y0"] <= (j + 0.5) * cell <= z["y1"]]
        congested = rng.random(n) < z.get("p_congested", 1.0)
        d = rng.normal(v_max - z["v_avg"], z["v_maxdelay"] / 2, size=(n, len(covered)))
        for k, ij in enumerate(covered):
            v = np.where(congested, np.clip(v_max - d[:, k], v_min, v_max), v_max)
            speed[ij] = np.minimum(speed.get(ij, np.full(n, v_max)), v)
    m = len(paths.location_ids)
    T = np.zeros((m, m, n))
    for a, b in itertools.product(range(m), repeat=2):
        ij = [divmod(int(c), ny) for c in paths.cells(a, b)]
        for s in range(n):
            total = 0.0
            for (i, j), (ti, tj) in zip(ij, ij[1:]):
                length = cell * math.sqrt(2) if i != ti and j != tj else cell
                v0 = speed[(i, j)][s] if (i, j) in speed else v_max
                v1 = speed[(ti, tj)][s] if (ti, tj) in speed else v_max
                total += length * (1 / v0 + 1 / v1) / 2
            T[a, b, s] = total
    return T


def _zoned_doc(seed: int) -> dict:
    """A 60 x 40 m floor of 4 m cells with a wall, three overlapping zones and
    seven locations, all of them in the bank."""
    rng = np.random.default_rng(seed)
    xy = [(2, 2), (58, 38), (30, 2), (2, 38), (58, 2), (45, 20), (14, 22)]
    locations = [{"id": f"L{k}", "x": float(x), "y": float(y)} for k, (x, y) in enumerate(xy)]
    zones = [{"id": f"z{k}", "x0": float(x0), "y0": float(y0), "x1": float(x0 + w),
              "y1": float(y0 + h), "v_avg": float(rng.uniform(0.2, 1.2)),
              "v_maxdelay": float(rng.uniform(0, 1.5)), "p_congested": float(rng.uniform(0.3, 1))}
             for k, (x0, y0, w, h) in enumerate([(8, 0, 30, 24), (20, 12, 36, 28), (0, 20, 24, 20)])]
    return {
        "floor": {"width_m": 60, "height_m": 40, "cell_m": 4,
                  "obstacles": [{"x0": 24, "y0": 6, "x1": 28, "y1": 30}]},
        "zones": zones,
        "locations": locations,
        "robot": {"start": "L0", "v_max": 1.5},
        "items": [{"id": f"i{k}", "location": f"L{k}"} for k in range(1, 7)],
        "goals": [{"id": "g1", "item": "i1", "destination": "L2", "t_min": 0, "t_max": 900}],
        "simulation": {"samples": 40, "seed": 100 + seed, "v_min": 0.1},
    }


@pytest.mark.parametrize("seed", [0, 1])
def test_bank_equals_a_plain_per_pair_per_sample_sum(seed):
    doc = _zoned_doc(seed)
    w = build_world(parse_scenario(doc))
    assert w.location_ids == tuple(f"L{k}" for k in range(7))
    ref = _reference_bank(doc, w.paths, 40, 100 + seed)
    assert np.ptp(ref) > 10 and np.any(ref != w.dist[:, :, None] / 1.5)  # zones matter
    np.testing.assert_allclose(w.T, ref, rtol=1e-9, atol=0)


def test_bank_covers_only_the_locations_a_plan_can_visit(make_doc):
    # D and E are listed but neither the start, an item's location nor a
    # destination; C holds an item; the bank keeps the scenario's order
    doc = make_doc(zones=[{"id": "z", "x0": 0, "y0": 10, "x1": 30, "y1": 20, "v_avg": 0.3,
                           "v_maxdelay": 0.5, "p_congested": 0.7}],
                   simulation={"samples": 64, "seed": 2})
    doc["locations"] = [{"id": "D", "x": 15, "y": 15}] + doc["locations"] + [
        {"id": "C", "x": 5, "y": 25}, {"id": "E", "x": 15, "y": 25}]
    doc["items"].append({"id": "iC", "location": "C"})
    s = parse_scenario(doc)
    w = build_world(s)
    assert w.location_ids == ("S", "A", "B", "C")
    # one definition of those locations, the one the scenario's check counts too
    from planner import scenario
    assert samples.planned_locations is scenario.planned_locations
    assert [l.id for l in scenario.planned_locations(s)] == list(w.location_ids)
    # each pair's leg times are those of the bank over all the locations
    every = shortest_paths(s.floor, s.locations)
    zcells, inv, _ = cell_inverse_speeds(s, every.grid, 64, 2)
    T_all = leg_times(every, zcells, inv, s.robot.v_max)
    keep = [every.location_ids.index(k) for k in w.location_ids]
    assert np.array_equal(w.T, T_all[np.ix_(keep, keep)])
    assert np.array_equal(w.dist, every.dist[np.ix_(keep, keep)])


def test_bank_does_not_depend_on_how_its_pairs_are_blocked(monkeypatch):
    doc = _zoned_doc(0)
    whole = build_world(parse_scenario(doc)).T
    monkeypatch.setattr(samples, "_BLOCK_VALUES", 1)  # one location row at a time
    assert np.array_equal(build_world(parse_scenario(doc)).T, whole)


# ---------------------------------------------------------------------------
# (h) memory: speed draws a few samples at a time, pair blocks by path length


def _one_shot_speeds(s, grid, n: int, seed: int) -> dict[int, np.ndarray]:
    """cell -> speeds per sample, from one N x cells normal draw per zone (in
    the documented order: N uniforms for "congested", then the normals)."""
    rng = np.random.default_rng(seed)
    v_max, v_min = s.robot.v_max, s.simulation.v_min
    speed: dict[int, np.ndarray] = {}
    for z in s.zones:
        cells = [i * grid.ny + j for i in range(grid.nx) for j in range(grid.ny)
                 if z.x0 <= (i + 0.5) * grid.cell_m <= z.x1 and z.y0 <= (j + 0.5) * grid.cell_m <= z.y1]
        congested = rng.random(n) < z.p_congested
        d = rng.normal(v_max - z.v_avg, z.v_maxdelay / 2, size=(n, len(cells)))
        for k, c in enumerate(cells):
            v = np.where(congested, np.minimum(np.maximum(v_max - d[:, k], v_min), v_max), v_max)
            speed[c] = np.minimum(speed.get(c, np.full(n, v_max)), v)
    return speed


@pytest.mark.parametrize("block", [1, 150, 1000, 2**23])  # 1, a few, many or all sample rows
@pytest.mark.parametrize("masked", [False, True])
def test_speeds_drawn_in_sample_blocks_are_bit_identical_to_one_draw(monkeypatch, block, masked):
    s = parse_scenario(_zoned_doc(1))
    grid = shortest_paths(s.floor, s.locations).grid
    ref = _one_shot_speeds(s, grid, 40, 7)
    mask = None
    if masked:  # keep every other zone cell, as build_world keeps those on paths
        mask = np.zeros(grid.nx * grid.ny, dtype=bool)
        mask[sorted(ref)[::2]] = True
    monkeypatch.setattr(samples, "_BLOCK_VALUES", block)
    zcells, inv, _ = cell_inverse_speeds(s, grid, 40, 7, cells=mask)
    expected = sorted(ref)[::2] if masked else sorted(ref)
    assert zcells.tolist() == expected
    assert np.array_equal(inv, 1.0 / np.array([ref[c] for c in expected]))


def test_a_large_zone_is_drawn_without_holding_all_its_draws():
    # 250,000 zone cells x 200 samples: one draw of them all is 400 MB; the
    # blocks of 2^23 values are 64 MB, and only the cells on paths are kept
    import tracemalloc

    doc = {"floor": {"width_m": 100, "height_m": 100, "cell_m": 0.2},
           "zones": [{"id": "z", "x0": 0, "y0": 0, "x1": 100, "y1": 100, "v_avg": 0.5,
                      "v_maxdelay": 0.4}],
           "locations": [{"id": "S", "x": 1, "y": 1}, {"id": "A", "x": 30, "y": 2},
                         {"id": "B", "x": 31, "y": 20}],
           "robot": {"start": "S"}, "items": [{"id": "i1", "location": "A"}],
           "goals": [{"id": "g1", "item": "i1", "destination": "B", "t_min": 0, "t_max": 900}],
           "simulation": {"samples": 200}}
    s = parse_scenario(doc)
    tracemalloc.start()
    try:
        w = build_world(s)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 200e6, f"{peak / 1e6:.0f} MB"
    assert np.all(w.T[0, 1] > w.dist[0, 1] / s.robot.v_max)  # the zone slows every sample


def _serpentine_doc() -> dict:
    """A 24 x 24 m floor of 1 m cells with eleven walls, each leaving a gap
    at alternate ends: S -> A winds up and down one-cell corridors, some 250
    steps against the nx + ny = 48 of a straight path.  S and T lie at one end,
    A and B at the other, so most pairs take the long way."""
    walls = [{"x0": x, "y0": 0 if k % 2 == 0 else 4, "x1": x + 1, "y1": 20 if k % 2 == 0 else 24}
             for k, x in enumerate(range(1, 23, 2))]
    return {
        "floor": {"width_m": 24, "height_m": 24, "cell_m": 1, "obstacles": walls},
        "zones": [{"id": "z1", "x0": 0, "y0": 10, "x1": 12, "y1": 24, "v_avg": 0.6,
                   "v_maxdelay": 0.8, "p_congested": 0.7},
                  {"id": "z2", "x0": 8, "y0": 0, "x1": 24, "y1": 14, "v_avg": 0.4,
                   "v_maxdelay": 0.5, "p_congested": 0.5}],
        "locations": [{"id": "S", "x": 0.5, "y": 0.5}, {"id": "T", "x": 0.5, "y": 1.5},
                      {"id": "A", "x": 23.5, "y": 0.5}, {"id": "B", "x": 23.5, "y": 1.5}],
        "robot": {"start": "S", "v_max": 1.2},
        "items": [{"id": "i1", "location": "A"}, {"id": "i2", "location": "T"}],
        "goals": [{"id": "g1", "item": "i1", "destination": "B", "t_min": 0, "t_max": 9000}],
        "simulation": {"samples": 8, "seed": 3, "v_min": 0.1},
    }


@pytest.mark.parametrize("block", [600, 2**23])
def test_pair_blocks_of_a_serpentine_floor_are_bounded_and_the_bank_is_right(monkeypatch, block):
    doc = _serpentine_doc()
    s = parse_scenario(doc)
    monkeypatch.setattr(samples, "_BLOCK_VALUES", block)
    w = build_world(s)
    steps_sa = len(w.paths.cells(0, 2)) - 1
    assert steps_sa > 4 * (24 + 24)  # the walls force a long path
    n, m = 8, 4
    seen = []
    for a, b in samples._pair_blocks(w.paths, n):
        steps = w.paths.steps(a, b)[0].size
        # leg times and path steps held at once stay within the budget
        assert a.size == 1 or steps + a.size * n <= block, (a.size, steps)
        seen += list(zip(a.tolist(), b.tolist()))
    assert seen == [(a, b) for a in range(m) for b in range(m)]  # every pair once, in order
    np.testing.assert_allclose(w.T, _reference_bank(doc, w.paths, n, 3), rtol=1e-9, atol=0)
