"""Webhooks of the MES (issue 9, point 4): a receiver URL registered by a
token, the events it wants, and the shared secret its deliveries are signed
with; and one delivery row per (webhook, event), the truth of what was sent
(huey is only the hint that a delivery is due)."""

from __future__ import annotations

from datetime import datetime
from typing import Optional

from sqlalchemy import ForeignKey, Index, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from ..db import Base, UTCDateTime, utcnow

EVENTS = ("approval", "job.failed")


class Webhook(Base):
    __tablename__ = "webhooks"

    id: Mapped[int] = mapped_column(primary_key=True)
    # the token that registered it; null for one an admin registered signed in
    # (tied to nobody, like a token made on the command line)
    token_id: Mapped[Optional[int]] = mapped_column(ForeignKey("tokens.id"), index=True)
    url: Mapped[str] = mapped_column(String(2000))
    events: Mapped[list] = mapped_column()
    # the shared HMAC secret: kept in clear, because signing needs it (not
    # encrypted at rest: docs/api.md says so)
    secret: Mapped[str] = mapped_column(String(100))
    active: Mapped[bool] = mapped_column(default=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    created_by: Mapped[str] = mapped_column(String(120))  # "token:mes-1" or "user:ana"


class WebhookDelivery(Base):
    __tablename__ = "webhook_deliveries"
    __table_args__ = (UniqueConstraint("webhook_id", "event_id"),
                      Index("ix_webhook_deliveries_status_next", "status", "next_attempt_at"))

    id: Mapped[int] = mapped_column(primary_key=True)
    # (its index is the unique (webhook_id, event_id)'s)
    webhook_id: Mapped[int] = mapped_column(ForeignKey("webhooks.id"))
    event: Mapped[str] = mapped_column(String(40))
    event_id: Mapped[str] = mapped_column(String(120))
    payload: Mapped[dict] = mapped_column()
    status: Mapped[str] = mapped_column(String(20), default="queued")
    attempts: Mapped[int] = mapped_column(default=0)
    # queued: when the next attempt is due; delivering: the claim's lease
    next_attempt_at: Mapped[Optional[datetime]] = mapped_column(UTCDateTime)
    last_status_code: Mapped[Optional[int]] = mapped_column()
    last_error: Mapped[Optional[str]] = mapped_column(Text)
    # every attempt's outcome: [{"attempt", "at", "status_code", "error", "ms"}]
    log: Mapped[list] = mapped_column(default=list)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    delivered_at: Mapped[Optional[datetime]] = mapped_column(UTCDateTime)
