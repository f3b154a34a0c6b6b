"""The planning job: what a worker does with a job id.

1. Claim the job (queued -> running, one conditional UPDATE; the attempt
   number it returns fences every later write of this run).
2. A revision planned before (its own stored review, or another revision of
   the session with the same scenario_hash) is copied, not planned again.
3. Otherwise plan ``planner.review.review`` on revision 0's samples, with a
   heartbeat thread, throttled progress, and a stop criterion that polls
   ``cancel_requested`` (at most every 0.5 s) and notices a lost claim.
4. Store the whole review in ONE transaction together with the final
   transition (succeeded, or cancelled with the best plan so far); a failure
   is stored as the job's error.  A KeyboardInterrupt (huey's reaction to
   SIGTERM) puts the job back to queued at once.
"""

from __future__ import annotations

import contextvars
import logging
import os
import threading
import time
import uuid
from functools import lru_cache
from typing import Any, Optional

from sqlalchemy import delete, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from planner.review import review
from planner.scenario import ScenarioError
from planner.search.stop import Callbacks, Cancelled, Progress

from .. import convert
from ..config import Settings
from ..db import make_engine, make_sessionmaker, session_scope, utcnow
from ..jobs import service as jobs
from ..jobs.models import Job
from ..ops import job_context
from ..sessions.models import PlanningSession, PlanRow, ReviewDoc, Revision, SensitivityRowDB

log = logging.getLogger("fetchwise.worker")

_ACTIVE: list["_Run"] = []  # the run of this process, while it plans

PROGRESS_EVERY_S = 1.0  # at most one progress write a second
CANCEL_POLL_S = 0.5  # cancel_requested read at most every half second


@lru_cache(maxsize=None)
def _factory(url: str, pid: int) -> sessionmaker[Session]:
    # one engine per database URL and process: a forked worker never uses
    # its parent's connections
    return make_sessionmaker(make_engine(url))


def session_factory(settings: Settings) -> sessionmaker[Session]:
    return _factory(settings.db_url, os.getpid())


def review_workers(settings: Settings) -> int:
    return settings.workers or 1


# ---------------------------------------------------------------------------


class _Run:
    """One attempt of one job: heartbeat, throttled progress, cancel poll."""

    def __init__(self, factory: sessionmaker[Session], job_id: int, attempt: int,
                 settings: Settings):
        self.factory = factory
        self.job_id = job_id
        self.attempt = attempt
        self.settings = settings
        self.lost = threading.Event()  # the row is no longer ours (reaped)
        self.interrupted = threading.Event()  # SIGTERM: stop and give the job back
        self.done = threading.Event()
        self.progress: Optional[dict[str, Any]] = None
        self._last_write = 0.0
        self._last_poll = 0.0
        self._cancel = False
        # the thread logs with the job's context (request id, job id: app/ops.py)
        self._beat = threading.Thread(target=contextvars.copy_context().run,
                                      args=(self._heartbeat,), name=f"heartbeat-{job_id}",
                                      daemon=True)

    # the heartbeat thread: proves the worker is alive even while the main
    # thread waits on the pool or a long step
    def _heartbeat(self) -> None:
        while not self.done.wait(self.settings.heartbeat_s):
            self._write(progress=None)

    def _write(self, progress: Optional[dict]) -> None:
        try:
            with session_scope(self.factory) as db:
                if not jobs.heartbeat(db=db, job_id=self.job_id, attempt=self.attempt,
                                      progress=progress):
                    self.lost.set()
        except Exception:  # a busy database must not kill the run
            log.exception("job %s: heartbeat failed", self.job_id)

    def start(self) -> None:
        self._beat.start()
        _ACTIVE.append(self)

    def stop(self) -> None:
        if self in _ACTIVE:
            _ACTIVE.remove(self)
        self.done.set()
        self._beat.join(timeout=5)

    # the stop criterion
    def cancelled(self) -> bool:
        if self.lost.is_set() or self.interrupted.is_set():
            return True
        now = time.monotonic()
        if now - self._last_poll >= CANCEL_POLL_S:
            self._last_poll = now
            try:
                with session_scope(self.factory) as db:
                    self._cancel = jobs.cancel_requested(db=db, job_id=self.job_id)
            except Exception:
                log.exception("job %s: cancel poll failed", self.job_id)
        return self._cancel

    # the progress callback
    def on_progress(self, p: Progress) -> None:
        self.progress = {"phase": p.phase, "nodes": p.nodes, "elapsed_s": round(p.elapsed_s, 3),
                         "incumbent_cost": p.incumbent, "lower_bound": p.lower_bound,
                         "gap": p.gap, "tasks_done": p.tasks_done, "tasks_total": p.tasks_total}
        now = time.monotonic()
        if now - self._last_write >= PROGRESS_EVERY_S:
            self._last_write = now
            self._write(progress=convert.json_safe(self.progress))


class _ProgressCallbacks(Callbacks):
    def __init__(self, run: _Run):
        self.run = run

    def on_progress(self, progress: Progress) -> None:
        self.run.on_progress(progress)


# ---------------------------------------------------------------------------


def interrupt_active_run() -> bool:
    """Ask the review running in this process to stop so that its job goes
    back to the queue (a worker's SIGTERM handler calls this); False when
    nothing is planning here."""
    if not _ACTIVE:
        return False
    for run in _ACTIVE:
        run.interrupted.set()
    return True


def run_plan_job(job_id: int, *, settings: Settings) -> str:
    """Run job ``job_id``; returns what happened (for logs and tests):
    "not-claimed", "succeeded", "reused", "cancelled", "failed", "lost".
    Every log line of the run carries the job's id and the id of the
    request that made it (app/ops.py)."""
    with session_scope(session_factory(settings)) as db:
        request_id = db.scalar(select(Job.request_id).where(Job.id == job_id))
    with job_context(job_id, request_id):
        return _run_plan_job(job_id, settings=settings)


def _run_plan_job(job_id: int, *, settings: Settings) -> str:
    factory = session_factory(settings)
    with session_scope(factory) as db:
        attempt = jobs.claim(db=db, job_id=job_id)
    if attempt is None:
        return "not-claimed"
    log.info("job %s: attempt %s", job_id, attempt)
    try:
        return _plan(factory, job_id, attempt, settings)
    except KeyboardInterrupt:
        # SIGTERM (huey raises KeyboardInterrupt in the task): give it back now
        with session_scope(factory) as db:
            jobs.requeue(db=db, job_id=job_id, attempt=attempt)
        log.warning("job %s: interrupted, back in the queue", job_id)
        raise
    except Exception as exc:
        _fail(factory, job_id, attempt, client_error(job_id, exc), settings)
        return "failed"


def client_error(job_id: int, exc: Exception) -> str:
    """The job's error as a client may read it: a scenario's problems as they
    are; anything else (a database or OS error carries SQL, parameters,
    paths) only by a reference to the log, which has the full text and the
    traceback."""
    if isinstance(exc, ScenarioError):
        log.warning("job %s failed: %s", job_id, exc)
        return f"ScenarioError: {exc}"
    ref = f"job-{job_id}-{uuid.uuid4().hex[:8]}"
    log.exception("job %s failed (%s)", job_id, ref)
    return f"internal error while planning (logged as {ref})"


def _plan(factory: sessionmaker[Session], job_id: int, attempt: int, settings: Settings) -> str:
    with session_scope(factory) as db:
        job = db.get(Job, job_id)
        rev = db.get(Revision, job.revision_id)
        sess = db.get(PlanningSession, job.session_id)
        session_scenario, rev_scenario = sess.scenario, rev.scenario
        rev_id, rev_number, rev_hash = rev.id, rev.number, rev.scenario_hash
        if _reuse(db, job_id, attempt, rev, sess):
            return "reused"

    # the heartbeat starts before the instance is built: building a large
    # scenario (samples, shortest paths) can take longer than stale_s
    run = _Run(factory, job_id, attempt, settings)
    run.start()
    try:
        inst = convert.revision_instance(session_scenario, rev_scenario)
        rv = review(inst, workers=review_workers(settings), time_limit=settings.solve_time_limit,
                    stop=Cancelled(run.cancelled), callbacks=_ProgressCallbacks(run),
                    max_open_bytes=settings.search_memory_bytes)
    finally:
        run.stop()
    if run.interrupted.is_set():
        raise KeyboardInterrupt  # run_plan_job re-queues the job
    if run.lost.is_set():
        return "lost"

    cancelled = rv.result.status.value == "cancelled"
    planned_at = utcnow()
    with session_scope(factory) as db:
        status = "cancelled" if cancelled else "succeeded"
        if not jobs.finish(db=db, job_id=job_id, attempt=attempt, status=status,
                           progress=convert.json_safe(run.progress) if run.progress else None):
            db.rollback()
            return "lost"
        if rv.best is None and cancelled:
            jobs.set_session_status(db, session_id=job_session(db, job_id), revision=rev_number,
                            status="failed")
            return "cancelled"
        doc, plans, sens = convert.review_rows(rv, inst, revision_id=rev_id,
                                               revision_number=rev_number, planned_at=planned_at,
                                               scenario_hash=rev_hash)
        _replace_rows(db, rev_id, doc, plans, sens)
        jobs.set_session_status(db, session_id=job_session(db, job_id), revision=rev_number,
                        status=convert.session_status_for(doc.status, rv.best is not None))
    return status


def job_session(db: Session, job_id: int) -> int:
    return db.execute(select(Job.session_id).where(Job.id == job_id)).scalar_one()


def _reuse(db: Session, job_id: int, attempt: int, rev: Revision, sess: PlanningSession) -> bool:
    """Finish the job from a stored result when there is one: the revision's
    own complete review (the job ran before), or that of another revision of
    the session with the same scenario.  Part of the caller's transaction."""
    own = db.execute(select(ReviewDoc).where(ReviewDoc.revision_id == rev.id)).scalar_one_or_none()
    if own is not None and own.status != "cancelled":
        doc = own
    else:
        doc = db.execute(
            select(ReviewDoc).join(Revision, Revision.id == ReviewDoc.revision_id)
            .where(Revision.session_id == sess.id, Revision.id != rev.id,
                   ReviewDoc.scenario_hash == rev.scenario_hash,
                   ReviewDoc.status != "cancelled")
            .order_by(ReviewDoc.id).limit(1)).scalar_one_or_none()
        if doc is None:
            return False
    if not jobs.finish(db=db, job_id=job_id, attempt=attempt, status="succeeded"):
        return True  # not ours any more; nothing to store
    if doc.revision_id != rev.id:
        plans = db.execute(select(PlanRow).where(PlanRow.revision_id == doc.revision_id)
                           .order_by(PlanRow.k)).scalars().all()
        sens = db.execute(select(SensitivityRowDB)
                          .where(SensitivityRowDB.revision_id == doc.revision_id)
                          .order_by(SensitivityRowDB.id)).scalars().all()
        new = convert.copy_rows(doc, list(plans), list(sens), revision_id=rev.id,
                                revision_number=rev.number)
        _replace_rows(db, rev.id, *new)
    jobs.set_session_status(db, session_id=sess.id, revision=rev.number,
                    status=convert.session_status_for(doc.status, bool(doc.document.get("best"))))
    return True


def _replace_rows(db: Session, revision_id: int, doc: ReviewDoc, plans: list[PlanRow],
                  sens: list[SensitivityRowDB]) -> None:
    # a cancelled run's partial review is replaced by the complete one
    for model in (PlanRow, SensitivityRowDB, ReviewDoc):
        db.execute(delete(model).where(model.revision_id == revision_id))
    db.add(doc)
    db.add_all(plans)
    db.add_all(sens)
    db.flush()


def _fail(factory: sessionmaker[Session], job_id: int, attempt: int, error: str,
          settings: Optional[Settings] = None) -> None:
    try:
        with session_scope(factory) as db:
            if jobs.finish(db=db, job_id=job_id, attempt=attempt, status="failed",
                           error=error[:4000], settings=settings):
                job = db.get(Job, job_id)
                jobs.set_session_status(db, session_id=job.session_id, revision=job.revision,
                                status="failed")
    except IntegrityError:  # pragma: no cover
        log.exception("job %s: could not store its failure", job_id)
