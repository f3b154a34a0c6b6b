"""End to end: a real ``fetchwise serve`` (uvicorn on loopback) and a real
``fetchwise worker`` consumer, each test on its own temporary data dir
(SQLite database and queue, the defaults), spoken to over HTTP with httpx.

* the MES flow: post, follow the job's live event stream, the review equals
  ``fetchwise review --json`` of the same scenario, an operator approves
  plan 2, the MES finds the approval (its cost and person goals are plan 2's);
* a restart (SIGTERM both, start again on the same data dir) loses nothing
  and the restarted service plans a new revision;
* a job queued while no worker runs is planned once one starts (attempts 1).
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import httpx
import pytest

from planner.presets import random_document
from tests.live import FETCHWISE, ROOT, Service

from .worker_fixtures import wait_for

# plans in about a second (its progress is observable) with 3 diverse plans;
# plan 2 leaves a goal to the person
SCENARIO = random_document(7, 2, samples=300, window_minutes=(10, 25))
# a second, quicker session for the restart test
SMALL = random_document(6, 0, samples=200, window_minutes=(10, 25))


@pytest.fixture
def service(tmp_path):
    svc = Service(tmp_path)
    try:
        yield svc
    finally:
        svc.close()


def planned_review(c: httpx.Client, sid: int, n: int, timeout: float = 20) -> dict:
    def ready():
        r = c.get(f"/sessions/{sid}/revisions/{n}/review")
        assert r.status_code in (200, 202), r.text
        return r.json() if r.status_code == 200 else None

    return wait_for(ready, timeout, what=f"the review of session {sid} revision {n}", step=0.1)


def follow_events(c: httpx.Client, job_id: int, timeout: float = 20) -> list[tuple[str, dict]]:
    """The job's SSE stream, live, until it ends: [(event name, JOB)]."""
    events: list[tuple[str, dict]] = []
    deadline = time.monotonic() + timeout
    with c.stream("GET", f"/jobs/{job_id}/events", timeout=10) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        name = None
        for line in r.iter_lines():
            assert time.monotonic() < deadline, f"the stream did not end in {timeout} s: {events}"
            if line.startswith("event:"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("data:"):
                events.append((name, json.loads(line.split(":", 1)[1])))
                name = None
    return events


def cli_review(tmp: Path, scenario: dict) -> dict:
    path = tmp / "scenario.json"
    path.write_text(json.dumps(scenario))
    r = subprocess.run([FETCHWISE, "review", str(path), "--json"], capture_output=True,
                       text=True, timeout=60, cwd=str(ROOT))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def comparable(review: dict) -> dict:
    """What must agree between the service and the command line (no timings)."""
    return {"status": review["status"],
            "best": review["best"] and review["best"]["cost"],
            "best_skipped": review["best"] and review["best"]["skipped"],
            "diverse": [d["cost"] for d in review["diverse"]],
            "diverse_skipped": [d["skipped"] for d in review["diverse"]],
            "sensitivity": [(row["goal"], row["cost"]) for row in review["sensitivity"]["rows"]]}


def assert_same_review(service: dict, cli: dict) -> None:
    got, want = comparable(service), comparable(cli)
    costs = ("best", "diverse", "sensitivity")
    assert {k: v for k, v in got.items() if k not in costs} == \
        {k: v for k, v in want.items() if k not in costs}
    assert got["best"] == pytest.approx(want["best"], rel=1e-9)
    assert got["diverse"] == pytest.approx(want["diverse"], rel=1e-9)
    assert [g for g, _ in got["sensitivity"]] == [g for g, _ in want["sensitivity"]]
    assert [c for _, c in got["sensitivity"]] == \
        pytest.approx([c for _, c in want["sensitivity"]], rel=1e-9)


def test_mes_flow_over_http(service, tmp_path):
    service.start_app()
    service.start_worker()
    mes, op = service.client("mes"), service.client("operator")
    with mes, op:
        # the case study by name
        r = mes.post("/sessions", json={"preset": "case-mixed"})
        assert r.status_code == 201, r.text
        assert r.headers["location"].endswith(f"/sessions/{r.json()['id']}")

        t0 = time.monotonic()
        r = mes.post("/sessions", json={"scenario": SCENARIO, "title": "e2e"})
        assert r.status_code == 201, r.text
        session = r.json()
        sid = session["id"]
        assert session["current_revision"] == 0 and session["created_by"] == "token:e2e-mes"
        job = mes.get(f"/sessions/{sid}/revisions/0").json()["job"]
        assert job is not None and job["session"] == sid and job["revision"] == 0

        events = follow_events(mes, job["id"])
        names = [n for n, _ in events]
        assert names[-1] == "done" and set(names[:-1]) <= {"progress"}, names
        first = events[0][1]
        if first["status"] in ("queued", "running"):  # connected before it finished
            assert "progress" in names[:-1]
            # seen live: the job running, with its search's progress
            assert any(d["status"] == "running" and d["progress"] for n, d in events[:-1])
        done = events[-1][1]
        assert done["status"] == "succeeded" and done["attempts"] == 1
        assert done == mes.get(f"/jobs/{job['id']}").json()
        stream_s = time.monotonic() - t0

        review = mes.get(f"/sessions/{sid}/revisions/0/review")
        assert review.status_code == 200
        review = review.json()
        assert review["revision"] == 0
        cli = cli_review(tmp_path, SCENARIO)
        assert_same_review(review, cli)
        assert len(review["diverse"]) >= 2

        since = session["created_at"]
        assert mes.get(f"/sessions/{sid}/approval").status_code == 404
        assert mes.post(f"/sessions/{sid}/approve",
                        json={"revision": 0, "choice": 2}).status_code == 403
        r = op.post(f"/sessions/{sid}/approve", json={"revision": 0, "choice": 2})
        assert r.status_code == 201, r.text
        approval = mes.get(f"/sessions/{sid}/approval")
        assert approval.status_code == 200
        approval = approval.json()
        assert approval == r.json()
        polled = mes.get("/approvals", params={"since": since})
        assert polled.status_code == 200
        mine = [a for a in polled.json() if a["session"] == sid]
        assert mine == [approval]
        later = mes.get("/approvals", params={"since": approval["approved_at"]})
        assert later.status_code == 200 and approval not in later.json()
        plan2 = review["diverse"][1]
        assert (approval["revision"], approval["choice"]) == (0, 2)
        assert approval["plan"]["cost"] == pytest.approx(plan2["cost"], rel=1e-12)
        goals = {g["id"] if "id" in g else g["goal"] for g in approval["person_goals"]}
        assert plan2["skipped"] and goals == set(plan2["skipped"])
        assert approval["approved_by"] == "token:e2e-operator"
        assert mes.get(f"/sessions/{sid}").json()["status"] == "approved"
    print(f"post -> done event {stream_s:.2f} s; events "
          f"{[(n, d['status'], (d['progress'] or {}).get('phase')) for n, d in events]}")


def snapshot(c: httpx.Client, sids: list[int]) -> dict:
    """Every GET of the sessions, their revisions, reviews, jobs and approvals."""
    out: dict[str, object] = {}

    def get(path: str, **params) -> object:
        r = c.get(path, params=params or None)
        out[path + (f"?{params}" if params else "")] = (r.status_code, r.json())
        return r.json()

    get("/sessions")
    get("/approvals", since="2000-01-01T00:00:00Z")
    for sid in sids:
        get(f"/sessions/{sid}")
        revisions = get(f"/sessions/{sid}/revisions")
        for rev in revisions:
            n = rev["number"]
            get(f"/sessions/{sid}/revisions/{n}")
            get(f"/sessions/{sid}/scenario", revision=n)
            review = get(f"/sessions/{sid}/revisions/{n}/review")
            for k in range(1, len(review["diverse"]) + 1):
                get(f"/sessions/{sid}/revisions/{n}/plans/{k}/task-plan")
            get(f"/jobs/{rev['job']['id']}")
        get(f"/sessions/{sid}/approval")
    return out


def test_restart_loses_nothing(service):
    service.start_app()
    service.start_worker()
    with service.client("operator") as op:
        a = op.post("/sessions", json={"scenario": SCENARIO}).json()["id"]
        b = op.post("/sessions", json={"scenario": SMALL}).json()["id"]
        planned_review(op, a, 0)
        goal = SCENARIO["goals"][0]
        x1 = {"kind": "x1", "goal": goal["id"], "t_max": goal["t_max"] + 300}
        r = op.post(f"/sessions/{a}/revisions", json={"base": 0, "inputs": [x1]})
        assert r.status_code == 201, r.text
        assert r.json()["number"] == 1 and r.json()["inputs"] == [x1]
        planned_review(op, a, 1)
        assert op.post(f"/sessions/{a}/approve",
                       json={"revision": 1, "choice": 1}).status_code == 201
        planned_review(op, b, 0)
        before = snapshot(op, [a, b])
    assert before[f"/sessions/{a}"][1]["status"] == "approved"
    assert before[f"/sessions/{b}"][1]["status"] in ("ready", "infeasible")
    assert before[f"/sessions/{a}/approval"][0] == 200
    assert before[f"/sessions/{b}/approval"][0] == 404

    t0 = time.monotonic()
    assert service.stop("worker") is not None, service.log("worker")
    assert service.stop("app") is not None, service.log("app")
    stop_s = time.monotonic() - t0
    service.start_app()
    service.start_worker()
    with service.client("operator") as op:
        after = snapshot(op, [a, b])
        assert after == before
        # the restarted service plans a new revision
        goal = SMALL["goals"][1]
        x1 = {"kind": "x1", "goal": goal["id"], "t_max": goal["t_max"] + 300}
        r = op.post(f"/sessions/{b}/revisions", json={"base": 0, "inputs": [x1]})
        assert r.status_code == 201, r.text
        review = planned_review(op, b, 1)
        assert review["revision"] == 1
        job = op.get(f"/sessions/{b}/revisions/1").json()["job"]
        assert job["status"] == "succeeded" and job["attempts"] == 1
    print(f"both stopped by SIGTERM in {stop_s:.2f} s")


def test_a_job_queued_without_a_worker_is_planned_when_one_starts(service):
    service.start_app()
    with service.client("operator") as op:
        sid = op.post("/sessions", json={"scenario": SMALL}).json()["id"]
        time.sleep(1.0)  # nobody consumes the queue
        r = op.get(f"/sessions/{sid}/revisions/0/review")
        assert r.status_code == 202, r.text
        job = r.json()["job"]
        assert job["status"] == "queued" and job["attempts"] == 0
        assert op.get(f"/sessions/{sid}").json()["status"] == "planning"

        service.start_worker()
        review = planned_review(op, sid, 0)
        assert review["revision"] == 0 and review["status"] in ("optimal", "feasible")
        job = op.get(f"/jobs/{job['id']}").json()
        assert job["status"] == "succeeded" and job["attempts"] == 1
        assert op.get(f"/sessions/{sid}").json()["status"] in ("ready", "infeasible")
