"""The history of every session: each revision (who changed what) and each
approval, oldest first; as JSON rows or CSV."""

from __future__ import annotations

import csv
import io
import json
from datetime import datetime
from typing import Any, Optional

from sqlalchemy import select
from sqlalchemy.orm import Session

from ..db import rfc3339
from ..sessions.models import Approval, Revision

COLUMNS = ("at", "session", "kind", "revision", "user", "description", "note", "choice",
           "inputs")


def history(*, db: Session, session: Optional[int] = None, user: Optional[str] = None,
            since: Optional[datetime] = None, until: Optional[datetime] = None,
            limit: int = 10000) -> list[dict[str, Any]]:
    """``user`` matches the actor ("user:ana", "token:mes-1") or its name."""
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
    rows: list[tuple[datetime, int, dict[str, Any]]] = []
    for r in db.scalars(rq.order_by(Revision.created_at, Revision.id).limit(limit)):
        rows.append((r.created_at, 0, {
            "at": rfc3339(r.created_at), "session": r.session_id, "kind": "revision",
            "revision": r.number, "user": r.created_by, "description": r.description,
            "note": r.note, "choice": None, "inputs": r.inputs}))
    for a in db.scalars(aq.order_by(Approval.approved_at, Approval.id).limit(limit)):
        rows.append((a.approved_at, 1, {
            "at": rfc3339(a.approved_at), "session": a.session_id, "kind": "approval",
            "revision": a.revision, "user": a.approved_by,
            "description": f"approved Plan {a.choice} of revision {a.revision}",
            "note": None, "choice": a.choice, "inputs": []}))
    rows.sort(key=lambda t: (t[0], t[2]["session"], t[2]["revision"], t[1]))
    return [r for _, _, r in rows][:limit]


def to_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow(["" if r[c] is None else json.dumps(r[c]) if c == "inputs" else r[c]
                    for c in COLUMNS])
    return buf.getvalue()
