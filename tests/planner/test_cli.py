"""The command line (planning model, section 11): its JSON contract, its exit
statuses and its messages for bad input.  In-process through ``main`` with
capsys, plus subprocess runs of the installed console command."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planner import cli
from planner import presets as presets_package
from planner.cli import ProgressBar, fmt_mmss, main
from planner.plan import Instance
from planner.presets import ASSIGNMENTS, load_preset, preset_document, preset_names
from planner.samples import build_world
from planner.scenario import parse_scenario, revalidate
from planner.search import Progress

from .enumerator import enumerate_plans, run_plan

PRESET = "case-mixed"
FAST = ["--samples", "200"]
SOLVE_KEYS = {"status", "best", "diverse", "band_size", "diversity", "stats", "infeasibility"}
PLAN_KEYS = {"attempted", "skipped", "actions", "cost", "human_cost", "robot_cost", "success"}
STATS_KEYS = {"nodes", "elapsed_s", "lower_bound", "gap"}
STATUSES = {"optimal", "feasible", "infeasible", "cancelled"}


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def instance(name: str = PRESET, samples: int = 200, seed: int | None = None) -> Instance:
    s = load_preset(name)
    update = {"samples": samples} if seed is None else {"samples": samples, "seed": seed}
    s = revalidate(s.model_copy(update={"simulation": s.simulation.model_copy(update=update)}))
    return Instance.build(s)


def write_doc(tmp_path: Path, doc: dict, name: str = "scenario.json") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p


def preset_world(name: str, samples: int):
    """The preset's document with ``samples``, validated afresh, and its bank."""
    s = parse_scenario({**preset_document(name), "simulation": {"samples": samples}})
    return s, build_world(s)


def assert_plan_object(printed: dict, ran) -> None:
    """A printed plan object against the test simulator's run of its actions."""
    assert printed["attempted"] == ran.attempted
    assert printed["skipped"] == ran.skipped
    assert printed["success"] == ran.success
    for key, value in (("cost", ran.cost), ("human_cost", ran.human_cost),
                       ("robot_cost", ran.robot_cost)):
        assert printed[key] == pytest.approx(value, rel=1e-12), key


def small_doc(**simulation) -> dict:
    doc = preset_document(PRESET)
    doc["simulation"] = {"samples": 200, **simulation}
    return doc


# ---------------------------------------------------------------------------
# solve


def test_solve_json_has_the_contract_keys_and_a_plan_object(capsys):
    rc, out, err = run(capsys, "solve", PRESET, "--json", *FAST)
    assert rc == 0
    doc = json.loads(out)
    assert SOLVE_KEYS <= doc.keys()
    assert doc["status"] in STATUSES
    best = doc["best"]
    assert PLAN_KEYS <= best.keys()
    assert all(isinstance(a, list) and len(a) == 2 for a in best["actions"])
    assert set(best["success"]) == set(best["attempted"]) | set(best["skipped"])
    assert doc["diverse"][0] == best
    assert isinstance(doc["band_size"], int)
    assert STATS_KEYS <= doc["stats"].keys()
    assert doc["infeasibility"] is None
    assert err == ""  # no progress bar in --json mode


def test_solve_json_cost_is_the_evaluation_of_its_actions(capsys):
    """The plan printed, run by the test simulator (tests/planner/enumerator.py)
    on a bank built from the preset document: valid and feasible, with the
    cost, its two parts, every goal's success and the attempted/skipped split
    that were printed; and its cost is the enumerated optimum."""
    rc, out, _ = run(capsys, "solve", PRESET, "--json", *FAST)
    best = json.loads(out)["best"]
    s, world = preset_world(PRESET, 200)
    ran = run_plan(s, world, [tuple(a) for a in best["actions"]])
    assert ran.feasible
    assert_plan_object(best, ran)
    assert best["cost"] == pytest.approx(enumerate_plans(s, world).cost, rel=1e-9)


def test_solve_text_shows_status_goals_and_task_plan(capsys):
    rc, out, err = run(capsys, "solve", PRESET, *FAST)
    assert rc == 0
    assert "status: optimal" in out
    for heading in ("Attempted goals", "Skipped goals", "Search", "Task plan"):
        assert heading in out
    assert "human" in out and "robot" in out
    from planner.presets import load_preset

    g3 = load_preset(PRESET).goal("g3")
    mmss = lambda t: f"{int(t) // 60}:{int(t) % 60:02d}"
    assert f"{mmss(g3.t_min)}-{mmss(g3.t_max)}" in out  # g3's window, as minutes:seconds
    assert err == ""  # stderr is not a terminal here


def test_solve_with_a_node_limit_reports_a_gap(capsys):
    """Stopped after one node, the search cannot have proven its plan: the
    status is ``feasible``, stopped by the limit; the plan is feasible at its
    printed cost (test simulator); the printed bound is at most the enumerated
    optimum, which is at most that cost; the gap is (cost - bound) / cost."""
    rc, out, _ = run(capsys, "solve", "case-loose", "--json", "--node-limit", "1", *FAST)
    assert rc == 0
    doc = json.loads(out)
    stats, best = doc["stats"], doc["best"]
    assert doc["status"] == "feasible" and stats["stopped_by"] == "limit"
    assert stats["nodes"] == 1
    s, world = preset_world("case-loose", 200)
    ran = run_plan(s, world, [tuple(a) for a in best["actions"]])
    assert ran.feasible and best["cost"] == pytest.approx(ran.cost, rel=1e-12)
    optimum = enumerate_plans(s, world).cost
    assert stats["lower_bound"] <= optimum + 1e-9 <= best["cost"] + 2e-9
    assert stats["gap"] == pytest.approx((best["cost"] - stats["lower_bound"]) / best["cost"])
    assert stats["gap"] > 0


def test_an_infeasible_problem_is_a_successful_answer(tmp_path, capsys):
    doc = small_doc()
    doc["constraints"] = {"must_attempt": [g["id"] for g in doc["goals"]]}
    for g in doc["goals"]:
        g["min_success"] = 1.0
        g["t_max"] = g["t_min"]  # on the dot, in every sample: impossible for all six
    rc, out, err = run(capsys, "solve", str(write_doc(tmp_path, doc)), "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["status"] == "infeasible"
    assert res["best"] is None and res["diverse"] == []
    assert res["infeasibility"]["message"]
    assert res["infeasibility"]["constraints"]
    json.dumps(res, allow_nan=False)  # strict JSON: no Infinity or NaN


@pytest.mark.parametrize("flag,value", [("--time-limit", "0"), ("--time-limit", "x"),
                                        ("--node-limit", "0"), ("--samples", "many"),
                                        ("--workers", "0")])
def test_bad_option_values_are_usage_errors(capsys, flag, value):
    rc, out, err = run(capsys, "solve", PRESET, flag, value)
    assert rc == 2
    assert flag in err and out == ""


@pytest.mark.parametrize("argv,workers", [((), None), (("--workers", "1"), 1),
                                          (("--workers", "2"), 2)])
def test_solve_passes_its_workers_to_the_search(capsys, monkeypatch, argv, workers):
    # --workers 1 turns the second local search off (16 goals and more)
    seen = []
    real = cli.solve
    monkeypatch.setattr(cli, "solve", lambda *a, **kw: seen.append(kw.get("workers")) or real(*a, **kw))
    rc, out, _ = run(capsys, "solve", PRESET, "--json", *FAST, *argv)
    assert rc == 0 and json.loads(out)["status"] == "optimal"
    assert seen == [workers]


def test_usage_errors_exit_2(capsys):
    assert run(capsys)[0] == 2
    assert run(capsys, "solve")[0] == 2
    assert run(capsys, "frobnicate")[0] == 2
    assert run(capsys, "evaluate", PRESET)[0] == 2  # --actions is required
    assert run(capsys, "--help")[0] == 0


# ---------------------------------------------------------------------------
# evaluate


def test_evaluate_json_has_feasibility_and_the_same_cost(capsys):
    """The plan object printed against the test simulator's run of the same
    four actions on a bank built from the preset document: g2 is placed
    first, so attempted is [g2, g1]; cost, parts and success as simulated; it
    is feasible (capacity 2, both successes at least the default 0.1, no
    must_attempt), so there are no violations."""
    acts = "pick:g1,pick:g2,place:g2,place:g1"
    rc, out, _ = run(capsys, "evaluate", PRESET, "--actions", acts, "--json", *FAST)
    assert rc == 0
    doc = json.loads(out)
    assert PLAN_KEYS | {"feasible", "violations"} <= doc.keys()
    s, world = preset_world(PRESET, 200)
    ran = run_plan(s, world, [("pick", "g1"), ("pick", "g2"), ("place", "g2"), ("place", "g1")])
    assert ran.attempted == ["g2", "g1"]
    assert_plan_object(doc, ran)
    assert ran.feasible and min(ran.success["g1"], ran.success["g2"]) >= 0.1
    assert doc["feasible"] is True and doc["violations"] == []


def test_evaluate_an_invalid_plan_lists_violations(capsys):
    rc, out, _ = run(capsys, "evaluate", PRESET, "--actions", "pick:g1", "--json", *FAST)
    assert rc == 0
    doc = json.loads(out)
    assert doc["feasible"] is False
    assert any("never placed" in v for v in doc["violations"])
    rc, out, _ = run(capsys, "evaluate", PRESET, "--actions", "pick:g1", *FAST)
    assert rc == 0
    assert "not feasible" in out and "never placed" in out


def test_evaluate_the_empty_plan(capsys):
    rc, out, _ = run(capsys, "evaluate", PRESET, "--actions", "", "--json", *FAST)
    assert rc == 0
    doc = json.loads(out)
    assert doc["attempted"] == [] and doc["feasible"] is True


@pytest.mark.parametrize("acts,message", [("pick:g1,pick:g9", "unknown goal 'g9'"),
                                          ("pick:g1,fetch:g2", "actions[1]")])
def test_evaluate_unreadable_actions_exit_2(capsys, acts, message):
    rc, out, err = run(capsys, "evaluate", PRESET, "--actions", acts, "--json", *FAST)
    assert rc == 2
    assert out == ""
    assert message in err and err.startswith(f"{PRESET}: ")


# ---------------------------------------------------------------------------
# bad input


def test_bad_scenario_names_each_field_path(tmp_path, capsys):
    doc = small_doc()
    doc["goals"][2]["t_max"] = doc["goals"][2]["t_min"] - 60
    doc["goals"][4]["item"] = "i99"
    path = write_doc(tmp_path, doc, "bad.json")
    rc, out, err = run(capsys, "solve", str(path), "--json")
    assert rc == 2
    assert out == ""
    lines = err.splitlines()
    assert all(line.startswith(f"{path}: ") for line in lines)
    assert any("goals[2].t_max" in line and "before t_min" in line for line in lines)
    assert any("goals[4].item" in line and "'i99'" in line for line in lines)
    assert "Traceback" not in err


@pytest.mark.parametrize("samples", [0, 100_001])
def test_samples_out_of_range_in_the_file(tmp_path, capsys, samples):
    path = write_doc(tmp_path, small_doc(samples=samples))
    rc, out, err = run(capsys, "solve", str(path))
    assert rc == 2
    assert f"{path}: simulation.samples" in err and str(samples) in err


def test_every_problem_of_a_scenario_is_named_at_once(tmp_path, capsys):
    doc = small_doc(samples=0)
    doc["goals"][2]["t_max"] = doc["goals"][2]["t_min"] - 60
    doc["goals"][4]["item"] = "i99"
    rc, _, err = run(capsys, "solve", str(write_doc(tmp_path, doc)))
    assert rc == 2
    for field in ("simulation.samples", "goals[2].t_max", "goals[4].item"):
        assert field in err


@pytest.mark.parametrize("samples", ["0", "100001"])
def test_samples_override_is_validated(capsys, samples):
    rc, out, err = run(capsys, "solve", PRESET, "--samples", samples)
    assert rc == 2
    assert "simulation.samples" in err and out == ""


def test_seed_override_is_validated(tmp_path, capsys):
    out_path = tmp_path / "unused.npz"
    rc, _, err = run(capsys, "samples", PRESET, "--out", str(out_path), "--seed", "-1")
    assert not out_path.exists()
    assert rc == 2
    assert "simulation.seed" in err


@pytest.mark.parametrize("text", ['{"name": ', "not json", ""])
def test_invalid_json_exits_2(tmp_path, capsys, text):
    path = tmp_path / "broken.json"
    path.write_text(text)
    rc, out, err = run(capsys, "solve", str(path))
    assert rc == 2
    assert out == ""
    assert "not valid JSON" in err and str(path) in err


def test_json_that_is_not_an_object_exits_2(tmp_path, capsys):
    path = tmp_path / "list.json"
    path.write_text("[1, 2]")
    rc, _, err = run(capsys, "solve", str(path))
    assert rc == 2 and err.startswith(f"{path}: ")


def test_binary_file_exits_2(tmp_path, capsys):
    path = tmp_path / "binary.json"
    path.write_bytes(b"\xff\xfe\x00\x01")
    rc, _, err = run(capsys, "evaluate", str(path), "--actions", "")
    assert rc == 2 and str(path) in err


def test_missing_file_exits_2(tmp_path, capsys):
    path = tmp_path / "missing.json"
    rc, out, err = run(capsys, "solve", str(path), "--json")
    assert rc == 2
    assert out == ""
    assert str(path) in err and "no such file" in err
    assert all(name in err for name in preset_names())  # the hint lists the presets


def test_a_directory_exits_2(tmp_path, capsys):
    rc, _, err = run(capsys, "solve", str(tmp_path))
    assert rc == 2 and "cannot read" in err


def test_a_file_wins_over_a_preset_of_the_same_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path(PRESET).write_text("{}")
    rc, _, err = run(capsys, "solve", PRESET)
    assert rc == 2
    assert f"{PRESET}: goals" in err  # read the file, which lacks goals


# ---------------------------------------------------------------------------
# samples


def test_samples_writes_the_exact_bank(tmp_path, capsys):
    out_path = tmp_path / "bank.npz"
    rc, out, _ = run(capsys, "samples", PRESET, "--out", str(out_path),
                     "--samples", "150", "--seed", "7")
    assert rc == 0
    assert str(out_path) in out and len(out.strip().splitlines()) == 1
    world = instance(samples=150, seed=7).world
    with np.load(out_path) as z:
        assert set(z.files) == {"location_ids", "dist", "T"}
        assert list(z["location_ids"]) == list(world.location_ids)
        assert np.array_equal(z["dist"], world.dist)
        assert z["T"].shape == (len(world.location_ids),) * 2 + (150,)
        assert np.array_equal(z["T"], world.T)


def test_samples_writes_exactly_the_given_path(tmp_path, capsys):
    out_path = tmp_path / "bank.bin"
    assert run(capsys, "samples", PRESET, "--out", str(out_path), *FAST)[0] == 0
    assert out_path.exists() and not (tmp_path / "bank.bin.npz").exists()


def test_samples_to_an_unwritable_path_exits_2(tmp_path, capsys):
    rc, _, err = run(capsys, "samples", PRESET, "--out",
                     str(tmp_path / "no" / "such" / "dir.npz"), *FAST)
    assert rc == 2 and "cannot write" in err


# ---------------------------------------------------------------------------
# presets and schema


def test_presets_lists_every_preset_with_its_goal_count(capsys):
    rc, out, _ = run(capsys, "presets")
    assert rc == 0
    for name in preset_names():
        line = next(l for l in out.splitlines() if l.startswith(name + " "))
        assert str(len(load_preset(name).goals)) in line.split()
        assert ASSIGNMENTS[name] in line


# the defaults of the planning model, section 1, written out
SCENARIO_DEFAULTS = {
    "floor": {"width_m": 100, "height_m": 100, "cell_m": 5, "obstacles": []},
    "zones": [],
    "constraints": {"must_attempt": [], "must_skip": []},
    "cost": {"A": 1.0, "B": 0.1, "human_coef": 0.01, "robot_coef": 1.0, "min_success": 0.1},
    "simulation": {"samples": 1000, "seed": 0, "v_min": 0.1},
    "diversity": {"band": 0.25, "band_limit": 1000, "count": 3, "order_weight": 1,
                  "skip_weight": 1, "min_diversity": 1},
    "sensitivity": {"relax_s": 300},
}
ITEM_DEFAULTS = {
    "zones": {"p_congested": 1.0},
    "locations": {"name": ""},
    "items": {"name": "", "available_at": 0},
    "goals": {"importance": 1, "human_effort": None, "min_success": None},
}
ROBOT_DEFAULTS = {"v_max": 1.3, "capacity": 2, "pick_s": 10, "place_s": 10, "start_time": 0,
                  "payload": []}


def test_presets_name_prints_the_validated_scenario(capsys):
    """The document printed is the preset's source files (read here as plain
    JSON: the workcell, then the assignment's top-level parts) with every
    omitted field filled in with the default of the planning model, section
    1, written out above; it is a valid scenario equal to the preset."""
    rc, out, _ = run(capsys, "presets", "case-tight")
    assert rc == 0
    doc = json.loads(out)
    folder = Path(presets_package.__file__).parent
    expected = json.loads((folder / "workcell.json").read_text())
    expected.update(json.loads((folder / "assignments.json").read_text())["case-tight"])
    for part, defaults in SCENARIO_DEFAULTS.items():
        expected[part] = {**defaults, **expected.get(part, {})} if isinstance(defaults, dict) \
            else expected.get(part, defaults)
    for part, defaults in ITEM_DEFAULTS.items():
        expected[part] = [{**defaults, **x} for x in expected[part]]
    expected["robot"] = {**ROBOT_DEFAULTS, **expected["robot"]}
    assert doc == expected
    assert parse_scenario(doc) == load_preset("case-tight")


def test_unknown_preset_exits_2_with_the_names(capsys):
    rc, out, err = run(capsys, "presets", "case-nope")
    assert rc == 2 and out == ""
    assert "case-nope" in err
    assert all(name in err for name in preset_names())


def test_schema_is_json_with_properties(capsys):
    rc, out, _ = run(capsys, "schema")
    assert rc == 0
    schema = json.loads(out)
    assert {"goals", "locations", "robot", "simulation"} <= schema["properties"].keys()


# ---------------------------------------------------------------------------
# helpers and the progress bar


@pytest.mark.parametrize("seconds,text", [(0, "0:00"), (59.6, "1:00"), (750, "12:30"),
                                          (3725, "62:05"), (-30, "-0:30"), (None, "-")])
def test_minutes_seconds(seconds, text):
    assert fmt_mmss(seconds) == text


def _progress(elapsed: float, incumbent: float | None = 10.0, bound: float = 5.0) -> Progress:
    return Progress(nodes=1234, elapsed_s=elapsed, incumbent=incumbent,
                    lower_bound=bound, open_nodes=7)


def test_progress_bar_waits_a_second_then_draws_and_clears():
    stream = io.StringIO()
    bar = ProgressBar(stream)
    bar.on_progress(_progress(0.5))
    assert stream.getvalue() == ""
    bar.on_progress(_progress(1.2))
    drawn = stream.getvalue()
    assert "gap 50.0%" in drawn and "1,234" in drawn and "############" in drawn
    bar.on_progress(_progress(1.25))  # throttled
    assert stream.getvalue() == drawn
    bar.on_progress(_progress(1.5, incumbent=None))
    assert "gap -" in stream.getvalue()
    bar.close()
    assert stream.getvalue().endswith("\r")


def test_progress_flag_draws_on_a_long_solve(capsys, monkeypatch):
    monkeypatch.setattr(cli, "PROGRESS_DELAY_S", 0.0)  # every solve is "long"
    monkeypatch.setattr(cli, "PROGRESS_INTERVAL_S", 0.0)
    rc, out, err = run(capsys, "solve", PRESET, "--json", "--progress", *FAST)
    assert rc == 0
    json.loads(out)  # stdout stays one JSON object
    assert "nodes" in err and "\r" in err


# ---------------------------------------------------------------------------
# the installed command, in a subprocess


def _command() -> list[str]:
    script = Path(sys.executable).with_name("fetchwise")
    if script.exists():
        return [str(script)]
    found = shutil.which("fetchwise")
    return [found] if found else [sys.executable, "-m", "planner.cli"]


def test_the_same_plan_from_two_processes(capsys):
    """Two fresh interpreters, with different string-hash seeds, print the
    same answer as this process, bit for bit: JSON floats are printed with
    repr, which reads back to the same double."""
    argv = ["solve", PRESET, "--json", *FAST]
    _, out, _ = run(capsys, *argv)
    here = json.loads(out)
    for hash_seed in ("1", "2"):
        proc = subprocess.run(_command() + argv, capture_output=True, text=True, timeout=120,
                              env={**os.environ, "PYTHONHASHSEED": hash_seed})
        assert proc.returncode == 0, proc.stderr
        there = json.loads(proc.stdout)
        for key in ("status", "best", "diverse", "band_size", "diversity", "infeasibility"):
            assert json.dumps(there[key]) == json.dumps(here[key]), key
        for key in ("nodes", "lower_bound", "gap", "pruned", "dominated"):
            assert there["stats"][key] == here["stats"][key], key


def test_console_command_solves_a_preset():
    proc = subprocess.run(_command() + ["solve", "case-tight", "--json", *FAST],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert SOLVE_KEYS <= json.loads(proc.stdout).keys()
    assert proc.stderr == ""


def test_module_entry_point_reports_bad_input_without_traceback(tmp_path):
    doc = small_doc()
    doc["goals"][0]["t_max"] = doc["goals"][0]["t_min"] - 1
    path = write_doc(tmp_path, doc)
    proc = subprocess.run([sys.executable, "-m", "planner.cli", "solve", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "goals[0].t_max" in proc.stderr
    assert "Traceback" not in proc.stderr
