"""The app's own errors and the handlers that turn every error under ``/api``
into ``application/problem+json`` (RFC 9457; api.md section 3):
``{"type", "title", "status", "detail", "errors": [{"loc", "msg"}]}``.

Services raise :class:`AppError` (or a subclass); request validation errors
and the planner's :class:`~planner.scenario.ScenarioError` become 422 with
the same ``loc`` paths as the command line's messages
(:func:`planner.scenario.format_loc`); anything else is a 500 whose
traceback goes to the log, never to the client."""

from __future__ import annotations

import logging
from typing import Any, Callable, Optional

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from sqlalchemy import exc as sa_exc
from starlette.exceptions import HTTPException as StarletteHTTPException

from planner.scenario import ScenarioError, format_loc, with_value

log = logging.getLogger("fetchwise.app")

PROBLEM = "application/problem+json"

_TITLES = {400: "Bad request", 401: "Unauthorized", 403: "Forbidden", 404: "Not found",
           405: "Method not allowed", 406: "Not acceptable", 409: "Conflict",
           413: "Request body too large", 415: "Unsupported media type",
           422: "Invalid input", 429: "Too many requests", 500: "Internal server error",
           503: "Service unavailable"}


def title_for(status: int) -> str:
    return _TITLES.get(status, "Error")


class AppError(Exception):
    """An error a client can act on: status, title, detail and, where fields
    are at fault, ``errors`` = [{"loc", "msg"}].  ``extra`` keys are added to
    the problem document (e.g. ``current_revision`` of a stale base)."""

    status: int = 400
    title: Optional[str] = None

    def __init__(self, detail: str = "", *, errors: Optional[list[dict]] = None,
                 status: Optional[int] = None, title: Optional[str] = None,
                 headers: Optional[dict[str, str]] = None, **extra: Any):
        super().__init__(detail)
        if status is not None:
            self.status = status
        self.title = title or self.title or title_for(self.status)
        self.detail = detail
        self.errors = list(errors) if errors else []
        self.headers = headers or {}
        self.extra = extra


class Unauthorized(AppError):
    status = 401
    title = "Unauthorized"


class Forbidden(AppError):
    status = 403
    title = "Forbidden"


class NotFound(AppError):
    status = 404
    title = "Not found"


class Conflict(AppError):
    status = 409
    title = "Conflict"


class TooLarge(AppError):
    status = 413
    title = "Request body too large"


class Invalid(AppError):
    status = 422
    title = "Invalid input"


class RateLimited(AppError):
    status = 429
    title = "Too many requests"


def invalid_from_scenario_error(err: ScenarioError, *, prefix: str = "",
                                detail: str = "the scenario is invalid") -> Invalid:
    """A 422 naming every problem of a ScenarioError, each path under ``prefix``
    (e.g. "scenario" for a scenario posted inside a body)."""
    errors = []
    for p in err.problems:
        loc = p.path
        if prefix:
            loc = f"{prefix}.{loc}" if loc and not loc.startswith("[") else f"{prefix}{loc}"
        errors.append({"loc": loc, "msg": p.message})
    return Invalid(detail, errors=errors)


def problem(status: int, *, title: Optional[str] = None, detail: str = "",
            errors: Optional[list[dict]] = None, headers: Optional[dict[str, str]] = None,
            **extra: Any) -> JSONResponse:
    body: dict[str, Any] = {"type": "about:blank", "title": title or title_for(status),
                            "status": status, "detail": detail}
    if errors:
        body["errors"] = errors
    body.update(extra)
    return JSONResponse(body, status_code=status, media_type=PROBLEM, headers=headers)


def request_loc(loc: tuple[Any, ...] | list[Any]) -> str:
    """("body", "goals", 2, "t_max") -> "goals[2].t_max"; a query or path
    parameter keeps its place: ("query", "limit") -> "query.limit"."""
    parts = list(loc)
    if parts and parts[0] == "body":
        parts = parts[1:]
    return format_loc(tuple(parts))


def _validation_message(e: dict) -> str:
    """pydantic's message, with the value the client sent where it is one
    (``Input should be a valid integer, unable to parse string as an
    integer (got "x")``), as the command line's messages have it."""
    msg = str(e.get("msg", "invalid"))
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    return with_value(msg, e, max_len=80)


def is_page(request: Request) -> bool:
    """A browser page (HTML errors) rather than the API or a health check."""
    path = request.url.path
    return not (path.startswith("/api") or path in ("/healthz", "/readyz", "/metrics"))


# seconds a client is asked to wait after a 503 of a database that does not answer
DB_RETRY_AFTER_S = 2


def database_unavailable(exc: BaseException) -> bool:
    """The database did not answer (down, restarting, a connection dropped,
    the pool exhausted, SQLite locked past its busy timeout) rather than
    refusing the statement: a 503 the client may retry, not a 500."""
    if isinstance(exc, sa_exc.TimeoutError):  # the pool gave no connection in time
        return True
    if isinstance(exc, sa_exc.DBAPIError):
        return bool(exc.connection_invalidated) or isinstance(
            exc, (sa_exc.OperationalError, sa_exc.InterfaceError))
    return False


def install_handlers(app: FastAPI,
                     html: Optional[Callable[[Request, AppError], Response]] = None) -> None:
    """Register the problem+json handlers on ``app``; with ``html``, errors
    of the pages (:func:`is_page`) are answered by ``html(request, error)``."""

    def page(request: Request) -> bool:
        return html is not None and is_page(request)

    @app.exception_handler(AppError)
    async def _app_error(request: Request, exc: AppError) -> Response:
        if page(request):
            return html(request, exc)
        return problem(exc.status, title=exc.title, detail=exc.detail, errors=exc.errors,
                       headers=exc.headers or None, **exc.extra)

    @app.exception_handler(ScenarioError)
    async def _scenario_error(request: Request, exc: ScenarioError) -> Response:
        err = invalid_from_scenario_error(exc)
        if page(request):
            return html(request, err)
        return problem(422, title=err.title, detail=err.detail, errors=err.errors)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> Response:
        errors = [{"loc": request_loc(e.get("loc", ())), "msg": _validation_message(e)}
                  for e in exc.errors()]
        if page(request):
            return html(request, Invalid("the request is invalid", errors=errors))
        return problem(422, detail="the request is invalid", errors=errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> Response:
        detail = exc.detail if isinstance(exc.detail, str) else ""
        if detail == title_for(exc.status_code) or detail in ("Not Found", "Method Not Allowed"):
            detail = ""
        if page(request):
            if exc.status_code == 404 and not detail:
                detail = f"there is no page {request.url.path}"
            return html(request, AppError(detail, status=exc.status_code,
                                          headers=getattr(exc, "headers", None)))
        if exc.status_code == 404 and not detail:
            # no such route: say where the routes are (the paths only, which
            # the public documentation says too)
            detail = (f"no route {request.url.path}; the REST API v1 is under /api/v1 "
                      "(its OpenAPI document: GET /api/v1/openapi.json, with a token)")
        return problem(exc.status_code, detail=detail,
                       headers=getattr(exc, "headers", None))

    def _unavailable(request: Request, exc: Exception) -> Response:
        # no transaction was committed by the failed statement: the client
        # retries (the same Idempotency-Key gives the same session)
        log.warning("database unavailable on %s %s: %s", request.method, request.url.path,
                    str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        detail = "the database does not answer at the moment; retry shortly"
        headers = {"Retry-After": str(DB_RETRY_AFTER_S)}
        if page(request):
            try:
                return html(request, AppError(detail, status=503, headers=headers))
            except Exception:  # the error page itself needs the database
                log.exception("the error page failed")
                return Response(f"503 Service unavailable: {detail}\n", status_code=503,
                                media_type="text/plain", headers=headers)
        return problem(503, detail=detail, headers=headers)

    @app.exception_handler(sa_exc.DBAPIError)
    async def _dbapi(request: Request, exc: sa_exc.DBAPIError) -> Response:
        if database_unavailable(exc):
            return _unavailable(request, exc)
        return await _internal(request, exc)

    @app.exception_handler(sa_exc.TimeoutError)
    async def _pool_timeout(request: Request, exc: sa_exc.TimeoutError) -> Response:
        return _unavailable(request, exc)

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> Response:
        if database_unavailable(exc):  # wrapped, e.g. raised from a dependency
            return _unavailable(request, exc)
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        if page(request):
            try:
                return html(request, AppError("an internal error occurred; it has been "
                                              "logged", status=500))
            except Exception:  # the error page itself failed
                log.exception("the error page failed")
        return problem(500, detail="an internal error occurred; it has been logged")
