"""Planning sessions and everything planned in them.

A session holds one goal assignment (its scenario, stored resolved: a later
change to a workcell never changes a past session) and its revisions, the
constraint history: append-only, never updated once planned.  Each planned
revision has its review document, one row per diverse plan and one per
sensitivity row (their own tables, queryable), and a session has at most one
approval, the dispatch document."""

from __future__ import annotations

from datetime import datetime
from typing import Optional

from sqlalchemy import Float, ForeignKey, Index, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from ..db import Base, UTCDateTime, utcnow

SESSION_STATUSES = ("planning", "ready", "infeasible", "failed", "approved")


class PlanningSession(Base):
    __tablename__ = "sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    title: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(20), default="planning")
    scenario: Mapped[dict] = mapped_column()  # revision 0's scenario, resolved
    current_revision: Mapped[int] = mapped_column(default=0)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    created_by: Mapped[str] = mapped_column(String(120))
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    idempotency_key: Mapped[Optional[str]] = mapped_column(String(200), unique=True)
    request_hash: Mapped[Optional[str]] = mapped_column(String(64))


class Revision(Base):
    __tablename__ = "revisions"
    __table_args__ = (UniqueConstraint("session_id", "number"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), index=True)
    number: Mapped[int] = mapped_column()
    parent: Mapped[Optional[int]] = mapped_column()
    undo_of: Mapped[Optional[int]] = mapped_column()
    goto_of: Mapped[Optional[int]] = mapped_column()  # revert_to
    inputs: Mapped[list] = mapped_column(default=list)
    description: Mapped[str] = mapped_column(String(2000))
    note: Mapped[Optional[str]] = mapped_column(String(2000))
    scenario: Mapped[dict] = mapped_column()  # the revision's full scenario
    scenario_hash: Mapped[str] = mapped_column(String(64), index=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    created_by: Mapped[str] = mapped_column(String(120))


class ReviewDoc(Base):
    """The review of a planned revision (the keys of ``fetchwise review
    --json`` plus ``revision``), stored in the job's one transaction."""

    __tablename__ = "reviews"

    id: Mapped[int] = mapped_column(primary_key=True)
    revision_id: Mapped[int] = mapped_column(ForeignKey("revisions.id"), unique=True)
    status: Mapped[str] = mapped_column(String(20))  # the planner's status
    document: Mapped[dict] = mapped_column()
    # the dispatch document (planner.dispatch) of each diverse plan, made when
    # planned, so that approving is a lookup and never a planner call
    dispatches: Mapped[list] = mapped_column(default=list)
    scenario_hash: Mapped[str] = mapped_column(String(64), index=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class PlanRow(Base):
    """One diverse plan of a planned revision (k = 1 is Plan 1)."""

    __tablename__ = "plans"
    __table_args__ = (UniqueConstraint("revision_id", "k"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    revision_id: Mapped[int] = mapped_column(ForeignKey("revisions.id"), index=True)
    k: Mapped[int] = mapped_column()
    cost: Mapped[float] = mapped_column(Float)
    human_cost: Mapped[float] = mapped_column(Float)
    robot_cost: Mapped[float] = mapped_column(Float)
    attempted: Mapped[list] = mapped_column()
    skipped: Mapped[list] = mapped_column()
    actions: Mapped[list] = mapped_column()
    success: Mapped[dict] = mapped_column()


class SensitivityRowDB(Base):
    """One row of a planned revision's deadline sensitivity table."""

    __tablename__ = "sensitivity_rows"
    __table_args__ = (UniqueConstraint("revision_id", "goal"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    revision_id: Mapped[int] = mapped_column(ForeignKey("revisions.id"), index=True)
    goal: Mapped[str] = mapped_column(String(100))
    relaxed_t_max: Mapped[float] = mapped_column(Float)
    cost: Mapped[Optional[float]] = mapped_column(Float)
    reduction_pct: Mapped[Optional[float]] = mapped_column(Float)
    plan_changed: Mapped[bool] = mapped_column()
    status: Mapped[str] = mapped_column(String(20))
    proven: Mapped[bool] = mapped_column()


class Approval(Base):
    """The one approval of a session: the dispatch document."""

    __tablename__ = "approvals"
    __table_args__ = (Index("ix_approvals_approved_at", "approved_at"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), unique=True)
    revision: Mapped[int] = mapped_column()
    choice: Mapped[int] = mapped_column()
    document: Mapped[dict] = mapped_column()
    approved_by: Mapped[str] = mapped_column(String(120))
    approved_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    # the approval's place in commit order (from ApprovalSeq): a poller that
    # asks for the approvals after the last seq it read never misses one
    seq: Mapped[Optional[int]] = mapped_column(unique=True)


class ApprovalSeq(Base):
    """One row: the last approval sequence number.  An approval takes the
    next one as its transaction's last statement; the row lock orders them as
    their commits are ordered (ids and timestamps are taken earlier and can
    commit out of order)."""

    __tablename__ = "approval_seq"

    id: Mapped[int] = mapped_column(primary_key=True)
    n: Mapped[int] = mapped_column(default=0)
