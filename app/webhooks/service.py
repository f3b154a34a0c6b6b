"""Webhooks of the MES: registering them, emitting events as delivery rows,
and the delivery rows' transitions.  Keyword-only functions, no FastAPI.

An event (``approval``, ``job.failed``) is emitted by the service that makes
it happen, in the same transaction: one delivery row per active webhook that
subscribes (unique per webhook and event id, so an event emitted twice is
delivered once), handed to the queue (huey task ``deliver_webhook``) after
the commit.  The rows are the truth, the queue only a hint: a delivery whose
task was lost is found by :func:`sweep_due` (the reaper calls it).

A delivery's life, each transition one conditional UPDATE on its row:

    queued -> delivering -> delivered
                         -> queued (a retry, due at next_attempt_at) -> ...
                         -> failed (after the last attempt)
    delivering -> queued     (the sweep: its worker died mid-send)
    failed -> queued         (an admin's retry: one more attempt)

A delivering row is fenced by its attempt number (as a job's run is): only
the worker that claimed attempt n records attempt n's outcome.  Delivery is
at least once: a worker that dies after the receiver answered but before it
recorded the answer is retried, so receivers dedupe on the delivery id.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import secrets
from datetime import datetime, timedelta
from typing import Any, Iterable, Optional
from urllib.parse import urlsplit

from sqlalchemy import and_, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from ..auth.models import Token
from ..auth.service import Principal, audit
from ..config import Settings
from ..db import on_commit, rfc3339, utcnow
from ..errors import Forbidden, Invalid, NotFound
from .models import EVENTS, Webhook, WebhookDelivery

log = logging.getLogger("fetchwise.webhooks")

MAX_URL = 2000
MAX_ERROR = 500
# a claimed delivery's lease beyond the receiver's timeout: a row still
# "delivering" after it is taken to be lost (its worker died) by the sweep
LEASE_MARGIN_S = 30.0
# the claim accepts a delivery due this soon, so that a worker whose clock is
# a little behind the app's does not leave a new event to the sweep
CLOCK_SKEW_S = 2.0

SIGNATURE_HEADER = "X-Fetchwise-Signature"
TIMESTAMP_HEADER = "X-Fetchwise-Timestamp"
EVENT_HEADER = "X-Fetchwise-Event"
DELIVERY_HEADER = "X-Fetchwise-Delivery"


# ---------------------------------------------------------------------------
# Signing (the receiver's side is in docs/api.md)


def canonical(payload: Any) -> bytes:
    """The body sent: compact JSON with sorted keys, ASCII only."""
    return json.dumps(payload, sort_keys=True, separators=(",", ":"),
                      ensure_ascii=True).encode("ascii")


def sign(secret: str, timestamp: int, body: bytes) -> str:
    """``sha256=<hex HMAC-SHA256 of f"{timestamp}." + body>`` with ``secret``."""
    mac = hmac.new(secret.encode("utf-8"), f"{timestamp}.".encode("ascii") + body,
                   hashlib.sha256)
    return "sha256=" + mac.hexdigest()


# ---------------------------------------------------------------------------
# Registering


def max_attempts(settings: Settings) -> int:
    return len(settings.webhook_retry_delays) + 1


def check(*, url: Any, events: Any) -> tuple[str, list[str]]:
    """The url and events of a registration, or :class:`Invalid` naming each
    field at fault."""
    errors = []
    if not isinstance(url, str) or not url:
        errors.append({"loc": "url", "msg": "a receiver URL (http or https) is needed"})
    elif len(url) > MAX_URL:
        errors.append({"loc": "url", "msg": f"at most {MAX_URL} characters"})
    else:
        try:
            parts = urlsplit(url)
            host = parts.hostname
            parts.port  # noqa: B018 - raises on a bad port
        except ValueError as e:
            errors.append({"loc": "url", "msg": f"not a URL: {e}"})
        else:
            if parts.scheme not in ("http", "https"):
                errors.append({"loc": "url", "msg": f"must be http or https, not "
                               f"{parts.scheme + ':' if parts.scheme else 'a relative URL'}"})
            elif not host:
                errors.append({"loc": "url", "msg": "must name a host"})
            elif any(c.isspace() for c in url):
                errors.append({"loc": "url", "msg": "must not contain white space"})
    if not isinstance(events, list) or not events:
        errors.append({"loc": "events", "msg": f"at least one of {', '.join(EVENTS)}"})
    else:
        for i, e in enumerate(events):
            if e not in EVENTS:
                errors.append({"loc": f"events[{i}]",
                               "msg": f"{e!r} is not an event: one of {', '.join(EVENTS)}"})
    if errors:
        raise Invalid("the webhook is invalid", errors=errors)
    return url, sorted(set(events), key=EVENTS.index)


def register(*, db: Session, principal: Principal, url: Any,
             events: Any) -> tuple[Webhook, str]:
    """A webhook of ``principal``'s token; the secret is returned this once
    (and stored: signing needs it).  A person signed in (no token) may
    register one only as an admin, and it belongs to no token.  Commits."""
    if principal.kind != "token" and principal.role != "admin":
        raise Forbidden("a webhook is registered with the MES's token (Authorization: "
                        "Bearer), or by an admin")
    url, events = check(url=url, events=events)
    secret = secrets.token_urlsafe(32)
    hook = Webhook(token_id=principal.id if principal.kind == "token" else None, url=url,
                   events=events, secret=secret, active=True, created_at=utcnow(),
                   created_by=principal.actor)
    db.add(hook)
    db.flush()
    audit(db=db, actor=principal.actor, action="webhook.create",
          detail={"webhook": hook.id, "url": url, "events": events})
    db.commit()
    return hook, secret


def _visible(principal: Principal):
    """Who sees which webhooks: an admin every one, a token its own."""
    if principal.role == "admin":
        return True
    if principal.kind == "token":
        return Webhook.token_id == principal.id
    return False


def list_webhooks(*, db: Session, principal: Principal) -> list[Webhook]:
    return list(db.scalars(select(Webhook).where(_visible(principal)).order_by(Webhook.id)))


def webhook_for(*, db: Session, principal: Principal, webhook_id: int) -> Webhook:
    """The webhook when ``principal`` may see it, else 404 (another token's
    webhook does not exist for a token)."""
    hook = db.scalar(select(Webhook).where(Webhook.id == webhook_id, _visible(principal)))
    if hook is None:
        raise NotFound(f"no webhook {webhook_id}")
    return hook


def deactivate(*, db: Session, principal: Principal, hook: Webhook) -> Webhook:
    """No more deliveries: new events skip it, queued ones end failed."""
    if hook.active:
        hook.active = False
        audit(db=db, actor=principal.actor, action="webhook.deactivate",
              detail={"webhook": hook.id})
        db.commit()
    return hook


def webhook_dict(hook: Webhook) -> dict[str, Any]:
    return {"id": hook.id, "token": hook.token_id, "url": hook.url, "events": list(hook.events),
            "active": hook.active, "created_at": rfc3339(hook.created_at),
            "created_by": hook.created_by}


def delivery_dict(d: WebhookDelivery) -> dict[str, Any]:
    return {"id": d.id, "webhook": d.webhook_id, "event": d.event, "event_id": d.event_id,
            "status": d.status, "attempts": d.attempts,
            "next_attempt_at": rfc3339(d.next_attempt_at) if d.status == "queued" else None,
            "last_status_code": d.last_status_code, "last_error": d.last_error,
            "created_at": rfc3339(d.created_at), "delivered_at": rfc3339(d.delivered_at),
            "log": list(d.log or []), "payload": d.payload}


def list_deliveries(*, db: Session, hook: Webhook, limit: int = 50) -> list[WebhookDelivery]:
    """Newest first."""
    return list(db.scalars(select(WebhookDelivery).where(WebhookDelivery.webhook_id == hook.id)
                           .order_by(WebhookDelivery.id.desc()).limit(max(1, min(limit, 500)))))


# ---------------------------------------------------------------------------
# Emitting (part of the caller's transaction; enqueued after its commit)


def _live():
    """An active webhook whose token (if any) is not revoked."""
    return and_(Webhook.active.is_(True),
                or_(Webhook.token_id.is_(None),
                    select(Token.id).where(Token.id == Webhook.token_id,
                                           Token.revoked_at.is_(None)).exists()))


def emit(*, db: Session, event: str, event_id: str, payload: dict[str, Any],
         settings: Optional[Settings] = None) -> list[int]:
    """A delivery row for each live webhook subscribing to ``event`` (none
    twice for one event id), in ``db``'s transaction; each is enqueued when
    it commits (with ``settings``; without, the sweep finds them).  Returns
    the new delivery ids."""
    assert event in EVENTS
    now = utcnow()
    body = dict(payload, event=event, id=event_id, at=rfc3339(now))
    hooks = db.execute(select(Webhook.id, Webhook.events).where(_live())).all()
    made = []
    for hook_id, events in hooks:
        if event not in (events or ()):
            continue
        if db.scalar(select(WebhookDelivery.id).where(WebhookDelivery.webhook_id == hook_id,
                                                      WebhookDelivery.event_id == event_id)):
            continue
        row = WebhookDelivery(webhook_id=hook_id, event=event, event_id=event_id, payload=body,
                              status="queued", attempts=0, next_attempt_at=now, log=[],
                              created_at=now)
        try:
            with db.begin_nested():  # a concurrent emission of the same event won
                db.add(row)
        except IntegrityError:
            continue
        made.append(row.id)
    if made and settings is not None:
        enqueue_after_commit(db, made, settings=settings)
    return made


def emit_approval(*, db: Session, document: dict[str, Any], approval_id: int,
                  settings: Optional[Settings] = None) -> list[int]:
    """``approval``: the approval document as GET .../approval shows it."""
    return emit(db=db, event="approval", event_id=f"approval-{approval_id}",
                payload=document, settings=settings)


def emit_job_failed(*, db: Session, job_id: int,
                    settings: Optional[Settings] = None) -> list[int]:
    """``job.failed``: the JOB (as it is now, in this transaction), its session
    and revision.  One event per failed attempt of the job."""
    from ..jobs.models import Job
    from ..jobs.service import job_dict
    from ..sessions.models import PlanningSession

    job = db.execute(select(Job).where(Job.id == job_id)
                     .execution_options(populate_existing=True)).scalar_one()
    title = db.scalar(select(PlanningSession.title).where(PlanningSession.id == job.session_id))
    return emit(db=db, event="job.failed", event_id=f"job.failed-{job.id}-{job.attempts}",
                payload={"job": job_dict(job), "session": job.session_id,
                         "revision": job.revision, "title": title},
                settings=settings)


def enqueue(delivery_id: int, *, settings: Settings, delay: Optional[float] = None) -> None:
    """Hand the delivery's id to huey (``delay``: scheduled that much later)."""
    from ..worker.queue import get_tasks

    task = get_tasks(settings).deliver_webhook
    if delay is None:
        task(delivery_id)
    else:
        task.schedule(args=(delivery_id,), delay=delay)


def enqueue_after_commit(db: Session, delivery_ids: Iterable[int], *,
                         settings: Settings) -> None:
    """Enqueue when ``db`` commits (never after a rollback).  A queue that
    fails is logged: the rows are committed, and the sweep sends them."""
    ids = list(delivery_ids)

    def _enqueue() -> None:
        for delivery_id in ids:
            try:
                enqueue(delivery_id, settings=settings)
            except Exception:
                log.exception("webhook delivery %s: committed but not handed to the queue; "
                              "the reaper's sweep sends it later", delivery_id)

    on_commit(db, _enqueue)


# ---------------------------------------------------------------------------
# The worker's transitions (each one conditional UPDATE; the caller commits)


def claim(*, db: Session, delivery_id: int, settings: Settings,
          now: Optional[datetime] = None) -> Optional[dict[str, Any]]:
    """queued (and due) -> delivering, attempts + 1.  Returns what to send
    ({"attempt", "url", "secret", "event", "payload"}), or None when another
    worker has it, it is not due (an early duplicate task), or it is done.
    A delivery of a deactivated webhook (or a revoked token's) ends failed."""
    now = now or utcnow()
    due = (WebhookDelivery.id == delivery_id, WebhookDelivery.status == "queued",
           or_(WebhookDelivery.next_attempt_at.is_(None),
               WebhookDelivery.next_attempt_at <= now + timedelta(seconds=CLOCK_SKEW_S)))
    live = db.scalar(select(Webhook.id).join(WebhookDelivery,
                                             WebhookDelivery.webhook_id == Webhook.id)
                     .where(WebhookDelivery.id == delivery_id, _live()))
    if live is None:
        db.execute(update(WebhookDelivery).where(*due)
                   .values(status="failed", last_error="the webhook is deactivated (or its "
                           "token revoked): not sent", next_attempt_at=None))
        return None
    lease = now + timedelta(seconds=settings.webhook_timeout_s + LEASE_MARGIN_S)
    attempt = db.execute(update(WebhookDelivery).where(*due)
                         .values(status="delivering", attempts=WebhookDelivery.attempts + 1,
                                 next_attempt_at=lease)
                         .returning(WebhookDelivery.attempts)).scalar()
    if attempt is None:
        return None
    row = db.execute(select(WebhookDelivery.event, WebhookDelivery.payload, Webhook.url,
                            Webhook.secret)
                     .join(Webhook, Webhook.id == WebhookDelivery.webhook_id)
                     .where(WebhookDelivery.id == delivery_id)).one()
    return {"attempt": int(attempt), "url": row.url, "secret": row.secret, "event": row.event,
            "payload": row.payload}


def record(*, db: Session, delivery_id: int, attempt: int, settings: Settings,
           status_code: Optional[int], error: Optional[str], ms: float,
           now: Optional[datetime] = None) -> Optional[tuple[str, Optional[float]]]:
    """The outcome of attempt ``attempt`` (a 2xx is delivered; anything else
    is retried after the next delay of ``webhook_retry_delays``, or failed
    after the last attempt).  Returns (status, retry delay or None), or None
    when the delivery is no longer this attempt's (the sweep took it)."""
    now = now or utcnow()
    mine = (WebhookDelivery.id == delivery_id, WebhookDelivery.status == "delivering",
            WebhookDelivery.attempts == attempt)
    past = db.scalar(select(WebhookDelivery.log).where(*mine))
    if past is None:
        return None
    ok = status_code is not None and 200 <= status_code < 300
    if error:
        error = error[:MAX_ERROR]
    entry = {"attempt": attempt, "at": rfc3339(now), "status_code": status_code,
             "error": error, "ms": round(ms, 1)}
    values: dict[str, Any] = {"last_status_code": status_code, "last_error": error,
                              "log": [*past, entry][-50:]}
    delay = None
    if ok:
        values.update(status="delivered", delivered_at=now, next_attempt_at=None)
        status = "delivered"
    elif attempt >= max_attempts(settings):
        values.update(status="failed", next_attempt_at=None)
        status = "failed"
    else:
        delays = settings.webhook_retry_delays
        delay = float(delays[min(attempt, len(delays)) - 1])
        values.update(status="queued", next_attempt_at=now + timedelta(seconds=delay))
        status = "queued"
    if not db.execute(update(WebhookDelivery).where(*mine).values(**values)).rowcount:
        return None
    if status == "failed":
        log.warning("webhook delivery %s failed after %s attempts: %s", delivery_id, attempt,
                    error or f"HTTP {status_code}")
    return status, delay


def sweep_due(*, db: Session, grace_s: float, now: Optional[datetime] = None) -> list[int]:
    """Deliveries whose task was lost: queued ones overdue by more than
    ``grace_s`` (the queue was flushed, a scheduled retry lost), and
    delivering ones whose lease ran out that long ago (their worker died).
    Each is stamped due now with one conditional UPDATE (of two reapers one
    wins it); returns the ids to enqueue after the commit."""
    now = now or utcnow()
    cutoff = now - timedelta(seconds=grace_s)
    rows = db.execute(select(WebhookDelivery.id, WebhookDelivery.status,
                             WebhookDelivery.next_attempt_at)
                      .where(WebhookDelivery.status.in_(("queued", "delivering")),
                             or_(WebhookDelivery.next_attempt_at.is_(None),
                                 WebhookDelivery.next_attempt_at < cutoff))
                      .order_by(WebhookDelivery.id).limit(500)).all()
    won = []
    for delivery_id, status, due_at in rows:
        stamp = (WebhookDelivery.next_attempt_at.is_(None) if due_at is None
                 else WebhookDelivery.next_attempt_at == due_at)
        if db.execute(update(WebhookDelivery)
                      .where(WebhookDelivery.id == delivery_id,
                             WebhookDelivery.status == status, stamp)
                      .values(status="queued", next_attempt_at=now)).rowcount:
            won.append(delivery_id)
    if won:
        log.warning("webhooks: deliveries %s were due and not in the queue; enqueued again", won)
    return won


# ---------------------------------------------------------------------------
# What the admin sees and does


def retry_delivery(*, db: Session, principal: Principal, delivery_id: int,
                   settings: Settings) -> WebhookDelivery:
    """failed -> queued, due now: one more attempt (then failed again if it
    fails).  404 for no such delivery; a delivery not failed: 409."""
    from ..errors import Conflict

    row = db.get(WebhookDelivery, delivery_id)
    if row is None:
        raise NotFound(f"no webhook delivery {delivery_id}")
    moved = db.execute(update(WebhookDelivery)
                       .where(WebhookDelivery.id == delivery_id,
                              WebhookDelivery.status == "failed")
                       .values(status="queued", next_attempt_at=utcnow())).rowcount
    if not moved:
        db.refresh(row)
        raise Conflict(f"delivery {delivery_id} is {row.status}: only a failed delivery is "
                       "retried")
    audit(db=db, actor=principal.actor, action="webhook.retry",
          detail={"delivery": delivery_id, "webhook": row.webhook_id})
    enqueue_after_commit(db, [delivery_id], settings=settings)
    db.commit()
    db.refresh(row)
    return row


def overview(*, db: Session, limit: int = 200) -> dict[str, Any]:
    """The admin's page: every webhook with its token's name, and the most
    recent deliveries (newest first)."""
    hooks = db.execute(select(Webhook, Token.name).outerjoin(Token, Token.id == Webhook.token_id)
                       .order_by(Webhook.id)).all()
    out_hooks = [dict(webhook_dict(hook), token_name=token_name) for hook, token_name in hooks]
    deliveries = [delivery_dict(row) for row in db.scalars(
        select(WebhookDelivery).order_by(WebhookDelivery.id.desc()).limit(limit))]
    return {"webhooks": out_hooks, "deliveries": deliveries}
