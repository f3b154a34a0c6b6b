"""Webhooks of the MES (issue 9, point 4): registration, the approval and
job.failed events delivered signed to a real HTTP receiver on 127.0.0.1,
retries with backoff and their stored attempts, the sweep of lost
deliveries, who sees which webhook, the admin's page and its retry, and a
real ``fetchwise worker`` consumer delivering through huey's schedule."""

from __future__ import annotations

import hashlib
import hmac
import json
import threading
import time
from datetime import timedelta
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Iterator

import pytest
from sqlalchemy import select, update

from app.auth import service as auth_service
from app.auth.service import Principal
from app.db import utcnow
from app.webhooks import service as webhooks
from app.webhooks.models import WebhookDelivery
from app.worker import planning
from app.worker.delivery import run_delivery
from app.worker.queue import get_tasks
from app.worker.reaper import reap_once

from .conftest import make_api, small_scenario
from .pages_fixtures import make_site
from .worker_fixtures import make_app_db, wait_for, worker_processes  # noqa: F401

V = "/api/v1"


# -- a real receiver on loopback ------------------------------------------------


class Receiver:
    """A ThreadingHTTPServer recording every POST; the first ``fail_first``
    requests are answered 500, the rest 204."""

    def __init__(self, fail_first: int = 0):
        self.fail_first = fail_first
        self.requests: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802
                body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                with receiver.lock:
                    receiver.requests.append({"path": self.path, "headers": dict(self.headers),
                                              "body": body})
                    failing = len(receiver.requests) <= receiver.fail_first
                if failing:
                    self.send_response(500)
                    self.send_header("Content-Type", "text/plain")
                    self.end_headers()
                    self.wfile.write(b"receiver is down")
                else:
                    self.send_response(204)
                    self.end_headers()

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/hooks/fetchwise"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def receiver() -> Iterator[Receiver]:
    r = Receiver()
    yield r
    r.close()


def verifies(secret: str, request: dict[str, Any], tolerance_s: int = 300) -> bool:
    """What a receiver does (docs/api.md's snippet)."""
    ts = request["headers"]["X-Fetchwise-Timestamp"]
    if abs(time.time() - int(ts)) > tolerance_s:
        return False
    mac = hmac.new(secret.encode(), f"{ts}.".encode() + request["body"], hashlib.sha256)
    return hmac.compare_digest("sha256=" + mac.hexdigest(),
                               request["headers"]["X-Fetchwise-Signature"])


# -- helpers ------------------------------------------------------------------------


def register(api, url: str, events=("approval", "job.failed"), role: str = "mes",
             headers: dict | None = None) -> dict:
    r = api.post(f"{V}/webhooks", role=role, json={"url": url, "events": list(events)},
                 headers=headers or {})
    assert r.status_code == 201, r.text
    return r.json()


def approved_session(api) -> tuple[int, dict]:
    """A small session planned inline (huey immediate), approved by the
    operator; (session id, the approve answer)."""
    r = api.post(f"{V}/sessions", role="mes", json={"scenario": small_scenario()})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert api.get(f"{V}/sessions/{sid}").json()["status"] == "ready"
    r = api.post(f"{V}/sessions/{sid}/approve", role="operator", json={"revision": 0, "choice": 1})
    assert r.status_code == 201, r.text
    return sid, r.json()


def deliveries(api, hook_id: int, role: str = "mes") -> list[dict]:
    r = api.get(f"{V}/webhooks/{hook_id}/deliveries", role=role)
    assert r.status_code == 200, r.text
    return r.json()


def run_schedule(api, delivery_id: int, timeout: float = 10) -> dict:
    """What the consumer's scheduler does, for huey in immediate mode: run
    each scheduled task when it is due, until the delivery is finished."""
    huey = get_tasks(api.settings).huey

    def finished():
        for task in huey.read_schedule(huey._get_timestamp()):
            huey.execute(task)
        with api.db() as db:
            d = db.get(WebhookDelivery, delivery_id)
            return d.status in ("delivered", "failed") and webhooks.delivery_dict(d)

    return wait_for(finished, timeout, step=0.02, what=f"delivery {delivery_id} to finish")


def body_of(request: dict) -> dict:
    return json.loads(request["body"])


# -- registration ------------------------------------------------------------------


def test_register_shows_the_secret_once(api, receiver):
    hook = register(api, receiver.url)
    assert hook["events"] == ["approval", "job.failed"] and hook["active"] is True
    assert len(hook["secret"]) >= 40 and hook["created_by"] == "token:mes-1"
    shown = api.get(f"{V}/webhooks/{hook['id']}", role="mes").json()
    assert "secret" not in shown and shown["url"] == receiver.url
    assert all("secret" not in h for h in api.get(f"{V}/webhooks", role="mes").json())
    assert all("secret" not in h for h in api.get(f"{V}/webhooks", role="admin").json())


@pytest.mark.parametrize("body, loc", [
    ({"url": "ftp://mes.example/in", "events": ["approval"]}, "url"),
    ({"url": "file:///etc/passwd", "events": ["approval"]}, "url"),
    ({"url": "http://", "events": ["approval"]}, "url"),
    ({"url": "mes.example/in", "events": ["approval"]}, "url"),
    ({"url": "http://mes.example/" + "a" * 2000, "events": ["approval"]}, "url"),
    ({"url": "https://mes.example/in", "events": []}, "events"),
    ({"url": "https://mes.example/in", "events": ["approval", "job.done"]}, "events[1]"),
    ({"url": "https://mes.example/in"}, "events"),
])
def test_an_invalid_registration_is_422_naming_the_field(api, body, loc):
    r = api.post(f"{V}/webhooks", role="mes", json=body)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert loc in [e["loc"] for e in r.json()["errors"]], r.json()
    assert api.get(f"{V}/webhooks", role="admin").json() == []   # nothing stored


def test_a_token_sees_only_its_own_webhooks(api, receiver):
    with api.db() as db:
        _, other = auth_service.create_token(db=db, name="mes-2", role="mes")
        db.commit()
    theirs = {"Authorization": f"Bearer {other}"}
    mine = register(api, receiver.url)
    r = api.client.get(f"{V}/webhooks", headers=theirs)
    assert r.status_code == 200 and r.json() == []
    for method, path in (("GET", f"{V}/webhooks/{mine['id']}"),
                         ("GET", f"{V}/webhooks/{mine['id']}/deliveries"),
                         ("DELETE", f"{V}/webhooks/{mine['id']}")):
        assert api.client.request(method, path, headers=theirs).status_code == 404
    theirs_hook = api.client.post(f"{V}/webhooks", headers=theirs,
                                  json={"url": receiver.url, "events": ["approval"]}).json()
    assert [h["id"] for h in api.get(f"{V}/webhooks", role="mes").json()] == [mine["id"]]
    assert [h["id"] for h in api.get(f"{V}/webhooks", role="admin").json()] == \
        [mine["id"], theirs_hook["id"]]
    # deactivating: 204, and the next event is not sent to it
    assert api.client.delete(f"{V}/webhooks/{theirs_hook['id']}", headers=theirs).status_code == 204
    assert api.get(f"{V}/webhooks/{theirs_hook['id']}", role="admin").json()["active"] is False
    approved_session(api)
    assert len(receiver.requests) == 1
    assert deliveries(api, mine["id"])[0]["status"] == "delivered"
    assert api.client.get(f"{V}/webhooks/{theirs_hook['id']}/deliveries",
                          headers=theirs).json() == []


# -- events --------------------------------------------------------------------------


def test_an_approval_is_delivered_once_signed_with_the_approval_document(api, receiver):
    hook = register(api, receiver.url)
    sid, answer = approved_session(api)
    assert len(receiver.requests) == 1
    req = receiver.requests[0]
    assert req["path"] == "/hooks/fetchwise"
    h = req["headers"]
    assert h["Content-Type"] == "application/json" and h["X-Fetchwise-Event"] == "approval"
    assert verifies(hook["secret"], req)
    assert not verifies("another secret", req)
    tampered = dict(req, body=req["body"].replace(b'"choice":1', b'"choice":2'))
    assert tampered["body"] != req["body"] and not verifies(hook["secret"], tampered)
    body = body_of(req)
    approval = api.get(f"{V}/sessions/{sid}/approval", role="mes").json()
    assert {k: v for k, v in body.items() if k not in ("event", "id", "at")} == approval
    assert approval == answer
    assert body["event"] == "approval" and body["id"].startswith("approval-")
    # the body sent is the canonical JSON (what the signature covers)
    assert req["body"] == webhooks.canonical(body)
    (d,) = deliveries(api, hook["id"])
    assert (d["status"], d["attempts"], d["last_status_code"], d["event_id"]) == \
        ("delivered", 1, 204, body["id"])
    assert h["X-Fetchwise-Delivery"] == str(d["id"])
    assert d["delivered_at"] and d["payload"] == body and len(d["log"]) == 1
    # the same event emitted again makes no second delivery
    with api.db() as db:
        approval_id = int(body["id"].split("-")[1])
        assert webhooks.emit_approval(db=db, document=approval, approval_id=approval_id,
                                      settings=api.settings) == []
        db.commit()
    assert len(receiver.requests) == 1 and len(deliveries(api, hook["id"])) == 1


def test_a_failed_job_is_delivered_as_job_failed(api, receiver, monkeypatch):
    both = register(api, receiver.url)
    only_approvals = register(api, receiver.url + "/approvals", events=["approval"])

    def broken(inst, **kw):
        raise RuntimeError("the solver fell over")

    monkeypatch.setattr(planning, "review", broken)
    r = api.post(f"{V}/sessions", role="mes", json={"scenario": small_scenario(), "title": "t1"})
    sid = r.json()["id"]
    job_id = api.get(f"{V}/sessions/{sid}/revisions/0").json()["job"]["id"]
    job = api.get(f"{V}/jobs/{job_id}").json()
    assert job["status"] == "failed"
    assert len(receiver.requests) == 1
    req = receiver.requests[0]
    assert req["path"] == "/hooks/fetchwise"                       # not the approvals-only one
    assert req["headers"]["X-Fetchwise-Event"] == "job.failed"
    assert verifies(both["secret"], req)
    body = body_of(req)
    assert body["job"] == job                    # the JOB as GET /jobs/{id} shows it
    assert (body["session"], body["revision"], body["title"]) == (sid, 0, "t1")
    assert body["id"] == f"job.failed-{job_id}-1"
    assert "fell over" not in req["body"].decode()  # the client-safe error only
    assert deliveries(api, only_approvals["id"]) == []


# -- retries -------------------------------------------------------------------------


def test_a_500_is_retried_with_backoff_and_each_attempt_stored(tmp_path):
    api = make_api(tmp_path, webhook_retry_delays=[0.05, 0.1, 0.1])
    recv = Receiver(fail_first=2)
    try:
        with api.client:
            hook = register(api, recv.url, events=["approval"])
            approved_session(api)
            (d,) = deliveries(api, hook["id"])
            assert (d["status"], d["attempts"], d["last_status_code"]) == ("queued", 1, 500)
            assert d["last_error"] == "HTTP 500: receiver is down" and d["next_attempt_at"]
            # a duplicate task before the retry is due is not sent (the claim
            # needs next_attempt_at reached); the scheduled retry is
            with api.db() as db:
                db.execute(update(WebhookDelivery).values(
                    next_attempt_at=utcnow() + timedelta(seconds=60)))
                db.commit()
            assert run_delivery(d["id"], settings=api.settings) == "not-claimed"
            with api.db() as db:
                db.execute(update(WebhookDelivery).values(next_attempt_at=utcnow()))
                db.commit()
            done = run_schedule(api, d["id"])
    finally:
        recv.close()
        api.app.state.engine.dispose()
    assert (done["status"], done["attempts"], done["last_status_code"]) == ("delivered", 3, 204)
    assert [a["status_code"] for a in done["log"]] == [500, 500, 204]
    assert [a["attempt"] for a in done["log"]] == [1, 2, 3]
    assert len(recv.requests) == 3
    assert len({r["headers"]["X-Fetchwise-Delivery"] for r in recv.requests}) == 1
    assert len({r["body"] for r in recv.requests}) == 1      # the same event each time
    assert all(verifies(hook["secret"], r) for r in recv.requests)


def test_after_the_last_attempt_it_is_failed_and_the_admin_retries_it(tmp_path):
    api = make_api(tmp_path, webhook_retry_delays=[0.05])
    recv = Receiver(fail_first=2)
    try:
        with api.client:
            site = make_site(api)
            hook = register(api, recv.url, events=["approval"])
            approved_session(api)
            (d,) = deliveries(api, hook["id"])
            done = run_schedule(api, d["id"])
            assert (done["status"], done["attempts"]) == ("failed", 2)
            assert [a["status_code"] for a in done["log"]] == [500, 500]

            admin = site["admin"]
            page = admin.get("/admin/webhooks")
            assert page.status_code == 200
            assert recv.url in page.text and 'data-status="failed"' in page.text
            assert "HTTP 500" in page.text and "receiver is down" in page.text
            assert f'action="/admin/webhooks/deliveries/{d["id"]}/retry"' in page.text
            # without the form's CSRF token nothing happens
            r = admin.form(f"/admin/webhooks/deliveries/{d['id']}/retry", {}, csrf=False)
            assert r.status_code == 403 and len(recv.requests) == 2
            r = admin.form(f"/admin/webhooks/deliveries/{d['id']}/retry", {})
            assert r.status_code == 303, r.text        # the attempt ran inline (immediate)
            assert len(recv.requests) == 3
            (d,) = deliveries(api, hook["id"])
            assert (d["status"], d["attempts"], d["last_status_code"]) == ("delivered", 3, 204)
            page = admin.get(r.headers["location"])
            assert 'data-status="delivered"' in page.text and "one more attempt" in page.text
            # a delivered one is not retried
            r = admin.form(f"/admin/webhooks/deliveries/{d['id']}/retry", {})
            assert r.status_code == 409 and len(recv.requests) == 3
            # the operator and the MES person do not see the page
            assert site["operator"].get("/admin/webhooks").status_code == 403
    finally:
        recv.close()
        api.app.state.engine.dispose()


def test_a_connection_refused_is_an_attempt_that_failed(tmp_path):
    api = make_api(tmp_path, webhook_retry_delays=[0.05])
    recv = Receiver()
    url = recv.url
    recv.close()                                      # nobody listens there now
    try:
        with api.client:
            hook = register(api, url, events=["approval"])
            approved_session(api)
            (d,) = deliveries(api, hook["id"])
            done = run_schedule(api, d["id"])
    finally:
        api.app.state.engine.dispose()
    assert (done["status"], done["attempts"], done["last_status_code"]) == ("failed", 2, None)
    assert done["last_error"].startswith("ConnectError")


# -- lost deliveries, claims -----------------------------------------------------------


def test_the_reaper_sweeps_deliveries_whose_task_was_lost(tmp_path):
    api = make_api(tmp_path, stale_s=0.2)
    recv = Receiver()
    try:
        with api.client:
            hook = register(api, recv.url, events=["approval"])
            with api.db() as db:   # emitted without a queue: the task is "lost"
                webhooks.emit(db=db, event="approval", event_id="approval-x",
                                        payload={"session": 1})
                db.commit()
            assert reap_once(api.settings) == {"requeued": [], "enqueued": []}  # not old yet
            assert recv.requests == []
            time.sleep(0.3)
            reap_once(api.settings)                  # the sweep enqueues it (inline here)
            assert len(recv.requests) == 1
            assert deliveries(api, hook["id"])[0]["status"] == "delivered"
            # a delivery whose worker died mid-send (its lease ran out) is sent again
            with api.db() as db:
                (stuck,) = webhooks.emit(db=db, event="approval", event_id="approval-y",
                                         payload={"session": 2})
                db.commit()
                assert webhooks.claim(db=db, delivery_id=stuck, settings=api.settings)
                assert webhooks.claim(db=db, delivery_id=stuck, settings=api.settings) is None
                db.execute(update(WebhookDelivery).where(WebhookDelivery.id == stuck)
                           .values(next_attempt_at=utcnow() - timedelta(seconds=1)))
                db.commit()
            reap_once(api.settings)
            assert len(recv.requests) == 2 and body_of(recv.requests[1])["session"] == 2
            with api.db() as db:
                row = db.get(WebhookDelivery, stuck)
                assert (row.status, row.attempts) == ("delivered", 2)
                # the dead worker's late outcome of attempt 1 is not recorded
                assert webhooks.record(db=db, delivery_id=stuck, attempt=1,
                                       settings=api.settings, status_code=500, error="x",
                                       ms=1) is None
    finally:
        recv.close()
        api.app.state.engine.dispose()


def test_a_revoked_tokens_webhook_gets_nothing(api, receiver):
    with api.db() as db:
        token, secret = auth_service.create_token(db=db, name="mes-2", role="mes")
        db.commit()
    hook = register(api, receiver.url, headers={"Authorization": f"Bearer {secret}"})
    assert hook["token"] == token.id
    with api.db() as db:
        auth_service.revoke_token(db=db, token_id=token.id)
        db.commit()
    approved_session(api)
    assert receiver.requests == []
    with api.db() as db:
        assert db.scalars(select(WebhookDelivery)).all() == []


# -- people in a browser -----------------------------------------------------------------


def test_people_register_only_as_admin_and_the_page_lists_every_webhook(tmp_path, receiver):
    api = make_api(tmp_path)
    try:
        with api.client:
            site = make_site(api)
            mia = site["mes"]
            mia.get("/")
            r = mia.client.post(f"{V}/webhooks", json={"url": receiver.url,
                                                       "events": ["approval"]},
                                headers={"X-CSRF-Token": mia.csrf})
            assert r.status_code == 403, r.text
            ana = site["admin"]
            ana.get("/")
            r = ana.client.post(f"{V}/webhooks", json={"url": receiver.url,
                                                       "events": ["approval"]},
                                headers={"X-CSRF-Token": ana.csrf})
            assert r.status_code == 201, r.text
            assert r.json()["token"] is None and r.json()["created_by"] == "user:ana"
            register(api, receiver.url + "/mes", events=["job.failed"])
            approved_session(api)
            page = ana.get("/admin/webhooks")
            assert page.status_code == 200
            assert page.text.count('data-testid="webhook-row"') == 2
            assert "(no token)" in page.text and "mes-1" in page.text
            assert page.text.count('data-testid="delivery-row"') == 1
            assert 'data-status="delivered"' in page.text and "HTTP 204" in page.text
            assert 'href="/admin/webhooks"' in page.text       # in the admin's navigation
    finally:
        api.app.state.engine.dispose()


# -- a real consumer -----------------------------------------------------------------------


def test_a_real_worker_delivers_and_retries_through_hueys_schedule(tmp_path, worker_processes):  # noqa: F811
    app_db = make_app_db(tmp_path, huey_immediate=False, webhook_retry_delays=[0.2])
    recv = Receiver(fail_first=1)
    try:
        with app_db.session() as db:
            _, secret = webhooks.register(db=db, principal=Principal(
                name="ana", role="admin", kind="user", id=None), url=recv.url,
                events=["approval"])
        with app_db.session() as db:
            (delivery_id,) = webhooks.emit(db=db, event="approval", event_id="approval-1",
                                           payload={"session": 1}, settings=app_db.settings)
        env = dict(app_db.env, FETCHWISE_WEBHOOK_RETRY_DELAYS="[0.2]")
        w = worker_processes(env)

        def delivered():
            with app_db.session() as db:
                return db.get(WebhookDelivery, delivery_id).status == "delivered"

        wait_for(delivered, 30, step=0.1, what="the delivery")
        assert w.proc.poll() is None
        with app_db.session() as db:
            row = db.get(WebhookDelivery, delivery_id)
            assert row.attempts == 2 and [a["status_code"] for a in row.log] == [500, 204]
        assert len(recv.requests) == 2 and all(verifies(secret, r) for r in recv.requests)
    finally:
        recv.close()
