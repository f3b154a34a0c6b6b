"""Regression tests of the review's defects in the jobs, the worker and the
sessions service: a lost approval race is a 409, a queue that refuses after
the commit is not a 500, the heartbeat covers the instance build, the
session's status follows a cancel / a reaper's failure / a retry, a planned
revision is not re-planned by a retry, cancel is one UPDATE and a finished
job refuses it, a job's error is client-safe, the retry hint names the job,
and a workcell whose probe goal is refused is stored resolved."""

from __future__ import annotations

import threading
import time
from datetime import timedelta

import pytest
from sqlalchemy import event, select, update

import app.convert as convert
import app.worker.planning as planning
from app.auth.service import Principal
from app.config import Settings
from app.db import utcnow
from app.errors import Conflict
from app.jobs import service as jobs
from app.jobs.models import Job
from app.sessions import service as sessions
from app.sessions.models import Approval, PlanningSession, ReviewDoc
from app.workcells import service as workcells
from app.worker.planning import run_plan_job
from app.worker.queue import get_tasks, pending_job_ids
from app.worker.reaper import reap_once
from planner.presets import random_document
from planner.scenario import parse_scenario

from .conftest import make_api, small_scenario
from .worker_fixtures import app_db, make_app_db  # noqa: F401

V = "/api/v1"
REFUSING = "redis://127.0.0.1:1/0"  # nothing listens on port 1


def small_doc():
    return random_document(n_goals=4, seed=2, samples=100)


def session_status(app_db, sid):
    with app_db.session() as db:
        return db.get(PlanningSession, sid).status


# 1 -------------------------------------------------------------------------


def test_a_lost_approval_race_is_409_not_500(tmp_path):
    """Both approvals passed every check before either wrote; the loser's
    INSERT collides with the winner's committed approval."""
    api = make_api(tmp_path)
    with api.client:
        sid = api.post(f"{V}/sessions", json={"scenario": small_scenario()}).json()["id"]
        who = Principal(name="op", role="operator", kind="user")
        with api.db() as db1, api.db() as db2:
            s1, s2 = db1.get(PlanningSession, sid), db2.get(PlanningSession, sid)
            won = []

            @event.listens_for(db2, "do_orm_execute")
            def _meanwhile(state):  # db1 approves after db2's checks read the session
                if not won and state.is_select and "review" in str(state.statement).lower():
                    won.append(sessions.approve(db=db1, principal=who, session=s1, revision=0,
                                                choice=1))

            with pytest.raises(Conflict):
                sessions.approve(db=db2, principal=who, session=s2, revision=0, choice=1)
            assert won
        with api.db() as db:
            assert len(db.scalars(select(Approval)).all()) == 1
    api.app.state.engine.dispose()


# 2 -------------------------------------------------------------------------


def test_a_refusing_queue_after_the_commit_is_not_a_500(tmp_path):
    api = make_api(tmp_path, immediate=False, queue_url=REFUSING)
    with api.client:
        r = api.post(f"{V}/sessions", json={"scenario": small_scenario()})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        with api.db() as db:
            job = db.scalar(select(Job).where(Job.session_id == sid))
            assert job.status == "queued"
            assert len(db.scalars(select(PlanningSession)).all()) == 1
            db.execute(update(Job).values(enqueued_at=utcnow() - timedelta(seconds=60)))
            db.commit()
        # once a reachable queue is configured, the reaper enqueues it
        good = Settings(data_dir=tmp_path, database_url=api.settings.db_url,
                        queue_url=f"sqlite:///{tmp_path / 'queue.db'}", huey_immediate=False)
        assert reap_once(good)["enqueued"] == [job.id]
        assert pending_job_ids(get_tasks(good)) == {job.id}
    api.app.state.engine.dispose()


# 3 -------------------------------------------------------------------------


def test_a_slow_instance_build_is_not_reaped(tmp_path, monkeypatch):
    app_db = make_app_db(tmp_path, heartbeat_s=0.2, stale_s=1.0)
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    real = convert.revision_instance

    def slow(*a, **kw):
        time.sleep(2.5)  # longer than stale_s
        return real(*a, **kw)

    monkeypatch.setattr(convert, "revision_instance", slow)
    reaped: list[int] = []
    stop = threading.Event()

    def reaper():
        while not stop.is_set():
            with app_db.session() as db:
                reaped.extend(jobs.reap_stale(db=db, stale_s=app_db.settings.stale_s))
            stop.wait(0.1)

    t = threading.Thread(target=reaper, daemon=True)
    t.start()
    try:
        assert run_plan_job(job_id, settings=app_db.settings) == "succeeded"
    finally:
        stop.set()
        t.join(5)
    assert reaped == []
    job = app_db.job(job_id)
    assert (job.status, job.attempts) == ("succeeded", 1)


# 4 -------------------------------------------------------------------------


def test_cancel_of_a_queued_job_fails_its_session(app_db):
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    with app_db.session() as db:
        jobs.request_cancel(db=db, job=db.get(Job, job_id))
    assert session_status(app_db, sid) == "failed"


def test_cancel_of_an_old_revisions_job_leaves_the_session(app_db):
    doc = small_doc()
    sid, (r0, r1) = app_db.add_session(doc, (doc,))  # current revision 1
    job_id = app_db.add_job(sid, r0)
    with app_db.session() as db:
        jobs.request_cancel(db=db, job=db.get(Job, job_id))
    assert session_status(app_db, sid) == "planning"


def test_the_reaper_failing_a_job_fails_its_session(app_db):
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    with app_db.session() as db:
        assert jobs.claim(db=db, job_id=job_id) == 1
        db.execute(update(Job).where(Job.id == job_id)
                   .values(attempts=jobs.MAX_ATTEMPTS,
                           heartbeat_at=utcnow() - timedelta(seconds=60)))
    with app_db.session() as db:
        assert jobs.reap_stale(db=db, stale_s=5) == []
    assert app_db.job(job_id).status == "failed"
    assert session_status(app_db, sid) == "failed"


def test_retry_puts_the_session_back_to_planning(tmp_path):
    app_db = make_app_db(tmp_path, huey_immediate=False)
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    with app_db.session() as db:
        jobs.claim(db=db, job_id=job_id)
        jobs.finish(db=db, job_id=job_id, attempt=1, status="failed", error="x")
        db.execute(update(PlanningSession).values(status="failed"))
    with app_db.session() as db:
        jobs.retry(db=db, job=db.get(Job, job_id), settings=app_db.settings)
    assert session_status(app_db, sid) == "planning"
    assert app_db.job(job_id).status == "queued"


# 5 -------------------------------------------------------------------------


def test_retry_of_a_cancelled_job_with_a_stored_review_is_409(tmp_path):
    app_db = make_app_db(tmp_path, huey_immediate=False)
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    assert run_plan_job(job_id, settings=app_db.settings) == "succeeded"
    with app_db.session() as db:  # as if it had been cancelled with its best plan
        db.execute(update(Job).where(Job.id == job_id).values(status="cancelled"))
        db.execute(update(ReviewDoc).values(status="cancelled"))
        before = db.scalar(select(ReviewDoc.id))
    with app_db.session() as db:
        with pytest.raises(jobs.JobStateError) as e:
            jobs.retry(db=db, job=db.get(Job, job_id), settings=app_db.settings)
        assert e.value.status == 409 and "new revision" in str(e.value)
    assert app_db.job(job_id).status == "cancelled"
    with app_db.session() as db:
        assert db.scalar(select(ReviewDoc.id)) == before
        assert db.get(PlanningSession, sid).status == "ready"


# 6 -------------------------------------------------------------------------


@pytest.mark.parametrize("status", ["succeeded", "failed", "cancelled"])
def test_cancel_of_a_finished_job_is_409(app_db, status):
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    with app_db.session() as db:
        db.execute(update(Job).where(Job.id == job_id).values(status=status))
    with app_db.session() as db:
        with pytest.raises(jobs.JobStateError) as e:
            jobs.request_cancel(db=db, job=db.get(Job, job_id))
        assert e.value.status == 409
    job = app_db.job(job_id)
    assert job.status == status and not job.cancel_requested


def test_cancel_is_one_update(app_db):
    """A reaper moving the job between two statements cannot make the cancel
    lost: there is exactly one UPDATE of the job."""
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    with app_db.session() as db:
        jobs.claim(db=db, job_id=job_id)
    statements = []
    with app_db.session() as db:
        event.listen(db.get_bind(), "before_cursor_execute",
                     lambda conn, cur, stmt, *a: statements.append(stmt))
        jobs.request_cancel(db=db, job=db.get(Job, job_id))
    updates = [s for s in statements if s.lstrip().upper().startswith("UPDATE JOB")]
    assert len(updates) == 1
    job = app_db.job(job_id)
    assert job.status == "running" and job.cancel_requested


# 8 -------------------------------------------------------------------------


def test_a_jobs_error_is_client_safe(app_db, monkeypatch, caplog):
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    secret = "SELECT password FROM users WHERE x = '/srv/secret/path'"

    def broken(inst, **kw):
        raise RuntimeError(secret)

    monkeypatch.setattr(planning, "review", broken)
    with caplog.at_level("ERROR", logger="fetchwise.worker"):
        assert run_plan_job(job_id, settings=app_db.settings) == "failed"
    err = app_db.job(job_id).error
    assert secret not in err and "/srv" not in err
    assert err.startswith("internal error while planning (logged as ")
    ref = err.rsplit(" ", 1)[1].rstrip(")")
    logged = [r for r in caplog.records if ref in r.getMessage()]
    assert logged and logged[0].exc_info and secret in str(logged[0].exc_info[1])


# 9 -------------------------------------------------------------------------


def test_the_retry_hint_names_the_job(tmp_path):
    api = make_api(tmp_path, immediate=False)
    with api.client:
        sid = api.post(f"{V}/sessions", json={"scenario": small_scenario()}).json()["id"]
        with api.db() as db:
            job = db.scalar(select(Job).where(Job.session_id == sid))
            db.execute(update(Job).values(status="failed", error="boom"))
            db.commit()
        r = api.get(f"{V}/sessions/{sid}/revisions/0/review")
        assert r.status_code == 409
        assert f"/api/v1/jobs/{job.id}/retry" in r.json()["detail"]
        assert "{id}" not in r.json()["detail"]
    api.app.state.engine.dispose()


# 11 ------------------------------------------------------------------------


def test_a_workcell_whose_probe_goal_is_refused_is_stored_resolved(monkeypatch):
    doc = small_doc()
    parts = {k: v for k, v in doc.items() if k not in ("goals", "cost", "simulation")}
    # the reference: the planner's own resolution of the parts with a real goal
    full = parse_scenario({**parts, "goals": doc["goals"]}).model_dump(mode="json")
    monkeypatch.setattr(workcells, "_probe_goal", lambda d: {
        "id": "__probe__", "item": "no-such-item", "destination": "nowhere",
        "t_min": 0, "t_max": 1})
    got = workcells.validate_parts(parts)
    assert got == {k: full[k] for k in got}
    assert set(got) == {"name"} | set(workcells.PARTS) | set(workcells.OPTIONAL_PARTS)
    assert got["cost"] == full["cost"] and got["simulation"] == full["simulation"]
