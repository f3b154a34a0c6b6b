"""Small scenario documents for the planner tests.

Helpers are fixtures (factories), so test modules need no imports from here.

``make_doc`` builds a 30 x 30 m floor with 10 m cells (a 3 x 3 grid, cell
centres at 5, 15 and 25 m), three locations and one goal:

    S (5, 5) start      A (25, 5) item i1      B (25, 25) destination of g1

``corridor_doc`` builds a straight 50 x 10 m corridor of five 10 m cells with
v_max 2 m/s, where distances and free-flow times are easy to do by hand:

    S (5, 5) start      A (25, 5) item i1      B (45, 5) destination of g1
    dist S-A = A-B = 20 m (10 s), S-B = 40 m (20 s)
"""

from __future__ import annotations

import copy
from typing import Any, Callable

import pytest

from planner.scenario import Problem, Scenario, ScenarioError, parse_scenario

_BASE: dict[str, Any] = {
    "name": "tiny",
    "floor": {"width_m": 30, "height_m": 30, "cell_m": 10, "obstacles": []},
    "locations": [
        {"id": "S", "name": "start", "x": 5, "y": 5},
        {"id": "A", "name": "shelf", "x": 25, "y": 5},
        {"id": "B", "name": "bench", "x": 25, "y": 25},
    ],
    "robot": {"start": "S"},
    "items": [{"id": "i1", "location": "A"}],
    "goals": [{"id": "g1", "item": "i1", "destination": "B", "t_min": 0, "t_max": 1000}],
    "simulation": {"samples": 16},
}

_CORRIDOR: dict[str, Any] = {
    "name": "corridor",
    "floor": {"width_m": 50, "height_m": 10, "cell_m": 10},
    "locations": [
        {"id": "S", "x": 5, "y": 5},
        {"id": "A", "x": 25, "y": 5},
        {"id": "B", "x": 45, "y": 5},
    ],
    "robot": {"start": "S", "v_max": 2.0, "capacity": 2, "pick_s": 10, "place_s": 10},
    "items": [{"id": "i1", "location": "A"}],
    "goals": [{"id": "g1", "item": "i1", "destination": "B", "t_min": 0, "t_max": 1000}],
    "cost": {"min_success": 0.0},
    "simulation": {"samples": 8},
}


def _merge(base: dict[str, Any], parts: dict[str, Any]) -> dict[str, Any]:
    """A deep copy of base with whole top-level parts replaced."""
    doc = copy.deepcopy(base)
    for k, v in parts.items():
        doc[k] = copy.deepcopy(v)
    return doc


@pytest.fixture
def make_doc() -> Callable[..., dict[str, Any]]:
    """make_doc(**parts): the tiny 3 x 3 document with top-level parts replaced."""
    return lambda **parts: _merge(_BASE, parts)


@pytest.fixture
def corridor_doc() -> Callable[..., dict[str, Any]]:
    """corridor_doc(**parts): the 5-cell corridor with top-level parts replaced."""
    return lambda **parts: _merge(_CORRIDOR, parts)


@pytest.fixture
def problems_of() -> Callable[[dict[str, Any]], list[Problem]]:
    """problems_of(doc): the Problems of a document that must be rejected."""

    def f(doc: dict[str, Any]) -> list[Problem]:
        with pytest.raises(ScenarioError) as info:
            parse_scenario(doc)
        return info.value.problems

    return f


@pytest.fixture
def parse() -> Callable[[dict[str, Any]], Scenario]:
    return parse_scenario


@pytest.fixture
def counted(monkeypatch):
    """The scenarios planner.review.review was called on, in order."""
    import planner.review

    calls = []
    real = planner.review.review

    def counting(inst, **kw):
        calls.append(inst.scenario)
        return real(inst, **kw)

    monkeypatch.setattr(planner.review, "review", counting)
    return calls
