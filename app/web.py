"""What every page shares: the templates, the signed session cookie and the
CSRF check, who is signed in (or a redirect to ``/login``), and the HTML
error page.

* **Session cookie**: Starlette's ``SessionMiddleware`` signs a cookie that
  holds only the signed-in user's id (``{"user_id": 3}``); the role and
  name are read from the database on every request, so a role change or a
  deactivation takes effect at once.
* **CSRF**: a signed double-submit token.  A second cookie, ``fw_csrf``,
  holds a random value signed with the app's key; every form carries the
  same value in a hidden ``csrf_token`` field (an ``X-CSRF-Token`` header
  for scripts), and an unsafe request authenticated by the cookie is
  refused with 403 unless the two match and the signature holds.  A page on
  another site can neither read the cookie nor forge its signature.  The
  login form is checked too (no login CSRF).
* **Errors**: under ``/api`` every error stays problem+json; elsewhere the
  same errors render ``error.html`` with the same status, and a missing
  sign-in redirects to ``/login?next=...``.
"""

from __future__ import annotations

import logging
import secrets
from pathlib import Path
from typing import Annotated, Any, Callable, Mapping, Optional
from urllib.parse import quote, urlsplit

from fastapi import Depends, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates
from itsdangerous import BadSignature, URLSafeSerializer
from markupsafe import Markup

from planner.refine import fmt_mmss

from .auth.service import Principal
from .deps import ADMIN, OPERATE, READ, SessionDep, cookie_principal
from .errors import AppError, Forbidden

log = logging.getLogger("fetchwise.app")

HERE = Path(__file__).resolve().parent
TEMPLATES_DIR = HERE / "templates"
STATIC_DIR = HERE / "static"

SESSION_COOKIE = "fw_session"
SESSION_MAX_AGE_S = 12 * 3600       # one shift; signing in again after it
CSRF_COOKIE = "fw_csrf"
CSRF_FIELD = "csrf_token"
CSRF_HEADER = "x-csrf-token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


# -- formatting for the templates ---------------------------------------------

def fmt_pct(p: Optional[float], digits: int = 0) -> str:
    """A share as a percentage that never rounds a non-certain value to 0 or 100."""
    if p is None:
        return "–"
    text = f"{100 * p:.{digits}f}"
    if 0 < p < 1 and float(text) in (0.0, 100.0):
        text = f"{min(max(100 * p, 0.1), 99.9):.1f}"
    return f"{text} %"


def fmt_pct_range(lo: Optional[float], hi: Optional[float]) -> str:
    """A 95 % interval of shares as ``92–95 %``."""
    if lo is None or hi is None:
        return "–"
    return f"{fmt_pct(lo)[:-2]}–{fmt_pct(hi)}"


def fmt_cost(x: Optional[float]) -> str:
    return "–" if x is None else f"{x:,.1f}"


def fmt_when(ts: Optional[str]) -> str:
    """An RFC 3339 UTC timestamp as ``2026-12-15 01:12 UTC``."""
    if not ts:
        return "–"
    return ts[:16].replace("T", " ") + " UTC"


templates = Jinja2Templates(directory=str(TEMPLATES_DIR))
templates.env.filters.update(mmss=fmt_mmss, pct=fmt_pct, pct_range=fmt_pct_range, cost=fmt_cost, when=fmt_when)
templates.env.globals.update(csrf_field=CSRF_FIELD)


# -- CSRF ----------------------------------------------------------------------

def _signer(request: Request) -> URLSafeSerializer:
    return URLSafeSerializer(request.app.state.settings.key, salt="fetchwise.csrf")


def csrf_token(request: Request) -> str:
    """This browser's CSRF token (made on first use; set as a cookie by
    :func:`render`)."""
    token = getattr(request.state, "csrf_token", None)
    if token is None:
        cookie = request.cookies.get(CSRF_COOKIE)
        if cookie and _valid_csrf(request, cookie):
            token = cookie
        else:
            token = _signer(request).dumps(secrets.token_urlsafe(24))
            request.state.csrf_new = True
        request.state.csrf_token = token
    return token


def _valid_csrf(request: Request, token: str) -> bool:
    try:
        _signer(request).loads(token)
    except BadSignature:
        return False
    return True


def csrf_matches(request: Request, given: Optional[str]) -> bool:
    """The token sent (form field or header) equals the cookie's, and the
    cookie's signature holds."""
    cookie = request.cookies.get(CSRF_COOKIE)
    return bool(given and cookie and secrets.compare_digest(given, cookie)
                and _valid_csrf(request, cookie))


class CsrfRefused(Forbidden):
    title = "Form expired"


async def check_csrf(request: Request) -> None:
    """A dependency of every page route that changes something: the form's
    ``csrf_token`` (or the ``X-CSRF-Token`` header) must match the cookie."""
    if request.method in SAFE_METHODS:
        return
    given = request.headers.get(CSRF_HEADER)
    if not given:
        form = await request.form()   # parsed once; the route's Form() fields reuse it
        value = form.get(CSRF_FIELD)
        given = value if isinstance(value, str) else None
    if not csrf_matches(request, given):
        raise CsrfRefused("the form's security token is missing or out of date: reload "
                          "the page and send it again (nothing was changed)")


Csrf = Depends(check_csrf)


# -- who is signed in ------------------------------------------------------------

class LoginRequired(AppError):
    status = 401
    title = "Sign-in needed"


def page_principal(request: Request, db: SessionDep) -> Principal:
    principal = cookie_principal(request, db)
    if principal is None:
        raise LoginRequired("sign in to see this page")
    request.state.principal = principal   # for the navigation of an error page
    return principal


def page_role(*roles: str) -> Callable[..., Principal]:
    allowed = frozenset(roles)

    def dependency(principal: Annotated[Principal, Depends(page_principal)]) -> Principal:
        if principal.role not in allowed:
            raise Forbidden(f"this page is for the role {' or '.join(sorted(allowed))}; "
                            f"you are signed in as {principal.name} ({principal.role})")
        return principal

    dependency.roles = allowed  # type: ignore[attr-defined]  # read by the route test
    return dependency


PageReader = Annotated[Principal, Depends(page_role(*READ))]
PageOperator = Annotated[Principal, Depends(page_role(*OPERATE))]
PageAdmin = Annotated[Principal, Depends(page_role(*ADMIN))]


def can_operate(principal: Optional[Principal]) -> bool:
    return principal is not None and principal.role in OPERATE


def safe_next(target: Optional[str]) -> str:
    """Only a path on this site (no scheme, no host, no ``//``) may be a
    redirect target after sign-in."""
    if not target or not target.startswith("/") or target.startswith("//") \
            or "\\" in target:
        return "/"
    parts = urlsplit(target)
    if parts.scheme or parts.netloc:
        return "/"
    return target


# -- rendering ---------------------------------------------------------------------

def render(request: Request, name: str, context: Mapping[str, Any], *,
           status_code: int = 200, principal: Optional[Principal] = None,
           headers: Optional[dict[str, str]] = None) -> HTMLResponse:
    """``name`` with ``context`` plus what every page needs (the user, the
    CSRF token, the roles' abilities); sets the CSRF cookie when new."""
    ctx = dict(context)
    ctx.setdefault("user", principal)
    ctx.setdefault("can_operate", can_operate(principal))
    ctx.setdefault("is_admin", principal is not None and principal.role == "admin")
    ctx["csrf_token"] = csrf_token(request)
    response = templates.TemplateResponse(request, name, ctx, status_code=status_code,
                                          headers=headers)
    set_csrf_cookie(request, response)
    response.headers.setdefault("Cache-Control", "no-store")
    return response


def set_csrf_cookie(request: Request, response: Response) -> None:
    if getattr(request.state, "csrf_new", False):
        response.set_cookie(CSRF_COOKIE, request.state.csrf_token, max_age=SESSION_MAX_AGE_S,
                            httponly=True, samesite="strict", secure=request.url.scheme == "https",
                            path="/")


def redirect(url: str) -> RedirectResponse:
    """After a form post: see the result with a GET (303)."""
    return RedirectResponse(url, status_code=303)


def _signed_in(request: Request) -> Optional[Principal]:
    """The signed-in person of an error no page's dependency saw (a path
    that is no page, a method a page does not take), so that the error page
    shows their navigation and not "Sign in"; None for a stranger (the
    cookie lookup of every page, which asks the database only for a user id
    in the cookie) or when the lookup itself fails (the error page is still
    shown, without navigation)."""
    try:
        db = request.app.state.sessionmaker()
        try:
            return cookie_principal(request, db)
        finally:
            db.close()
    except Exception:
        log.warning("the error page could not look up who is signed in", exc_info=True)
        return None


def error_page(request: Request, exc: AppError) -> Response:
    """The HTML answer to an error outside /api (errors.install_handlers)."""
    if isinstance(exc, LoginRequired):
        target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        return RedirectResponse(f"/login?next={quote(target, safe='')}", status_code=303)
    principal = getattr(request.state, "principal", None)
    if principal is None and exc.status != 503:
        principal = _signed_in(request)
    return render(request, "error.html", {"status": exc.status, "title": exc.title,
                                          "detail": exc.detail, "errors": exc.errors},
                  status_code=exc.status, principal=principal,
                  headers=exc.headers or None)


def svg(markup: str) -> Markup:
    return Markup(markup)
