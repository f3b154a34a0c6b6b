"""The sessions API (api.md section 4): sessions, revisions, reviews, task
plans, approval; and GET /api/v1/approvals for the MES."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Optional

from fastapi import APIRouter, Depends, Header, Query, Response
from fastapi.responses import JSONResponse

from ..deps import (MAX_ID, WRITE_SESSIONS, IdPath, Operator, Reader, SessionDep, SessionRowDep,
                    SettingsDep, require)
from ..auth.service import Principal
from ..jobs.service import job_dict
from . import service
from .schemas import (ApprovalOut, ApproveBody, RevisionCreate, RevisionOut, SessionCreate,
                      SessionOut, SessionPage)


router = APIRouter(tags=["sessions"])
Creator = Annotated[Principal, Depends(require(*WRITE_SESSIONS))]

_PLANNING = {202: {"description": "still planning: {\"job\": JOB}"},
             409: {"description": "its job failed or was cancelled before any plan"}}


@router.post("/sessions", status_code=201, response_model=SessionOut,
             summary="Create a session; revision 0 is queued for planning",
             responses={200: {"description": "the session made earlier with this "
                                             "Idempotency-Key and body", "model": SessionOut},
                        422: {"description": "invalid scenario, every problem named"}})
def create_session(who: Creator, body: SessionCreate, db: SessionDep, settings: SettingsDep,
                   response: Response,
                   idempotency_key: Annotated[Optional[str], Header(max_length=200)] = None):
    data = body.model_dump(exclude_none=True)
    session, created = service.create_session(db=db, settings=settings, principal=who,
                                              body=data, idempotency_key=idempotency_key)
    response.headers["Location"] = f"/api/v1/sessions/{session.id}"
    if not created:
        response.status_code = 200
    return service.session_dict(session)


@router.get("/sessions", response_model=SessionPage, summary="Sessions, newest first")
def list_sessions(who: Reader, db: SessionDep,
                  status: Annotated[Optional[str], Query(max_length=20)] = None,
                  limit: Annotated[int, Query(ge=1, le=service.MAX_PAGE)] = 50,
                  cursor: Annotated[Optional[str], Query(max_length=40)] = None):
    return service.list_sessions(db=db, status=status, limit=limit, cursor=cursor)


@router.get("/sessions/{session_id}", response_model=SessionOut, summary="A session")
def get_session(who: Reader, session: SessionRowDep):
    return service.session_dict(session)


@router.get("/sessions/{session_id}/scenario", summary="The full scenario of a revision "
            "(default: the current one)")
def get_scenario(who: Reader, session: SessionRowDep, db: SessionDep,
                 revision: Annotated[Optional[int], Query(ge=0, le=MAX_ID)] = None) -> dict[str, Any]:
    return service.scenario_of(db=db, session=session, revision=revision)


@router.get("/sessions/{session_id}/revisions", response_model=list[RevisionOut],
            summary="Every revision, oldest first")
def list_revisions(who: Reader, session: SessionRowDep, db: SessionDep):
    return service.list_revisions(db=db, session=session)


@router.post("/sessions/{session_id}/revisions", status_code=201, response_model=RevisionOut,
             summary="A new revision on the current one (inputs, undo or revert_to)",
             responses={409: {"description": "base is not current (the body names "
                                             "current_revision) or the session is approved"},
                        422: {"description": "an invalid input, nothing stored"}})
def add_revision(who: Operator, session: SessionRowDep, body: RevisionCreate,
                 db: SessionDep, settings: SettingsDep, response: Response):
    rev = service.add_revision(db=db, settings=settings, principal=who, session=session,
                               base=body.base, inputs=body.inputs, undo=bool(body.undo),
                               revert_to=body.revert_to, note=body.note)
    response.headers["Location"] = f"/api/v1/sessions/{session.id}/revisions/{rev.number}"
    return service.revision_dict(db, rev)


@router.get("/sessions/{session_id}/revisions/{number}", response_model=RevisionOut,
            summary="A revision")
def get_revision(who: Reader, session: SessionRowDep, number: IdPath, db: SessionDep):
    return service.revision_dict(db, service.revision_row(db=db, session=session,
                                                          number=number))


@router.get("/sessions/{session_id}/revisions/{number}/review",
            summary="The review (the keys of `fetchwise review --json` plus revision)",
            responses=_PLANNING)
def get_review(who: Reader, session: SessionRowDep, number: IdPath, db: SessionDep) -> Any:
    doc, job = service.review_of(db=db, session=session, number=number)
    if doc is None:
        return JSONResponse({"job": job_dict(job) if job is not None else None},
                            status_code=202)
    return doc.document


@router.get("/sessions/{session_id}/revisions/{number}/plans/{k}/task-plan",
            summary="The steps of diverse plan k (1-based)", responses=_PLANNING)
def get_task_plan(who: Reader, session: SessionRowDep, number: IdPath, k: IdPath,
                  db: SessionDep) -> Any:
    doc, job = service.review_of(db=db, session=session, number=number)
    if doc is None:
        return JSONResponse({"job": job_dict(job) if job is not None else None},
                            status_code=202)
    return service.task_plan(doc=doc, k=k)


@router.post("/sessions/{session_id}/approve", status_code=201, response_model=ApprovalOut,
             summary="Approve plan `choice` of the current revision",
             responses={409: {"description": "not current, not planned, infeasible, or "
                                             "approved already"}})
def approve(who: Operator, session: SessionRowDep, body: ApproveBody, db: SessionDep,
            response: Response, settings: SettingsDep):
    a = service.approve(db=db, principal=who, session=session, revision=body.revision,
                        choice=body.choice, settings=settings)
    response.headers["Location"] = f"/api/v1/sessions/{session.id}/approval"
    return service.approval_dict(a)


@router.get("/sessions/{session_id}/approval", response_model=ApprovalOut,
            summary="The approval (404 before there is one)")
def get_approval(who: Reader, session: SessionRowDep, db: SessionDep):
    return service.approval_dict(service.approval_of(db=db, session=session))


@router.get("/approvals", response_model=list[ApprovalOut],
            summary="The approvals after `since` or `after` (a seq), in commit order "
                    "(the MES polls this with `after`)")
def list_approvals(who: Reader, db: SessionDep,
                   since: Annotated[Optional[datetime], Query(
                       description="approvals approved after this time (RFC 3339)")] = None,
                   after: Annotated[Optional[int], Query(
                       ge=0, le=MAX_ID, description="approvals whose seq is above this: poll "
                       "with the last seq read, and none is ever missed")] = None,
                   limit: Annotated[int, Query(ge=1, le=1000)] = 500):
    return service.approvals_since(db=db, since=since, after=after, limit=limit)
