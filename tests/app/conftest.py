"""Fixtures of the app's tests: a fresh data dir and database per test, the
app with huey in immediate mode (a job is planned inside the request that
committed it) or with a queue nobody consumes (jobs stay queued), and one
bearer token per role."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterator

import pytest
from fastapi.testclient import TestClient

from app.auth import service as auth_service
from app.config import Settings
from app.db import Base
from app.main import create_app
from planner import presets

import app.models  # noqa: F401  (every table)


@dataclass
class Api:
    app: Any
    client: TestClient
    tokens: dict[str, str]
    settings: Settings

    def h(self, role: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.tokens[role]}"}

    def get(self, path: str, role: str = "admin", **kw: Any):
        return self.client.get(path, headers={**self.h(role), **kw.pop("headers", {})}, **kw)

    def post(self, path: str, role: str = "admin", **kw: Any):
        return self.client.post(path, headers={**self.h(role), **kw.pop("headers", {})}, **kw)

    def db(self):
        return self.app.state.sessionmaker()


def make_api(tmp_path, *, immediate: bool = True, **settings: Any) -> Api:
    s = Settings(data_dir=tmp_path, huey_immediate=immediate, solve_time_limit=20, workers=1,
                 **settings)
    app = create_app(s)
    Base.metadata.create_all(app.state.engine)
    tokens = {}
    with app.state.sessionmaker() as db:
        for role in ("admin", "operator", "mes"):
            _, tokens[role] = auth_service.create_token(db=db, name=f"{role}-1", role=role)
        db.commit()
    client = TestClient(app, raise_server_exceptions=False)
    return Api(app, client, tokens, s)


@pytest.fixture
def api(tmp_path) -> Iterator[Api]:
    a = make_api(tmp_path)
    with a.client:
        yield a
    a.app.state.engine.dispose()


@pytest.fixture
def queued_api(tmp_path) -> Iterator[Api]:
    """Jobs go to a SQLite queue that no consumer reads: they stay queued."""
    a = make_api(tmp_path, immediate=False)
    with a.client:
        yield a
    a.app.state.engine.dispose()


def small_scenario(n_goals: int = 4, seed: int = 1, samples: int = 100) -> dict:
    return presets.random_document(n_goals, seed, samples=samples)
