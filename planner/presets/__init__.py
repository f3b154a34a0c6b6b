"""The case-study workcell (paper VII) and its goal assignments, and a seeded
generator of random instances on the same floor (for tests and benchmarks)."""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np

from ..scenario import Scenario, parse_scenario

ASSIGNMENTS = {
    "case-loose": "G1: loose delivery windows",
    "case-tight": "G2: tight delivery windows",
    "case-mixed": "G3: a mix of loose and tight windows",
}


@lru_cache(maxsize=None)
def _read(name: str) -> dict[str, Any]:
    return json.loads(resources.files(__package__).joinpath(name).read_text())


def workcell() -> dict[str, Any]:
    """The workcell without goals: floor, zones, locations, robot, items."""
    return json.loads(json.dumps(_read("workcell.json")))


def preset_names() -> list[str]:
    return list(ASSIGNMENTS)


def preset_document(name: str) -> dict[str, Any]:
    if name not in ASSIGNMENTS:
        raise KeyError(name)
    doc = workcell()
    doc.update(json.loads(json.dumps(_read("assignments.json")[name])))
    return doc


def load_preset(name: str) -> Scenario:
    return parse_scenario(preset_document(name))


def random_document(n_goals: int, seed: int, *, samples: int = 1000, capacity: int = 2,
                    minutes_per_goal: float = 4.0,
                    window_minutes: tuple[float, float] = (3.0, 10.0)) -> dict[str, Any]:
    """n goals with random items, destinations and windows on the workcell.

    Windows are spread over a horizon of ``minutes_per_goal`` per goal, so
    the robot can do most but not all of them (as in the case study)."""
    rng = np.random.default_rng(seed)
    doc = workcell()
    locs = [l["id"] for l in doc["locations"]]
    horizon = n_goals * minutes_per_goal * 60.0
    items, goals = [], []
    for k in range(1, n_goals + 1):
        src, dst = rng.choice(len(locs), size=2, replace=False)
        width = float(rng.uniform(*window_minutes)) * 60.0
        t_min = float(rng.uniform(0, max(horizon - width, 1.0)))
        items.append({"id": f"i{k}", "name": f"item {k}", "location": locs[src]})
        goals.append({"id": f"g{k}", "item": f"i{k}", "destination": locs[dst],
                      "t_min": round(t_min), "t_max": round(t_min + width),
                      "importance": float(rng.choice([1.0, 1.0, 2.0]))})
    doc.update({"name": f"random-{n_goals}-{seed}", "items": items, "goals": goals})
    doc["robot"] = dict(doc["robot"], capacity=capacity)
    doc["simulation"] = {"samples": samples, "seed": seed}
    return doc


def random_scenario(n_goals: int, seed: int, **kw: Any) -> Scenario:
    return parse_scenario(random_document(n_goals, seed, **kw))
