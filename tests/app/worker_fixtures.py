"""Helpers for the worker tests: a temporary app database with the tables,
sessions/revisions/jobs made directly as rows (no API), and a real
``fetchwise worker`` consumer process on a temporary SQLite queue."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import pytest

from app.config import Settings
from app.db import make_engine, make_sessionmaker, session_scope
from app.jobs import service as jobs
from app.jobs.models import Job
from app.models import Base
from app.sessions.models import PlanningSession, Revision
from planner.loop import scenario_key
from planner.scenario import ScenarioError, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
FETCHWISE = str(Path(sys.executable).with_name("fetchwise"))


def scenario_doc(scenario) -> dict:
    return scenario.model_dump(mode="json")


def hash_of(doc: dict) -> str:
    try:
        return scenario_key(parse_scenario(doc))
    except ScenarioError:  # a broken stored scenario (a test of failing jobs)
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


@dataclass
class AppDB:
    settings: Settings
    factory: Any
    env: dict

    def session(self):
        return session_scope(self.factory)

    def job(self, job_id: int) -> Job:
        with self.session() as db:
            job = db.get(Job, job_id)
            db.expunge(job)
            return job

    def add_session(self, scenario: dict, revisions: tuple[dict, ...] = ()) -> tuple[int, list[int]]:
        """A planning session with revision 0 = ``scenario`` and the given
        later revisions' scenarios; returns (session id, revision ids)."""
        with self.session() as db:
            s = PlanningSession(title="t", status="planning", scenario=scenario,
                                current_revision=len(revisions), created_by="user:test")
            db.add(s)
            db.flush()
            ids = []
            for n, doc in enumerate((scenario, *revisions)):
                r = Revision(session_id=s.id, number=n, parent=n - 1 if n else None, inputs=[],
                             description=f"revision {n}", scenario=doc,
                             scenario_hash=hash_of(doc), created_by="user:test")
                db.add(r)
                db.flush()
                ids.append(r.id)
            return s.id, ids

    def add_job(self, session_id: int, revision_id: int) -> int:
        with self.session() as db:
            rev = db.get(Revision, revision_id)
            return jobs.create_job(db=db, session_id=session_id, revision=rev).id


def make_app_db(tmp: Path, **overrides: Any) -> AppDB:
    values = dict(data_dir=tmp, database_url=f"sqlite:///{tmp / 'app.db'}",
                  queue_url=f"sqlite:///{tmp / 'queue.db'}", workers=1, heartbeat_s=0.3,
                  stale_s=2.0, solve_time_limit=30.0, huey_immediate=True)
    values.update(overrides)
    settings = Settings(**values)
    engine = make_engine(settings.db_url)
    Base.metadata.create_all(engine)
    env = {**os.environ,
           "FETCHWISE_DATA_DIR": str(tmp),
           "FETCHWISE_DATABASE_URL": settings.db_url,
           "FETCHWISE_QUEUE_URL": settings.q_url,
           "FETCHWISE_WORKERS": str(settings.workers),
           "FETCHWISE_HEARTBEAT_S": str(settings.heartbeat_s),
           "FETCHWISE_STALE_S": str(settings.stale_s),
           "FETCHWISE_SOLVE_TIME_LIMIT": str(settings.solve_time_limit),
           "FETCHWISE_HUEY_IMMEDIATE": "false"}
    return AppDB(settings=settings, factory=make_sessionmaker(engine), env=env)


@pytest.fixture
def app_db(tmp_path) -> AppDB:
    return make_app_db(tmp_path)


def wait_for(predicate: Callable[[], Any], timeout: float, step: float = 0.05,
             what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(step)


class WorkerProcess:
    """``fetchwise worker`` in its own process group (so that a SIGKILL takes
    its worker processes and its reaper with it, as a dying machine would)."""

    def __init__(self, env: dict, log: Path, processes: int = 1):
        self.log_path = log
        self._log = open(log, "ab")
        self.proc = subprocess.Popen([FETCHWISE, "worker", "--processes", str(processes)],
                                     env=env, cwd=str(ROOT), stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def kill_group(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass

    def signal(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def wait(self, timeout: float) -> Optional[int]:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.kill_group(signal.SIGKILL)
            self.proc.wait(10)
        else:  # its children may outlive it: end the group
            self.kill_group(signal.SIGKILL)
        self._log.close()

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")


@pytest.fixture
def worker_processes(tmp_path):
    """start(env) -> a WorkerProcess; every one started is killed at the end."""
    started: list[WorkerProcess] = []

    def start(env: dict, processes: int = 1) -> WorkerProcess:
        w = WorkerProcess(env, tmp_path / f"worker-{len(started) + 1}.log", processes)
        started.append(w)
        return w

    yield start
    for w in started:
        w.stop()
