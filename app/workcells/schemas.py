"""The body of POST /api/v1/workcells: the scenario's parts (the planner's
models check them in the service, with the command line's messages)."""

from __future__ import annotations

from typing import Any, Optional

from pydantic import BaseModel, ConfigDict, Field

from planner import presets


class WorkcellCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {**presets.workcell(), "name": "case-study workcell",
         "items": presets.preset_document("case-mixed")["items"]}]})

    name: str = Field(min_length=1, max_length=200)
    floor: Any = None
    zones: Any = None
    locations: Any = None
    robot: Any = None
    items: Any = None
    cost: Optional[Any] = None
    simulation: Optional[Any] = None
    diversity: Optional[Any] = None
    sensitivity: Optional[Any] = None
