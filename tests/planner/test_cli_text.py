"""What a person reads: the progress line's phase, probabilities with their
95 % interval in words, change lines whose numbers differ, single-input
suggestions for an infeasible scenario."""

from __future__ import annotations

import io

from planner.cli import ProgressBar
from planner.search import Progress


def _line(**kw) -> str:
    base = dict(nodes=1234, elapsed_s=2.0, incumbent=200.0, lower_bound=100.0, open_nodes=5)
    return ProgressBar(io.StringIO()).line(Progress(**{**base, **kw}))


def test_the_progress_line_names_the_phase():
    search = _line()
    assert search.startswith("search [") and "gap 50.0%" in search
    assert search.count("#") == ProgressBar.WIDTH // 2
    resolves = _line(phase="sensitivity", tasks_done=3, tasks_total=8)
    assert resolves.startswith("sensitivity 3/8 [")
    assert resolves.count("#") == round(3 / 8 * ProgressBar.WIDTH)
    assert "nodes 1,234" in resolves and "2.0 s" in resolves
    assert _line(phase="explain").startswith("explain nodes 1,234")


def test_the_bar_draws_the_phase_of_a_review_in_progress():
    stream = io.StringIO()
    bar = ProgressBar(stream, delay_s=0.0, interval_s=0.0)
    bar.on_progress(Progress(10, 0.5, None, 0.0, 1, phase="counterfactuals", tasks_done=7,
                             tasks_total=8))
    assert "counterfactuals 7/8" in stream.getvalue()


# ---------------------------------------------------------------------------
# probabilities with their 95 % interval

import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402

from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from planner import cli  # noqa: E402
from planner.cli import fmt_interval, fmt_share_words, main  # noqa: E402
from planner.plan import Instance, evaluate  # noqa: E402
from planner.presets import preset_document  # noqa: E402
from planner.scenario import parse_scenario  # noqa: E402

from .enumerator import run_plan  # noqa: E402

PRESET = "case-mixed"
FAST = ["--samples", "200", "--workers", "1"]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def preset_200(**parts):
    doc = preset_document(PRESET)
    doc["simulation"] = {"samples": 200}
    doc.update(parts)
    return parse_scenario(doc)


def wilson(k: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval, written out here (z = 1.959964)."""
    z = 1.959963984540054
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def pct(x: float) -> str:
    """Whole percent; a share strictly inside (0, 1) never shows 0 or 100."""
    if 0 < x < 1 and round(100 * x) in (0, 100):
        return f"{min(max(100 * x, 0.1), 99.9):.1f}"
    return f"{100 * x:.0f}"


def test_review_says_plan_1s_success_in_words_with_its_interval(capsys):
    rc, solved, _ = run(capsys, "solve", PRESET, "--json", "--samples", "200")
    best = json.loads(solved)["best"]
    rc, text, _ = run(capsys, "review", PRESET, *FAST)
    assert rc == 0
    scenario = preset_200()
    ran = run_plan(scenario, Instance.build(scenario).world, [tuple(a) for a in best["actions"]])
    assert ran.attempted == best["attempted"]
    for gid in ran.attempted:
        k = round(ran.success[gid] * 200)
        lo, hi = wilson(k, 200)
        line = (f"  {gid}: on time in {pct(k / 200)} % of 200 sampled shifts "
                f"(95 % interval {pct(lo)}-{pct(hi)} %)")
        assert line in text.splitlines(), (line, text)


def test_a_median_late_goal_is_marked_with_its_interval(capsys):
    rc, text, _ = run(capsys, "evaluate", PRESET, "--samples", "200",
                      "--actions", "pick:g1,pick:g2,place:g2,place:g1")
    assert rc == 0
    scenario = preset_200()
    actions = [("pick", "g1"), ("pick", "g2"), ("place", "g2"), ("place", "g1")]
    ran = run_plan(scenario, Instance.build(scenario).world, actions)
    late = [g for g in ran.attempted if ran.success[g] < 0.5]
    assert late == ["g1"]  # g1 arrives on time in about a quarter of the shifts
    rows = {line.split()[1]: line for line in text.splitlines()
            if re.match(r"^\s+\d+\s+g\d", line)}
    for gid in ran.attempted:
        k = round(ran.success[gid] * 200)
        lo, hi = wilson(k, 200)
        cells = rows[gid].split()
        assert f"{lo:.3f}-{hi:.3f}" in cells or f"{lo:.3f}-{hi:.4f}" in cells, rows[gid]
        assert (f"{k / 200:.3f}!" in cells) == (gid in late), rows[gid]
    assert cli.MEDIAN_LATE_LEGEND in text


def test_the_side_by_side_table_marks_median_late_goals():
    scenario = preset_200()
    inst = Instance.build(scenario)
    good = evaluate(inst, [("pick", "g2"), ("place", "g2")])
    late = evaluate(inst, [("pick", "g1"), ("pick", "g2"), ("place", "g2"), ("place", "g1")])
    lines = cli._side_by_side_lines(inst, [good, late])
    g1 = next(line for line in lines if line.split()[:1] == ["g1"])
    g2 = next(line for line in lines if line.split()[:1] == ["g2"])
    assert g1.split()[-3:] == ["skip", "2.", f"{late.success['g1']:.2f}!"]
    assert not g2.rstrip().endswith("!")
    assert "  " + cli.MEDIAN_LATE_LEGEND in lines
    # the words are about Plan 1 only, and it does not attempt g1
    assert not any(line.strip().startswith("g1: on time") for line in lines)


@given(st.floats(0.0, 1.0))
def test_a_share_in_words_is_never_rounded_to_certainty(p):
    text = fmt_share_words(p)
    value = float(text.split()[0])
    if 0.0 < p < 1.0:
        assert 0.0 < value < 100.0
    assert abs(value - 100 * p) <= 0.5 + 1e-9 or (0 < p < 0.001 or p > 0.999)
    lo, hi = fmt_interval(p, p, percent=True).rstrip(" %").split("-")
    assert lo == hi == text.split()[0]


# ---------------------------------------------------------------------------
# no change line whose two numbers print the same

CHANGE = re.compile(r"(-?[\d,]+(?:\.\d+)?(?::\d\d)?(?: s)?) -> (-?[\d,]+(?:\.\d+)?(?::\d\d)?(?: s)?)")


def _same_prints(text: str) -> list[str]:
    bad = [line for line in text.splitlines()
           for a, b in CHANGE.findall(line) if a == b]
    bad += [line for line in text.splitlines() if re.search(r"[+-]0\.0\b(?!%)|\+0\.0%", line)]
    return bad


def test_no_printed_change_has_two_numbers_that_print_the_same(capsys, monkeypatch, tmp_path):
    import io

    # deadlines relaxed by 0.3 s: before and after print as the same m:ss
    doc = preset_document(PRESET)
    doc["simulation"] = {"samples": 200}
    doc["sensitivity"] = {"relax_s": 0.3}
    path = tmp_path / "small-relax.json"
    path.write_text(json.dumps(doc))
    rc, text, _ = run(capsys, "sensitivity", str(path), "--workers", "1")
    assert rc == 0
    assert "each deadline 0.3 s later" in text
    assert "  g1    644.0 s -> 644.3 s  " in text  # g1's 10:44 told apart from 10:44.3
    assert not _same_prints(text), _same_prints(text)
    rc, text, _ = run(capsys, "review", PRESET, *FAST)
    assert not _same_prints(text), _same_prints(text)
    # a refine session: inputs that change little, an undo and a goto
    monkeypatch.setattr(sys, "stdin", io.StringIO(
        "x1 g3 +0:01\nx4 g6 0.11\nx3 g1\nundo\ngoto 0\nquit\n"))
    rc, out, err = run(capsys, "refine", PRESET, *FAST)
    assert rc == 0
    assert "Best plan, revision 0 -> revision 1" in err
    assert not _same_prints(err), _same_prints(err)


# ---------------------------------------------------------------------------
# an infeasible revision names the single inputs that make it feasible

INFEASIBLE = "x2 g1 g3; x4 g1 1; x4 g3 1"  # both must be done, both always on time


def test_each_suggested_input_typed_as_shown_makes_a_plan(capsys, monkeypatch):
    import io

    monkeypatch.setattr(sys, "stdin", io.StringIO(INFEASIBLE + "\nquit\n"))
    rc, _, err = run(capsys, "refine", PRESET, *FAST)
    assert rc == 0
    assert "Would be feasible with a single input:" in err
    typed = re.findall(r"^  - .+ \((x[1-4] [^)]+)\)$", err, re.M)
    assert typed, err
    assert "each single input listed above makes a plan possible" in err
    # type each one after the infeasible revision, undoing in between
    lines = [INFEASIBLE] + [x for t in typed for x in (t, "undo")] + ["quit"]
    monkeypatch.setattr(sys, "stdin", io.StringIO("\n".join(lines) + "\n"))
    rc, out, err = run(capsys, "refine", PRESET, *FAST)
    assert rc == 0
    doc = json.loads(out)
    scenario0 = preset_200()
    world = Instance.build(scenario0).world
    for k, t in enumerate(typed):
        n = 2 + 2 * k  # the revision made by the suggestion
        assert f"Best plan, revision {max(1, n - 1)} -> revision {n}\n  - a plan exists again" \
            in err, t
        rev = doc["revisions"][n]
        sc = preset_200(goals=rev["goals"], constraints=rev["constraints"])
        # a plan of that revision, checked by the test's own simulator
        plan = cli.solve(Instance.build(sc)).best
        assert run_plan(sc, world, plan.actions).feasible, t


def test_a_review_cut_short_does_not_call_its_best_plan_the_optimum():
    from planner.cli import review_lines
    from planner.plan import Instance
    from planner.presets import load_preset
    from planner.review import review
    from planner.search import Cancelled

    inst = Instance.build(load_preset("case-mixed"))
    text = "\n".join(review_lines(inst, review(inst, workers=1, stop=Cancelled(lambda: True))))
    assert "Plan 1 is the best plan found, not proven optimal" in text
    assert "of the optimum" not in text and "Plan 1 is the optimum" not in text
    proven = "\n".join(review_lines(inst, review(inst, workers=1)))
    assert "Plan 1 is the optimum" in proven


def test_a_skip_reason_with_only_lowered_successes_reads_as_a_sentence():
    from planner.plan import Instance
    from planner.presets import random_scenario
    from planner.review import review

    rv = review(Instance.build(random_scenario(8, 1)), workers=1)
    only_lowered = [c for c in rv.skipped if c.drops and not c.dropped_goals]
    assert only_lowered
    for c in only_lowered:
        assert "; it would lower the success of " in c.reason and "and lower" not in c.reason
