"""The service's commands as a person runs them: ``fetchwise db upgrade``,
``admin create-user`` / ``create-token`` (only the token on stdout), usage
errors (exit 2), the pool size of ``fetchwise worker``, and ``fetchwise serve`` on loopback with a job's live
events (SSE through a real uvicorn: httpx's in-process transport buffers
streams)."""

from __future__ import annotations

import json
import socket
import subprocess
import threading
import time

import httpx
from sqlalchemy import create_engine, inspect

from app.auth import service as auth
from app.db import make_engine, make_sessionmaker, session_scope

from .worker_fixtures import FETCHWISE, ROOT, hash_of, wait_for
from planner.presets import random_document


def run(args, env, stdin=None, timeout=60):
    return subprocess.run([FETCHWISE, *args], env=env, cwd=str(ROOT), input=stdin,
                          capture_output=True, text=True, timeout=timeout)


def service_env(tmp_path):
    import os

    return {**os.environ, "FETCHWISE_DATA_DIR": str(tmp_path),
            "FETCHWISE_DATABASE_URL": f"sqlite:///{tmp_path / 'app.db'}",
            "FETCHWISE_QUEUE_URL": f"sqlite:///{tmp_path / 'queue.db'}"}


def test_db_upgrade_then_admin_commands(tmp_path):
    env = service_env(tmp_path)
    r = run(["db", "upgrade"], env)
    assert r.returncode == 0, r.stderr
    tables = set(inspect(create_engine(env["FETCHWISE_DATABASE_URL"])).get_table_names())
    assert {"jobs", "sessions", "revisions", "reviews", "plans", "users", "tokens",
            "alembic_version"} <= tables

    r = run(["admin", "create-token", "mes-1", "--role", "mes"], env)
    assert r.returncode == 0, r.stderr
    secret = r.stdout.strip()
    assert r.stdout == secret + "\n" and len(secret) >= 32  # only the token
    factory = make_sessionmaker(make_engine(env["FETCHWISE_DATABASE_URL"]))
    with session_scope(factory) as db:
        who = auth.authenticate_token(db=db, secret=secret)
        assert (who.name, who.role, who.kind) == ("mes-1", "mes", "token")

    r = run(["admin", "create-user", "ana", "--role", "operator", "--password-stdin"], env,
            stdin="correct horse\n")
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""
    with session_scope(factory) as db:
        assert auth.verify_password(db=db, name="ana", password="correct horse").role == \
            "operator"
        assert auth.verify_password(db=db, name="ana", password="wrong horse") is None
    # a second user of that name is refused, with a message
    r = run(["admin", "create-user", "ana", "--role", "admin", "--password-stdin"], env,
            stdin="another one\n")
    assert r.returncode == 2 and "ana" in r.stderr


def test_usage_errors_exit_2_with_a_message(tmp_path):
    env = service_env(tmp_path)
    for args in (["worker", "--processes", "0"], ["admin", "create-token", "x", "--role", "boss"],
                 ["admin"], ["db"], ["serve", "--port", "70000"], ["admin", "create-token", "x"]):
        r = run(args, env)
        assert r.returncode == 2, (args, r.stderr)
        assert "usage:" in r.stderr and "error:" in r.stderr, args
    r = run(["admin", "create-user", "bob", "--role", "mes", "--password-stdin"], env,
            stdin="\n")
    assert r.returncode == 2 and "password" in r.stderr


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_streams_a_jobs_events_until_done(tmp_path):
    env = service_env(tmp_path)
    assert run(["db", "upgrade"], env).returncode == 0
    secret = run(["admin", "create-token", "op", "--role", "operator"], env).stdout.strip()
    factory = make_sessionmaker(make_engine(env["FETCHWISE_DATABASE_URL"]))
    from app.jobs import service as jobs
    from app.sessions.models import PlanningSession, Revision

    doc = random_document(4, 1, samples=50)
    with session_scope(factory) as db:
        s = PlanningSession(title="t", scenario=doc, created_by="user:test")
        db.add(s)
        db.flush()
        rev = Revision(session_id=s.id, number=0, inputs=[], description="revision 0",
                       scenario=doc, scenario_hash=hash_of(doc), created_by="user:test")
        db.add(rev)
        db.flush()
        job_id = jobs.create_job(db=db, session_id=s.id, revision=rev).id

    port = free_port()
    server = subprocess.Popen([FETCHWISE, "serve", "--port", str(port)], env=env, cwd=str(ROOT),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        base = f"http://127.0.0.1:{port}"

        def up():
            try:
                return httpx.get(f"{base}/healthz", timeout=1).status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(up, 20, step=0.1, what="fetchwise serve")
        headers = {"Authorization": f"Bearer {secret}"}
        assert httpx.get(f"{base}/api/v1/jobs/{job_id}/events").status_code == 401
        events = []

        def progress_then_finish():
            # the "worker": it starts, reports progress, finishes
            wait_for(lambda: events, 10, what="the first event")
            with session_scope(factory) as db:
                assert jobs.claim(db=db, job_id=job_id) == 1
            time.sleep(0.7)
            with session_scope(factory) as db:
                jobs.heartbeat(db=db, job_id=job_id, attempt=1,
                               progress={"phase": "search", "nodes": 16})
            time.sleep(0.7)
            with session_scope(factory) as db:
                jobs.finish(db=db, job_id=job_id, attempt=1, status="succeeded")

        t = threading.Thread(target=progress_then_finish, daemon=True)
        t.start()
        with httpx.stream("GET", f"{base}/api/v1/jobs/{job_id}/events", headers=headers,
                          timeout=20) as r:
            assert r.status_code == 200
            assert r.headers["content-type"].startswith("text/event-stream")
            name = None
            for line in r.iter_lines():
                if line.startswith("event:"):
                    name = line.split(":", 1)[1].strip()
                elif line.startswith("data:"):
                    events.append((name, json.loads(line.split(":", 1)[1])))
        t.join(5)
        names = [n for n, _ in events]
        assert names[-1] == "done" and set(names[:-1]) == {"progress"}
        statuses = [d["status"] for _, d in events]
        assert statuses[0] == "queued" and "running" in statuses
        assert statuses[-1] == "succeeded"
        assert any((d["progress"] or {}).get("nodes") == 16 for _, d in events)
        # the polling endpoint says the same
        j = httpx.get(f"{base}/api/v1/jobs/{job_id}", headers=headers).json()
        assert j == events[-1][1]
    finally:
        server.terminate()
        assert server.wait(15) is not None


def test_the_workers_pool_size_follows_the_cpus_the_process_may_use(monkeypatch):
    """fetchwise worker without FETCHWISE_WORKERS sizes each review's pool as
    the CPUs this process may use (usable_cpus: affinity, a container's CPU
    quota) over its processes, at least 1; a FETCHWISE_WORKERS given is kept.
    (Stopped at the immediate-mode check, right after the sizing.)"""
    import os

    from app import commands
    from app.config import Settings

    for v in commands.THREAD_VARS:
        monkeypatch.setenv(v, "1")  # no re-exec
    monkeypatch.setenv("FETCHWISE_HUEY_IMMEDIATE", "1")
    monkeypatch.setenv("FETCHWISE_WORKER_NICE", "0")
    monkeypatch.setattr("app.ops.setup_logging", lambda *a, **k: None)  # this process's logging stays
    for cpus, processes, want in ((6, 2, "3"), (7, 2, "3"), (2, 1, "2"), (1, 4, "1")):
        monkeypatch.delenv("FETCHWISE_WORKERS", raising=False)
        monkeypatch.setattr(commands, "usable_cpus", lambda: cpus)
        assert commands.cmd_worker(Settings(), processes=processes, reaper=False,
                                   argv=[]) == commands.EXIT_USAGE
        assert os.environ["FETCHWISE_WORKERS"] == want, (cpus, processes)
    monkeypatch.setenv("FETCHWISE_WORKERS", "5")
    commands.cmd_worker(Settings(), processes=2, reaper=False, argv=[])
    assert os.environ["FETCHWISE_WORKERS"] == "5"
