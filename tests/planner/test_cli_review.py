"""The review commands: ``fetchwise review``, ``fetchwise sensitivity`` and the
refinement loop ``fetchwise refine`` (paper Fig. 4) driven through standard
input, plus the diverse plans of ``fetchwise solve``.

In-process through ``main`` (capsys, sys.stdin replaced by a StringIO) and
one subprocess run without a terminal."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from planner import cli
from planner.cli import fmt_mmss, fmt_num, main
from planner.plan import Instance, evaluate
from planner.presets import load_preset, preset_document
from planner.samples import build_world
from planner.scenario import parse_scenario

from .enumerator import enumerate_plans, run_plan

PRESET = "case-mixed"
FAST = ["--samples", "200", "--workers", "1"]
REVIEW_KEYS = {"status", "best", "diverse", "diversity", "diffs", "band_size", "stats",
               "infeasibility", "sensitivity", "skipped", "elapsed_s"}
ROW_KEYS = {"goal", "relaxed_t_max", "cost", "reduction_pct", "plan_changed", "status"}
# must_attempt g1 and g3, both with success 1: no plan can do that
INFEASIBLE = "x2 g1 g3; x4 g1 1; x4 g3 1"


def run(capsys, *argv: str, stdin: str | None = None, monkeypatch=None) -> tuple[int, str, str]:
    if stdin is not None:
        monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def doc_with(**parts) -> dict:
    doc = preset_document(PRESET)
    doc["simulation"] = {"samples": 200}
    doc.update(parts)
    return doc


def write_doc(tmp_path: Path, doc: dict) -> Path:
    p = tmp_path / "scenario.json"
    p.write_text(json.dumps(doc))
    return p


def revision_instance(revision: dict) -> Instance:
    """The scenario of one revision of a refine document (its goals and
    constraints on the preset), on the same 200 world samples."""
    doc = doc_with(goals=revision["goals"], constraints=revision["constraints"])
    return Instance.build(parse_scenario(doc))


# ---------------------------------------------------------------------------
# solve: the diverse plans for real


def test_solve_json_reports_the_diverse_plans_of_the_band(capsys):
    rc, out, _ = run(capsys, "solve", PRESET, "--json", "--samples", "200")
    assert rc == 0
    doc = json.loads(out)
    best, diverse = doc["best"], doc["diverse"]
    div = load_preset(PRESET).diversity
    assert diverse[0] == best  # the best first, even when two plans tie at the optimum
    assert 1 < len(diverse) <= min(div.count, doc["band_size"])
    keys = {(tuple(p["attempted"]), tuple(sorted(p["skipped"]))) for p in diverse}
    assert len(keys) == len(diverse)  # distinct plans
    assert all(p["cost"] <= (1 + div.band) * best["cost"] + 1e-9 for p in diverse)
    d = doc["diversity"]
    assert len(d) == len(diverse) and all(len(row) == len(diverse) for row in d)
    assert all(d[i][i] == 0 for i in range(len(d)))
    assert all(d[i][j] == d[j][i] for i in range(len(d)) for j in range(len(d)))
    assert all(d[0][j] >= div.min_diversity for j in range(1, len(d)))


def test_solve_text_lists_the_diverse_plans(capsys):
    rc, out, _ = run(capsys, "solve", PRESET, "--samples", "200")
    assert rc == 0
    assert "Diverse plans" in out and "within 25% of the optimum" in out


# ---------------------------------------------------------------------------
# review


def test_review_json_has_the_review_keys(capsys):
    """The review document against the test simulator and the exhaustive
    enumerator (tests/planner/enumerator.py) on a bank built from the preset
    document: the optimum costs the enumerated optimum; every diverse plan,
    run by the simulator, is feasible with the cost and success printed; each
    diff is recomputed from the two plans (cost changes, who takes which goal,
    1-based order moves); the sensitivity rows relax each goal of the preset
    file by 300 s; the skipped goals are those the enumerated optimum skips,
    and each one's plan, run with that goal required, is feasible, does it and
    costs the enumerated optimum so constrained."""
    rc, out, err = run(capsys, "review", PRESET, "--json", *FAST)
    assert rc == 0, err
    assert err == ""
    doc = json.loads(out)
    assert REVIEW_KEYS <= doc.keys()
    assert doc["status"] == "optimal"
    source = doc_with()
    s = parse_scenario(source)
    world = build_world(s)
    ref = enumerate_plans(s, world)
    assert doc["best"]["cost"] == pytest.approx(ref.cost, rel=1e-9)
    assert doc["diverse"][0] == doc["best"]
    runs = [run_plan(s, world, [tuple(a) for a in p["actions"]]) for p in doc["diverse"]]
    for p, r in zip(doc["diverse"], runs):
        assert r.feasible and p["attempted"] == r.attempted and p["success"] == r.success
        assert p["cost"] == pytest.approx(r.cost, rel=1e-12)
    assert len(doc["diffs"]) == len(doc["diverse"]) > 1
    a = runs[0]
    for d, b in zip(doc["diffs"], runs):
        assert d["cost_change"] == pytest.approx(b.cost - a.cost, abs=1e-9)
        assert d["robot_cost_change"] == pytest.approx(b.robot_cost - a.robot_cost, abs=1e-9)
        assert d["robot_takes"] == [g for g in b.attempted if g not in a.attempted]
        assert d["person_takes"] == [g for g in a.attempted if g not in b.attempted]
        assert d["order_moves"] == [
            {"goal": g, "from": a.attempted.index(g) + 1, "to": b.attempted.index(g) + 1}
            for g in a.attempted if g in b.attempted and a.attempted.index(g) != b.attempted.index(g)]
    assert doc["diffs"][0]["same"] is True
    assert len(doc["diversity"]) == len(doc["diverse"])
    sens = doc["sensitivity"]
    assert sens["base_cost"] == pytest.approx(ref.cost, rel=1e-9)
    assert [(r["goal"], r["relaxed_t_max"]) for r in sens["rows"]] == [
        (g["id"], g["t_max"] + 300) for g in source["goals"]]
    assert all(r["cost"] <= sens["base_cost"] * (1 + 1e-9) for r in sens["rows"])
    skipped = run_plan(s, world, ref.actions).skipped
    assert [c["goal"] for c in doc["skipped"]] == skipped and skipped  # g1 on this preset
    for c in doc["skipped"]:
        forced = parse_scenario(doc_with(constraints={"must_attempt": [c["goal"]]}))
        r = run_plan(forced, world, [tuple(x) for x in c["plan"]["actions"]])
        assert r.feasible and c["goal"] in r.attempted
        assert c["cost"] == pytest.approx(r.cost, rel=1e-12)
        assert c["cost"] == pytest.approx(enumerate_plans(forced, world).cost, rel=1e-9)
        assert c["cost_change"] == pytest.approx(r.cost - ref.cost, abs=1e-9)
        assert c["reason"].startswith(f"doing {c['goal']} ")


def test_review_text_shows_plans_side_by_side_and_the_reports(capsys):
    rc, out, _ = run(capsys, "review", PRESET, *FAST)
    assert rc == 0
    header = next(line for line in out.splitlines() if "Plan 1" in line and "window" in line)
    assert "Plan 2" in header
    s = load_preset(PRESET)
    for g in s.goals:
        line = next(l for l in out.splitlines() if l.split()[:1] == [g.id])
        assert f"{fmt_mmss(g.t_min)}-{fmt_mmss(g.t_max)}" in line
        assert re.search(r"\d\. [01]\.\d\d|skip", line)
    for row in ("cost", "human part", "robot part"):
        assert any(l.strip().startswith(row) for l in out.splitlines())
    for heading in ("Diversity D", "Plan 2 against Plan 1", "Deadline sensitivity",
                    "a later deadline saves most for", "Why Plan 1 skips goals"):
        assert heading in out
    assert "g1: doing g1" in out  # the skipped goal's counterfactual


def test_review_of_an_infeasible_scenario_explains_it(tmp_path, capsys):
    doc = doc_with(constraints={"must_attempt": ["g1", "g3"]})
    for g in doc["goals"]:
        if g["id"] in ("g1", "g3"):
            g["min_success"] = 1.0
    path = write_doc(tmp_path, doc)
    rc, out, _ = run(capsys, "review", str(path), "--json", "--workers", "1")
    assert rc == 0
    res = json.loads(out)
    assert res["status"] == "infeasible"
    assert res["diverse"] == [] and res["best"] is None and res["sensitivity"] is None
    assert res["infeasibility"]["constraints"]
    json.dumps(res, allow_nan=False)
    rc, out, _ = run(capsys, "review", str(path), "--workers", "1")
    assert rc == 0 and "Why no plan exists" in out and "must_attempt g1" in out


# ---------------------------------------------------------------------------
# sensitivity


def test_sensitivity_json_rows_per_goal_not_in_must_skip(tmp_path, capsys):
    path = write_doc(tmp_path, doc_with(constraints={"must_skip": ["g4"]}))
    rc, out, err = run(capsys, "sensitivity", str(path), "--json", "--workers", "2")
    assert rc == 0, err
    doc = json.loads(out)
    assert {"base_cost", "rows", "status", "relax_s"} <= doc.keys()
    s = parse_scenario(doc_with(constraints={"must_skip": ["g4"]}))
    assert [r["goal"] for r in doc["rows"]] == [g.id for g in s.goals if g.id != "g4"]
    for r in doc["rows"]:
        assert ROW_KEYS <= r.keys()
        assert r["relaxed_t_max"] == s.goal(r["goal"]).t_max + s.sensitivity.relax_s
        assert r["reduction_pct"] >= 0.0  # common random numbers: never negative
        assert r["cost"] <= doc["base_cost"] + 1e-9
        assert isinstance(r["plan_changed"], bool)
    assert doc["base_cost"] == pytest.approx(doc["best"]["cost"])


def test_sensitivity_text_is_table_two(capsys):
    rc, out, _ = run(capsys, "sensitivity", PRESET, *FAST)
    assert rc == 0
    s = load_preset(PRESET)
    assert "each deadline 5:00 later" in out
    for g in s.goals:
        assert f"{fmt_mmss(g.t_max)} -> {fmt_mmss(g.t_max + 300)}" in out
    assert "a later deadline saves most for: " in out
    assert re.search(r"\d+\.\d%", out)


def test_sensitivity_and_review_agree(capsys):
    _, out, _ = run(capsys, "sensitivity", PRESET, "--json", *FAST)
    alone = json.loads(out)
    _, out, _ = run(capsys, "review", PRESET, "--json", *FAST)
    within = json.loads(out)["sensitivity"]
    assert [r["cost"] for r in alone["rows"]] == [r["cost"] for r in within["rows"]]
    assert alone["base_cost"] == within["base_cost"]


# ---------------------------------------------------------------------------
# refine: the loop driven through standard input


def test_refine_input_invalid_undo_approve(tmp_path, capsys, monkeypatch):
    out_path = tmp_path / "approved.json"
    lines = ["x1 g2 +5:00",  # revision 1
             "x1 g9 10:00",  # invalid: unknown goal, nothing changes
             "x3 g1",  # revision 2
             "undo",  # revision 3: undo of 2, the constraints of revision 1
             "approve 2"]
    rc, out, err = run(capsys, "refine", PRESET, "--out", str(out_path), *FAST,
                       stdin="\n".join(lines) + "\n", monkeypatch=monkeypatch)
    assert rc == 0, err
    assert err == ""  # with --out the conversation is on stdout
    assert out.count(cli.PROMPT) == len(lines)
    assert "unknown goal 'g9'" in out
    assert "revision 1: x1(g2, t_max 24:25)" in out
    assert "revision 3: undo revision 2" in out
    assert "Best plan, revision 0 -> revision 1" in out

    doc = json.loads(out_path.read_text())
    revs = doc["revisions"]
    assert [r["number"] for r in revs] == [0, 1, 2, 3]
    assert revs[3]["undo_of"] == 2 and revs[3]["parent"] == 2
    assert revs[3]["goals"] == revs[1]["goals"]
    assert revs[3]["constraints"] == revs[1]["constraints"]
    assert revs[2]["constraints"]["must_skip"] == ["g1"]
    assert revs[1]["goals"][1]["t_max"] == load_preset(PRESET).goal("g2").t_max + 300

    approved = doc["approved"]
    assert approved["revision"] == 3 and approved["choice"] == 2
    plan = approved["plan"]
    ev = evaluate(revision_instance(revs[3]), [tuple(a) for a in plan["actions"]])
    assert ev.feasible
    assert ev.cost == pytest.approx(plan["cost"], rel=1e-12)
    assert f"approved Plan 2 of revision 3: cost {fmt_num(ev.cost)}" in out
    steps = approved["task_plan"]
    assert [(s["kind"], s["goal"]) for s in steps if s["kind"] in ("pick", "place")] \
        == [tuple(a) for a in plan["actions"]]
    assert f"wrote {out_path}" in out


def test_refine_without_out_prints_json_on_stdout(capsys, monkeypatch):
    rc, out, err = run(capsys, "refine", PRESET, *FAST, stdin="approve\n",
                       monkeypatch=monkeypatch)
    assert rc == 0
    doc = json.loads(out)  # stdout is the JSON document only
    assert doc["approved"]["revision"] == 0 and doc["approved"]["choice"] == 1
    assert cli.PROMPT in err and "Deadline sensitivity" in err
    _, solved, _ = run(capsys, "solve", PRESET, "--json", "--samples", "200")
    assert doc["approved"]["plan"] == json.loads(solved)["best"]


def test_refine_quit_exits_0_without_approval(tmp_path, capsys, monkeypatch):
    out_path = tmp_path / "history.json"
    rc, out, _ = run(capsys, "refine", PRESET, "--out", str(out_path), *FAST,
                     stdin="x3 g6\nquit\n", monkeypatch=monkeypatch)
    assert rc == 0
    assert "no plan approved" in out
    doc = json.loads(out_path.read_text())
    assert doc["approved"] is None
    assert [r["number"] for r in doc["revisions"]] == [0, 1]


def test_refine_end_of_input_is_quit(capsys, monkeypatch):
    rc, out, err = run(capsys, "refine", PRESET, *FAST, stdin="help\nhistory\n",
                       monkeypatch=monkeypatch)
    assert rc == 0
    assert "end of input: no plan approved" in err
    assert "x1 GOAL TIME" in err  # help
    assert "as given" in err  # history
    assert json.loads(out)["approved"] is None


def test_refine_refuses_to_approve_an_infeasible_revision(tmp_path, capsys, monkeypatch):
    out_path = tmp_path / "approved.json"
    lines = [INFEASIBLE, "approve", "approve 9", "undo", "approve 9", "approve x", "approve 1"]
    rc, out, _ = run(capsys, "refine", PRESET, "--out", str(out_path), *FAST,
                     stdin="\n".join(lines) + "\n", monkeypatch=monkeypatch)
    assert rc == 0
    assert "status: infeasible" in out and "Why no plan exists" in out
    assert out.count("has no feasible plan: nothing to approve") == 2
    assert "there is no Plan 9" in out
    assert "approve takes one plan number" in out
    doc = json.loads(out_path.read_text())
    assert doc["approved"]["revision"] == 2  # the undo, back to the scenario as given
    assert [r["undo_of"] for r in doc["revisions"]] == [None, None, 1]


@pytest.mark.parametrize("line,message", [
    ("x1 g3 1:00", "x1 g3 1:00: 1:00 is before the window opens at 11:09"),
    ("x4 g3 1.5", "x4 g3 1.5: 1.5 is not a probability (0 to 1)"),
    ("x4 g3 high", "not a probability"),
    ("x2 g3; x3 g3", "forced both ways"),
    ("frobnicate", "unknown command 'frobnicate'"),
    ("x1 g3", "x1 needs a goal and a deadline"),
    ("undo", "nothing to undo"),
])
def test_refine_invalid_lines_keep_the_session(capsys, monkeypatch, line, message):
    rc, out, err = run(capsys, "refine", PRESET, *FAST, stdin=line + "\nquit\n",
                       monkeypatch=monkeypatch)
    assert rc == 0
    assert message in err
    assert err.count(cli.PROMPT) == 2  # asked again after the bad line
    assert [r["number"] for r in json.loads(out)["revisions"]] == [0]


def test_refine_out_to_a_missing_directory_exits_2_before_planning(tmp_path, capsys, monkeypatch):
    target = tmp_path / "no" / "such.json"
    rc, out, err = run(capsys, "refine", PRESET, "--out", str(target), *FAST,
                       stdin="approve\n", monkeypatch=monkeypatch)
    assert rc == 2 and out == ""
    assert "cannot write" in err and str(target) in err


def test_refine_through_a_pipe(tmp_path):
    out_path = tmp_path / "approved.json"
    proc = subprocess.run([sys.executable, "-m", "planner.cli", "refine", PRESET,
                           "--out", str(out_path), *FAST],
                          input="x2 g1\napprove\n", capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count(cli.PROMPT) == 2
    assert "refine> x2 g1" in proc.stdout  # the line read is echoed without a terminal
    doc = json.loads(out_path.read_text())
    assert doc["approved"]["revision"] == 1
    assert "g1" in doc["approved"]["plan"]["attempted"]
    assert "Traceback" not in proc.stderr
