"""PostgreSQL restarted (``pg_ctlcluster ... restart``) while two apps serve
a client loop and a worker plans: requests during the restart fail only
with a 503 problem+json (or a refused connection), never a 500; afterwards
every revision that was answered 201 exists, the apps answer again without
being restarted (pool_pre_ping), and every job finishes exactly once.

THIS RESTARTS THE MACHINE'S POSTGRESQL: it is marked ``pg_restart`` and
scripts/test runs it alone, in a serial pass after the others; PostgreSQL
is started again at the end even when the test fails.
"""

from __future__ import annotations

import subprocess
import threading
import time
from pathlib import Path

import httpx
import pytest
from sqlalchemy import select

from app.sessions.models import Revision
from planner.presets import random_document
from tests.app.worker_fixtures import wait_for

from .conftest import pg_reason

pytestmark = [pytest.mark.distributed, pytest.mark.pg_restart]

DOC = random_document(4, 101, samples=200)


def pg_version() -> str:
    versions = sorted((p.name for p in Path("/etc/postgresql").iterdir()),
                      key=lambda v: [int(x) for x in v.split(".") if x.isdigit()])
    return versions[-1]


def pg_ctl(action: str) -> subprocess.CompletedProcess:
    return subprocess.run(["pg_ctlcluster", "--skip-systemctl-redirect", pg_version(), "main",
                           action], capture_output=True, text=True, timeout=60)


@pytest.fixture
def restartable():
    if not Path("/etc/postgresql").is_dir() or subprocess.run(
            ["which", "pg_ctlcluster"], capture_output=True).returncode != 0:
        pytest.skip("no local PostgreSQL cluster to restart (pg_ctlcluster, /etc/postgresql)")
    try:
        yield
    finally:  # PostgreSQL is up again whatever happened
        if pg_reason() is not None:
            pg_ctl("start")
        wait_for(lambda: pg_reason() is None, 30, step=0.2, what="PostgreSQL to answer")


class Loop:
    """Client threads: each adds revisions to its own session through one
    app and reads sessions, reviews and jobs through the other; every answer
    is recorded."""

    def __init__(self, cl, sessions: list[int]):
        self.cl = cl
        self.sessions = sessions
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.answers: list[tuple[str, object]] = []  # (kind, status code or exception name)
        self.created: list[tuple[int, int]] = []  # (session, revision number) answered 201
        self.threads = [threading.Thread(target=self._run, args=(i, sid), daemon=True)
                        for i, sid in enumerate(sessions)]

    def _record(self, kind: str, what: object) -> None:
        with self.lock:
            self.answers.append((kind, what))

    def _call(self, kind: str, fn):
        try:
            r = fn()
        except httpx.TransportError as e:
            self._record(kind, type(e).__name__)
            return None
        self._record(kind, r.status_code)
        return r

    def _run(self, i: int, sid: int) -> None:
        apps = ("a", "b") if i % 2 == 0 else ("b", "a")
        with self.cl.client("operator", apps[0], timeout=15) as w, \
                self.cl.client("mes", apps[1], timeout=15) as rd:
            base, step = 0, 0
            while not self.stop.is_set():
                step += 1
                # alternately relaxed and set back: each session plans one new
                # scenario, its later revisions reuse a stored review
                body = {"base": base, "inputs": [
                    {"kind": "x1", "goal": "g1",
                     "t_max": DOC["goals"][0]["t_max"] + 60 * (step % 2)}]}
                r = self._call("revision", lambda: w.post(f"/sessions/{sid}/revisions",
                                                          json=body))
                if r is not None and r.status_code == 201:
                    base = r.json()["number"]
                    with self.lock:
                        self.created.append((sid, base))
                elif r is not None and r.status_code == 409:  # a 201 lost in the restart
                    base = r.json().get("current_revision", base)
                self._call("session", lambda: rd.get(f"/sessions/{sid}"))
                self._call("review", lambda: rd.get(f"/sessions/{sid}/revisions/{base}/review"))
                self._call("jobs", lambda: rd.get("/sessions", params={"limit": 10}))
                time.sleep(0.05)

    def start(self) -> None:
        for t in self.threads:
            t.start()

    def join(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(30)


def test_postgresql_restart_while_serving(cluster, restartable):
    cl = cluster
    cl.start_app("a")
    cl.start_app("b")
    cl.start_worker("w")
    with cl.client("mes", "a") as c:
        sids = [c.post("/sessions", json={"scenario": DOC, "title": f"r{i}"}).json()["id"]
                for i in range(4)]
    loop = Loop(cl, sids)
    loop.start()
    try:
        time.sleep(2.0)
        before = len(loop.answers)
        r = pg_ctl("restart")
        assert r.returncode == 0, r.stderr
        wait_for(lambda: pg_reason() is None, 30, step=0.1, what="PostgreSQL back")
        time.sleep(3.0)
    finally:
        loop.join()
    codes = [a for _, a in loop.answers]
    assert len(codes) > before + 20, "the loop hardly ran after the restart"
    assert 500 not in codes, [a for a in loop.answers if a[1] == 500]
    allowed = {200, 201, 202, 409, 503, "ConnectError", "RemoteProtocolError", "ReadError"}
    assert set(codes) <= allowed, set(codes) - allowed
    # the apps answer again by themselves: the pool replaced its dead connections
    for app in ("a", "b"):
        with cl.client("mes", app) as c:
            assert c.get("/sessions").status_code == 200
            r = httpx.get(cl.urls[app] + "/readyz", timeout=5)
            assert r.status_code == 200, r.text
    # no revision answered 201 is lost
    with cl.factory() as db:
        stored = set(db.execute(select(Revision.session_id, Revision.number)).all())
    assert set(loop.created) <= stored, set(loop.created) - stored
    assert len(loop.created) >= 8
    js = cl.assert_done_once(timeout=90)
    assert len(js) == len(stored)
    print(f"\n{len(loop.answers)} requests, {codes.count(503)} answered 503, "
          f"{sum(isinstance(c, str) for c in codes)} connection errors, "
          f"{len(loop.created)} revisions made; job attempts "
          f"{sorted({j.attempts for j in js})}")
