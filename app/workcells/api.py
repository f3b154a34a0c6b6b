"""POST /api/v1/workcells, GET /api/v1/workcells[/{id}]."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Response

from ..deps import MesWriter, Reader, SessionDep, WorkcellDep
from . import service
from .schemas import WorkcellCreate

router = APIRouter(prefix="/workcells", tags=["workcells"])


@router.post("", status_code=201, summary="Store a workcell (validated by the planner's models)")
def create_workcell(who: MesWriter, body: WorkcellCreate, db: SessionDep,
                    response: Response) -> dict[str, Any]:
    doc = body.model_dump(exclude_none=True)
    cell = service.create_workcell(db=db, principal=who, doc=doc)
    response.headers["Location"] = f"/api/v1/workcells/{cell.id}"
    return service.workcell_dict(cell)


@router.get("", summary="The stored workcells (without their parts)")
def list_workcells(who: Reader, db: SessionDep) -> list[dict[str, Any]]:
    return [service.workcell_dict(c, full=False) for c in service.list_workcells(db=db)]


@router.get("/{workcell_id}", summary="A workcell with its parts")
def get_workcell(who: Reader, cell: WorkcellDep) -> dict[str, Any]:
    return service.workcell_dict(cell)
