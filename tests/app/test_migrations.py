"""The migrations: from an empty database up to head, no drift between the
models and the migrations (`alembic check`), down to base and up again; on
SQLite, and on the machine's PostgreSQL when it answers (a database of the
test's own, dropped at the end)."""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest
from alembic import command
from alembic.config import Config
from sqlalchemy import create_engine, inspect, text

import app.models  # noqa: F401  (every table)
from app.db import Base

ROOT = Path(__file__).resolve().parents[2]
PG_ADMIN = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


def config(url: str) -> Config:
    cfg = Config(str(ROOT / "alembic.ini"))
    cfg.attributes["url"] = url
    return cfg


def tables(url: str) -> set[str]:
    engine = create_engine(url)
    try:
        return set(inspect(engine).get_table_names())
    finally:
        engine.dispose()


def up_check_down_up(url: str) -> None:
    cfg = config(url)
    command.upgrade(cfg, "head")
    assert set(Base.metadata.tables) <= tables(url)
    command.check(cfg)  # raises when the models and the migrations differ
    command.downgrade(cfg, "base")
    assert tables(url) <= {"alembic_version"}
    command.upgrade(cfg, "head")
    assert set(Base.metadata.tables) <= tables(url)


def test_sqlite_up_check_down_up(tmp_path):
    up_check_down_up(f"sqlite:///{tmp_path / 'fetchwise.db'}")


def test_the_check_sees_drift(tmp_path):
    """`alembic check` fails when a model has a column no migration made."""
    url = f"sqlite:///{tmp_path / 'fetchwise.db'}"
    cfg = config(url)
    command.upgrade(cfg, "head")
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text("ALTER TABLE sessions DROP COLUMN title"))
    engine.dispose()
    with pytest.raises(Exception, match="(?i)new upgrade operations|detected"):
        command.check(cfg)


def _pg_available() -> bool:
    try:
        engine = create_engine(PG_ADMIN, connect_args={"connect_timeout": 2})
        with engine.connect():
            pass
        engine.dispose()
        return True
    except Exception:
        return False


@pytest.mark.skipif(not _pg_available(), reason="PostgreSQL does not answer on 127.0.0.1:5432")
def test_postgresql_up_check_down_up():
    name = f"fw_mig_{uuid.uuid4().hex[:12]}"
    admin = create_engine(PG_ADMIN, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        up_check_down_up(f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}")
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()
