"""Ctrl-C, for real: the command runs in its own process group and the whole
group gets SIGINT, as a terminal sends it (the pool's workers too).  Each
command exits 130 with no traceback: review and sensitivity print what they
found so far (status cancelled), refine writes its revisions."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from planner.presets import random_scenario

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


@pytest.fixture(scope="module")
def long_scenario(tmp_path_factory) -> Path:
    """14 goals with 10 to 25 minute windows: its search runs for tens of
    seconds (bench/search.py's harder family)."""
    path = tmp_path_factory.mktemp("long") / "r14.json"
    path.write_text(random_scenario(14, 0, window_minutes=(10, 25)).model_dump_json())
    return path


def _as_from_a_shell() -> None:
    """In the child before exec: Ctrl-C as a shell leaves it for a command it
    starts, SIGINT neither ignored nor blocked, whatever the test process
    had (both survive exec, and a Python started with SIGINT ignored keeps
    ignoring it, so the command would not hear the test's Ctrl-C)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def start(*argv: str, stdin=subprocess.DEVNULL) -> subprocess.Popen:
    # faulthandler on: a process that hangs is sent SIGABRT (see hung) and
    # prints every thread's stack, its pool's workers too (forked with it)
    env = {**os.environ, "PYTHONFAULTHANDLER": "1"}
    return subprocess.Popen([sys.executable, "-m", "planner.cli", *argv], cwd=ROOT,
                            stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, env=env,
                            preexec_fn=_as_from_a_shell)


def hung(proc: subprocess.Popen, what: str) -> str:
    """The stacks of a process group that did not end: SIGABRT to all of it
    (faulthandler prints each process's threads), then what it wrote."""
    os.killpg(proc.pid, signal.SIGABRT)
    try:
        out, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
    return f"{what}; stdout tail {out[-2000:]!r}; stderr (stacks):\n{err[-20000:]}"


def interrupt(proc: subprocess.Popen, after_s: float) -> tuple[str, str]:
    time.sleep(after_s)
    assert proc.poll() is None, "the command ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    try:
        return proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail(hung(proc, "still running 60 s after Ctrl-C"))
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_ctrl_c_while_a_second_local_search_runs(tmp_path):
    # 16 goals on two workers: a helper process searches beside the
    # command's own local search (0.1 s in, for up to 8 s); Ctrl-C to the
    # whole group, as a terminal sends it, ends both
    path = tmp_path / "r16.json"
    path.write_text(random_scenario(16, 0, window_minutes=(10, 25)).model_dump_json())
    proc = start("review", str(path), "--json", "--workers", "2", "--time-limit", "100")
    out, err = interrupt(proc, 2.0)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert json.loads(out)["status"] == "cancelled"
    try:
        os.killpg(proc.pid, 0)
    except ProcessLookupError:
        pass  # nothing of the group is left
    else:
        pytest.fail("a process of the command's group outlived it")


def test_ctrl_c_during_a_review_prints_the_partial_review(long_scenario):
    proc = start("review", str(long_scenario), "--json", "--workers", "2")
    out, err = interrupt(proc, 2.0)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "interrupted" in err
    doc = json.loads(out)
    assert doc["status"] == "cancelled"
    assert doc["best"] is not None  # the search's first plans come within a second
    assert doc["diverse"][0]["cost"] == doc["best"]["cost"]
    assert len(doc["task_plans"]) == len(doc["diverse"])
    # the re-solves did not run to the end: every row says it was cut short
    rows = doc["sensitivity"]["rows"]
    assert len(rows) == 14 and all(r["status"] == "cancelled" and not r["proven"] for r in rows)


def test_ctrl_c_during_the_re_solves_keeps_those_done(long_scenario):
    # each solve stops after 1 s: the base solve, then 14 + skipped re-solves
    # on 2 processes take several seconds more
    proc = start("sensitivity", str(long_scenario), "--json", "--workers", "2",
                 "--time-limit", "1")
    out, err = interrupt(proc, 4.0)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    doc = json.loads(out)
    assert doc["status"] == "feasible"  # the base solve ended at its limit, before Ctrl-C
    statuses = [r["status"] for r in doc["rows"]]
    assert len(statuses) == 14
    assert "cancelled" in statuses
    cost = doc["base_cost"]
    for r in doc["rows"]:  # whatever was found is a plan, never worse than the base
        assert r["cost"] is not None and r["cost"] <= cost + 1e-9 * cost


def test_ctrl_c_during_a_text_review(long_scenario):
    proc = start("review", str(long_scenario), "--workers", "2")
    out, err = interrupt(proc, 2.0)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "status: cancelled (best plan so far)" in out
    assert "Deadline sensitivity" in out and "(cancelled)" in out


def _read_until(stream, marker: str, timeout: float = 60.0) -> str:
    seen = ""
    end = time.monotonic() + timeout
    fd = stream.fileno()
    while marker not in seen:
        left = end - time.monotonic()
        assert left > 0, f"no {marker!r} in {seen[-500:]!r}"
        ready, _, _ = select.select([fd], [], [], left)
        if ready:
            chunk = os.read(fd, 65536).decode()
            assert chunk, f"the output ended before {marker!r}: {seen[-500:]!r}"
            seen += chunk
    return seen


def test_ctrl_c_at_the_refine_prompt(tmp_path):
    out_path = tmp_path / "history.json"
    proc = start("refine", "case-mixed", "--samples", "200", "--workers", "2",
                 "--out", str(out_path), stdin=subprocess.PIPE)
    try:
        proc.stdin.write("x2 g1\n")
        proc.stdin.flush()
        seen = _read_until(proc.stdout, "revision 1: x2(g1)")
        seen += _read_until(proc.stdout, "refine> ")  # waiting for the next line
        # the pipe stays open: refine is waiting for input when Ctrl-C comes
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=60)  # stdin stays open: no end of input races the Ctrl-C
        except subprocess.TimeoutExpired:
            pytest.fail(hung(proc, "still running 60 s after Ctrl-C at the prompt"))
        rest, err = proc.stdout.read(), proc.stderr.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.stdin.close()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "interrupted: no plan approved" in rest
    doc = json.loads(out_path.read_text())
    assert doc["approved"] is None
    assert [r["description"] for r in doc["revisions"]] == [
        "revision 0: as given", "revision 1: x2(g1)"]


def test_ctrl_c_while_refine_plans(long_scenario):
    proc = start("refine", str(long_scenario), "--workers", "2", stdin=subprocess.PIPE)
    try:
        out, err = interrupt(proc, 2.0)
    finally:
        proc.stdin.close()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "interrupted: no plan approved" in err  # the conversation is on stderr
    doc = json.loads(out)
    assert doc["approved"] is None and len(doc["revisions"]) == 1
