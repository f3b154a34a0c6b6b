"""Plan evaluation, action parsing and the task plan (planning model, sections 4 and 5).

Hand-checked on the corridor of conftest.py (no zones, so every sample is the
same): S in cell 0, A in cell 2, B in cell 4, v_max 2 m/s, pick and place 10 s.
S -> A and A -> B are 20 m (10 s), S -> B is 40 m (20 s).  Item i1 is at A,
goal g1 takes it to B.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner.plan import Instance, PlanError, evaluate, parse_actions, task_plan
from planner.scenario import ScenarioError, parse_scenario

PICK_PLACE = [("pick", "g1"), ("place", "g1")]


def build(doc) -> Instance:
    return Instance.build(parse_scenario(doc))


def goal(gid="g1", item="i1", dest="B", t_min=0, t_max=1000, **extra) -> dict:
    return {"id": gid, "item": item, "destination": dest, "t_min": t_min, "t_max": t_max, **extra}


@pytest.fixture
def two_goals(corridor_doc):
    """g1: i1 at A -> B; g2: i2 at S -> B (importance 1, default cost)."""
    def f(**parts):
        doc = corridor_doc(**parts)
        if "items" not in parts:
            doc["items"].append({"id": "i2", "location": "S"})
        if "goals" not in parts:
            doc["goals"].append(goal("g2", item="i2"))
        return doc
    return f


# ---------------------------------------------------------------------------
# Arrival times and success


def test_single_goal_arrival_time(corridor_doc):
    ev = evaluate(build(corridor_doc()), PICK_PLACE)
    # move 10 + pick 10 + move 10 + place 10
    np.testing.assert_allclose(ev.arrival["g1"], 40.0)
    assert ev.success == {"g1": 1.0}
    assert ev.attempted == ["g1"] and ev.skipped == []
    assert ev.feasible and ev.violations == []


def test_start_time_shifts_the_arrival(corridor_doc):
    doc = corridor_doc(robot={"start": "S", "v_max": 2.0, "start_time": 100})
    np.testing.assert_allclose(evaluate(build(doc), PICK_PLACE).arrival["g1"], 140.0)


@pytest.mark.parametrize("t_min, arrival", [(0, 40), (35, 40), (45, 45), (100, 100)])
def test_robot_waits_until_t_min(corridor_doc, t_min, arrival):
    doc = corridor_doc(goals=[goal(t_min=t_min)])
    np.testing.assert_allclose(evaluate(build(doc), PICK_PLACE).arrival["g1"], arrival)


@pytest.mark.parametrize("t_max, success", [(1000, 1.0), (40, 1.0), (39.999, 0.0), (0, 0.0)])
def test_success_depends_on_t_max(corridor_doc, t_max, success):
    doc = corridor_doc(goals=[goal(t_max=t_max)])
    assert evaluate(build(doc), PICK_PLACE).success["g1"] == success


@pytest.mark.parametrize("available_at, arrival", [(0, 40), (5, 40), (50, 80)])
def test_available_at_delays_the_pick(corridor_doc, available_at, arrival):
    doc = corridor_doc(items=[{"id": "i1", "location": "A", "available_at": available_at}])
    np.testing.assert_allclose(evaluate(build(doc), PICK_PLACE).arrival["g1"], arrival)


def test_initial_payload_needs_no_pick(corridor_doc):
    doc = corridor_doc(robot={"start": "S", "v_max": 2.0, "payload": ["i1"]})
    ev = evaluate(build(doc), [("place", "g1")])
    assert ev.feasible, ev.violations
    np.testing.assert_allclose(ev.arrival["g1"], 30.0)  # move S -> B 20 + place 10
    assert ev.robot_distance == {"g1": 40.0}


def test_picking_an_item_already_on_the_robot_is_a_violation(corridor_doc):
    doc = corridor_doc(robot={"start": "S", "v_max": 2.0, "payload": ["i1"]})
    ev = evaluate(build(doc), PICK_PLACE)
    assert not ev.feasible
    assert any("g1" in v for v in ev.violations)


def test_payload_goal_not_placed_is_a_violation(corridor_doc):
    doc = corridor_doc(robot={"start": "S", "v_max": 2.0, "payload": ["i1"]})
    ev = evaluate(build(doc), [])
    assert not ev.feasible
    assert any("g1" in v for v in ev.violations)


def test_place_order_may_differ_from_pick_order(two_goals):
    ev = evaluate(build(two_goals()), [("pick", "g1"), ("pick", "g2"), ("place", "g2"),
                                       ("place", "g1")])
    assert ev.feasible, ev.violations
    assert ev.attempted == ["g2", "g1"]
    # S->A 10, pick 20, A->S 10, pick 40, S->B 20, place 70, place 80
    np.testing.assert_allclose(ev.arrival["g2"], 70.0)
    np.testing.assert_allclose(ev.arrival["g1"], 80.0)


# ---------------------------------------------------------------------------
# Cost


def _costly(corridor_doc, **goal_fields):
    return corridor_doc(goals=[goal(importance=3, **goal_fields)],
                        cost={"A": 2.0, "B": 0.1, "human_coef": 0.01, "robot_coef": 0.5,
                              "min_success": 0.0})


def test_cost_of_a_successful_goal_is_robot_cost_only(corridor_doc):
    ev = evaluate(build(_costly(corridor_doc)), PICK_PLACE)
    # B * I * robot_coef * (pick leg 20 + place leg 20) = 0.1 * 3 * 0.5 * 40
    assert ev.human_cost == pytest.approx(0.0)
    assert ev.robot_cost == pytest.approx(6.0)
    assert ev.cost == pytest.approx(6.0)
    assert ev.robot_distance == {"g1": pytest.approx(40.0)}


def test_cost_of_a_failed_goal_adds_the_human_effort(corridor_doc):
    ev = evaluate(build(_costly(corridor_doc, t_max=39)), PICK_PLACE)
    # e_h = 0.01 * (20 + 20)^2 = 16; A * I * e_h * (1 - 0) = 2 * 3 * 16
    assert ev.success["g1"] == 0.0
    assert ev.human_cost == pytest.approx(96.0)
    assert ev.robot_cost == pytest.approx(6.0)
    assert ev.cost == pytest.approx(102.0)


def test_skipping_costs_the_human_effort_and_no_robot(corridor_doc):
    ev = evaluate(build(_costly(corridor_doc)), [])
    assert ev.attempted == [] and ev.skipped == ["g1"]
    assert ev.success == {"g1": 0.0}
    assert (ev.human_cost, ev.robot_cost, ev.cost) == (pytest.approx(96.0), 0.0, pytest.approx(96.0))
    assert ev.feasible


def test_human_effort_overrides_the_distance_formula(corridor_doc):
    ev = evaluate(build(_costly(corridor_doc, human_effort=50)), [])
    assert ev.cost == pytest.approx(2 * 3 * 50)


def test_human_distance_is_the_round_trip_item_to_destination(two_goals):
    # g2's item is at S, its destination B: d_h = 40 + 40, e_h = 0.01 * 80^2 = 64
    # g1: e_h = 0.01 * 40^2 = 16; A = 1, importance 1
    ev = evaluate(build(two_goals()), [])
    assert ev.cost == pytest.approx(64 + 16)


def test_robot_distance_counts_the_legs_right_before_pick_and_place(two_goals):
    inst = build(two_goals())
    # pick g2 at S (0 m), pick g1 at A (20 m), place g1 at B (20 m), place g2 at B (0 m)
    ev = evaluate(inst, [("pick", "g2"), ("pick", "g1"), ("place", "g1"), ("place", "g2")])
    assert ev.robot_distance == {"g1": pytest.approx(40.0), "g2": pytest.approx(0.0)}
    assert ev.robot_cost == pytest.approx(0.1 * 40)
    # one after the other: g2's legs are B -> S (40 m) and S -> B (40 m)
    ev = evaluate(inst, [("pick", "g1"), ("place", "g1"), ("pick", "g2"), ("place", "g2")])
    assert ev.robot_distance == {"g1": pytest.approx(40.0), "g2": pytest.approx(80.0)}
    assert ev.robot_cost == pytest.approx(0.1 * 120)
    np.testing.assert_allclose(ev.arrival["g2"], 100.0)


# ---------------------------------------------------------------------------
# Violations


def test_capacity_exceeded_is_a_violation(two_goals):
    doc = two_goals(robot={"start": "S", "v_max": 2.0, "capacity": 1})
    ev = evaluate(build(doc), [("pick", "g2"), ("pick", "g1"), ("place", "g1"), ("place", "g2")])
    assert not ev.feasible
    assert len(ev.violations) == 1 and "capacity" in ev.violations[0]
    # the same goals one at a time are fine
    ev = evaluate(build(doc), [("pick", "g2"), ("place", "g2"), ("pick", "g1"), ("place", "g1")])
    assert ev.feasible, ev.violations


def test_capacity_counts_the_initial_payload(two_goals):
    doc = two_goals(robot={"start": "S", "v_max": 2.0, "capacity": 1, "payload": ["i1"]})
    ev = evaluate(build(doc), [("pick", "g2"), ("place", "g2"), ("place", "g1")])
    assert not ev.feasible and any("capacity" in v for v in ev.violations)


def test_capacity_violation_names_the_goal(two_goals):
    doc = two_goals(robot={"start": "S", "v_max": 2.0, "capacity": 1})
    ev = evaluate(build(doc), [("pick", "g2"), ("pick", "g1"), ("place", "g1"), ("place", "g2")])
    assert any("g1" in v and "capacity" in v for v in ev.violations), ev.violations


def test_place_before_pick_is_a_violation(corridor_doc):
    ev = evaluate(build(corridor_doc()), [("place", "g1"), ("pick", "g1")])
    assert not ev.feasible
    assert any("g1" in v and "before" in v for v in ev.violations), ev.violations
    assert ev.attempted == []


def test_picked_twice_is_a_violation(corridor_doc):
    ev = evaluate(build(corridor_doc()), [("pick", "g1"), ("pick", "g1"), ("place", "g1")])
    assert not ev.feasible and any("g1" in v and "twice" in v for v in ev.violations)


def test_placed_twice_is_a_violation(corridor_doc):
    ev = evaluate(build(corridor_doc()), PICK_PLACE + [("place", "g1")])
    assert not ev.feasible and any("g1" in v and "twice" in v for v in ev.violations)


def test_picked_but_never_placed_is_a_violation(corridor_doc):
    ev = evaluate(build(corridor_doc()), [("pick", "g1")])
    assert not ev.feasible and any("g1" in v and "never placed" in v for v in ev.violations)
    assert ev.skipped == ["g1"]


def test_acting_on_a_must_skip_goal_is_a_violation(two_goals):
    doc = two_goals(constraints={"must_skip": ["g1"]})
    ev = evaluate(build(doc), PICK_PLACE)
    assert not ev.feasible
    assert any("g1" in v and "must_skip" in v for v in ev.violations), ev.violations
    assert evaluate(build(doc), [("pick", "g2"), ("place", "g2")]).feasible


def test_missing_must_attempt_goal_is_a_violation(two_goals):
    doc = two_goals(constraints={"must_attempt": ["g1"]})
    ev = evaluate(build(doc), [("pick", "g2"), ("place", "g2")])
    assert not ev.feasible
    assert ev.violations == [v for v in ev.violations if "g1" in v and "must_attempt" in v]
    assert len(ev.violations) == 1
    assert evaluate(build(doc), PICK_PLACE).feasible


def test_the_empty_plan_is_feasible_without_must_attempt(two_goals):
    assert evaluate(build(two_goals()), []).feasible


def test_goal_min_success_missed_is_a_violation(corridor_doc):
    doc = corridor_doc(goals=[goal(t_max=39, min_success=0.5)])
    ev = evaluate(build(doc), PICK_PLACE)
    assert not ev.feasible
    assert len(ev.violations) == 1 and "g1" in ev.violations[0]


def test_default_min_success_applies_to_goals_without_their_own(corridor_doc):
    doc = corridor_doc(goals=[goal(t_max=39)], cost={"min_success": 0.1})
    assert not evaluate(build(doc), PICK_PLACE).feasible
    doc = corridor_doc(goals=[goal(t_max=39, min_success=0.0)], cost={"min_success": 0.1})
    assert evaluate(build(doc), PICK_PLACE).feasible


def test_min_success_does_not_bind_a_skipped_goal(corridor_doc):
    doc = corridor_doc(goals=[goal(t_max=39, min_success=1.0)])
    assert evaluate(build(doc), []).feasible


# ---------------------------------------------------------------------------
# Random congestion: evaluate against a re-implementation of section 4 on T


def test_evaluate_matches_an_independent_simulation_on_the_samples(two_goals):
    doc = two_goals(
        zones=[{"id": "z", "x0": 15, "y0": 5, "x1": 35, "y1": 5, "v_avg": 0.6,
                "v_maxdelay": 0.8, "p_congested": 0.5}],
        items=[{"id": "i1", "location": "A", "available_at": 30}, {"id": "i2", "location": "S"}],
        goals=[goal("g1", t_min=60, t_max=110, importance=2),
               goal("g2", item="i2", t_min=0, t_max=120, importance=1)],
        simulation={"samples": 300, "seed": 2},
    )
    inst = build(doc)
    T = inst.world.T
    ids = inst.world.location_ids
    loc = {k: ids.index(k) for k in ("S", "A", "B")}
    actions = [("pick", "g2"), ("pick", "g1"), ("place", "g1"), ("place", "g2")]
    # by hand: where each action happens, and the waits of section 4
    t = np.zeros(inst.n_samples)
    here = loc["S"]
    arrival = {}
    for kind, gid, where in [("pick", "g2", "S"), ("pick", "g1", "A"),
                             ("place", "g1", "B"), ("place", "g2", "B")]:
        t = t + T[here, loc[where]]
        here = loc[where]
        if kind == "pick":
            t = np.maximum(t, 30.0 if gid == "g1" else 0.0) + 10
        else:
            t = np.maximum(t + 10, 60.0 if gid == "g1" else 0.0)
            arrival[gid] = t
    p1 = np.mean(arrival["g1"] <= 110)
    p2 = np.mean(arrival["g2"] <= 120)
    assert 0.05 < p1 < 0.95 and 0.05 < p2 < 0.95  # a case that discriminates
    ev = evaluate(inst, actions)
    np.testing.assert_array_equal(ev.arrival["g1"], arrival["g1"])
    np.testing.assert_array_equal(ev.arrival["g2"], arrival["g2"])
    assert ev.success == {"g1": pytest.approx(p1), "g2": pytest.approx(p2)}
    # e_h(g1) = 0.01 * 40^2 = 16, e_h(g2) = 0.01 * 80^2 = 64; robot legs 40 and 0 m
    human = 1.0 * (2 * 16 * (1 - p1) + 1 * 64 * (1 - p2))
    robot = 0.1 * (2 * 1.0 * 40 + 1 * 1.0 * 0)
    assert ev.human_cost == pytest.approx(human)
    assert ev.robot_cost == pytest.approx(robot)
    assert ev.cost == pytest.approx(human + robot)


# ---------------------------------------------------------------------------
# parse_actions and malformed action lists


def test_parse_actions():
    assert parse_actions("pick:g1,pick:g2,place:g2,place:g1") == [
        ("pick", "g1"), ("pick", "g2"), ("place", "g2"), ("place", "g1")]
    assert parse_actions(" pick : g1 , PLACE:g1 ") == PICK_PLACE
    assert parse_actions("") == []
    assert parse_actions("   ") == []


@pytest.mark.parametrize("text, index", [
    ("pick-g1", 0), ("drop:g1", 0), ("pick:", 0), ("pick:g1,place", 1),
    ("pick:g1,,place:g1", 1), (":g1", 0),
])
def test_parse_actions_errors_name_the_action(text, index):
    with pytest.raises(ScenarioError) as info:
        parse_actions(text)
    assert [p.path for p in info.value.problems] == [f"actions[{index}]"]


@pytest.mark.parametrize("actions, index", [
    ([("pick", "g1"), ("place", "g9")], 1),
    ([("drop", "g1")], 0),
    ([("pick",)], 0),
])
def test_evaluate_rejects_malformed_actions(corridor_doc, actions, index):
    with pytest.raises(PlanError) as info:
        evaluate(build(corridor_doc()), actions)
    assert [p.path for p in info.value.problems] == [f"actions[{index}]"]


# ---------------------------------------------------------------------------
# The task plan


def _kinds(steps):
    return [s["kind"] for s in steps]


def test_task_plan_steps_with_a_wait_before_the_place(corridor_doc):
    doc = corridor_doc(goals=[goal(t_min=100, t_max=150)])
    doc["locations"][1].update(x=21, y=8)  # A is still cell 2, centre (25, 5)
    steps = task_plan(build(doc), PICK_PLACE)
    assert _kinds(steps) == ["move", "pick", "move", "wait", "place"]
    assert [s["t_p50"] for s in steps] == pytest.approx([10, 20, 30, 90, 100])
    assert [s["load"] for s in steps] == [0, 1, 1, 1, 0]
    assert [s["goal"] for s in steps] == ["g1"] * 5
    assert [s["location"] for s in steps] == ["A", "A", "B", "B", "B"]
    m1, m2 = steps[0], steps[2]
    assert (m1["from"], m1["to"], m2["from"], m2["to"]) == ("S", "A", "A", "B")
    assert m1["path"] == [[5, 5], [15, 5], [25, 5]]
    assert m2["path"] == [[25, 5], [35, 5], [45, 5]]
    assert m1["distance_m"] == pytest.approx(20) and m2["distance_m"] == pytest.approx(20)
    assert steps[3]["share_waiting"] == 1.0
    assert steps[4]["success"] == 1.0


def test_task_plan_waits_for_an_item_not_yet_available(corridor_doc):
    doc = corridor_doc(items=[{"id": "i1", "location": "A", "available_at": 50}])
    steps = task_plan(build(doc), PICK_PLACE)
    assert _kinds(steps) == ["move", "wait", "pick", "move", "place"]
    assert [s["t_p50"] for s in steps] == pytest.approx([10, 50, 60, 70, 80])


def test_task_plan_has_no_move_where_the_robot_already_is(corridor_doc):
    doc = corridor_doc(items=[{"id": "i1", "location": "S"}])
    steps = task_plan(build(doc), PICK_PLACE)
    assert _kinds(steps) == ["pick", "move", "place"]
    assert steps[1]["path"][0] == [5, 5] and steps[1]["path"][-1] == [45, 5]
    assert [s["t_p50"] for s in steps] == pytest.approx([10, 30, 40])


def test_task_plan_starts_with_the_initial_payload(corridor_doc):
    doc = corridor_doc(robot={"start": "S", "v_max": 2.0, "payload": ["i1"]})
    steps = task_plan(build(doc), [("place", "g1")])
    assert _kinds(steps) == ["move", "place"]
    assert [s["load"] for s in steps] == [1, 0]


def test_task_plan_percentiles_under_congestion(corridor_doc):
    doc = corridor_doc(
        zones=[{"id": "z", "x0": 5, "y0": 5, "x1": 45, "y1": 5, "v_avg": 0.5,
                "v_maxdelay": 1.0, "p_congested": 0.7}],
        goals=[goal(t_min=60, t_max=200)],
        simulation={"samples": 400, "seed": 1},
    )
    inst = build(doc)
    steps = task_plan(inst, PICK_PLACE)
    for s in steps:
        assert s["t_p10"] <= s["t_p50"] <= s["t_p90"]
    assert steps[0]["t_p10"] < steps[0]["t_p90"]  # really spread
    for a, b in zip(steps, steps[1:]):  # time only grows along the plan
        assert a["t_p10"] <= b["t_p10"] and a["t_p50"] <= b["t_p50"] and a["t_p90"] <= b["t_p90"]
    T = inst.world.T
    S, A, B = (inst.world.location_ids.index(k) for k in ("S", "A", "B"))
    arrival = np.maximum(T[S, A] + 10 + T[A, B] + 10, 60)  # section 4 by hand
    place = steps[-1]
    assert place["kind"] == "place"
    assert [place["t_p10"], place["t_p50"], place["t_p90"]] == pytest.approx(
        list(np.percentile(arrival, [10, 50, 90])))
    assert place["success"] == pytest.approx(np.mean(arrival <= 200))


def test_plan_object_has_the_keys_of_the_cli_contract(two_goals):
    ev = evaluate(build(two_goals()), PICK_PLACE)
    d = ev.to_dict(with_feasibility=True)
    assert set(d) >= {"attempted", "skipped", "actions", "cost", "human_cost", "robot_cost",
                      "success", "feasible", "violations"}
    assert d["attempted"] == ["g1"] and d["skipped"] == ["g2"]
    assert d["actions"] == [["pick", "g1"], ["place", "g1"]]
    assert d["cost"] == pytest.approx(d["human_cost"] + d["robot_cost"])
    assert set(d["success"]) == {"g1", "g2"}
    assert "feasible" not in ev.to_dict()


def test_an_invalid_place_neither_frees_capacity_nor_delivers(two_goals):
    doc = two_goals()
    doc["robot"]["capacity"] = 1
    inst = build(doc)
    ev = evaluate(inst, [("place", "g2"), ("pick", "g1"), ("pick", "g2"), ("place", "g1"),
                         ("place", "g2")])
    assert any("placed before it is picked" in v for v in ev.violations)
    assert any("picking g2 makes the load 2" in v for v in ev.violations)
    assert not ev.feasible


def test_success_is_read_at_the_valid_place(two_goals):
    inst = build(two_goals())
    good = evaluate(inst, [("pick", "g1"), ("place", "g1")])
    odd = evaluate(inst, [("place", "g1"), ("pick", "g1"), ("place", "g1")])
    assert odd.attempted == ["g1"]
    assert odd.arrival["g1"].min() > good.arrival["g1"].min()  # delivered by the second place
    assert not odd.feasible
