"""Dependencies of the routes: the database session and settings, who is
asking (:class:`Principal`) and whether their role may (:func:`require`),
the rate limit on credential checks, and lookup-or-404 dependencies.

Credentials are checked in one place for the API and the pages: an
``Authorization: Bearer`` token, or the browser's session cookie (a user id
in Starlette's signed session, when the pages' SessionMiddleware is
installed; an unsafe method with the cookie also needs the page's CSRF
token, app.web)."""

from __future__ import annotations

import threading
import time
from collections import defaultdict, deque
from typing import Annotated, Callable, Iterator, Optional

from fastapi import Depends, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
import logging

from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session

from .auth import service as auth_service
from .auth.service import Principal
from .config import Settings
from .errors import Forbidden, NotFound, RateLimited, Unauthorized
from .jobs.models import Job
from .sessions.models import PlanningSession
from .workcells.models import Workcell

log = logging.getLogger("fetchwise.app")

__all__ = ["Principal", "get_db", "get_settings", "SessionDep", "SettingsDep", "require",
           "RateLimiter", "READ", "WRITE_SESSIONS", "OPERATE", "ADMIN", "MES_WRITE"]

# roles of api.md section 2
# ids and numbers in paths, queries and bodies: within a database integer
MAX_ID = 2**31 - 1
IdPath = Annotated[int, Path(ge=0, le=MAX_ID)]

READ = ("operator", "mes", "admin")            # read everything, create sessions
WRITE_SESSIONS = READ
MES_WRITE = ("mes", "admin")                   # create workcells
OPERATE = ("operator", "admin")                # revise, approve, cancel or retry jobs
ADMIN = ("admin",)                             # users, tokens, history


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_db(request: Request) -> Iterator[Session]:
    """One database session per request; rolled back if the request fails
    before a service committed."""
    db = request.app.state.sessionmaker()
    try:
        yield db
    except BaseException:
        _quietly(db.rollback)  # the request's own error is the one to answer
        raise
    finally:
        # a connection the database dropped (a restart) fails its ROLLBACK
        # too; the pool discards it, and the answer has been sent already
        _quietly(db.close)


def _quietly(fn: Callable[[], None]) -> None:
    try:
        fn()
    except DBAPIError:
        log.warning("the database connection was lost while closing a request's session")


SessionDep = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


class RateLimiter:
    """Failed credential checks per client address in a sliding window: after
    ``max_failures`` within ``window_s`` seconds the address gets 429 until
    the oldest failure leaves the window.  In-process (one per app)."""

    def __init__(self, max_failures: int = 10, window_s: float = 60.0,
                 clock: Callable[[], float] = time.monotonic):
        self.max_failures = max_failures
        self.window_s = window_s
        self.clock = clock
        self._failures: dict[str, deque[float]] = defaultdict(deque)
        self._lock = threading.Lock()

    def _prune(self, key: str, now: float) -> deque[float]:
        q = self._failures[key]
        while q and now - q[0] > self.window_s:
            q.popleft()
        return q

    def retry_after(self, key: str) -> Optional[int]:
        """Seconds to wait when ``key`` is blocked now, else None."""
        with self._lock:
            now = self.clock()
            q = self._prune(key, now)
            if len(q) >= self.max_failures:
                return max(1, int(self.window_s - (now - q[0])) + 1)
            if not q:
                self._failures.pop(key, None)
            return None

    def failed(self, key: str) -> None:
        with self._lock:
            now = self.clock()
            self._prune(key, now).append(now)

    def check(self, key: str) -> None:
        wait = self.retry_after(key)
        if wait is not None:
            raise RateLimited("too many failed credential checks from this address",
                              headers={"Retry-After": str(wait)})


def client_key(request: Request) -> str:
    return request.client.host if request.client else "unknown"


def get_limiter(request: Request) -> RateLimiter:
    return request.app.state.limiter


_bearer = HTTPBearer(auto_error=False, description="a token from `fetchwise admin "
                     "create-token` or POST /api/v1/tokens")


def cookie_principal(request: Request, db: Session) -> Optional[Principal]:
    """The person of the browser session cookie, when the pages' session
    middleware put a user id there (the pages issue adds the CSRF check)."""
    if "session" not in request.scope:
        return None
    user_id = request.session.get("user_id")
    if not isinstance(user_id, int):
        return None
    return auth_service.user_principal(db=db, user_id=user_id)


def current_principal(request: Request, db: SessionDep,
                      credentials: Annotated[Optional[HTTPAuthorizationCredentials],
                                             Depends(_bearer)]) -> Principal:
    """Who is asking; 401 without valid credentials; a bad token gets 429
    instead after too many failed checks from the same address."""
    if credentials is not None:
        # the token is checked first and only failures are throttled: bad
        # tokens from an address (everyone behind one NAT) never lock out a
        # good one; a 256-bit random token cannot be guessed, the limit only
        # keeps a misconfigured or hostile client's failures cheap
        principal = auth_service.authenticate_token(db=db, secret=credentials.credentials)
        if principal is None:
            limiter = get_limiter(request)
            key = client_key(request)
            limiter.check(key)   # 429 while the address is blocked
            limiter.failed(key)
            raise Unauthorized("the token is invalid or revoked",
                               headers={"WWW-Authenticate": 'Bearer error="invalid_token"'})
        return principal
    principal = cookie_principal(request, db)
    if principal is not None:
        if request.method not in ("GET", "HEAD", "OPTIONS"):
            # the browser's cookie rides along on any site's request: a
            # change through the API with it needs the pages' CSRF token
            from .web import CSRF_HEADER, csrf_matches

            if not csrf_matches(request, request.headers.get(CSRF_HEADER)):
                raise Forbidden("a request signed in by the session cookie needs the "
                                "X-CSRF-Token header of the page")
        return principal
    raise Unauthorized("credentials are needed: Authorization: Bearer TOKEN",
                       headers={"WWW-Authenticate": "Bearer"})


PrincipalDep = Annotated[Principal, Depends(current_principal)]


def require(*roles: str) -> Callable[..., Principal]:
    """A dependency: the principal when its role is one of ``roles``, else 403."""
    allowed = frozenset(roles)

    def dependency(principal: PrincipalDep) -> Principal:
        if principal.role not in allowed:
            raise Forbidden(f"the role {principal.role!r} may not do this "
                            f"(needs {' or '.join(sorted(allowed))})")
        return principal

    dependency.roles = allowed  # type: ignore[attr-defined]  # read by the route test
    return dependency


Reader = Annotated[Principal, Depends(require(*READ))]
Operator = Annotated[Principal, Depends(require(*OPERATE))]
MesWriter = Annotated[Principal, Depends(require(*MES_WRITE))]
Admin = Annotated[Principal, Depends(require(*ADMIN))]


# lookup-or-404 (after the credentials: no 404 tells a stranger what exists) ---

def session_or_404(session_id: IdPath, db: SessionDep, _who: PrincipalDep) -> PlanningSession:
    row = db.get(PlanningSession, session_id)
    if row is None:
        raise NotFound(f"no session {session_id}")
    return row


def workcell_or_404(workcell_id: IdPath, db: SessionDep, _who: PrincipalDep) -> Workcell:
    row = db.get(Workcell, workcell_id)
    if row is None:
        raise NotFound(f"no workcell {workcell_id}")
    return row


def job_or_404(job_id: IdPath, db: SessionDep, _who: PrincipalDep) -> Job:
    row = db.get(Job, job_id)
    if row is None:
        raise NotFound(f"no job {job_id}")
    return row


SessionRowDep = Annotated[PlanningSession, Depends(session_or_404)]
WorkcellDep = Annotated[Workcell, Depends(workcell_or_404)]
JobDep = Annotated[Job, Depends(job_or_404)]
