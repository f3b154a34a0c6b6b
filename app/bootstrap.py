"""First use of a data directory (``scripts/run``): the first admin, two
tokens to try the API with (an operator's and an MES's), and the three
case-study sessions, each made once whatever how often it runs.

Secrets: the admin's password is ``FETCHWISE_ADMIN_PASSWORD`` or generated;
what was generated is written once to ``credentials.txt`` in the data
directory (mode 600, like the secret key next to it) so that every start
can print how to log in; nothing is in the repository."""

from __future__ import annotations

import secrets
from pathlib import Path

from sqlalchemy import func, select

from .auth import service as auth
from .auth.models import Token, User
from .auth.service import Principal
from .config import Settings
from .db import make_engine, make_sessionmaker, session_scope
from .sessions import service as sessions

CASE_STUDY = ("case-loose", "case-tight", "case-mixed")
TOKENS = (("scripts-run-operator", "operator"), ("scripts-run-mes", "mes"))


def _credentials(settings: Settings) -> Path:
    return settings.ensure_data_dir() / "credentials.txt"


def _remember(path: Path, line: str) -> None:
    with path.open("a") as f:
        f.write(line + "\n")
    path.chmod(0o600)


def bootstrap(settings: Settings) -> list[str]:
    """Make what is missing; return the lines that tell how to log in."""
    engine = make_engine(settings.db_url)
    factory = make_sessionmaker(engine)
    creds = _credentials(settings)
    try:
        with session_scope(factory) as db:
            if db.scalar(select(func.count()).select_from(User)) == 0:
                password = settings.admin_password or secrets.token_urlsafe(12)
                auth.create_user(db=db, name="admin", role="admin", password=password)
                if not settings.admin_password:
                    _remember(creds, f"admin password: {password}")
            names = set(db.scalars(select(Token.name).where(Token.revoked_at.is_(None))))
            for name, role in TOKENS:
                if name not in names:
                    _, secret = auth.create_token(db=db, name=name, role=role)
                    _remember(creds, f"{role} token: {secret}")
        admin = Principal(name="admin", role="admin", kind="user")
        for preset in CASE_STUDY:
            with session_scope(factory) as db:
                sessions.create_session(db=db, settings=settings, principal=admin,
                                        body={"preset": preset},
                                        idempotency_key=f"scripts-run:{preset}")
    finally:
        engine.dispose()
    url = f"http://{settings.host}:{settings.port}"
    lines = [f"Fetchwise on {url}  (API {url}/api/v1/docs)"]
    if settings.admin_password:
        lines.append("admin password: from FETCHWISE_ADMIN_PASSWORD")
    if creds.exists():
        lines += ["credentials (" + str(creds) + "):"] + [
            "  " + line for line in creds.read_text().splitlines()]
    lines.append(f"try: curl -H \"Authorization: Bearer $TOKEN\" {url}/api/v1/sessions")
    return lines
