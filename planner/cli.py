"""The command line: ``fetchwise solve | evaluate | samples | presets | schema``.

The JSON printed with ``--json`` is a contract for other tools (planning
model, section 11): keys may be added, never renamed.

Exit status: 0 on success (an infeasible problem is a successful answer),
2 on invalid input (the validation messages go to stderr, one line per
problem, prefixed by the scenario argument) and on usage errors, 130 when a
solve is interrupted with Ctrl-C (the best plan so far is still printed).

Wherever a SCENARIO is expected, a preset name (``fetchwise presets``) may
be given instead of a file, as long as no file of that name exists.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence, TextIO

import numpy as np

from .plan import Evaluation, Instance, evaluate, parse_actions, task_plan
from .presets import ASSIGNMENTS, load_preset, preset_names
from .scenario import (
    Problem,
    Scenario,
    ScenarioError,
    load_scenario,
    revalidate,
    scenario_schema,
)
from .search import Callbacks, Cancelled, Progress, SolveResult, Status, solve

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
    return "-" if p is None else f"{p:.3f}"


def fmt_mmss(seconds: Optional[float]) -> str:
    """Seconds as minutes:seconds, rounded to the second (750 -> '12:30')."""
    if seconds is None or not math.isfinite(seconds):
        return "-"
    s = int(round(seconds))
    sign = "-" if s < 0 else ""
    m, s = divmod(abs(s), 60)
    return f"{sign}{m}:{s:02d}"


def fmt_window(t_min: float, t_max: float) -> str:
    return f"{fmt_mmss(t_min)}-{fmt_mmss(t_max)}"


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
        gap = p.gap
        done = 0.0 if gap is None else min(1.0, max(0.0, 1.0 - gap))
        full = int(round(done * self.WIDTH))
        bar = "#" * full + "." * (self.WIDTH - full)
        return (f"[{bar}] gap {fmt_pct(gap)}  best {fmt_num(p.incumbent)}  "
                f"bound {fmt_num(p.lower_bound)}  nodes {p.nodes:,}  {p.elapsed_s:.1f} s")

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
        rows.append([k, gid, goal.item, _loc_label(s, items[goal.item].location),
                     _loc_label(s, goal.destination), fmt_window(goal.t_min, goal.t_max),
                     fmt_prob(ev.success.get(gid)), fmt_prob(float(inst.min_success[g])),
                     fmt_num(ev.robot_distance.get(gid), 1)])
    lines.append(f"Attempted goals, in place order ({len(ev.attempted)})")
    if rows:
        lines += table(["#", "goal", "item", "from", "to", "window", "success", "min",
                        "robot m"], rows, right=(0, 6, 7, 8))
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


def _solve_text(inst: Instance, result: SolveResult) -> list[str]:
    s = inst.scenario
    status = STATUS_TEXT.get(result.status, result.status.value)
    lines = [f"{s.name}: {len(s.goals)} goals, {inst.n_samples:,} samples, "
             f"seed {s.simulation.seed}",
             f"status: {status}", ""]
    if result.infeasibility is not None:
        inf = result.infeasibility
        lines += ["Why no plan exists", f"  {inf.message}"]
        lines += [f"  - {c}" for c in inf.constraints]
        if inf.best_success:
            lines += table(["goal", "best success"],
                           [[g, fmt_prob(p)] for g, p in inf.best_success.items()],
                           right=(1,))
        lines.append("")
    if result.best is not None:
        lines += _plan_lines(inst, result.best) + [""]
    lines += _stats_lines(result)
    if result.best is not None:
        lines += [""] + _task_plan_lines(inst, result.best)
    return lines


# ---------------------------------------------------------------------------
# Commands


def solve_document(result: SolveResult) -> dict[str, Any]:
    """The JSON object of ``fetchwise solve --json`` (section 11)."""
    best = result.best.to_dict() if result.best is not None else None
    return {
        "status": result.status.value,
        "best": best,
        "diverse": [best] if best is not None else [],
        "band_size": len(result.band),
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
                           collect_band=False)
        finally:
            if bar is not None:
                bar.close()
    if args.json:
        print_json(solve_document(result), out)
    else:
        out.write("\n".join(_solve_text(inst, result)) + "\n")
    return EXIT_INTERRUPTED if interrupt.event.is_set() else EXIT_OK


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


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fetchwise",
        description="Fetchwise: goal assignment for a mobile manipulator, "
                    "planned exactly on sampled congestion.",
        epilog="Exit status: 0 success (an infeasible problem is an answer too), "
               "2 invalid input or usage, 130 solve interrupted.")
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
    p.set_defaults(func=cmd_solve)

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
