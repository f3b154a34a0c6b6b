"""The webhook delivery task: what a worker does with a delivery id.

1. Claim it (queued and due -> delivering, one conditional UPDATE; the
   attempt number fences the outcome's write).
2. POST the payload's canonical JSON with the event, delivery id, timestamp
   and HMAC-SHA256 signature headers (httpx, ``webhook_timeout_s``, no
   redirects followed: a 3xx is a failed attempt).
3. Record the outcome; a retry is scheduled in huey after the next delay
   (and found again by the reaper's sweep if that task is lost).
"""

from __future__ import annotations

import logging
import time
from typing import Optional

import httpx

from ..config import Settings
from ..db import session_scope
from ..webhooks import service as webhooks
from .planning import session_factory

log = logging.getLogger("fetchwise.webhooks")

USER_AGENT = "fetchwise-webhooks/1"


def send(*, url: str, secret: str, event: str, delivery_id: int, payload: dict,
         timeout_s: float) -> tuple[Optional[int], Optional[str]]:
    """One POST; (status code, error text or None).  A connection error or a
    timeout has no status code."""
    body = webhooks.canonical(payload)
    ts = int(time.time())
    headers = {"Content-Type": "application/json", "User-Agent": USER_AGENT,
               webhooks.EVENT_HEADER: event, webhooks.DELIVERY_HEADER: str(delivery_id),
               webhooks.TIMESTAMP_HEADER: str(ts),
               webhooks.SIGNATURE_HEADER: webhooks.sign(secret, ts, body)}
    try:
        with httpx.Client(timeout=timeout_s, follow_redirects=False) as client:
            with client.stream("POST", url, content=body, headers=headers) as r:
                code = r.status_code
                if 200 <= code < 300:
                    return code, None
                head = b""
                for chunk in r.iter_bytes():
                    head += chunk
                    if len(head) >= 200:
                        break
                text = head[:200].decode("utf-8", "replace").strip()
                return code, f"HTTP {code}" + (f": {text}" if text else "")
    except httpx.HTTPError as e:
        return None, f"{type(e).__name__}: {e}" if str(e) else type(e).__name__


def run_delivery(delivery_id: int, *, settings: Settings) -> str:
    """One attempt of delivery ``delivery_id``; returns what happened (for
    logs and tests): "not-claimed", "delivered", "retry", "failed", "lost"."""
    factory = session_factory(settings)
    with session_scope(factory) as db:
        job = webhooks.claim(db=db, delivery_id=delivery_id, settings=settings)
    if job is None:
        return "not-claimed"
    start = time.monotonic()
    code, error = send(url=job["url"], secret=job["secret"], event=job["event"],
                       delivery_id=delivery_id, payload=job["payload"],
                       timeout_s=settings.webhook_timeout_s)
    ms = (time.monotonic() - start) * 1000
    with session_scope(factory) as db:
        outcome = webhooks.record(db=db, delivery_id=delivery_id, attempt=job["attempt"],
                                  settings=settings, status_code=code, error=error, ms=ms)
    if outcome is None:
        return "lost"
    status, delay = outcome
    if status == "queued":
        log.info("webhook delivery %s: attempt %s failed (%s); again in %s s", delivery_id,
                 job["attempt"], error, delay)
        try:
            webhooks.enqueue(delivery_id, settings=settings, delay=delay)
        except Exception:
            log.exception("webhook delivery %s: retry not scheduled; the sweep finds it",
                          delivery_id)
        return "retry"
    return status
