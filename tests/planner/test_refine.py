"""The four human inputs (Table I), their validation, undo and the history."""

from __future__ import annotations

import math

import pytest

from planner.presets import load_preset
from planner.refine import (
    History,
    HumanInput,
    allow_skip,
    apply_input,
    apply_inputs,
    parse_command,
    parse_time,
    relax_deadline,
    require,
    set_min_success,
)
from planner.scenario import ScenarioError


@pytest.fixture(scope="module")
def s():
    return load_preset("case-mixed")


def unchanged_except(a, b, goal=None, fields=()):
    for ga, gb in zip(a.goals, b.goals):
        da, db = ga.model_dump(), gb.model_dump()
        if ga.id == goal:
            for f in fields:
                da.pop(f), db.pop(f)
        assert da == db


def test_x1_sets_the_deadline(s):
    t = s.goal("g3").t_max + 300
    n = apply_input(s, relax_deadline("g3", t))
    assert n.goal("g3").t_max == t
    unchanged_except(s, n, "g3", ["t_max"])
    assert n.constraints == s.constraints
    assert s.goal("g3").t_max == t - 300  # the input scenario is not changed


def test_x2_requires_and_lifts_a_skip(s):
    n = apply_inputs(s, [allow_skip("g2")])
    n2 = apply_input(n, require("g2"))
    assert "g2" in n2.constraints.must_attempt and "g2" not in n2.constraints.must_skip
    unchanged_except(s, n2)


def test_x3_allows_a_skip_and_lifts_a_requirement(s):
    n = apply_inputs(s, [require("g4"), require("g5")])
    n2 = apply_input(n, allow_skip("g4"))
    assert n2.constraints.must_attempt == ("g5",) and n2.constraints.must_skip == ("g4",)


def test_x4_sets_the_minimum_success(s):
    n = apply_input(s, set_min_success("g1", 0.9))
    assert n.goal("g1").min_success == 0.9
    unchanged_except(s, n, "g1", ["min_success"])
    assert apply_input(n, set_min_success("g1", 0.0)).goal("g1").min_success == 0.0


@pytest.mark.parametrize("inputs, path, words", [
    ([require("g9")], "inputs[0].goal",
     "x2 g9: unknown goal 'g9'; the goals are g1, g2, g3, g4, g5, g6"),
    # g3's window opens at 11:09 (669 s) in the preset
    ([relax_deadline("g3", 60)], "inputs[0].t_max",
     "x1 g3 1:00: 1:00 is before the window opens at 11:09"),
    # values HumanInput refuses, unchecked as parse_command makes them first
    ([HumanInput.model_construct(kind="x4", goal="g3", min_success=1.5)], "inputs[0].min_success",
     "x4 g3 1.5: 1.5 is not a probability (0 to 1)"),
    ([HumanInput.model_construct(kind="x4", goal="g3", min_success=-0.1)], "inputs[0].min_success",
     "x4 g3 -0.1: -0.1 is not a probability"),
    ([HumanInput.model_construct(kind="x1", goal="g3", t_max=1e8)], "inputs[0].t_max",
     "x1 g3 1666666:40: 1666666:40 is after the latest deadline allowed, 183333:20"),
    ([require("g3"), allow_skip("g3")], "inputs", "x2 g3; x3 g3: g3 is forced both ways"),
    ([HumanInput(kind="x1", goal="g2")], "inputs[0].t_max", "x1 g2: x1 needs the new deadline"),
    ([HumanInput(kind="x4", goal="g2")], "inputs[0].min_success",
     "x4 g2: x4 needs the minimum success"),
])
def test_bad_inputs_are_rejected_with_the_field_and_value(s, inputs, path, words):
    assert s.goal("g3").t_min == 669  # the window the x1 message names
    with pytest.raises(ScenarioError) as e:
        apply_inputs(s, inputs)
    assert any(p.path == path and p.message.startswith(words) for p in e.value.problems), \
        e.value.problems


@pytest.mark.parametrize("line, message", [
    # the input as typed leads, the times in m:ss as the table shows them
    ("x1 g4 1:00", "x1 g4 1:00: 1:00 is before the window opens at 10:50"),
    ("x1 g4 60", "x1 g4 60: 1:00 is before the window opens at 10:50"),
    ("x4  g3   1.5", "x4 g3 1.5: 1.5 is not a probability (0 to 1)"),
    ("x4 g3 high", "x4 g3 high: high is not a probability (0 to 1)"),
    ("x4 g3 nan", "x4 g3 nan: nan is not a probability (0 to 1)"),
    ("x1 g3 soon", "x1 g3 soon: soon is not a time"),
    ("x1 g3 " + "9" * 400, "is too far off to be a time"),
    ("x3 g2 g9", "x3 g9: unknown goal 'g9'; the goals are g1, g2, g3, g4, g5, g6"),
    ("x2 g1; x1 g1 25:00; x3 g1", "x2 g1; x3 g1: g1 is forced both ways"),
    ("x7 g1", "x7 g1: unknown input 'x7'; the inputs are x1, x2, x3 and x4"),
    ("x3", "x3: x3 needs at least one goal"),
    # past the latest deadline the scenario allows (MAX_DEADLINE_S, 11,000,000 s)
    ("x1 g4 100000000", "x1 g4 100000000: 1666666:40 is after the latest deadline allowed, 183333:20"),
    ("x1 g4 +" + "9" * 20, "is after the latest deadline allowed, 183333:20"),
    ("x1 g4 99999999:00", "x1 g4 99999999:00: 99999999:00 is after the latest deadline allowed"),
])
def test_typed_inputs_are_answered_in_the_tables_language(s, line, message):
    assert s.goal("g4").t_min == 650  # 10:50
    with pytest.raises(ScenarioError) as e:
        parse_command(s, line)
    assert any(p.message.startswith(message) or message in p.message
               for p in e.value.problems), e.value.problems


def test_equal_looking_times_are_told_apart(s):
    t_min = s.goal("g3").t_min
    with pytest.raises(ScenarioError) as e:
        apply_input(s, relax_deadline("g3", t_min - 0.2))
    # 668.8 and 669 both print 11:09: the message shows tenths instead
    assert e.value.problems[0].message.endswith(
        f"{t_min - 0.2:.1f} s is before the window opens at {t_min:.1f} s")


def test_inputs_say_what_they_do():
    from planner.refine import KINDS

    assert "person takes it over" in KINDS["x3"] and "skips" in KINDS["x3"]
    assert "when the robot attempts the goal" in KINDS["x4"] and "x2 GOAL" in KINDS["x4"]


def test_the_person_cannot_take_over_an_item_already_on_the_robot(s):
    doc = s.model_dump(mode="json")
    doc["robot"]["payload"] = ["i2"]
    from planner.scenario import parse_scenario

    sp = parse_scenario(doc)
    with pytest.raises(ScenarioError, match="already on the robot"):
        apply_input(sp, allow_skip("g2"))


def test_history_is_append_only_and_undo_is_a_revision(s):
    h = History.start(s)
    r1 = h.add([require("g1"), set_min_success("g1", 0.9)])
    r2 = h.add([allow_skip("g6")])
    assert [r.number for r in h.revisions] == [0, 1, 2]
    u = h.undo()
    assert u.number == 3 and u.undo_of == 2 and u.parent == 2
    assert u.scenario == r1.scenario
    u2 = h.undo()
    assert u2.number == 4 and u2.undo_of == 1 and u2.scenario == s
    assert not h.can_undo()
    with pytest.raises(ScenarioError, match="nothing to undo"):
        h.undo()
    # nothing was overwritten
    assert h.revisions[1] is r1 and h.revisions[2] is r2
    assert "g6" in h.revisions[2].scenario.constraints.must_skip
    d = h.to_dict()
    assert [r["number"] for r in d["revisions"]] == [0, 1, 2, 3, 4]
    assert d["revisions"][3]["description"] == "revision 3: undo revision 2"


def test_failed_input_leaves_the_history_as_it_was(s):
    h = History.start(s)
    h.add([require("g1")])
    with pytest.raises(ScenarioError):
        h.add([relax_deadline("g2", 1)])
    assert len(h.revisions) == 2


def test_parse_command(s):
    t3 = s.goal("g3").t_max
    assert parse_command(s, "x1 g3 25:00") == [HumanInput(kind="x1", goal="g3", t_max=1500)]
    assert parse_command(s, "x1 g3 +5:00")[0].t_max == t3 + 300
    assert parse_command(s, "x1 g3 +300")[0].t_max == t3 + 300
    assert parse_command(s, "x2 g3; x3 g4 g6; x4 g3 0.9") == [
        require("g3"), allow_skip("g4"), allow_skip("g6"), set_min_success("g3", 0.9)]
    assert parse_time("90", 0) == 90 and parse_time("1:30", 0) == 90
    for bad in ("x5 g1", "x1 g3", "x1 g3 soon", "x1 g3 10:75", "x4 g3 lots", "x2", ";"):
        with pytest.raises(ScenarioError):
            parse_command(s, bad)


def test_an_input_carries_only_its_own_value(s):
    with pytest.raises(ScenarioError, match="takes no deadline"):
        apply_input(s, HumanInput(kind="x2", goal="g1", t_max=100))
    with pytest.raises(ScenarioError, match="no input given"):
        History.start(s).add([])


def test_goto_is_a_new_revision_with_the_constraints_of_that_one(s):
    h = History.start(s)
    r1 = h.add([require("g1")])
    r2 = h.add([allow_skip("g6")])
    g = h.goto(1)
    assert (g.number, g.parent, g.goto_of, g.undo_of) == (3, 2, 1, None)
    assert g.scenario == r1.scenario and g.scenario != r2.scenario
    assert g.describe() == "revision 3: back to revision 1"
    assert h.to_dict()["revisions"][3]["goto_of"] == 1
    assert h.to_dict()["revisions"][2]["goto_of"] is None
    # goto 0 is the scenario as given; nothing before was overwritten
    assert h.goto(0).scenario == s
    assert h.revisions[1] is r1 and h.revisions[2] is r2
    for bad, words in ((9, "there is no revision 9; the revisions are 0 to 4"),
                       (-1, "there is no revision -1"),
                       (4, "revision 4 is the current revision")):
        with pytest.raises(ScenarioError, match=words):
            h.goto(bad)
    assert len(h.revisions) == 5


def test_undo_after_goto_returns_to_where_the_goto_started(s):
    h = History.start(s)
    r1 = h.add([require("g1")])
    r2 = h.add([allow_skip("g6")])
    h.goto(0)  # revision 3: the scenario as given
    u = h.undo()  # undoes the goto: back to revision 2's constraints
    assert u.undo_of == 3 and u.scenario == r2.scenario
    u = h.undo()  # then further back: revision 1's
    assert u.undo_of == 2 and u.scenario == r1.scenario
    u = h.undo()
    assert u.undo_of == 1 and u.scenario == s
    assert not h.can_undo()


def test_an_input_after_goto_builds_on_that_revision(s):
    h = History.start(s)
    h.add([require("g1")])
    h.add([allow_skip("g6")])
    h.goto(1)
    r = h.add([allow_skip("g5")])
    assert r.parent == 3
    assert r.scenario.constraints.must_attempt == ("g1",)
    assert r.scenario.constraints.must_skip == ("g5",)  # g6's skip was not carried over
    assert h.undo().scenario == h.revisions[1].scenario


def test_approve_any_revision(s):
    h = History.start(s)
    h.add([require("g1")])
    assert h.approve({"cost": 1.0}, choice=2, revision=0) == {
        "revision": 0, "choice": 2, "plan": {"cost": 1.0}}
    assert h.approve({"cost": 2.0})["revision"] == 1
    with pytest.raises(ScenarioError, match="no revision 5"):
        h.approve({}, revision=5)


def test_the_latest_deadline_allowed_is_accepted_and_one_second_more_is_not(s):
    from planner.scenario import MAX_DEADLINE_S

    assert parse_command(s, f"x1 g4 {MAX_DEADLINE_S:.0f}")[0].t_max == MAX_DEADLINE_S
    with pytest.raises(ScenarioError) as e:
        parse_command(s, f"x1 g4 {MAX_DEADLINE_S + 1:.0f}")
    [p] = e.value.problems
    assert p.path == "inputs[0].t_max" and "after the latest deadline allowed" in p.message


@pytest.mark.parametrize("fields", [
    {"kind": "x1", "goal": "g1", "t_max": "1000"},  # a string is not a number
    {"kind": "x4", "goal": "g1", "min_success": True},  # nor is a bool
    {"kind": "x1", "goal": "g1", "t_max": 1e308},
    {"kind": "x1", "goal": "g1", "t_max": -1},
    {"kind": "x1", "goal": "g1", "t_max": float("inf")},
    {"kind": "x4", "goal": "g1", "min_success": 1.5},
    {"kind": "x4", "goal": "g1", "min_success": -0.1},
    {"kind": "x2", "goal": "  "},
    {"kind": "x2", "goal": " g1"},
    {"kind": "x2", "goal": ""},
    {"kind": "x2", "goal": 1},
    {"kind": "x5", "goal": "g1"},
    {"kind": "x2", "goal": "g1", "note": "?"},
])
def test_a_human_input_is_strict_like_the_scenario(fields):
    from pydantic import ValidationError

    with pytest.raises(ValidationError):
        HumanInput(**fields)
    with pytest.raises(ValidationError):
        HumanInput.model_validate_json(__import__("json").dumps(fields))


def test_a_human_input_takes_json_numbers_and_describes_every_field():
    assert HumanInput.model_validate_json('{"kind": "x1", "goal": "g4", "t_max": 1709}').t_max == 1709.0
    assert HumanInput(kind="x4", goal="g4", min_success=1).min_success == 1.0
    schema = HumanInput.model_json_schema()
    assert [k for k, v in schema["properties"].items() if not v.get("description")] == []
    t_max = schema["properties"]["t_max"]["anyOf"][0]
    assert t_max["minimum"] == 0 and t_max["maximum"] == 11_000_000


def test_parse_command_gives_validated_inputs(s):
    # -0 is a probability; validated, it becomes 0.0 (no negative zero is kept)
    [inp] = parse_command(s, "x4 g3 -0")
    assert inp.min_success == 0.0 and math.copysign(1.0, inp.min_success) == 1.0
    assert inp == HumanInput(kind="x4", goal="g3", min_success=0.0)


def test_applied_inputs_are_what_a_full_validation_gives_without_running_it(monkeypatch):
    """apply_inputs does not validate the whole scenario again (the floor's
    grid and reachability are costly on a large floor and cannot change),
    yet what it makes is exactly what a full validation accepts and gives."""
    import random

    import planner.scenario as scenario_mod
    from planner.presets import load_preset
    from planner.refine import HumanInput, apply_inputs
    from planner.scenario import ScenarioError, revalidate

    rng = random.Random(3)
    s = load_preset("case-mixed")
    made = []
    for _ in range(40):
        g = rng.choice(s.goals)
        kind = rng.choice(["x1", "x2", "x3", "x4"])
        inp = {"x1": lambda: HumanInput(kind="x1", goal=g.id, t_max=g.t_min + rng.uniform(0, 900)),
               "x4": lambda: HumanInput(kind="x4", goal=g.id, min_success=rng.random()),
               }.get(kind, lambda: HumanInput(kind=kind, goal=g.id))()
        with monkeypatch.context() as m:
            m.setattr(scenario_mod, "check", lambda *_: (_ for _ in ()).throw(AssertionError))
            try:
                s2 = apply_inputs(s, [inp])
            except ScenarioError:
                continue
        assert revalidate(s2) == s2  # a full validation accepts it and changes nothing
        made.append(s2)
        s = s2
    assert len(made) > 20
