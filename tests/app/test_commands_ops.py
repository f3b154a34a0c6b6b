"""`fetchwise admin backup | restore | prune-jobs` (app/backup.py,
app/jobs/service.prune): a backup taken while the app's engine is open,
restored over a changed database, gives the snapshot's data back (through the
still-running app too); restore refuses what is not a Fetchwise database at a
known revision; prune removes only old superseded finished jobs."""

from __future__ import annotations

import sqlite3
from datetime import timedelta

import pytest
from sqlalchemy import func, select, update

from app.commands import alembic_config, main
from app.db import utcnow
from app.jobs import service as jobs
from app.jobs.models import Job
from app.sessions.models import Revision

from .conftest import make_api, small_scenario

V = "/api/v1"


@pytest.fixture
def stamped_api(tmp_path, monkeypatch):
    """The app (jobs planned in the request) on tmp_path/fetchwise.db, stamped
    at the migrations' head as `fetchwise db upgrade` leaves it; the commands
    read the same settings from FETCHWISE_*."""
    for k in ("FETCHWISE_DATABASE_URL", "FETCHWISE_QUEUE_URL"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("FETCHWISE_DATA_DIR", str(tmp_path))
    api = make_api(tmp_path)
    from alembic import command

    command.stamp(alembic_config(api.settings), "head")
    with api.client:
        yield api
    api.app.state.engine.dispose()


def dump(path) -> dict:
    conn = sqlite3.connect(str(path))
    try:
        names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        return {t: conn.execute(f"SELECT * FROM {t} ORDER BY 1").fetchall()
                for t in sorted(names) if not t.startswith("sqlite_")}
    finally:
        conn.close()


def approve_a_session(api, seed: int) -> int:
    sid = api.post(f"{V}/sessions", json={"scenario": small_scenario(3, seed=seed)}).json()["id"]
    r = api.post(f"{V}/sessions/{sid}/revisions",
                 json={"base": 0, "inputs": [{"kind": "x3", "goal": "g1"}]})
    assert r.status_code == 201, r.text
    a = api.post(f"{V}/sessions/{sid}/approve", json={"revision": 1, "choice": 1})
    assert a.status_code in (200, 201), a.text
    return sid


def test_backup_while_the_app_runs_then_restore_gives_the_snapshot_back(stamped_api, tmp_path,
                                                                        capsys):
    api = stamped_api
    db_file = tmp_path / "fetchwise.db"
    sid = approve_a_session(api, 1)
    before = dump(db_file)
    listed = api.get(f"{V}/sessions").json()
    approvals = api.get(f"{V}/approvals?after=0").json()
    assert before["approvals"] and before["revisions"] and before["jobs"]

    backup = tmp_path / "backups" / "fw.db"
    assert main(["admin", "backup", str(backup)]) == 0   # the app's engine is open
    assert "1 approvals" in capsys.readouterr().err
    assert not list(backup.parent.glob(".*tmp")) and not (backup.parent / "fw.db-wal").exists()
    assert dump(backup) == before
    assert main(["admin", "backup", str(backup)]) == 2   # no silent overwrite
    assert "exists" in capsys.readouterr().err

    # the database changes: another approved session, a revision more
    approve_a_session(api, 2)
    api.post(f"{V}/sessions/{sid}/revisions", json={"base": 1, "inputs": [
        {"kind": "x3", "goal": "g2"}]})
    assert dump(db_file) != before

    assert main(["admin", "restore", str(backup), "--yes"]) == 0
    err = capsys.readouterr().err
    assert "restored" in err and "db upgrade" not in err      # at head already
    assert dump(db_file) == before
    # the running app reads the restored data through its open engine
    assert api.get(f"{V}/sessions").json() == listed
    assert api.get(f"{V}/approvals?after=0").json() == approvals
    # and writes on: a new session after the restore
    assert api.post(f"{V}/sessions", json={"scenario": small_scenario(3, seed=3)}
                    ).status_code == 201


def test_restore_refuses_what_it_cannot_trust(stamped_api, tmp_path, capsys, monkeypatch):
    db_file = tmp_path / "fetchwise.db"
    before = dump(db_file)
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"not a database at all" * 100)
    other = tmp_path / "other.db"
    sqlite3.connect(str(other)).execute("CREATE TABLE t (x)").connection.commit()
    future = tmp_path / "future.db"
    assert main(["admin", "backup", str(future)]) == 0
    conn = sqlite3.connect(str(future))
    conn.execute("UPDATE alembic_version SET version_num = '9999'")
    conn.commit()
    conn.close()
    capsys.readouterr()
    for path, says in ((junk, "not a SQLite database"), (other, "not a Fetchwise database"),
                       (future, "unknown to this version"), (tmp_path / "none.db", "no such")):
        assert main(["admin", "restore", str(path), "--yes"]) == 2, path
        assert says in capsys.readouterr().err, path
    # a good backup, but no --yes and no terminal to ask
    good = tmp_path / "good.db"
    assert main(["admin", "backup", str(good)]) == 0
    monkeypatch.setattr("sys.stdin.isatty", lambda: False, raising=False)
    assert main(["admin", "restore", str(good)]) == 2
    assert "--yes" in capsys.readouterr().err
    assert dump(db_file) == before


def test_restore_of_an_older_revision_says_to_upgrade(stamped_api, tmp_path, capsys):
    old = tmp_path / "old.db"
    assert main(["admin", "backup", str(old)]) == 0
    conn = sqlite3.connect(str(old))
    conn.execute("UPDATE alembic_version SET version_num = '0002'")
    conn.commit()
    conn.close()
    assert main(["admin", "restore", str(old), "--yes"]) == 0
    assert "fetchwise db upgrade" in capsys.readouterr().err


def test_postgresql_prints_the_pg_dump_command(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("FETCHWISE_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("FETCHWISE_DATABASE_URL",
                       "postgresql+psycopg://fw:secret@db.example:5433/fetchwise")
    assert main(["admin", "backup", str(tmp_path / "x.dump")]) == 2
    err = capsys.readouterr().err
    assert "pg_dump --host db.example --port 5433 --username fw --format=custom" in err
    assert "secret" not in err
    assert main(["admin", "restore", str(tmp_path / "x.dump"), "--yes"]) == 2
    err = capsys.readouterr().err
    assert "pg_restore --host db.example" in err and "--dbname fetchwise" in err


# -- prune-jobs ----------------------------------------------------------------


def test_prune_removes_only_old_superseded_finished_jobs(stamped_api, capsys):
    api = stamped_api
    sid = approve_a_session(api, 4)          # revisions 0 and 1, one job each, approved
    old = utcnow() - timedelta(days=40)
    with api.db() as db:
        revs = {r.number: r for r in db.scalars(select(Revision).where(Revision.session_id == sid))}
        latest_before = {n: db.scalar(select(func.max(Job.id)).where(Job.revision_id == r.id))
                         for n, r in revs.items()}
        # revision 0: its first job and five more attempts, all superseded
        # by a newer job (latest0); three of them old and finished
        extra = {}
        for status in ("succeeded", "failed", "cancelled", "queued", "running"):
            j = jobs.create_job(db=db, session_id=sid, revision=revs[0])
            extra[status] = j.id
        recent_superseded = jobs.create_job(db=db, session_id=sid, revision=revs[0]).id
        latest0 = jobs.create_job(db=db, session_id=sid, revision=revs[0]).id
        for status, job_id in extra.items():
            db.execute(update(Job).where(Job.id == job_id).values(
                status=status, created_at=old, finished_at=old if status in jobs.TERMINAL
                else None))
        db.execute(update(Job).where(Job.id == recent_superseded).values(
            status="succeeded", finished_at=utcnow()))
        db.execute(update(Job).where(Job.id == latest0).values(
            status="failed", created_at=old, finished_at=old))
        # revision 1's only (so latest) job is old and finished: kept
        for job_id in latest_before.values():
            db.execute(update(Job).where(Job.id == job_id).values(finished_at=old))
        db.commit()
    before = dump(api.settings.data_dir / "fetchwise.db")

    assert main(["admin", "prune-jobs", "--older-than", "30", "--dry-run"]) == 0
    assert capsys.readouterr().out.startswith("would remove 4 job rows")
    assert dump(api.settings.data_dir / "fetchwise.db") == before
    assert main(["admin", "prune-jobs", "--older-than", "30"]) == 0
    assert capsys.readouterr().out.startswith("removed 4 job rows")

    after = dump(api.settings.data_dir / "fetchwise.db")
    assert set(after) == set(before) and len(before) > 5
    for table in before:
        if table != "jobs":    # revisions, reviews, plans, approvals, audit rows...
            assert after[table] == before[table], table
    with api.db() as db:
        left = set(db.scalars(select(Job.id)))
    gone = {extra["succeeded"], extra["failed"], extra["cancelled"], latest_before[0]}
    assert left == {r[0] for r in before["jobs"]} - gone
    assert {extra["queued"], extra["running"], recent_superseded, latest0,
            latest_before[1]} <= left
    # the API still shows each revision's latest job
    for n, job_id in ((0, latest0), (1, latest_before[1])):
        assert api.get(f"{V}/sessions/{sid}/revisions/{n}").json()["job"]["id"] == job_id
    assert main(["admin", "prune-jobs", "--older-than", "30"]) == 0
    assert capsys.readouterr().out.startswith("removed 0 job rows")
    assert main(["admin", "prune-jobs", "--older-than", "-1"]) == 2
