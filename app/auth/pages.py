"""Sign-in and sign-out pages: ``/login`` (a form; the session cookie then
holds the user id) and ``/logout``; and the admin's pages of people
(``/admin/users``) and tokens (``/admin/tokens``)."""

from __future__ import annotations

from typing import Annotated, Any, Optional

from fastapi import APIRouter, Depends, Form, Query, Request
from fastapi.responses import Response
from sqlalchemy.orm import Session
from starlette.datastructures import FormData

from ..deps import MAX_ID, IdPath, SessionDep, client_key, cookie_principal, get_limiter
from ..errors import AppError, Conflict, Invalid, NotFound, RateLimited
from ..web import Csrf, PageAdmin, redirect, render, safe_next
from . import service
from .models import ROLES, Token, User
from .service import Principal

router = APIRouter(include_in_schema=False)


@router.get("/login")
def login_form(request: Request, db: SessionDep,
               next: Annotated[Optional[str], Query(max_length=2000)] = None) -> Response:
    who = cookie_principal(request, db)
    if who is not None:
        return redirect(safe_next(next))
    return render(request, "login.html", {"next": safe_next(next), "name": "", "error": None})


@router.post("/login", dependencies=[Csrf])
def login(request: Request, db: SessionDep,
          name: Annotated[str, Form(max_length=100)] = "",
          password: Annotated[str, Form(max_length=1000)] = "",
          next: Annotated[str, Form(max_length=2000)] = "/") -> Response:
    limiter = get_limiter(request)
    key = "login:" + client_key(request)
    ctx = {"next": safe_next(next), "name": name}
    try:
        limiter.check(key)
    except RateLimited as e:
        return render(request, "login.html", dict(ctx, error="Too many failed sign-ins from "
                      "this address: wait a minute and try again."), status_code=429,
                      headers=e.headers)
    who = service.verify_password(db=db, name=name.strip(), password=password)
    if who is None:
        limiter.failed(key)
        return render(request, "login.html", dict(ctx, error="The name or the password is "
                      "wrong (or the account is switched off)."), status_code=401)
    service.audit(db=db, actor=who.actor, action="user.login")
    db.commit()
    request.session.clear()
    request.session["user_id"] = who.id
    return redirect(safe_next(next))


@router.get("/logout")
def logout_form(request: Request, db: SessionDep) -> Response:
    who = cookie_principal(request, db)
    if who is None:
        return redirect("/login")
    return render(request, "logout.html", {}, principal=who)


@router.post("/logout", dependencies=[Csrf])
def logout(request: Request) -> Response:
    request.session.clear()
    return redirect("/login")


# -- the admin's pages: people (/admin/users) and tokens (/admin/tokens) -------------
#
# Thin like app/auth/api.py: each change goes through app.auth.service, is
# audited the same way and committed; a successful form answers 303 back to
# its page with ?done=CODE (and the id of the person or token), which the
# page turns into one of the fixed sentences of DONE (never text from the URL).

async def _posted(request: Request) -> FormData:
    """The posted form (parsed once; the CSRF check reads the same)."""
    return await request.form()


Posted = Annotated[FormData, Depends(_posted)]
MAX_PASSWORD = 1000     # as the sign-in form's


def _field(form: FormData, key: str, limit: int = 2000) -> str:
    v = form.get(key)
    return v[:limit] if isinstance(v, str) else ""


def _errors_by_field(err: AppError, default: str) -> dict[str, str]:
    """The service's errors [{"loc", "msg"}] as {field: message}; an error
    without a field (a conflict) goes to ``default``."""
    out = {e["loc"]: e["msg"] for e in err.errors if e.get("loc")}
    if not out:
        out[default] = err.detail
    return out


DONE_USER = {
    "user-added": "{name} is added as {role}: they can sign in now.",
    "password-set": "{name}'s password is changed: the old one no longer signs in.",
    "role-changed": "{name} is now {role}; it applies from their next click.",
    "role-same": "{name} already is {role}: nothing changed.",
    "deactivated": ("{name} is switched off: their next click asks for a sign-in they cannot "
                    "pass, and the tokens they issued stop working."),
    "activated": "{name} is switched on again and can sign in.",
}
DONE_TOKEN = {
    "token-revoked": "The token {name} is revoked: every request with it is now refused.",
}


def _users_context(db: Session, who: Principal, **extra: Any) -> dict[str, Any]:
    ctx: dict[str, Any] = {
        "people": [service.user_dict(u) for u in service.list_users(db=db)],
        "roles": ROLES, "me": who.id, "done": None,
        "add": {"name": "", "role": "operator"}, "add_errors": {},
        "row_errors": {}, "open_row": None}
    ctx.update(extra)
    return ctx


@router.get("/admin/users")
def users_page(request: Request, who: PageAdmin, db: SessionDep,
               done: Annotated[Optional[str], Query(max_length=40)] = None,
               user: Annotated[Optional[int], Query(ge=0, le=MAX_ID)] = None) -> Response:
    message = None
    person = db.get(User, user) if user is not None else None
    if done in DONE_USER and person is not None:
        message = DONE_USER[done].format(name=person.name, role=person.role)
    return render(request, "admin/users.html", _users_context(db, who, done=message),
                  principal=who)


def _users_error(request: Request, db: Session, who: Principal, status: int,
                 **extra: Any) -> Response:
    db.rollback()
    return render(request, "admin/users.html", _users_context(db, who, **extra),
                  status_code=status, principal=who)


@router.post("/admin/users", dependencies=[Csrf])
def add_user(request: Request, who: PageAdmin, db: SessionDep, form: Posted) -> Response:
    name = _field(form, "name", 200).strip()
    role = _field(form, "role", 40)
    password = _field(form, "password", MAX_PASSWORD + 1)
    again = _field(form, "password2", MAX_PASSWORD + 1)
    values = {"name": name, "role": role if role in ROLES else "operator"}
    errors: dict[str, str] = {}
    if len(password) > MAX_PASSWORD:
        errors["password"] = f"at most {MAX_PASSWORD} characters"
    elif not password:
        errors["password"] = "a password of at least 8 characters"
    elif password != again:
        errors["password2"] = "the two passwords differ: type the same one twice"
    if errors:
        return _users_error(request, db, who, 422, add=values, add_errors=errors)
    try:
        user = service.create_user(db=db, name=name, role=role, password=password)
    except (Invalid, Conflict) as e:
        return _users_error(request, db, who, e.status, add=values,
                            add_errors=_errors_by_field(e, "name"))
    service.audit(db=db, actor=who.actor, action="user.create",
                  detail={"user": user.name, "role": user.role})
    db.commit()
    return redirect(f"/admin/users?done=user-added&user={user.id}")


def _person(db: Session, user_id: int) -> User:
    user = db.get(User, user_id)
    if user is None:
        raise NotFound(f"there is no person {user_id}")
    return user


def _update(db: Session, who: Principal, user: User, *, role: Optional[str] = None,
            active: Optional[bool] = None, password: Optional[str] = None) -> None:
    """The change, audited as PATCH /api/v1/users/{id} audits it, committed."""
    service.update_user(db=db, user=user, role=role, active=active, password=password)
    changes = {k: v for k, v in (("role", role), ("active", active)) if v is not None}
    service.audit(db=db, actor=who.actor, action="user.update",
                  detail={"user": user.name, **changes,
                          "password_changed": password is not None})
    db.commit()


@router.post("/admin/users/{user_id}/password", dependencies=[Csrf])
def set_password(request: Request, who: PageAdmin, db: SessionDep, user_id: IdPath,
                 form: Posted) -> Response:
    user = _person(db, user_id)
    password = _field(form, "password", MAX_PASSWORD + 1)
    error = None
    if len(password) > MAX_PASSWORD:
        error = f"at most {MAX_PASSWORD} characters"
    elif len(password) < 8:
        error = "at least 8 characters"
    if error is None:
        try:
            _update(db, who, user, password=password)
        except Invalid as e:
            error = _errors_by_field(e, "password").get("password", e.detail)
    if error is not None:
        return _users_error(request, db, who, 422, open_row=user_id,
                            row_errors={user_id: {"password": error}})
    return redirect(f"/admin/users?done=password-set&user={user.id}")


@router.post("/admin/users/{user_id}/role", dependencies=[Csrf])
def set_role(request: Request, who: PageAdmin, db: SessionDep, user_id: IdPath,
             form: Posted) -> Response:
    user = _person(db, user_id)
    role = _field(form, "role", 40)
    if role not in ROLES:
        return _users_error(request, db, who, 422, open_row=user_id, row_errors={
            user_id: {"role": f"one of {', '.join(ROLES)}"}})
    if role == user.role:
        return redirect(f"/admin/users?done=role-same&user={user.id}")
    if user.id == who.id:
        return _users_error(request, db, who, 409, open_row=user_id, row_errors={
            user_id: {"role": "you cannot change your own role (you would lock yourself "
                              "out of these pages); another admin can"}})
    _update(db, who, user, role=role)
    return redirect(f"/admin/users?done=role-changed&user={user.id}")


@router.post("/admin/users/{user_id}/active", dependencies=[Csrf])
def set_active(request: Request, who: PageAdmin, db: SessionDep, user_id: IdPath,
               form: Posted) -> Response:
    user = _person(db, user_id)
    value = _field(form, "active", 10)
    if value not in ("yes", "no"):
        return _users_error(request, db, who, 422, open_row=user_id, row_errors={
            user_id: {"active": "the form sends active=yes or active=no"}})
    active = value == "yes"
    if not active and user.id == who.id:
        return _users_error(request, db, who, 409, open_row=user_id, row_errors={
            user_id: {"active": "you cannot switch yourself off; another admin can"}})
    if active != user.active:
        _update(db, who, user, active=active)
    return redirect(f"/admin/users?done={'activated' if active else 'deactivated'}"
                    f"&user={user.id}")


def _token_view(t: Token, makers: dict[int, User]) -> dict[str, Any]:
    d = service.token_dict(t)
    maker = makers.get(t.created_by) if t.created_by is not None else None
    d["maker"] = maker.name if maker is not None else None
    d["live"] = t.revoked_at is None and (maker is None or maker.active)
    d["maker_off"] = t.revoked_at is None and maker is not None and not maker.active
    return d


def _tokens_context(db: Session, **extra: Any) -> dict[str, Any]:
    makers = {u.id: u for u in service.list_users(db=db)}
    ctx: dict[str, Any] = {
        "tokens": [_token_view(t, makers) for t in service.list_tokens(db=db)],
        "roles": ROLES, "done": None, "issue": {"name": "", "role": "mes"},
        "issue_errors": {}, "issued": None, "row_errors": {}}
    ctx.update(extra)
    return ctx


@router.get("/admin/tokens")
def tokens_page(request: Request, who: PageAdmin, db: SessionDep,
                done: Annotated[Optional[str], Query(max_length=40)] = None,
                token: Annotated[Optional[int], Query(ge=0, le=MAX_ID)] = None) -> Response:
    message = None
    row = db.get(Token, token) if token is not None else None
    if done in DONE_TOKEN and row is not None:
        message = DONE_TOKEN[done].format(name=row.name)
    return render(request, "admin/tokens.html", _tokens_context(db, done=message),
                  principal=who)


@router.post("/admin/tokens", dependencies=[Csrf])
def issue_token(request: Request, who: PageAdmin, db: SessionDep, form: Posted) -> Response:
    """The new token's secret is in this answer only (201, no-store): never
    in a redirect, never stored."""
    name = _field(form, "name", 200).strip()
    role = _field(form, "role", 40)
    values = {"name": name, "role": role if role in ROLES else "mes"}
    try:
        token, secret = service.create_token(db=db, name=name, role=role,
                                             created_by=who.id if who.kind == "user" else None)
    except Invalid as e:
        db.rollback()
        return render(request, "admin/tokens.html", _tokens_context(
            db, issue=values, issue_errors=_errors_by_field(e, "name")),
            status_code=422, principal=who)
    service.audit(db=db, actor=who.actor, action="token.create",
                  detail={"token": token.id, "name": token.name, "role": token.role})
    db.commit()
    issued = {"id": token.id, "name": token.name, "role": token.role, "secret": secret}
    return render(request, "admin/tokens.html", _tokens_context(db, issued=issued),
                  status_code=201, principal=who, headers={"Cache-Control": "no-store"})


@router.post("/admin/tokens/{token_id}/revoke", dependencies=[Csrf])
def revoke_token(request: Request, who: PageAdmin, db: SessionDep, token_id: IdPath,
                 form: Posted) -> Response:
    if db.get(Token, token_id) is None:
        raise NotFound(f"there is no token {token_id}")
    if _field(form, "confirm", 10) != "yes":
        return render(request, "admin/tokens.html", _tokens_context(db, row_errors={
            token_id: "tick the box to confirm: whatever uses the token is refused at once"}),
            status_code=422, principal=who)
    token = service.revoke_token(db=db, token_id=token_id)
    service.audit(db=db, actor=who.actor, action="token.revoke",
                  detail={"token": token.id, "name": token.name})
    db.commit()
    return redirect(f"/admin/tokens?done=token-revoked&token={token.id}")
