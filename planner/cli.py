"""The command line: ``fetchwise solve | review | sensitivity | refine |
evaluate | samples | presets | schema``.

The JSON printed with ``--json`` is a contract for other tools (docs/cli.md):
keys may be added, never renamed.

Exit status: 0 on success (an infeasible problem is a successful answer),
2 on invalid input (the validation messages go to stderr, one line per
problem, prefixed by the scenario argument) and on usage errors, 130 when a
command is interrupted with Ctrl-C (``solve``, ``review`` and
``sensitivity`` still print what they found so far, status cancelled;
``refine`` the revisions so far), without a traceback.

``refine`` talks with a person on one stream and prints one JSON document at
the end: with ``--out FILE`` the conversation is on stdout and the document
goes to FILE; without it the conversation is on stderr and the document on
stdout.  It reads standard input line by line, so it can be driven through a
pipe (each line read is then echoed after the prompt).

Wherever a SCENARIO is expected, a preset name (``fetchwise presets``) may
be given instead of a file, as long as no file of that name exists.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import math
import os
import signal
import sys
import textwrap
import threading
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence, TextIO

import numpy as np

from .plan import Evaluation, Instance, PlanDiff, compare, evaluate, is_close, parse_actions, task_plan
from .loop import Refinement
from .presets import ASSIGNMENTS, load_preset, preset_names
from .refine import KINDS, History, HumanInput, Revision, fmt_mmss, fmt_mmss_pair, parse_command
from .review import Review, diverse_plans, pairwise, review
from .scenario import (
    Diversity,
    Problem,
    Scenario,
    ScenarioError,
    load_scenario,
    revalidate,
    scenario_schema,
)
from .search import Callbacks, Cancelled, Progress, SolveResult, Status, solve
from .search.stop import utc_timestamp
from .sensitivity import SensitivityReport, sensitivity

EXIT_OK = 0
EXIT_INPUT = 2
EXIT_INTERRUPTED = 130

PROGRESS_DELAY_S = 1.0  # draw the progress bar only for solves longer than this
PROGRESS_INTERVAL_S = 0.1  # and redraw it at most this often


# ---------------------------------------------------------------------------
# Number formatting


def fmt_num(x: Optional[float], digits: int = 2) -> str:
    """A float with fixed decimals; '-' for None, 'inf' for infinities."""
    if x is None:
        return "-"
    if not math.isfinite(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:,.{digits}f}"


def fmt_pct(x: Optional[float], digits: int = 1) -> str:
    """A share (0.123) as a percentage (12.3%)."""
    return "-" if x is None else f"{100.0 * x:.{digits}f}%"


def fmt_prob(p: Optional[float]) -> str:
    """A probability to 3 decimals (0.9996 as 0.9999, not as a certain 1.000)."""
    return "-" if p is None else _share(p, 3, 1.0)


def fmt_window(t_min: float, t_max: float) -> str:
    return f"{fmt_mmss(t_min)}-{fmt_mmss(t_max)}"


def _share(p: float, digits: int, scale: float) -> str:
    """``p * scale`` rounded to ``digits``; a share strictly between 0 and 1
    never prints as 0 or as the whole (one more digit, at most the last step
    below it: 99.9, 0.999)."""
    text = f"{p * scale:.{digits}f}"
    if 0.0 < p < 1.0 and float(text) in (0.0, scale):
        step = 10.0 ** -(digits + 1)
        v = min(max(p * scale, step), scale - step)
        text = f"{v:.{digits + 1}f}"
    return text


def fmt_share_words(p: float) -> str:
    """A share as a whole percentage (``78 %``; ``99.9 %`` rather than a
    100 % it is not)."""
    return f"{_share(p, 0, 100.0)} %"


def fmt_interval(lo: float, hi: float, *, percent: bool = False) -> str:
    """An interval of shares: ``0.751-0.806``, or with ``percent`` ``75-81 %``."""
    if percent:
        return f"{_share(lo, 0, 100.0)}-{_share(hi, 0, 100.0)} %"
    return f"{_share(lo, 3, 1.0)}-{_share(hi, 3, 1.0)}"


def on_time_words(ev: Evaluation, gid: str) -> str:
    """``g6: on time in 78 % of 1,000 sampled shifts (95 % interval 75-81 %)``."""
    lo, hi = ev.success_interval.get(gid, (0.0, 0.0))
    text = (f"{gid}: on time in {fmt_share_words(ev.success.get(gid, 0.0))} of "
            f"{ev.n_samples:,} sampled shifts (95 % interval {fmt_interval(lo, hi, percent=True)})")
    if gid in ev.median_late:
        text += "; median arrival after the deadline"
    return text


MEDIAN_LATE_LEGEND = "! median arrival after the deadline (late in most sampled shifts)"


def fmt_bytes(n: int) -> str:
    for unit in ("B", "kB", "MB"):
        if n < 1000:
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"


def table(headers: Sequence[str], rows: Iterable[Sequence[Any]], *,
          right: Sequence[int] = (), indent: str = "  ") -> list[str]:
    """Plain-text columns; ``right`` lists the right-aligned column indexes."""
    body = [[str(c) for c in r] for r in rows]
    widths = [len(h) for h in headers]
    for r in body:
        for k, c in enumerate(r):
            widths[k] = max(widths[k], len(c))

    def line(cells: Sequence[str]) -> str:
        out = [c.rjust(w) if k in right else c.ljust(w)
               for k, (c, w) in enumerate(zip(cells, widths))]
        return (indent + "  ".join(out)).rstrip()

    return [line(list(headers)), line(["-" * w for w in widths])] + [line(r) for r in body]


def json_safe(obj: Any) -> Any:
    """Plain JSON values: numpy scalars to Python, non-finite floats to null."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def print_json(obj: Any, out: TextIO) -> None:
    out.write(json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n")


# ---------------------------------------------------------------------------
# Loading a scenario (file or preset name)


class InputError(Exception):
    """Invalid input: each line goes to stderr, prefixed by ``label``."""

    def __init__(self, label: str, lines: Sequence[str]):
        self.label = label
        self.lines = list(lines)
        super().__init__("\n".join(self.lines))

    def report(self, err: TextIO) -> None:
        for line in self.lines:
            if self.label and not line.startswith(f"{self.label}:"):
                line = f"{self.label}: {line}"
            err.write(line + "\n")


def _problems(e: ScenarioError) -> list[str]:
    return [str(p) for p in e.problems] or [str(e)]


def load(arg: str, *, samples: Optional[int] = None, seed: Optional[int] = None) -> Scenario:
    """The scenario in file ``arg`` (or the preset of that name), with
    ``simulation.samples`` / ``simulation.seed`` overridden and revalidated."""
    path = Path(arg)
    try:
        if not path.exists() and arg in preset_names():
            scenario = load_preset(arg)
        elif not path.exists():
            raise ScenarioError([Problem(
                "", "no such file (nor a preset name: " + ", ".join(preset_names()) + ")")])
        else:
            scenario = load_scenario(path)
        update = {k: v for k, v in (("samples", samples), ("seed", seed)) if v is not None}
        if update:
            sim = scenario.simulation.model_copy(update=update)
            scenario = revalidate(scenario.model_copy(update={"simulation": sim}))
    except ScenarioError as e:
        raise InputError(arg, _problems(e)) from None
    except UnicodeDecodeError as e:
        raise InputError(arg, [f"not UTF-8 text: {e.reason} at byte {e.start}"]) from None
    except (OSError, RecursionError) as e:
        raise InputError(arg, [f"cannot read the scenario: {e}"]) from None
    return scenario


def build(arg: str, scenario: Scenario) -> Instance:
    try:
        return Instance.build(scenario)
    except ScenarioError as e:
        raise InputError(arg, _problems(e)) from None


# ---------------------------------------------------------------------------
# Progress bar


class ProgressBar(Callbacks):
    """One line on ``stream``, redrawn in place, after the first second.

    The bar is ``1 - gap``: it fills as the proven lower bound climbs to the
    incumbent's cost."""

    WIDTH = 24

    def __init__(self, stream: TextIO, *, delay_s: Optional[float] = None,
                 interval_s: Optional[float] = None):
        self.stream = stream
        self.delay_s = PROGRESS_DELAY_S if delay_s is None else delay_s
        self.interval_s = PROGRESS_INTERVAL_S if interval_s is None else interval_s
        self._last = -math.inf
        self._drawn = 0

    def on_progress(self, progress: Progress) -> None:
        if progress.elapsed_s < self.delay_s:
            return
        if progress.elapsed_s - self._last < self.interval_s:
            return
        self._last = progress.elapsed_s
        self.draw(progress)

    def line(self, p: Progress) -> str:
        """``search [###...] gap ...`` while the scenario itself is solved;
        during a review's re-solves ``sensitivity 3/8 [###...]`` (the bar is
        the share of re-solves done) and the current re-solve's nodes."""
        if p.phase != "search" and p.tasks_total:
            done = p.tasks_done / p.tasks_total
            head = f"{p.phase} {p.tasks_done}/{p.tasks_total} "
            tail = f"  nodes {p.nodes:,}  {p.elapsed_s:.1f} s"
        elif p.phase != "search":  # e.g. explaining why no plan exists
            done = None
            head = f"{p.phase} "
            tail = f"nodes {p.nodes:,}  {p.elapsed_s:.1f} s"
        else:
            gap = p.gap
            done = 0.0 if gap is None else min(1.0, max(0.0, 1.0 - gap))
            head = "search "
            tail = (f" gap {fmt_pct(gap)}  best {fmt_num(p.incumbent)}  "
                    f"bound {fmt_num(p.lower_bound)}  nodes {p.nodes:,}  {p.elapsed_s:.1f} s")
        if done is None:
            return head + tail
        full = int(round(done * self.WIDTH))
        return head + "[" + "#" * full + "." * (self.WIDTH - full) + "]" + tail

    def draw(self, p: Progress) -> None:
        text = self.line(p)
        pad = max(0, self._drawn - len(text))
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._drawn = len(text)

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\r" + " " * self._drawn + "\r")
            self.stream.flush()
            self._drawn = 0


class _Interrupt:
    """Ctrl-C during a solve stops the search (status cancelled) instead of
    raising KeyboardInterrupt, so the best plan so far is still printed."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self._old: Any = None

    def __enter__(self) -> "_Interrupt":
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, lambda *_: self.event.set())
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


# ---------------------------------------------------------------------------
# Text reports


def _loc_label(s: Scenario, loc_id: str) -> str:
    for loc in s.locations:
        if loc.id == loc_id:
            return f"{loc.id} {loc.name}".strip()
    return loc_id


def _plan_lines(inst: Instance, ev: Evaluation) -> list[str]:
    s = inst.scenario
    items = {it.id: it for it in s.items}
    lines = [f"cost {fmt_num(ev.cost)} = human {fmt_num(ev.human_cost)} "
             f"+ robot {fmt_num(ev.robot_cost)}", ""]
    rows = []
    for k, gid in enumerate(ev.attempted, 1):
        g = inst.goal_index(gid)
        goal = s.goals[g]
        late = "!" if gid in ev.median_late else ""
        rows.append([k, gid, goal.item, _loc_label(s, items[goal.item].location),
                     _loc_label(s, goal.destination), fmt_window(goal.t_min, goal.t_max),
                     fmt_prob(ev.success.get(gid)) + late,
                     fmt_interval(*ev.success_interval.get(gid, (0.0, 0.0))),
                     fmt_prob(float(inst.min_success[g])),
                     fmt_num(ev.robot_distance.get(gid), 1)])
    lines.append(f"Attempted goals, in place order ({len(ev.attempted)}); success over "
                 f"{ev.n_samples:,} samples with its 95 % interval")
    if rows:
        if ev.median_late:  # keep the success column aligned around the mark
            for r in rows:
                r[6] = r[6] if r[6].endswith("!") else r[6] + " "
        lines += table(["#", "goal", "item", "from", "to", "window", "success",
                        "95 % interval", "min", "robot m"], rows, right=(0, 6, 7, 8, 9))
        if ev.median_late:
            lines.append("  " + MEDIAN_LATE_LEGEND)
    else:
        lines.append("  none")
    lines.append("")
    rows = []
    for gid in ev.skipped:
        g = inst.goal_index(gid)
        goal = s.goals[g]
        note = "must_skip" if inst.must_skip[g] else ""
        rows.append([gid, goal.item, _loc_label(s, items[goal.item].location),
                     _loc_label(s, goal.destination), fmt_window(goal.t_min, goal.t_max),
                     fmt_num(float(inst.skip_cost[g])), note])
    lines.append(f"Skipped goals, done by people ({len(ev.skipped)})")
    if rows:
        lines += table(["goal", "item", "from", "to", "window", "human cost", ""],
                       rows, right=(5,))
    else:
        lines.append("  none")
    return lines


def _task_plan_lines(inst: Instance, ev: Evaluation) -> list[str]:
    rows = []
    for k, st in enumerate(task_plan(inst, ev.actions), 1):
        kind = st["kind"]
        if kind == "move":
            what = f"{st['from']} -> {st['to']}  {fmt_num(st['distance_m'], 1)} m"
        elif kind == "wait":
            what = (f"at {st['location']}  {fmt_pct(st['share_waiting'], 0)} of samples, "
                    f"median {fmt_num(st['wait_s_p50'], 0)} s")
        elif kind == "place":
            what = (f"at {st['location']}  window {fmt_window(st['t_min'], st['t_max'])}, "
                    f"success {fmt_prob(st['success'])}")
        else:
            what = f"at {st['location']}"
        rows.append([k, kind, st["goal"], fmt_mmss(st["t_p10"]), fmt_mmss(st["t_p50"]),
                     fmt_mmss(st["t_p90"]), st["load"], what])
    lines = [f"Task plan (end times over {inst.n_samples:,} samples, minutes:seconds)"]
    if rows:
        lines += table(["step", "action", "goal", "p10", "p50", "p90", "load", ""],
                       rows, right=(0, 3, 4, 5, 6))
    else:
        lines.append("  no steps: every goal is skipped")
    return lines


def _times(step: dict[str, Any], key: str) -> str:
    return " ".join(fmt_mmss(step[f"{key}_p{q}"]) for q in (10, 50, 90))


def dispatch_lines(doc: dict[str, Any]) -> list[str]:
    """The dispatch document (planner.dispatch) as a person reads it: the
    robot's steps with start and end times, the person's goals, the source."""
    src, cost = doc["source"], doc["cost"]
    robot, person = doc["robot"], doc["person"]
    lines = [f"For the robot: {_count(len(robot['goals']), 'goal')}, from {robot['start']} "
             f"{robot['start_name']} at {fmt_mmss(robot['start_time'])}; times are m:ss at the "
             f"10th, 50th and 90th percentile of {src['samples']:,} sampled shifts"]
    rows = []
    for k, st in enumerate(robot["steps"], 1):
        kind = st["kind"]
        if kind == "move":
            where = f"{st['from']} {st['from_name']} -> {st['to']} {st['to_name']}"
            note = f"{fmt_num(st['distance_m'], 1)} m"
        else:
            where = f"{st['location']} {st['location_name']}"
            note = ""
        if kind == "wait":
            note = f"waits in {fmt_pct(st['share_waiting'], 0)} of shifts"
        elif kind == "place":
            note = (f"window {fmt_window(st['t_min'], st['t_max'])}, "
                    f"on time {fmt_share_words(st['success'])}")
        rows.append([k, kind, st["goal"], f"{st['item']} {st['item_name']}", where,
                     _times(st, "s"), _times(st, "t"), note])
    if rows:
        lines += table(["step", "action", "goal", "item", "at", "start p10 p50 p90",
                        "end p10 p50 p90", ""], rows,
                       right=(0,))
    else:
        lines.append("  nothing to do: the person takes every goal")
    lines += ["", f"For the person: {_count(len(person['goals']), 'goal')} the robot skips"]
    rows = [[g["goal"], f"{g['item']} {g['item_name']}", f"{g['from']} {g['from_name']}",
             f"{g['to']} {g['to_name']}", fmt_window(g["t_min"], g["t_max"]),
             "taken over (x3)" if g.get("taken_over") else ""] for g in person["goals"]]
    if rows:
        lines += table(["goal", "item", "fetch from", "bring to", "window", ""], rows)
    else:
        lines.append("  none: the robot attempts every goal")
    where = [f"scenario {src['scenario']!r}", f"{src['samples']:,} samples, seed {src['seed']}"]
    if src.get("revision") is not None:
        where.append(f"revision {src['revision']}")
    if src.get("choice") is not None:
        where.append(f"Plan {src['choice']}")
    where += [f"fetchwise {src['version']}", src["created_at"]]
    lines += ["", f"cost {fmt_num(cost['total'])} = human {fmt_num(cost['human'])} + robot "
                  f"{fmt_num(cost['robot'])}", "From: " + ", ".join(where)]
    return lines


def _count(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def tool_version() -> str:
    """The installed fetchwise version (package metadata), or 'unknown'."""
    try:
        return importlib.metadata.version("fetchwise")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _stats_lines(result: SolveResult) -> list[str]:
    st = result.stats()
    rows = [["nodes", f"{st['nodes']:,}"],
            ["elapsed", f"{st['elapsed_s']:.3f} s"],
            ["lower bound", fmt_num(st["lower_bound"])],
            ["gap", fmt_pct(st["gap"], 2)]]
    if st.get("first_incumbent_s") is not None:
        rows.append(["first plan after", f"{st['first_incumbent_s']:.3f} s"])
    for key in ("pruned", "dominated"):
        if st.get(key) is not None:
            rows.append([key, f"{st[key]:,}"])
    return ["Search"] + table(["", ""], rows, right=(1,))[2:]


STATUS_TEXT = {
    Status.OPTIMAL: "optimal (proven on the samples)",
    Status.FEASIBLE: "feasible (stopped by a limit; best plan so far)",
    Status.INFEASIBLE: "infeasible (no plan meets the constraints)",
    Status.CANCELLED: "cancelled (best plan so far)",
    Status.UNKNOWN: "unknown (stopped by a limit before any feasible plan was found)",
}


def _solve_text(inst: Instance, result: SolveResult,
                diverse: Sequence[Evaluation] = ()) -> list[str]:
    s = inst.scenario
    status = STATUS_TEXT.get(result.status, result.status.value)
    lines = [f"{s.name}: {len(s.goals)} goals, {inst.n_samples:,} samples, "
             f"seed {s.simulation.seed}",
             f"status: {status}", ""]
    if result.infeasibility is not None:
        lines += _infeasibility_lines(result) + [""]
    if result.best is not None:
        lines += _plan_lines(inst, result.best) + [""]
    if diverse:
        lines += _diverse_brief_lines(inst, result, diverse) + [""]
    lines += _stats_lines(result)
    if result.best is not None:
        lines += [""] + _task_plan_lines(inst, result.best)
    return lines


def _infeasibility_lines(result: SolveResult) -> list[str]:
    inf = result.infeasibility
    if inf is None:
        return []
    fixes = [(x["text"], " ; ".join(HumanInput(**i).typed() for i in x["inputs"]))
             for x in inf.suggestions]
    lines = ["Why no plan exists", f"  {inf.message}"]
    lines += [f"  - {c}" for c in inf.constraints]
    if inf.best_success:
        lines += table(["goal", "best success"],
                       [[g, fmt_prob(p)] for g, p in inf.best_success.items()],
                       right=(1,))
    if fixes:
        lines.append("  Would be feasible with a single input:")
        lines += [f"  - {text} ({typed})" for text, typed in fixes]
    return lines


# ---------------------------------------------------------------------------
# Diverse plans, deadline sensitivity and the review a person decides on


def run_review(inst: Instance, *, workers: Optional[int] = None,
               time_limit: Optional[float] = None, bar: Optional[ProgressBar] = None,
               interrupt: Optional["_Interrupt"] = None) -> Review:
    """The review; with ``interrupt``, Ctrl-C stops it (status cancelled, what
    was found so far)."""
    stop = Cancelled(interrupt.event.is_set) if interrupt is not None else None
    try:
        rv = review(inst, workers=workers, time_limit=time_limit, callbacks=bar, stop=stop)
    finally:
        if bar is not None:
            bar.close()
    return rv


def _fmt_d(x: float) -> str:
    return f"{x:g}" if math.isfinite(x) else "inf"


def _fmt_reduction(x: Optional[float]) -> str:
    return "-" if x is None else f"{x:.1f}%"


def _plan_cell(p: Evaluation, gid: str, mark: bool = False) -> str:
    """A goal in one plan: its place in the attempted order and its success
    (``2. 0.94``), or ``skip``; with ``mark``, a ``!`` after a success whose
    median arrival is after the deadline (and a space after the others)."""
    if gid in p.attempted:
        cell = f"{p.attempted.index(gid) + 1}. {p.success.get(gid, 0.0):.2f}"
    else:
        cell = "skip"
    if mark:
        cell += "!" if gid in p.median_late else " "
    return cell


def _goal_rule(inst: Instance, g: int) -> str:
    if inst.must_attempt[g]:
        return "robot"
    if inst.must_skip[g]:
        return "person"
    if inst.in_payload[g]:
        return "on board"
    return ""


def _side_by_side_lines(inst: Instance, plans: Sequence[Evaluation]) -> list[str]:
    s = inst.scenario
    lead = ["", "window", "min", "rule"]
    headers = lead + [f"Plan {k}" for k in range(1, len(plans) + 1)]
    pad = [""] * (len(lead) - 1)
    rows = [["cost"] + pad + [fmt_num(p.cost) for p in plans],
            ["human part"] + pad + [fmt_num(p.human_cost) for p in plans],
            ["robot part"] + pad + [fmt_num(p.robot_cost) for p in plans]]
    mark = any(p.median_late for p in plans)
    for g, goal in enumerate(s.goals):
        rows.append([goal.id, fmt_window(goal.t_min, goal.t_max),
                     f"{float(inst.min_success[g]):.2f}", _goal_rule(inst, g)]
                    + [_plan_cell(p, goal.id, mark) for p in plans])
    lines = table(headers, rows, right=tuple(range(len(lead), len(headers))))
    if mark:
        lines.append("  " + MEDIAN_LATE_LEGEND)
    best = plans[0]
    if best.attempted:
        lines += ["", "Plan 1, each attempted goal on time (95 % Wilson interval over the "
                      "sampled shifts)"]
        lines += [f"  {on_time_words(best, gid)}" for gid in best.attempted]
    return lines


def _diversity_lines(matrix: Sequence[Sequence[float]], div: Diversity) -> list[str]:
    n = len(matrix)
    lines = [f"Diversity D = {div.order_weight:g} x D1 (order) + "
             f"{div.skip_weight:g} x D2 (skipped goals)"]
    rows = [[f"Plan {i}"] + [_fmt_d(v) for v in row] for i, row in enumerate(matrix, 1)]
    return lines + table(["D"] + [f"Plan {k}" for k in range(1, n + 1)], rows,
                         right=tuple(range(1, n + 1)))


def _band_text(result: SolveResult, n_shown: int, div: Diversity) -> str:
    n = len(result.band)
    best = "the optimum" if result.status == Status.OPTIMAL else "the best plan found"
    return (f"{n} plan{'s' if n != 1 else ''} within {fmt_pct(div.band, 0)} of {best}, "
            f"{n_shown} diverse plan{'s' if n_shown != 1 else ''} shown")


def _diverse_brief_lines(inst: Instance, result: SolveResult,
                         plans: Sequence[Evaluation]) -> list[str]:
    """A line per diverse plan (``fetchwise solve``)."""
    div = inst.scenario.diversity
    first = plans[0]
    rows = []
    for k, p in enumerate(plans, 1):
        extra = "" if k == 1 else _cost_rise(p.cost, first.cost)
        rows.append([k, fmt_num(p.cost), extra,
                     _fmt_d(pairwise([first, p], div)[0][1]),
                     " ".join(p.attempted) or "-", " ".join(p.skipped) or "-"])
    lines = [f"Diverse plans ({_band_text(result, len(plans), div)})"]
    return lines + table(["plan", "cost", "", "D to 1", "attempted, in place order", "skipped"],
                         rows, right=(0, 1, 2, 3))


def _cost_rise(cost: float, first: float) -> str:
    """How much more a plan costs than the first, in percent (``+1.4%``);
    ``same cost`` or ``+<0.1%`` where ``+0.0%`` would print."""
    rise = (cost - first) / first if first else 0.0
    text = fmt_pct(rise)
    if text in ("0.0%", "-0.0%"):
        return "same cost" if is_close(cost, first) else "+<0.1%"
    return ("+" if rise > 0 else "") + text


def _diff_brief(d: PlanDiff) -> str:
    parts = []
    if d.robot_takes:
        parts.append("robot does " + ", ".join(d.robot_takes))
    if d.person_takes:
        parts.append("person does " + ", ".join(d.person_takes))
    if d.order_moves:
        parts.append("new order")
    return "; ".join(parts) or "other pick order"


def _sensitivity_change(inst: Instance, row: Any, base: Optional[Evaluation]) -> str:
    if row.plan is None:
        text = "no plan"
    elif not row.plan_changed:
        text = "same plan"
    elif base is None:
        text = "a plan exists"
    else:
        text = _diff_brief(compare(base, row.plan, inst.goal_ids))
        if row.cost is not None and is_close(row.cost, base.cost):
            text += " (same cost)"
    if row.status not in (Status.OPTIMAL.value, Status.INFEASIBLE.value):
        text += f" (not proven: {row.status})"
    return text


def _sensitivity_lines(inst: Instance, rep: SensitivityReport,
                       base: Optional[Evaluation]) -> list[str]:
    """The paper's Table II, and the goals whose deadline matters most."""
    s = inst.scenario
    goals = {g.id: g for g in s.goals}
    relax = (fmt_mmss(rep.relax_s) if rep.relax_s >= 1 and rep.relax_s == round(rep.relax_s)
             else f"{rep.relax_s:g} s")
    base_proven = all(r.base_proven for r in rep.rows)
    lines = [f"Deadline sensitivity: each deadline {relax} later, solved again "
             f"({'optimum' if base_proven else 'best plan found, not proven'} "
             f"{fmt_num(rep.base_cost)})"]
    rows = [[r.goal, " -> ".join(fmt_mmss_pair(goals[r.goal].t_max, r.relaxed_t_max)),
             fmt_num(r.cost), _fmt_reduction(r.reduction_pct),
             _sensitivity_change(inst, r, base)] for r in rep.rows]
    if rows:
        lines += table(["goal", "deadline", "relaxed optimum", "reduction", "plan"], rows,
                       right=(2, 3))
    else:
        lines.append("  no goal to relax")
    not_relaxed = [g for g in s.constraints.must_skip if g in goals]
    if not_relaxed:
        lines.append("  not relaxed (the person does them, must_skip): " + ", ".join(not_relaxed))
    if rep.base_cost is None:
        opened = [r.goal for r in rep.rows if r.plan is not None]
        lines.append("  a plan exists once the deadline is relaxed of: " + ", ".join(opened)
                     if opened else "  no single relaxed deadline makes a plan possible")
        return lines
    top = [r for r in rep.ranked() if (r.reduction_pct or 0.0) >= 0.05][:3]
    if top:
        lines.append("  a later deadline saves most for: " + ", ".join(
            f"{r.goal} ({_fmt_reduction(r.reduction_pct)})" for r in top))
    else:
        lines.append("  no single later deadline lowers the cost")
    return lines


def _skipped_lines(inst: Instance, rv: Review) -> list[str]:
    best = rv.diverse[0] if rv.diverse else None
    if best is None:
        return []
    lines = ["Why Plan 1 skips goals"]
    if not best.skipped:
        return lines + ["  it skips none: the robot attempts every goal"]
    why = {c.goal: c for c in rv.skipped}
    for gid in best.skipped:
        c = why.get(gid)
        if c is not None:
            lines.append(f"  {gid}: {c.reason}")
            shown = [(d["goal"], f"{d['before']:.2f}", f"{d['after']:.2f}") for d in c.drops]
            shown = [f"{g} {a} -> {b}" for g, a, b in shown if a != b]
            if shown:
                lines.append("      success drops: " + ", ".join(shown))
        elif inst.must_skip[inst.goal_index(gid)]:
            lines.append(f"  {gid}: the person does it (must_skip)")
        else:
            lines.append(f"  {gid}: not examined")
    return lines


def review_lines(inst: Instance, rv: Review, *, full: bool = True) -> list[str]:
    """The report a person decides on; ``full`` adds how each alternative
    differs from Plan 1 and the search statistics."""
    s = inst.scenario
    div = s.diversity
    r = rv.result
    lines = [f"{s.name}: {len(s.goals)} goals, {inst.n_samples:,} samples, "
             f"seed {s.simulation.seed}",
             f"status: {STATUS_TEXT.get(r.status, r.status.value)}", ""]
    if r.infeasibility is not None:
        lines += _infeasibility_lines(r) + [""]
    if rv.diverse:
        first = ("Plan 1 is the optimum" if r.status == Status.OPTIMAL
                 else "Plan 1 is the best plan found, not proven optimal")
        lines.append(f"Plans ({_band_text(r, len(rv.diverse), div)}); {first}")
        lines.append("  per goal: place in the attempted order and success probability, "
                     "or skip (the person does it)")
        lines += _side_by_side_lines(inst, rv.diverse) + [""]
        if len(rv.diverse) > 1:
            lines += _diversity_lines(rv.diversity_matrix, div) + [""]
            if full:
                for k, d in enumerate(rv.diffs[1:], 2):
                    lines.append(f"Plan {k} against Plan 1")
                    lines += [f"  - {line}" for line in d.lines()]
                    lines.append("")
    if rv.sensitivity is not None:
        lines += _sensitivity_lines(inst, rv.sensitivity, r.best) + [""]
    skipped = _skipped_lines(inst, rv)
    if skipped:
        lines += skipped + [""]
    if full:
        st = r.stats()
        lines.append(f"search: {st['nodes']:,} nodes in {st['elapsed_s']:.2f} s; "
                     f"whole review {rv.elapsed_s:.2f} s")
    while lines and lines[-1] == "":
        lines.pop()
    return lines


# ---------------------------------------------------------------------------
# Commands


def solve_document(result: SolveResult, div: Optional[Diversity] = None,
                   diverse: Optional[Sequence[Evaluation]] = None) -> dict[str, Any]:
    """The JSON object of ``fetchwise solve --json`` (docs/cli.md)."""
    if diverse is None:
        diverse = diverse_plans(result, div or Diversity())
    return {
        "status": result.status.value,
        "best": result.best.to_dict() if result.best is not None else None,
        "diverse": [p.to_dict() for p in diverse],
        "band_size": len(result.band),
        "diversity": pairwise(diverse, div or Diversity()),
        "stats": result.stats(),
        "infeasibility": result.infeasibility.to_dict() if result.infeasibility else None,
    }


def cmd_solve(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    scenario = load(args.scenario, samples=args.samples, seed=args.seed)
    inst = build(args.scenario, scenario)
    show = args.progress or (not args.json and err.isatty())
    bar = ProgressBar(err) if show else None
    with _Interrupt() as interrupt:
        try:
            result = solve(inst, time_limit=args.time_limit, node_limit=args.node_limit,
                           stop=Cancelled(interrupt.event.is_set), callbacks=bar,
                           collect_band=True, workers=args.workers)
        finally:
            if bar is not None:
                bar.close()
    diverse = diverse_plans(result, scenario.diversity)
    if args.json:
        print_json(solve_document(result, scenario.diversity, diverse), out)
    else:
        out.write("\n".join(_solve_text(inst, result, diverse)) + "\n")
    return EXIT_INTERRUPTED if interrupt.event.is_set() else EXIT_OK


def _bar(args: argparse.Namespace, err: TextIO) -> Optional[ProgressBar]:
    return ProgressBar(err) if not args.json and err.isatty() else None


def cmd_review(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    scenario = load(args.scenario, samples=args.samples, seed=args.seed)
    inst = build(args.scenario, scenario)
    with _Interrupt() as interrupt:
        rv = run_review(inst, workers=args.workers, time_limit=args.time_limit,
                        bar=_bar(args, err), interrupt=interrupt)
    if args.json:
        print_json(rv.to_dict(), out)
    else:
        out.write("\n".join(review_lines(inst, rv)) + "\n")
    return _interrupted(interrupt, err)


def _interrupted(interrupt: "_Interrupt", err: TextIO) -> int:
    """Exit status after a command that Ctrl-C may have stopped."""
    if not interrupt.event.is_set():
        return EXIT_OK
    err.write("interrupted: printed what was found so far (status cancelled)\n")
    return EXIT_INTERRUPTED


def sensitivity_document(base: SolveResult, rep: SensitivityReport) -> dict[str, Any]:
    """The JSON object of ``fetchwise sensitivity --json`` (docs/cli.md)."""
    return {"status": base.status.value, **rep.to_dict(),
            "best": base.best.to_dict() if base.best is not None else None,
            "infeasibility": base.infeasibility.to_dict() if base.infeasibility else None}


def cmd_sensitivity(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    scenario = load(args.scenario, samples=args.samples, seed=args.seed)
    inst = build(args.scenario, scenario)
    bar = _bar(args, err)
    with _Interrupt() as interrupt:
        stop = Cancelled(interrupt.event.is_set)
        try:
            # with the band, as in review: the same optimum when several tie
            base = solve(inst, time_limit=args.time_limit, stop=stop, collect_band=True,
                         callbacks=bar, workers=args.workers)
            rep = sensitivity(inst, base, workers=args.workers, time_limit=args.time_limit,
                              stop=stop, callbacks=bar)
        finally:
            if bar is not None:
                bar.close()
    if args.json:
        print_json(sensitivity_document(base, rep), out)
        return _interrupted(interrupt, err)
    lines = [f"{scenario.name}: {len(scenario.goals)} goals, {inst.n_samples:,} samples, "
             f"seed {scenario.simulation.seed}",
             f"status: {STATUS_TEXT.get(base.status, base.status.value)}", ""]
    if base.infeasibility is not None:
        lines += _infeasibility_lines(base) + [""]
    lines += _sensitivity_lines(inst, rep, base.best)
    out.write("\n".join(lines) + "\n")
    return _interrupted(interrupt, err)


# ---------------------------------------------------------------------------
# fetchwise refine: the paper's Fig. 4 loop

PROMPT = "refine> "

REFINE_HELP = """\
Inputs (several separated by ';' make one revision, e.g. x2 g3; x3 g4 g6):
  x1 GOAL TIME   a later deadline: the goal's window closes at TIME, in seconds
                 (1500), m:ss (25:00), or +seconds / +m:ss added to the current one
  x2 GOAL...     the robot must attempt the goal(s)
  x3 GOAL...     the robot skips the goal(s): the person takes them over
  x4 GOAL P      minimum probability of success when the robot attempts the goal,
                 P from 0 to 1 (add x2 GOAL to make it attempt it)
Commands:
  undo           back to the constraints before the last input or goto
                 (a new revision)
  goto N         a new revision with the constraints of revision N
  approve [K]    approve Plan K of the current revision (default 1) and finish
  approve N K    approve Plan K of revision N and finish
  show           the full review of the current revision again
  history        the revisions so far
  help           this text
  quit           finish without approving (also end of input)"""


class RefineSession:
    """Reads one line at a time from ``stdin`` and writes the report to
    ``text``: the text layer over a planner.loop.Refinement, which keeps the
    revisions and plans them.  Every input, undo or goto is a new revision,
    planned again on the same world samples (a revision with the constraints
    of one already planned reuses its review: the same constraints on the
    same samples give the same plans).

    When ``stdin`` is the terminal (and so is stdout) lines are read with
    the standard ``readline`` module: line editing and the session's
    history with the arrow keys."""

    def __init__(self, inst: Instance, *, text: TextIO, stdin: Optional[TextIO],
                 workers: Optional[int] = None, time_limit: Optional[float] = None):
        self.inst0 = inst
        self.text = text
        self.stdin = stdin
        self.workers = workers
        self.time_limit = time_limit
        self.loop = Refinement(inst)
        self.echo = stdin is not None and not _isatty(stdin)
        self.interactive = (stdin is not None and stdin is sys.stdin and _isatty(stdin)
                            and _isatty(sys.stdout))
        if self.interactive:
            try:  # line editing and history for input(); not on every platform
                import readline  # noqa: F401
            except ImportError:
                pass

    # -- output

    def say(self, *lines: str) -> None:
        self.text.write("\n".join(lines) + "\n")
        self.text.flush()

    def problems(self, e: ScenarioError) -> None:
        # the messages of inputs and commands lead with what was typed; others
        # (a scenario field made invalid) keep their path
        own = ("input", "inputs", "undo", "goto", "approve")
        self.say(*[f"  error: {p.message if p.path.split('[')[0] in own else p}"
                   for p in e.problems] or [f"  error: {e}"],
                 "  nothing changed; type help for the inputs")

    def read_line(self) -> str:
        """The next line ('' at the end of input)."""
        if self.interactive:
            self.text.flush()
            try:
                return input(PROMPT) + "\n"
            except EOFError:
                return ""
        self.text.write(PROMPT)
        self.text.flush()
        return self.stdin.readline() if self.stdin is not None else ""

    @property
    def history(self) -> History:
        return self.loop.history

    @property
    def current(self) -> Revision:
        return self.loop.current

    @property
    def review(self) -> Review:
        return self.loop.planned(self.current.number)

    def plan(self, rev: Revision) -> Review:
        rv = self.loop.planned(rev.number)
        if rv is not None:
            return rv
        bar = ProgressBar(self.text) if _isatty(self.text) else None
        with _Interrupt() as interrupt:  # Ctrl-C stops the review, then ends the session
            try:
                rv = self.loop.review(rev.number, workers=self.workers,
                                      time_limit=self.time_limit, callbacks=bar,
                                      stop=Cancelled(interrupt.event.is_set))
            finally:
                if bar is not None:
                    bar.close()
        if interrupt.event.is_set():
            raise KeyboardInterrupt
        return rv

    def show(self, *, full: bool = False) -> None:
        inst = self.loop.instance(self.current.number)
        self.say(*review_lines(inst, self.review, full=full))
        if self.review.best is None:
            inf = self.review.result.infeasibility
            hint = (" (each single input listed above makes a plan possible)"
                    if inf is not None and inf.suggestions else "")
            self.say("", f"No plan to approve in this revision: undo, or give another input{hint}.")

    # -- the loop

    def run(self) -> Optional[dict[str, Any]]:
        """The approved document, or None when the person quits."""
        self.say(self.current.describe())
        self.plan(self.current)
        self.show()
        self.say("", "Type an input (x1..x4), undo, goto N, approve [K], show, history, "
                     "help or quit.")
        while True:
            line = self.read_line()
            if not line:
                self.say("", "end of input: no plan approved")
                return None
            line = line.strip()
            if self.echo:
                self.say(line)
            if not line:
                continue
            words = line.split()
            word = words[0].lower()
            if word in ("quit", "exit", "q"):
                self.say("no plan approved")
                return None
            if word in ("help", "?"):
                self.say(REFINE_HELP)
            elif word == "show":
                self.show(full=True)
            elif word == "history":
                self.say(*self.history_lines())
            elif word in ("undo", "goto"):
                self.step(word, words[1:])
            elif word == "approve":
                done = self.approve(words[1:])
                if done is not None:
                    return done
            elif word in KINDS or ";" in line:
                self.step("input", [line])
            else:
                self.say(f"  unknown command {words[0]!r}: inputs are x1, x2, x3, x4; "
                         "commands undo, goto N, approve [K], approve N K, show, history, "
                         "help, quit")

    def step(self, what: str, args: Sequence[str]) -> None:
        """One change: ``input`` (args is the line), ``undo`` or ``goto``
        (args are the words after it); a new revision, re-planned, and what
        changed."""
        before = self.current
        try:
            if what == "undo":
                if args:
                    self.say("  undo takes no arguments")
                    return
                rev = self.loop.change(undo=True)
            elif what == "goto":
                if len(args) != 1 or not args[0].isdigit():
                    self.say(f"  goto takes one revision number, 0 to {before.number}")
                    return
                rev = self.loop.change(goto=int(args[0]))
            else:
                rev = self.loop.change(inputs=parse_command(before.scenario, args[0]))
        except ScenarioError as e:
            self.problems(e)
            return
        self.say(rev.describe(), "planning ...")
        rv = self.plan(rev)
        old = self.loop.planned(before.number).diverse
        new = rv.diverse
        head = f"Best plan, revision {before.number} -> revision {rev.number}"
        if old and new:
            d = compare(old[0], new[0], self.inst0.goal_ids)
            self.say(head, *([f"  - {x}" for x in d.lines()] if not d.same
                             else ["  - unchanged"]))
        elif new:
            self.say(head, "  - a plan exists again", f"  - cost {fmt_num(new[0].cost)}")
        elif old:
            self.say(head, "  - no feasible plan any more (see below)")
        else:
            self.say(head, "  - still no feasible plan")
        self.say("")
        self.show()

    def approve(self, words: Sequence[str]) -> Optional[dict[str, Any]]:
        """``approve`` (Plan 1 of the current revision), ``approve K`` (Plan
        K of the current revision) or ``approve N K`` (Plan K of revision N)."""
        last = self.current.number
        if len(words) > 2 or not all(w.isdigit() for w in words):
            self.say("  approve takes one plan number (approve K), or a revision and a "
                     "plan number (approve N K)")
            return None
        n = int(words[0]) if len(words) == 2 else last
        k = int(words[-1]) if words else 1
        try:
            approved = self.loop.approved(n, k, created_at=utc_timestamp(),
                                          version=tool_version())
        except ScenarioError as e:
            self.say(*[f"  {p.message}" for p in e.problems])
            return None
        plan = self.loop.planned(n).diverse[k - 1]
        self.history.approved = approved
        doc = self.history.to_dict()
        self.say(f"approved Plan {k} of revision {n}: cost {fmt_num(plan.cost)} = human "
                 f"{fmt_num(plan.human_cost)} + robot {fmt_num(plan.robot_cost)}", "")
        self.say(*dispatch_lines(approved["dispatch"]))
        return doc

    def history_lines(self) -> list[str]:
        rows = []
        for rev in self.history.revisions:
            rv = self.loop.planned(rev.number)
            best = rv.diverse[0] if rv is not None and rv.diverse else None
            what = rev.describe().split(": ", 1)[-1]
            rows.append(["*" if rev.number == self.current.number else "", rev.number,
                         "-" if rev.parent is None else rev.parent, what,
                         fmt_num(best.cost) if best else "-",
                         rv.result.status.value if rv is not None else "-"])
        return table(["", "revision", "from", "change", "Plan 1 cost", "status"], rows,
                     right=(1, 2, 4))

    def unapproved(self) -> dict[str, Any]:
        doc = self.history.to_dict()
        doc["approved"] = None
        return doc


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _check_writable(arg: str) -> Path:
    target = Path(arg)
    parent = target.parent if str(target.parent) else Path(".")
    if target.is_dir():
        raise InputError(arg, ["cannot write: it is a directory"])
    if not parent.is_dir():
        raise InputError(arg, [f"cannot write: no such directory {str(parent)!r}"])
    if not os.access(parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
        raise InputError(arg, ["cannot write: permission denied"])
    return target


def cmd_refine(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    target = _check_writable(args.out) if args.out else None
    scenario = load(args.scenario, samples=args.samples, seed=args.seed)
    inst = build(args.scenario, scenario)
    # with --out the conversation is on stdout and the JSON in the file;
    # without, the conversation is on stderr and the JSON on stdout
    text = out if target is not None else err
    session = RefineSession(inst, text=text, stdin=sys.stdin, workers=args.workers,
                            time_limit=args.time_limit)
    status = EXIT_OK
    try:
        doc = session.run()
    except KeyboardInterrupt:
        text.write("\ninterrupted: no plan approved\n")
        doc, status = None, EXIT_INTERRUPTED
    if doc is None:
        doc = session.unapproved()
    if target is None:
        print_json(doc, out)
        return status
    try:
        with target.open("w") as f:
            print_json(doc, f)
    except OSError as e:  # checked before the session, so rare: keep the answer
        InputError(args.out, [f"cannot write: {e.strerror or e}; "
                              "the document follows on stdout"]).report(err)
        print_json(doc, out)
        return EXIT_INPUT
    text.write(f"wrote {target}" + (" (approved plan and revisions)" if doc["approved"]
                                    else " (revisions, no plan approved)") + "\n")
    return status


def cmd_evaluate(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    scenario = load(args.scenario, samples=args.samples, seed=args.seed)
    inst = build(args.scenario, scenario)
    try:
        actions = parse_actions(args.actions)
        ev = evaluate(inst, actions)
    except ScenarioError as e:  # PlanError is a ScenarioError
        raise InputError(args.scenario, _problems(e)) from None
    if args.json:
        print_json(ev.to_dict(with_feasibility=True), out)
        return EXIT_OK
    lines = [f"{scenario.name}: {len(scenario.goals)} goals, {inst.n_samples:,} samples, "
             f"seed {scenario.simulation.seed}",
             f"plan: {'feasible' if ev.feasible else 'not feasible'}", ""]
    lines += _plan_lines(inst, ev) + [""]
    lines.append(f"Violations ({len(ev.violations)})")
    lines += [f"  - {v}" for v in ev.violations] or ["  none"]
    lines += [""] + _task_plan_lines(inst, ev)
    out.write("\n".join(lines) + "\n")
    return EXIT_OK


def cmd_samples(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    scenario = load(args.scenario, samples=args.samples, seed=args.seed)
    world = build(args.scenario, scenario).world
    ids = np.array(world.location_ids, dtype=str)
    target = Path(args.out)
    try:
        # an open file, so numpy writes exactly this path (it appends .npz to names)
        with target.open("wb") as f:
            np.savez_compressed(f, location_ids=ids, dist=world.dist, T=world.T)
    except OSError as e:
        raise InputError(args.out, [f"cannot write: {e.strerror or e}"]) from None
    n, _, N = world.T.shape
    out.write(f"wrote {target}: {n} locations, {N:,} samples (seed {scenario.simulation.seed}), "
              f"T {n}x{n}x{N} seconds, dist {n}x{n} metres, "
              f"{fmt_bytes(target.stat().st_size)}\n")
    return EXIT_OK


def cmd_presets(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    names = preset_names()
    if args.name is None:
        rows = [[name, len(load_preset(name).goals), ASSIGNMENTS.get(name, "")]
                for name in names]
        lines = table(["name", "goals", "description"], rows, right=(1,), indent="")
        lines += ["", "fetchwise presets NAME prints one as JSON; a preset name works "
                      "wherever a SCENARIO file is expected."]
        out.write("\n".join(lines) + "\n")
        return EXIT_OK
    if args.name not in names:
        raise InputError("", [f"unknown preset {args.name!r}; the presets are: "
                              + ", ".join(names)])
    print_json(load_preset(args.name).model_dump(mode="json"), out)
    return EXIT_OK


def cmd_schema(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    print_json(scenario_schema(), out)
    return EXIT_OK


# ---------------------------------------------------------------------------
# Argument parsing


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number of seconds")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not at least 1")
    return v


def _add_scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario JSON file, or a preset name (see 'fetchwise presets')")


def _add_simulation(p: argparse.ArgumentParser) -> None:
    p.add_argument("--samples", type=int, metavar="N",
                   help="override simulation.samples (1..100000)")
    p.add_argument("--seed", type=int, metavar="S", help="override simulation.seed")


def _add_workers(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=_positive_int, metavar="K",
                   help="processes for the re-solves (default: one per CPU it may use, at most one "
                        "per re-solve); with 2 or more, from 9 to 15 goals the local search runs "
                        "in a second process beside the branch and bound, from 16 goals a second "
                        "local search beside the first")


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fetchwise",
        description="Fetchwise: goal assignment for a mobile manipulator, "
                    "planned exactly on sampled congestion.",
        epilog="Exit status: 0 success (an infeasible problem is an answer too), "
               "2 invalid input or usage, 130 interrupted.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("solve", help="find the least-cost feasible plan",
                       description="Find the least-cost feasible plan on the world samples.")
    _add_scenario(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_simulation(p)
    p.add_argument("--time-limit", type=_positive_float, metavar="SECONDS",
                   help="stop early and report the best plan so far")
    p.add_argument("--node-limit", type=_positive_int, metavar="N",
                   help="stop after this many search nodes")
    p.add_argument("--progress", action="store_true",
                   help="draw the progress bar on stderr even when it is not a terminal "
                        "(or with --json)")
    p.add_argument("--workers", type=_positive_int, metavar="K",
                   help="processes for the solve (default: one per CPU it may use); with 2 or more, "
                        "from 9 to 15 goals the local search runs in a second process beside the "
                        "branch and bound, from 16 goals a second local search beside the first")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("review", help="diverse plans, sensitivity and skipped goals",
                       description="The report a person decides on: the diverse plans of "
                                   "the near-optimal band side by side, how each differs "
                                   "from the optimum, the deadline sensitivity table and "
                                   "why the skipped goals are skipped.")
    _add_scenario(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_simulation(p)
    _add_workers(p)
    p.add_argument("--time-limit", type=_positive_float, metavar="SECONDS",
                   help="limit each solve of the review")
    p.set_defaults(func=cmd_review)

    p = sub.add_parser("sensitivity", help="deadline sensitivity table (paper Table II)",
                       description="Relax each goal's deadline (every goal not in "
                                   "must_skip) by sensitivity.relax_s and solve again on the "
                                   "same samples: the relaxed optimum and the cost reduction.")
    _add_scenario(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_simulation(p)
    _add_workers(p)
    p.add_argument("--time-limit", type=_positive_float, metavar="SECONDS",
                   help="limit each solve")
    p.set_defaults(func=cmd_sensitivity)

    p = sub.add_parser("refine", help="refine the plan with inputs x1..x4, then approve one",
                       description=textwrap.fill(
                           "The refinement loop (paper Fig. 4): shows the review, reads "
                           "inputs and commands from standard input one line at a time, "
                           "re-plans each revision on the same samples, and ends with "
                           "approve [K] or quit. Prints the approved plan and the revision "
                           "history as JSON: to --out FILE (the conversation on stdout), "
                           "or to stdout (the conversation on stderr).", 78),
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog=REFINE_HELP)
    _add_scenario(p)
    p.add_argument("--out", metavar="FILE", help="write the JSON document to FILE")
    _add_simulation(p)
    _add_workers(p)
    p.add_argument("--time-limit", type=_positive_float, metavar="SECONDS",
                   help="limit each solve of each review")
    p.set_defaults(func=cmd_refine)

    p = sub.add_parser("evaluate", help="evaluate a given plan",
                       description="Evaluate one plan (a list of actions) on the world samples.")
    _add_scenario(p)
    p.add_argument("--actions", required=True, metavar="ACTIONS",
                   help="comma-separated pick:GOAL and place:GOAL, "
                        "e.g. pick:g1,pick:g2,place:g2,place:g1 ('' is the empty plan)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_simulation(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("samples", help="write the leg-time bank T to an .npz file",
                       description="Write location_ids, dist (n x n metres) and "
                                   "T (n x n x N seconds): the bank the planner evaluates on.")
    _add_scenario(p)
    p.add_argument("--out", required=True, metavar="FILE.npz", help="output file")
    _add_simulation(p)
    p.set_defaults(func=cmd_samples)

    p = sub.add_parser("presets", help="list the shipped scenarios, or print one",
                       description="List the shipped scenarios, or print one as JSON "
                                   "(validated, with every default filled in).")
    p.add_argument("name", nargs="?", metavar="NAME")
    p.set_defaults(func=cmd_presets)

    p = sub.add_parser("schema", help="print the scenario JSON Schema",
                       description="Print the JSON Schema of a scenario document.")
    p.set_defaults(func=cmd_schema)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = make_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # usage errors (2) and --help (0)
        return e.code if isinstance(e.code, int) else (0 if e.code is None else EXIT_INPUT)
    out, err = sys.stdout, sys.stderr
    try:
        return args.func(args, out, err)
    except InputError as e:
        e.report(err)
        return EXIT_INPUT
    except KeyboardInterrupt:  # Ctrl-C outside the search (a solve stops cleanly)
        err.write("interrupted\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. piped into head
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - silence the flush at exit
        except OSError:
            pass
        return EXIT_OK


if __name__ == "__main__":
    raise SystemExit(main())
