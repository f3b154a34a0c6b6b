"""The reaper: puts back the jobs that a dead worker or a lost queue entry
left behind.  huey delivers at most once; the job rows are the truth.

* A running job whose heartbeat is older than ``stale_s`` (its worker was
  killed with SIGKILL, or its machine died) goes back to queued and into the
  queue; each with one conditional UPDATE, so of two reapers exactly one
  re-queues it.
* A queued job handed to the queue more than ``stale_s`` ago that is not
  waiting in it (the queue was flushed, or a worker died between taking the
  task and claiming the job) is enqueued again.

``fetchwise worker`` runs :func:`reaper_loop` in its own process (forked
before the consumer starts any thread); several workers may each run one.
"""

from __future__ import annotations

import logging
import signal
import threading
from typing import Optional

from sqlalchemy.orm import Session, sessionmaker

from ..config import Settings
from ..db import session_scope
from ..jobs import service as jobs
from ..webhooks import service as webhooks
from .planning import session_factory
from .queue import get_tasks, pending_job_ids

log = logging.getLogger("fetchwise.reaper")


def reap_once(settings: Settings, factory: Optional[sessionmaker[Session]] = None,
              missing_before: Optional[set[int]] = None) -> dict[str, list[int]]:
    """One pass; returns {"requeued": stale running jobs put back,
    "enqueued": lost queued jobs enqueued again}.  ``missing_before``: the
    loop's memory of the queued jobs missing from the queue on its last pass
    (see jobs.reap_lost); None enqueues every missing one now."""
    factory = factory or session_factory(settings)
    with session_scope(factory) as db:
        requeued = jobs.reap_stale(db=db, stale_s=settings.stale_s, settings=settings)
    for job_id in requeued:  # after the commit
        jobs.enqueue(job_id, settings=settings)
    try:
        pending: Optional[set[int]] = pending_job_ids(get_tasks(settings))
    except Exception:  # a queue that cannot list: enqueue every old queued job
        log.exception("could not list the queue")
        pending = None
    if pending is not None:
        pending |= set(requeued)
    with session_scope(factory) as db:
        lost = jobs.reap_lost(db=db, stale_s=settings.stale_s, pending=pending,
                              missing_before=missing_before)
    for job_id in lost:
        jobs.enqueue(job_id, settings=settings)
    with session_scope(factory) as db:  # webhook deliveries whose task was lost
        due = webhooks.sweep_due(db=db, grace_s=settings.stale_s)
    for delivery_id in due:
        webhooks.enqueue(delivery_id, settings=settings)
    if requeued or lost:
        log.warning("reaper: re-queued %s (stale heartbeat), enqueued again %s (not in the "
                    "queue)", requeued, lost)
    return {"requeued": requeued, "enqueued": lost}


def interval(settings: Settings) -> float:
    return max(0.2, min(settings.heartbeat_s, settings.stale_s / 2))


def reaper_loop(settings: Settings, stop: Optional[threading.Event] = None) -> None:
    """Reap every :func:`interval` seconds until ``stop`` is set (or the
    process is terminated)."""
    stop = stop or threading.Event()
    missing_before: set[int] = set()
    while not stop.is_set():
        try:
            reap_once(settings, missing_before=missing_before)
        except Exception:
            log.exception("reaper pass failed")
        stop.wait(interval(settings))


def reaper_process_main(settings: Settings) -> None:
    """The reaper's own process: SIGTERM and SIGINT end it quietly."""
    stop = threading.Event()

    def _stop(signum, frame) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    reaper_loop(settings, stop)
