"""Alembic environment: the app's metadata and URL; batch mode on SQLite
(ALTER TABLE there means a table rebuild), with foreign keys off on the
migration connection (with them on, a rebuild silently deletes child rows)."""

from __future__ import annotations

from alembic import context
from sqlalchemy import text

from app.config import Settings
from app.db import make_engine
from app.models import Base

config = context.config
url = config.attributes.get("url") or config.get_main_option("sqlalchemy.url") or Settings().db_url


def run_migrations_offline() -> None:
    context.configure(url=url, target_metadata=Base.metadata, literal_binds=True,
                      render_as_batch=url.startswith("sqlite"))
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    engine = None
    if connection is None:
        engine = make_engine(url)
        connection = engine.connect()
    sqlite = connection.dialect.name == "sqlite"
    try:
        if sqlite:
            connection.execute(text("PRAGMA foreign_keys=OFF"))
            connection.commit()
        context.configure(connection=connection, target_metadata=Base.metadata,
                          render_as_batch=sqlite, compare_type=True)
        with context.begin_transaction():
            context.run_migrations()
        connection.commit()
    finally:
        if engine is not None:
            connection.close()
            engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
