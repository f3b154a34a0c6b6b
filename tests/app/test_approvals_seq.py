"""An MES polls GET /api/v1/approvals?after=<the last seq it read>: every
approval gets the next sequence number as the last statement of its
transaction (a row lock on one counter), so seq order is commit order and a
poller never misses one; `since` (a time) is for people."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import create_engine, text

from .conftest import small_scenario

V = "/api/v1"
ROOT = Path(__file__).resolve().parents[2]


def _approved_session(api) -> int:
    sid = api.post(f"{V}/sessions", role="mes", json={"scenario": small_scenario()}).json()["id"]
    r = api.post(f"{V}/sessions/{sid}/approve", role="operator", json={"revision": 0, "choice": 1})
    assert r.status_code == 201, r.text
    return sid


def test_each_approval_takes_the_next_seq_and_after_returns_the_later_ones(api):
    first, second = _approved_session(api), _approved_session(api)
    got = api.get(f"{V}/approvals", role="mes").json()
    assert [(a["session"], a["seq"]) for a in got] == [(first, 1), (second, 2)]
    assert [a["session"] for a in api.get(f"{V}/approvals?after=1", role="mes").json()] == [second]
    assert api.get(f"{V}/approvals?after=2", role="mes").json() == []
    assert api.get(f"{V}/sessions/{second}/approval", role="mes").json()["seq"] == 2
    assert api.get(f"{V}/approvals?after=-1", role="mes").status_code == 422


def test_the_migration_numbers_existing_approvals_and_the_counter_goes_on(tmp_path):
    url = f"sqlite:///{tmp_path / 'fetchwise.db'}"
    cfg = Config(str(ROOT / "alembic.ini"))
    cfg.attributes["url"] = url
    command.upgrade(cfg, "0001")
    engine = create_engine(url)
    with engine.begin() as conn:
        for k in (1, 2):
            conn.execute(text("INSERT INTO sessions (id, title, status, scenario, "
                              "current_revision, created_at, created_by, updated_at) VALUES "
                              "(:id, 't', 'approved', '{}', 0, '2026-12-15 00:00:00', 'user:a', "
                              "'2026-12-15 00:00:00')"), {"id": k})
            conn.execute(text("INSERT INTO approvals (id, session_id, revision, choice, document, "
                              "approved_by, approved_at) VALUES (:id, :id, 0, 1, '{}', 'user:a', "
                              "'2026-12-15 00:00:00')"), {"id": k})
    command.upgrade(cfg, "head")
    with engine.begin() as conn:
        assert [tuple(r) for r in conn.execute(text("SELECT id, seq FROM approvals ORDER BY id"))] \
            == [(1, 1), (2, 2)]
        assert conn.execute(text("SELECT n FROM approval_seq WHERE id = 1")).scalar() == 2
    engine.dispose()
