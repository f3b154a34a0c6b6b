"""Every example in README.md and docs/*.md is run, and must show what the
command prints today, so that no example can go stale.

An example is a fenced block that follows a marker comment, e.g.

    <!-- example: fetchwise evaluate case-mixed --actions pick:g1,place:g1 --json -->

or a ```text block whose first line is ``$ fetchwise ...``.  A marker may go
on over more lines: ``input: LINE`` lines are standard input, one line each
(a ``$`` block takes its input from its ``refine> LINE`` lines instead), and
``shows: FILE`` says the block shows that file, written by the command, rather
than its standard output.  The marker ``<!-- example: scenario -->`` says the
block is a complete scenario: it must validate and spell out every field.

The commands run in-process (``planner.cli.main``), each in a fresh folder,
once per distinct command and input.  What a block shows is compared with
what the command printed:

- a JSON block: every key and value shown, numbers to the digits shown;
  a string value starting with ``...`` stands for any value, a
  ``"...": ...`` key for keys not shown, a last list item ``"..."`` for
  further items; without a ``"..."`` key the keys must be the same;
- a text block: the lines shown, in order; a line ``...`` stands for any
  number of lines, ``...`` inside a line for any text in that line (for
  timings); trailing spaces do not count.

Every ```json and ```text block must be an example.  On a mismatch the test
prints what the command printed, ready to paste (JSON rounded to 3 decimals).
``python -m tests.planner.test_docs`` prints every mismatch; with ``--update``
it rewrites the blocks that shorten nothing from the real output.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shlex
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import pytest

from planner.cli import main, make_parser
from planner.scenario import parse_scenario

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
ELIDED = "..."
PROMPT = "refine> "

FENCE = re.compile(r"^```(?P<lang>[\w-]*)[ \t]*\n(?P<body>.*?)^```[ \t]*$", re.M | re.S)
MARKER = re.compile(r"<!--\s*example:(?P<spec>.*)-->", re.S)


@dataclass
class Example:
    path: Path
    line: int  # of the opening fence, 1-based
    lang: str
    body: str  # the block's text, without the fences
    body_span: tuple[int, int]  # offsets of the body in the file
    argv: Optional[list[str]] = None  # None: a scenario document
    inputs: list[str] = field(default_factory=list)
    shows: Optional[str] = None  # a file the command writes, instead of stdout

    @property
    def name(self) -> str:
        return f"{self.path.name}:{self.line}"


def find_examples(path: Path) -> tuple[list[Example], list[str]]:
    """The examples of one file, and the json/text blocks that are not one."""
    text = path.read_text()
    found, unmarked = [], []
    for m in FENCE.finditer(text):
        lang, body = m.group("lang"), m.group("body")
        ex = Example(path, text.count("\n", 0, m.start()) + 1, lang, body, m.span("body"))
        before = text[:m.start()].rstrip()
        marker = MARKER.fullmatch(before[before.rfind("<!--"):]) if before.endswith("-->") else None
        spec = marker.group("spec") if marker else None
        lines = body.splitlines()
        if spec is not None:
            head, *rest = [s.strip() for s in spec.strip().splitlines()]
            if head != "scenario":
                ex.argv = _command(head)
            for line in rest:
                key, _, value = line.partition(":")
                if key == "input":
                    ex.inputs.append(value.strip())
                elif key == "shows":
                    ex.shows = value.strip()
                else:
                    raise ValueError(f"{ex.name}: unknown marker line {line!r}")
        elif lang == "text" and lines and lines[0].startswith("$ fetchwise "):
            ex.argv = _command(lines[0][2:])
        else:
            if lang in ("json", "text"):
                unmarked.append(ex.name)
            continue
        if not ex.inputs and lang == "text" and lines and lines[0].startswith("$ "):
            ex.inputs = [l[len(PROMPT):] for l in lines if l.startswith(PROMPT)]
        found.append(ex)
    return found, unmarked


def _command(line: str) -> list[str]:
    words = shlex.split(line)
    assert words[0] == "fetchwise", line
    return words[1:]


# ---------------------------------------------------------------------------
# Running the commands


@dataclass
class Output:
    rc: int
    stdout: str
    stderr: str
    files: dict[str, str]


_RUNS: dict[tuple, Output] = {}


def run(argv: list[str], inputs: list[str]) -> Output:
    key = (tuple(argv), tuple(inputs))
    if key not in _RUNS:
        _RUNS[key] = _run(argv, inputs)
    return _RUNS[key]


def _run(argv: list[str], inputs: list[str]) -> Output:
    stdin = io.StringIO("".join(line + "\n" for line in inputs))
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    saved = sys.stdin
    with tempfile.TemporaryDirectory() as folder:
        os.chdir(folder)
        sys.stdin = stdin
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                rc = main(list(argv))
            files = {p.name: p.read_text() for p in Path(folder).iterdir() if p.is_file()}
        finally:
            sys.stdin = saved
            os.chdir(here)
    return Output(rc, out.getvalue(), err.getvalue(), files)


# ---------------------------------------------------------------------------
# Comparing what a block shows with what was printed


class Shown(str):
    """A number as written in the block (its digits matter)."""


def _is_elided(v: Any) -> bool:
    return isinstance(v, str) and not isinstance(v, Shown) and v.startswith(ELIDED)


def _number_matches(text: str, actual: Any) -> bool:
    if isinstance(actual, bool) or not isinstance(actual, (int, float)):
        return False
    if "e" in text.lower():
        return actual == pytest.approx(float(text), rel=10 ** -(len(text.split("e")[0]) - 2))
    if "." not in text:  # a whole number as shown
        return actual == int(text) if isinstance(actual, int) else f"{actual:.0f}" == text
    digits = len(text.split(".")[1])
    got = f"{actual:.{digits}f}"
    if float(got) == 0:
        got = got.lstrip("-")
    return got == text


def compare_json(shown: Any, actual: Any, where: str = "") -> list[str]:
    """The differences between a block's JSON and the printed JSON."""
    if _is_elided(shown):
        return []
    if isinstance(shown, Shown):
        ok = _number_matches(shown, actual)
        return [] if ok else [f"{where or '.'}: shows {shown}, printed {actual!r}"]
    if isinstance(shown, dict):
        if not isinstance(actual, dict):
            return [f"{where or '.'}: shows an object, printed {actual!r}"]
        problems = []
        keys = [k for k in shown if k != ELIDED]
        for k in keys:
            if k not in actual:
                problems.append(f"{where}.{k}: shown but not printed")
            else:
                problems += compare_json(shown[k], actual[k], f"{where}.{k}")
        if ELIDED not in shown:
            extra = [k for k in actual if k not in shown]
            if extra:
                problems.append(f"{where or '.'}: printed keys not shown: {', '.join(extra)} "
                                f"(show them, or add \"...\": \"...\")")
        return problems
    if isinstance(shown, list):
        if not isinstance(actual, list):
            return [f"{where or '.'}: shows a list, printed {actual!r}"]
        more = bool(shown) and _is_elided(shown[-1])
        items = shown[:-1] if more else shown
        if len(actual) < len(items) or (not more and len(actual) != len(items)):
            return [f"{where or '.'}: shows {len(items)} items, printed {len(actual)}"]
        problems = []
        for k, (s, a) in enumerate(zip(items, actual)):
            problems += compare_json(s, a, f"{where}[{k}]")
        return problems
    if shown != actual or type(shown) is not type(actual):
        return [f"{where or '.'}: shows {shown!r}, printed {actual!r}"]
    return []


def compare_text(shown: list[str], actual: list[str]) -> list[str]:
    """The shown lines that are not printed in order (see the module's rules)."""
    shown = [l.rstrip() for l in shown]
    actual = [l.rstrip() for l in actual]
    segments: list[list[str]] = [[]]
    for line in shown:
        if line.strip() == ELIDED:
            segments.append([])
        else:
            segments[-1].append(line)
    open_start, open_end = not segments[0], not segments[-1]
    segments = [s for s in segments if s]
    patterns = [[_line_pattern(l) for l in s] for s in segments]

    def matched(seg, at):  # how many lines of seg match from actual[at] on
        k = 0
        while k < len(seg) and at + k < len(actual) and seg[k].fullmatch(actual[at + k]):
            k += 1
        return k

    pos = 0
    for n, seg in enumerate(patterns):
        first, last = n == 0, n == len(patterns) - 1
        if last and not open_end:  # must end with the output
            at = len(actual) - len(seg)
            candidates = [at] if at >= pos and (open_start or not first or at == 0) else []
        elif first and not open_start:  # must start with it
            candidates = [0]
        else:
            candidates = list(range(pos, len(actual) - len(seg) + 1))
        at = next((a for a in candidates if matched(seg, a) == len(seg)), None)
        if at is None:  # say where the closest alignment first differs
            a = max(candidates or [pos], key=lambda c: matched(seg, c))
            k = matched(seg, a)
            if k == len(seg):
                return [f"the output goes on after the shown line {segments[n][-1]!r} with "
                        f"{actual[a + k]!r}: show it, or end the block with a line ..."]
            got = actual[a + k] if a + k < len(actual) else "(end of output)"
            return [f"shown line {segments[n][k]!r}\n  printed    {got!r}"]
        pos = at + len(seg)
    return []


def _line_pattern(line: str) -> re.Pattern:
    return re.compile(".*".join(re.escape(part) for part in line.split(ELIDED)))


def parse_shown_json(text: str) -> Any:
    return json.loads(text, parse_float=Shown, parse_int=Shown)


def check(ex: Example) -> list[str]:
    """What is wrong with one example (an empty list when nothing is)."""
    if ex.argv is None:
        return check_scenario(ex)
    out = run(ex.argv, ex.inputs)
    if out.rc != 0:
        return [f"exit status {out.rc}; stderr:\n{out.stderr}"]
    printed = out.files.get(ex.shows, "") if ex.shows else out.stdout
    if ex.shows and ex.shows not in out.files:
        return [f"the command wrote no file {ex.shows!r}"]
    if ex.lang == "json":
        return compare_json(parse_shown_json(ex.body), json.loads(printed))
    lines = ex.body.splitlines()
    if lines and lines[0].startswith("$ "):
        lines = lines[1:]
    return compare_text(lines, printed.splitlines())


def check_scenario(ex: Example) -> list[str]:
    """A complete scenario: valid, and every field spelled out with its value."""
    doc = json.loads(ex.body)
    dumped = parse_scenario(doc).model_dump(mode="json")
    return compare_json(parse_shown_json(ex.body), dumped)


def printed_block(ex: Example) -> str:
    """What the block would be, made from the real output."""
    out = run(ex.argv, ex.inputs)
    printed = out.files.get(ex.shows, "") if ex.shows else out.stdout
    if ex.lang == "json":
        return format_json(json.loads(printed)) + "\n"
    head = ex.body.splitlines()[0] + "\n" if ex.body.startswith("$ ") else ""
    return head + printed


# ---------------------------------------------------------------------------
# JSON in the docs' compact style


def format_json(v: Any, indent: int = 0, width: int = 88) -> str:
    one = json.dumps(_rounded(v), separators=(", ", ": "))
    if len(one) + indent <= width or not isinstance(v, (dict, list)) or not v:
        return one
    if isinstance(v, dict):
        parts = []
        for k, x in v.items():
            key = json.dumps(k) + ": "
            parts.append(key + format_json(x, indent + 1 + len(key), width))
    else:
        parts = [format_json(x, indent + 1, width) for x in v]
    # as many items a line as fit; an item of several lines stands alone
    lines = [parts[0]]
    for p in parts[1:]:
        if "\n" in p or "\n" in lines[-1] or indent + 1 + len(lines[-1]) + 2 + len(p) + 2 > width:
            lines.append(p)
        else:
            lines[-1] += ", " + p
    opening, closing = ("{", "}") if isinstance(v, dict) else ("[", "]")
    return opening + (",\n" + " " * (indent + 1)).join(lines) + closing


def _rounded(v: Any) -> Any:
    if isinstance(v, float):
        return round(v, 3)
    if isinstance(v, dict):
        return {k: _rounded(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_rounded(x) for x in v]
    return v


def _shortened(ex: Example) -> bool:
    return ELIDED in ex.body


# ---------------------------------------------------------------------------
# The tests

EXAMPLES: list[Example] = []
UNMARKED: list[str] = []
for _path in DOCS:
    _found, _unmarked = find_examples(_path)
    EXAMPLES += _found
    UNMARKED += _unmarked


def test_the_docs_have_examples():
    names = {ex.path.name for ex in EXAMPLES}
    assert {"README.md", "cli.md"} <= names
    assert any(ex.inputs for ex in EXAMPLES)  # the refine session


def test_every_json_and_text_block_is_an_example():
    assert UNMARKED == [], "add an <!-- example: fetchwise ... --> marker before each"


@pytest.mark.parametrize("ex", EXAMPLES, ids=lambda ex: ex.name)
def test_example_shows_what_the_command_prints(ex):
    problems = check(ex)
    if problems:
        what = "" if ex.argv is None else (
            f"\n--- printed by fetchwise {shlex.join(ex.argv)} "
            f"({'shortened block: shorten again' if _shortened(ex) else 'paste as the block'}):"
            f"\n{printed_block(ex)}")
        pytest.fail(f"{ex.name}: the example is stale:\n  " + "\n  ".join(problems) + what,
                    pytrace=False)


def test_json_blocks_compare_every_shown_key_to_the_digits_shown():
    def problems(shown: str, printed: Any) -> list[str]:
        return compare_json(parse_shown_json(shown), printed)

    assert problems('{"cost": 1855.14, "n": 3, "ok": true}',
                    {"cost": 1855.1413, "n": 3, "ok": True}) == []
    assert problems('{"cost": 1855.14}', {"cost": 1855.146})  # rounds to .15
    assert problems('{"p": 1.0}', {"p": 0.252})
    assert problems('{"n": 3}', {"n": 4}) and problems('{"ok": true}', {"ok": 1})
    assert problems('{"a": 1}', {"a": 1, "b": 2})  # a key not shown
    assert problems('{"a": 1, "...": "..."}', {"a": 1, "b": 2}) == []
    assert problems('{"a": 1, "b": 2}', {"a": 1})  # a key not printed
    assert problems('{"x": "... anything"}', {"x": [1, {"y": 2}]}) == []
    assert problems('[1, 2, "..."]', [1, 2, 3, 4]) == [] and problems('[1, 2, "..."]', [1, 3])
    assert problems('[1, 2]', [1, 2, 3]) and problems('[1, 2, 3]', [1, 2])
    assert problems('{"s": "text"}', {"s": "other"}) and problems('{"v": null}', {"v": 0})
    assert problems('{"z": 0.00}', {"z": -0.0001}) == []


def test_text_blocks_compare_the_shown_lines_in_order():
    printed = ["revision 0", "cost 1.5", "table", "row 1", "row 2", "took 0.31 s", "end"]
    assert compare_text(printed, printed) == []
    assert compare_text(["revision 0", "...", "row 2", "took ... s", "end"], printed) == []
    assert compare_text(["...", "row 1", "..."], printed) == []
    assert compare_text(["revision 0", "cost 1.5  "], printed)  # the rest is not elided
    assert compare_text(["revision 0", "...", "row 2", "row 1", "..."], printed)  # order
    assert compare_text(["cost 1.5", "..."], printed)  # not the start
    assert compare_text(["...", "row 2"], printed)  # not the end
    assert compare_text(["revision 0", "...", "cost 9.9", "..."], printed)


def test_the_readme_layout_lists_what_is_there():
    """Every path of the README's layout block exists, and every module and
    subpackage of planner/ is listed."""
    text = (ROOT / "README.md").read_text()
    block = text[text.index("## Layout"):]
    block = FENCE.search(block).group("body")
    listed, folder = set(), ""
    for line in block.splitlines():
        name = line.split()[0] if line.strip() else ""
        if not name or not re.fullmatch(r"[\w./-]+", name) or "." not in name and "/" not in name:
            continue  # a continued description
        path = (folder + name) if line.startswith("  ") else name
        if not line.startswith(" "):
            folder = name if name.endswith("/") else ""
        assert (ROOT / path).exists(), f"the layout lists {path}, which does not exist"
        listed.add(path.rstrip("/"))
    modules = {f"planner/{p.name}" for p in (ROOT / "planner").iterdir()
               if (p.suffix == ".py" and p.name != "__init__.py")
               or (p.is_dir() and (p / "__init__.py").exists())}
    assert modules <= listed, f"not in the layout: {sorted(modules - listed)}"


INLINE = re.compile(r"`(fetchwise [^`]*case-[^`]*)`")


def inline_commands() -> list[tuple[str, str]]:
    out = []
    for path in DOCS:
        for m in INLINE.finditer(path.read_text()):
            out.append((path.name, " ".join(m.group(1).split())))
    return out


@pytest.mark.parametrize("where,command", inline_commands(), ids=lambda v: v)
def test_inline_commands_are_valid(where, command):
    """The commands named in the prose (on a preset) are valid command lines."""
    words = shlex.split(command)[1:]
    cut = next((k for k, w in enumerate(words) if w in ("<", ">", "|")), len(words))
    with contextlib.redirect_stderr(io.StringIO()) as err:
        try:
            make_parser().parse_args(words[:cut])
        except SystemExit:
            pytest.fail(f"{where}: `{command}` is not a valid command: {err.getvalue()}")


def update(write: bool) -> int:
    """Print each stale example; with ``write``, rewrite those that shorten
    nothing (one at a time: the file is read again after each)."""
    stale = 0
    for path in DOCS:
        done: set[int] = set()
        while True:
            todo = [ex for ex in find_examples(path)[0] if ex.line not in done and check(ex)]
            if not todo:
                break
            ex = todo[0]
            done.add(ex.line)
            stale += 1
            print(f"== {ex.name}: " + "; ".join(check(ex)))
            if ex.argv is None:
                continue
            new = printed_block(ex)
            if not (write and not _shortened(ex)):
                print(new)
                continue
            text = path.read_text()
            a, b = ex.body_span
            assert text[a:b] == ex.body, f"{path} changed meanwhile: run again"
            path.write_text(text[:a] + new + text[b:])
            print("   rewritten")
    return stale


if __name__ == "__main__":
    raise SystemExit(1 if update("--update" in sys.argv[1:]) else 0)
