"""Bodies of the admin's users and tokens API."""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field

Role = Literal["operator", "mes", "admin"]


class UserCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"name": "ana", "role": "operator", "password": "a long passphrase"}]})

    name: str = Field(min_length=1, max_length=100)
    role: Role
    password: Optional[str] = Field(None, min_length=8, max_length=1000)


class UserUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    role: Optional[Role] = None
    active: Optional[bool] = None
    password: Optional[str] = Field(None, min_length=8, max_length=1000)


class TokenCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"name": "mes-line-1", "role": "mes"}]})

    name: str = Field(min_length=1, max_length=100)
    role: Role
