"""The refinement loop's commands: goto N, approve N K, the inputs' help and
error messages, line editing on a terminal (readline), and what the review
of a revision reuses.

In-process through ``main`` (sys.stdin replaced by a StringIO) and one run on
a pseudo-terminal."""

from __future__ import annotations

import io
import json
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

from planner import cli
from planner.cli import main
from planner.plan import Instance, evaluate
from planner.presets import preset_document
from planner.scenario import parse_scenario

PRESET = "case-mixed"
FAST = ["--samples", "200", "--workers", "1"]
ROOT = Path(__file__).resolve().parents[2]


def refine(capsys, monkeypatch, *lines: str, out_path: Path | None = None):
    monkeypatch.setattr(sys, "stdin", io.StringIO("".join(line + "\n" for line in lines)))
    argv = ["refine", PRESET, *FAST] + (["--out", str(out_path)] if out_path else [])
    rc = main(argv)
    cap = capsys.readouterr()
    text = cap.out if out_path else cap.err
    doc = json.loads(out_path.read_text() if out_path else cap.out)
    return rc, text, doc


def revision_instance(revision: dict) -> Instance:
    doc = preset_document(PRESET)
    doc["simulation"] = {"samples": 200}
    doc.update(goals=revision["goals"], constraints=revision["constraints"])
    return Instance.build(parse_scenario(doc))


def test_goto_makes_a_revision_with_that_ones_constraints_and_undo_returns(capsys, monkeypatch):
    rc, text, doc = refine(capsys, monkeypatch, "x2 g1", "x3 g6", "goto 1", "undo", "quit")
    assert rc == 0
    assert "revision 3: back to revision 1" in text
    assert "revision 4: undo revision 3" in text
    revs = doc["revisions"]
    assert [(r["number"], r["parent"], r["goto_of"], r["undo_of"]) for r in revs] == [
        (0, None, None, None), (1, 0, None, None), (2, 1, None, None),
        (3, 2, 1, None), (4, 3, None, 3)]
    assert revs[3]["constraints"] == revs[1]["constraints"] != revs[2]["constraints"]
    # undoing the goto returns to where it started (revision 2's constraints)
    assert revs[4]["constraints"] == revs[2]["constraints"]
    assert revs[4]["goals"] == revs[2]["goals"]
    assert revs[3]["description"] == "revision 3: back to revision 1"


@pytest.mark.parametrize("line, message", [
    ("goto", "goto takes one revision number, 0 to 1"),
    ("goto x", "goto takes one revision number"),
    ("goto 1 2", "goto takes one revision number"),
    ("goto 7", "goto 7: there is no revision 7; the revisions are 0 to 1"),
    ("goto 1", "goto 1: revision 1 is the current revision"),
    ("approve 7 1", "there is no revision 7: the revisions are 0 to 1"),
    ("approve 0 9", "there is no Plan 9: revision 0 shows Plan 1 to"),
    ("approve 1 2 3", "approve takes one plan number (approve K), or a revision and a plan "
                      "number (approve N K)"),
    ("approve -1", "approve takes one plan number"),
])
def test_goto_and_approve_refuse_what_does_not_exist(capsys, monkeypatch, line, message):
    rc, text, doc = refine(capsys, monkeypatch, "x2 g1", line, "quit")
    assert rc == 0
    assert message in text, text[-2000:]
    assert doc["approved"] is None
    assert len(doc["revisions"]) == 2  # nothing was added


def test_approve_a_plan_of_an_earlier_revision(tmp_path, capsys, monkeypatch):
    out_path = tmp_path / "approved.json"
    rc, text, doc = refine(capsys, monkeypatch, "x2 g1", "x3 g2", "approve 1 2",
                           out_path=out_path)
    assert rc == 0
    approved = doc["approved"]
    assert approved["revision"] == 1 and approved["choice"] == 2
    assert "approved Plan 2 of revision 1" in text
    rev1 = doc["revisions"][1]
    plan = approved["plan"]
    # evaluated on revision 1's constraints (g1 must be attempted there), not
    # on the current revision's (where g2 is the person's)
    assert "g1" in plan["attempted"]
    ev = evaluate(revision_instance(rev1), [tuple(a) for a in plan["actions"]])
    assert ev.feasible
    assert ev.cost == pytest.approx(plan["cost"], rel=1e-12)
    # Plan 2 of revision 1 is not its Plan 1: the review's second plan costs more
    rc1, _, doc1 = refine(capsys, monkeypatch, "x2 g1", "approve")
    assert doc1["approved"]["plan"]["cost"] <= plan["cost"]
    assert doc1["approved"]["plan"]["actions"] != plan["actions"]


def test_approve_k_is_the_current_revision(capsys, monkeypatch):
    _, _, doc = refine(capsys, monkeypatch, "x2 g1", "approve 2")
    assert doc["approved"]["revision"] == 1 and doc["approved"]["choice"] == 2


def test_a_revision_with_known_constraints_reuses_their_review(capsys, monkeypatch, counted):
    calls = counted
    rc, text, doc = refine(capsys, monkeypatch, "x2 g1", "goto 0", "undo", "x2 g1; x2 g1",
                           "history", "quit")
    assert rc == 0
    assert len(doc["revisions"]) == 5
    # revisions 2 (= 0), 3 (= 1) and 4 (= 1 again) were planned already
    assert len(calls) == 2
    assert calls[0] != calls[1]


def test_input_errors_read_as_typed_without_the_field_path(capsys, monkeypatch):
    _, text, _ = refine(capsys, monkeypatch, "x1 g4 1:00", "x4 g3 1.5", "x2 g9", "quit")
    # g4's window opens at 10:50 in the preset
    assert "  error: x1 g4 1:00: 1:00 is before the window opens at 10:50\n" in text
    assert "  error: x4 g3 1.5: 1.5 is not a probability (0 to 1)\n" in text
    assert "  error: x2 g9: unknown goal 'g9'; the goals are g1, g2, g3, g4, g5, g6\n" in text
    assert "inputs[0]" not in text


def test_help_says_what_each_input_and_command_does(capsys, monkeypatch):
    _, text, _ = refine(capsys, monkeypatch, "help", "quit")
    assert "x3 GOAL...     the robot skips the goal(s): the person takes them over" in text
    assert "minimum probability of success when the robot attempts the goal" in text
    assert "(add x2 GOAL to make it attempt it)" in text
    assert "goto N" in text and "approve N K" in text


# ---------------------------------------------------------------------------
# a terminal: line editing and history through readline


def _read_until(fd: int, marker: bytes, seen: bytearray, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while marker not in seen:
        left = end - time.monotonic()
        assert left > 0, f"timed out waiting for {marker!r}; got {bytes(seen[-500:])!r}"
        ready, _, _ = select.select([fd], [], [], left)
        if ready:
            try:
                chunk = os.read(fd, 4096)
            except OSError:  # the terminal closed
                chunk = b""
            assert chunk, f"terminal closed before {marker!r}; got {bytes(seen[-500:])!r}"
            seen += chunk


def _drain(fd: int, seen: bytearray, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([fd], [], [], 1.0)
        if ready:
            try:
                chunk = os.read(fd, 4096)
            except OSError:
                return
            if not chunk:
                return
            seen += chunk


@pytest.mark.skipif(sys.platform == "win32", reason="needs a pseudo-terminal")
def test_on_a_terminal_the_up_arrow_recalls_the_last_line(tmp_path):
    pytest.importorskip("readline")
    out_path = tmp_path / "approved.json"
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "planner.cli", "refine", PRESET, *FAST,
                             "--out", str(out_path)],
                            stdin=slave, stdout=slave, stderr=subprocess.PIPE, cwd=ROOT,
                            env={**os.environ, "TERM": "xterm"})
    os.close(slave)
    seen = bytearray()
    try:
        _read_until(master, cli.PROMPT.encode(), seen)
        os.write(master, b"x2 g1\r")
        _read_until(master, b"revision 1: x2(g1)", seen)
        del seen[:]
        _read_until(master, cli.PROMPT.encode(), seen)
        # the up arrow brings back "x2 g1"; ctrl-a goes to the start of the
        # line, where "x3 g6; " is typed: the line is edited, not retyped
        os.write(master, b"\x1b[A\x01x3 g6; \r")
        _read_until(master, b"revision 2: ", seen)
        _read_until(master, cli.PROMPT.encode(), seen)
        os.write(master, b"approve\r")
        _drain(master, seen)  # until the program ends and closes the terminal
        err = proc.stderr.read()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    assert proc.returncode == 0, err
    doc = json.loads(out_path.read_text())
    assert doc["revisions"][2]["inputs"] == [{"kind": "x3", "goal": "g6"},
                                             {"kind": "x2", "goal": "g1"}]
    assert doc["approved"]["revision"] == 2
    assert b"Traceback" not in err
