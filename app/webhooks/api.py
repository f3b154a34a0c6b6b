"""/api/v1/webhooks: the MES registers a receiver for its token, lists and
deactivates it, and reads its deliveries (roles mes and admin; a token sees
its own webhooks, an admin every one)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from ..deps import IdPath, MesWriter, SessionDep
from . import service
from .schemas import DeliveryOut, WebhookCreate, WebhookCreated, WebhookOut

router = APIRouter(tags=["webhooks"])


@router.post("/webhooks", status_code=201, response_model=WebhookCreated,
             summary="Register a webhook for this token; its `secret` is shown this once",
             responses={422: {"description": "url not http(s) with a host, or events not a "
                                             "non-empty subset of approval, job.failed"}})
def create_webhook(who: MesWriter, body: WebhookCreate, db: SessionDep, response: Response):
    hook, secret = service.register(db=db, principal=who, url=body.url, events=body.events)
    response.headers["Location"] = f"/api/v1/webhooks/{hook.id}"
    response.headers["Cache-Control"] = "no-store"
    return dict(service.webhook_dict(hook), secret=secret)


@router.get("/webhooks", response_model=list[WebhookOut],
            summary="This token's webhooks (an admin: every one)")
def list_webhooks(who: MesWriter, db: SessionDep):
    return [service.webhook_dict(h) for h in service.list_webhooks(db=db, principal=who)]


@router.get("/webhooks/{webhook_id}", response_model=WebhookOut, summary="A webhook")
def get_webhook(who: MesWriter, webhook_id: IdPath, db: SessionDep):
    return service.webhook_dict(service.webhook_for(db=db, principal=who, webhook_id=webhook_id))


@router.delete("/webhooks/{webhook_id}", status_code=204,
               summary="Deactivate a webhook: no more deliveries")
def delete_webhook(who: MesWriter, webhook_id: IdPath, db: SessionDep) -> Response:
    hook = service.webhook_for(db=db, principal=who, webhook_id=webhook_id)
    service.deactivate(db=db, principal=who, hook=hook)
    return Response(status_code=204)


@router.get("/webhooks/{webhook_id}/deliveries", response_model=list[DeliveryOut],
            summary="The webhook's deliveries, newest first, each with its attempts")
def list_deliveries(who: MesWriter, webhook_id: IdPath, db: SessionDep,
                    limit: Annotated[int, Query(ge=1, le=500)] = 50):
    hook = service.webhook_for(db=db, principal=who, webhook_id=webhook_id)
    return [service.delivery_dict(d) for d in service.list_deliveries(db=db, hook=hook,
                                                                       limit=limit)]
