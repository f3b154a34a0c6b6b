"""The operator's pages: the sessions list, a new session, the review of a
revision (map, goals and windows, plans side by side, timeline,
sensitivity, the four inputs, revisions, live planning) and the diff of two
revisions.  Thin like the API routes: they parse the form, call the same
services (app.sessions.service, app.jobs.service) and render what the worker
stored; the view of a stored review is assembled in :func:`review_view`
(no planner call, no SQL beyond the services' reads)."""

from __future__ import annotations

import json
import math
from typing import Annotated, Any, Optional

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import Response
from starlette.datastructures import FormData, UploadFile

from planner import presets
from planner.plan import PlanDiff
from planner.refine import fmt_mmss, parse_time

from .. import pictures
from ..auth.service import Principal, audit
from ..deps import MAX_ID, IdPath, SessionDep, SettingsDep
from ..errors import AppError, Conflict, Invalid, NotFound
from ..jobs import service as jobs
from ..jobs.models import Job
from ..web import Csrf, PageOperator, PageReader, redirect, render
from ..workcells import service as workcells
from ..workcells.models import Workcell
from . import service
from .models import PlanningSession

router = APIRouter(include_in_schema=False)

STATUSES = ("planning", "ready", "infeasible", "failed", "approved")
MAX_GOAL_ROWS = 60
STRIP_W = 420                 # the goal strips' and their axis' width (SVG units)
RELAX_STEP_S = 300.0          # the one-click "relax by 5 min" of the sensitivity table


async def form_data(request: Request) -> FormData:
    """The posted form (parsed once; the CSRF check reads the same)."""
    return await request.form()


Form = Annotated[FormData, Depends(form_data)]


def page_session(session_id: IdPath, db: SessionDep, who: PageReader) -> PlanningSession:
    row = db.get(PlanningSession, session_id)
    if row is None:
        raise NotFound(f"there is no session {session_id}")
    return row


SessionPage = Annotated[PlanningSession, Depends(page_session)]


def _text(form: FormData, key: str, limit: int = 2000) -> str:
    v = form.get(key)
    return v[:limit] if isinstance(v, str) else ""


# -- the sessions list --------------------------------------------------------------

@router.get("/")
def sessions_list(request: Request, who: PageReader, db: SessionDep,
                  status: Annotated[Optional[str], Query(max_length=20)] = None,
                  cursor: Annotated[Optional[str], Query(max_length=40)] = None) -> Response:
    if status not in STATUSES:
        status = None
    page = service.overview(db=db, status=status, limit=50, cursor=cursor)
    return render(request, "sessions.html", {"page": page, "status": status,
                                             "statuses": STATUSES}, principal=who)


# -- a new session ---------------------------------------------------------------------

GOAL_FIELDS = ("id", "item", "destination", "from", "to", "importance")
_LOC_FIELD = {"id": "id", "item": "item", "destination": "destination", "t_min": "from",
              "t_max": "to", "importance": "importance"}


def _blank_rows(n: int = 3) -> list[dict[str, str]]:
    return [{f: "" for f in GOAL_FIELDS} | {"importance": "1"} for _ in range(n)]


def _new_context(db, *, source: str, values: dict[str, Any],
                 errors: Optional[dict[str, list[str]]] = None,
                 general: Optional[list[str]] = None) -> dict[str, Any]:
    cells = workcells.list_workcells(db=db)
    cell = None
    if values.get("workcell"):
        try:
            cell = db.get(Workcell, int(values["workcell"]))
        except (TypeError, ValueError):
            cell = None
    if cell is None and cells and source == "workcell":
        cell = cells[0]
        values["workcell"] = str(cell.id)
    presets_list = [{"name": n, "goals": len(presets.preset_document(n)["goals"]),
                     "description": presets.preset_document(n).get("name", "")}
                    for n in presets.preset_names()]
    return {"source": source, "values": values, "errors": errors or {},
            "general": general or [], "presets": presets_list,
            "workcells": cells, "cell": cell.document if cell is not None else None,
            "cell_id": cell.id if cell is not None else None}


@router.get("/sessions/new")
def new_session_form(request: Request, who: PageReader, db: SessionDep,
                     source: Annotated[str, Query(max_length=20)] = "preset",
                     workcell: Annotated[Optional[int], Query(ge=0, le=MAX_ID)] = None
                     ) -> Response:
    if source not in ("preset", "json", "workcell"):
        source = "preset"
    values: dict[str, Any] = {"preset": "case-mixed", "title": "", "scenario_text": "",
                              "workcell": str(workcell) if workcell is not None else "",
                              "rows": _blank_rows()}
    return render(request, "session_new.html",
                  _new_context(db, source=source, values=values), principal=who)


def _goal_rows(form: FormData) -> list[dict[str, str]]:
    cols = {f: form.getlist(f"goal_{f}") for f in GOAL_FIELDS}
    n = min(max((len(v) for v in cols.values()), default=0), MAX_GOAL_ROWS)
    rows = []
    for i in range(n):
        rows.append({f: (cols[f][i] if i < len(cols[f]) and isinstance(cols[f][i], str)
                         else "")[:200] for f in GOAL_FIELDS})
    return rows


def _goals_from_rows(rows: list[dict[str, str]],
                     errors: dict[str, list[str]]) -> tuple[list[dict[str, Any]], list[int]]:
    """The goals of the table (blank rows left out) and, for each goal, its
    row; a time or a number that does not parse is put in ``errors`` under
    ``goals[row].field``."""
    goals, row_of = [], []
    for i, r in enumerate(rows):
        if not any(r[f].strip() for f in ("id", "item", "destination", "from", "to")):
            continue
        g: dict[str, Any] = {"id": r["id"].strip(), "item": r["item"].strip(),
                             "destination": r["destination"].strip()}
        for field, key in (("from", "t_min"), ("to", "t_max")):
            text = r[field].strip()
            if not text:
                errors.setdefault(f"goals[{i}].{field}", []).append("needed (m:ss)")
                continue
            try:
                g[key] = parse_time(text, 0.0)
            except ValueError as e:
                errors.setdefault(f"goals[{i}].{field}", []).append(str(e))
        imp = r["importance"].strip()
        if imp:
            try:
                g["importance"] = float(imp)
                if not math.isfinite(g["importance"]):
                    raise ValueError
            except ValueError:
                errors.setdefault(f"goals[{i}].importance", []).append(
                    f"{imp!r} is not a number")
        goals.append(g)
        row_of.append(i)
    return goals, row_of


def _place_errors(err: AppError, *, source: str, row_of: list[int],
                  errors: dict[str, list[str]], general: list[str]) -> None:
    """Each problem of a 422 next to the field it is about."""
    import re

    for e in err.errors or [{"loc": "", "msg": err.detail}]:
        loc, msg = str(e.get("loc", "")), str(e.get("msg", ""))
        if source == "workcell":
            m = re.match(r"^goals\[(\d+)\]\.(\w+)", loc)
            if m and int(m.group(1)) < len(row_of):
                field = _LOC_FIELD.get(m.group(2))
                if field:
                    errors.setdefault(f"goals[{row_of[int(m.group(1))]}].{field}",
                                      []).append(msg)
                    continue
            if loc == "goals" or loc.startswith("goals"):
                errors.setdefault("goals", []).append(f"{loc}: {msg}" if loc != "goals"
                                                      else msg)
                continue
        if source == "json":
            errors.setdefault("scenario_text", []).append(f"{loc}: {msg}" if loc else msg)
            continue
        if loc in ("preset", "workcell", "title"):
            errors.setdefault(loc, []).append(msg)
            continue
        general.append(f"{loc}: {msg}" if loc else msg)


@router.post("/sessions/new", dependencies=[Csrf])
def new_session(request: Request, who: PageReader, db: SessionDep, settings: SettingsDep,
                form: Form) -> Response:
    source = _text(form, "source", 20)
    if source not in ("preset", "json", "workcell"):
        source = "preset"
    action = _text(form, "action", 40) or "create"
    rows = _goal_rows(form)
    values: dict[str, Any] = {"preset": _text(form, "preset", 100),
                              "title": _text(form, "title", 200),
                              "scenario_text": _text(form, "scenario_text", 1 << 20),
                              "workcell": _text(form, "workcell", 20), "rows": rows}
    errors: dict[str, list[str]] = {}
    general: list[str] = []

    if action == "add_row":
        if len(rows) < MAX_GOAL_ROWS:
            rows.append(_blank_rows(1)[0])
        return render(request, "session_new.html",
                      _new_context(db, source=source, values=values), principal=who)
    if action.startswith("remove_row:"):
        try:
            del rows[int(action.split(":", 1)[1])]
        except (ValueError, IndexError):
            pass
        return render(request, "session_new.html",
                      _new_context(db, source=source, values=values), principal=who)
    if action == "choose_workcell":
        return render(request, "session_new.html",
                      _new_context(db, source="workcell", values=values), principal=who)

    body: dict[str, Any] = {}
    row_of: list[int] = []
    if values["title"].strip():
        body["title"] = values["title"].strip()
    if source == "preset":
        body["preset"] = values["preset"]
    elif source == "json":
        text = values["scenario_text"]
        upload = form.get("scenario_file")
        if isinstance(upload, UploadFile) and upload.filename:
            raw = upload.file.read(settings.max_body_bytes + 1)
            if len(raw) > settings.max_body_bytes:
                errors["scenario_file"] = [f"the file is over {settings.max_body_bytes} bytes"]
            else:
                try:
                    text = raw.decode("utf-8")
                except UnicodeDecodeError:
                    errors["scenario_file"] = ["the file is not UTF-8 text"]
                values["scenario_text"] = text
        if not errors:
            if not text.strip():
                errors["scenario_text"] = ["paste a scenario (JSON) or choose a file"]
            else:
                try:
                    body["scenario"] = json.loads(text)
                except json.JSONDecodeError as e:
                    errors["scenario_text"] = [f"not JSON: {e.msg} at line {e.lineno}, "
                                               f"column {e.colno}"]
    else:
        try:
            body["workcell"] = int(values["workcell"])
        except ValueError:
            errors["workcell"] = ["choose a workcell"]
        goals, row_of = _goals_from_rows(rows, errors)
        if not goals and not errors:
            errors["goals"] = ["add at least one goal"]
        body["goals"] = goals
    if not errors:
        try:
            session, _ = service.create_session(db=db, settings=settings, principal=who,
                                                body=body)
            return redirect(f"/sessions/{session.id}")
        except Invalid as e:
            db.rollback()
            _place_errors(e, source=source, row_of=row_of, errors=errors, general=general)
    return render(request, "session_new.html",
                  _new_context(db, source=source, values=values, errors=errors,
                               general=general),
                  principal=who, status_code=422)


# -- the review of a revision ------------------------------------------------------------

def _p_class(p: Optional[float]) -> str:
    if p is None:
        return ""
    return "p-high" if p >= 0.9 else "p-mid" if p >= 0.6 else "p-low"


def _names(scenario: dict[str, Any]) -> tuple[dict, dict]:
    locs = {loc["id"]: (loc.get("name") or loc["id"]) for loc in scenario.get("locations", [])}
    items = {it["id"]: it for it in scenario.get("items", [])}
    return locs, items


def review_view(*, scenario: dict[str, Any], document: dict[str, Any],
                plan_k: int) -> dict[str, Any]:
    """Everything the review page shows of a stored review, as plain values:
    goals with windows and the selected plan's arrival spread, plans side by
    side with what each changes against Plan 1, the pictures, sensitivity
    rows in order of saving, skipped goals, infeasibility."""
    locs, items = _names(scenario)
    plans = document.get("diverse") or []
    task_plans = document.get("task_plans") or []
    k = plan_k if 1 <= plan_k <= len(plans) else 1
    plan = plans[k - 1] if plans else None
    steps = task_plans[k - 1] if len(task_plans) >= k else []
    cons = scenario.get("constraints") or {}
    must, person = set(cons.get("must_attempt") or ()), set(cons.get("must_skip") or ())
    cost = scenario.get("cost") or {}
    default_min = cost.get("min_success", 0.1)
    t0, t1 = pictures.axis_range(scenario, task_plans)
    goals = []
    for g in scenario.get("goals", []):
        gid = g["id"]
        item = items.get(g["item"], {})
        pos = None
        p = lo = hi = None
        arrival = None
        if plan is not None:
            if gid in plan["attempted"]:
                pos = plan["attempted"].index(gid) + 1
                arrival = pictures.arrival_of(steps, gid)
            p = plan["success"].get(gid)
            lo, hi = (plan.get("success_interval") or {}).get(gid, (None, None))
        late = plan is not None and gid in (plan.get("median_late") or [])
        goals.append({
            "id": gid, "item": item.get("name") or g["item"], "item_id": g["item"],
            "source": locs.get(item.get("location"), item.get("location", "")),
            "destination": locs.get(g["destination"], g["destination"]),
            "t_min": g["t_min"], "t_max": g["t_max"], "importance": g.get("importance", 1.0),
            "min_success": g.get("min_success"), "default_min": default_min,
            "must": gid in must, "person": gid in person, "position": pos,
            "p": p, "p_lo": lo, "p_hi": hi, "p_class": _p_class(p), "late": late,
            "attempted": pos is not None, "arrival": arrival,
            "strip": pictures.window_strip(g["t_min"], g["t_max"], arrival, t0=t0, t1=t1,
                                           width=STRIP_W, height=30, label=gid)})
    ids = [g["id"] for g in goals]
    columns = []
    diffs = document.get("diffs") or []
    for i, pl in enumerate(plans):
        d = diffs[i] if i < len(diffs) else None
        lines: list[str] = []
        if i > 0 and d is not None:
            lines = PlanDiff(**{f: d[f] for f in (
                "cost_change", "human_cost_change", "robot_cost_change", "order_moves",
                "robot_takes", "person_takes", "success_changes")}).lines()
        cells = []
        for gid in ids:
            if gid in pl["attempted"]:
                pg = pl["success"].get(gid)
                cells.append({"goal": gid, "position": pl["attempted"].index(gid) + 1,
                              "p": pg, "p_class": _p_class(pg)})
            else:
                cells.append({"goal": gid, "position": None, "p": None, "p_class": ""})
        columns.append({"k": i + 1, "cost": pl["cost"], "human_cost": pl["human_cost"],
                        "robot_cost": pl["robot_cost"], "cells": cells,
                        "skipped": pl["skipped"], "changes": lines,
                        "order": [{"goal": gid, "item": items.get(
                            next((gg["item"] for gg in scenario["goals"] if gg["id"] == gid),
                                 ""), {}).get("name", "")} for gid in pl["attempted"]]})
    sens = document.get("sensitivity") or {}
    t_max_of = {g["id"]: g["t_max"] for g in goals}
    rows = []
    for r in sens.get("rows") or []:
        rows.append(dict(r, t_max=t_max_of.get(r["goal"]),
                         relax_by=(r["relaxed_t_max"] - t_max_of.get(r["goal"], 0.0))))
    rows.sort(key=lambda r: (-(r.get("reduction_pct") if r.get("reduction_pct") is not None
                               else -1e9), r["goal"]))
    skipped = document.get("skipped") or []
    return {
        "plan": plan, "k": k, "plans": columns, "goals": goals, "steps": steps,
        "status": document.get("status"), "stats": document.get("stats") or {},
        "band_size": document.get("band_size"), "samples": (plan or {}).get("samples"),
        "sensitivity": rows, "relax_s": sens.get("relax_s", RELAX_STEP_S),
        "skipped": skipped, "infeasibility": document.get("infeasibility"),
        "axis": pictures.time_axis(t0, t1, width=STRIP_W),
        "map": pictures.floor_map(scenario, steps, title=f"Floor map: the route of Plan {k}"),
        "gantt": pictures.gantt(steps, t0=t0, t1=t1, title=f"Task timeline of Plan {k}")
        if steps else None,
    }


def _scenario_goals(scenario: dict[str, Any]) -> list[dict[str, Any]]:
    cons = scenario.get("constraints") or {}
    must, person = set(cons.get("must_attempt") or ()), set(cons.get("must_skip") or ())
    return [dict(g, must=g["id"] in must, person=g["id"] in person)
            for g in scenario.get("goals", [])]


def review_page(request: Request, *, db, who: Principal, session: PlanningSession,
                number: Optional[int] = None, plan_k: int = 1, form_values=None,
                form_errors=None, general_errors=None, banner=None,
                status_code: int = 200) -> Response:
    """The review page of revision ``number`` (default: the current one,
    which may be revised and approved; an earlier one is read-only)."""
    current = session.current_revision
    n = current if number is None else number
    rev = service.revision_row(db=db, session=session, number=n)
    revd = service.revision_dict(db, rev)
    doc = job = None
    failed = None
    try:
        doc, job = service.review_of(db=db, session=session, number=n)
    except Conflict as e:
        failed = e.detail
        job = db.get(Job, revd["job"]["id"]) if revd.get("job") else None
    view = review_view(scenario=rev.scenario, document=doc.document, plan_k=plan_k) \
        if doc is not None else None
    approval = None
    if session.status == "approved":
        try:
            approval = service.approval_dict(service.approval_of(db=db, session=session))
        except NotFound:
            approval = None
    revisions = service.list_revisions(db=db, session=session)
    ctx = {
        "session": service.session_dict(session), "rev": revd, "n": n, "current": current,
        "read_only": n != current or session.status == "approved",
        "is_current": n == current, "view": view, "job": jobs.job_dict(job) if job else None,
        "progress": _progress(job),
        "failed": failed, "approval": approval, "revisions": revisions,
        "scenario_goals": _scenario_goals(rev.scenario), "form": form_values or {},
        "form_errors": form_errors or {}, "general_errors": general_errors or [],
        "banner": banner, "relax_step": RELAX_STEP_S,
        "planning": doc is None and failed is None,
    }
    return render(request, "review.html", ctx, principal=who, status_code=status_code)


PROGRESS_KEYS = ("phase", "nodes", "elapsed_s", "incumbent_cost", "lower_bound", "gap",
                 "tasks_done", "tasks_total")


def _progress(job: Optional[Job]) -> dict[str, Any]:
    p = (job.progress if job is not None and isinstance(job.progress, dict) else None) or {}
    return {k: p.get(k) for k in PROGRESS_KEYS}


@router.get("/sessions/{session_id}")
def session_page(request: Request, who: PageReader, db: SessionDep, session: SessionPage,
                 plan: Annotated[int, Query(ge=1, le=100)] = 1) -> Response:
    return review_page(request, db=db, who=who, session=session, plan_k=plan)


@router.get("/sessions/{session_id}/revisions/{number}")
def revision_page(request: Request, who: PageReader, db: SessionDep, session: SessionPage,
                  number: IdPath, plan: Annotated[int, Query(ge=1, le=100)] = 1) -> Response:
    return review_page(request, db=db, who=who, session=session, number=number, plan_k=plan)


# -- the four inputs, undo, revert ------------------------------------------------------------

def _inputs_from_form(form: FormData, goals: list[dict[str, Any]],
                      errors: dict[str, list[str]]) -> tuple[list[dict[str, Any]], list[tuple]]:
    """The inputs of the form (x1 new deadline, x2 robot must do, x3 person
    takes over, x4 minimum success in %) for every goal, and for each input
    the (goal, field) it came from."""
    inputs: list[dict[str, Any]] = []
    origin: list[tuple[str, str]] = []
    for g in goals:
        gid = g["id"]
        text = _text(form, f"t_max.{gid}", 40).strip()
        if text:
            try:
                t = parse_time(text, float(g["t_max"]))
                inputs.append({"kind": "x1", "goal": gid, "t_max": t})
                origin.append((gid, "t_max"))
            except ValueError as e:
                errors.setdefault(f"{gid}.t_max", []).append(str(e))
        if form.get(f"x2.{gid}") and not g["must"]:
            inputs.append({"kind": "x2", "goal": gid})
            origin.append((gid, "x2"))
        if form.get(f"x3.{gid}") and not g["person"]:
            inputs.append({"kind": "x3", "goal": gid})
            origin.append((gid, "x3"))
        text = _text(form, f"min_success.{gid}", 40).strip().rstrip("%").strip()
        if text:
            try:
                v = float(text)
                if not math.isfinite(v):
                    raise ValueError
                inputs.append({"kind": "x4", "goal": gid, "min_success": v / 100.0})
                origin.append((gid, "min_success"))
            except ValueError:
                errors.setdefault(f"{gid}.min_success", []).append(
                    f"{text!r} is not a percentage (0 to 100)")
    return inputs, origin


def _form_values(form: FormData) -> dict[str, str]:
    return {k: v[:200] for k, v in form.multi_items() if isinstance(v, str)
            and k != "csrf_token"}


@router.post("/sessions/{session_id}/revise", dependencies=[Csrf])
def revise(request: Request, who: PageOperator, db: SessionDep, settings: SettingsDep,
           session: SessionPage, form: Form) -> Response:
    try:
        base = int(_text(form, "base", 20))
    except ValueError:
        base = -1
    note = _text(form, "note", 2000).strip() or None
    values = _form_values(form)
    errors: dict[str, list[str]] = {}
    general: list[str] = []
    rev = service.revision_row(db=db, session=session, number=session.current_revision)
    goals = _scenario_goals(rev.scenario)
    kwargs: dict[str, Any] = {}
    origin: list[tuple] = []
    if form.get("undo"):
        kwargs["undo"] = True
    elif _text(form, "revert_to", 20):
        try:
            kwargs["revert_to"] = int(_text(form, "revert_to", 20))
        except ValueError:
            general.append("revert_to: not a revision number")
    elif _text(form, "relax_goal", 200):
        gid = _text(form, "relax_goal", 200)
        try:
            t = float(_text(form, "relax_t_max", 40))
        except ValueError:
            t = float("nan")
        kwargs["inputs"] = [{"kind": "x1", "goal": gid, "t_max": t}]
        origin = [(gid, "t_max")]
        values = {}
    else:
        inputs, origin = _inputs_from_form(form, goals, errors)
        if not inputs and not errors:
            general.append("nothing to change: fill in a new deadline, tick a box or give a "
                           "minimum success for at least one goal")
        kwargs["inputs"] = inputs
    if not errors and not general:
        try:
            service.add_revision(db=db, settings=settings, principal=who, session=session,
                                 base=base, note=note, **kwargs)
            return redirect(f"/sessions/{session.id}")
        except Conflict as e:
            db.rollback()
            db.refresh(session)
            banner = {"kind": "alert", "text": (
                f"Not applied: {e.detail}. The page now shows revision "
                f"{session.current_revision}; your entries are kept below, check them "
                "against it and send again.")}
            return review_page(request, db=db, who=who, session=session, form_values=values,
                               banner=banner, status_code=409)
        except Invalid as e:
            db.rollback()
            for item in e.errors or [{"loc": "", "msg": e.detail}]:
                loc, msg = str(item.get("loc", "")), str(item.get("msg", ""))
                import re
                m = re.match(r"^inputs\[(\d+)\]", loc)
                if m and int(m.group(1)) < len(origin):
                    gid, field = origin[int(m.group(1))]
                    errors.setdefault(f"{gid}.{field}", []).append(msg)
                else:
                    general.append(f"{loc}: {msg}" if loc else msg)
    return review_page(request, db=db, who=who, session=session, form_values=values,
                       form_errors=errors, general_errors=general, status_code=422,
                       banner={"kind": "alert", "text": "Nothing was changed: see the "
                               "problems below."})


@router.post("/sessions/{session_id}/approve", dependencies=[Csrf])
def approve(request: Request, who: PageOperator, db: SessionDep, session: SessionPage,
            form: Form) -> Response:
    try:
        revision, choice = int(_text(form, "revision", 20)), int(_text(form, "choice", 20))
    except ValueError:
        raise Invalid("the approval needs a revision and a plan number") from None
    try:
        service.approve(db=db, principal=who, session=session, revision=revision,
                        choice=choice, settings=request.app.state.settings)
    except (Conflict, Invalid) as e:
        db.rollback()
        db.refresh(session)
        return review_page(request, db=db, who=who, session=session, status_code=e.status,
                           banner={"kind": "alert", "text": f"Not approved: {e.detail}"
                                   + "".join(f" {x['msg']}" for x in e.errors)})
    return redirect(f"/sessions/{session.id}")


@router.post("/sessions/{session_id}/jobs/{job_id}/{action}", dependencies=[Csrf])
def job_action(request: Request, who: PageOperator, db: SessionDep, settings: SettingsDep,
               session: SessionPage, job_id: IdPath, action: str) -> Response:
    job = db.get(Job, job_id)
    if job is None or job.session_id != session.id:
        raise NotFound(f"session {session.id} has no job {job_id}")
    if action == "cancel":
        job = jobs.request_cancel(db=db, job=job)
    elif action == "retry":
        job = jobs.retry(db=db, job=job, settings=settings)
    else:
        raise NotFound(f"no job action {action!r} (cancel or retry)")
    audit(db=db, actor=who.actor, action=f"job.{action}", session_id=session.id,
          detail={"job": job.id, "revision": job.revision})
    db.commit()
    return redirect(f"/sessions/{session.id}" + (f"/revisions/{job.revision}"
                                                 if job.revision != session.current_revision
                                                 else ""))


# -- the diff of two revisions -----------------------------------------------------------------

def _goal_facts(scenario: dict[str, Any]) -> dict[str, dict[str, Any]]:
    cons = scenario.get("constraints") or {}
    must, person = set(cons.get("must_attempt") or ()), set(cons.get("must_skip") or ())
    return {g["id"]: {"window": f"{fmt_mmss(g['t_min'])}–{fmt_mmss(g['t_max'])}",
                      "robot must do": "yes" if g["id"] in must else "no",
                      "person does it": "yes" if g["id"] in person else "no",
                      "minimum success": "–" if g.get("min_success") is None
                      else f"{100 * g['min_success']:.0f} %"}
            for g in scenario.get("goals", [])}


@router.get("/sessions/{session_id}/diff")
def diff_page(request: Request, who: PageReader, db: SessionDep, session: SessionPage,
              a: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
              b: Annotated[Optional[int], Query(ge=0, le=MAX_ID)] = None) -> Response:
    b = session.current_revision if b is None else b
    ra = service.revision_row(db=db, session=session, number=a)
    rb = service.revision_row(db=db, session=session, number=b)
    fa, fb = _goal_facts(ra.scenario), _goal_facts(rb.scenario)
    changes = []
    for gid in list(dict.fromkeys(list(fa) + list(fb))):
        for key in ("window", "robot must do", "person does it", "minimum success"):
            va, vb = fa.get(gid, {}).get(key, "–"), fb.get(gid, {}).get(key, "–")
            if va != vb:
                changes.append({"goal": gid, "what": key, "a": va, "b": vb})
    plans = {}
    for label, r in (("a", ra), ("b", rb)):
        d = service.revision_dict(db, r)
        plans[label] = d
    return render(request, "diff.html", {"session": service.session_dict(session), "a": a,
                                         "b": b, "changes": changes, "ra": plans["a"],
                                         "rb": plans["b"],
                                         "revisions": service.list_revisions(db=db,
                                                                             session=session)},
                  principal=who)
