"""Operations (app/ops.py): /metrics in Prometheus text format (jobs by status
from the job table, queue depth, job run seconds, request latency by route
template), who may read it, request ids (given, generated, on the job row),
and the JSON log lines of a real `fetchwise serve` and `fetchwise worker`
carrying the request's id and the job's."""

from __future__ import annotations

import json
import logging
import re
import sys
from datetime import timedelta

import httpx
import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy import func, select, update

from app.db import utcnow
from app.jobs.models import JOB_STATUSES, Job
from app.ops import JsonFormatter, TextFormatter, job_context, request_id_from
from app.worker.queue import get_tasks
from tests.live import Service

from .conftest import make_api, small_scenario
from .worker_fixtures import wait_for

V = "/api/v1"


def scrape(api, **kw) -> dict:
    r = api.get("/metrics", **kw)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/plain; version=0.0.4")
    return {f.name: f for f in text_string_to_metric_families(r.text)}


def samples(families: dict, name: str) -> list:
    return [s for f in families.values() for s in f.samples if s.name == name]


def post_session(api, **headers):
    r = api.post(f"{V}/sessions", json={"scenario": small_scenario(3, seed=len(headers))},
                 headers=headers)
    assert r.status_code == 201, r.text
    return r


# -- content -----------------------------------------------------------------


def test_jobs_by_status_and_queue_depth_match_the_job_table(queued_api):
    api = queued_api
    for _ in range(4):
        post_session(api)
    now = utcnow()
    with api.db() as db:   # as workers would have left them
        db.execute(update(Job).where(Job.id == 1).values(
            status="succeeded", started_at=now - timedelta(seconds=3), finished_at=now))
        db.execute(update(Job).where(Job.id == 2).values(
            status="failed", started_at=now - timedelta(seconds=40), finished_at=now))
        db.execute(update(Job).where(Job.id == 3).values(status="running", started_at=now))
        db.commit()
        table = dict(db.execute(select(Job.status, func.count()).group_by(Job.status)).all())
    m = scrape(api)
    jobs = {s.labels["status"]: s.value for s in samples(m, "fetchwise_jobs")}
    assert jobs == {s: float(table.get(s, 0)) for s in JOB_STATUSES}
    assert jobs["queued"] == 1 and jobs["succeeded"] == 1 and jobs["running"] == 1
    depth = samples(m, "fetchwise_queue_depth")[0].value
    assert depth == get_tasks(api.settings).huey.pending_count() == 4   # nobody consumes

    def bucket(status, le):
        return next(s.value for s in samples(m, "fetchwise_job_run_seconds_bucket")
                    if s.labels == {"status": status, "le": le})

    assert bucket("succeeded", "2.0") == 0 and bucket("succeeded", "5.0") == 1
    assert bucket("failed", "30.0") == 0 and bucket("failed", "60.0") == 1
    assert bucket("failed", "+Inf") == 1 and bucket("cancelled", "+Inf") == 0
    gsum = {s.labels["status"]: s.value for s in samples(m, "fetchwise_job_run_seconds_gsum")}
    assert gsum["succeeded"] == pytest.approx(3, abs=0.01)
    up = {s.labels["source"]: s.value for s in samples(m, "fetchwise_metrics_source_up")}
    assert up == {"database": 1.0, "queue": 1.0}


def test_job_seconds_cover_only_the_recent_window(tmp_path):
    api = make_api(tmp_path, immediate=False, metrics_job_window_s=60)
    with api.client:
        post_session(api)
        post_session(api)
        now = utcnow()
        with api.db() as db:
            for job_id, finished in ((1, now - timedelta(seconds=120)), (2, now)):
                db.execute(update(Job).where(Job.id == job_id).values(
                    status="succeeded", started_at=finished - timedelta(seconds=1),
                    finished_at=finished))
            db.commit()
        m = scrape(api)
    count = {s.labels["status"]: s.value for s in samples(m, "fetchwise_job_run_seconds_gcount")}
    assert count["succeeded"] == 1     # the job of two minutes ago has left the 60 s window
    assert samples(m, "fetchwise_job_run_window_seconds")[0].value == 60
    api.app.state.engine.dispose()


def test_request_latency_is_by_route_template_never_the_raw_path(api):
    sid = post_session(api).json()["id"]
    assert api.get(f"{V}/sessions/{sid}").status_code == 200
    assert api.get(f"{V}/sessions/{sid}/revisions/0/review").status_code == 200
    assert api.get(f"{V}/no/such/route/{sid}").status_code == 404
    m = scrape(api)
    counts = samples(m, "fetchwise_http_request_duration_seconds_count")
    by = {(s.labels["route"], s.labels["method"], s.labels["status"]): s.value for s in counts}
    assert by[(f"{V}/sessions", "POST", "2xx")] == 1
    assert by[(f"{V}/sessions/{{session_id}}", "GET", "2xx")] == 1
    assert by[(f"{V}/sessions/{{session_id}}/revisions/{{number}}/review", "GET", "2xx")] == 1
    assert by[("<unmatched>", "GET", "4xx")] == 1
    for s in samples(m, "fetchwise_http_request_duration_seconds_bucket") + counts:
        assert not re.search(r"/\d", s.labels["route"]), s.labels   # no raw ids
    assert all(set(s.labels) == {"route", "method", "status"} for s in counts)


# -- who may read it ---------------------------------------------------------


def test_metrics_need_the_scrape_token_or_an_admin(tmp_path):
    api = make_api(tmp_path, metrics_token="scrape-secret-1")
    with api.client:
        assert api.client.get("/metrics").status_code == 401
        ok = api.client.get("/metrics", headers={"Authorization": "Bearer scrape-secret-1"})
        assert ok.status_code == 200 and "fetchwise_jobs" in ok.text
        bad = api.client.get("/metrics", headers={"Authorization": "Bearer scrape-secret-2"})
        assert bad.status_code == 401
        assert api.get("/metrics", role="mes").status_code == 403
        assert api.get("/metrics", role="operator").status_code == 403
        assert api.get("/metrics", role="admin").status_code == 200
        # with a scrape token set, loopback is no exception
        local = TestClient(api.app, client=("127.0.0.1", 40000))
        assert local.get("/metrics").status_code == 401
    api.app.state.engine.dispose()


def test_without_a_scrape_token_only_a_direct_loopback_client_reads_them_freely(api):
    assert api.client.get("/metrics").status_code == 401          # "testclient": not loopback
    for host in ("127.0.0.1", "::1"):
        local = TestClient(api.app, client=(host, 40000))
        assert local.get("/metrics").status_code == 200, host
    local = TestClient(api.app, client=("127.0.0.1", 40000))
    # a reverse proxy on the same machine forwards from loopback: not free
    for h in ({"X-Forwarded-For": "203.0.113.9"}, {"Forwarded": "for=203.0.113.9"}):
        assert local.get("/metrics", headers=h).status_code == 401
    remote = TestClient(api.app, client=("10.1.2.3", 40000))
    assert remote.get("/metrics").status_code == 401


# -- request ids -------------------------------------------------------------


def test_request_id_given_or_generated_comes_back(api):
    r = api.client.get("/healthz", headers={"X-Request-ID": "mes-4711.a_b-C"})
    assert r.headers["x-request-id"] == "mes-4711.a_b-C"
    generated = {api.client.get("/healthz").headers["x-request-id"] for _ in range(2)}
    assert len(generated) == 2 and all(re.fullmatch(r"[0-9a-f]{32}", g) for g in generated)
    for insane in ("x" * 65, "has space", "semi;colon", "ünï"):
        got = api.client.get("/healthz", headers={"X-Request-ID": insane.encode("utf-8")}
                             ).headers["x-request-id"]
        assert got != insane and re.fullmatch(r"[0-9a-f]{32}", got), insane
    assert request_id_from("x" * 64) == "x" * 64
    # errors carry it too: a 401, a 404 and the body limit's 413
    assert api.client.get(f"{V}/sessions", headers={"X-Request-ID": "r401"}
                          ).headers["x-request-id"] == "r401"
    assert api.get("/nope", headers={"X-Request-ID": "r404"}).headers["x-request-id"] == "r404"
    big = api.post(f"{V}/sessions", content=b"x" * ((1 << 20) + 1),
                   headers={"X-Request-ID": "r413", "Content-Type": "application/json"})
    assert big.status_code == 413 and big.headers["x-request-id"] == "r413"


def test_the_job_row_keeps_the_request_id(queued_api):
    api = queued_api
    r = post_session(api, **{"X-Request-ID": "order-4711"})
    sid = r.json()["id"]
    rev = api.post(f"{V}/sessions/{sid}/revisions",
                   json={"base": 0, "inputs": [{"kind": "x3", "goal": "g1"}]})
    assert rev.status_code == 201, rev.text
    rid = rev.headers["x-request-id"]
    with api.db() as db:
        got = db.execute(select(Job.revision, Job.request_id).where(Job.session_id == sid)
                         .order_by(Job.id)).all()
    assert [tuple(g) for g in got] == [(0, "order-4711"), (1, rid)]


# -- log lines ---------------------------------------------------------------


def _record(msg="hello %s", args=("world",), exc=False, name="fetchwise.test"):
    exc_info = None
    if exc:
        try:
            raise ValueError("boom")
        except ValueError:
            exc_info = sys.exc_info()
    return logging.LogRecord(name, logging.WARNING, __file__, 1, msg, args, exc_info)


def test_json_log_lines_parse_with_request_and_job_ids():
    plain = json.loads(JsonFormatter().format(_record()))
    assert plain["message"] == "hello world" and plain["level"] == "WARNING"
    assert plain["logger"] == "fetchwise.test" and "request_id" not in plain
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z", plain["ts"])
    with job_context(42, "req-9"):
        line = JsonFormatter().format(_record(exc=True))
        text = TextFormatter().format(_record(exc=True))
    d = json.loads(line)
    assert "\n" not in line and d["request_id"] == "req-9" and d["job_id"] == 42
    assert "ValueError: boom" in d["exc"] and "Traceback" in d["exc"]
    assert text.splitlines()[0].endswith("[request=req-9 job=42]") and "ValueError" in text
    access = _record('%s - "%s %s HTTP/%s" %d', ("127.0.0.1:5", "GET", "/healthz", "1.1", 200),
                     name="uvicorn.access")
    a = json.loads(JsonFormatter().format(access))
    assert (a["method"], a["path"], a["status"]) == ("GET", "/healthz", 200)


def json_lines(text: str) -> list[dict]:
    lines = [x for x in text.splitlines() if x.strip()]
    return [json.loads(x) for x in lines]   # every line is one JSON object


def test_serve_and_worker_log_json_lines_with_the_request_id(tmp_path):
    svc = Service(tmp_path)
    svc.env["FETCHWISE_LOG_FORMAT"] = "json"
    try:
        svc.start()
        with svc.client("mes") as c:
            r = c.post("/sessions", json={"scenario": small_scenario(3, seed=5)},
                       headers={"X-Request-ID": "e2e-req-1"})
            assert r.status_code == 201 and r.headers["x-request-id"] == "e2e-req-1"
            sid = r.json()["id"]
            job = wait_for(lambda: (j := c.get(f"/sessions/{sid}/revisions/0").json()["job"])
                           and j["status"] == "succeeded" and j, 30, step=0.1,
                           what="the job planned")
            # loopback, no FETCHWISE_METRICS_TOKEN: the scrape needs no credentials
            m = httpx.get(svc.url + "/metrics", timeout=5)
            assert m.status_code == 200
            fam = {f.name: f for f in text_string_to_metric_families(m.text)}
            jobs = {s.labels["status"]: s.value for s in fam["fetchwise_jobs"].samples}
            assert jobs["succeeded"] == 1
        app_lines = json_lines(svc.log("app"))
        access = [x for x in app_lines if x["logger"] == "uvicorn.access"
                  and x.get("request_id") == "e2e-req-1"]
        assert access and access[0]["method"] == "POST" and access[0]["status"] == 201
        wait_for(lambda: any(x.get("job_id") == job["id"] for x in json_lines(svc.log("worker"))),
                 10, what="the worker's line of the job")
        worker = [x for x in json_lines(svc.log("worker")) if x.get("job_id") == job["id"]]
        assert worker and all(x["request_id"] == "e2e-req-1" for x in worker), worker
    finally:
        svc.close()
