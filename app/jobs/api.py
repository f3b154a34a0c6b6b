"""The jobs API (api.md section 4): a job, its live events, cancel, retry."""

from __future__ import annotations

import asyncio
import json
from typing import Any, AsyncIterator

import anyio
from fastapi import APIRouter, Request
from sse_starlette.sse import EventSourceResponse

from ..auth.service import audit
from ..deps import IdPath, JobDep, Operator, Reader, SessionDep, SettingsDep
from ..errors import NotFound
from . import service
from .models import Job
from .schemas import JobOut

router = APIRouter(tags=["jobs"])
EVENTS_POLL_S = 0.5


@router.get("/jobs/{job_id}", response_model=JobOut, summary="A planning job (JOB)")
def get_job(who: Reader, job: JobDep) -> Any:
    return service.job_dict(job)


@router.get("/jobs/{job_id}/events", summary="The job's progress as server-sent events",
            response_class=EventSourceResponse,
            responses={200: {"content": {"text/event-stream": {}},
                             "description": "\"progress\" events (data: JOB) while it changes, "
                                            "then one \"done\" event (data: JOB)"}})
async def job_events(who: Reader, job_id: IdPath, request: Request,
                     db: SessionDep) -> EventSourceResponse:
    # the stream outlives this function: end the request's session (the
    # credential check's transaction) now, whenever the dependency's cleanup
    # runs, so that an open stream holds no connection; each poll below
    # opens and closes its own short session
    await anyio.to_thread.run_sync(db.close)
    factory = request.app.state.sessionmaker

    def read() -> dict | None:
        with factory() as db:
            job = db.get(Job, job_id)
            # the same shape as GET /jobs/{id} (its response model)
            return (JobOut.model_validate(service.job_dict(job)).model_dump(mode="json")
                    if job is not None else None)

    first = await anyio.to_thread.run_sync(read)
    if first is None:
        raise NotFound(f"no job {job_id}")

    async def events() -> AsyncIterator[dict]:
        last = None
        current = first
        while True:
            if current is None:
                return
            if current != last:
                last = current
                done = current["status"] in service.TERMINAL
                yield {"event": "done" if done else "progress", "data": json.dumps(current)}
                if done:
                    return
            if await request.is_disconnected():
                return
            await asyncio.sleep(EVENTS_POLL_S)
            current = await anyio.to_thread.run_sync(read)

    return EventSourceResponse(events(), ping=15)


@router.post("/jobs/{job_id}/cancel", status_code=202, response_model=JobOut,
             summary="Ask the job to stop; its search keeps the best plan so far")
def cancel_job(who: Operator, job: JobDep, db: SessionDep) -> Any:
    job = service.request_cancel(db=db, job=job)
    audit(db=db, actor=who.actor, action="job.cancel", session_id=job.session_id,
          detail={"job": job.id, "revision": job.revision})
    db.commit()
    return service.job_dict(job)


@router.post("/jobs/{job_id}/retry", status_code=202, response_model=JobOut,
             summary="Queue a failed or cancelled job again",
             responses={409: {"description": "the job is not failed or cancelled"}})
def retry_job(who: Operator, job: JobDep, db: SessionDep, settings: SettingsDep) -> Any:
    job = service.retry(db=db, job=job, settings=settings)
    audit(db=db, actor=who.actor, action="job.retry", session_id=job.session_id,
          detail={"job": job.id, "revision": job.revision})
    db.commit()
    db.refresh(job)
    return service.job_dict(job)
