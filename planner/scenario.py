"""The scenario: one JSON document describing a workcell and a goal assignment.

Pydantic models of exactly the shape in the planning model (section 1), with
its defaults.  Every model is frozen; what-if variants are made with
``model_copy(update=...)`` or :func:`replace_goal`, never by mutation.

Invalid input raises :class:`ScenarioError`, which carries one
:class:`Problem` per problem, each naming the field path and the value, e.g.
``goals[2].t_max: 120 is before t_min 300``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)
from pydantic_core import PydanticCustomError

MAX_SAMPLES = 100_000
MAX_CELLS = 1_000_000  # grid cells of a floor
MAX_BANK_BYTES = 4 * 2**30  # the leg-time bank T and its lower bounds, in memory


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class Rect(_Model):
    x0: float
    y0: float
    x1: float
    y1: float

    @model_validator(mode="after")
    def _ordered(self) -> "Rect":
        if self.x1 < self.x0:
            raise ValueError(f"x1 {_num(self.x1)} is less than x0 {_num(self.x0)}")
        if self.y1 < self.y0:
            raise ValueError(f"y1 {_num(self.y1)} is less than y0 {_num(self.y0)}")
        return self


class Floor(_Model):
    width_m: float = Field(100.0, gt=0)
    height_m: float = Field(100.0, gt=0)
    cell_m: float = Field(5.0, gt=0)
    obstacles: tuple[Rect, ...] = ()


class Zone(Rect):
    id: str = Field(min_length=1)
    v_avg: float
    v_maxdelay: float = Field(ge=0)
    p_congested: float = Field(1.0, ge=0, le=1)


class Location(_Model):
    id: str = Field(min_length=1)
    name: str = ""
    x: float
    y: float


class Robot(_Model):
    start: str
    v_max: float = Field(1.3, gt=0)
    capacity: int = Field(2, ge=1)
    pick_s: float = Field(10.0, ge=0)
    place_s: float = Field(10.0, ge=0)
    start_time: float = 0.0
    payload: tuple[str, ...] = ()


class Item(_Model):
    id: str = Field(min_length=1)
    name: str = ""
    location: str
    available_at: float = 0.0


class Goal(_Model):
    id: str = Field(min_length=1)
    item: str
    destination: str
    t_min: float
    t_max: float
    importance: float = Field(1.0, ge=0)
    human_effort: Optional[float] = Field(None, ge=0)
    min_success: Optional[float] = Field(None, ge=0, le=1)


class Constraints(_Model):
    must_attempt: tuple[str, ...] = ()
    must_skip: tuple[str, ...] = ()


class Cost(_Model):
    A: float = Field(1.0, ge=0)
    B: float = Field(0.1, ge=0)
    human_coef: float = Field(0.01, ge=0)
    robot_coef: float = Field(1.0, ge=0)
    min_success: float = Field(0.1, ge=0, le=1)


class Simulation(_Model):
    samples: int = Field(1000, ge=1, le=MAX_SAMPLES)
    seed: int = Field(0, ge=0)
    v_min: float = Field(0.1, gt=0)


class Diversity(_Model):
    band: float = Field(0.25, ge=0)
    band_limit: int = Field(1000, ge=1)
    count: int = Field(3, ge=1)
    order_weight: float = Field(1.0, ge=0)
    skip_weight: float = Field(1.0, ge=0)
    min_diversity: float = Field(1.0, ge=0)


class Sensitivity(_Model):
    relax_s: float = Field(300.0, gt=0)


class Scenario(_Model):
    name: str = "scenario"
    floor: Floor = Floor()
    zones: tuple[Zone, ...] = ()
    locations: tuple[Location, ...] = Field(min_length=1)
    robot: Robot
    items: tuple[Item, ...]
    goals: tuple[Goal, ...]
    constraints: Constraints = Constraints()
    cost: Cost = Cost()
    simulation: Simulation = Simulation()
    diversity: Diversity = Diversity()
    sensitivity: Sensitivity = Sensitivity()

    @model_validator(mode="after")
    def _consistent(self) -> "Scenario":
        problems = check(self)
        if problems:
            raise PydanticCustomError(
                "scenario_invalid",
                "{summary}",
                {"summary": "; ".join(str(p) for p in problems),
                 "problems": [(p.path, p.message) for p in problems]},
            )
        return self

    # Convenience lookups -------------------------------------------------
    def goal(self, goal_id: str) -> Goal:
        for g in self.goals:
            if g.id == goal_id:
                return g
        raise KeyError(goal_id)

    def goal_ids(self) -> list[str]:
        return [g.id for g in self.goals]

    def to_json(self, **kw: Any) -> str:
        return self.model_dump_json(indent=kw.pop("indent", 2), **kw)


# ---------------------------------------------------------------------------
# Problems and errors


@dataclass(frozen=True)
class Problem:
    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message


class ScenarioError(ValueError):
    """An invalid scenario (or an invalid change to one): one Problem each."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


def _num(v: Any) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def format_loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _problems_from_validation_error(err: ValidationError) -> list[Problem]:
    problems: list[Problem] = []
    for e in err.errors():
        if e["type"] == "scenario_invalid":
            for path, msg in e["ctx"]["problems"]:
                problems.append(Problem(path, msg))
            continue
        path = format_loc(e["loc"])
        msg = e["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if e["type"] not in ("missing", "value_error") or "input" not in e:
            inp = e.get("input")
            if e["type"] != "missing" and not isinstance(inp, (dict, list)):
                msg = f"{msg} (got {json.dumps(inp, default=str)})"
        problems.append(Problem(path, msg))
    return problems


def parse_scenario(data: Any) -> Scenario:
    """Validate a decoded JSON document; raise ScenarioError on problems.

    When fields are invalid, the cross-field rules are still checked on a
    copy in which each invalid field that has a default is left out, so one
    pass reports the problems of both kinds."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        problems = _problems_from_validation_error(err)
        more = _cross_field_despite(data, err)
        seen = {p.path for p in problems}
        raise ScenarioError(problems + [p for p in more if p.path not in seen]) from None


def _cross_field_despite(data: Any, err: ValidationError) -> list[Problem]:
    if not isinstance(data, dict) or any(e["type"] == "scenario_invalid" for e in err.errors()):
        return []
    doc = json.loads(json.dumps(data, default=str))
    for e in err.errors():
        loc = e["loc"]
        if not loc or not _drop_if_defaulted(doc, loc):
            return []  # a required field is invalid: the rules that span it cannot be checked
    try:
        Scenario.model_validate(doc)
    except ValidationError as err2:
        out = []
        for e in err2.errors():
            if e["type"] == "scenario_invalid":
                out += [Problem(path, msg) for path, msg in e["ctx"]["problems"]]
        return out
    return []


def _drop_if_defaulted(doc: Any, loc: tuple[Any, ...]) -> bool:
    model: Any = Scenario
    node = doc
    for k, part in enumerate(loc):
        last = k == len(loc) - 1
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                return False
            node = node[part]
            continue
        fields = getattr(model, "model_fields", None)
        if fields is None or part not in fields or not isinstance(node, dict):
            return False
        info = fields[part]
        if last:
            if info.is_required():
                return False
            node.pop(part, None)
            return True
        node = node.get(part)
        ann = info.annotation
        args = getattr(ann, "__args__", ())
        model = args[0] if args and isinstance(args[0], type) else ann
    return False


def load_scenario(path: str | Path) -> Scenario:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError([Problem("", f"cannot read {str(p)!r}: {e.strerror}")]) from None
    except UnicodeDecodeError as e:
        raise ScenarioError([Problem("", f"{p}: not UTF-8 text (byte {e.start})")]) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ScenarioError([Problem("", f"{p}: not valid JSON: {e.msg} at line {e.lineno} column {e.colno}")]) from None
    return parse_scenario(data)


def scenario_schema() -> dict[str, Any]:
    return Scenario.model_json_schema()


# ---------------------------------------------------------------------------
# Cross-field checks


def check(s: Scenario) -> list[Problem]:
    """Every rule that spans fields; an empty list means valid."""
    out: list[Problem] = []
    f = s.floor

    for name, v in (("width_m", f.width_m), ("height_m", f.height_m)):
        k = v / f.cell_m
        if abs(k - round(k)) > 1e-9 or round(k) < 1:
            out.append(Problem(f"floor.{name}",
                               f"{_num(v)} is not a whole multiple of cell_m {_num(f.cell_m)}"))
    grid_ok = not out
    if grid_ok:
        cells = round(f.width_m / f.cell_m) * round(f.height_m / f.cell_m)
        if cells > MAX_CELLS:
            out.append(Problem("floor.cell_m",
                               f"{_num(f.cell_m)} makes {cells:,} cells; at most {MAX_CELLS:,} "
                               "are supported (use larger cells)"))
            grid_ok = False
    bank = 2 * 8 * len(s.locations) ** 2 * s.simulation.samples
    if bank > MAX_BANK_BYTES:
        out.append(Problem("simulation.samples",
                           f"{s.simulation.samples} samples of {len(s.locations)} locations need "
                           f"{bank / 2**30:.1f} GiB of leg times; at most "
                           f"{MAX_BANK_BYTES / 2**30:.0f} GiB are supported"))

    def dupes(kind: str, ids: list[str]) -> set[str]:
        seen: set[str] = set()
        for i, x in enumerate(ids):
            if x in seen:
                out.append(Problem(f"{kind}[{i}].id", f"duplicate id {x!r}"))
            seen.add(x)
        return seen

    loc_ids = dupes("locations", [l.id for l in s.locations])
    item_ids = dupes("items", [i.id for i in s.items])
    goal_ids = dupes("goals", [g.id for g in s.goals])
    dupes("zones", [z.id for z in s.zones])

    for i, z in enumerate(s.zones):
        if not (0 < z.v_avg <= s.robot.v_max):
            out.append(Problem(f"zones[{i}].v_avg",
                               f"{_num(z.v_avg)} is outside (0, v_max {_num(s.robot.v_max)}]"))
    if s.simulation.v_min > s.robot.v_max:
        out.append(Problem("simulation.v_min",
                           f"{_num(s.simulation.v_min)} is above v_max {_num(s.robot.v_max)}"))

    if s.robot.start not in loc_ids:
        out.append(Problem("robot.start", f"unknown location {s.robot.start!r}"))

    items_by_id = {it.id: it for it in s.items}
    for i, it in enumerate(s.items):
        if it.location not in loc_ids:
            out.append(Problem(f"items[{i}].location", f"unknown location {it.location!r}"))

    goal_of_item: dict[str, str] = {}
    for i, g in enumerate(s.goals):
        if g.item not in item_ids:
            out.append(Problem(f"goals[{i}].item", f"unknown item {g.item!r}"))
        elif g.item in goal_of_item:
            out.append(Problem(f"goals[{i}].item",
                               f"item {g.item!r} already has goal {goal_of_item[g.item]!r}"))
        else:
            goal_of_item[g.item] = g.id
        if g.destination not in loc_ids:
            out.append(Problem(f"goals[{i}].destination", f"unknown location {g.destination!r}"))
        if g.t_max < g.t_min:
            out.append(Problem(f"goals[{i}].t_max",
                               f"{_num(g.t_max)} is before t_min {_num(g.t_min)}"))

    pl = s.robot.payload
    seen_pl: set[str] = set()
    for i, it in enumerate(pl):
        if it not in items_by_id:
            out.append(Problem(f"robot.payload[{i}]", f"unknown item {it!r}"))
        elif it in seen_pl:
            out.append(Problem(f"robot.payload[{i}]", f"item {it!r} listed twice"))
        elif it not in goal_of_item:
            out.append(Problem(f"robot.payload[{i}]",
                               f"item {it!r} has no goal: the robot would carry it for nothing"))
        seen_pl.add(it)
    if len(pl) > s.robot.capacity:
        out.append(Problem("robot.payload",
                           f"{len(pl)} items exceed the capacity {s.robot.capacity}"))

    c = s.constraints
    for field in ("must_attempt", "must_skip"):
        for i, gid in enumerate(getattr(c, field)):
            if gid not in goal_ids:
                out.append(Problem(f"constraints.{field}[{i}]", f"unknown goal {gid!r}"))
    for i, gid in enumerate(c.must_skip):
        if gid in c.must_attempt:
            out.append(Problem(f"constraints.must_skip[{i}]",
                               f"goal {gid!r} is also in must_attempt"))
        g = next((g for g in s.goals if g.id == gid), None)
        if g is not None and g.item in seen_pl:
            out.append(Problem(f"constraints.must_skip[{i}]",
                               f"goal {gid!r}: its item {g.item!r} is already on the robot and must be delivered"))

    if grid_ok:
        from .floor import Grid  # local import: floor depends on this module

        grid = Grid(f)
        cells = {}
        for i, loc in enumerate(s.locations):
            if not (0 <= loc.x < f.width_m and 0 <= loc.y < f.height_m):
                out.append(Problem(f"locations[{i}]",
                                   f"({_num(loc.x)}, {_num(loc.y)}) is off the floor "
                                   f"{_num(f.width_m)} x {_num(f.height_m)} m"))
                continue
            cell = grid.cell_of(loc.x, loc.y)
            if grid.blocked[cell]:
                out.append(Problem(f"locations[{i}]",
                                   f"({_num(loc.x)}, {_num(loc.y)}) is in a cell an obstacle blocks"))
                continue
            cells[loc.id] = cell
        if s.robot.start in cells:
            reach = grid.reachable_from(cells[s.robot.start])
            for i, loc in enumerate(s.locations):
                if loc.id in cells and not reach[cells[loc.id]]:
                    out.append(Problem(f"locations[{i}]",
                                       f"{loc.id!r} cannot be reached from the start {s.robot.start!r}"))
    return out


def replace_goal(s: Scenario, goal_id: str, **update: Any) -> Scenario:
    """A copy of the scenario with one goal's fields changed (validated)."""
    goals = [g.model_copy(update=update) if g.id == goal_id else g for g in s.goals]
    return revalidate(s.model_copy(update={"goals": tuple(goals)}))


def revalidate(s: Scenario) -> Scenario:
    """Run every validation rule again on a copy made with model_copy."""
    return parse_scenario(s.model_dump(mode="json"))


def effective_min_success(s: Scenario, g: Goal) -> float:
    return s.cost.min_success if g.min_success is None else g.min_success
