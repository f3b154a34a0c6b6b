"""Backup and restore of the app database (``fetchwise admin backup|restore``).

SQLite: :func:`backup_sqlite` copies the live database with SQLite's online
backup API (``sqlite3.Connection.backup``): a consistent snapshot even while
the app and the workers write (WAL included), written to a temporary file
beside PATH, checked, and renamed into place.  :func:`restore_sqlite` first
checks that the file is a Fetchwise database at an Alembic revision this
code knows, then copies it into the database with the same backup API in the
other direction: one write transaction under SQLite's own locking, so an
open connection (and the WAL) sees either the old or the restored database,
never a mix.  A database file that does not exist yet is written to a
temporary file and renamed into place.

PostgreSQL: :func:`pg_commands` gives the ``pg_dump`` / ``pg_restore``
command lines for the URL (host, port, user, database; never the password);
the commands print them and exit 2 rather than run a client whose major
version may not match the server's (docs/api.md, Operations).
"""

from __future__ import annotations

import os
import shlex
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

# tables a Fetchwise database has at every revision
REQUIRED_TABLES = ("alembic_version", "sessions", "revisions", "jobs", "approvals")


class BackupError(Exception):
    """The backup or restore cannot be done (the message says why)."""


@dataclass
class DbInfo:
    revision: str
    sessions: int
    revisions: int
    jobs: int
    approvals: int

    def describe(self) -> str:
        return (f"Alembic revision {self.revision}: {self.sessions} sessions, "
                f"{self.revisions} revisions, {self.approvals} approvals, {self.jobs} jobs")


def sqlite_path(url: str) -> Optional[Path]:
    """The database file of a SQLite URL; None for any other database."""
    from sqlalchemy.engine import make_url

    u = make_url(url)
    if u.get_backend_name() != "sqlite":
        return None
    if not u.database or u.database == ":memory:":
        raise BackupError(f"{url}: an in-memory SQLite database cannot be backed up")
    return Path(u.database)


def known_revisions(cfg) -> set[str]:
    from alembic.script import ScriptDirectory

    return {s.revision for s in ScriptDirectory.from_config(cfg).walk_revisions()}


def head_revision(cfg) -> str:
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(cfg).get_current_head()


def inspect_sqlite(path: Path, *, strict: bool = True) -> DbInfo:
    """What a SQLite file holds, or :class:`BackupError` when it is not a
    sound SQLite database or (``strict``) not a Fetchwise database at one
    Alembic revision."""
    if not path.is_file():
        raise BackupError(f"{path}: no such file")
    try:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    except sqlite3.Error as e:
        raise BackupError(f"{path}: cannot be opened ({e})") from None
    try:
        try:
            ok = conn.execute("PRAGMA quick_check").fetchone()[0]
            tables = {r[0] for r in conn.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.DatabaseError as e:
            raise BackupError(f"{path}: not a SQLite database ({e})") from None
        if ok != "ok":
            raise BackupError(f"{path}: the SQLite integrity check failed: {ok}")
        missing = [t for t in REQUIRED_TABLES if t not in tables]
        if missing and not strict:   # a database made without the migrations (tests)
            return DbInfo(revision="none", sessions=-1, revisions=-1, jobs=-1, approvals=-1)
        if missing:
            raise BackupError(f"{path}: not a Fetchwise database (no table "
                              f"{', '.join(missing)})")
        revs = [r[0] for r in conn.execute("SELECT version_num FROM alembic_version")]
        if len(revs) != 1:
            raise BackupError(f"{path}: expected one Alembic revision, found {revs}")

        def count(table: str) -> int:
            return conn.execute(f"SELECT count(*) FROM {table}").fetchone()[0]

        return DbInfo(revision=revs[0], sessions=count("sessions"),
                      revisions=count("revisions"), jobs=count("jobs"),
                      approvals=count("approvals"))
    finally:
        conn.close()


def _tmp_beside(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _copy(src: sqlite3.Connection, dst: sqlite3.Connection) -> None:
    src.backup(dst)   # all pages in one step: a consistent snapshot of src


def backup_sqlite(db_path: Path, dest: Path, *, overwrite: bool = False) -> DbInfo:
    """A consistent copy of the live database ``db_path`` at ``dest`` (one
    file, no WAL), appearing whole (temporary file, then rename)."""
    if not db_path.is_file():
        raise BackupError(f"{db_path}: there is no database to back up")
    if dest.exists() and not overwrite:
        raise BackupError(f"{dest} exists (pass --force to replace it)")
    if dest.resolve() == db_path.resolve():
        raise BackupError(f"{dest} is the database itself")
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_beside(dest)
    tmp.unlink(missing_ok=True)
    try:
        src = sqlite3.connect(str(db_path), timeout=30)
        try:
            src.execute("PRAGMA busy_timeout=30000")
            dst = sqlite3.connect(str(tmp))
            try:
                _copy(src, dst)
                dst.execute("PRAGMA journal_mode=DELETE")   # a self-contained file
                dst.commit()
            finally:
                dst.close()
        finally:
            src.close()
        info = inspect_sqlite(tmp, strict=False)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, dest)
        return info
    finally:
        tmp.unlink(missing_ok=True)


def check_restorable(backup: Path, cfg) -> DbInfo:
    info = inspect_sqlite(backup)
    if info.revision not in known_revisions(cfg):
        raise BackupError(f"{backup}: Alembic revision {info.revision} is unknown to this "
                          "version of Fetchwise (a backup of a newer version?)")
    return info


def restore_sqlite(backup: Path, db_path: Path, cfg) -> DbInfo:
    """Replace the database ``db_path`` by the backup (after
    :func:`check_restorable`)."""
    info = check_restorable(backup, cfg)
    if backup.resolve() == db_path.resolve():
        raise BackupError(f"{backup} is the database itself")
    src = sqlite3.connect(f"file:{backup}?mode=ro", uri=True)
    try:
        if db_path.exists():
            # into the live file, in one write transaction under SQLite's
            # locks (a rename under open connections would pair the new file
            # with the old WAL)
            dst = sqlite3.connect(str(db_path), timeout=30)
            try:
                dst.execute("PRAGMA busy_timeout=30000")
                _copy(src, dst)
                dst.execute("PRAGMA journal_mode=WAL")   # as app.db opens it
            finally:
                dst.close()
        else:
            db_path.parent.mkdir(parents=True, exist_ok=True)
            tmp = _tmp_beside(db_path)
            tmp.unlink(missing_ok=True)
            try:
                dst = sqlite3.connect(str(tmp))
                try:
                    _copy(src, dst)
                finally:
                    dst.close()
                os.replace(tmp, db_path)
            finally:
                tmp.unlink(missing_ok=True)
    finally:
        src.close()
    return inspect_sqlite(db_path)


def pg_commands(url: str, path: str) -> tuple[str, str]:
    """The pg_dump and pg_restore command lines for ``url`` (libpq options,
    no password: give it by PGPASSWORD or ~/.pgpass)."""
    from sqlalchemy.engine import make_url

    u = make_url(url)
    opts = []
    if u.host:
        opts += ["--host", u.host]
    if u.port:
        opts += ["--port", str(u.port)]
    if u.username:
        opts += ["--username", u.username]
    db = u.database or ""
    q = " ".join(shlex.quote(x) for x in opts)
    dump = f"pg_dump {q} --format=custom --file {shlex.quote(path)} {shlex.quote(db)}"
    restore = (f"pg_restore {q} --clean --if-exists --no-owner --single-transaction "
               f"--dbname {shlex.quote(db)} {shlex.quote(path)}")
    return dump, restore
