"""Jobs: the app's own record of each planning run.

huey delivers a task at most once (a worker killed mid-task loses it), so the
job row, not the queue, is the truth: status, attempts, heartbeat, progress.
Every transition of a job is ONE conditional UPDATE on its row (``WHERE id =
? AND status = ...``); its rowcount says which process won, so two workers,
two reapers or a worker and a cancel can never both move a job.

    queued -> running -> succeeded | failed | cancelled
    running -> queued            (the reaper, a SIGTERM)
    failed | cancelled -> queued (retry)
    queued -> cancelled          (a cancel before it ran)

A running job is *fenced* by its attempt number: the worker that claimed
attempt n may heartbeat, report progress and finish only while the row still
says (running, n), so a worker that was presumed dead and comes back cannot
overwrite the run that replaced it.

No FastAPI here: the API, the worker, the commands and the tests call these.
"""

from __future__ import annotations

import os
import socket
from datetime import datetime, timedelta
from typing import Any, Optional

from sqlalchemy import event, func, select, update
from sqlalchemy.orm import Session

from ..config import Settings
from ..db import rfc3339, utcnow
from ..errors import AppError
from ..sessions.models import Revision
from .models import Job

TERMINAL = ("succeeded", "failed", "cancelled")
RETRYABLE = ("failed", "cancelled")
# a job whose worker died this many times is failed instead of re-queued
# (a scenario that kills its worker every time must not loop for ever)
MAX_ATTEMPTS = 5


class JobStateError(AppError):
    """The job is not in a state that allows this (409)."""

    status = 409
    title = "Conflict"


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"[:200]


# ---------------------------------------------------------------------------
# Creating and handing to the queue


def create_job(*, db: Session, session_id: int, revision: Revision) -> Job:
    """A queued job for ``revision`` (flushed, so it has an id).  Hand it to
    the queue with :func:`enqueue` after the transaction commits, or call
    :func:`enqueue_after_commit`."""
    now = utcnow()
    job = Job(session_id=session_id, revision_id=revision.id, revision=revision.number,
              status="queued", attempts=0, cancel_requested=False, created_at=now,
              enqueued_at=now)
    db.add(job)
    db.flush()
    return job


def enqueue(job_id: int, *, settings: Settings) -> None:
    """Give the job's id to huey.  Call it after the job row is committed: a
    worker that sees no queued row does nothing (and the reaper enqueues a
    queued job that never reached the queue again after ``stale_s``)."""
    from ..worker.queue import get_tasks  # the queue is imported only when used

    get_tasks(settings).plan_job(job_id)


def enqueue_after_commit(db: Session, job_id: int, *, settings: Settings) -> None:
    """Enqueue when ``db``'s transaction commits (never if it rolls back)."""

    def _after_commit(_session: Session) -> None:
        enqueue(job_id, settings=settings)

    event.listen(db, "after_commit", _after_commit, once=True)

    def _after_rollback(_session: Session) -> None:
        if event.contains(db, "after_commit", _after_commit):
            event.remove(db, "after_commit", _after_commit)

    event.listen(db, "after_soft_rollback", _after_rollback, once=True)


# ---------------------------------------------------------------------------
# What a client sees


def job_dict(job: Job) -> dict[str, Any]:
    """api.md's JOB."""
    return {
        "id": job.id,
        "session": job.session_id,
        "revision": job.revision,
        "status": job.status,
        "attempts": job.attempts,
        "progress": job.progress,
        "error": job.error,
        "created_at": rfc3339(job.created_at),
        "started_at": rfc3339(job.started_at),
        "finished_at": rfc3339(job.finished_at),
        "heartbeat_at": rfc3339(job.heartbeat_at),
    }


def _refresh(db: Session, job: Job) -> Job:
    db.refresh(job)
    return job


# ---------------------------------------------------------------------------
# Client transitions


def request_cancel(*, db: Session, job: Job) -> Job:
    """A queued job is cancelled at once; a running one gets
    ``cancel_requested`` (its search stops at the next check and keeps the
    best plan so far); a finished job is left as it is."""
    now = utcnow()
    won = db.execute(update(Job).where(Job.id == job.id, Job.status == "queued")
                     .values(status="cancelled", cancel_requested=True, finished_at=now)
                     ).rowcount
    if not won:
        db.execute(update(Job).where(Job.id == job.id, Job.status == "running")
                   .values(cancel_requested=True))
    db.flush()
    return _refresh(db, job)


def retry(*, db: Session, job: Job, settings: Settings) -> Job:
    """failed | cancelled -> queued, enqueued again when ``db`` commits;
    any other state: :class:`JobStateError`."""
    won = db.execute(update(Job).where(Job.id == job.id, Job.status.in_(RETRYABLE))
                     .values(status="queued", error=None, cancel_requested=False,
                             progress=None, started_at=None, finished_at=None,
                             heartbeat_at=None, worker=None, enqueued_at=utcnow())
                     ).rowcount
    if not won:
        db.refresh(job)
        raise JobStateError(f"job {job.id} is {job.status}; only a failed or cancelled job "
                            "can be retried", job=job.id, job_status=job.status)
    db.flush()
    enqueue_after_commit(db, job.id, settings=settings)
    return _refresh(db, job)


# ---------------------------------------------------------------------------
# Worker transitions (each its own conditional UPDATE; the caller commits)


def claim(*, db: Session, job_id: int, worker: Optional[str] = None) -> Optional[int]:
    """queued -> running.  Returns the attempt number this worker owns, or
    None when another process has the job (or it is no longer queued)."""
    now = utcnow()
    won = db.execute(update(Job).where(Job.id == job_id, Job.status == "queued")
                     .values(status="running", attempts=Job.attempts + 1, started_at=now,
                             heartbeat_at=now, finished_at=None, error=None,
                             worker=worker or worker_name())).rowcount
    if not won:
        return None
    return db.execute(select(Job.attempts).where(Job.id == job_id)).scalar_one()


def _mine(job_id: int, attempt: int):
    return (Job.id == job_id, Job.status == "running", Job.attempts == attempt)


def heartbeat(*, db: Session, job_id: int, attempt: int,
              progress: Optional[dict] = None) -> bool:
    """Refresh the heartbeat (and the progress); False when the job is no
    longer this worker's."""
    values: dict[str, Any] = {"heartbeat_at": utcnow()}
    if progress is not None:
        values["progress"] = progress
    return bool(db.execute(update(Job).where(*_mine(job_id, attempt)).values(**values)
                           ).rowcount)


def cancel_requested(*, db: Session, job_id: int) -> bool:
    return bool(db.execute(select(Job.cancel_requested).where(Job.id == job_id)).scalar())


def finish(*, db: Session, job_id: int, attempt: int, status: str,
           error: Optional[str] = None, progress: Optional[dict] = None) -> bool:
    """running (this attempt) -> succeeded | failed | cancelled."""
    assert status in TERMINAL
    values: dict[str, Any] = {"status": status, "error": error, "finished_at": utcnow()}
    if progress is not None:
        values["progress"] = progress
    return bool(db.execute(update(Job).where(*_mine(job_id, attempt)).values(**values)
                           ).rowcount)


def requeue(*, db: Session, job_id: int, attempt: int) -> bool:
    """running (this attempt) -> queued: a worker told to stop (SIGTERM)
    gives its job back at once."""
    return bool(db.execute(update(Job).where(*_mine(job_id, attempt))
                           .values(status="queued", worker=None, enqueued_at=utcnow())
                           ).rowcount)


# ---------------------------------------------------------------------------
# The reaper


def reap_stale(*, db: Session, stale_s: float, now: Optional[datetime] = None) -> list[int]:
    """Running jobs whose heartbeat is older than ``stale_s`` (their worker
    died): back to queued, or failed after :data:`MAX_ATTEMPTS`.  One
    conditional UPDATE ... RETURNING each, so of two reapers racing exactly
    one gets each job.  Returns the re-queued ids (the caller commits, then
    enqueues them)."""
    now = now or utcnow()
    cutoff = now - timedelta(seconds=stale_s)
    stale = (Job.status == "running", Job.heartbeat_at < cutoff)
    db.execute(update(Job).where(*stale, Job.attempts >= MAX_ATTEMPTS)
               .values(status="failed", finished_at=now,
                       error=f"the worker stopped answering {MAX_ATTEMPTS} times"))
    rows = db.execute(update(Job).where(*stale).values(status="queued", worker=None,
                                                       enqueued_at=now)
                      .returning(Job.id)).scalars().all()
    return sorted(rows)


def reap_lost(*, db: Session, stale_s: float, pending: Optional[set[int]] = None,
              missing_before: Optional[set[int]] = None,
              now: Optional[datetime] = None) -> list[int]:
    """Queued jobs handed to the queue more than ``stale_s`` ago that are not
    waiting in it (``pending``: the job ids the queue holds; None: unknown,
    take every such job), e.g. after the queue was flushed or a worker died
    between taking the task and claiming the job.  Each is stamped again
    with one conditional UPDATE (only the winner of two reapers enqueues it);
    a duplicate in the queue is harmless: its claim fails.

    ``missing_before`` (a reaper loop's state, updated here): the ids found
    missing on the previous pass; only a job missing on two passes in a row
    is enqueued again, so that a task a worker has just taken from the queue
    but not yet claimed is not doubled."""
    now = now or utcnow()
    cutoff = now - timedelta(seconds=stale_s)
    sent = func.coalesce(Job.enqueued_at, Job.created_at)
    old = db.execute(select(Job.id).where(Job.status == "queued", sent < cutoff)
                     ).scalars().all()
    missing = [i for i in old if pending is None or i not in pending]
    if missing_before is not None:
        confirmed = [i for i in missing if i in missing_before]
        missing_before.clear()
        missing_before.update(missing)
        missing = confirmed
    won = []
    for job_id in missing:
        if db.execute(update(Job).where(Job.id == job_id, Job.status == "queued", sent < cutoff)
                      .values(enqueued_at=now)).rowcount:
            won.append(job_id)
    return sorted(won)
