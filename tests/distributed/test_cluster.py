"""Several apps and workers on one PostgreSQL database and one Redis queue
(each test its own database and key name; see conftest.py):

* three workers and two apps: 30 sessions posted at once through both are
  all planned, each equal to the in-process SQLite run of its scenario;
* a worker SIGKILLed mid-job and another SIGTERMed mid-job: every job ends
  exactly once (one review, plan rows once, the attempts expected);
* the queue's Redis keys deleted while jobs are queued and no worker runs:
  the reaper puts each back from the job table and all finish;
* the same Idempotency-Key posted to two apps at the same moment: one session;
* the PostgreSQL queue (huey's PostgresHuey) by URL plans jobs too.
"""

from __future__ import annotations

import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from planner.presets import random_document
from tests.app.conftest import make_api
from tests.app.worker_fixtures import wait_for

from .conftest import Cluster, redis_keys, delete_redis_keys

pytestmark = pytest.mark.distributed

# 30 small scenarios (3 to 5 goals), each planned in well under a second
SMALL = [random_document(3 + i % 3, 100 + i, samples=200) for i in range(30)]
# one that plans for a few seconds on one process
SLOW = random_document(9, 1, samples=300, window_minutes=(10, 25))


def summary(review: dict) -> dict:
    best = review["best"] or {}
    return {"status": review["status"], "cost": best.get("cost"),
            "attempted": best.get("attempted")}


def sqlite_reference(tmp_path, scenarios: list[dict]) -> list[dict]:
    """Each scenario planned by the in-process app on SQLite (huey immediate)."""
    api = make_api(tmp_path / "sqlite-ref")
    out = []
    with api.client:
        for doc in scenarios:
            r = api.post("/api/v1/sessions", role="mes", json={"scenario": doc})
            assert r.status_code == 201, r.text
            r = api.get(f"/api/v1/sessions/{r.json()['id']}/revisions/0/review", role="mes")
            assert r.status_code == 200, r.text
            out.append(summary(r.json()))
    api.app.state.engine.dispose()
    return out


def review_of(c, sid: int, n: int = 0) -> dict | None:
    r = c.get(f"/sessions/{sid}/revisions/{n}/review")
    assert r.status_code in (200, 202), r.text
    return r.json() if r.status_code == 200 else None


def post_all(cl: Cluster, docs: list[dict], apps=("a", "b")) -> list[int]:
    """Post every scenario at once from threads, alternating between apps."""
    clients = {a: cl.client("mes", a, timeout=30) for a in apps}
    start = threading.Barrier(min(len(docs), 10))

    def post(i: int) -> int:
        if i < 10:
            start.wait(10)
        r = clients[apps[i % len(apps)]].post("/sessions", json={"scenario": docs[i]})
        assert r.status_code == 201, r.text
        return r.json()["id"]

    try:
        with ThreadPoolExecutor(10) as pool:
            return list(pool.map(post, range(len(docs))))
    finally:
        for c in clients.values():
            c.close()


def test_three_workers_two_apps_thirty_sessions_equal_sqlite(cluster, tmp_path):
    cl = cluster
    cl.start_app("a")
    cl.start_app("b")
    for i in range(3):
        cl.start_worker(f"w{i}")
    sids = post_all(cl, SMALL)
    assert len(set(sids)) == 30
    js = cl.assert_done_once(timeout=90)
    assert len(js) == 30 and all(j.attempts == 1 for j in js)
    assert len({j.worker for j in js}) >= 2  # shared out between the workers
    want = sqlite_reference(tmp_path, SMALL)
    with cl.client("mes", "b") as c:
        got = [summary(review_of(c, sid)) for sid in sids]
    for i, (g, w) in enumerate(zip(got, want)):
        assert g["status"] == w["status"] and g["attempted"] == w["attempted"], (i, g, w)
        assert g["cost"] == pytest.approx(w["cost"], rel=1e-9), (i, g, w)


def _owner(cl: Cluster, job) -> str | None:
    """The Cluster process (by name) whose process group runs ``job`` (its
    worker column is host:pid of a consumer's worker process)."""
    import os

    if not job.worker:
        return None
    try:
        pgid = os.getpgid(int(job.worker.rsplit(":", 1)[1]))
    except ProcessLookupError:
        return None
    return next((n for n, p in cl.procs.items() if p.pid == pgid), None)


def _running(cl: Cluster, job_id: int, owner: str):
    j = cl.job(job_id)
    return j if j.status == "running" and _owner(cl, j) == owner else None


def test_sigkill_and_sigterm_mid_job_every_job_finishes_once(cluster):
    cl = cluster
    cl.start_app("a")
    with cl.client("mes", "a") as c:
        for i in range(2):
            r = c.post("/sessions", json={"scenario": SLOW, "title": f"slow {i}"})
            assert r.status_code == 201, r.text
    a, b = (j.id for j in cl.jobs())
    # one job each: a consumer with one process takes one task at a time
    cl.start_worker("killed")
    ja = wait_for(lambda: _running(cl, a, "killed") or _running(cl, b, "killed"), 30,
                  step=0.1, what="a job running on the first worker")
    if ja.id == b:
        a, b = b, a
    cl.start_worker("stopped")
    wait_for(lambda: _running(cl, b, "stopped"), 30, step=0.1,
             what="the other job running on the second worker")
    beat = cl.job(a).heartbeat_at
    wait_for(lambda: cl.job(a).heartbeat_at > beat, 5, what="a heartbeat of the first")

    cl.kill("killed", signal.SIGKILL)       # the machine dies: no word to anyone
    cl.signal("stopped", signal.SIGTERM)    # an orderly stop: the job goes back at once
    t0 = time.monotonic()
    jb = wait_for(lambda: (j := cl.job(b)).status == "queued" and j, 10, step=0.05,
                  what="the SIGTERMed job back in the queue")
    assert time.monotonic() - t0 < 2.0 and jb.attempts == 1
    assert cl.procs["stopped"].wait(15) == 0, cl.log("stopped")
    assert cl.job(a).status == "running"  # nobody has noticed yet

    cl.start_worker("rescue")  # its reaper re-queues a after stale_s
    js = {j.id: j for j in cl.assert_done_once(timeout=60)}
    assert js[a].attempts == 2 and js[b].attempts == 2, js
    assert _owner(cl, js[a]) == "rescue" and _owner(cl, js[b]) == "rescue"
    assert f"re-queued [{a}] (stale heartbeat)" in cl.log("rescue")
    time.sleep(1.0)  # and nothing plans them again
    assert {j.id: j.attempts for j in cl.jobs()} == {a: 2, b: 2}
    assert cl.integrity()["reviews"] == {js[a].revision_id: 1, js[b].revision_id: 1}


def test_redis_keys_lost_while_queued_then_the_reaper_puts_every_job_back(cluster,
                                                                            queue_name):
    cl = cluster
    cl.start_app("a")
    with cl.client("mes", "a") as c:
        for doc in SMALL[:6]:
            assert c.post("/sessions", json={"scenario": doc}).status_code == 201
    keys = redis_keys(queue_name)
    assert f"huey.redis.{queue_name}" in keys, keys  # the queue's key carries the name
    assert all(queue_name in k for k in keys)
    assert delete_redis_keys(queue_name) >= 1  # only this test's keys
    assert redis_keys(queue_name) == []
    assert [j.status for j in cl.jobs()] == ["queued"] * 6

    t0 = time.monotonic()
    cl.start_worker("w1")
    cl.start_worker("w2")
    js = cl.assert_done_once(timeout=60)
    assert all(j.attempts == 1 for j in js)
    assert time.monotonic() - t0 < 30
    logs = cl.log("w1") + cl.log("w2")
    assert "(not in the queue)" in logs


def test_same_idempotency_key_to_two_apps_at_once_gives_one_session(cluster):
    cl = cluster
    cl.start_app("a")
    cl.start_app("b")
    ca, cb = cl.client("mes", "a"), cl.client("mes", "b")
    try:
        for attempt in range(5):
            key = f"order-{attempt}"
            body = {"scenario": SMALL[attempt], "title": key}
            barrier = threading.Barrier(2)

            def post(c):
                barrier.wait(10)
                return c.post("/sessions", json=body, headers={"Idempotency-Key": key})

            with ThreadPoolExecutor(2) as pool:
                ra, rb = pool.map(post, (ca, cb))
            assert ra.json()["id"] == rb.json()["id"], (ra.text, rb.text)
            assert sorted((ra.status_code, rb.status_code)) == [200, 201], (ra.text, rb.text)
        with cl.factory() as db:
            from sqlalchemy import func, select

            from app.sessions.models import PlanningSession

            assert db.scalar(select(func.count()).select_from(PlanningSession)) == 5
        assert len(cl.jobs()) == 5
    finally:
        ca.close()
        cb.close()


def test_the_postgresql_queue_by_url(cluster_factory):
    cl = cluster_factory(queue="postgres")
    cl.start_app("a")
    cl.start_worker("w")
    with cl.client("mes", "a") as c:
        sids = [c.post("/sessions", json={"scenario": d}).json()["id"] for d in SMALL[:3]]
        js = cl.assert_done_once(timeout=60)
        assert [summary(review_of(c, s))["status"] for s in sids] == ["optimal"] * 3
    assert all(j.attempts == 1 for j in js)
