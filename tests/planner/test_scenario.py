"""Scenario validation and defaults (planning model, section 1).

Every rejected document must name the offending field path and value, with
one Problem per problem.
"""

from __future__ import annotations

import copy
import json
import math

import pytest

from planner.scenario import ScenarioError, parse_scenario


def only(problems, path):
    """The single problem of a list, which must be at ``path``."""
    assert [p.path for p in problems] == [path], problems
    return problems[0]


# ---------------------------------------------------------------------------
# Cross-field rules


def test_t_min_after_t_max(make_doc, problems_of):
    doc = make_doc(goals=[{"id": "g1", "item": "i1", "destination": "B",
                           "t_min": 300, "t_max": 120}])
    p = only(problems_of(doc), "goals[0].t_max")
    assert "120" in p.message and "300" in p.message
    assert str(p).startswith("goals[0].t_max: ")


def test_t_min_equal_t_max_is_valid(make_doc, parse):
    doc = make_doc(goals=[{"id": "g1", "item": "i1", "destination": "B",
                           "t_min": 300, "t_max": 300}])
    assert parse(doc).goals[0].t_max == 300


def test_unknown_item_of_a_goal(make_doc, problems_of):
    doc = make_doc(goals=[{"id": "g1", "item": "i9", "destination": "B",
                           "t_min": 0, "t_max": 10}])
    assert "i9" in only(problems_of(doc), "goals[0].item").message


def test_unknown_location_of_an_item(make_doc, problems_of):
    doc = make_doc(items=[{"id": "i1", "location": "L9"}])
    assert "L9" in only(problems_of(doc), "items[0].location").message


def test_unknown_destination_of_a_goal(make_doc, problems_of):
    doc = make_doc(goals=[{"id": "g1", "item": "i1", "destination": "L9",
                           "t_min": 0, "t_max": 10}])
    assert "L9" in only(problems_of(doc), "goals[0].destination").message


def test_unknown_start_location(make_doc, problems_of):
    doc = make_doc(robot={"start": "L9"})
    assert "L9" in only(problems_of(doc), "robot.start").message


@pytest.mark.parametrize("field", ["must_attempt", "must_skip"])
def test_unknown_goal_in_constraints(make_doc, problems_of, field):
    doc = make_doc(constraints={field: ["g1", "g9"]})
    assert "g9" in only(problems_of(doc), f"constraints.{field}[1]").message


def test_two_goals_for_one_item(make_doc, problems_of):
    doc = make_doc(goals=[
        {"id": "g1", "item": "i1", "destination": "B", "t_min": 0, "t_max": 10},
        {"id": "g2", "item": "i1", "destination": "S", "t_min": 0, "t_max": 10},
    ])
    p = only(problems_of(doc), "goals[1].item")
    assert "i1" in p.message and "g1" in p.message


@pytest.mark.parametrize("kind", ["locations", "items", "goals", "zones"])
def test_duplicate_ids(make_doc, problems_of, kind):
    doc = make_doc()
    if kind == "locations":
        doc["locations"].append({"id": "A", "x": 15, "y": 15})
        index = 3
    elif kind == "items":
        doc["items"].append({"id": "i1", "location": "S"})
        index = 1
    elif kind == "goals":
        doc["items"].append({"id": "i2", "location": "S"})
        doc["goals"].append({"id": "g1", "item": "i2", "destination": "B",
                             "t_min": 0, "t_max": 10})
        index = 1
    else:
        zone = {"id": "z", "x0": 0, "y0": 0, "x1": 10, "y1": 10, "v_avg": 0.5, "v_maxdelay": 0}
        doc["zones"] = [zone, dict(zone)]
        index = 1
    dup = doc[kind][index]["id"]
    p = only(problems_of(doc), f"{kind}[{index}].id")
    assert repr(dup) in p.message


def test_location_inside_an_obstacle(make_doc, problems_of):
    # the obstacle covers the centre (15, 15) of the middle cell
    floor = {"width_m": 30, "height_m": 30, "cell_m": 10,
             "obstacles": [{"x0": 12, "y0": 12, "x1": 18, "y1": 18}]}
    doc = make_doc(floor=floor)
    doc["locations"].append({"id": "M", "x": 14, "y": 16})
    p = only(problems_of(doc), "locations[3]")
    assert "(14, 16)" in p.message and "obstacle" in p.message


@pytest.mark.parametrize("x, y", [(30, 5), (5, 30), (-1, 5), (5, -0.5), (100, 100)])
def test_location_off_the_floor(make_doc, problems_of, x, y):
    doc = make_doc()
    doc["locations"][1].update(x=x, y=y)
    p = only(problems_of(doc), "locations[1]")
    assert f"({x}, {y})" in p.message and "off the floor" in p.message


def test_location_on_the_floor_edge_is_valid(make_doc, parse):
    doc = make_doc()
    doc["locations"][1].update(x=29.999, y=0)
    parse(doc)


def test_location_walled_in_by_obstacles(make_doc, problems_of):
    # 5 x 5 cells of 10 m (centres 5, 15, ..., 45); a ring of blocked cells
    # (i, j) with i, j in 2..4 around the free cell (3, 3)
    floor = {"width_m": 50, "height_m": 50, "cell_m": 10, "obstacles": [
        {"x0": 20, "y0": 24, "x1": 50, "y1": 26},  # cells (2..4, 2)
        {"x0": 20, "y0": 44, "x1": 50, "y1": 46},  # cells (2..4, 4)
        {"x0": 24, "y0": 20, "x1": 26, "y1": 50},  # cells (2, 2..4)
        {"x0": 44, "y0": 20, "x1": 46, "y1": 50},  # cells (4, 2..4)
    ]}
    doc = make_doc(floor=floor)
    doc["locations"][2].update(x=15, y=45)  # B stays outside the ring
    doc["locations"].append({"id": "W", "x": 35, "y": 35})
    p = only(problems_of(doc), "locations[3]")
    assert "'W'" in p.message and "reached" in p.message


def test_diagonal_gap_does_not_connect(make_doc, problems_of):
    # 3 x 3 cells; blocked (1, 0) and (0, 1): no corner cutting from (0, 0)
    floor = {"width_m": 30, "height_m": 30, "cell_m": 10, "obstacles": [
        {"x0": 10, "y0": 0, "x1": 20, "y1": 10},
        {"x0": 0, "y0": 10, "x1": 10, "y1": 20},
    ]}
    doc = make_doc(floor=floor)
    problems = problems_of(doc)
    # A (25, 5) and B (25, 25) cannot be reached from S (5, 5)
    assert sorted(p.path for p in problems) == ["locations[1]", "locations[2]"]


@pytest.mark.parametrize("capacity", [0, -1])
def test_capacity_below_one(make_doc, problems_of, capacity):
    doc = make_doc(robot={"start": "S", "capacity": capacity})
    assert f"got {capacity}" in only(problems_of(doc), "robot.capacity").message


@pytest.mark.parametrize("v_max", [0, -1.5])
def test_v_max_not_positive(make_doc, problems_of, v_max):
    doc = make_doc(robot={"start": "S", "v_max": v_max})
    assert f"got {v_max}" in only(problems_of(doc), "robot.v_max").message


@pytest.mark.parametrize("v_avg", [0, -0.2, 1.31, 5])
def test_v_avg_outside_zero_to_v_max(make_doc, problems_of, v_avg):
    doc = make_doc(zones=[{"id": "z1", "x0": 0, "y0": 0, "x1": 10, "y1": 10,
                           "v_avg": v_avg, "v_maxdelay": 0.2}])
    p = only(problems_of(doc), "zones[0].v_avg")
    assert str(v_avg) in p.message


def test_v_avg_equal_v_max_is_valid(make_doc, parse):
    doc = make_doc(robot={"start": "S", "v_max": 1.5},
                   zones=[{"id": "z1", "x0": 0, "y0": 0, "x1": 10, "y1": 10,
                           "v_avg": 1.5, "v_maxdelay": 0.2}])
    assert parse(doc).zones[0].v_avg == 1.5


@pytest.mark.parametrize("n", [0, -3, 100_001])
def test_samples_out_of_range(make_doc, problems_of, n):
    doc = make_doc(simulation={"samples": n})
    assert f"got {n}" in only(problems_of(doc), "simulation.samples").message


@pytest.mark.parametrize("n", [1, 100_000])
def test_samples_at_the_bounds_are_valid(make_doc, parse, n):
    assert parse(make_doc(simulation={"samples": n})).simulation.samples == n


def test_goal_both_attempted_and_skipped(make_doc, problems_of):
    doc = make_doc(constraints={"must_attempt": ["g1"], "must_skip": ["g1"]})
    p = only(problems_of(doc), "constraints.must_skip[0]")
    assert "g1" in p.message and "must_attempt" in p.message


def test_payload_larger_than_capacity(make_doc, problems_of):
    doc = make_doc(
        robot={"start": "S", "capacity": 2, "payload": ["i1", "i2", "i3"]},
        items=[{"id": f"i{k}", "location": "A"} for k in (1, 2, 3)],
        goals=[{"id": f"g{k}", "item": f"i{k}", "destination": "B", "t_min": 0, "t_max": 10}
               for k in (1, 2, 3)],
    )
    p = only(problems_of(doc), "robot.payload")
    assert "3" in p.message and "2" in p.message


def test_payload_equal_to_capacity_is_valid(make_doc, parse):
    doc = make_doc(
        robot={"start": "S", "capacity": 2, "payload": ["i1", "i2"]},
        items=[{"id": f"i{k}", "location": "A"} for k in (1, 2)],
        goals=[{"id": f"g{k}", "item": f"i{k}", "destination": "B", "t_min": 0, "t_max": 10}
               for k in (1, 2)],
    )
    assert parse(doc).robot.payload == ("i1", "i2")


def test_unknown_item_in_payload(make_doc, problems_of):
    doc = make_doc(robot={"start": "S", "payload": ["i9"]})
    assert "i9" in only(problems_of(doc), "robot.payload[0]").message


def test_payload_item_listed_twice(make_doc, problems_of):
    doc = make_doc(robot={"start": "S", "payload": ["i1", "i1"]})
    assert "i1" in only(problems_of(doc), "robot.payload[1]").message


def test_goal_of_a_carried_item_cannot_be_skipped(make_doc, problems_of):
    doc = make_doc(robot={"start": "S", "payload": ["i1"]}, constraints={"must_skip": ["g1"]})
    assert "g1" in only(problems_of(doc), "constraints.must_skip[0]").message


def test_obstacle_with_reversed_corners(make_doc, problems_of):
    doc = make_doc(floor={"width_m": 30, "height_m": 30, "cell_m": 10,
                          "obstacles": [{"x0": 20, "y0": 0, "x1": 12, "y1": 5}]})
    p = only(problems_of(doc), "floor.obstacles[0]")
    assert "12" in p.message and "20" in p.message


@pytest.mark.parametrize("dim", ["width_m", "height_m"])
def test_floor_not_a_multiple_of_the_cell(make_doc, problems_of, dim):
    floor = {"width_m": 30, "height_m": 30, "cell_m": 10}
    floor[dim] = 35
    p = only(problems_of(make_doc(floor=floor)), f"floor.{dim}")
    assert "35" in p.message and "10" in p.message


def test_v_min_above_v_max(make_doc, problems_of):
    doc = make_doc(robot={"start": "S", "v_max": 1.0}, simulation={"v_min": 1.5})
    assert "1.5" in only(problems_of(doc), "simulation.v_min").message


@pytest.mark.parametrize("where, path", [
    ("top", "colour"),
    ("robot", "robot.speed"),
    ("goal", "goals[0].deadline"),
])
def test_unknown_field_rejected(make_doc, problems_of, where, path):
    doc = make_doc()
    if where == "top":
        doc["colour"] = "red"
    elif where == "robot":
        doc["robot"]["speed"] = 2
    else:
        doc["goals"][0]["deadline"] = 5
    only(problems_of(doc), path)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers_rejected(make_doc, problems_of, value):
    doc = make_doc()
    doc["goals"][0]["t_max"] = value
    only(problems_of(doc), "goals[0].t_max")


def test_nan_in_floor_rejected(make_doc, problems_of):
    doc = make_doc(floor={"width_m": math.nan, "height_m": 30, "cell_m": 10})
    only(problems_of(doc), "floor.width_m")


# ---------------------------------------------------------------------------
# Several problems at once


def test_one_problem_per_cross_field_problem(make_doc, problems_of):
    doc = make_doc()
    doc["goals"][0].update(t_min=300, t_max=120)  # 1
    doc["items"].append({"id": "i2", "location": "Q"})  # 2
    doc["goals"].append({"id": "g2", "item": "i2", "destination": "R",  # 3
                         "t_min": 0, "t_max": 10})
    doc["locations"].append({"id": "S", "x": 15, "y": 15})  # 4
    doc["constraints"] = {"must_skip": ["g7"]}  # 5
    problems = problems_of(doc)
    assert sorted(p.path for p in problems) == sorted([
        "goals[0].t_max", "items[1].location", "goals[1].destination",
        "locations[3].id", "constraints.must_skip[0]"])
    err_text = str(ScenarioError(problems))
    assert "goals[0].t_max: 120 is before t_min 300" in err_text.splitlines()


def test_one_problem_per_field_problem(make_doc, problems_of):
    doc = make_doc(robot={"start": "S", "capacity": 0, "v_max": -1},
                   simulation={"samples": 0})
    problems = problems_of(doc)
    assert sorted(p.path for p in problems) == [
        "robot.capacity", "robot.v_max", "simulation.samples"]


def test_field_and_cross_field_problems_reported_together(make_doc, problems_of):
    doc = make_doc(robot={"start": "S", "capacity": 0})
    doc["goals"][0].update(t_min=300, t_max=120)
    problems = problems_of(doc)
    assert sorted(p.path for p in problems) == ["goals[0].t_max", "robot.capacity"]


# ---------------------------------------------------------------------------
# Defaults and the spec's example


MINIMAL = {
    "locations": [{"id": "L1", "x": 12.5, "y": 12.5}, {"id": "L2", "x": 87.5, "y": 72.5}],
    "robot": {"start": "L1"},
    "items": [{"id": "i1", "location": "L1"}],
    "goals": [{"id": "g1", "item": "i1", "destination": "L2", "t_min": 300, "t_max": 600}],
    "zones": [{"id": "z1", "x0": 20, "y0": 60, "x1": 80, "y1": 80,
               "v_avg": 0.4, "v_maxdelay": 0.6}],
}


def test_defaults_of_a_minimal_document():
    s = parse_scenario(copy.deepcopy(MINIMAL))
    f = s.floor
    assert (f.width_m, f.height_m, f.cell_m, tuple(f.obstacles)) == (100, 100, 5, ())
    assert s.zones[0].p_congested == 1.0
    r = s.robot
    assert (r.v_max, r.capacity, r.pick_s, r.place_s, r.start_time, tuple(r.payload)) == \
        (1.3, 2, 10, 10, 0, ())
    assert s.items[0].available_at == 0
    g = s.goals[0]
    assert (g.importance, g.human_effort, g.min_success) == (1, None, None)
    assert (tuple(s.constraints.must_attempt), tuple(s.constraints.must_skip)) == ((), ())
    c = s.cost
    assert (c.A, c.B, c.human_coef, c.robot_coef, c.min_success) == (1.0, 0.1, 0.01, 1.0, 0.1)
    sim = s.simulation
    assert (sim.samples, sim.seed, sim.v_min) == (1000, 0, 0.1)
    d = s.diversity
    assert (d.band, d.band_limit, d.count, d.order_weight, d.skip_weight, d.min_diversity) == \
        (0.25, 1000, 3, 1, 1, 1)
    assert s.sensitivity.relax_s == 300


SPEC_EXAMPLE = {
    "name": "example workcell",
    "floor": {"width_m": 100, "height_m": 100, "cell_m": 5,
              "obstacles": [{"x0": 40, "y0": 20, "x1": 60, "y1": 60}]},
    "zones": [{"id": "z1", "x0": 20, "y0": 60, "x1": 80, "y1": 80,
               "v_avg": 0.4, "v_maxdelay": 0.6, "p_congested": 1.0}],
    "locations": [{"id": "L1", "name": "Inventory A", "x": 12.5, "y": 12.5},
                  {"id": "L2", "name": "Assembly", "x": 87.5, "y": 72.5}],
    "robot": {"start": "L1", "v_max": 1.3, "capacity": 2, "pick_s": 10,
              "place_s": 10, "start_time": 0, "payload": []},
    "items": [{"id": "i1", "name": "gear", "location": "L1", "available_at": 0}],
    "goals": [{"id": "g1", "item": "i1", "destination": "L2", "t_min": 300,
               "t_max": 600, "importance": 1, "human_effort": None,
               "min_success": None}],
    "constraints": {"must_attempt": [], "must_skip": []},
    "cost": {"A": 1.0, "B": 0.1, "human_coef": 0.01, "robot_coef": 1.0,
             "min_success": 0.1},
    "simulation": {"samples": 1000, "seed": 0, "v_min": 0.1},
    "diversity": {"band": 0.25, "band_limit": 1000, "count": 3,
                  "order_weight": 1, "skip_weight": 1, "min_diversity": 1},
    "sensitivity": {"relax_s": 300},
}


def test_spec_example_validates():
    s = parse_scenario(copy.deepcopy(SPEC_EXAMPLE))
    assert s.name == "example workcell"
    assert [l.id for l in s.locations] == ["L1", "L2"]
    assert s.floor.obstacles[0].x1 == 60


def test_spec_example_round_trips_through_json():
    import json

    s = parse_scenario(copy.deepcopy(SPEC_EXAMPLE))
    again = parse_scenario(json.loads(s.to_json()))
    assert again == s


def test_a_floor_too_fine_or_a_bank_too_large_is_refused_before_building_it(make_doc, problems_of):
    doc = make_doc()
    doc["floor"] = {"width_m": 10000, "height_m": 10000, "cell_m": 1}
    doc["locations"] = [dict(l, x=l["x"], y=l["y"]) for l in doc["locations"]]
    assert any(p.path == "floor.cell_m" and "100,000,000 cells" in p.message for p in problems_of(doc))
    doc = make_doc()
    doc["locations"] += [{"id": f"X{k}", "x": 5 + k % 3, "y": 5} for k in range(200)]
    doc["items"] += [{"id": f"j{k}", "location": f"X{k}"} for k in range(200)]
    doc["simulation"] = {"samples": 100000}
    assert any(p.path == "simulation.samples" and "GiB" in p.message for p in problems_of(doc))


def test_the_bank_estimate_counts_only_the_locations_a_plan_can_visit(make_doc, parse, problems_of):
    # 203 locations of 100,000 samples would need 2 x 8 x 203^2 x 1e5 B = 61.4 GiB,
    # but a plan visits only S, A and B (start, item, destination): 14 MiB
    doc = make_doc(simulation={"samples": 100000})
    doc["locations"] += [{"id": f"X{k}", "x": 5 + k % 3, "y": 5} for k in range(200)]
    assert parse(doc).simulation.samples == 100000
    # goals' destinations count: S, A and 200 X: 16 x 202^2 x 1e5 B = 60.8 GiB
    doc["items"] += [{"id": f"j{k}", "location": "A"} for k in range(199)]
    doc["goals"] += [{"id": f"h{k}", "item": f"j{k}", "destination": f"X{k}",
                      "t_min": 0, "t_max": 10} for k in range(199)]
    p = only(problems_of(doc), "simulation.samples")
    assert "202 locations" in p.message and "60.8 GiB" in p.message


# ---------------------------------------------------------------------------
# Numbers are bounded (issue 6, point 3): the values that used to overflow


def test_a_huge_floor_of_tiny_cells_is_a_range_error_not_an_overflow(make_doc, problems_of):
    # width / cell = 1e608 overflowed round() inside the cross-field check
    doc = make_doc(floor={"width_m": 1e308, "height_m": 30, "cell_m": 1e-300})
    problems = problems_of(doc)
    assert sorted(p.path for p in problems) == ["floor.cell_m", "floor.width_m"]
    assert all("out of range" in p.message for p in problems)


def test_a_floor_within_range_but_huge_in_cells_is_refused_without_overflow(make_doc, problems_of):
    # 100 km by 1 cm cells: 1e14 cells, every number in range
    doc = make_doc(floor={"width_m": 100000, "height_m": 100000, "cell_m": 0.01})
    doc["locations"] = [dict(l, x=l["x"] + 0.001) for l in doc["locations"]]
    p = only(problems_of(doc), "floor.cell_m")
    assert "100,000,000,000,000 cells" in p.message


@pytest.mark.parametrize("part, field, value", [
    ("cost", "human_coef", 1e308), ("cost", "robot_coef", 1e308), ("cost", "A", 1e300),
    ("cost", "B", 1e300), ("goals", "importance", 1e308), ("goals", "human_effort", 1e308),
    ("goals", "t_max", 1.7e308), ("sensitivity", "relax_s", 1e308),
    ("robot", "pick_s", 1e308), ("robot", "v_max", 1e308), ("simulation", "v_min", 1e-300),
    ("robot", "capacity", 10**30), ("simulation", "seed", 2**64),
])
def test_huge_or_tiny_numbers_are_out_of_range(make_doc, problems_of, part, field, value):
    doc = make_doc()
    node = doc["goals"][0] if part == "goals" else doc.setdefault(part, {})
    node[field] = value
    path = "goals[0]." + field if part == "goals" else f"{part}.{field}"
    p = only(problems_of(doc), path)
    assert p.message.startswith("out of range: must be ") and "(got " in p.message


def test_out_of_range_names_the_bound_and_the_value(make_doc, problems_of):
    p = only(problems_of(make_doc(cost={"human_coef": 1e308})), "cost.human_coef")
    assert str(p) == "cost.human_coef: out of range: must be at most 1000000 (got 1e+308)"
    p = only(problems_of(make_doc(robot={"start": "S", "capacity": 0})), "robot.capacity")
    assert str(p) == "robot.capacity: out of range: must be at least 1 (got 0)"


def test_every_deadline_of_the_shift_can_be_relaxed_by_the_largest_relax_s(make_doc, parse):
    from planner.scenario import MAX_RELAX_S, MAX_TIME_S, replace_goal

    doc = make_doc(sensitivity={"relax_s": MAX_RELAX_S})
    doc["goals"][0].update(t_min=MAX_TIME_S, t_max=MAX_TIME_S)
    s = parse(doc)
    relaxed = replace_goal(s, "g1", t_max=s.goals[0].t_max + s.sensitivity.relax_s)
    assert relaxed.goals[0].t_max == 11_000_000


@pytest.mark.parametrize("where, field", [
    ("goal", "t_min"), ("goal", "t_max"), ("robot", "start_time"), ("item", "available_at"),
    ("robot", "pick_s"), ("robot", "place_s"),
])
def test_negative_times_are_rejected(make_doc, problems_of, where, field):
    # times are measured from the start of the shift
    doc = make_doc()
    node = {"goal": doc["goals"][0], "robot": doc["robot"], "item": doc["items"][0]}[where]
    node[field] = -5
    path = {"goal": "goals[0]", "robot": "robot", "item": "items[0]"}[where] + "." + field
    problems = problems_of(doc)
    assert path in [p.path for p in problems]
    assert "(got -5)" in next(p for p in problems if p.path == path).message


# ---------------------------------------------------------------------------
# Strict types (issue 6, point 5)


@pytest.mark.parametrize("path, value", [
    (("goals", 0, "t_max"), "1000"),
    (("robot", "capacity"), True),
    (("robot", "capacity"), "2"),
    (("robot", "v_max"), True),
    (("cost", "min_success"), False),
    (("simulation", "samples"), "16"),
    (("simulation", "samples"), 16.5),
    (("locations", 0, "x"), "5"),
    (("goals", 0, "human_effort"), "3"),
    (("locations", 0, "id"), 7),
    (("items", 0, "name"), 3),
])
def test_no_coercion_of_strings_and_bools(make_doc, problems_of, path, value):
    doc = make_doc()
    node = doc
    for part in path[:-1]:
        node = node.setdefault(part, {}) if isinstance(part, str) else node[part]
    node[path[-1]] = value
    text = ".".join(str(p) for p in path).replace(".0.", "[0].")
    p = only(problems_of(doc), text)
    assert p.message.startswith("must be a ")
    assert f"(got {json.dumps(value)})" in p.message


def test_json_integers_for_numbers_and_whole_floats_for_integers_are_accepted(make_doc, parse):
    doc = make_doc(robot={"start": "S", "v_max": 2, "capacity": 3.0},
                   simulation={"samples": 16.0, "seed": 1e3})
    s = parse(doc)
    assert (s.robot.v_max, s.robot.capacity, s.simulation.samples, s.simulation.seed) == \
        (2.0, 3, 16, 1000)
    assert type(s.robot.capacity) is int and type(s.robot.v_max) is float


def test_presets_and_random_scenarios_round_trip_through_their_json():
    from planner.presets import load_preset, preset_names, random_scenario
    from planner.scenario import revalidate

    for s in [load_preset(n) for n in preset_names()] + [random_scenario(8, 3)]:
        assert revalidate(s) == s
        assert parse_scenario(json.loads(s.to_json())) == s


# ---------------------------------------------------------------------------
# Rectangles off the floor (issue 6, point 5)


@pytest.mark.parametrize("rect, words", [
    ({"x0": 40, "y0": 0, "x1": 50, "y1": 10}, "lies wholly off the floor 30 x 30 m"),
    ({"x0": -20, "y0": -20, "x1": -10, "y1": -10}, "lies wholly off the floor 30 x 30 m"),
    ({"x0": 10, "y0": 10, "x1": 35, "y1": 20}, "(10, 10)-(35, 20) reaches past the floor 30 x 30 m "
                                                "(x1 35 > width_m 30)"),
    ({"x0": -1, "y0": 12, "x1": 8, "y1": 31}, "(x0 -1 < 0, y1 31 > height_m 30)"),
])
@pytest.mark.parametrize("kind", ["obstacle", "zone"])
def test_a_rectangle_off_the_floor_is_rejected(make_doc, problems_of, rect, words, kind):
    doc = make_doc()
    if kind == "obstacle":
        doc["floor"]["obstacles"] = [rect]
        path = "floor.obstacles[0]"
    else:
        doc["zones"] = [dict(rect, id="z", v_avg=0.5, v_maxdelay=0.1)]
        path = "zones[0]"
    assert words in only(problems_of(doc), path).message


def test_a_rectangle_reaching_exactly_to_the_walls_is_valid(make_doc, parse):
    doc = make_doc(zones=[{"id": "z", "x0": 0, "y0": 0, "x1": 30, "y1": 30,
                           "v_avg": 0.5, "v_maxdelay": 0.1}])
    doc["floor"]["obstacles"] = [{"x0": 10, "y0": 20, "x1": 20, "y1": 30}]
    s = parse(doc)
    assert s.zones[0].x1 == 30 and s.floor.obstacles[0].y1 == 30


# ---------------------------------------------------------------------------
# Empty lists and ids (issue 6, point 5)


@pytest.mark.parametrize("kind, words", [
    ("goals", "at least one goal is needed"),
    ("items", "at least one item is needed"),
    ("locations", "at least one location is needed"),
])
def test_an_empty_list_is_invalid_input(make_doc, problems_of, kind, words):
    doc = make_doc(**{kind: []})
    assert words in [p.message for p in problems_of(doc) if p.path == kind]


def test_an_invalid_goal_is_not_also_reported_as_a_missing_one(make_doc, problems_of):
    doc = make_doc()
    doc["goals"][0]["t_max"] = "soon"
    only(problems_of(doc), "goals[0].t_max")


@pytest.mark.parametrize("value, words", [
    ("   ", "must not be blank"),
    ("", "must not be empty"),
    (" g1", "must not start or end with whitespace"),
    ("g1\t", "must not start or end with whitespace"),
    ("g\n1", "must be printable"),
    ("g\x001", "must be printable"),
    ("g" * 101, "too long: at most 100 characters"),
])
@pytest.mark.parametrize("kind", ["locations", "items", "goals", "zones"])
def test_ids_are_printable_and_trimmed(make_doc, problems_of, value, words, kind):
    doc = make_doc(zones=[{"id": "z", "x0": 0, "y0": 0, "x1": 10, "y1": 10,
                           "v_avg": 0.5, "v_maxdelay": 0.1}])
    doc[kind][0]["id"] = value
    problems = problems_of(doc)
    p = next(p for p in problems if p.path == f"{kind}[0].id")
    assert words in p.message


def test_names_are_trimmed_and_printable(make_doc, parse, problems_of):
    doc = make_doc(name="  tiny  ")
    doc["items"][0]["name"] = " gear "
    s = parse(doc)
    assert (s.name, s.items[0].name) == ("tiny", "gear")
    doc["locations"][0]["name"] = "start\nhere"
    assert "must be printable" in only(problems_of(doc), "locations[0].name").message


# ---------------------------------------------------------------------------
# Misspelled keys (issue 6, point 11)


@pytest.mark.parametrize("where, key, path, hint", [
    ("goal", "t_mx", "goals[0].t_mx", "did you mean 't_max'?"),
    ("robot", "v_mx", "robot.v_mx", "did you mean 'v_max'?"),
    ("top", "simulaton", "simulaton", "did you mean 'simulation'?"),
    ("zone", "p_congestion", "zones[0].p_congestion", "did you mean 'p_congested'?"),
    ("top", "colour", "colour", "the fields here are name, floor, zones"),
])
def test_a_misspelled_key_is_answered_with_the_nearest_name(make_doc, problems_of, where, key,
                                                            path, hint):
    doc = make_doc(zones=[{"id": "z", "x0": 0, "y0": 0, "x1": 10, "y1": 10,
                           "v_avg": 0.5, "v_maxdelay": 0.1}])
    node = {"goal": doc["goals"][0], "robot": doc["robot"], "top": doc,
            "zone": doc["zones"][0]}[where]
    node[key] = node.pop(key.replace("mx", "max"), 1) if where != "top" else {}
    p = next(p for p in problems_of(doc) if p.path == path)
    assert p.message.startswith("unknown field")
    assert hint in p.message


def test_a_cross_field_problem_is_still_found_beside_an_unknown_field(make_doc, problems_of):
    doc = make_doc()
    doc["robot"]["colour"] = "red"
    doc["goals"][0].update(t_min=300, t_max=120)
    assert sorted(p.path for p in problems_of(doc)) == ["goals[0].t_max", "robot.colour"]


def test_an_integer_too_long_for_python_is_an_input_error(tmp_path):
    from planner.scenario import load_scenario

    path = tmp_path / "big.json"
    path.write_text('{"simulation": {"seed": ' + "9" * 5000 + "}}")
    with pytest.raises(ScenarioError, match="not valid JSON"):
        load_scenario(path)


# ---------------------------------------------------------------------------
# The JSON schema explains every field (issue 6, point 11)


def _schema_objects():
    from planner.scenario import scenario_schema

    schema = scenario_schema()
    return [("Scenario", schema)] + list(schema["$defs"].items())


def test_every_model_and_field_of_the_schema_has_a_description():
    missing = [name for name, d in _schema_objects() if not d.get("description")]
    missing += [f"{name}.{k}" for name, d in _schema_objects()
                for k, v in d["properties"].items() if not v.get("description")]
    assert missing == []


def test_model_descriptions_are_one_line_each():
    assert [name for name, d in _schema_objects() if "\n" in d["description"]] == []


def test_a_huge_whole_float_for_an_integer_is_out_of_range_not_a_fraction(make_doc, problems_of):
    p = only(problems_of(make_doc(simulation={"seed": 1e30})), "simulation.seed")
    assert str(p) == "simulation.seed: out of range: must be at most 9007199254740991 (got 1e+30)"


def test_a_missing_field_says_so(make_doc, problems_of):
    doc = make_doc()
    del doc["goals"][0]["t_max"]
    assert str(only(problems_of(doc), "goals[0].t_max")) == \
        "goals[0].t_max: missing (a required field)"


def test_every_number_of_the_schema_has_a_finite_range():
    def numbers(prop):
        return [prop] if prop.get("type") in ("number", "integer") else \
            [a for a in prop.get("anyOf", []) if a.get("type") in ("number", "integer")]

    unbounded = []
    for name, d in _schema_objects():
        for k, v in d["properties"].items():
            for n in numbers(v):
                lo = n.get("minimum", n.get("exclusiveMinimum"))
                hi = n.get("maximum", n.get("exclusiveMaximum"))
                if lo is None or hi is None or not (-1e6 <= lo and hi <= 2**53):
                    unbounded.append(f"{name}.{k}")
    assert unbounded == []


@pytest.mark.parametrize("model, field, words", [
    ("Cost", "human_coef", "square metre"),
    ("Cost", "robot_coef", "per metre"),
    ("Zone", "v_maxdelay", "2 sigma"),
    ("Zone", "v_maxdelay", "m/s"),
    ("Zone", "p_congested", "share"),
    ("Diversity", "band", "share above the optimal cost"),
    ("Diversity", "band_limit", "most plans"),
    ("Goal", "t_max", "seconds"),
    ("Robot", "v_max", "m/s"),
    ("Floor", "cell_m", "metres"),
])
def test_descriptions_give_the_meaning_and_the_unit(model, field, words):
    d = dict(_schema_objects())[model]
    assert words in d["properties"][field]["description"]


def test_the_scenario_checks_use_the_floor_grid_without_a_local_import():
    # imports run one way: floor <- scenario (issue 6, point 16)
    import inspect

    import planner.floor
    import planner.scenario

    assert planner.scenario.Grid is planner.floor.Grid
    assert "import" not in inspect.getsource(planner.scenario.check)


def test_a_negative_zero_is_a_zero(make_doc, parse):
    # numpy's normal() refuses a scale of -0.0: a v_maxdelay of -0.0 (>= 0) broke the samples
    from planner.samples import build_world

    doc = make_doc(zones=[{"id": "z", "x0": 0, "y0": 0, "x1": 30, "y1": 10,
                           "v_avg": 0.5, "v_maxdelay": -0.0}])
    s = parse(doc)
    assert math.copysign(1, s.zones[0].v_maxdelay) == 1
    assert build_world(s).T.shape[2] == 16


# ---------------------------------------------------------------------------
# What would take unreasonable time or memory is refused by the check


def _fine_floor_doc(make_doc, samples: int) -> dict:
    """100 x 100 m of 0.1 m cells (1,000,000 cells), one zone over all of it."""
    doc = make_doc(floor={"width_m": 100, "height_m": 100, "cell_m": 0.1},
                   zones=[{"id": "z", "x0": 0, "y0": 0, "x1": 100, "y1": 100,
                           "v_avg": 0.5, "v_maxdelay": 0.2}],
                   simulation={"samples": samples})
    return doc


def test_too_many_speed_draws_are_refused_naming_the_samples(make_doc, problems_of):
    # this scenario used to crash building the world: 1e5 x 1e6 draws, 745 GiB at once
    p = only(problems_of(_fine_floor_doc(make_doc, 100_000)), "simulation.samples")
    assert p.message == ("100,000 samples x 1,000,000 zone cells need 100,000,000,000 random "
                         "draws; at most 2,000,000,000 are supported (use fewer samples, larger "
                         "cells or smaller zones)")


def test_speed_draws_at_the_budget_are_accepted(make_doc, parse):
    # 2,000 samples x 1,000,000 cells: exactly the 2e9 draws supported
    assert parse(_fine_floor_doc(make_doc, 2_000)).simulation.samples == 2_000


def test_overlapping_zones_count_their_draws_each(make_doc, problems_of):
    doc = _fine_floor_doc(make_doc, 1_500)  # 1.5e9 draws for one zone: fine
    doc["zones"].append(dict(doc["zones"][0], id="z2"))  # the same cells again: 3e9
    assert "3,000,000,000 random draws" in only(problems_of(doc), "simulation.samples").message


def test_shortest_path_arrays_too_large_are_refused_naming_the_cell(make_doc, problems_of, parse):
    # 1,000,000 cells x 400 distinct location cells x 12 B (dist + predecessors) = 4.5 GiB
    doc = make_doc(floor={"width_m": 100, "height_m": 100, "cell_m": 0.1}, simulation={"samples": 1})
    doc["locations"] += [{"id": f"X{k}", "x": 50 + 0.1 * (k % 20), "y": 50 + 0.1 * (k // 20)}
                         for k in range(400)]
    assert parse(doc)  # listed but not visited: no path is computed from them
    doc["items"] += [{"id": f"j{k}", "location": f"X{k}"} for k in range(400)]
    p = only(problems_of(doc), "floor.cell_m")
    assert "403 cells of the locations a plan can visit need 4.5 GiB" in p.message
    assert "at most 4 GiB" in p.message
    # two locations in one cell share their shortest paths: 300 distinct cells, 3.4 GiB
    doc["locations"][3:] = [dict(l, x=50 + 0.1 * (k % 15) + 0.01, y=50 + 0.1 * (k // 15 % 20))
                            for k, l in enumerate(doc["locations"][3:])]
    assert parse(doc)


def test_a_thin_pillar_covering_no_cell_centre_is_accepted_as_described(make_doc, parse):
    from planner.floor import Grid
    from planner.scenario import Floor

    doc = make_doc(floor={"width_m": 30, "height_m": 30, "cell_m": 10,
                          "obstacles": [{"x0": 10, "y0": 10, "x1": 12, "y1": 20}]})
    s = parse(doc)
    assert not Grid(s.floor).blocked.any()  # it contains no cell centre and blocks nothing
    words = Floor.model_json_schema()["properties"]["obstacles"]["description"]
    assert "at least one cell centre" not in words
    assert "contains no cell centre" in words and "blocks nothing" in words
