"""The admin's page of webhooks: ``/admin/webhooks`` (every webhook and the
recent deliveries with their attempts) and the retry of a failed delivery."""

from __future__ import annotations

from typing import Annotated, Optional

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from ..deps import MAX_ID, IdPath, SessionDep
from ..errors import Conflict
from ..web import Csrf, PageAdmin, redirect, render
from . import service

router = APIRouter(include_in_schema=False)

RECENT = 200  # deliveries shown


def _page(request: Request, db, who, *, retried: Optional[int] = None,
          error: Optional[str] = None, status_code: int = 200) -> Response:
    ctx = service.overview(db=db, limit=RECENT)
    delays = ", ".join(f"{d:g}" for d in request.app.state.settings.webhook_retry_delays)
    ctx.update(retried=retried, error=error, recent=RECENT, delays=delays)
    return render(request, "admin/webhooks.html", ctx, status_code=status_code, principal=who)


@router.get("/admin/webhooks")
def webhooks_page(request: Request, who: PageAdmin, db: SessionDep,
                  retried: Annotated[Optional[int], Query(ge=0, le=MAX_ID)] = None) -> Response:
    return _page(request, db, who, retried=retried)


@router.post("/admin/webhooks/deliveries/{delivery_id}/retry", dependencies=[Csrf])
def retry_delivery(request: Request, who: PageAdmin, db: SessionDep,
                   delivery_id: IdPath) -> Response:
    try:
        service.retry_delivery(db=db, principal=who, delivery_id=delivery_id,
                               settings=request.app.state.settings)
    except Conflict as e:
        db.rollback()
        return _page(request, db, who, error=e.detail, status_code=409)
    return redirect(f"/admin/webhooks?retried={delivery_id}")
