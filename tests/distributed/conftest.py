"""Fixtures of the distributed tests: the machine's PostgreSQL and Redis, a
fresh database and Redis key name per test, and a :class:`Cluster` of real
``fetchwise serve`` and ``fetchwise worker`` processes on loopback.

Every test here is skipped, with the reason, when PostgreSQL
(``FETCHWISE_TEST_PG``, default the ``postgres`` database on 127.0.0.1:5432)
or Redis (``FETCHWISE_TEST_REDIS``, default 127.0.0.1:6379/0) does not
answer.  Each test makes its own database ``fw_dist_<random>`` (dropped
``WITH (FORCE)`` at the end) and its own huey name ``fwdist<random>``: huey
embeds the name in each of its Redis keys (``huey.redis.<name>``,
``huey.schedule.<name>``, ...), so the keys of a test are ``*<name>*`` and
only those are deleted at the end; Redis is never flushed.
"""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import time
from pathlib import Path
from typing import Iterator, Mapping, Optional

import httpx
import pytest
from sqlalchemy import func, select
from sqlalchemy.engine import make_url

from app.db import make_engine, make_sessionmaker
from app.jobs.models import Job
from app.sessions.models import PlanRow, ReviewDoc, Revision
from tests.live import API, DEFAULT_TOKENS, FETCHWISE, ROOT, Service, free_port
from tests.app.worker_fixtures import wait_for

import app.models  # noqa: F401  (every table)

PG_ADMIN = os.environ.get("FETCHWISE_TEST_PG", "postgresql://postgres@127.0.0.1:5432/postgres")
REDIS_URL = os.environ.get("FETCHWISE_TEST_REDIS", "redis://127.0.0.1:6379/0")


def pg_reason() -> Optional[str]:
    import psycopg

    try:
        with psycopg.connect(PG_ADMIN, connect_timeout=3) as c:
            c.execute("SELECT 1")
    except Exception as e:  # noqa: BLE001 - any failure means: not here
        return f"PostgreSQL at {PG_ADMIN} does not answer ({type(e).__name__}: {e})"
    return None


def redis_reason() -> Optional[str]:
    import redis

    try:
        redis.Redis.from_url(REDIS_URL, socket_connect_timeout=3).ping()
    except Exception as e:  # noqa: BLE001
        return f"Redis at {REDIS_URL} does not answer ({type(e).__name__}: {e})"
    return None


@pytest.fixture(scope="session")
def servers() -> None:
    reason = pg_reason() or redis_reason()
    if reason:
        pytest.skip(f"distributed tests need PostgreSQL and Redis: {reason}")


def _admin_conn():
    import psycopg

    return psycopg.connect(PG_ADMIN, autocommit=True, connect_timeout=10)


@pytest.fixture
def pg_url(servers) -> Iterator[str]:
    """A fresh PostgreSQL database of this test (SQLAlchemy URL, psycopg 3)."""
    name = f"fw_dist_{secrets.token_hex(6)}"
    with _admin_conn() as c:
        c.execute(f'CREATE DATABASE "{name}"')
    url = make_url(PG_ADMIN.replace("postgresql://", "postgresql+psycopg://", 1)).set(
        database=name)
    try:
        yield url.render_as_string(hide_password=False)
    finally:
        for _ in range(30):  # PostgreSQL may be coming back from a restart
            try:
                with _admin_conn() as c:
                    c.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
                break
            except Exception:  # noqa: BLE001
                time.sleep(1)


@pytest.fixture
def queue_name(servers) -> Iterator[str]:
    """A huey name of this test; its Redis keys are deleted at the end."""
    name = f"fwdist{secrets.token_hex(6)}"
    try:
        yield name
    finally:
        delete_redis_keys(name)


def redis_keys(name: str) -> list[str]:
    import redis

    r = redis.Redis.from_url(REDIS_URL)
    return sorted(k.decode() for k in r.scan_iter(match=f"*{name}*", count=1000))


def delete_redis_keys(name: str) -> int:
    """``DEL`` of this test's keys only (never FLUSHALL: Redis is shared)."""
    import redis

    r = redis.Redis.from_url(REDIS_URL)
    keys = list(r.scan_iter(match=f"*{name}*", count=1000))
    return r.delete(*keys) if keys else 0


class Cluster(Service):
    """Apps and workers as subprocesses on one PostgreSQL database and one
    queue (Redis by default), each by name: ``start_app("a")``,
    ``start_worker("w1")``, ``kill("w1", signal.SIGKILL)``, ``client("mes",
    "a")``.  ``env`` adds or overrides settings."""

    def __init__(self, data_dir: Path, *, database_url: str, queue_url: str, queue_name: str,
                 env: Optional[Mapping[str, str]] = None,
                 tokens: Optional[Mapping[str, str]] = None):
        data_dir.mkdir(parents=True, exist_ok=True)
        self.data_dir = data_dir
        self.database_url = database_url
        base = {k: v for k, v in os.environ.items() if not k.startswith("FETCHWISE_")}
        self.env = dict(base, FETCHWISE_DATA_DIR=str(data_dir),
                        FETCHWISE_DATABASE_URL=database_url, FETCHWISE_QUEUE_URL=queue_url,
                        FETCHWISE_QUEUE_NAME=queue_name, FETCHWISE_WORKERS="1",
                        FETCHWISE_HEARTBEAT_S="0.5", FETCHWISE_STALE_S="2",
                        FETCHWISE_SOLVE_TIME_LIMIT="20",
                        FETCHWISE_SECRET_KEY=secrets.token_urlsafe(32), **(env or {}))
        self.procs: dict[str, subprocess.Popen] = {}
        self.urls: dict[str, str] = {}
        self.logs: list = []
        self.passwords: dict[str, str] = {}
        self.engine = make_engine(database_url)
        self.factory = make_sessionmaker(self.engine)
        self.run(["db", "upgrade"])  # the command line's upgrade, on PostgreSQL
        # the tokens in-process (a `fetchwise admin` process each costs seconds)
        from app.auth import service as auth_service

        self.tokens = {}
        with self.factory() as db:
            for role, name in (DEFAULT_TOKENS if tokens is None else tokens).items():
                _, self.tokens[role] = auth_service.create_token(db=db, name=name, role=role)
            db.commit()

    # -- processes
    def start_app(self, name: str = "app") -> str:  # type: ignore[override]
        port = free_port()
        p = self._start(name, ["serve", "--port", str(port)])
        url = self.urls[name] = f"http://127.0.0.1:{port}"

        def up():
            assert p.poll() is None, f"{name} exited ({p.returncode}):\n{self.log(name)}"
            try:
                return httpx.get(url + "/healthz", timeout=1).status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(up, 30, what=f"fetchwise serve ({name})", step=0.1)
        return url

    def start_worker(self, name: str = "worker", processes: int = 1) -> None:  # type: ignore[override]
        self._start(name, ["worker", "--processes", str(processes)])

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """``sig`` to the whole process group (SIGKILL: a dying machine)."""
        os.killpg(self.procs[name].pid, sig)

    def signal(self, name: str, sig: int) -> None:
        """``sig`` to the main process only (SIGTERM: an orderly stop)."""
        self.procs[name].send_signal(sig)

    def close(self) -> None:
        """SIGTERM to every process at once, then SIGKILL of each group."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 10
        for p in self.procs.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            if p.poll() is None:
                p.wait(5)
        for log in self.logs:
            log.close()
        self.engine.dispose()

    def client(self, role: str, app: str = "app", timeout: float = 10) -> httpx.Client:  # type: ignore[override]
        return httpx.Client(base_url=self.urls[app] + API, timeout=timeout,
                            headers={"Authorization": f"Bearer {self.tokens[role]}"})

    # -- the database, read directly
    def jobs(self) -> list[Job]:
        with self.factory() as db:
            return list(db.scalars(select(Job).order_by(Job.id)))

    def job(self, job_id: int) -> Job:
        with self.factory() as db:
            return db.get(Job, job_id)

    def integrity(self) -> dict:
        """Counts that must hold after every fault: per revision at most one
        review and no plan k twice; every revision has exactly one job."""
        with self.factory() as db:
            reviews = dict(db.execute(select(ReviewDoc.revision_id, func.count())
                                      .group_by(ReviewDoc.revision_id)).all())
            plan_dups = db.execute(select(PlanRow.revision_id, PlanRow.k, func.count())
                                   .group_by(PlanRow.revision_id, PlanRow.k)
                                   .having(func.count() > 1)).all()
            revisions = db.scalars(select(Revision.id)).all()
            jobs_per_rev = dict(db.execute(select(Job.revision_id, func.count())
                                           .group_by(Job.revision_id)).all())
            plans = dict(db.execute(select(PlanRow.revision_id, func.count())
                                    .group_by(PlanRow.revision_id)).all())
        return {"reviews": reviews, "plan_dups": plan_dups, "revisions": sorted(revisions),
                "jobs_per_rev": jobs_per_rev, "plans": plans}

    def assert_done_once(self, timeout: float = 60) -> list[Job]:
        """Wait until every job is final; then each succeeded, and each
        revision has one job, one review and its plans once."""
        def final():
            js = self.jobs()
            return js if js and all(j.status in ("succeeded", "failed", "cancelled")
                                    for j in js) else None

        try:
            js = wait_for(final, timeout, step=0.2, what="every job to finish")
        except AssertionError:
            raise AssertionError(f"{[(j.id, j.status, j.attempts) for j in self.jobs()]}\n"
                                 + self.all_logs())
        bad = [(j.id, j.status, j.error) for j in js if j.status != "succeeded"]
        assert not bad, f"{bad}\n{self.all_logs()}"
        info = self.integrity()
        assert not info["plan_dups"], info["plan_dups"]
        for rid in info["revisions"]:
            assert info["jobs_per_rev"].get(rid) == 1, (rid, info)
            assert info["reviews"].get(rid) == 1, (rid, info)
            assert info["plans"].get(rid, 0) >= 1, (rid, info)
        return js

    def all_logs(self, tail: int = 4000) -> str:
        out = []
        for name in self.procs:
            try:
                out.append(f"--- {name}\n{self.log(name)[-tail:]}")
            except OSError:
                pass
        return "\n".join(out)


@pytest.fixture
def cluster_factory(tmp_path, pg_url, queue_name) -> Iterator:
    """make(queue="redis"|"postgres", **env) -> a Cluster on this test's
    database and queue name; all of them are closed at the end."""
    made: list[Cluster] = []

    def make(queue: str = "redis", **env: str) -> Cluster:
        q = REDIS_URL if queue == "redis" else pg_url
        c = Cluster(tmp_path / f"c{len(made)}", database_url=pg_url, queue_url=q,
                    queue_name=queue_name, env=env)
        made.append(c)
        return c

    try:
        yield make
    finally:
        for c in made:
            c.close()


@pytest.fixture
def cluster(cluster_factory) -> Cluster:
    return cluster_factory()


def cli_review(tmp: Path, scenario: dict) -> dict:  # pragma: no cover - helper
    import json

    path = tmp / f"scenario-{secrets.token_hex(4)}.json"
    path.write_text(json.dumps(scenario))
    r = subprocess.run([FETCHWISE, "review", str(path), "--json"], capture_output=True,
                       text=True, timeout=60, cwd=str(ROOT))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "distributed: several apps and workers on PostgreSQL "
                            "and Redis (tests/distributed)")
    config.addinivalue_line("markers", "pg_restart: restarts the machine's PostgreSQL; "
                            "scripts/test runs these alone, after the other tests")
