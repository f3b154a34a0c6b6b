"""The real thing: ``fetchwise worker`` consumer processes on a temporary
SQLite queue and database.

* SIGKILL mid-job (the worker's whole process group, as a dying machine):
  a second worker's reaper re-queues the job once its heartbeat is stale
  (FETCHWISE_STALE_S=2 here), and the job finishes exactly once: one
  review, one set of plan rows, attempts 2.
* SIGTERM mid-job: the job is back to queued at once (no waiting for the
  reaper), and the next worker plans it.
"""

from __future__ import annotations

import signal
import time

from sqlalchemy import func, select

from app.jobs import service as jobs
from app.sessions.models import PlanRow, ReviewDoc
from planner.presets import random_document

from .worker_fixtures import make_app_db, wait_for, worker_processes  # noqa: F401

# a scenario that plans for a few seconds with one process (about 5 s here)
SLOW = dict(n_goals=9, seed=1, window_minutes=(10, 25), samples=300)
QUICK = dict(n_goals=5, seed=3, samples=150)


def _setup(tmp_path, doc, **settings):
    app_db = make_app_db(tmp_path, huey_immediate=False, heartbeat_s=0.3, stale_s=2.0,
                         **settings)
    sid, (r0,) = app_db.add_session(doc)
    job_id = app_db.add_job(sid, r0)
    jobs.enqueue(job_id, settings=app_db.settings)
    return app_db, job_id, r0


def _running(app_db, job_id):
    job = app_db.job(job_id)
    return job if job.status == "running" and job.heartbeat_at is not None else None


def _counts(app_db, revision_id):
    with app_db.session() as db:
        return (db.scalar(select(func.count()).select_from(ReviewDoc)
                          .where(ReviewDoc.revision_id == revision_id)),
                db.scalar(select(func.count()).select_from(PlanRow)
                          .where(PlanRow.revision_id == revision_id)))


def test_sigkill_mid_job_then_a_second_worker_finishes_it_exactly_once(tmp_path,
                                                                       worker_processes):
    app_db, job_id, r0 = _setup(tmp_path, random_document(**SLOW))
    first = worker_processes(app_db.env)
    job = wait_for(lambda: _running(app_db, job_id), 15, what="the first worker to start")
    assert job.attempts == 1
    # let it beat at least once more, then kill everything it started
    beat = job.heartbeat_at
    wait_for(lambda: app_db.job(job_id).heartbeat_at > beat, 5, what="a heartbeat")
    first.kill_group(signal.SIGKILL)
    assert first.wait(5) == -signal.SIGKILL
    killed_at = time.monotonic()
    assert app_db.job(job_id).status == "running"  # the row still says so: nobody is left

    second = worker_processes(app_db.env)
    # the reaper's 2 s, a worker's start and the whole review again: 12 s
    # alone on a slow day, twice that beside the rest of the suite
    done = wait_for(lambda: app_db.job(job_id).status in jobs.TERMINAL and app_db.job(job_id),
                    90, step=0.1, what="the job to finish on the second worker")
    assert done.status == "succeeded", second.log()
    assert done.attempts == 2
    assert time.monotonic() - killed_at >= app_db.settings.stale_s  # the reaper waited
    assert done.worker.split(":")[-1] != job.worker.split(":")[-1]
    docs, plans = _counts(app_db, r0)
    assert docs == 1 and plans >= 1
    assert f"re-queued [{job_id}] (stale heartbeat)" in second.log()
    # and nothing runs it again: the queue is empty and the row final
    time.sleep(1.0)
    assert app_db.job(job_id).attempts == 2 and _counts(app_db, r0) == (docs, plans)


def test_sigterm_requeues_at_once_and_the_next_worker_plans_it(tmp_path, worker_processes):
    """With a re-solve pool (FETCHWISE_WORKERS=2), stopped in its re-solves:
    the pool is cancelled and closed, and the worker exits promptly."""
    app_db, job_id, r0 = _setup(tmp_path, random_document(**SLOW), workers=2)
    first = worker_processes(app_db.env)
    wait_for(lambda: (app_db.job(job_id).progress or {}).get("phase") in (
        "sensitivity", "counterfactuals"), 60, what="the job's re-solves")
    first.signal(signal.SIGTERM)
    t0 = time.monotonic()
    job = wait_for(lambda: (j := app_db.job(job_id)).status == "queued" and j, 5,
                   what="the job back in the queue")
    requeued_after = time.monotonic() - t0
    assert requeued_after < app_db.settings.stale_s  # not the reaper: at once
    assert job.attempts == 1 and job.worker is None
    assert first.wait(5) == 0, first.log()  # the worker stopped, its pool too
    assert _counts(app_db, r0) == (0, 0)

    second = worker_processes(app_db.env)
    # the whole review again (about 7 s alone; the full suite on 2 cores can
    # triple it): a liveness bound, not a timing
    done = wait_for(lambda: app_db.job(job_id).status in jobs.TERMINAL and app_db.job(job_id),
                    90, step=0.1, what="the job to finish")
    assert done.status == "succeeded", second.log()
    assert done.attempts == 2
    assert _counts(app_db, r0)[0] == 1


def test_a_worker_plans_queued_jobs_with_a_re_solve_pool(tmp_path, worker_processes):
    """The review's pool forks from the worker process (not daemonic)."""
    app_db, job_id, r0 = _setup(tmp_path, random_document(**QUICK), workers=2)
    worker_processes(app_db.env)
    done = wait_for(lambda: app_db.job(job_id).status in jobs.TERMINAL and app_db.job(job_id),
                    15, step=0.1, what="the job to finish")
    assert (done.status, done.attempts, done.error) == ("succeeded", 1, None)
    assert done.progress and done.progress["phase"]
    assert _counts(app_db, r0)[0] == 1
