"""Bodies and answers of /api/v1/webhooks (the precise checks of the url and
the events are the service's, so that the API and the tests share them)."""

from __future__ import annotations

from typing import Any, Optional

from pydantic import BaseModel, ConfigDict, Field


class WebhookCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"url": "https://mes.example/fetchwise/events", "events": ["approval", "job.failed"]}]})

    url: str = Field(max_length=2000, description="http or https, with a host")
    events: list[str] = Field(max_length=10, description='a non-empty subset of '
                              '["approval", "job.failed"]')


class WebhookOut(BaseModel):
    model_config = ConfigDict(extra="allow")

    id: int
    token: Optional[int]
    url: str
    events: list[str]
    active: bool
    created_at: str
    created_by: str


class WebhookCreated(WebhookOut):
    secret: str = Field(description="the shared HMAC secret, shown this once")


class DeliveryOut(BaseModel):
    model_config = ConfigDict(extra="allow")

    id: int
    webhook: int
    event: str
    event_id: str
    status: str
    attempts: int
    next_attempt_at: Optional[str]
    last_status_code: Optional[int]
    last_error: Optional[str]
    created_at: str
    delivered_at: Optional[str]
    log: list[dict[str, Any]]
    payload: dict[str, Any]
