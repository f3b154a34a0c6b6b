"""Rule 1 of the architecture: the planner imports only the standard library,
numpy, scipy and pydantic, reads no environment variable, and reads the clock
only through the search's stopping criteria (planner/search/stop.py)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PLANNER = Path(__file__).resolve().parents[1] / "planner"
ALLOWED = {"numpy", "scipy", "pydantic", "pydantic_core", "planner"}


def modules():
    return sorted(PLANNER.rglob("*.py"))


def imported(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0]


def test_planner_imports_only_the_standard_library_numpy_scipy_and_pydantic():
    bad = []
    for path in modules():
        for mod in imported(ast.parse(path.read_text())):
            if mod not in ALLOWED and mod not in sys.stdlib_module_names:
                bad.append(f"{path.relative_to(PLANNER.parent)}: {mod}")
    assert not bad, bad


def test_planner_reads_no_environment_and_no_clock_outside_the_stopping_criteria():
    bad = []
    for path in modules():
        text = path.read_text()
        rel = path.relative_to(PLANNER.parent).as_posix()
        for word in ("os.environ", "getenv", "environ["):
            if word in text:
                bad.append(f"{rel}: {word}")
        if rel != "planner/search/stop.py":
            for mod in imported(ast.parse(text)):
                if mod in ("time", "datetime"):
                    bad.append(f"{rel}: imports {mod}")
    assert not bad, bad


def test_the_check_sees_the_planner():
    names = {p.name for p in modules()}
    assert {"scenario.py", "floor.py", "samples.py", "plan.py", "review.py"} <= names
