"""The web app: ``create_app(settings)`` builds it (engine and sessionmaker
on ``app.state``, the routers under ``/api/v1``, the health checks, the
problem+json handlers and the body size limit).  ``fetchwise serve`` runs
``create_app()`` under uvicorn; the job consumer never runs in this process."""

from __future__ import annotations

import json
import logging
from typing import Any, Optional

from fastapi import APIRouter, FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.middleware.sessions import SessionMiddleware
from sqlalchemy import text
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .config import Settings
from .db import make_engine, make_sessionmaker
from .deps import RateLimiter, Reader
from .errors import PROBLEM, install_handlers

log = logging.getLogger("fetchwise.app")

API = "/api/v1"

DESCRIPTION = """\
The Fetchwise planning service.  An MES posts a goal assignment (a scenario,
a preset, or a stored workcell with goals), workers plan it in the background,
an operator refines it (revisions with `base`) and approves a plan, and the MES
reads the approval (the dispatch document).

Authentication: `Authorization: Bearer TOKEN` (`fetchwise admin create-token`).
Errors are `application/problem+json` with `errors: [{"loc", "msg"}]`.
"""


class BodyLimit:
    """Refuses a request body over ``max_bytes`` with 413: at once when its
    Content-Length says so, else as soon as the streamed body passes it."""

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    too_big = int(value) > self.max_bytes
                except ValueError:
                    too_big = False
                if too_big:
                    await self._refuse(send)
                    return
        seen = 0
        exceeded = False
        started = False

        async def counting_receive() -> Message:
            nonlocal seen, exceeded
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    exceeded = True
                    raise StarletteHTTPException(413, "the request body is over the limit")
            return message

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if exceeded:  # whatever the app made of the cut body, the answer is 413
                if message["type"] == "http.response.start" and not started:
                    started = True
                    await self._refuse(send)
                return
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        await self.app(scope, counting_receive, guarded_send)

    async def _refuse(self, send: Send) -> None:
        body = json.dumps({"type": "about:blank", "title": "Request body too large",
                           "status": 413, "detail": f"the request body is over "
                                                    f"{self.max_bytes} bytes"}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", PROBLEM.encode()),
                                (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})


def _queue_ping(settings: Settings) -> Optional[bool]:
    """True/False when the worker module offers a ping, None when it does not."""
    try:
        from .worker import queue
    except Exception:  # pragma: no cover - the queue module failed to import
        return False
    ping = getattr(queue, "ping", None)
    if ping is None:
        return None
    try:
        return bool(ping(settings))
    except Exception:
        log.warning("queue ping failed", exc_info=True)
        return False


def create_app(settings: Optional[Settings] = None) -> FastAPI:
    settings = settings or Settings()
    engine = make_engine(settings.db_url)
    app = FastAPI(title="Fetchwise", version=_version(), description=DESCRIPTION,
                  openapi_url=None, docs_url=None, redoc_url=None)  # served below, with credentials
    app.state.settings = settings
    app.state.engine = engine
    app.state.sessionmaker = make_sessionmaker(engine)
    app.state.limiter = RateLimiter()
    from .web import SESSION_COOKIE, SESSION_MAX_AGE_S, STATIC_DIR, error_page

    install_handlers(app, html=error_page)
    # the signed session cookie of the pages: it holds only the user id
    app.add_middleware(SessionMiddleware, secret_key=settings.key, session_cookie=SESSION_COOKIE,
                       max_age=SESSION_MAX_AGE_S, same_site="lax", https_only=settings.https_only)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    # request ids, request latency and GET /metrics (app/ops.py); added last, so
    # outermost: a 413 of the body limit gets its X-Request-ID too
    from .ops import install_metrics

    install_metrics(app, settings)
    app.mount("/static", StaticFiles(directory=str(STATIC_DIR)), name="static")

    from .auth.api import router as auth_router
    from .history.api import router as history_router
    from .jobs.api import router as jobs_router
    from .presets_api import router as presets_router
    from .sessions.api import router as sessions_router
    from .webhooks.api import router as webhooks_router
    from .workcells.api import router as workcells_router

    api = APIRouter(prefix=API)
    for r in (presets_router, workcells_router, sessions_router, jobs_router,
              history_router, auth_router, webhooks_router):
        api.include_router(r)
    app.include_router(api)

    from .auth.pages import router as auth_pages
    from .history.pages import router as history_pages
    from .sessions.pages import router as session_pages
    from .webhooks.pages import router as webhook_pages

    for r in (auth_pages, session_pages, history_pages, webhook_pages):
        app.include_router(r)

    # the OpenAPI document and its docs page need credentials like every
    # route (api.md): any role.  A browser's Swagger UI fetches the document
    # with the page's cookie (the pages' login); with a bearer token, fetch
    # it with curl (docs/api.md).
    @app.get(f"{API}/openapi.json", include_in_schema=False)
    def openapi_document(who: Reader) -> JSONResponse:
        return JSONResponse(app.openapi())

    @app.get(f"{API}/docs", include_in_schema=False)
    def openapi_docs(who: Reader) -> HTMLResponse:
        return get_swagger_ui_html(openapi_url=f"{API}/openapi.json",
                                   title="Fetchwise API")

    @app.get("/healthz", tags=["health"], summary="The process answers")
    def healthz() -> dict[str, str]:
        return {"status": "ok"}

    @app.get("/readyz", tags=["health"], summary="The database and the queue answer",
             responses={503: {"description": "the database or the queue does not answer"}})
    def readyz() -> Any:
        checks: dict[str, str] = {}
        try:
            with engine.connect() as conn:
                conn.execute(text("SELECT 1"))
            checks["database"] = "ok"
        except Exception:
            log.warning("database check failed", exc_info=True)
            checks["database"] = "unavailable"
        queue = _queue_ping(settings)
        if queue is not None:
            checks["queue"] = "ok" if queue else "unavailable"
        ok = all(v == "ok" for v in checks.values())
        return JSONResponse({"status": "ok" if ok else "unavailable", **checks},
                            status_code=200 if ok else 503)

    return app


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("fetchwise")
    except Exception:  # pragma: no cover - not installed
        return "0"
