"""Jobs: the app's own record of each planning run.

huey delivers a task at most once (a worker killed mid-task loses it), so the
job row, not the queue, is the truth: status, attempts, heartbeat, progress.
Every transition of a job is ONE conditional UPDATE on its row (``WHERE id =
? AND status = ...``); its rowcount says which process won, so two workers,
two reapers or a worker and a cancel can never both move a job.

    queued -> running -> succeeded | failed | cancelled
    running -> queued            (the reaper, a SIGTERM)
    failed | cancelled -> queued (retry; not when the revision has a stored review)
    queued -> cancelled          (a cancel before it ran)

A running job is *fenced* by its attempt number: the worker that claimed
attempt n may heartbeat, report progress and finish only while the row still
says (running, n), so a worker that was presumed dead and comes back cannot
overwrite the run that replaced it.

No FastAPI here: the API, the worker, the commands and the tests call these.
"""

from __future__ import annotations

import logging
import os
import socket
from datetime import datetime, timedelta
from typing import Any, Optional

from sqlalchemy import case, exists, func, select, type_coerce, update
from sqlalchemy.orm import Session

from ..config import Settings
from ..db import on_commit, rfc3339, utcnow
from ..errors import AppError
from ..ops import current_request_id
from ..sessions.models import PlanningSession, ReviewDoc, Revision
from .models import Job

log = logging.getLogger("fetchwise.jobs")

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
    """A queued job for ``revision`` (flushed, so it has an id; it keeps the
    id of the request that runs this, app/ops.py).  Hand it to
    the queue with :func:`enqueue` after the transaction commits, or call
    :func:`enqueue_after_commit`."""
    now = utcnow()
    job = Job(session_id=session_id, revision_id=revision.id, revision=revision.number,
              status="queued", attempts=0, cancel_requested=False, created_at=now,
              enqueued_at=now, request_id=current_request_id())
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
    """Enqueue when ``db``'s transaction commits (never if it rolls back).

    A queue that fails here (down, refusing) is logged, not raised: the data
    is committed by then, so the request succeeded, and the job row is the
    truth: the reaper's :func:`reap_lost` enqueues the queued job once the
    queue answers again."""

    def _enqueue() -> None:
        try:
            enqueue(job_id, settings=settings)
        except Exception:
            log.exception("job %s: committed but not handed to the queue; the reaper "
                          "enqueues it later", job_id)

    on_commit(db, _enqueue)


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


def set_session_status(db: Session, *, session_id: int, revision: int, status: str) -> None:
    """The session's status after a change of its job for ``revision``: only
    while that revision is the session's current one and never over an
    approval (one conditional UPDATE, part of the caller's transaction)."""
    db.execute(update(PlanningSession)
               .where(PlanningSession.id == session_id, PlanningSession.status != "approved",
                      PlanningSession.current_revision == revision)
               .values(status=status, updated_at=utcnow()))


def request_cancel(*, db: Session, job: Job) -> Job:
    """A queued job is cancelled at once (its session, when this revision is
    current, becomes failed: there is no plan of it); a running one gets
    ``cancel_requested`` (its search stops at the next check and keeps the
    best plan so far).  One conditional UPDATE, so a reaper moving the job
    between running and queued cannot make the cancel lost.  A finished job
    (succeeded, failed, cancelled): :class:`JobStateError`."""
    queued = Job.status == "queued"
    row = db.execute(update(Job).where(Job.id == job.id, Job.status.in_(("queued", "running")))
                     .values(status=case((queued, "cancelled"), else_=Job.status),
                             finished_at=case((queued, type_coerce(utcnow(), Job.finished_at.type)),
                                              else_=Job.finished_at),
                             cancel_requested=True)
                     .returning(Job.status, Job.session_id, Job.revision)).first()
    if row is None:
        db.refresh(job)
        raise JobStateError(f"job {job.id} is {job.status}: only a queued or running job can "
                            "be cancelled", job=job.id, job_status=job.status)
    if row.status == "cancelled":
        set_session_status(db, session_id=row.session_id, revision=row.revision,
                           status="failed")
    db.flush()
    return _refresh(db, job)


def retry(*, db: Session, job: Job, settings: Settings) -> Job:
    """failed | cancelled -> queued, enqueued again when ``db`` commits; its
    session (when this revision is current) is planning again.  A revision
    with a stored review (a job cancelled with its best plan so far, which
    may have been approved) is not planned again, because a planned revision
    never changes: make a new revision instead.  Any other state:
    :class:`JobStateError`."""
    reviewed = exists().where(ReviewDoc.revision_id == Job.revision_id)
    row = db.execute(update(Job).where(Job.id == job.id, Job.status.in_(RETRYABLE), ~reviewed)
                     .values(status="queued", error=None, cancel_requested=False,
                             progress=None, started_at=None, finished_at=None,
                             heartbeat_at=None, worker=None, enqueued_at=utcnow())
                     .returning(Job.session_id, Job.revision)).first()
    if row is None:
        db.refresh(job)
        if job.status in RETRYABLE:
            raise JobStateError(
                f"job {job.id} was cancelled with a plan of revision {job.revision} stored: a "
                "planned revision is not planned again; make a new revision instead (for "
                "example revert_to it)", job=job.id, job_status=job.status)
        raise JobStateError(f"job {job.id} is {job.status}; only a failed or cancelled job "
                            "can be retried", job=job.id, job_status=job.status)
    set_session_status(db, session_id=row.session_id, revision=row.revision, status="planning")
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
           error: Optional[str] = None, progress: Optional[dict] = None,
           settings: Optional[Settings] = None) -> bool:
    """running (this attempt) -> succeeded | failed | cancelled.  A failed
    job emits the webhooks' ``job.failed`` in the same transaction (handed
    to the queue after its commit with ``settings``; else the sweep does)."""
    assert status in TERMINAL
    values: dict[str, Any] = {"status": status, "error": error, "finished_at": utcnow()}
    if progress is not None:
        values["progress"] = progress
    won = bool(db.execute(update(Job).where(*_mine(job_id, attempt)).values(**values)
                          ).rowcount)
    if won and status == "failed":
        from ..webhooks.service import emit_job_failed

        emit_job_failed(db=db, job_id=job_id, settings=settings)
    return won


def requeue(*, db: Session, job_id: int, attempt: int) -> bool:
    """running (this attempt) -> queued: a worker told to stop (SIGTERM)
    gives its job back at once."""
    return bool(db.execute(update(Job).where(*_mine(job_id, attempt))
                           .values(status="queued", worker=None, enqueued_at=utcnow())
                           ).rowcount)


# ---------------------------------------------------------------------------
# The reaper


def reap_stale(*, db: Session, stale_s: float, now: Optional[datetime] = None,
               settings: Optional[Settings] = None) -> list[int]:
    """Running jobs whose heartbeat is older than ``stale_s`` (their worker
    died): back to queued, or failed after :data:`MAX_ATTEMPTS`.  One
    conditional UPDATE ... RETURNING each, so of two reapers racing exactly
    one gets each job.  Returns the re-queued ids (the caller commits, then
    enqueues them)."""
    now = now or utcnow()
    cutoff = now - timedelta(seconds=stale_s)
    stale = (Job.status == "running", Job.heartbeat_at < cutoff)
    failed = db.execute(update(Job).where(*stale, Job.attempts >= MAX_ATTEMPTS)
                        .values(status="failed", finished_at=now,
                                error=f"the worker stopped answering {MAX_ATTEMPTS} times")
                        .returning(Job.id, Job.session_id, Job.revision)).all()
    for job_id, session_id, revision in failed:
        set_session_status(db, session_id=session_id, revision=revision, status="failed")
        from ..webhooks.service import emit_job_failed

        emit_job_failed(db=db, job_id=job_id, settings=settings)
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


# ---------------------------------------------------------------------------
# Retention (fetchwise admin prune-jobs)


def prune(*, db: Session, older_than: timedelta, dry_run: bool = False,
          now: Optional[datetime] = None) -> int:
    """Delete the finished jobs (succeeded, failed, cancelled) that finished
    more than ``older_than`` ago and are not their revision's latest job
    (the one the API shows as the revision's "job": an older attempt that a
    new job of the same revision superseded).  Never a queued or running job,
    never a revision, review, plan, approval or audit row.  Returns how many
    rows go (dry_run: would go; nothing is deleted).  The caller commits."""
    from sqlalchemy import delete

    cutoff = (now or utcnow()) - older_than
    latest = select(func.max(Job.id)).group_by(Job.revision_id)
    doomed = (Job.status.in_(TERMINAL),
              func.coalesce(Job.finished_at, Job.created_at) < cutoff,
              Job.id.not_in(latest))
    if dry_run:
        return db.scalar(select(func.count()).select_from(Job).where(*doomed)) or 0
    return db.execute(delete(Job).where(*doomed)).rowcount
