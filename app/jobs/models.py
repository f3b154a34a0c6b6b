"""Jobs: the app's own record of each planning run (huey delivers at most
once, so the job row, not the queue, is the truth).  A job's life: queued ->
running -> succeeded | failed | cancelled, and running -> queued again when
the reaper or a SIGTERM puts it back; every transition is one conditional
UPDATE on the row, so two processes can never both move it."""

from __future__ import annotations

from datetime import datetime
from typing import Optional

from sqlalchemy import ForeignKey, Index, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from ..db import Base, UTCDateTime, utcnow

JOB_STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")


class Job(Base):
    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_status_heartbeat", "status", "heartbeat_at"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), index=True)
    revision_id: Mapped[int] = mapped_column(ForeignKey("revisions.id"), index=True)
    revision: Mapped[int] = mapped_column()  # the revision's number
    status: Mapped[str] = mapped_column(String(20), default="queued")
    attempts: Mapped[int] = mapped_column(default=0)
    progress: Mapped[Optional[dict]] = mapped_column()
    error: Mapped[Optional[str]] = mapped_column(Text)
    cancel_requested: Mapped[bool] = mapped_column(default=False)
    worker: Mapped[Optional[str]] = mapped_column(String(200))  # host:pid of the runner
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[Optional[datetime]] = mapped_column(UTCDateTime)
    finished_at: Mapped[Optional[datetime]] = mapped_column(UTCDateTime)
    heartbeat_at: Mapped[Optional[datetime]] = mapped_column(UTCDateTime)
    enqueued_at: Mapped[Optional[datetime]] = mapped_column(UTCDateTime)
    # the X-Request-ID of the request that created the job (app/ops.py): the
    # worker's log lines of the job carry it too
    request_id: Mapped[Optional[str]] = mapped_column(String(64))
