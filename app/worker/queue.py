"""The huey instance, from ``Settings.q_url``, and its tasks.

* ``sqlite:///path``          -> SqliteHuey (one machine, no server; default)
* ``redis://...`` / ``rediss://...`` -> RedisHuey
* ``postgresql://...`` (also ``postgresql+psycopg://``) -> PostgresHuey
  (huey's own PostgreSQL storage, psycopg 3)
* ``Settings.huey_immediate`` -> tasks run at once in the caller (tests only)

huey's result store is off: results live in the app database (huey's pops on
read).  A task takes only a job id; the job row says what to do.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from huey import Huey, PostgresHuey, RedisHuey, SqliteHuey
from huey.signals import SIGNAL_INTERRUPTED

from ..config import Settings

log = logging.getLogger("fetchwise.worker")


class QueueURLError(ValueError):
    pass


def make_huey(settings: Settings) -> Huey:
    url = settings.q_url
    name = settings.queue_name
    common: dict[str, Any] = {"results": False, "utc": True}
    if settings.huey_immediate:
        return Huey(name, immediate=True, **common)
    if url.startswith("sqlite:///"):
        path = Path(url[len("sqlite:///"):])
        path.parent.mkdir(parents=True, exist_ok=True)
        return SqliteHuey(name, filename=str(path), timeout=30, **common)
    if url.startswith(("redis://", "rediss://", "unix://")):
        return RedisHuey(name, url=url, **common)
    if url.startswith(("postgresql://", "postgres://", "postgresql+psycopg://")):
        dsn = url.replace("postgresql+psycopg://", "postgresql://", 1)
        return PostgresHuey(name, dsn=dsn, **common)
    raise QueueURLError(f"FETCHWISE_QUEUE_URL {url!r}: expected sqlite:///PATH, redis://... "
                        "or postgresql://...")


@dataclass
class Tasks:
    huey: Huey
    plan_job: Callable[..., Any]  # huey TaskWrapper: plan_job(job_id) enqueues
    # deliver_webhook(delivery_id) enqueues; .schedule(args=(id,), delay=s) later
    deliver_webhook: Any = None


_TASKS: dict[tuple, Tasks] = {}
_LOCK = threading.Lock()


def get_tasks(settings: Settings) -> Tasks:
    """The huey instance and its tasks for these settings (one per queue URL,
    name and mode in a process; a forked worker inherits its parent's)."""
    key = (settings.q_url, settings.queue_name, settings.huey_immediate)
    with _LOCK:
        tasks = _TASKS.get(key)
        if tasks is None:
            tasks = _TASKS[key] = _register(make_huey(settings), settings)
        return tasks


def _register(huey: Huey, settings: Settings) -> Tasks:
    from .planning import run_plan_job  # the planner is imported with the tasks

    @huey.task(name="plan_job")
    def plan_job(job_id: int) -> None:
        run_plan_job(int(job_id), settings=settings)

    @huey.task(name="deliver_webhook")
    def deliver_webhook(delivery_id: int) -> None:
        from .delivery import run_delivery

        run_delivery(int(delivery_id), settings=settings)

    @huey.signal(SIGNAL_INTERRUPTED)
    def _interrupted(signal: str, task: Any, *args: Any, **kwargs: Any) -> None:
        # the worker was told to stop (SIGTERM) mid-job: run_plan_job has put
        # the job row back to queued; put the task back in the queue so the
        # next worker takes it at once (a duplicate's claim fails: harmless)
        if getattr(task, "name", None) == "plan_job" and not huey.immediate:
            try:
                huey.enqueue(task)
            except Exception:  # pragma: no cover - the reaper catches it later
                log.exception("could not re-enqueue interrupted task %s", task.id)

    @huey.on_shutdown()
    def _close_pool() -> None:
        # a worker process stops its review's re-solve pool before it exits
        # (multiprocessing joins its children before the executor's own exit
        # hook would stop them: without this the worker never exits)
        from planner.sensitivity import close_pool

        close_pool()

    return Tasks(huey=huey, plan_job=plan_job, deliver_webhook=deliver_webhook)


def pending_job_ids(tasks: Tasks) -> set[int]:
    """The job ids waiting in the queue (for the reaper)."""
    ids = set()
    for t in tasks.huey.pending():
        if getattr(t, "name", None) == "plan_job" and t.args:
            ids.add(int(t.args[0]))
    return ids


def ping(settings: Settings) -> bool:
    """The queue answers (for /readyz): its length can be read."""
    tasks = get_tasks(settings)
    if tasks.huey.immediate:
        return True
    tasks.huey.pending_count()
    return True
