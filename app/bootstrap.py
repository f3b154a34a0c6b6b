"""First use of a data directory (``scripts/run``): the first admin, two
tokens to try the API with (an operator's and an MES's), and the three
case-study sessions, each made once whatever how often it runs.

Secrets: the admin's password is ``FETCHWISE_ADMIN_PASSWORD`` or generated;
a generated password and the tokens are printed once, when they are made,
and stored nowhere (the database keeps their hashes).  A token bootstrap
made is never made again, even when it was revoked (the tokens table keeps
every token's name); later starts say how to make new ones."""

from __future__ import annotations

import secrets

from sqlalchemy import func, select

from .auth import service as auth
from .auth.models import Token, User
from .auth.service import Principal
from .config import Settings
from .db import make_engine, make_sessionmaker, session_scope
from .sessions import service as sessions

CASE_STUDY = ("case-loose", "case-tight", "case-mixed")
TOKENS = (("scripts-run-operator", "operator"), ("scripts-run-mes", "mes"))


def bootstrap(settings: Settings) -> list[str]:
    """Make what is missing; return the lines that tell how to log in (the
    secrets made by this call among them, never one made before)."""
    engine = make_engine(settings.db_url)
    factory = make_sessionmaker(engine)
    made: list[str] = []
    try:
        with session_scope(factory) as db:
            if db.scalar(select(func.count()).select_from(User)) == 0:
                password = settings.admin_password or secrets.token_urlsafe(12)
                auth.create_user(db=db, name="admin", role="admin", password=password)
                if not settings.admin_password:
                    made.append(f"admin password: {password}")
            ever = set(db.scalars(select(Token.name)))  # revoked ones too
            for name, role in TOKENS:
                if name not in ever:
                    _, secret = auth.create_token(db=db, name=name, role=role)
                    made.append(f"{role} token: {secret}")
        admin = Principal(name="admin", role="admin", kind="user")
        for preset in CASE_STUDY:
            with session_scope(factory) as db:
                sessions.create_session(db=db, settings=settings, principal=admin,
                                        body={"preset": preset},
                                        idempotency_key=f"scripts-run:{preset}")
    finally:
        engine.dispose()
    url = f"http://{settings.host}:{settings.port}"
    lines = [f"Fetchwise on {url}/  (sign in as admin; add operators on {url}/admin/users)",
             f"REST API v1 on {url}/api/v1  (its OpenAPI document: {url}/api/v1/openapi.json, "
             "with a token or signed in)"]
    if settings.admin_password:
        lines.append("the admin (user admin) signs in with FETCHWISE_ADMIN_PASSWORD")
    if made:
        lines += ["shown this once, stored nowhere (keep them now):"] + ["  " + m for m in made]
    else:
        lines.append("the admin password and the tokens were printed when they were made; "
                     "make new tokens with: fetchwise admin create-token NAME --role ROLE")
    lines.append(f"try: curl -H \"Authorization: Bearer $TOKEN\" {url}/api/v1/sessions")
    return lines
