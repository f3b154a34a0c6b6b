"""The reviewer's defects of the API's security and resources: event streams
hold no database connection, the rate limit throttles only failed checks,
the OpenAPI document needs credentials, bootstrap prints its secrets once
and stores none, secret files are made with mode 600, and a deactivated
person's tokens stop working."""

from __future__ import annotations

import os
import re
import stat
import threading
import time
from pathlib import Path

from sqlalchemy import select

from app.auth import service as auth_service
from app.auth.models import Token, User
from app.config import Settings
from app.db import Base, make_engine, make_sessionmaker

from .test_e2e import Service
from .worker_fixtures import wait_for

V = "/api/v1"


# 1. event streams ---------------------------------------------------------

def test_twenty_open_event_streams_leave_the_database_to_others(tmp_path):
    """More open streams than the pool has connections (SQLite: 5 + 10
    overflow): every stream opens, and an ordinary read still answers at once."""
    svc = Service(tmp_path)
    stop = threading.Event()
    threads: list[threading.Thread] = []
    opened: list[int] = []
    lock = threading.Lock()
    try:
        svc.start_app()  # no worker: the job stays queued and its streams open
        with svc.client("mes") as c:
            sid = c.post("/sessions", json={"preset": "case-loose"}).json()["id"]
            r = c.get(f"/sessions/{sid}/revisions/0/review")
            assert r.status_code == 202, r.text
            job_id = r.json()["job"]["id"]

        def stream() -> None:
            with svc.client("mes") as c, c.stream("GET", f"/jobs/{job_id}/events",
                                                  timeout=40) as r:
                status = r.status_code
                if status == 200:
                    for line in r.iter_lines():
                        if line.startswith("data:"):  # the first event: the stream is live
                            break
                with lock:
                    opened.append(status)
                stop.wait(60)

        for _ in range(20):
            t = threading.Thread(target=stream, daemon=True)
            t.start()
            threads.append(t)
        wait_for(lambda: len(opened) == 20, 15, what="20 open event streams", step=0.05)
        assert opened == [200] * 20
        with svc.client("mes") as c:
            t0 = time.monotonic()
            r = c.get(f"/jobs/{job_id}", timeout=2)
            assert r.status_code == 200 and r.json()["status"] == "queued"
            assert c.get("/sessions", timeout=2).status_code == 200
            assert time.monotonic() - t0 < 2
    finally:
        stop.set()
        for t in threads:
            t.join(10)
        svc.close()


# 2. the rate limit throttles failures only --------------------------------

def test_bad_tokens_do_not_lock_out_good_ones_from_the_same_address(api):
    bad = {"Authorization": "Bearer wrong-token"}
    codes = [api.client.get(f"{V}/sessions", headers=bad).status_code for _ in range(10)]
    assert codes == [401] * 10
    # the address is blocked for failures ...
    r = api.client.get(f"{V}/sessions", headers=bad)
    assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1
    # ... but every role's valid token still passes, again and again
    for role in ("mes", "operator", "admin", "mes"):
        assert api.get(f"{V}/sessions", role=role).status_code == 200
    assert api.client.get(f"{V}/sessions", headers=bad).status_code == 429
    # a request without credentials is not a failed check: 401, not 429
    assert api.client.get(f"{V}/sessions").status_code == 401


# 3. the OpenAPI document and the docs page need credentials ---------------

def test_openapi_and_docs_need_credentials(api):
    for path in (f"{V}/openapi.json", f"{V}/docs"):
        r = api.client.get(path)
        assert r.status_code == 401, path
        assert r.headers["content-type"].startswith("application/problem+json")
    for role in ("operator", "mes", "admin"):
        doc = api.get(f"{V}/openapi.json", role=role)
        assert doc.status_code == 200 and "/api/v1/sessions" in doc.json()["paths"]
        page = api.get(f"{V}/docs", role=role)
        assert page.status_code == 200 and f"{V}/openapi.json" in page.text
    # FastAPI's unauthenticated defaults are gone
    for path in ("/openapi.json", "/docs", "/docs/oauth2-redirect", "/redoc"):
        assert api.client.get(path).status_code in (401, 404), path


# 4. bootstrap prints its secrets once and stores none ---------------------

SECRET = re.compile(r"(admin password|operator token|mes token): (\S+)")


def _bootstrap_settings(tmp: Path) -> Settings:
    s = Settings(data_dir=tmp, huey_immediate=False)
    engine = make_engine(s.db_url)
    Base.metadata.create_all(engine)
    engine.dispose()
    return s


def _tokens(s: Settings) -> list[tuple[str, bool]]:
    engine = make_engine(s.db_url)
    try:
        with make_sessionmaker(engine)() as db:
            return [(t.name, t.revoked_at is None)
                    for t in db.scalars(select(Token).order_by(Token.id))]
    finally:
        engine.dispose()


def test_bootstrap_prints_secrets_once_and_stores_none(tmp_path):
    from app.bootstrap import bootstrap

    s = _bootstrap_settings(tmp_path)
    first = "\n".join(bootstrap(s))
    secrets_ = dict(SECRET.findall(first))
    assert set(secrets_) == {"admin password", "operator token", "mes token"}, first
    # what was printed works: the tokens authenticate with their roles, the password logs in
    engine = make_engine(s.db_url)
    with make_sessionmaker(engine)() as db:
        assert auth_service.authenticate_token(
            db=db, secret=secrets_["operator token"]).role == "operator"
        assert auth_service.authenticate_token(db=db, secret=secrets_["mes token"]).role == "mes"
        assert auth_service.verify_password(db=db, name="admin",
                                            password=secrets_["admin password"]).role == "admin"
    engine.dispose()
    # no secret in any file of the data dir (the database holds only hashes)
    for path in tmp_path.rglob("*"):
        if path.is_file():
            data = path.read_bytes()
            for value in secrets_.values():
                assert value.encode() not in data, path
    made = _tokens(s)
    assert len(made) == 2

    second = "\n".join(bootstrap(s))
    assert not SECRET.findall(second), second
    for value in secrets_.values():
        assert value not in second
    assert "create-token" in second
    assert _tokens(s) == made

    # a revoked bootstrap token stays revoked: bootstrap does not make it again
    engine = make_engine(s.db_url)
    with make_sessionmaker(engine)() as db:
        mes = db.scalar(select(Token).where(Token.name == "scripts-run-mes"))
        auth_service.revoke_token(db=db, token_id=mes.id)
        db.commit()
    engine.dispose()
    third = "\n".join(bootstrap(s))
    assert not SECRET.findall(third), third
    assert _tokens(s) == [("scripts-run-operator", True), ("scripts-run-mes", False)]


def test_bootstrap_with_the_admin_password_from_the_environment_prints_no_password(tmp_path):
    from app.bootstrap import bootstrap

    s = _bootstrap_settings(tmp_path)
    s.admin_password = "from the environment"
    out = "\n".join(bootstrap(s))
    assert "from the environment" not in out
    assert dict(SECRET.findall(out)).keys() == {"operator token", "mes token"}


# 5. secret files are created with mode 600 --------------------------------

def test_secret_key_file_is_created_with_mode_600(tmp_path, monkeypatch):
    """The mode is right from the start: with chmod disabled and a permissive
    umask the file still is 600."""
    monkeypatch.setattr(Path, "chmod", lambda self, mode: None)
    monkeypatch.setattr(os, "chmod", lambda *a, **k: None)
    old = os.umask(0o022)
    try:
        key = Settings(data_dir=tmp_path).key
    finally:
        os.umask(old)
    path = tmp_path / "secret_key"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(key) >= 48 and path.read_text().strip() == key
    assert Settings(data_dir=tmp_path).key == key  # made once, read after


def test_concurrent_first_starts_agree_on_one_secret_key(tmp_path):
    keys: list[str] = []
    barrier = threading.Barrier(8)

    def read() -> None:
        s = Settings(data_dir=tmp_path)
        barrier.wait()
        keys.append(s.key)

    threads = [threading.Thread(target=read) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(keys) == 8 and len(set(keys)) == 1 and keys[0]
    assert [p.name for p in tmp_path.iterdir()] == ["secret_key"]


# 6. a deactivated person's tokens ----------------------------------------

def test_tokens_of_a_deactivated_person_answer_401(api):
    r = api.post(f"{V}/users", json={"name": "ana", "role": "admin",
                                     "password": "correct horse battery"})
    uid = r.json()["id"]
    with api.db() as db:  # a token Ana made (created_by her), as POST /tokens does for a person
        _, secret = auth_service.create_token(db=db, name="ana-script", role="mes",
                                              created_by=uid)
        db.commit()
    hdr = {"Authorization": f"Bearer {secret}"}
    assert api.client.get(f"{V}/sessions", headers=hdr).status_code == 200
    p = api.client.patch(f"{V}/users/{uid}", json={"active": False}, headers=api.h("admin"))
    assert p.status_code == 200 and p.json()["active"] is False
    r = api.client.get(f"{V}/sessions", headers=hdr)
    assert r.status_code == 401 and r.headers["content-type"].startswith("application/problem+json")
    # tokens nobody made (the command line's, created_by empty) are not affected
    assert api.get(f"{V}/sessions", role="mes").status_code == 200
    # active again: the token works again (it was never revoked)
    api.client.patch(f"{V}/users/{uid}", json={"active": True}, headers=api.h("admin"))
    assert api.client.get(f"{V}/sessions", headers=hdr).status_code == 200
    with api.db() as db:
        assert db.get(User, uid).active
