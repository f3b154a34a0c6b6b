"""Planning is background work: `fetchwise worker` lowers its CPU priority
(FETCHWISE_WORKER_NICE, default 10) so that the app answers people and the
MES first on a machine both share; the planner's pool inherits it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

FW = str(Path(sys.executable).parent / "fetchwise")


def nice_of(pid: int) -> int:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[16])  # field 19 of stat: nice


def test_the_worker_runs_at_a_lower_priority(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("FETCHWISE_")}
    env.update(FETCHWISE_DATA_DIR=str(tmp_path))
    subprocess.run([FW, "db", "upgrade"], env=env, check=True, capture_output=True)
    proc = subprocess.Popen([FW, "worker", "--processes", "1"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        base = os.nice(0)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and nice_of(proc.pid) == base:
            time.sleep(0.1)
        assert nice_of(proc.pid) == min(19, base + 10)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
