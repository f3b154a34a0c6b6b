"""The scenario: one JSON document describing a workcell and a goal assignment.

Pydantic models of the shape in ``docs/model.md`` (section 1), with its
defaults and ranges.  Every model is frozen; what-if variants are made with
``model_copy(update=...)`` or :func:`replace_goal`, never by mutation.

Every number has a range (the ``MIN_*``/``MAX_*`` constants below) within
which all the planner's arithmetic stays finite; numbers are strict (no
string, no ``true``), ids are printable and trimmed.

Invalid input raises :class:`ScenarioError`, which carries one
:class:`Problem` per problem, each naming the field path and the value, e.g.
``goals[2].t_max: 120 is before t_min 300``.
"""

from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import Annotated, Any, Optional

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    model_validator,
)
from pydantic_core import PydanticCustomError

from .floor import Grid

# ---------------------------------------------------------------------------
# Ranges (docs/model.md, section 1.2).  Together they keep every cost, time
# and distance the planner computes finite (far from overflow).

MAX_SAMPLES = 100_000
MAX_CELLS = 1_000_000  # grid cells of a floor
MAX_BANK_BYTES = 4 * 2**30  # the leg-time bank T and its lower bounds; the shortest-path arrays
MAX_SPEED_DRAWS = 2_000_000_000  # samples x zone cells: the normal draws, ~30 s

MAX_FLOOR_M = 100_000.0  # floor width and height: 100 km; coordinates lie within +-this
MIN_CELL_M = 0.01  # 1 cm
MAX_TIME_S = 1e7  # times and durations of a shift: 115 days
MAX_RELAX_S = 1e6  # sensitivity.relax_s: 11.6 days
MAX_DEADLINE_S = MAX_TIME_S + MAX_RELAX_S  # t_max: any t_max <= MAX_TIME_S can be relaxed
MIN_SPEED_MPS = 1e-3  # 1 mm/s: v_min, and so the slowest cell (1/v <= 1000 s/m)
MAX_SPEED_MPS = 100.0
MAX_CAPACITY = 1_000
MAX_WEIGHT = 1e6  # importance, A, B, human_coef, robot_coef, order/skip weights
MAX_EFFORT = 1e9  # goals[].human_effort, cost units
MAX_DIVERSITY = 1e12  # diversity.min_diversity
MAX_BAND = 100.0  # diversity.band: 10,000 % above the optimum
MAX_BAND_LIMIT = 100_000
MAX_COUNT = 100  # diverse plans shown
MAX_SEED = 2**53 - 1  # the largest integer every JSON reader keeps exact
MAX_ID_CHARS = 100
MAX_NAME_CHARS = 200


def _whole_float_to_int(v: Any) -> Any:
    # JSON Schema's "integer" includes 2.0: accept a whole float, never a
    # string or a bool (those stay as they are and fail the strict check)
    if isinstance(v, float) and v.is_integer():
        return int(v)
    return v


def _check_id(v: str) -> str:
    if not v.strip():
        raise ValueError(f"must not be blank (got {v!r})")
    if v != v.strip():
        raise ValueError(f"must not start or end with whitespace (got {v!r})")
    if not v.isprintable():
        raise ValueError(f"must be printable, without tabs, newlines or control characters (got {v!r})")
    return v


def _check_name(v: str) -> str:
    v = v.strip()
    if not v.isprintable():
        raise ValueError(f"must be printable, without tabs, newlines or control characters (got {v!r})")
    return v


def _plus_zero(v: float) -> float:
    return v + 0.0  # -0.0 becomes 0.0 (numpy refuses a normal scale of -0.0)


Num = Annotated[float, Strict(), AfterValidator(_plus_zero)]  # an int or a float; no string, no bool
Int = Annotated[int, Strict(), BeforeValidator(_whole_float_to_int)]
Id = Annotated[str, Strict(), Field(min_length=1, max_length=MAX_ID_CHARS), AfterValidator(_check_id)]
Ref = Annotated[str, Strict()]  # an id of something else (checked against the ids)
Name = Annotated[str, Strict(), Field(max_length=MAX_NAME_CHARS), AfterValidator(_check_name)]
# (the bounds inside the type, before the validator: inside an Optional the schema says minimum/maximum)
Share = Annotated[float, Strict(), Field(ge=0, le=1), AfterValidator(_plus_zero)]  # 0..1
Deadline = Annotated[float, Strict(), Field(ge=0, le=MAX_DEADLINE_S), AfterValidator(_plus_zero)]  # a t_max, s

_X = dict(ge=-MAX_FLOOR_M, le=MAX_FLOOR_M)  # a coordinate (on the floor: cross-field rule)
_TIME = dict(ge=0, le=MAX_TIME_S)
_WEIGHT = dict(ge=0, le=MAX_WEIGHT)
_SHARE = dict(ge=0, le=1)


def _one_line_description(schema: dict[str, Any], cls: Any) -> None:
    # the docstring is the schema's description: as one line, not as wrapped in the source
    if cls.__doc__:
        schema["description"] = " ".join(cls.__doc__.split())


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False,
                              json_schema_extra=_one_line_description)


class Rect(_Model):
    """An axis-aligned rectangle on the floor, in metres: x grows east from
    the west wall (x = 0), y grows north from the south wall (y = 0).  It
    covers the cells whose centres lie inside it, edges included."""

    x0: Num = Field(description="west edge, metres (x0 <= x1)", **_X)
    y0: Num = Field(description="south edge, metres (y0 <= y1)", **_X)
    x1: Num = Field(description="east edge, metres", **_X)
    y1: Num = Field(description="north edge, metres", **_X)

    @model_validator(mode="after")
    def _ordered(self) -> "Rect":
        if self.x1 < self.x0:
            raise ValueError(f"x1 {_num(self.x1)} is less than x0 {_num(self.x0)}")
        if self.y1 < self.y0:
            raise ValueError(f"y1 {_num(self.y1)} is less than y0 {_num(self.y0)}")
        return self


class Floor(_Model):
    """The floor: a width_m x height_m rectangle of square cells of side
    cell_m.  The robot moves between neighbouring cells (8-connected, no
    corner cutting past a blocked cell) along shortest paths."""

    width_m: Num = Field(100.0, gt=0, le=MAX_FLOOR_M,
                         description="east-west size of the floor, metres; a whole multiple of cell_m")
    height_m: Num = Field(100.0, gt=0, le=MAX_FLOOR_M,
                          description="north-south size of the floor, metres; a whole multiple of cell_m")
    cell_m: Num = Field(5.0, ge=MIN_CELL_M, le=MAX_FLOOR_M,
                        description=f"side of one square grid cell, metres; a floor has at most "
                                    f"{MAX_CELLS:,} cells")
    obstacles: tuple[Rect, ...] = Field(
        (), description="rectangles the robot cannot enter: every cell whose centre lies in one "
                        "is blocked; each lies on the floor (edges included), and one that "
                        "contains no cell centre (a thin pillar) blocks nothing")


class Zone(Rect):
    """A congestion zone: a rectangle whose cells slow the robot down in the
    world samples in which the zone is congested."""

    id: Id = Field(description="unique id of the zone")
    v_avg: Num = Field(gt=0, le=MAX_SPEED_MPS,
                       description="mean robot speed in a congested cell of the zone, m/s "
                                   "(0 < v_avg <= robot.v_max)")
    v_maxdelay: Num = Field(ge=0, le=MAX_SPEED_MPS,
                            description="2 sigma of the speed drop in a congested cell, m/s: the "
                                        "drop is d ~ Normal(v_max - v_avg, v_maxdelay / 2) and the "
                                        "cell's speed clip(v_max - d, v_min, v_max), drawn per cell "
                                        "and world sample")
    p_congested: Num = Field(1.0, **_SHARE,
                             description="share of the world samples (0..1) in which the zone is "
                                         "congested; in the others its cells run at robot.v_max")


class Location(_Model):
    """A place on the floor (a shelf, a station, a machine).  It lies in the
    cell that contains its point, which must be free and reachable from the
    robot's start."""

    id: Id = Field(description="unique id of the location")
    name: Name = Field("", description="label shown to people (optional)")
    x: Num = Field(description="metres east of the west wall: 0 <= x < floor.width_m", **_X)
    y: Num = Field(description="metres north of the south wall: 0 <= y < floor.height_m", **_X)


class Robot(_Model):
    """The mobile robot: where and when it starts, how fast it drives and
    how much it carries."""

    start: Ref = Field(description="id of the location where the robot stands at start_time")
    v_max: Num = Field(1.3, ge=MIN_SPEED_MPS, le=MAX_SPEED_MPS,
                       description="free-flow speed, m/s: the speed in every cell that is not "
                                   "congested")
    capacity: Int = Field(2, ge=1, le=MAX_CAPACITY, description="most items carried at once")
    pick_s: Num = Field(10.0, **_TIME, description="seconds to pick up an item once it is available")
    place_s: Num = Field(10.0, **_TIME, description="seconds to put an item down at its destination")
    start_time: Num = Field(0.0, **_TIME,
                            description="seconds from the start of the shift at which the robot "
                                        "sets off")
    payload: tuple[Ref, ...] = Field(
        (), description="ids of the items already on the robot at start_time; each has a goal, "
                        "and the plan delivers it")


class Item(_Model):
    """An item to be fetched: where it waits and from when."""

    id: Id = Field(description="unique id of the item")
    name: Name = Field("", description="label shown to people (optional)")
    location: Ref = Field(description="id of the location where the item waits")
    available_at: Num = Field(0.0, **_TIME,
                              description="seconds from the start of the shift from which the "
                                          "item can be picked (the robot waits for it)")


class Goal(_Model):
    """A delivery: bring an item to a destination within a time window.  The
    robot attempts it, or skips it and the person does it."""

    id: Id = Field(description="unique id of the goal")
    item: Ref = Field(description="id of the item to deliver (one goal per item)")
    destination: Ref = Field(description="id of the location to deliver it to")
    t_min: Num = Field(**_TIME,
                       description="seconds from the start of the shift at which the window "
                                   "opens: the robot does not put the item down earlier (it waits)")
    t_max: Num = Field(ge=0, le=MAX_DEADLINE_S,
                       description="deadline, seconds from the start of the shift: the goal "
                                   "succeeds in a world sample when its item is put down at or "
                                   f"before t_max (the range leaves room for a deadline of "
                                   f"{MAX_TIME_S:,.0f} s relaxed by sensitivity.relax_s)")
    importance: Num = Field(1.0, **_WEIGHT,
                            description="weight I(g) of the goal in both terms of the cost "
                                        "(dimensionless; 1 is normal)")
    # (the bounds inside the Optional, before the validator: the schema says minimum/maximum)
    human_effort: Optional[Annotated[float, Strict(), Field(ge=0, le=MAX_EFFORT),
                                     AfterValidator(_plus_zero)]] = Field(
        None,
        description="the person's effort e_h(g) for this goal, in cost units; replaces "
                    "cost.human_coef * d_h(g)^2 when given (null: computed from the distance)")
    min_success: Optional[Share] = Field(
        None,
        description="least success share P(g) (0..1) of the goal when the robot attempts it "
                    "(null: cost.min_success)")


class Constraints(_Model):
    """The operator's decisions: goals the robot must do, goals the person
    takes over."""

    must_attempt: tuple[Ref, ...] = Field(
        (), description="ids of the goals the robot must deliver (the paper's input x2)")
    must_skip: tuple[Ref, ...] = Field(
        (), description="ids of the goals the robot skips and the person takes over (the "
                        "paper's input x3)")


class Cost(_Model):
    """The cost of a plan, in cost units (effort units):
    Cost = A * sum over goals I(g) e_h(g) (1 - P(g)) + B * sum over attempted
    goals I(g) e_r(g), with e_h(g) = human_coef * d_h(g)^2 and
    e_r(g) = robot_coef * d_r(g)."""

    A: Num = Field(1.0, **_WEIGHT,
                   description="weight of the person's effort in the cost (dimensionless)")
    B: Num = Field(0.1, **_WEIGHT,
                   description="weight of the robot's effort in the cost (dimensionless)")
    human_coef: Num = Field(0.01, **_WEIGHT,
                            description="cost units per square metre of the person's walking "
                                        "distance: e_h(g) = human_coef * d_h(g)^2, d_h(g) the "
                                        "round trip destination -> item -> destination in metres")
    robot_coef: Num = Field(1.0, **_WEIGHT,
                            description="cost units per metre the robot drives for a goal: "
                                        "e_r(g) = robot_coef * d_r(g), d_r(g) the moves right "
                                        "before the goal's pick and its place, in metres")
    min_success: Num = Field(0.1, **_SHARE,
                             description="least success share P(g) (0..1) of an attempted goal "
                                         "that sets none of its own")


class Simulation(_Model):
    """The world samples: N possible shifts drawn from the congestion model.
    Every plan is evaluated on the same samples."""

    samples: Int = Field(1000, ge=1, le=MAX_SAMPLES, description="number N of world samples")
    seed: Int = Field(0, ge=0, le=MAX_SEED,
                      description="seed of the random numbers: the same seed gives the same "
                                  "samples (at most 2^53 - 1, which every JSON reader keeps exact)")
    v_min: Num = Field(0.1, ge=MIN_SPEED_MPS, le=MAX_SPEED_MPS,
                       description="lowest speed of a congested cell, m/s (at most robot.v_max)")


class Diversity(_Model):
    """The near-optimal band and the diverse plans shown to the operator."""

    band: Num = Field(0.25, ge=0, le=MAX_BAND,
                      description="share above the optimal cost (0.25 = 25 %) within which plans "
                                  "are kept as near-optimal")
    band_limit: Int = Field(1000, ge=1, le=MAX_BAND_LIMIT,
                            description="most plans kept in the band (the cheapest), one per "
                                        "attempted order")
    count: Int = Field(3, ge=1, le=MAX_COUNT, description="most diverse plans shown, the optimum first")
    order_weight: Num = Field(1.0, **_WEIGHT,
                              description="weight w1 of the order distance D1: over the goals "
                                          "attempted in both plans, the sum of the differences "
                                          "of their positions")
    skip_weight: Num = Field(1.0, **_WEIGHT,
                             description="weight w2 of the skip distance D2: the number of goals "
                                         "skipped in one plan but not the other")
    min_diversity: Num = Field(1.0, ge=0, le=MAX_DIVERSITY,
                               description="least diversity D = w1 D1 + w2 D2 from the plans "
                                           "already chosen for another plan to be shown")


class Sensitivity(_Model):
    """The sensitivity analysis: how much the optimal cost falls when one
    goal's deadline is relaxed."""

    relax_s: Num = Field(300.0, gt=0, le=MAX_RELAX_S,
                         description="seconds added to one goal's t_max at a time")


class Scenario(_Model):
    """A workcell (floor, congestion zones, locations, robot, items), a goal
    assignment and the planner's settings.  Units: seconds, metres, m/s; times
    are measured from the start of the shift."""

    name: Name = Field("scenario", description="label of the scenario")
    floor: Floor = Field(Floor(), description="the floor, its grid and its obstacles")
    zones: tuple[Zone, ...] = Field(
        (), description="congestion zones; where they overlap the lowest speed counts")
    locations: tuple[Location, ...] = Field(min_length=1, description="the places on the floor")
    robot: Robot = Field(description="the robot")
    items: tuple[Item, ...] = Field(min_length=1, description="the items to fetch")
    goals: tuple[Goal, ...] = Field(min_length=1, description="the goal assignment: the deliveries")
    constraints: Constraints = Field(Constraints(), description="the operator's decisions")
    cost: Cost = Field(Cost(), description="the cost of a plan")
    simulation: Simulation = Field(Simulation(), description="the world samples")
    diversity: Diversity = Field(Diversity(), description="the near-optimal band and diverse plans")
    sensitivity: Sensitivity = Field(Sensitivity(), description="the sensitivity analysis")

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
    """A number as people write it: 300, 0.1, 1e+308."""
    if isinstance(v, bool):
        return json.dumps(v)
    if isinstance(v, int):
        if abs(v) < 10**16:
            return str(v)
        mant, exp = format(Decimal(v), ".6e").split("e")
        return f"{mant.rstrip('0').rstrip('.')}e{exp}"
    if isinstance(v, float):
        if v.is_integer() and abs(v) < 1e16:
            return str(int(v))
        return repr(v)
    return str(v)


def _shown(v: Any) -> str:
    if isinstance(v, int) and not isinstance(v, bool):
        return _num(v)
    if isinstance(v, float) and math.isfinite(v):
        return _num(v)
    return json.dumps(v, default=str)


def with_value(msg: str, e: Any, max_len: Optional[int] = None) -> str:
    """``msg`` of the pydantic error ``e`` with `` (got value)``, the value
    sent (numbers as written: 1200, not 1200.0; anything else as JSON, cut
    to ``max_len`` characters), unless the field is missing, the value is
    an object or a list, or the message shows it already (or the error
    has no value: some of FastAPI's own).  The command line's messages and
    the API's 422s both say it so."""
    inp = e.get("input")
    if "input" not in e or e.get("type") == "missing" or isinstance(inp, (dict, list, tuple)) \
            or "(got " in msg:
        return msg
    shown = _shown(inp)
    if max_len is not None and len(shown) > max_len:
        shown = shown[:max_len - 3] + "..."
    return f"{msg} (got {shown})"


def format_loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


_SINGULAR = {"goals": "goal", "items": "item", "locations": "location"}

_TYPE_MESSAGES = {
    "float_type": "must be a number",
    "float_parsing": "must be a number",
    "int_type": "must be a whole number",
    "int_parsing": "must be a whole number",
    "int_from_float": "must be a whole number",
    "string_type": "must be a string",
    "finite_number": "must be a finite number",
    "tuple_type": "must be a list",
    "list_type": "must be a list",
    "model_type": "must be an object",
    "model_attributes_type": "must be an object",
    "dict_type": "must be an object",
    "missing": "missing (a required field)",
}


def _field_names_at(loc: tuple[Any, ...]) -> list[str]:
    """The field names of the model that holds the last part of ``loc``."""
    model: Any = Scenario
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        fields = getattr(model, "model_fields", None)
        if fields is None or part not in fields:
            return []
        model = _inner_model(fields[part].annotation)
    return list(getattr(model, "model_fields", {}))


def _inner_model(ann: Any) -> Any:
    """Rect of tuple[Rect, ...], Floor of Floor; None for a plain value."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for a in getattr(ann, "__args__", ()):
        if isinstance(a, type) and issubclass(a, BaseModel):
            return a
    return None


def _message(e: Any) -> str:
    t, loc, ctx = e["type"], e["loc"], e.get("ctx") or {}
    if t == "extra_forbidden":
        names = _field_names_at(loc)
        near = difflib.get_close_matches(str(loc[-1]), names, n=1)
        if near:
            return f"unknown field; did you mean {near[0]!r}?"
        return "unknown field; the fields here are " + ", ".join(names) if names else "unknown field"
    if t == "too_short" and len(loc) == 1 and loc[0] in _SINGULAR:
        return f"at least one {_SINGULAR[loc[0]]} is needed"
    if t == "value_error":
        msg = e["msg"]
        return msg[len("Value error, "):] if msg.startswith("Value error, ") else msg
    bounds = {"greater_than_equal": ("at least", "ge"), "greater_than": ("above", "gt"),
              "less_than_equal": ("at most", "le"), "less_than": ("below", "lt")}
    if t in bounds:
        words, key = bounds[t]
        msg = f"out of range: must be {words} {_num(ctx[key])}"
    elif t == "string_too_short" and ctx.get("min_length") == 1:
        msg = "must not be empty"
    elif t == "string_too_long":
        msg = f"too long: at most {ctx['max_length']} characters"
    elif t in _TYPE_MESSAGES:
        msg = _TYPE_MESSAGES[t]
    else:
        msg = e["msg"]
    return with_value(msg, e)


def _errors(err: ValidationError) -> list[Any]:
    """The errors, without a list's "too short" that only counts the entries
    that failed themselves (pydantic counts the valid ones)."""
    errors = err.errors()
    return [e for e in errors
            if not (e["type"] == "too_short" and e.get("input")
                    and any(len(o["loc"]) > len(e["loc"]) and o["loc"][:len(e["loc"])] == e["loc"]
                            for o in errors))]


def _problems_from_validation_error(err: ValidationError) -> list[Problem]:
    problems: list[Problem] = []
    for e in _errors(err):
        if e["type"] == "scenario_invalid":
            for path, msg in e["ctx"]["problems"]:
                problems.append(Problem(path, msg))
            continue
        problems.append(Problem(format_loc(e["loc"]), _message(e)))
    return problems


def parse_scenario(data: Any) -> Scenario:
    """Validate a decoded JSON document; raise ScenarioError on problems.

    When fields are invalid, the cross-field rules are still checked on a
    copy in which each invalid field that has a default (and each unknown
    field) is left out, so one pass reports the problems of both kinds."""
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
    for e in _errors(err):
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
        if fields is None or not isinstance(node, dict):
            return False
        if part not in fields:  # an unknown field: leaving it out is always safe
            if not last:
                return False
            node.pop(part, None)
            return True
        info = fields[part]
        if last:
            if info.is_required():
                return False
            node.pop(part, None)
            return True
        node = node.get(part)
        model = _inner_model(info.annotation)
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
    except ValueError as e:  # an integer of more than 4300 digits
        raise ScenarioError([Problem("", f"{p}: not valid JSON: {e}")]) from None
    return parse_scenario(data)


def scenario_schema() -> dict[str, Any]:
    return Scenario.model_json_schema()


# ---------------------------------------------------------------------------
# Cross-field checks


def planned_locations(s: Scenario) -> list[Location]:
    """The locations a plan can visit (the robot's start, the items'
    locations, the goals' destinations), in the order of s.locations: the
    ones the world's leg-time bank covers."""
    used = {s.robot.start} | {it.location for it in s.items} | {g.destination for g in s.goals}
    return [l for l in s.locations if l.id in used]


def check(s: Scenario) -> list[Problem]:
    """Every rule that spans fields; an empty list means valid."""
    out: list[Problem] = []
    f = s.floor
    size = f"{_num(f.width_m)} x {_num(f.height_m)} m"

    for name, v in (("width_m", f.width_m), ("height_m", f.height_m)):
        k = v / f.cell_m  # finite: both are in range, cell_m > 0
        if not (math.isfinite(k) and k >= 0.5 and abs(k - round(k)) <= 1e-9 * max(1.0, k)):
            out.append(Problem(f"floor.{name}",
                               f"{_num(v)} is not a whole multiple of cell_m {_num(f.cell_m)}"))
    grid_ok = not out
    if grid_ok:
        cells = round(f.width_m / f.cell_m) * round(f.height_m / f.cell_m)
        if cells > MAX_CELLS:
            out.append(Problem("floor.cell_m",
                               f"{_num(f.cell_m)} makes {cells:,} cells of the {size} floor; at "
                               f"most {MAX_CELLS:,} are supported (use larger cells)"))
            grid_ok = False
    planned = planned_locations(s)
    n_loc = len({l.id for l in planned})
    bank = 2 * 8 * n_loc ** 2 * s.simulation.samples
    if bank > MAX_BANK_BYTES:
        out.append(Problem("simulation.samples",
                           f"{s.simulation.samples} samples of the {n_loc} locations a plan can "
                           f"visit need {bank / 2**30:.1f} GiB of leg times; at most "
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
                               f"{_num(z.v_avg)} is outside (0, robot.v_max {_num(s.robot.v_max)}]"))
    if s.simulation.v_min > s.robot.v_max:
        out.append(Problem("simulation.v_min",
                           f"{_num(s.simulation.v_min)} is above robot.v_max {_num(s.robot.v_max)}"))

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

    rects = [(f"floor.obstacles[{i}]", r) for i, r in enumerate(f.obstacles)]
    rects += [(f"zones[{i}]", z) for i, z in enumerate(s.zones)]
    for path, r in rects:
        where = f"({_num(r.x0)}, {_num(r.y0)})-({_num(r.x1)}, {_num(r.y1)})"
        if r.x0 > f.width_m or r.y0 > f.height_m or r.x1 < 0 or r.y1 < 0:
            out.append(Problem(path, f"{where} lies wholly off the floor {size}: it covers nothing"))
        else:
            past = [f"{k} {_num(v)} < 0" for k, v in (("x0", r.x0), ("y0", r.y0)) if v < 0]
            past += [f"{k} {_num(v)} > {dim} {_num(lim)}"
                     for k, v, dim, lim in (("x1", r.x1, "width_m", f.width_m),
                                            ("y1", r.y1, "height_m", f.height_m)) if v > lim]
            if past:
                out.append(Problem(path, f"{where} reaches past the floor {size} "
                                         f"({', '.join(past)})"))

    if grid_ok:
        grid = Grid(f)
        n_grid = grid.nx * grid.ny
        zone_cells = sum(grid.cells_in(z).size for z in s.zones)
        draws = s.simulation.samples * zone_cells
        if draws > MAX_SPEED_DRAWS:
            out.append(Problem("simulation.samples",
                               f"{s.simulation.samples:,} samples x {zone_cells:,} zone cells need "
                               f"{draws:,} random draws; at most {MAX_SPEED_DRAWS:,} are supported "
                               f"(use fewer samples, larger cells or smaller zones)"))
        cells = {}
        for i, loc in enumerate(s.locations):
            if not (0 <= loc.x < f.width_m and 0 <= loc.y < f.height_m):
                out.append(Problem(f"locations[{i}]",
                                   f"({_num(loc.x)}, {_num(loc.y)}) is off the floor {size}"))
                continue
            cell = grid.cell_of(loc.x, loc.y)
            if grid.blocked[cell]:
                out.append(Problem(f"locations[{i}]",
                                   f"({_num(loc.x)}, {_num(loc.y)}) is in a cell an obstacle blocks"))
                continue
            cells[loc.id] = cell
        # scipy's Dijkstra from each distinct cell of the planned locations:
        # distances (float64) and predecessors (int32) over the whole grid
        sources = len({cells[l.id] for l in planned if l.id in cells})
        paths_bytes = 12 * sources * n_grid
        if paths_bytes > MAX_BANK_BYTES:
            out.append(Problem("floor.cell_m",
                               f"{_num(f.cell_m)} makes {n_grid:,} cells of the {size} floor; the "
                               f"shortest paths from the {sources:,} cells of the locations a plan "
                               f"can visit need {paths_bytes / 2**30:.1f} GiB; at most "
                               f"{MAX_BANK_BYTES / 2**30:.0f} GiB are supported (use larger cells)"))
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
