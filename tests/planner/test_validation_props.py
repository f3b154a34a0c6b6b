"""Every number of the scenario, at any value: a clear error or finite costs.

The numeric fields are found by walking the pydantic models, so a field
added later is covered without touching this file.  For each one, a value is
either rejected with a problem at that field's path (when it is not a number
of the field's kind, or outside the range the field declares, or absurd:
NaN, infinite, at least 1e100 in size), or it gives a scenario on which
evaluating a plan and solving (with a node limit) give finite costs, and on
which the search never reports a false ``infeasible`` (nothing is required,
so skipping every goal is always a feasible plan).
"""

from __future__ import annotations

import copy
import math
import typing
from typing import Any, Iterator

import annotated_types as at
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from planner.plan import Instance, evaluate
from planner.scenario import (
    MAX_TIME_S,
    Scenario,
    ScenarioError,
    format_loc,
    parse_scenario,
    replace_goal,
)
from planner.search import Status, solve

# A small scenario that has at least one of every list (so every model is
# reached) and sets every optional number: 3 x 3 cells of 10 m, the middle one
# blocked, a zone along the south row, two goals.
BASE: dict[str, Any] = {
    "name": "props",
    "floor": {"width_m": 30, "height_m": 30, "cell_m": 10,
              "obstacles": [{"x0": 12, "y0": 12, "x1": 18, "y1": 18}]},
    "zones": [{"id": "z", "x0": 0, "y0": 0, "x1": 30, "y1": 10,
               "v_avg": 0.5, "v_maxdelay": 0.3, "p_congested": 0.5}],
    "locations": [{"id": "S", "x": 5, "y": 5}, {"id": "A", "x": 25, "y": 5},
                  {"id": "B", "x": 25, "y": 25}, {"id": "C", "x": 5, "y": 25}],
    "robot": {"start": "S", "v_max": 1.3, "capacity": 2, "pick_s": 10, "place_s": 10,
              "start_time": 0},
    "items": [{"id": "i1", "location": "A", "available_at": 0},
              {"id": "i2", "location": "C", "available_at": 30}],
    "goals": [{"id": "g1", "item": "i1", "destination": "B", "t_min": 0, "t_max": 400},
              {"id": "g2", "item": "i2", "destination": "B", "t_min": 60, "t_max": 600,
               "importance": 2, "human_effort": 50, "min_success": 0.2}],
    "cost": {}, "simulation": {"samples": 20}, "diversity": {}, "sensitivity": {},
}

PLAN = [("pick", "g1"), ("place", "g1"), ("pick", "g2"), ("place", "g2")]


def _unwrap(ann: Any) -> tuple[Any, bool]:
    """(the plain type, optional?) of an annotation: Optional[Annotated[float, ...]] -> (float, True)."""
    optional = False
    while True:
        origin = typing.get_origin(ann)
        if origin is typing.Annotated:
            ann = typing.get_args(ann)[0]
        elif origin is typing.Union:
            args = [a for a in typing.get_args(ann) if a is not type(None)]
            optional = optional or len(args) < len(typing.get_args(ann))
            ann = args[0]
        else:
            return ann, optional


def _sub_model(ann: Any) -> tuple[Any, bool]:
    """(model, is a list of them) of a field, or (None, False)."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann, False
    if typing.get_origin(ann) is tuple:
        inner = typing.get_args(ann)[0]
        if isinstance(inner, type) and issubclass(inner, BaseModel):
            return inner, True
    return None, False


def all_numeric_fields(model: Any = Scenario, seen: set | None = None) -> set[tuple[str, str]]:
    """(model name, field) of every int or float field of every model, from the classes."""
    seen = set() if seen is None else seen
    out = set()
    if model in seen:
        return out
    seen.add(model)
    for name, info in model.model_fields.items():
        plain, _ = _unwrap(info.annotation)
        if plain in (int, float):
            out.add((model.__name__, name))
        sub, _ = _sub_model(info.annotation)
        if sub is not None:
            out |= all_numeric_fields(sub, seen)
    return out


class NumField(typing.NamedTuple):
    loc: tuple  # ("goals", 1, "t_max")
    model: str
    name: str
    kind: type  # int or float
    optional: bool
    lo: tuple[float, bool] | None  # (bound, inclusive)
    hi: tuple[float, bool] | None

    @property
    def path(self) -> str:
        return format_loc(self.loc)

    def __repr__(self) -> str:  # the test ids
        return self.path


def _bounds(info: Any) -> tuple[Any, Any]:
    lo = hi = None
    for m in info.metadata:
        if isinstance(m, at.Ge):
            lo = (m.ge, True)
        elif isinstance(m, at.Gt):
            lo = (m.gt, False)
        elif isinstance(m, at.Le):
            hi = (m.le, True)
        elif isinstance(m, at.Lt):
            hi = (m.lt, False)
    return lo, hi


def numeric_fields(model: Any = Scenario, node: Any = BASE, loc: tuple = ()) -> Iterator[NumField]:
    """Every numeric field at every place of the BASE document where its model occurs."""
    for name, info in model.model_fields.items():
        plain, optional = _unwrap(info.annotation)
        if plain in (int, float):
            yield NumField(loc + (name,), model.__name__, name, plain, optional, *_bounds(info))
            continue
        sub, many = _sub_model(info.annotation)
        if sub is None:
            continue
        if many:
            for i, el in enumerate(node.get(name, [])):
                yield from numeric_fields(sub, el, loc + (name, i))
        else:
            yield from numeric_fields(sub, node.get(name, {}), loc + (name,))


FIELDS = list(numeric_fields())


def test_the_walk_reaches_every_numeric_field_of_every_model():
    assert {(f.model, f.name) for f in FIELDS} == all_numeric_fields()
    assert len(FIELDS) > 40


def with_value(loc: tuple, value: Any) -> dict[str, Any]:
    doc = copy.deepcopy(BASE)
    node = doc
    for part in loc[:-1]:
        node = node.setdefault(part, {}) if isinstance(part, str) else node[part]
    node[loc[-1]] = value
    return doc


def must_be_rejected(f: NumField, value: Any) -> bool:
    """Independent of the code: what no field of this kind may accept."""
    if isinstance(value, (bool, str)):
        return True
    if value is None:
        return not f.optional
    if isinstance(value, float) and not math.isfinite(value):
        return True
    if abs(value) >= 1e100:
        return True
    if f.kind is int and isinstance(value, float) and not value.is_integer():
        return True
    lo, hi = f.lo, f.hi
    if lo is not None and (value < lo[0] or (value == lo[0] and not lo[1])):
        return True
    if hi is not None and (value > hi[0] or (value == hi[0] and not hi[1])):
        return True
    return False


def check_value(f: NumField, value: Any) -> None:
    try:
        s = parse_scenario(with_value(f.loc, value))
    except ScenarioError as e:
        if must_be_rejected(f, value):
            assert f.path in [p.path for p in e.problems], (value, e.problems)
        return
    assert not must_be_rejected(f, value), f"{f.path} = {value!r} was accepted"
    check_finite(s)


def check_finite(s: Scenario) -> None:
    inst = Instance.build(s)
    assert np_finite(inst.world.T) and np_finite(inst.world.dist) and np_finite(inst.e_h)
    ev = evaluate(inst, PLAN)
    for x in (ev.cost, ev.human_cost, ev.robot_cost):
        assert math.isfinite(x) and x >= 0, ev
    assert math.isclose(ev.cost, ev.human_cost + ev.robot_cost, rel_tol=1e-9, abs_tol=1e-9)
    assert all(0 <= p <= 1 for p in ev.success.values())
    r = solve(inst, node_limit=300, collect_band=True)
    # skipping everything is feasible here: never infeasible, always a plan
    assert r.status in (Status.OPTIMAL, Status.FEASIBLE), r.status
    assert r.best is not None and math.isfinite(r.best.cost) and r.best.cost >= 0
    assert math.isfinite(r.lower_bound) and r.lower_bound <= r.best.cost * (1 + 1e-9) + 1e-9
    assert all(math.isfinite(p.cost) for p in r.band)
    # a deadline of the shift can always be relaxed by relax_s
    for g in s.goals:
        if g.t_max <= MAX_TIME_S:
            replace_goal(s, g.id, t_max=g.t_max + s.sensitivity.relax_s)


def np_finite(a: Any) -> bool:
    import numpy as np

    return bool(np.all(np.isfinite(a)))


EXTREMES = [0, -0.0, -1, -1e-300, 1e-300, 5e-324, 1e-3, 0.5, 1, 2.0, 2.5, 30, 1e6, 1e6 + 1,
            1e7, 1.1e7, 1e9, 1e12, 2**53, 2**63, 1e300, 1.7e308, -1e308,
            math.nan, math.inf, -math.inf, 10**400, "1", True, None]


@pytest.mark.parametrize("f", FIELDS, ids=repr)
def test_extreme_values_of_every_numeric_field(f):
    for value in EXTREMES:
        check_value(f, value)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(f=st.sampled_from(FIELDS),
       value=st.one_of(st.floats(), st.integers(min_value=-2**70, max_value=2**70),
                       st.floats(min_value=-2.0, max_value=2.0),
                       st.sampled_from(EXTREMES)))
def test_any_value_of_any_numeric_field(f, value):
    check_value(f, value)


def test_every_multiplier_and_time_at_its_largest_keeps_costs_finite():
    # a 100 km corridor crawled at 1 mm/s with every weight at its maximum:
    # legs of 1e8 s, d_h^2 of 4e10 m^2 times 1e6^3 -- large but finite
    doc = copy.deepcopy(BASE)
    doc["floor"] = {"width_m": 100000, "height_m": 100, "cell_m": 100}
    doc["zones"] = [{"id": "z", "x0": 0, "y0": 0, "x1": 100000, "y1": 100,
                     "v_avg": 1e-3, "v_maxdelay": 100, "p_congested": 1}]
    doc["locations"] = [{"id": "S", "x": 50, "y": 50}, {"id": "A", "x": 99950, "y": 50},
                        {"id": "B", "x": 50000, "y": 50}, {"id": "C", "x": 150, "y": 50}]
    doc["robot"] = {"start": "S", "v_max": 1e-3, "capacity": 1000, "pick_s": 1e7,
                    "place_s": 1e7, "start_time": 1e7}
    doc["simulation"] = {"samples": 20, "v_min": 1e-3, "seed": 2**53 - 1}
    doc["cost"] = {"A": 1e6, "B": 1e6, "human_coef": 1e6, "robot_coef": 1e6, "min_success": 0}
    doc["diversity"] = {"band": 100, "band_limit": 100000, "count": 100, "order_weight": 1e6,
                        "skip_weight": 1e6, "min_diversity": 0}
    doc["sensitivity"] = {"relax_s": 1e6}
    for it in doc["items"]:
        it["available_at"] = 1e7
    for g in doc["goals"]:
        g.update(t_min=1e7, t_max=1.1e7, importance=1e6)
    doc["goals"][1]["human_effort"] = 1e9
    s = parse_scenario(doc)
    check_finite(s)
    ev = evaluate(Instance.build(s), PLAN)
    # g1's human cost alone: A * I * human_coef * d_h^2, d_h = 2 x 49,900 m
    assert ev.human_cost >= 1e6 * 1e6 * 1e6 * (2 * 49900.0) ** 2 * 0.999
