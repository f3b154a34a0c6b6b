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


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PLANNER.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def planner_imports(path: Path) -> set[str]:
    """The planner modules a module imports, anywhere in it (inside functions
    and under TYPE_CHECKING too: a circle there is a circle in the design)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    known = {module_name(p) for p in modules()}
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets = []
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets.append(mod)
            targets += [f"{mod}.{a.name}" for a in node.names]  # from .search import stop
        elif isinstance(node, ast.Import):
            targets += [a.name for a in node.names]
        for t in targets:
            if t in known and t != name:
                out.add(t)
    return out


def circles(graph: dict[str, set[str]]) -> list[str]:
    found = []
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                found.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    return found


def test_planner_imports_run_one_way():
    """No circle of imports between planner modules (floor <- scenario, say,
    never both ways): each shared piece has one home."""
    graph = {module_name(p): planner_imports(p) for p in modules()}
    # a package's __init__ may import its own submodules; that is not a circle
    for name in graph:
        graph[name] = {m for m in graph[name] if not m.startswith(name + ".")}
    assert not circles(graph), circles(graph)


def test_the_cycle_check_can_fail():
    """The parts of the check above see what they must: relative imports
    resolved, and a circle found in a graph that has one."""
    assert "planner.plan" in planner_imports(PLANNER / "review.py")
    assert "planner.search.stop" in planner_imports(PLANNER / "search" / "bnb.py")
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a -> b -> c -> a"]
    assert circles({"a": {"b"}, "b": set()}) == []
