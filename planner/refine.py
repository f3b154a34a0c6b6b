"""The four human inputs (paper Table I; docs/model.md, section 9) and the refinement
history.

Each input is a pure function from a scenario's constraints to new ones:

=====  ==================================  =====================================
x1     a later deadline for a goal         ``t_max(g) = t2`` (t2 >= t_min)
x2     the robot must attempt a goal       g into must_attempt (out of must_skip)
x3     the robot skips a goal, the         g into must_skip (out of must_attempt):
       person takes it over                the paper's skip set
x4     a goal's minimum success when the   ``min_success(g) = delta`` in [0, 1];
       robot attempts it                   add x2 to make the robot attempt it
=====  ==================================  =====================================

A batch of inputs makes one revision.  Revisions are never overwritten:
undoing, and going back to an earlier revision (goto), make new revisions
too.  Problems with inputs read as the person typed them
(``x1 g4 1:00: 1:00 is before the window opens at 10:50``), with the path of
the field (``inputs[0].t_max``) for callers that send JSON.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Literal, Optional, Sequence

from pydantic import BaseModel, ConfigDict, Field

from .scenario import (MAX_DEADLINE_S, Constraints, Deadline, Goal, Id, Problem, Scenario,
                       ScenarioError, Share)

KINDS = {
    "x1": "a later deadline: the goal's window closes at TIME (its t_max)",
    "x2": "the robot must attempt the goal (it goes into must_attempt)",
    "x3": "the robot skips this goal, the person takes it over (it goes into must_skip)",
    "x4": ("minimum probability of success when the robot attempts the goal "
           "(add x2 GOAL to make it attempt it)"),
}


class HumanInput(BaseModel):
    """One input: ``kind`` x1..x4, the goal, and its value where it has one
    (``t_max`` in seconds for x1, ``min_success`` for x4).  Strict like the
    scenario: numbers are numbers (no string, no bool), within their ranges."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    kind: Literal["x1", "x2", "x3", "x4"] = Field(
        description="x1: a later deadline (t_max); x2: the robot must attempt the goal; x3: the "
                    "robot skips the goal, the person takes it over; x4: the goal's minimum "
                    "success when the robot attempts it (min_success)")
    goal: Id = Field(description="id of the goal the input is about")
    t_max: Optional[Deadline] = Field(
        None, description="x1 only: the goal's new deadline, seconds from the start of the shift "
                          f"(t_min <= t_max <= {MAX_DEADLINE_S:,.0f})")
    min_success: Optional[Share] = Field(
        None, description="x4 only: the least success share P(g) (0..1) of the goal when the "
                          "robot attempts it")

    def describe(self) -> str:
        if self.kind == "x1":
            return f"x1({self.goal}, t_max {fmt_mmss(self.t_max)})"
        if self.kind == "x4":
            return f"x4({self.goal}, min success {self.min_success:g})"
        return f"{self.kind}({self.goal})"

    def typed(self) -> str:
        """The input as it is typed at the ``refine>`` prompt (``x1 g4 28:29``)."""
        value = {"x1": self.t_max, "x4": self.min_success}.get(self.kind)
        if value is None:
            return f"{self.kind} {self.goal}"
        if self.kind == "x4":
            return f"x4 {self.goal} {_num(value)}"
        # m:ss for whole seconds; else the seconds, so that typing it back
        # gives this very deadline
        exact = fmt_mmss(value) if float(value).is_integer() else f"{value:.3f}".rstrip("0")
        return f"x1 {self.goal} {exact}"


def relax_deadline(goal: str, t_max: float) -> HumanInput:
    return HumanInput(kind="x1", goal=goal, t_max=t_max)


def require(goal: str) -> HumanInput:
    return HumanInput(kind="x2", goal=goal)


def allow_skip(goal: str) -> HumanInput:
    return HumanInput(kind="x3", goal=goal)


def set_min_success(goal: str, delta: float) -> HumanInput:
    return HumanInput(kind="x4", goal=goal, min_success=delta)


def fmt_mmss(seconds: Optional[float]) -> str:
    """Seconds as minutes:seconds, rounded to the second (750 -> '12:30')."""
    if seconds is None or not math.isfinite(seconds):
        return "-"
    s = int(round(seconds))
    sign = "-" if s < 0 else ""
    m, s = divmod(abs(s), 60)
    return f"{sign}{m}:{s:02d}"


def check_inputs(scenario: Scenario, inputs: Sequence[HumanInput],
                 typed: Optional[Sequence[str]] = None) -> list[Problem]:
    """Every problem with a batch of inputs.  Each Problem's path names the
    field (``inputs[0].t_max``); its message starts with the input as typed
    (``typed[k]``, else the input written as one would type it) and reads in
    the review table's terms: times in m:ss, the window, the goals known."""
    out: list[Problem] = []
    goals = {g.id: g for g in scenario.goals}
    payload_goal = {g.id for g in scenario.goals if g.item in scenario.robot.payload}
    forced: dict[str, dict[str, str]] = {}
    for k, inp in enumerate(inputs):
        where = f"inputs[{k}]"
        said = typed[k] if typed is not None else inp.typed()

        def bad(fld: str, text: str) -> None:
            out.append(Problem(f"{where}{fld}", f"{said}: {text}"))

        g = goals.get(inp.goal)
        if g is None:
            bad(".goal", f"unknown goal {inp.goal!r}; the goals are " + ", ".join(goals))
            continue
        if inp.t_max is not None and inp.kind != "x1":
            bad(".t_max", f"{inp.kind} takes no deadline (t_max {_num(inp.t_max)}): "
                          "only x1 sets one")
        if inp.min_success is not None and inp.kind != "x4":
            bad(".min_success", f"{inp.kind} takes no probability (min_success "
                                f"{_num(inp.min_success)}): only x4 sets one")
        if inp.kind == "x1":
            if inp.t_max is None:
                bad(".t_max", f"x1 needs the new deadline of {inp.goal} (t_max, seconds)")
            elif inp.t_max < g.t_min:
                shown, opens = fmt_mmss_pair(inp.t_max, g.t_min)
                bad(".t_max", f"{shown} is before the window opens at {opens}")
            elif inp.t_max > MAX_DEADLINE_S:
                shown, latest = fmt_mmss_pair(inp.t_max, MAX_DEADLINE_S)
                bad(".t_max", f"{shown} is after the latest deadline allowed, {latest}")
        elif inp.kind == "x4":
            if inp.min_success is None:
                bad(".min_success", f"x4 needs the minimum success of {inp.goal} (0 to 1)")
            elif not 0.0 <= inp.min_success <= 1.0:
                bad(".min_success", f"{_num(inp.min_success)} is not a probability (0 to 1)")
        else:
            forced.setdefault(inp.goal, {})[inp.kind] = said
            if inp.kind == "x3" and inp.goal in payload_goal:
                bad(".goal", f"{inp.goal}'s item {g.item!r} is already on the robot: "
                             "the robot has to deliver it, the person cannot take it over")
    for gid, kinds in forced.items():
        if set(kinds) == {"x2", "x3"}:
            out.append(Problem("inputs", f"{kinds['x2']}; {kinds['x3']}: {gid} is forced "
                                         "both ways (x2: the robot must attempt it, "
                                         "x3: the person takes it over)"))
    return out


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:g}"


def fmt_mmss_pair(a: float, b: float) -> tuple[str, str]:
    """Two times in m:ss, with tenths of seconds when m:ss would print them
    the same."""
    sa, sb = fmt_mmss(a), fmt_mmss(b)
    if sa == sb:
        return f"{a:.1f} s", f"{b:.1f} s"
    return sa, sb


def apply_inputs(scenario: Scenario, inputs: Sequence[HumanInput]) -> Scenario:
    """The scenario with the inputs applied in order (validated); the input
    scenario is not changed."""
    problems = check_inputs(scenario, inputs)
    if not inputs:
        problems.append(Problem("inputs", "no input given"))
    if problems:
        raise ScenarioError(problems)
    goals = {g.id: g for g in scenario.goals}
    must = list(scenario.constraints.must_attempt)
    skip = list(scenario.constraints.must_skip)
    for inp in inputs:
        if inp.kind == "x1":
            goals[inp.goal] = goals[inp.goal].model_copy(update={"t_max": float(inp.t_max)})
        elif inp.kind == "x4":
            goals[inp.goal] = goals[inp.goal].model_copy(update={"min_success": float(inp.min_success)})
        elif inp.kind == "x2":
            skip = [g for g in skip if g != inp.goal]
            if inp.goal not in must:
                must.append(inp.goal)
        else:
            must = [g for g in must if g != inp.goal]
            if inp.goal not in skip:
                skip.append(inp.goal)
    # check_inputs has checked every rule an input can break (the goal exists,
    # the deadline's range and t_min, the share's range, x3 on a payload goal,
    # a goal forced both ways), and the floor, the robot and the items do not
    # change: the changed goals are validated on their own, and the whole
    # scenario (floor grid, reachability, the bank's size: costly on a large
    # floor) is not checked again.  So a revision, and the replay of a stored
    # history, cost the same on any floor.
    changed = {inp.goal for inp in inputs if inp.kind in ("x1", "x4")}
    for gid in changed:
        goals[gid] = Goal.model_validate(goals[gid].model_dump())
    cons = Constraints.model_validate({"must_attempt": must, "must_skip": skip})
    return scenario.model_copy(update={
        "goals": tuple(goals[g.id] for g in scenario.goals), "constraints": cons})


def apply_input(scenario: Scenario, inp: HumanInput) -> Scenario:
    return apply_inputs(scenario, [inp])


# ---------------------------------------------------------------------------
# Commands typed by a person (the command-line loop)

_TIME = re.compile(r"^(\+)?(\d+(?:\.\d+)?)(?::(\d{1,2}))?$")


def parse_time(text: str, current: float) -> float:
    """``1500`` (seconds), ``25:00`` (minutes:seconds), ``+300`` or ``+5:00``
    (added to the current deadline)."""
    m = _TIME.match(text.strip())
    if not m:
        raise ValueError(f"{text} is not a time (seconds, m:ss, +seconds or +m:ss)")
    rel, a, b = m.groups()
    if b is not None and (int(b) >= 60 or "." in a):
        raise ValueError(f"{text} is not a time: m:ss takes whole minutes and 0 to 59 seconds")
    value = float(a) * 60 + int(b) if b is not None else float(a)
    if not math.isfinite(value + current):
        raise ValueError(f"{text} is too far off to be a time")
    return current + value if rel else value


def parse_command(scenario: Scenario, line: str) -> list[HumanInput]:
    """``x1 g3 25:00``, ``x2 g3``, ``x3 g4 g6``, ``x4 g3 0.9``; several
    separated by ``;`` make one revision.  The inputs are checked against
    ``scenario`` (check_inputs), each problem led by the part of the line it
    is about.  The inputs are made unchecked first (``model_construct``), so
    that a value HumanInput would refuse (a deadline past MAX_DEADLINE_S, a
    probability of 2) is reported by check_inputs in the table's terms."""
    out: list[HumanInput] = []
    typed: list[str] = []
    goals = {g.id: g for g in scenario.goals}
    for part in [p.strip() for p in line.split(";") if p.strip()]:
        words = part.split()
        said = " ".join(words)
        kind = words[0].lower()
        args = words[1:]
        if kind not in KINDS:
            raise ScenarioError([Problem("input", f"{said}: unknown input {words[0]!r}; "
                                                  "the inputs are x1, x2, x3 and x4")])
        if kind in ("x2", "x3"):
            if not args:
                raise ScenarioError([Problem("input", f"{said}: {kind} needs at least one "
                                                      f"goal, e.g. {kind} g3")])
            out += [HumanInput.model_construct(kind=kind, goal=g) for g in args]
            typed += [f"{kind} {g}" for g in args]
            continue
        if len(args) != 2:
            what = "a goal and a deadline" if kind == "x1" else "a goal and a probability"
            raise ScenarioError([Problem("input", f"{said}: {kind} needs {what}, e.g. "
                                         + ("x1 g3 25:00" if kind == "x1" else "x4 g3 0.9"))])
        gid, value = args
        try:
            if kind == "x1":
                cur = goals[gid].t_max if gid in goals else 0.0
                out.append(HumanInput.model_construct(kind="x1", goal=gid,
                                                      t_max=parse_time(value, cur)))
            else:
                p = float(value)
                if not math.isfinite(p):
                    raise ValueError(value)
                out.append(HumanInput.model_construct(kind="x4", goal=gid, min_success=p))
        except ValueError as e:
            text = str(e) if kind == "x1" else f"{value} is not a probability (0 to 1)"
            raise ScenarioError([Problem("input", f"{said}: {text}")]) from None
        typed.append(said)
    if not out:
        raise ScenarioError([Problem("input", "no input given")])
    problems = check_inputs(scenario, out, typed)
    if problems:
        raise ScenarioError(problems)
    # check_inputs covers every rule of HumanInput: this validation passes
    return [HumanInput(**i.model_dump(exclude_none=True)) for i in out]


# ---------------------------------------------------------------------------
# The refinement history


@dataclass(frozen=True)
class Revision:
    number: int  # 0 is the scenario as given
    scenario: Scenario
    inputs: tuple[HumanInput, ...] = ()
    parent: Optional[int] = None  # the revision the inputs were applied to
    undo_of: Optional[int] = None  # set when this revision undoes that one
    goto_of: Optional[int] = None  # set when this revision goes back to that one's constraints

    def describe(self) -> str:
        if self.number == 0:
            return "revision 0: as given"
        if self.undo_of is not None:
            return f"revision {self.number}: undo revision {self.undo_of}"
        if self.goto_of is not None:
            return f"revision {self.number}: back to revision {self.goto_of}"
        return f"revision {self.number}: " + ", ".join(i.describe() for i in self.inputs)

    def to_dict(self) -> dict[str, Any]:
        return {"number": self.number, "parent": self.parent, "undo_of": self.undo_of,
                "goto_of": self.goto_of,
                "inputs": [i.model_dump(exclude_none=True) for i in self.inputs],
                "description": self.describe(),
                "constraints": self.scenario.constraints.model_dump(mode="json"),
                "goals": [g.model_dump(mode="json") for g in self.scenario.goals]}


@dataclass
class History:
    """Append-only list of revisions; ``current`` is the newest.

    Each change (a batch of inputs, or a goto) pushes a state that ``undo``
    pops: undo returns to the constraints from before the last change still
    in effect, so undo right after ``goto N`` returns to where the goto
    started, and undoing again walks further back from there."""

    revisions: list[Revision] = field(default_factory=list)
    # the states undo walks back through: (revision holding the state, the
    # revision whose inputs or goto made it)
    _stack: list[tuple[int, int]] = field(default_factory=list)
    approved: Optional[dict[str, Any]] = None

    @classmethod
    def start(cls, scenario: Scenario) -> "History":
        return cls([Revision(0, scenario)], [(0, 0)])

    @property
    def current(self) -> Revision:
        return self.revisions[-1]

    def add(self, inputs: Sequence[HumanInput]) -> Revision:
        cur = self.current
        rev = Revision(len(self.revisions), apply_inputs(cur.scenario, inputs), tuple(inputs),
                       parent=cur.number)
        self.revisions.append(rev)
        self._stack.append((rev.number, rev.number))
        return rev

    def can_undo(self) -> bool:
        return len(self._stack) > 1

    def undo(self) -> Revision:
        """A new revision with the constraints from before the last input."""
        if not self.can_undo():
            raise ScenarioError([Problem("undo", "nothing to undo: this is the scenario as given")])
        _, undone = self._stack.pop()
        state, origin = self._stack[-1]
        rev = Revision(len(self.revisions), self.revisions[state].scenario, (),
                       parent=self.current.number, undo_of=undone)
        self.revisions.append(rev)
        self._stack[-1] = (rev.number, origin)
        return rev

    def goto(self, number: int) -> Revision:
        """A new revision with the constraints of revision ``number``."""
        last = self.current.number
        if not 0 <= number <= last:
            raise ScenarioError([Problem("goto", f"goto {number}: there is no revision {number}; "
                                                 f"the revisions are 0 to {last}")])
        if number == last:
            raise ScenarioError([Problem("goto", f"goto {number}: revision {number} is the "
                                                 "current revision")])
        rev = Revision(last + 1, self.revisions[number].scenario, (), parent=last,
                       goto_of=number)
        self.revisions.append(rev)
        self._stack.append((rev.number, rev.number))
        return rev

    def approve(self, plan: dict[str, Any], *, choice: int = 1,
                revision: Optional[int] = None) -> dict[str, Any]:
        """Record Plan ``choice`` of ``revision`` (default: the current one)."""
        number = self.current.number if revision is None else revision
        if not 0 <= number <= self.current.number:
            raise ScenarioError([Problem("approve", f"there is no revision {number}")])
        self.approved = {"revision": number, "choice": choice, "plan": plan}
        return self.approved

    def to_dict(self) -> dict[str, Any]:
        return {"approved": self.approved, "revisions": [r.to_dict() for r in self.revisions]}
