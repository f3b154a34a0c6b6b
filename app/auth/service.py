"""People, MES tokens and the audit: keyword-only functions, no FastAPI inside.

Passwords are hashed with pwdlib's recommended hasher (argon2id).  A token is
``secrets.token_urlsafe(32)`` (256 random bits), shown once and stored as
its sha256 hex digest (a random 256-bit secret needs no slow hash), with a
short prefix kept for lists; a revoked token never authenticates again."""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, Optional

from pwdlib import PasswordHash
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from ..db import rfc3339, utcnow
from ..errors import Conflict, Invalid, NotFound
from .models import ROLES, Audit, Token, User

_hasher = PasswordHash.recommended()
# verified against when the user does not exist, so that a wrong name costs
# as long as a wrong password
_DUMMY_HASH = _hasher.hash(secrets.token_urlsafe(16))
TOKEN_PREFIX_LEN = 8
LAST_USED_EVERY = timedelta(seconds=60)  # at most one write per token per minute


@dataclass(frozen=True)
class Principal:
    """Who is asking: a person (``kind="user"``) or a token (``kind="token"``)."""

    name: str
    role: str
    kind: str  # "user" | "token"
    id: Optional[int] = None

    @property
    def actor(self) -> str:
        return f"{self.kind}:{self.name}"


def hash_secret(secret: str) -> str:
    return hashlib.sha256(secret.encode("utf-8")).hexdigest()


def _check_role(role: str) -> None:
    if role not in ROLES:
        raise Invalid("unknown role", errors=[{"loc": "role",
                                               "msg": f"must be one of {', '.join(ROLES)}"}])


def _check_name(name: str) -> None:
    if not name or not name.strip() or len(name) > 100:
        raise Invalid("invalid name", errors=[{"loc": "name",
                                               "msg": "must be 1 to 100 characters"}])


def audit(*, db: Session, actor: str, action: str, session_id: Optional[int] = None,
          detail: Optional[dict[str, Any]] = None) -> Audit:
    """Record who did what (added to the caller's transaction)."""
    row = Audit(actor=actor, action=action, session_id=session_id, detail=detail or {},
                at=utcnow())
    db.add(row)
    return row


def create_user(*, db: Session, name: str, role: str, password: Optional[str]) -> User:
    """A person; ``password`` None makes one who cannot log in yet.  Flushes."""
    _check_name(name)
    _check_role(role)
    if password is not None and len(password) < 8:
        raise Invalid("password too short",
                      errors=[{"loc": "password", "msg": "at least 8 characters"}])
    if db.scalar(select(User.id).where(User.name == name)) is not None:
        raise Conflict(f"a user named {name!r} exists")
    user = User(name=name, role=role,
                password_hash=_hasher.hash(password) if password is not None else None,
                active=True, created_at=utcnow())
    db.add(user)
    try:
        db.flush()
    except IntegrityError:
        db.rollback()
        raise Conflict(f"a user named {name!r} exists") from None
    return user


def update_user(*, db: Session, user: User, role: Optional[str] = None,
                active: Optional[bool] = None, password: Optional[str] = None) -> User:
    if role is not None:
        _check_role(role)
        user.role = role
    if active is not None:
        user.active = active
    if password is not None:
        if len(password) < 8:
            raise Invalid("password too short",
                          errors=[{"loc": "password", "msg": "at least 8 characters"}])
        user.password_hash = _hasher.hash(password)
    db.flush()
    return user


def verify_password(*, db: Session, name: str, password: str) -> Optional[Principal]:
    """The person when the name and password match an active user, else None."""
    user = db.scalar(select(User).where(User.name == name))
    if user is None or not user.password_hash:
        _hasher.verify(password, _DUMMY_HASH)
        return None
    ok, new_hash = _hasher.verify_and_update(password, user.password_hash)
    if not ok or not user.active:
        return None
    if new_hash is not None:
        user.password_hash = new_hash
        db.flush()
    return Principal(name=user.name, role=user.role, kind="user", id=user.id)


def user_principal(*, db: Session, user_id: int) -> Optional[Principal]:
    """The person behind a session cookie's user id (None when gone or inactive)."""
    user = db.get(User, user_id)
    if user is None or not user.active:
        return None
    return Principal(name=user.name, role=user.role, kind="user", id=user.id)


def create_token(*, db: Session, name: str, role: str,
                 created_by: Optional[int] = None) -> tuple[Token, str]:
    """A new token and its secret (shown once; only its hash is stored).  Flushes."""
    _check_name(name)
    _check_role(role)
    secret = secrets.token_urlsafe(32)
    token = Token(name=name, role=role, token_hash=hash_secret(secret),
                  prefix=secret[:TOKEN_PREFIX_LEN], created_by=created_by, created_at=utcnow())
    db.add(token)
    db.flush()
    return token, secret


def revoke_token(*, db: Session, token_id: int) -> Token:
    token = db.get(Token, token_id)
    if token is None:
        raise NotFound(f"no token {token_id}")
    if token.revoked_at is None:
        token.revoked_at = utcnow()
        db.flush()
    return token


def authenticate_token(*, db: Session, secret: str) -> Optional[Principal]:
    """The token's principal when ``secret`` is a live token (not revoked,
    and its creating user, if any, is active), else None."""
    if not secret or len(secret) > 200:
        return None
    row = db.execute(select(Token, User.active)
                     .outerjoin(User, Token.created_by == User.id)
                     .where(Token.token_hash == hash_secret(secret))).first()
    if row is None:
        return None
    token, creator_active = row
    # a token a person made lives while that person is active (created_by
    # empty: made on the command line or by bootstrap, tied to nobody)
    if token.revoked_at is not None or (token.created_by is not None and not creator_active):
        return None
    now = utcnow()
    if token.last_used_at is None or now - token.last_used_at > LAST_USED_EVERY:
        token.last_used_at = now
        db.commit()
    return Principal(name=token.name, role=token.role, kind="token", id=token.id)


def list_users(*, db: Session) -> list[User]:
    return list(db.scalars(select(User).order_by(User.id)))


def list_tokens(*, db: Session) -> list[Token]:
    return list(db.scalars(select(Token).order_by(Token.id)))


def user_dict(user: User) -> dict:
    return {"id": user.id, "name": user.name, "role": user.role, "active": user.active,
            "has_password": user.password_hash is not None,
            "created_at": rfc3339(user.created_at)}


def token_dict(token: Token) -> dict:
    return {"id": token.id, "name": token.name, "role": token.role, "prefix": token.prefix,
            "created_at": rfc3339(token.created_at), "created_by": token.created_by,
            "revoked_at": rfc3339(token.revoked_at), "last_used_at": rfc3339(token.last_used_at)}
