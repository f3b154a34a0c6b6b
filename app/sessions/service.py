"""Planning sessions: creating them, revising them (no lost update), reading
their reviews and approving a plan.  Keyword-only functions, no FastAPI.

Every function that changes something writes it and its audit row in one
transaction and commits; a job is handed to the queue only after that
commit (app.jobs.service.enqueue_after_commit), and a failed request stores
nothing (the caller's session is rolled back)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Optional

from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from planner import presets
from planner.loop import Refinement
from planner.scenario import Scenario, ScenarioError

from .. import convert
from ..auth.service import Principal, audit
from ..config import Settings
from ..db import rfc3339, utcnow
from ..errors import Conflict, Invalid, NotFound, invalid_from_scenario_error
from ..jobs import service as jobs
from ..jobs.models import Job
from ..workcells.models import Workcell
from .models import Approval, ApprovalSeq, PlanningSession, PlanRow, ReviewDoc, Revision

MAX_PAGE = 200


def _canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def _scenario_or_422(doc: Any, *, prefix: str = "") -> Scenario:
    try:
        return convert.scenario_from_dict(doc)
    except ScenarioError as e:
        raise invalid_from_scenario_error(e, prefix=prefix) from None


def resolve_scenario(*, db: Session, body: dict[str, Any]) -> Scenario:
    """The scenario of a POST /sessions body (scenario | preset | workcell
    with goals and constraints), validated; 422 naming every problem."""
    given = [k for k in ("scenario", "preset", "workcell") if body.get(k) is not None]
    if len(given) != 1:
        raise Invalid("give one of: scenario, preset, or workcell with goals",
                      errors=[{"loc": "", "msg": "exactly one of scenario, preset, workcell "
                                                 f"is needed (got {', '.join(given) or 'none'})"}])
    kind = given[0]
    extra = [k for k in ("goals", "constraints") if body.get(k) is not None]
    if kind != "workcell" and extra:
        raise Invalid("goals and constraints go with a workcell",
                      errors=[{"loc": k, "msg": "only with a workcell"} for k in extra])
    if kind == "scenario":
        return _scenario_or_422(body["scenario"], prefix="scenario")
    if kind == "preset":
        name = body["preset"]
        try:
            doc = presets.preset_document(name)
        except KeyError:
            raise Invalid("unknown preset", errors=[{
                "loc": "preset", "msg": f"no preset {name!r}; the presets are "
                                        + ", ".join(presets.preset_names())}]) from None
        return _scenario_or_422(doc)
    cell = db.get(Workcell, body["workcell"])
    if cell is None:
        raise Invalid("unknown workcell",
                      errors=[{"loc": "workcell", "msg": f"no workcell {body['workcell']}"}])
    if body.get("goals") is None:
        raise Invalid("a workcell needs goals",
                      errors=[{"loc": "goals", "msg": "missing (a required field)"}])
    doc = dict(cell.document)
    doc["goals"] = body["goals"]
    if body.get("constraints") is not None:
        doc["constraints"] = body["constraints"]
    return _scenario_or_422(doc)


def session_dict(s: PlanningSession) -> dict[str, Any]:
    return {"id": s.id, "title": s.title, "status": s.status,
            "current_revision": s.current_revision, "created_at": rfc3339(s.created_at),
            "created_by": s.created_by, "updated_at": rfc3339(s.updated_at),
            "approved": s.status == "approved"}


def create_session(*, db: Session, settings: Settings, principal: Principal,
                   body: dict[str, Any],
                   idempotency_key: Optional[str] = None) -> tuple[PlanningSession, bool]:
    """A new session with revision 0 queued for planning; (session, created).
    With ``idempotency_key``: the same key and body give back the session
    made first (created False); the same key with another body is a 422."""
    request_hash = hashlib.sha256(_canonical(body).encode()).hexdigest()
    if idempotency_key is not None:
        if not 1 <= len(idempotency_key) <= 200:
            raise Invalid("invalid Idempotency-Key", errors=[{
                "loc": "header.Idempotency-Key", "msg": "must be 1 to 200 characters"}])
        earlier = _by_key(db, idempotency_key, request_hash)
        if earlier is not None:
            return earlier, False
    scenario = resolve_scenario(db=db, body=body)
    now = utcnow()
    title = body.get("title")
    session = PlanningSession(title=title if title is not None else scenario.name,
                              status="planning", scenario=convert.scenario_to_dict(scenario),
                              current_revision=0, created_at=now, created_by=principal.actor,
                              updated_at=now, idempotency_key=idempotency_key,
                              request_hash=request_hash)
    db.add(session)
    try:
        db.flush()
    except IntegrityError:  # the same key, posted at the same moment
        db.rollback()
        earlier = _by_key(db, idempotency_key, request_hash) if idempotency_key else None
        if earlier is None:
            raise
        return earlier, False
    rev = Revision(session_id=session.id, number=0, parent=None, undo_of=None, goto_of=None,
                   inputs=[], description="revision 0: as given", note=None,
                   scenario=session.scenario, scenario_hash=convert.scenario_hash(scenario),
                   created_at=now, created_by=principal.actor)
    db.add(rev)
    db.flush()
    job = jobs.create_job(db=db, session_id=session.id, revision=rev)
    audit(db=db, actor=principal.actor, action="session.create", session_id=session.id,
          detail={"title": session.title, "source": next(
              k for k in ("scenario", "preset", "workcell") if body.get(k) is not None),
              "job": job.id})
    jobs.enqueue_after_commit(db, job.id, settings=settings)
    db.commit()
    return session, True


def _by_key(db: Session, key: str, request_hash: str) -> Optional[PlanningSession]:
    earlier = db.scalar(select(PlanningSession).where(PlanningSession.idempotency_key == key))
    if earlier is None:
        return None
    if earlier.request_hash != request_hash:
        raise Invalid("this Idempotency-Key was used with another body",
                      errors=[{"loc": "header.Idempotency-Key",
                               "msg": f"already used for session {earlier.id} with a "
                                      "different body"}], session=earlier.id)
    return earlier


def list_sessions(*, db: Session, status: Optional[str] = None, limit: int = 50,
                  cursor: Optional[str] = None) -> dict[str, Any]:
    """Newest first; ``cursor`` is the ``next_cursor`` of the page before."""
    q = select(PlanningSession).order_by(PlanningSession.id.desc())
    if status:
        q = q.where(PlanningSession.status == status)
    if cursor:
        try:
            before = int(cursor)
        except ValueError:
            raise Invalid("invalid cursor", errors=[{"loc": "query.cursor",
                                                     "msg": "not a cursor of this list"}]) from None
        q = q.where(PlanningSession.id < before)
    limit = max(1, min(limit, MAX_PAGE))
    rows = list(db.scalars(q.limit(limit + 1)))
    more = len(rows) > limit
    rows = rows[:limit]
    return {"items": [session_dict(s) for s in rows],
            "next_cursor": str(rows[-1].id) if more else None}


# -- revisions ---------------------------------------------------------------

def revision_row(*, db: Session, session: PlanningSession, number: int) -> Revision:
    rev = db.scalar(select(Revision).where(Revision.session_id == session.id,
                                           Revision.number == number))
    if rev is None:
        raise NotFound(f"session {session.id} has no revision {number}; the revisions are 0 "
                       f"to {session.current_revision}")
    return rev


def _job_of(db: Session, rev: Revision) -> Optional[Job]:
    return db.scalar(select(Job).where(Job.revision_id == rev.id).order_by(Job.id.desc())
                     .limit(1))


def _result(doc: Optional[ReviewDoc]) -> Optional[dict[str, Any]]:
    if doc is None:
        return None
    d = doc.document
    best = d.get("best") or {}
    return {"status": doc.status, "cost": best.get("cost"),
            "plans": len(d.get("diverse") or []),
            "skipped": best.get("skipped"), "planned_at": rfc3339(doc.created_at)}


def revision_dict(db: Session, rev: Revision) -> dict[str, Any]:
    job = _job_of(db, rev)
    doc = db.scalar(select(ReviewDoc).where(ReviewDoc.revision_id == rev.id))
    return _revision_out(rev, job, _result(doc))


def _revision_out(rev: Revision, job: Optional[Job],
                  result: Optional[dict[str, Any]]) -> dict[str, Any]:
    scen = rev.scenario
    return {"number": rev.number, "parent": rev.parent, "undo_of": rev.undo_of,
            "revert_to": rev.goto_of, "inputs": rev.inputs, "description": rev.description,
            "note": rev.note, "constraints": scen.get("constraints", {}),
            "goals": scen.get("goals", []), "created_at": rfc3339(rev.created_at),
            "created_by": rev.created_by, "scenario_hash": rev.scenario_hash,
            "job": jobs.job_dict(job) if job is not None else None, "result": result}


def list_revisions(*, db: Session, session: PlanningSession) -> list[dict[str, Any]]:
    """Every revision as revision_dict has it, in four queries whatever their
    number (a review's result from its stored plan rows, not its document)."""
    revs = list(db.scalars(select(Revision).where(Revision.session_id == session.id)
                           .order_by(Revision.number)))
    ids = [r.id for r in revs]
    latest: dict[int, Job] = {}
    for j in db.scalars(select(Job).where(Job.revision_id.in_(ids)).order_by(Job.id)):
        latest[j.revision_id] = j
    docs = {rid: (status, at) for rid, status, at in db.execute(
        select(ReviewDoc.revision_id, ReviewDoc.status, ReviewDoc.created_at)
        .where(ReviewDoc.revision_id.in_(ids)))}
    plans: dict[int, list[tuple[int, float, list]]] = {}
    for rid, k, cost, skipped in db.execute(
            select(PlanRow.revision_id, PlanRow.k, PlanRow.cost, PlanRow.skipped)
            .where(PlanRow.revision_id.in_(ids))):
        plans.setdefault(rid, []).append((k, cost, skipped))
    out = []
    for rev in revs:
        result = None
        if rev.id in docs:
            status, at = docs[rev.id]
            rows = sorted(plans.get(rev.id, []))
            first = rows[0] if rows and rows[0][0] == 1 else None
            result = {"status": status, "cost": first[1] if first else None,
                      "plans": len(rows), "skipped": first[2] if first else None,
                      "planned_at": rfc3339(at)}
        out.append(_revision_out(rev, latest.get(rev.id), result))
    return out


@dataclass(frozen=True)
class _ScenarioOnly:
    """Revision 0 for replaying the history: the loop's changes need only the
    scenario; the world samples are built by the worker that plans."""

    scenario: Scenario


def _stale(session: PlanningSession, base: int) -> Conflict:
    if session.status == "approved":
        return Conflict(f"session {session.id} is approved: no more revisions",
                        current_revision=session.current_revision)
    return Conflict(f"revision {base} is not the current revision: the current revision is "
                    f"{session.current_revision}", current_revision=session.current_revision)


def add_revision(*, db: Session, settings: Settings, principal: Principal,
                 session: PlanningSession, base: int, inputs: Optional[list[Any]] = None,
                 undo: bool = False, revert_to: Optional[int] = None,
                 note: Optional[str] = None) -> Revision:
    """Revision base+1 of the session, queued for planning.  409 (naming the
    current revision) when ``base`` is not current or the session is
    approved; two requests on one base: one wins (the revision number is
    unique per session and the session's current revision moves with a
    conditional UPDATE), the other gets the 409.  422 for an invalid change."""
    given = (inputs is not None) + bool(undo) + (revert_to is not None)
    if given != 1:
        raise Invalid("give one of: inputs, undo, revert_to",
                      errors=[{"loc": "", "msg": "exactly one of inputs, undo: true, "
                                                 "revert_to is needed"}])
    if session.status == "approved" or base != session.current_revision:
        raise _stale(session, base)
    stored = list(db.scalars(select(Revision).where(Revision.session_id == session.id)
                             .order_by(Revision.number)))
    records = [{"number": r.number, "parent": r.parent, "inputs": r.inputs,
                "undo_of": r.undo_of, "goto_of": r.goto_of, "scenario_hash": r.scenario_hash}
               for r in stored]
    loop = Refinement.replay(_ScenarioOnly(convert.scenario_from_dict(stored[0].scenario)),
                             records)
    try:
        if undo:
            new = loop.change(undo=True)
        elif revert_to is not None:
            new = loop.change(goto=revert_to)
        else:
            new = loop.change(inputs=inputs)
    except ScenarioError as e:
        err = invalid_from_scenario_error(e, detail="the change is refused")
        for item in err.errors:  # the loop's "goto" is the API's "revert_to"
            if item["loc"] == "goto":
                item["loc"] = "revert_to"
        raise err from None
    now = utcnow()
    moved = db.execute(update(PlanningSession)
                       .where(PlanningSession.id == session.id,
                              PlanningSession.current_revision == base,
                              PlanningSession.status != "approved")
                       .values(current_revision=new.number, status="planning", updated_at=now)
                       ).rowcount
    if not moved:
        db.rollback()
        db.refresh(session)
        raise _stale(session, base)
    rev = Revision(session_id=session.id, number=new.number, parent=new.parent,
                   undo_of=new.undo_of, goto_of=new.goto_of,
                   inputs=[i.model_dump(mode="json", exclude_none=True) for i in new.inputs],
                   description=new.describe(), note=note,
                   scenario=convert.scenario_to_dict(new.scenario),
                   scenario_hash=loop.key(new.number), created_at=now,
                   created_by=principal.actor)
    db.add(rev)
    try:
        db.flush()
    except IntegrityError:
        db.rollback()
        db.refresh(session)
        raise _stale(session, base) from None
    job = jobs.create_job(db=db, session_id=session.id, revision=rev)
    audit(db=db, actor=principal.actor, action="revision.create", session_id=session.id,
          detail={"revision": rev.number, "description": rev.description, "note": note,
                  "job": job.id})
    jobs.enqueue_after_commit(db, job.id, settings=settings)
    db.commit()
    db.refresh(session)
    return rev


# -- reviews and approval ------------------------------------------------------

def review_of(*, db: Session, session: PlanningSession,
              number: int) -> tuple[Optional[ReviewDoc], Optional[Job]]:
    """(the stored review, None) when planned; (None, the job) while it is
    planned; 409 when its job failed or was cancelled before any plan."""
    rev = revision_row(db=db, session=session, number=number)
    doc = db.scalar(select(ReviewDoc).where(ReviewDoc.revision_id == rev.id))
    if doc is not None:
        return doc, None
    job = _job_of(db, rev)
    if job is not None and job.status in ("failed", "cancelled"):
        raise Conflict(f"revision {number} has no review: its job {job.id} {job.status}"
                       + (f" ({job.error})" if job.error else "")
                       + f"; retry it with POST /api/v1/jobs/{job.id}/retry",
                       job=jobs.job_dict(job))
    return None, job


def task_plan(*, doc: ReviewDoc, k: int) -> list[Any]:
    plans = doc.document.get("task_plans") or []
    if not 1 <= k <= len(plans):
        raise NotFound(f"there is no plan {k}: the review has plans 1 to {len(plans)}"
                       if plans else "the review has no plan")
    return plans[k - 1]


def approval_dict(a: Approval) -> dict[str, Any]:
    return dict(a.document, approved_by=a.approved_by, approved_at=rfc3339(a.approved_at),
                seq=a.seq)


def approve(*, db: Session, principal: Principal, session: PlanningSession, revision: int,
            choice: int, settings: Optional[Settings] = None) -> Approval:
    """Approve plan ``choice`` of the current revision: the approval is the
    dispatch document stored when it was planned (no planner call).  The
    webhooks' ``approval`` event is emitted in the same transaction (its
    deliveries handed to the queue after the commit, with ``settings``)."""
    if session.status == "approved" or db.scalar(
            select(Approval.id).where(Approval.session_id == session.id)) is not None:
        raise Conflict(f"session {session.id} is approved already")
    if revision != session.current_revision:
        raise Conflict(f"revision {revision} is not the current revision: the current "
                       f"revision is {session.current_revision}",
                       current_revision=session.current_revision)
    rev = revision_row(db=db, session=session, number=revision)
    doc = db.scalar(select(ReviewDoc).where(ReviewDoc.revision_id == rev.id))
    if doc is None:
        raise Conflict(f"revision {revision} is not planned yet")
    dispatches = doc.dispatches or []
    if not dispatches or doc.document.get("best") is None:
        raise Conflict(f"revision {revision} has no feasible plan: nothing to approve")
    if not 1 <= choice <= len(dispatches):
        raise Invalid("no such plan", errors=[{"loc": "choice", "msg": f"there is no Plan "
                                               f"{choice}: the review shows Plan 1 to "
                                               f"{len(dispatches)}"}])
    d = dispatches[choice - 1]
    now = utcnow()
    # stored at the precision it is shown (ms), so that ?since=<approved_at>
    # of the last approval read never returns it again
    now = now.replace(microsecond=now.microsecond // 1000 * 1000)
    document = {"session": session.id, "revision": revision, "choice": choice,
                "plan": d.get("plan"), "task_plan": d["robot"]["steps"],
                "person_goals": d["person"]["goals"], "source": d["source"],
                "cost": d.get("cost"), "robot": d.get("robot"), "kind": d.get("kind")}
    # the conditional UPDATE first (before the approval is added, so that it
    # does not autoflush the INSERT outside the try below): of two approvals
    # one moves the session, the other gets the 409
    moved = db.execute(update(PlanningSession)
                       .where(PlanningSession.id == session.id,
                              PlanningSession.current_revision == revision,
                              PlanningSession.status != "approved")
                       .values(status="approved", updated_at=now)).rowcount
    if moved:
        approval = Approval(session_id=session.id, revision=revision, choice=choice,
                            document=document, approved_by=principal.actor, approved_at=now)
        db.add(approval)
        try:
            db.flush()
        except IntegrityError:  # another approval of this session won
            moved = 0
    if not moved:
        db.rollback()
        db.refresh(session)
        raise Conflict(f"session {session.id} changed meanwhile (approved, or revision "
                       f"{session.current_revision} is current)",
                       current_revision=session.current_revision) from None
    audit(db=db, actor=principal.actor, action="session.approve", session_id=session.id,
          detail={"revision": revision, "choice": choice})
    approval.seq = _next_approval_seq(db)  # seq order is commit order
    from ..webhooks.service import emit_approval

    # the deliveries' rows are inserted after the seq's row lock, which is held
    # to the commit anyway: the seq's order stays the commit order
    emit_approval(db=db, document=approval_dict(approval), approval_id=approval.id,
                  settings=settings)
    db.commit()
    db.refresh(session)
    return approval


def _next_approval_seq(db: Session) -> int:
    n = db.execute(update(ApprovalSeq).where(ApprovalSeq.id == 1)
                   .values(n=ApprovalSeq.n + 1).returning(ApprovalSeq.n)).scalar()
    if n is None:  # a database made without the migrations (which insert the row)
        db.add(ApprovalSeq(id=1, n=1))
        db.flush()
        n = 1
    db.flush()
    return int(n)


def approval_of(*, db: Session, session: PlanningSession) -> Approval:
    a = db.scalar(select(Approval).where(Approval.session_id == session.id))
    if a is None:
        raise NotFound(f"session {session.id} has no approval yet")
    return a


def approvals_since(*, db: Session, since: Optional[datetime] = None,
                    after: Optional[int] = None, limit: int = 500) -> list[dict[str, Any]]:
    """The approvals after a time (for people) or after a sequence number (for
    pollers: ``after=<the last seq read>`` never misses one), in seq order."""
    q = select(Approval).order_by(Approval.seq, Approval.id)
    if since is not None:
        q = q.where(Approval.approved_at > since)
    if after is not None:
        q = q.where(Approval.seq > after)
    return [approval_dict(a) for a in db.scalars(q.limit(max(1, min(limit, 1000))))]


def scenario_of(*, db: Session, session: PlanningSession,
                revision: Optional[int] = None) -> dict[str, Any]:
    n = session.current_revision if revision is None else revision
    return revision_row(db=db, session=session, number=n).scenario


# -- what the pages list ----------------------------------------------------------

def overview(*, db: Session, status: Optional[str] = None, limit: int = 50,
             cursor: Optional[str] = None) -> dict[str, Any]:
    """The sessions page: each session with its goal count, its current
    revision's job and Plan 1 cost, and its approval (who, when, which plan).
    A fixed number of queries per page, whatever its length."""
    page = list_sessions(db=db, status=status, limit=limit, cursor=cursor)
    ids = [s["id"] for s in page["items"]]
    if not ids:
        return page
    # only each session's current revision (not every revision's scenario)
    revs = {(r.session_id, r.number): r for r in db.scalars(
        select(Revision).join(PlanningSession, (PlanningSession.id == Revision.session_id)
                              & (PlanningSession.current_revision == Revision.number))
        .where(Revision.session_id.in_(ids)))}
    rev_ids = [r.id for r in revs.values()]
    plan1 = {p.revision_id: p for p in db.scalars(
        select(PlanRow).where(PlanRow.revision_id.in_(rev_ids), PlanRow.k == 1))}
    latest_job: dict[int, Job] = {}
    for j in db.scalars(select(Job).where(Job.revision_id.in_(rev_ids)).order_by(Job.id)):
        latest_job[j.revision_id] = j
    approvals = {a.session_id: a for a in db.scalars(
        select(Approval).where(Approval.session_id.in_(ids)))}
    for s in page["items"]:
        rev = revs.get((s["id"], s["current_revision"]))
        p = plan1.get(rev.id) if rev is not None else None
        job = latest_job.get(rev.id) if rev is not None else None
        a = approvals.get(s["id"])
        s.update(goals=len(rev.scenario.get("goals", [])) if rev is not None else None,
                 cost=p.cost if p is not None else None,
                 skipped=len(p.skipped) if p is not None else None,
                 job=jobs.job_dict(job) if job is not None else None,
                 approval=None if a is None else {
                     "choice": a.choice, "revision": a.revision, "approved_by": a.approved_by,
                     "approved_at": rfc3339(a.approved_at)})
    return page
