"""Operations: request ids, structured logs and Prometheus metrics.

* **Request ids.**  :class:`RequestContext` (pure ASGI middleware) gives each
  HTTP request an id: the incoming ``X-Request-ID`` when it is a sane token
  (1-64 characters of ``[A-Za-z0-9._-]``), else a new uuid4 hex.  It is sent
  back in the ``X-Request-ID`` response header and held in the contextvar
  :data:`REQUEST_ID` for the request's duration; ``jobs.create_job`` stores
  it on the job row, and the worker sets it again (with the job id,
  :func:`job_context`) while it runs that job, so the app's and the worker's
  log lines of one request share it.
* **Logs.**  :class:`JsonFormatter` writes each record as one JSON object
  (``ts``, ``level``, ``logger``, ``message``, ``pid``, ``request_id`` and
  ``job_id`` when known, ``exc`` with the traceback); ``FETCHWISE_LOG_FORMAT
  =text`` gives :class:`TextFormatter`'s human lines instead.
  :func:`logging_config` is the ``dictConfig`` of both ``fetchwise serve``
  (uvicorn's ``log_config``: its access log too) and ``fetchwise worker``.
* **Metrics.**  :func:`install_metrics` adds ``GET /metrics`` (Prometheus
  text format) with a registry per app: the request latency histogram
  (this process's requests, by route template, method and status class)
  and :class:`DatabaseCollector`, which reads the job table and the queue at
  scrape time, so every app process reports the same jobs, whatever number
  of apps and workers share the database.  Who may read it:
  :func:`metrics_access` (docs/api.md, Operations).
"""

# no `from __future__ import annotations`: FastAPI reads the annotations of the
# /metrics dependency, made inside install_metrics, at definition time
import hmac
import ipaddress
import json
import logging
import re
import time
import uuid
from contextlib import contextmanager
from contextvars import ContextVar
from datetime import datetime, timedelta, timezone
from typing import Any, Iterator, Optional

from prometheus_client import (CONTENT_TYPE_PLAIN_0_0_4, CollectorRegistry, Histogram,
                               disable_created_metrics, generate_latest)
from prometheus_client.core import GaugeHistogramMetricFamily, GaugeMetricFamily

log = logging.getLogger("fetchwise.ops")

REQUEST_ID_HEADER = "X-Request-ID"
REQUEST_ID: ContextVar[Optional[str]] = ContextVar("fetchwise_request_id", default=None)
JOB_ID: ContextVar[Optional[int]] = ContextVar("fetchwise_job_id", default=None)
_SANE_ID = re.compile(r"[A-Za-z0-9._-]{1,64}")


def current_request_id() -> Optional[str]:
    """The id of the request this code runs for (or of the job's request in
    a worker); None outside both."""
    return REQUEST_ID.get()


def request_id_from(value: Optional[str]) -> str:
    """An incoming X-Request-ID when it is a sane token, else a new id."""
    if value and _SANE_ID.fullmatch(value):
        return value
    return uuid.uuid4().hex


@contextmanager
def job_context(job_id: int, request_id: Optional[str]) -> Iterator[None]:
    """The job's id and its request's id on every log line of this context
    (a worker running the job)."""
    t1 = JOB_ID.set(job_id)
    t2 = REQUEST_ID.set(request_id)
    try:
        yield
    finally:
        REQUEST_ID.reset(t2)
        JOB_ID.reset(t1)


# ---------------------------------------------------------------------------
# Logs

LOG_FORMATS = ("json", "text")
_ACCESS_FIELDS = ("client", "method", "path", "http_version", "status")


def _ts(created: float) -> str:
    from .db import rfc3339

    return rfc3339(datetime.fromtimestamp(created, timezone.utc))


class JsonFormatter(logging.Formatter):
    """One JSON object a line: ts (RFC 3339, UTC), level, logger, message,
    pid, request_id and job_id when known, exc (the traceback) when there is
    one; uvicorn's access lines also get client, method, path, status."""

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {"ts": _ts(record.created), "level": record.levelname,
                               "logger": record.name, "message": record.getMessage(),
                               "pid": record.process}
        request_id = getattr(record, "request_id", None) or REQUEST_ID.get()
        if request_id:
            out["request_id"] = request_id
        job_id = getattr(record, "job_id", None) or JOB_ID.get()
        if job_id is not None:
            out["job_id"] = job_id
        if record.name == "uvicorn.access" and isinstance(record.args, tuple) \
                and len(record.args) == len(_ACCESS_FIELDS):
            out.update(zip(_ACCESS_FIELDS, record.args))
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        elif record.exc_text:
            out["exc"] = record.exc_text
        if record.stack_info:
            out["stack"] = self.formatStack(record.stack_info)
        return json.dumps(out, default=str, ensure_ascii=False)


class TextFormatter(logging.Formatter):
    """A human line: time, pid, logger, level, message, and [request job]."""

    def __init__(self) -> None:
        super().__init__("%(asctime)s %(process)d %(name)s %(levelname)s %(message)s")

    def format(self, record: logging.LogRecord) -> str:
        line = super().format(record)
        request_id = getattr(record, "request_id", None) or REQUEST_ID.get()
        job_id = getattr(record, "job_id", None) or JOB_ID.get()
        tags = ([f"request={request_id}"] if request_id else []) + \
               ([f"job={job_id}"] if job_id is not None else [])
        if not tags:
            return line
        head, sep, rest = line.partition("\n")   # before a traceback
        return f"{head} [{' '.join(tags)}]{sep}{rest}"


def logging_config(fmt: str = "json", level: str = "INFO") -> dict[str, Any]:
    """The ``logging.config.dictConfig`` of the service's processes: one
    handler on stderr at the root; uvicorn's loggers (access log included)
    propagate to it."""
    if fmt not in LOG_FORMATS:
        raise ValueError(f"FETCHWISE_LOG_FORMAT {fmt!r}: expected json or text")
    formatter = JsonFormatter if fmt == "json" else TextFormatter
    return {
        "version": 1,
        "disable_existing_loggers": False,
        "formatters": {"fetchwise": {"()": f"{__name__}.{formatter.__name__}"}},
        "handlers": {"stderr": {"class": "logging.StreamHandler", "formatter": "fetchwise",
                                "stream": "ext://sys.stderr"}},
        "root": {"handlers": ["stderr"], "level": level},
        "loggers": {name: {"handlers": [], "level": level, "propagate": True}
                    for name in ("uvicorn", "uvicorn.error", "uvicorn.access", "huey")},
    }


def setup_logging(fmt: str = "json", level: str = "INFO") -> None:
    import logging.config

    logging.config.dictConfig(logging_config(fmt, level))


# ---------------------------------------------------------------------------
# Request ids and latency


REQUEST_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
UNMATCHED = "<unmatched>"


def route_template(scope: dict[str, Any]) -> str:
    """The path template of the route that served ``scope`` (never the raw
    path: ids would make a label per session)."""
    ctx = scope.get("fastapi", {}).get("effective_route_context") \
        if isinstance(scope.get("fastapi"), dict) else None
    template = getattr(ctx, "path_format", None)
    if template:
        return template
    route = scope.get("route")
    template = getattr(route, "path_format", None)   # routes declared on the app itself
    if template:
        return template
    app = scope.get("app")
    from starlette.routing import Mount

    for r in getattr(app, "routes", ()):
        if isinstance(r, Mount) and scope.get("path", "").startswith(r.path + "/"):
            return f"{r.path}/{{path}}"
    return UNMATCHED


class RequestContext:
    """Pure ASGI middleware (streams and SSE pass untouched): the request id
    (contextvar and response header) and the request's latency."""

    def __init__(self, app: Any, histogram: Optional[Histogram] = None):
        self.app = app
        self.histogram = histogram

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        incoming = None
        for name, value in scope.get("headers", ()):
            if name == b"x-request-id":
                incoming = value.decode("latin-1")
                break
        request_id = request_id_from(incoming)
        token = REQUEST_ID.set(request_id)
        status = 500
        started = time.perf_counter()

        async def send_with_id(message: dict) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                headers = list(message.get("headers", ()))
                headers.append((b"x-request-id", request_id.encode()))
                message = {**message, "headers": headers}
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            if self.histogram is not None:
                self.histogram.labels(route=route_template(scope), method=scope["method"],
                                      status=f"{status // 100}xx"
                                      ).observe(time.perf_counter() - started)
            REQUEST_ID.reset(token)


# ---------------------------------------------------------------------------
# Metrics

JOB_BUCKETS = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0)


class DatabaseCollector:
    """Read at scrape time from the shared database and queue (so it is the
    same in every app process): jobs by status, queue depth, and the run
    time of the jobs that finished in the last ``window_s`` seconds."""

    def __init__(self, engine: Any, settings: Any):
        self.engine = engine
        self.settings = settings

    def describe(self) -> list:
        return []   # no collect() at registration (it would query the database)

    def collect(self) -> Iterator[Any]:
        up = GaugeMetricFamily("fetchwise_metrics_source_up",
                               "1 when the scrape could read this source (database, queue)",
                               labels=["source"])
        try:
            yield from self._jobs()
            up.add_metric(["database"], 1)
        except Exception:
            log.warning("metrics: the database could not be read", exc_info=True)
            up.add_metric(["database"], 0)
        try:
            depth = queue_depth(self.settings)
            q = GaugeMetricFamily("fetchwise_queue_depth",
                                  "tasks waiting in the huey queue (not yet taken by a worker)")
            q.add_metric([], depth)
            yield q
            up.add_metric(["queue"], 1)
        except Exception:
            log.warning("metrics: the queue could not be read", exc_info=True)
            up.add_metric(["queue"], 0)
        yield up

    def _jobs(self) -> Iterator[Any]:
        from sqlalchemy import func, select

        from .jobs.models import JOB_STATUSES, Job
        from .jobs.service import TERMINAL

        window_s = float(self.settings.metrics_job_window_s)
        since = datetime.now(timezone.utc) - timedelta(seconds=window_s)
        with self.engine.connect() as conn:
            counts = dict(conn.execute(select(Job.status, func.count()).group_by(Job.status)
                                       ).all())
            runs = conn.execute(select(Job.status, Job.started_at, Job.finished_at)
                                .where(Job.status.in_(TERMINAL),
                                       Job.finished_at >= since,
                                       Job.started_at.is_not(None))).all()
        jobs = GaugeMetricFamily("fetchwise_jobs", "jobs in the job table by status",
                                 labels=["status"])
        for status in JOB_STATUSES:
            jobs.add_metric([status], counts.get(status, 0))
        yield jobs
        seconds = GaugeHistogramMetricFamily(
            "fetchwise_job_run_seconds",
            f"run time (started_at to finished_at of the last attempt) of the jobs that "
            f"finished in the last {window_s:g} s, by status; read from the job table at "
            f"scrape time (a gauge histogram: it also falls as jobs leave the window)",
            labels=["status"])
        for status in TERMINAL:
            durations = sorted(max(0.0, (f - s).total_seconds())
                               for st, s, f in runs if st == status)
            buckets, i = [], 0
            for le in JOB_BUCKETS:
                while i < len(durations) and durations[i] <= le:
                    i += 1
                buckets.append((_le(le), i))
            buckets.append(("+Inf", len(durations)))
            seconds.add_metric([status], buckets, gsum_value=sum(durations))
        yield seconds
        window = GaugeMetricFamily("fetchwise_job_run_window_seconds",
                                   "the window of fetchwise_job_run_seconds")
        window.add_metric([], window_s)
        yield window


def _le(x: float) -> str:
    return repr(float(x))


def queue_depth(settings: Any) -> int:
    """Tasks waiting in huey (0 in immediate mode: there is no queue)."""
    from .worker.queue import get_tasks

    tasks = get_tasks(settings)
    if tasks.huey.immediate:
        return 0
    return int(tasks.huey.pending_count())


def make_registry(engine: Any, settings: Any) -> tuple[CollectorRegistry, Histogram]:
    disable_created_metrics()   # no *_created series: the scrape is the service's state
    registry = CollectorRegistry(auto_describe=False)
    registry.register(DatabaseCollector(engine, settings))
    latency = Histogram("fetchwise_http_request_duration_seconds",
                        "HTTP requests of this app process: time from the request to the end "
                        "of its response (an SSE stream: its whole length), by route template, "
                        "method and status class", labelnames=("route", "method", "status"),
                        buckets=REQUEST_BUCKETS, registry=registry)
    return registry, latency


def _loopback(host: Optional[str]) -> bool:
    try:
        return ipaddress.ip_address(host or "").is_loopback
    except ValueError:
        return False


FORWARDED = ("forwarded", "x-forwarded-for", "x-real-ip")


def install_metrics(app: Any, settings: Any) -> None:
    """``GET /metrics`` on ``app`` and the latency middleware."""
    from typing import Annotated

    from fastapi import Depends, Request
    from fastapi.responses import Response
    from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

    from .deps import SessionDep, current_principal
    from .errors import Forbidden

    registry, latency = make_registry(app.state.engine, settings)
    app.state.metrics_registry = registry
    app.add_middleware(RequestContext, histogram=latency)
    bearer = HTTPBearer(auto_error=False)

    def metrics_access(request: Request, db: SessionDep,
                       credentials: Annotated[Optional[HTTPAuthorizationCredentials],
                                              Depends(bearer)]) -> None:
        """The scrape token (FETCHWISE_METRICS_TOKEN), or an admin; with no
        scrape token set, also anyone on a direct loopback connection."""
        token = settings.metrics_token
        if credentials is not None and token and hmac.compare_digest(
                credentials.credentials.encode(), token.encode()):
            return
        if credentials is None and not token and request.client is not None \
                and _loopback(request.client.host) \
                and not any(h in request.headers for h in FORWARDED):
            return
        principal = current_principal(request, db, credentials)   # 401 / 429
        if principal.role != "admin":
            raise Forbidden("the metrics need the scrape token (FETCHWISE_METRICS_TOKEN) "
                            "or an admin")

    @app.get("/metrics", include_in_schema=False, dependencies=[Depends(metrics_access)])
    def metrics() -> Response:
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_PLAIN_0_0_4)
