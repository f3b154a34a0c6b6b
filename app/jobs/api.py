"""Jobs: GET /api/v1/jobs/{id} (polling), /events (SSE), cancel, retry."""

from __future__ import annotations

import asyncio
import json
from typing import Any, AsyncIterator

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sse_starlette import EventSourceResponse, ServerSentEvent

from ..deps import JobDep, Operator, Reader, SessionDep, SettingsDep
from ..auth.service import audit
from . import service
from .models import Job

router = APIRouter(prefix="/jobs", tags=["jobs"])

POLL_S = 0.5


@router.get("/{job_id}", summary="A job (JOB): status, attempts, progress, error")
def get_job(who: Reader, job: JobDep) -> dict[str, Any]:
    return service.job_dict(job)


@router.get("/{job_id}/events", summary="Server-sent events: `progress` (data: JOB) while "
            "the job changes, then `done`",
            responses={200: {"content": {"text/event-stream": {}}}})
async def job_events(who: Reader, job: JobDep, request: Request) -> EventSourceResponse:
    factory = request.app.state.sessionmaker
    job_id = job.id

    def read() -> dict[str, Any]:
        with factory() as db:
            row = db.get(Job, job_id)
            return service.job_dict(row)

    async def events() -> AsyncIterator[ServerSentEvent]:
        last = None
        while True:
            d = await asyncio.to_thread(read)
            text = json.dumps(d, sort_keys=True)
            if text != last:
                yield ServerSentEvent(data=text, event="progress")
                last = text
            if d["status"] in service.TERMINAL:
                yield ServerSentEvent(data=text, event="done")
                return
            if await request.is_disconnected():
                return
            await asyncio.sleep(POLL_S)

    return EventSourceResponse(events(), ping=15)


@router.post("/{job_id}/cancel", status_code=202, summary="Ask the job to stop (it keeps "
             "the best plan found so far)")
def cancel_job(who: Operator, job: JobDep, db: SessionDep) -> JSONResponse:
    job = service.request_cancel(db=db, job=job)
    audit(db=db, actor=who.actor, action="job.cancel", session_id=job.session_id,
          detail={"job": job.id, "revision": job.revision})
    db.commit()
    return JSONResponse(service.job_dict(job), status_code=202)


@router.post("/{job_id}/retry", status_code=202, summary="Queue a failed or cancelled job "
             "again", responses={409: {"description": "the job is not failed or cancelled"}})
def retry_job(who: Operator, job: JobDep, db: SessionDep, settings: SettingsDep) -> JSONResponse:
    job = service.retry(db=db, job=job, settings=settings)
    audit(db=db, actor=who.actor, action="job.retry", session_id=job.session_id,
          detail={"job": job.id, "revision": job.revision})
    db.commit()
    return JSONResponse(service.job_dict(job), status_code=202)
