"""planner.loop: the refinement loop as one object (used by ``fetchwise
refine`` and the web service).

Replay of stored revisions is checked against a History driven by hand; the
reuse of reviews by counting the calls of planner.review.review; the
approved document against the one ``fetchwise refine`` writes; the reuse key
against a second Python process."""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest

import planner.review
from planner import cli
from planner.loop import Refinement, scenario_key
from planner.plan import Instance
from planner.presets import load_preset
from planner.refine import History, HumanInput, allow_skip, parse_command, relax_deadline, require
from planner.scenario import ScenarioError, parse_scenario
from planner.search import Cancelled, Status

PRESET = "case-mixed"
SAMPLES = 200
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def inst0():
    return Instance.build(cli.load(PRESET, samples=SAMPLES))



def recorded(scenario):
    """A session driven on a bare History: inputs, undo, goto, undo after
    goto, and undo walking further back; with what the service stores."""
    h = History.start(scenario)
    t = scenario.goal("g4").t_max + 120
    h.add([require("g1")])                        # 1
    h.add([allow_skip("g6"), relax_deadline("g4", t)])  # 2
    h.goto(1)                                     # 3 = 1
    h.undo()                                      # 4 = 2 (undo of the goto)
    h.undo()                                      # 5 = 1 (undo of revision 2)
    h.add([require("g3")])                        # 6
    h.goto(0)                                     # 7 = 0
    h.undo()                                      # 8 = 6
    # the service stores them as JSON
    return h, json.loads(json.dumps([r.to_dict() for r in h.revisions]))


def test_replay_of_stored_revisions_gives_the_live_history(inst0):
    live, records = recorded(inst0.scenario)
    loop = Refinement.replay(inst0, records)
    assert loop.current.number == live.current.number == 8
    for mine, theirs in zip(loop.history.revisions, live.revisions, strict=True):
        a, b = mine.to_dict(), theirs.to_dict()
        for k in ("number", "parent", "undo_of", "goto_of", "inputs", "constraints", "goals",
                  "description"):
            assert a[k] == b[k], (mine.number, k)
    # by hand: what each undo and goto went back to
    revs = loop.history.revisions
    assert (revs[3].goto_of, revs[4].undo_of, revs[5].undo_of, revs[8].undo_of) == (1, 3, 2, 7)
    assert revs[4].scenario == revs[2].scenario and revs[5].scenario == revs[1].scenario
    assert revs[8].scenario == revs[6].scenario
    # the undo stack is the live one too: the next undos go back the same way
    for _ in range(2):
        mine, theirs = loop.change(undo=True), live.undo()
        assert (mine.scenario, mine.undo_of) == (theirs.scenario, theirs.undo_of)
    assert loop.current.scenario == inst0.scenario and loop.current.undo_of == 1
    with pytest.raises(ScenarioError):
        live.undo()
    with pytest.raises(ScenarioError, match="nothing to undo"):
        loop.change(undo=True)


def test_replay_without_the_record_of_revision_0_is_the_same(inst0):
    live, records = recorded(inst0.scenario)
    loop = Refinement.replay(inst0, records[1:])
    assert [r.to_dict() for r in loop.history.revisions] == [r.to_dict() for r in live.revisions]


def test_replay_refuses_records_that_are_not_a_history(inst0):
    _, records = recorded(inst0.scenario)
    with pytest.raises(ValueError, match="expected revision 2"):
        Refinement.replay(inst0, records[:2] + records[3:])
    bad = [dict(r) for r in records]
    bad[4]["undo_of"] = 1  # revision 4 undid revision 3 (the goto)
    with pytest.raises(ValueError, match="undoes revision 3"):
        Refinement.replay(inst0, bad)
    keyed = [dict(r, scenario_hash=scenario_key(rev.scenario))
             for r, rev in zip(records, recorded(inst0.scenario)[0].revisions)]
    Refinement.replay(inst0, keyed)  # the right keys pass
    keyed[2]["scenario_hash"] = keyed[1]["scenario_hash"]
    with pytest.raises(ValueError, match="revision 2's scenario differs"):
        Refinement.replay(inst0, keyed)


def test_a_refused_change_changes_nothing(inst0):
    loop = Refinement(inst0)
    loop.change(inputs=[require("g1")])
    before = [r.to_dict() for r in loop.history.revisions]
    opens = inst0.scenario.goal("g4").t_min
    cases = [
        (dict(inputs=[{"kind": "x1", "goal": "g4", "t_max": 60}]), "inputs[0].t_max",
         "x1 g4 1:00: 1:00 is before the window opens at " + cli.fmt_mmss(opens)),
        # past the latest deadline: HumanInput refuses it, the table's terms say why
        (dict(inputs=[{"kind": "x1", "goal": "g4", "t_max": 1e9}]), "inputs[0].t_max",
         "is after the latest deadline allowed"),
        (dict(inputs=[{"kind": "x4", "goal": "g3", "min_success": 1.5}]), "inputs[0].min_success",
         "x4 g3 1.5: 1.5 is not a probability (0 to 1)"),
        (dict(inputs=[{"kind": "x2", "goal": "g9"}]), "inputs[0].goal", "unknown goal 'g9'"),
        (dict(inputs=[{"kind": "x5", "goal": "g1"}]), "inputs[0].kind", "x1"),
        (dict(inputs=[{"kind": "x2", "goal": "g1", "colour": "red"}]), "inputs[0].colour", ""),
        (dict(inputs=[require("g2"), allow_skip("g2")]), "inputs", "forced both ways"),
        (dict(inputs=[]), "inputs", "no input given"),
        (dict(goto=1), "goto", "revision 1 is the current revision"),
        (dict(goto=7), "goto", "there is no revision 7"),
        (dict(undo=True, goto=0), "change", "one of"),
        (dict(), "change", "one of"),
    ]
    for kw, path, text in cases:
        with pytest.raises(ScenarioError) as e:
            loop.change(**kw)
        assert any(p.path == path and text in p.message for p in e.value.problems), \
            (kw, [str(p) for p in e.value.problems])
        assert [r.to_dict() for r in loop.history.revisions] == before
    # a JSON object that is right is taken like the HumanInput
    rev = loop.change(inputs=[{"kind": "x4", "goal": "g3", "min_success": 0.9}])
    assert rev.inputs == (HumanInput(kind="x4", goal="g3", min_success=0.9),)
    assert rev.scenario.goal("g3").min_success == 0.9


def test_each_distinct_scenario_is_planned_once(inst0, counted):
    loop = Refinement(inst0)
    rv0 = loop.review(0, workers=1)
    loop.change(inputs=[require("g1")])
    rv1 = loop.review(1, workers=1)
    loop.change(goto=0)
    loop.change(undo=True)
    loop.change(inputs=parse_command(loop.current.scenario, "x2 g1"))  # the same constraints
    assert loop.planned(4) is rv1  # known before it is asked for
    reviews = [loop.review(n, workers=1) for n in range(5)]
    assert [r is rv0 for r in reviews] == [True, False, True, False, False]
    assert all(r is rv1 for r in reviews[1::2] + reviews[4:])
    assert len(counted) == 2 and counted[0] == inst0.scenario
    assert counted[1] == loop.history.revisions[1].scenario
    # every revision on revision 0's samples
    assert all(loop.instance(n).world is inst0.world for n in range(5))
    # a review planned anew on those samples is the kept one
    again = planner.review.review(Instance.build(loop.history.revisions[4].scenario,
                                                 inst0.world), workers=1)
    assert [p.to_dict() for p in again.diverse] == [p.to_dict() for p in rv1.diverse]


def test_a_cancelled_review_is_not_kept(inst0, counted):
    loop = Refinement(inst0)
    rv = loop.review(0, workers=1, stop=Cancelled(lambda: True))
    assert rv.result.status is Status.CANCELLED
    assert loop.planned(0) is None
    assert loop.review(0, workers=1).result.status is Status.OPTIMAL
    assert len(counted) == 2


def test_approved_is_the_document_refine_writes(inst0, capsys, monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.StringIO("x2 g1\nx3 g2\napprove 1 2\n"))
    rc = cli.main(["refine", PRESET, "--samples", str(SAMPLES), "--workers", "1"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    loop = Refinement(inst0)
    loop.change(inputs=[require("g1")])
    with pytest.raises(ScenarioError, match="revision 1 was not planned"):
        loop.approved(1, 2, created_at="now", version="v")
    loop.review(1, workers=1)
    mine = loop.approved(1, 2, created_at="2030-01-01T00:00:00Z", version=cli.tool_version())
    theirs = doc["approved"]
    assert theirs["dispatch"]["source"].pop("created_at")
    assert mine["dispatch"]["source"].pop("created_at") == "2030-01-01T00:00:00Z"
    assert json.loads(json.dumps(mine)) == theirs
    assert list(mine) == list(theirs)
    # the refusals name what is missing, the approve command's words
    for n, k, text in [(2, 1, "there is no revision 2"), (1, 9, "there is no Plan 9")]:
        with pytest.raises(ScenarioError, match=text):
            loop.approved(n, k, created_at="now", version="v")


def test_approved_refuses_an_infeasible_revision(inst0):
    loop = Refinement(inst0)
    g = inst0.scenario.goal("g1")
    # every goal forced on the robot with the earliest possible deadline
    loop.change(inputs=[relax_deadline("g1", g.t_min)] + [require(x.id) for x in
                                                           inst0.scenario.goals])
    assert loop.review(1, workers=1).best is None
    with pytest.raises(ScenarioError, match="revision 1 has no feasible plan"):
        loop.approved(1, 1, created_at="now", version="v")


def test_scenario_key_is_the_canonical_json_in_any_process(inst0):
    s = inst0.scenario
    code = ("import sys; from planner import cli; from planner.loop import scenario_key; "
            f"print(scenario_key(cli.load({PRESET!r}, samples={SAMPLES})))")
    other = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                           text=True, check=True, env={"PYTHONHASHSEED": "123", "PATH": ""})
    assert other.stdout.strip() == scenario_key(s)
    canonical = json.dumps(s.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    assert scenario_key(s) == hashlib.sha256(canonical.encode()).hexdigest()
    # the scenario stored as JSON and read back has the same key
    assert scenario_key(parse_scenario(json.loads(s.model_dump_json()))) == scenario_key(s)


def test_scenario_key_differs_when_a_constraint_differs(inst0):
    loop = Refinement(inst0)
    k0 = loop.key(0)
    keys = {k0}
    for line in ["x2 g1", "x3 g6", "x4 g3 0.9", "x1 g4 +1"]:
        loop.change(goto=0) if loop.current.number else None
        rev = loop.change(inputs=parse_command(loop.current.scenario, line))
        keys.add(scenario_key(rev.scenario))
    assert len(keys) == 5
    assert scenario_key(load_preset(PRESET)) != k0  # the samples differ
    assert loop.key(loop.change(goto=0).number) == k0
