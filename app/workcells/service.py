"""Stored workcells: the scenario parts that goal assignments are posted
against.  Keyword-only functions, no FastAPI inside."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from pydantic import TypeAdapter

from planner.scenario import Scenario, ScenarioError, parse_scenario

from .. import convert
from ..auth.service import Principal, audit
from ..db import rfc3339, utcnow
from ..errors import Invalid, invalid_from_scenario_error
from .models import Workcell

PARTS = ("floor", "zones", "locations", "robot", "items")
OPTIONAL_PARTS = ("cost", "simulation", "diversity", "sensitivity")


def _probe_goal(doc: dict[str, Any]) -> dict[str, Any]:
    """A placeholder goal, so that the planner's own scenario model checks
    the parts (and their cross references) exactly as it will for a session;
    its problems are dropped."""
    items = doc.get("items") if isinstance(doc.get("items"), list) else []
    locs = doc.get("locations") if isinstance(doc.get("locations"), list) else []
    item = items[0] if items and isinstance(items[0], dict) else {}
    ids = [l.get("id") for l in locs if isinstance(l, dict)]
    dest = next((i for i in ids if i != item.get("location")), ids[0] if ids else "")
    return {"id": "__probe__", "item": item.get("id", ""), "destination": dest,
            "t_min": 0, "t_max": 1}


def validate_parts(doc: dict[str, Any]) -> dict[str, Any]:
    """The workcell's parts, resolved (defaults filled in) by the planner's
    Scenario model; 422 naming every problem of the parts."""
    missing = [p for p in PARTS if p not in doc]
    if missing:
        raise Invalid("the workcell is incomplete",
                      errors=[{"loc": p, "msg": "missing (a required field)"} for p in missing])
    probe = {k: v for k, v in doc.items() if k in PARTS + OPTIONAL_PARTS}
    probe["name"] = doc.get("name", "workcell")
    probe["goals"] = [_probe_goal(doc)]
    try:
        full = convert.scenario_to_dict(parse_scenario(probe))
    except ScenarioError as e:
        e.problems = [p for p in e.problems if not p.path.startswith("goals")]
        if e.problems:
            raise invalid_from_scenario_error(e, detail="the workcell is invalid") from None
        # only the probe goal was refused: the parts are valid; resolve each
        # with its own field of the planner's Scenario model
        full = {}
        for k in ("name",) + PARTS + OPTIONAL_PARTS:
            field = Scenario.model_fields[k]
            adapter = TypeAdapter(field.annotation)
            value = adapter.validate_python(probe[k]) if k in probe else field.get_default(
                call_default_factory=True)
            full[k] = adapter.dump_python(value, mode="json")
    return {k: full[k] for k in ("name",) + PARTS + OPTIONAL_PARTS}


def create_workcell(*, db: Session, principal: Principal, doc: dict[str, Any]) -> Workcell:
    parts = validate_parts(doc)
    cell = Workcell(name=str(parts["name"]), document={k: v for k, v in parts.items()
                                                       if k != "name"},
                    created_at=utcnow(), created_by=principal.actor)
    db.add(cell)
    db.flush()
    audit(db=db, actor=principal.actor, action="workcell.create", detail={"workcell": cell.id,
                                                                          "name": cell.name})
    db.commit()
    return cell


def list_workcells(*, db: Session) -> list[Workcell]:
    return list(db.scalars(select(Workcell).order_by(Workcell.id)))


def workcell_dict(cell: Workcell, *, full: bool = True) -> dict[str, Any]:
    out: dict[str, Any] = {"id": cell.id, "name": cell.name,
                           "created_at": rfc3339(cell.created_at), "created_by": cell.created_by}
    if full:
        out.update(cell.document)
    else:
        out["locations"] = len(cell.document.get("locations", []))
        out["items"] = len(cell.document.get("items", []))
    return out
