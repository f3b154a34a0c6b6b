"""The dispatch document of an approved plan (refine's JSON "approved" and its
text), and the task plans of ``review --json``."""

from __future__ import annotations

import contextlib
import importlib.metadata
import io
import json
import sys
import time
from datetime import datetime

import pytest

from planner.cli import main
from planner.presets import preset_document

PRESET = "case-mixed"
FAST = ["--samples", "200", "--workers", "1"]


def mmss(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 60}:{s % 60:02d}"


@pytest.fixture(scope="module")
def approved_session(tmp_path_factory):
    """x3 g1 (the person takes g1), then approve Plan 2 of revision 1."""
    out_path = tmp_path_factory.mktemp("dispatch") / "approved.json"
    mp = pytest.MonkeyPatch()
    mp.setattr(sys, "stdin", io.StringIO("x3 g1\nx2 g1\napprove 1 2\n"))
    before = time.time()
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        rc = main(["refine", PRESET, *FAST, "--out", str(out_path)])
    after = time.time()
    mp.undo()
    assert rc == 0
    return json.loads(out_path.read_text()), text.getvalue(), before, after


def test_the_approval_carries_one_dispatch_document(approved_session):
    doc, _, before, after = approved_session
    approved = doc["approved"]
    assert {"revision", "choice", "plan", "task_plan", "dispatch"} <= set(approved)
    d = approved["dispatch"]
    assert d["kind"] == "fetchwise.dispatch"
    src = d["source"]
    assert src["scenario"] == preset_document(PRESET)["name"]
    assert (src["samples"], src["seed"], src["revision"], src["choice"]) == (200, 0, 1, 2)
    assert src["version"] == importlib.metadata.version("fetchwise")
    stamp = datetime.fromisoformat(src["created_at"])
    assert stamp.tzinfo is not None and stamp.utcoffset().total_seconds() == 0
    assert int(before) <= stamp.timestamp() <= after + 1
    assert d["plan"] == approved["plan"]
    assert d["robot"]["steps"] == approved["task_plan"]


def test_the_person_gets_the_goals_the_robot_skips_with_their_windows(approved_session):
    doc, _, _, _ = approved_session
    d = doc["approved"]["dispatch"]
    rev = doc["revisions"][1]  # x3 g1: g1 is the person's there
    goals = {g["id"]: g for g in rev["goals"]}
    preset = preset_document(PRESET)
    items = {i["id"]: i for i in preset["items"]}
    names = {loc["id"]: loc["name"] for loc in preset["locations"]}
    person = d["person"]["goals"]
    assert [g["goal"] for g in person] == doc["approved"]["plan"]["skipped"]
    assert "g1" in [g["goal"] for g in person]
    for g in person:
        goal = goals[g["goal"]]
        assert (g["t_min"], g["t_max"]) == (goal["t_min"], goal["t_max"])
        assert g["item"] == goal["item"] and g["item_name"] == items[goal["item"]]["name"]
        assert g["from"] == items[goal["item"]]["location"] and g["to"] == goal["destination"]
        assert g["from_name"] == names[g["from"]] and g["to_name"] == names[g["to"]]
    robot = [g["goal"] for g in d["robot"]["goals"]]
    assert robot == doc["approved"]["plan"]["attempted"]
    assert not set(robot) & {g["goal"] for g in person}


def test_each_step_starts_when_the_one_before_ends(approved_session):
    doc, _, _, _ = approved_session
    steps = doc["approved"]["dispatch"]["robot"]["steps"]
    start = doc["approved"]["dispatch"]["robot"]["start_time"]
    assert (steps[0]["s_p10"], steps[0]["s_p50"], steps[0]["s_p90"]) == (start,) * 3
    for a, b in zip(steps, steps[1:]):
        for q in (10, 50, 90):
            assert b[f"s_p{q}"] == pytest.approx(a[f"t_p{q}"], abs=1e-9)
            assert b[f"t_p{q}"] >= b[f"s_p{q}"] - 1e-9


def test_the_dispatch_text_has_the_times_the_person_and_the_source(approved_session):
    doc, text, _, _ = approved_session
    d = doc["approved"]["dispatch"]
    lines = text.splitlines()
    at = lines.index(next(line for line in lines if line.startswith("For the robot:")))
    for k, st in enumerate(d["robot"]["steps"], 1):
        row = next(line for line in lines[at:] if line.split()[:2] == [str(k), st["kind"]])
        starts = " ".join(mmss(st[f"s_p{q}"]) for q in (10, 50, 90))
        ends = " ".join(mmss(st[f"t_p{q}"]) for q in (10, 50, 90))
        assert f"  {starts}  " in row and f"  {ends}  " in row + "  ", row
        assert f"{st['item']} {st['item_name']}" in row
        assert st["location_name"] in row
    person = lines.index(next(line for line in lines if line.startswith("For the person:")))
    n = len(d["person"]["goals"])
    assert lines[person] == f"For the person: {n} goal{'' if n == 1 else 's'} the robot skips"
    for g in d["person"]["goals"]:
        row = next(line for line in lines[person:] if line.split()[:1] == [g["goal"]])
        assert f"{mmss(g['t_min'])}-{mmss(g['t_max'])}" in row
        assert f"{g['from']} {g['from_name']}" in row and f"{g['to']} {g['to_name']}" in row
    src = d["source"]
    assert (f"From: scenario {src['scenario']!r}, 200 samples, seed 0, revision 1, Plan 2, "
            f"fetchwise {src['version']}, {src['created_at']}") in lines


def test_review_json_has_the_task_plan_of_each_diverse_plan(capsys):
    rc = main(["review", PRESET, "--json", *FAST])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert len(doc["task_plans"]) == len(doc["diverse"]) > 1
    for plan, steps in zip(doc["diverse"], doc["task_plans"]):
        acts = [[s["kind"], s["goal"]] for s in steps if s["kind"] in ("pick", "place")]
        assert acts == plan["actions"]
        places = [s for s in steps if s["kind"] == "place"]
        for s in places:
            assert s["success"] == pytest.approx(plan["success"][s["goal"]], abs=1e-12)
