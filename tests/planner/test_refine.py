"""The four human inputs (Table I), their validation, undo and the history."""

from __future__ import annotations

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
    ([require("g9")], "inputs[0].goal", "unknown goal 'g9'"),
    ([relax_deadline("g3", 10)], "inputs[0].t_max", "10 is before t_min"),
    ([set_min_success("g3", 1.5)], "inputs[0].min_success", "1.5 is outside 0 to 1"),
    ([set_min_success("g3", -0.1)], "inputs[0].min_success", "outside 0 to 1"),
    ([require("g3"), allow_skip("g3")], "inputs", "forced both ways"),
])
def test_bad_inputs_are_rejected_with_the_field_and_value(s, inputs, path, words):
    with pytest.raises(ScenarioError) as e:
        apply_inputs(s, inputs)
    assert any(p.path == path and words in p.message for p in e.value.problems), e.value.problems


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
