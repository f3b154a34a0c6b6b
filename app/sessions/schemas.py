"""Request and response bodies of the sessions API (api.md section 4)."""

from __future__ import annotations

from typing import Any, Optional

from pydantic import BaseModel, ConfigDict, Field

MAX_ID = 2**31 - 1

_INPUT_EXAMPLES = [{"kind": "x1", "goal": "g4", "t_max": 1709}, {"kind": "x2", "goal": "g3"},
                   {"kind": "x3", "goal": "g6"}, {"kind": "x4", "goal": "g3", "min_success": 0.9}]


class SessionCreate(BaseModel):
    """One of: ``scenario``; ``preset``; ``workcell`` with ``goals`` (and
    optional ``constraints``).  Optional ``title`` (default: the scenario's
    name)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"preset": "case-mixed", "title": "morning shift"},
        {"workcell": 1, "goals": [{"id": "g1", "item": "i1", "destination": "L3",
                                   "t_min": 0, "t_max": 600}]},
    ]})

    scenario: Optional[dict[str, Any]] = Field(None, description="a full scenario document")
    preset: Optional[str] = Field(None, description="a preset's name (GET /api/v1/presets)")
    workcell: Optional[int] = Field(None, ge=0, le=MAX_ID, description="a stored workcell's id")
    goals: Optional[list[Any]] = Field(None, description="the goals, with a workcell")
    constraints: Optional[dict[str, Any]] = Field(None, description="the constraints, "
                                                  "with a workcell")
    title: Optional[str] = Field(None, max_length=200, description="stored as given")


class RevisionCreate(BaseModel):
    """``base`` (the current revision's number) and one of: ``inputs``,
    ``undo: true``, ``revert_to: K``; optional ``note``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"base": 0, "inputs": _INPUT_EXAMPLES[:1], "note": "g4 may be late"},
        {"base": 1, "undo": True},
        {"base": 2, "revert_to": 0},
    ]})

    base: int = Field(ge=0, le=MAX_ID, description="the revision the change is made on: the current one")
    inputs: Optional[list[Any]] = Field(None, description="human inputs: x1 relax a "
                                        "deadline, x2 require, x3 allow skip, x4 min success",
                                        json_schema_extra={"examples": [_INPUT_EXAMPLES]})
    undo: Optional[bool] = Field(None, description="undo the last change still in effect")
    revert_to: Optional[int] = Field(None, ge=0, le=MAX_ID, description="the constraints of revision K")
    note: Optional[str] = Field(None, max_length=2000, description="stored as given")


class ApproveBody(BaseModel):
    model_config = ConfigDict(extra="forbid",
                              json_schema_extra={"examples": [{"revision": 0, "choice": 1}]})

    revision: int = Field(ge=0, le=MAX_ID, description="the current revision")
    choice: int = Field(ge=1, le=1000, description="the diverse plan, 1-based")


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class SessionOut(_Open):
    id: int
    title: str
    status: str = Field(description="planning | ready | infeasible | failed | approved")
    current_revision: int
    created_at: str
    created_by: str
    updated_at: str
    approved: bool


class SessionPage(_Open):
    items: list[SessionOut]
    next_cursor: Optional[str]


class RevisionOut(_Open):
    number: int
    parent: Optional[int]
    undo_of: Optional[int]
    revert_to: Optional[int]
    inputs: list[dict[str, Any]]
    description: str
    note: Optional[str]
    constraints: dict[str, Any]
    goals: list[dict[str, Any]]
    created_at: str
    created_by: str
    job: Optional[dict[str, Any]]
    result: Optional[dict[str, Any]]


class ApprovalOut(_Open):
    session: int
    revision: int
    choice: int
    plan: dict[str, Any]
    task_plan: list[Any]
    person_goals: list[Any]
    source: dict[str, Any]
    approved_by: str
    approved_at: str
    seq: Optional[int] = None
