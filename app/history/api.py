"""GET /api/v1/history (admin): every revision and approval; ?format=csv."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal, Optional

from fastapi import APIRouter, Query
from fastapi.responses import Response

from ..deps import MAX_ID, Admin, SessionDep
from . import service

router = APIRouter(tags=["admin"])


@router.get("/history", summary="Every revision and approval of every session",
            responses={200: {"content": {"text/csv": {}}}})
def get_history(who: Admin, db: SessionDep,
                session: Annotated[Optional[int], Query(ge=0, le=MAX_ID)] = None,
                user: Annotated[Optional[str], Query(max_length=120)] = None,
                since: Annotated[Optional[datetime], Query()] = None,
                until: Annotated[Optional[datetime], Query()] = None,
                format: Annotated[Literal["json", "csv"], Query()] = "json") -> Any:
    rows = service.history(db=db, session=session, user=user, since=since, until=until)
    if format == "csv":
        return Response(service.to_csv(rows), media_type="text/csv; charset=utf-8",
                        headers={"Content-Disposition": 'attachment; filename="history.csv"'})
    return rows
