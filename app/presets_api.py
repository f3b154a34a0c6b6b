"""GET /api/v1/presets[/{name}]: the case-study goal assignments."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from planner import presets

from .deps import Reader
from .errors import NotFound

router = APIRouter(prefix="/presets", tags=["presets"])


@router.get("", summary="The presets: name, number of goals, description")
def list_presets(who: Reader) -> list[dict[str, Any]]:
    return [{"name": n, "goals": len(presets.preset_document(n)["goals"]),
             "description": presets.ASSIGNMENTS[n]} for n in presets.preset_names()]


@router.get("/{name}", summary="A preset's scenario")
def get_preset(who: Reader, name: str) -> dict[str, Any]:
    try:
        return presets.load_preset(name).model_dump(mode="json")
    except KeyError:
        raise NotFound(f"no preset {name!r}; the presets are "
                       + ", ".join(presets.preset_names())) from None
