"""The job service and the planning job, in process (no consumer): job
transitions as conditional UPDATEs (two claims, one wins; two reapers, one
re-queues), plan_job storing the whole review equal to planner.review.review
on the same scenario, reuse for an equal scenario, cancel keeping the best
plan, a failed job keeping its error and a retry planning it."""

from __future__ import annotations

import threading
from datetime import timedelta

import numpy as np
import pytest
from sqlalchemy import func, select, update

import app.worker.planning as planning
from app.db import utcnow
from app.jobs import service as jobs
from app.jobs.models import Job
from app.sessions.models import PlanningSession, PlanRow, ReviewDoc, SensitivityRowDB
from app.worker.planning import run_plan_job
from app.worker.queue import get_tasks, pending_job_ids
from app.worker.reaper import reap_once
from planner.plan import Instance, evaluate
from planner.presets import random_document, random_scenario
from planner.refine import apply_input, relax_deadline
from planner.review import review

from .worker_fixtures import app_db, make_app_db, scenario_doc  # noqa: F401

SMALL = dict(n_goals=5, seed=3, samples=150)


def small_doc(**kw):
    return random_document(**{**SMALL, **kw})


def race(n: int, fn):
    """Run fn(i) in n threads started together; the results in order."""
    barrier = threading.Barrier(n)
    out = [None] * n

    def run(i):
        barrier.wait()
        out[i] = fn(i)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return out


def stored(app_db, revision_id):
    with app_db.session() as db:
        docs = db.execute(select(ReviewDoc).where(ReviewDoc.revision_id == revision_id)
                          ).scalars().all()
        plans = db.execute(select(PlanRow).where(PlanRow.revision_id == revision_id)
                           .order_by(PlanRow.k)).scalars().all()
        sens = db.execute(select(SensitivityRowDB).where(SensitivityRowDB.revision_id ==
                                                         revision_id)).scalars().all()
        return docs, plans, sens


# ---------------------------------------------------------------------------
# transitions


def test_two_claims_one_wins(app_db):
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)

    def claim(i):
        with app_db.session() as db:
            return jobs.claim(db=db, job_id=job_id, worker=f"w{i}")

    results = race(4, claim)
    assert sorted(results, key=lambda x: x or 0) == [None, None, None, 1]
    job = app_db.job(job_id)
    assert (job.status, job.attempts) == ("running", 1)
    assert job.worker == f"w{results.index(1)}"


def test_a_reaped_attempt_can_no_longer_write(app_db):
    """The fence: after the reaper gave the job to attempt 2, attempt 1 can
    neither heartbeat nor finish."""
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    with app_db.session() as db:
        assert jobs.claim(db=db, job_id=job_id) == 1
        db.execute(update(Job).where(Job.id == job_id)
                   .values(heartbeat_at=utcnow() - timedelta(seconds=60)))
    with app_db.session() as db:
        assert jobs.reap_stale(db=db, stale_s=30) == [job_id]
    with app_db.session() as db:
        assert jobs.claim(db=db, job_id=job_id) == 2
    with app_db.session() as db:
        assert not jobs.heartbeat(db=db, job_id=job_id, attempt=1)
        assert not jobs.finish(db=db, job_id=job_id, attempt=1, status="succeeded")
        assert jobs.finish(db=db, job_id=job_id, attempt=2, status="succeeded")
    assert app_db.job(job_id).status == "succeeded"


def test_two_reapers_requeue_each_stale_job_exactly_once(app_db):
    sid, (r0,) = app_db.add_session(small_doc())
    ids = [app_db.add_job(sid, r0) for _ in range(12)]
    fresh = app_db.add_job(sid, r0)
    old = utcnow() - timedelta(seconds=10)
    with app_db.session() as db:
        for job_id in ids + [fresh]:
            assert jobs.claim(db=db, job_id=job_id) == 1
        db.execute(update(Job).where(Job.id.in_(ids)).values(heartbeat_at=old))

    def reap(i):
        with app_db.session() as db:
            return jobs.reap_stale(db=db, stale_s=2)

    a, b = race(2, reap)
    assert not set(a) & set(b)
    assert sorted(a + b) == sorted(ids)
    with app_db.session() as db:
        status = dict(db.execute(select(Job.id, Job.status)).all())
    assert all(status[i] == "queued" for i in ids)
    assert status[fresh] == "running"  # its heartbeat is recent
    with app_db.session() as db:  # and a second pass finds nothing
        assert jobs.reap_stale(db=db, stale_s=2) == []


def test_cancel_of_a_queued_job_is_immediate_and_retry_requeues(app_db):
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    with app_db.session() as db:
        job = jobs.request_cancel(db=db, job=db.get(Job, job_id))
        assert job.status == "cancelled" and job.finished_at is not None
    # a worker that gets the task now does nothing
    assert run_plan_job(job_id, settings=app_db.settings) == "not-claimed"
    with app_db.session() as db:
        with pytest.raises(jobs.JobStateError) as e:
            jobs.retry(db=db, job=db.get(Job, jobs.create_job(
                db=db, session_id=sid, revision=db.get(planning.Revision, r0)).id),
                settings=app_db.settings)
        assert e.value.status == 409


def test_job_dict_has_the_keys_of_api_md(app_db):
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    d = jobs.job_dict(app_db.job(job_id))
    assert set(d) == {"id", "session", "revision", "status", "attempts", "progress", "error",
                      "created_at", "started_at", "finished_at", "heartbeat_at"}
    assert d["status"] == "queued" and d["created_at"].endswith("Z")


# ---------------------------------------------------------------------------
# planning


def test_plan_job_stores_the_whole_review_equal_to_the_planner(app_db):
    doc = small_doc()
    sid, (r0,) = app_db.add_session(doc)
    job_id = app_db.add_job(sid, r0)
    assert run_plan_job(job_id, settings=app_db.settings) == "succeeded"

    ref = review(Instance.build(random_scenario(**SMALL)), workers=1)
    (rd,), plans, sens = stored(app_db, r0)
    d = rd.document
    assert d["revision"] == 0 and rd.status == ref.result.status.value
    assert set(ref.to_dict()) <= set(d)
    assert d["best"]["actions"] == [list(a) for a in ref.best.actions]
    assert d["best"]["cost"] == pytest.approx(ref.best.cost)
    assert [p["cost"] for p in d["diverse"]] == pytest.approx([p.cost for p in ref.diverse])
    assert d["band_size"] == len(ref.result.band)
    assert d["sensitivity"]["rows"] == [r.to_dict() for r in ref.sensitivity.rows]
    assert d["skipped"] == [c.to_dict() for c in ref.skipped]
    # the queryable rows: one per diverse plan, one per sensitivity row
    assert [p.k for p in plans] == list(range(1, len(ref.diverse) + 1))
    for row, p in zip(plans, ref.diverse):
        assert row.actions == [list(a) for a in p.actions]
        assert (row.cost, row.human_cost, row.robot_cost) == pytest.approx(
            (p.cost, p.human_cost, p.robot_cost))
        assert row.attempted == list(p.attempted) and row.skipped == list(p.skipped)
    assert sorted((r.goal, r.relaxed_t_max, r.plan_changed) for r in sens) == sorted(
        (r.goal, r.relaxed_t_max, r.plan_changed) for r in ref.sensitivity.rows)
    # a dispatch document per diverse plan, made when planned
    assert [x["source"]["choice"] for x in rd.dispatches] == list(range(1, len(plans) + 1))
    assert rd.dispatches[0]["cost"]["total"] == pytest.approx(ref.best.cost)
    job = app_db.job(job_id)
    assert (job.status, job.attempts, job.error) == ("succeeded", 1, None)
    assert job.finished_at >= job.started_at
    with app_db.session() as db:
        assert db.get(PlanningSession, sid).status == "ready"
    # the same job delivered again stores nothing more
    with app_db.session() as db:
        db.execute(update(Job).where(Job.id == job_id).values(status="queued"))
    assert run_plan_job(job_id, settings=app_db.settings) == "reused"
    assert len(stored(app_db, r0)[0]) == 1 and len(stored(app_db, r0)[1]) == len(plans)


def test_revision_on_revision_0s_samples_and_reuse_for_an_equal_scenario(app_db, monkeypatch):
    s0 = random_scenario(**SMALL)
    g = s0.goals[0]
    s1 = apply_input(s0, relax_deadline(g.id, g.t_max + 600))
    d0, d1 = scenario_doc(s0), scenario_doc(s1)
    sid, (r0, r1, r2) = app_db.add_session(d0, (d1, d0))  # revision 2 = undo to 0
    calls = []
    real = planning.review
    monkeypatch.setattr(planning, "review", lambda inst, **kw: calls.append(inst) or
                        real(inst, **kw))
    for r in (r0, r1, r2):
        assert run_plan_job(app_db.add_job(sid, r), settings=app_db.settings) in (
            "succeeded", "reused")
    assert len(calls) == 2  # revision 2 was not planned
    # revision 1 planned on revision 0's world samples
    assert np.array_equal(calls[1].world.T, Instance.build(s0).world.T)
    assert calls[1].scenario == s1
    ref = review(Instance.build(s0).with_scenario(s1), workers=1)
    (doc1,), _, _ = stored(app_db, r1)
    assert doc1.document["best"]["cost"] == pytest.approx(ref.best.cost)
    (doc0,), plans0, sens0 = stored(app_db, r0)
    (doc2,), plans2, sens2 = stored(app_db, r2)
    assert doc2.document["revision"] == 2
    assert {**doc2.document, "revision": 0} == doc0.document
    assert [x["source"]["revision"] for x in doc2.dispatches] == [2] * len(plans0)
    assert [(p.k, p.actions, p.cost) for p in plans2] == [(p.k, p.actions, p.cost)
                                                         for p in plans0]
    assert len(sens2) == len(sens0)


def test_cancel_keeps_the_best_plan_so_far(tmp_path):
    app_db = make_app_db(tmp_path, solve_time_limit=60)
    scenario = random_scenario(10, 1, window_minutes=(10, 25), samples=300)
    sid, (r0,) = app_db.add_session(scenario_doc(scenario))
    job_id = app_db.add_job(sid, r0)

    def cancel_when_a_plan_is_known():
        while True:
            job = app_db.job(job_id)
            if job.progress and job.progress.get("incumbent_cost") is not None:
                with app_db.session() as db:
                    jobs.request_cancel(db=db, job=db.get(Job, job_id))
                return
            threading.Event().wait(0.05)

    t = threading.Thread(target=cancel_when_a_plan_is_known, daemon=True)
    t.start()
    assert run_plan_job(job_id, settings=app_db.settings) == "cancelled"
    t.join(5)
    job = app_db.job(job_id)
    assert job.status == "cancelled" and job.cancel_requested and job.attempts == 1
    (rd,), plans, _ = stored(app_db, r0)
    assert rd.status == "cancelled" and plans
    # the kept plan is a real plan of the scenario, with the cost stored
    ev = evaluate(Instance.build(scenario), [tuple(a) for a in plans[0].actions])
    assert ev.feasible and ev.cost == pytest.approx(plans[0].cost)
    assert rd.document["elapsed_s"] < 20  # it stopped, not ran to the end
    with app_db.session() as db:
        assert db.get(PlanningSession, sid).status == "ready"  # a plan can be approved


def test_a_failed_job_keeps_its_error_and_retry_plans_it(app_db, monkeypatch):
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    real = planning.review
    failures = [RuntimeError("the solver fell over")]

    def flaky(inst, **kw):
        if failures:
            raise failures.pop()
        return real(inst, **kw)

    monkeypatch.setattr(planning, "review", flaky)
    assert run_plan_job(job_id, settings=app_db.settings) == "failed"
    job = app_db.job(job_id)
    # the client sees a reference to the log, not the exception's text
    assert job.status == "failed" and job.error.startswith("internal error while planning")
    assert "fell over" not in job.error
    assert stored(app_db, r0)[0] == []
    with app_db.session() as db:
        assert db.get(PlanningSession, sid).status == "failed"
    # the error stays until a retry; retrying runs it again (huey immediate:
    # at the commit)
    assert app_db.job(job_id).error
    with app_db.session() as db:
        jobs.retry(db=db, job=db.get(Job, job_id), settings=app_db.settings)
    job = app_db.job(job_id)
    assert (job.status, job.attempts, job.error) == ("succeeded", 2, None)
    assert len(stored(app_db, r0)[0]) == 1
    with app_db.session() as db:
        assert db.get(PlanningSession, sid).status == "ready"
        with pytest.raises(jobs.JobStateError):
            jobs.retry(db=db, job=db.get(Job, job_id), settings=app_db.settings)


def test_an_invalid_stored_scenario_fails_with_the_planners_message(app_db):
    doc = small_doc()
    bad = {**doc, "goals": [{**doc["goals"][0], "t_max": doc["goals"][0]["t_min"] - 10}]
           + doc["goals"][1:]}
    sid, (r0, r1) = app_db.add_session(doc, (bad,))
    job_id = app_db.add_job(sid, r1)
    assert run_plan_job(job_id, settings=app_db.settings) == "failed"
    err = app_db.job(job_id).error
    assert err.startswith("ScenarioError") and "goals[0].t_max" in err


# ---------------------------------------------------------------------------
# the reaper's second duty: queued jobs that are not in the queue


def test_a_queued_job_missing_from_the_queue_is_enqueued_again(tmp_path):
    app_db = make_app_db(tmp_path, huey_immediate=False)
    sid, (r0,) = app_db.add_session(small_doc())
    job_id = app_db.add_job(sid, r0)
    jobs.enqueue(job_id, settings=app_db.settings)
    tasks = get_tasks(app_db.settings)
    assert pending_job_ids(tasks) == {job_id}
    tasks.huey.flush()  # the queue lost it
    assert pending_job_ids(tasks) == set()
    assert reap_once(app_db.settings) == {"requeued": [], "enqueued": []}  # not old yet
    with app_db.session() as db:
        db.execute(update(Job).values(enqueued_at=utcnow() - timedelta(seconds=5)))
    # the reaper loop enqueues only a job missing on two passes in a row (a
    # task a worker has just taken but not yet claimed is not doubled)
    memory: set[int] = set()
    assert reap_once(app_db.settings, missing_before=memory)["enqueued"] == []
    assert memory == {job_id} and pending_job_ids(tasks) == set()
    assert reap_once(app_db.settings, missing_before=memory) == {"requeued": [],
                                                                 "enqueued": [job_id]}
    assert pending_job_ids(tasks) == {job_id}
    tasks.huey.flush()
    with app_db.session() as db:
        db.execute(update(Job).values(enqueued_at=utcnow() - timedelta(seconds=5)))
    assert reap_once(app_db.settings) == {"requeued": [], "enqueued": [job_id]}
    assert pending_job_ids(tasks) == {job_id}
    with app_db.session() as db:  # in the queue again: left alone, even when old
        db.execute(update(Job).values(enqueued_at=utcnow() - timedelta(seconds=5)))
    assert reap_once(app_db.settings) == {"requeued": [], "enqueued": []}
    with app_db.session() as db:
        assert db.scalar(select(func.count()).select_from(Job)) == 1
