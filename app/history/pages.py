"""The admin's page of every session's history: ``/admin/history`` (each
revision and approval, newest first, filtered by session, person and dates)
and its download ``/admin/history.csv`` (the same filter, every row, oldest
first, as ``GET /api/v1/history?format=csv``).

The filter comes from a GET form: a value that does not parse is shown next
to its field (status 422) and nothing is listed; the dates are whole days
in UTC (``until`` a date: up to the end of that day)."""

from __future__ import annotations

from datetime import date, datetime, time, timedelta, timezone
from typing import Annotated, Any, Optional
from urllib.parse import urlencode

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from planner.refine import fmt_mmss

from ..auth import service as auth_service
from ..deps import MAX_ID, SessionDep
from ..errors import Invalid
from ..web import PageAdmin, render
from . import service

router = APIRouter(include_in_schema=False)

SHOWN = 1000            # rows on the page; the CSV has all
MAX_USER = 120          # as the API's ?user=
CSV_NAME = "fetchwise-history.csv"

Text = Annotated[Optional[str], Query()]


def input_words(i: dict[str, Any]) -> str:
    """One stored input in words: ``g4: deadline → 28:29``."""
    kind, goal = i.get("kind"), i.get("goal", "?")
    if kind == "x1":
        return f"{goal}: deadline → {fmt_mmss(i.get('t_max'))}"
    if kind == "x2":
        return f"{goal}: the robot must attempt it"
    if kind == "x3":
        return f"{goal}: the person takes it over"
    if kind == "x4":
        share = i.get("min_success")
        pct = f"{100 * share:g} %" if isinstance(share, (int, float)) else "?"
        return f"{goal}: success at least {pct} when attempted"
    return f"{kind} {goal}"


def _actor(actor: Optional[str]) -> dict[str, str]:
    kind, _, name = (actor or "").partition(":")
    if not name:
        return {"name": actor or "–", "kind": ""}
    return {"name": name, "kind": "token" if kind == "token" else ""}


def _parse_filter(session: Optional[str], user: Optional[str], since: Optional[str],
                  until: Optional[str]) -> tuple[dict[str, Any], dict[str, str]]:
    """The filter's values for the service, and a message per field that
    does not parse."""
    values: dict[str, Any] = {"session": None, "user": None, "since": None, "until": None}
    errors: dict[str, str] = {}
    s = (session or "").strip()
    if s:
        if s.isdigit() and int(s) <= MAX_ID:   # isdigit: no sign, no spaces, no "1e3"
            values["session"] = int(s)
        else:
            errors["session"] = "a session number: a whole number like 12"
    u = (user or "").strip()
    if len(u) > MAX_USER:
        errors["user"] = f"at most {MAX_USER} characters"
    elif u:
        values["user"] = u
    days: dict[str, date] = {}
    for key, raw in (("since", since), ("until", until)):
        text = (raw or "").strip()
        if not text:
            continue
        try:
            if len(text) != 10:
                raise ValueError
            days[key] = date.fromisoformat(text)
        except ValueError:
            errors[key] = "a date like 2026-03-31"
    if "since" in days:
        values["since"] = datetime.combine(days["since"], time.min, tzinfo=timezone.utc)
    if "until" in days:
        if "since" in days and days["until"] < days["since"]:
            errors["until"] = "is before the from date"
        else:
            # the whole day: up to its last microsecond
            values["until"] = (datetime.combine(days["until"], time.min, tzinfo=timezone.utc)
                               + timedelta(days=1, microseconds=-1))
    return values, errors


def _query(session: Optional[str], user: Optional[str], since: Optional[str],
           until: Optional[str]) -> str:
    """The filter as given, for the CSV link (empty fields left out)."""
    given = [(k, v.strip()) for k, v in (("session", session), ("user", user),
                                          ("since", since), ("until", until)) if v and v.strip()]
    return urlencode(given)


def _what(r: dict[str, Any]) -> str:
    """A row without inputs in words (an undo, a return to an earlier
    revision, revision 0, an approval): its description without the
    ``revision N:`` it starts with (the narrow page hides the description)."""
    text = r["description"] or ""
    head, sep, tail = text.partition(": ")
    return tail if sep and head.startswith("revision ") else text


def _row_view(r: dict[str, Any]) -> dict[str, Any]:
    return dict(r, who=_actor(r["user"]), words=[input_words(i) for i in r["inputs"] or []],
                what=_what(r))


@router.get("/admin/history")
def history_page(request: Request, who: PageAdmin, db: SessionDep, session: Text = None,
                 user: Text = None, since: Text = None, until: Text = None) -> Response:
    values, errors = _parse_filter(session, user, since, until)
    given = {"session": session or "", "user": user or "", "since": since or "",
             "until": until or ""}
    ctx: dict[str, Any] = {"given": given, "errors": errors, "rows": [], "total": 0,
                           "filtered": any(v.strip() for v in given.values()),
                           "shown_max": SHOWN, "csv_url": None,
                           "people": sorted({u.name for u in auth_service.list_users(db=db)}
                                            | {t.name for t in auth_service.list_tokens(db=db)})}
    if errors:
        return render(request, "admin/history.html", ctx, status_code=422, principal=who)
    rows = service.history(db=db, limit=SHOWN, newest_first=True, **values)
    total = len(rows) if len(rows) < SHOWN else service.count(db=db, **values)
    query = _query(session, user, since, until)
    ctx.update(rows=[_row_view(r) for r in rows], total=total,
               csv_url="/admin/history.csv" + (f"?{query}" if query else ""))
    return render(request, "admin/history.html", ctx, principal=who)


@router.get("/admin/history.csv")
def history_csv(who: PageAdmin, db: SessionDep, session: Text = None, user: Text = None,
                since: Text = None, until: Text = None) -> Response:
    values, errors = _parse_filter(session, user, since, until)
    if errors:
        raise Invalid("the filter is invalid: correct it on the history page",
                      errors=[{"loc": k, "msg": v} for k, v in errors.items()])
    rows = service.history(db=db, limit=None, **values)
    return Response(service.to_csv(rows), media_type="text/csv; charset=utf-8",
                    headers={"Content-Disposition": f'attachment; filename="{CSV_NAME}"',
                             "Cache-Control": "no-store"})
