"""The history of every session: each revision (who changed what) and each
approval, oldest first; as JSON rows or CSV (a text cell that would
start a spreadsheet formula is prefixed with a single quote)."""

from __future__ import annotations

import csv
import io
import json
from datetime import datetime
from typing import Any, Optional

from sqlalchemy import Select, func, select
from sqlalchemy.orm import Session

from ..db import rfc3339
from ..sessions.models import Approval, Revision

COLUMNS = ("at", "session", "kind", "revision", "user", "description", "note", "choice",
           "inputs")


def _queries(*, session: Optional[int], user: Optional[str], since: Optional[datetime],
             until: Optional[datetime]) -> tuple[Select, Select]:
    """The revisions' and the approvals' queries of one filter."""
    rq = select(Revision)
    aq = select(Approval)
    if session is not None:
        rq = rq.where(Revision.session_id == session)
        aq = aq.where(Approval.session_id == session)
    if user:
        actors = [user] if ":" in user else [f"user:{user}", f"token:{user}"]
        rq = rq.where(Revision.created_by.in_(actors))
        aq = aq.where(Approval.approved_by.in_(actors))
    if since is not None:
        rq = rq.where(Revision.created_at >= since)
        aq = aq.where(Approval.approved_at >= since)
    if until is not None:
        rq = rq.where(Revision.created_at <= until)
        aq = aq.where(Approval.approved_at <= until)
    return rq, aq


def history(*, db: Session, session: Optional[int] = None, user: Optional[str] = None,
            since: Optional[datetime] = None, until: Optional[datetime] = None,
            limit: Optional[int] = 10000, newest_first: bool = False) -> list[dict[str, Any]]:
    """``user`` matches the actor ("user:ana", "token:mes-1") or its name.
    Oldest first, the first ``limit`` rows; ``newest_first``: the newest
    ``limit`` rows, newest first; ``limit`` None: every row."""
    rq, aq = _queries(session=session, user=user, since=since, until=until)
    if newest_first:
        rq = rq.order_by(Revision.created_at.desc(), Revision.id.desc())
        aq = aq.order_by(Approval.approved_at.desc(), Approval.id.desc())
    else:
        rq = rq.order_by(Revision.created_at, Revision.id)
        aq = aq.order_by(Approval.approved_at, Approval.id)
    if limit is not None:
        rq, aq = rq.limit(limit), aq.limit(limit)
    rows: list[tuple[datetime, int, dict[str, Any]]] = []
    for r in db.scalars(rq):
        rows.append((r.created_at, 0, {
            "at": rfc3339(r.created_at), "session": r.session_id, "kind": "revision",
            "revision": r.number, "user": r.created_by, "description": r.description,
            "note": r.note, "choice": None, "inputs": r.inputs}))
    for a in db.scalars(aq):
        rows.append((a.approved_at, 1, {
            "at": rfc3339(a.approved_at), "session": a.session_id, "kind": "approval",
            "revision": a.revision, "user": a.approved_by,
            "description": f"approved Plan {a.choice} of revision {a.revision}",
            "note": None, "choice": a.choice, "inputs": []}))
    rows.sort(key=lambda t: (t[0], t[2]["session"], t[2]["revision"], t[1]),
              reverse=newest_first)
    out = [r for _, _, r in rows]
    return out if limit is None else out[:limit]


def count(*, db: Session, session: Optional[int] = None, user: Optional[str] = None,
          since: Optional[datetime] = None, until: Optional[datetime] = None) -> int:
    """How many rows :func:`history` has for this filter, without a limit."""
    rq, aq = _queries(session=session, user=user, since=since, until=until)
    return sum(db.scalar(select(func.count()).select_from(q.subquery())) or 0
               for q in (rq, aq))


# a cell a spreadsheet would read as a formula (CSV injection): =, +, -, @,
# and tab or carriage return (which some strip before looking)
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def csv_cell(value: Any) -> Any:
    """A text that would start a formula gets a leading single quote, which
    spreadsheets show as text and never evaluate."""
    if isinstance(value, str) and value.startswith(FORMULA_START):
        return "'" + value
    return value


def to_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow(["" if r[c] is None else json.dumps(r[c]) if c == "inputs"
                    else csv_cell(r[c]) for c in COLUMNS])
    return buf.getvalue()
