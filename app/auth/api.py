"""Users and tokens (admin only): /api/v1/users, /api/v1/tokens."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Response

from ..deps import Admin, IdPath, SessionDep
from ..errors import NotFound
from . import service
from .models import User
from .schemas import TokenCreate, UserCreate, UserUpdate

router = APIRouter(tags=["admin"])


@router.get("/users", summary="The people")
def list_users(who: Admin, db: SessionDep) -> list[dict[str, Any]]:
    return [service.user_dict(u) for u in service.list_users(db=db)]


@router.post("/users", status_code=201, summary="Add a person")
def create_user(who: Admin, body: UserCreate, db: SessionDep,
                response: Response) -> dict[str, Any]:
    user = service.create_user(db=db, name=body.name, role=body.role, password=body.password)
    service.audit(db=db, actor=who.actor, action="user.create",
                  detail={"user": user.name, "role": user.role})
    db.commit()
    response.headers["Location"] = f"/api/v1/users/{user.id}"
    return service.user_dict(user)


@router.patch("/users/{user_id}", summary="Change a person's role, password or activity")
def update_user(who: Admin, user_id: IdPath, body: UserUpdate, db: SessionDep) -> dict[str, Any]:
    user = db.get(User, user_id)
    if user is None:
        raise NotFound(f"no user {user_id}")
    service.update_user(db=db, user=user, role=body.role, active=body.active,
                        password=body.password)
    service.audit(db=db, actor=who.actor, action="user.update",
                  detail={"user": user.name, **body.model_dump(exclude_none=True,
                                                              exclude={"password"}),
                          "password_changed": body.password is not None})
    db.commit()
    return service.user_dict(user)


@router.get("/tokens", summary="The tokens (prefixes only; the secrets are not stored)")
def list_tokens(who: Admin, db: SessionDep) -> list[dict[str, Any]]:
    return [service.token_dict(t) for t in service.list_tokens(db=db)]


@router.post("/tokens", status_code=201,
             summary="A new token; its secret is in `token`, shown this once")
def create_token(who: Admin, body: TokenCreate, db: SessionDep,
                 response: Response) -> dict[str, Any]:
    token, secret = service.create_token(db=db, name=body.name, role=body.role,
                                         created_by=who.id if who.kind == "user" else None)
    service.audit(db=db, actor=who.actor, action="token.create",
                  detail={"token": token.id, "name": token.name, "role": token.role})
    db.commit()
    response.headers["Location"] = f"/api/v1/tokens/{token.id}"
    return dict(service.token_dict(token), token=secret)


@router.delete("/tokens/{token_id}", status_code=204, summary="Revoke a token")
def revoke_token(who: Admin, token_id: IdPath, db: SessionDep) -> Response:
    token = service.revoke_token(db=db, token_id=token_id)
    service.audit(db=db, actor=who.actor, action="token.revoke",
                  detail={"token": token.id, "name": token.name})
    db.commit()
    return Response(status_code=204)
