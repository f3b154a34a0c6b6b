"""api.md's JOB as a response model (the OpenAPI document's schema)."""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field


class JobProgress(BaseModel):
    """The planner's latest progress (written at most once a second)."""

    model_config = ConfigDict(extra="allow")

    phase: Optional[str] = Field(None, description="search, band, explain, sensitivity or "
                                                   "counterfactuals")
    nodes: Optional[int] = None
    elapsed_s: Optional[float] = None
    incumbent_cost: Optional[float] = Field(None, description="cost of the best plan so far")
    lower_bound: Optional[float] = None
    gap: Optional[float] = None
    tasks_done: Optional[int] = Field(None, description="re-solves done (sensitivity, "
                                                        "counterfactuals)")
    tasks_total: Optional[int] = None


class JobOut(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": 7, "session": 3, "revision": 1, "status": "running", "attempts": 1,
        "progress": {"phase": "search", "nodes": 5120, "elapsed_s": 1.2,
                     "incumbent_cost": 812.5, "lower_bound": 790.0, "gap": 0.0277,
                     "tasks_done": 0, "tasks_total": 0},
        "error": None, "created_at": "2026-12-14T10:00:00.000Z",
        "started_at": "2026-12-14T10:00:00.120Z", "finished_at": None,
        "heartbeat_at": "2026-12-14T10:00:01.200Z"}]})

    id: int
    session: int
    revision: int = Field(description="the revision's number in its session")
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    attempts: int = Field(description="how many times a worker started it")
    progress: Optional[JobProgress] = None
    error: Optional[str] = Field(None, description="why it failed (kept until a retry)")
    created_at: str
    started_at: Optional[str] = None
    finished_at: Optional[str] = None
    heartbeat_at: Optional[str] = None
