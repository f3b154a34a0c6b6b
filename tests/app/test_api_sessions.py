"""Sessions, revisions, reviews, task plans, approvals and jobs through the API."""

from __future__ import annotations

import asyncio
import json
from datetime import datetime, timezone

import httpx
import pytest
from sqlalchemy import func, select, update

from app.auth.models import Audit
from app.jobs.models import Job
from app.sessions.models import Approval, PlanningSession, ReviewDoc, Revision
from planner import presets

from .conftest import small_scenario

V = "/api/v1"


def count(api, model) -> int:
    with api.db() as db:
        return db.scalar(select(func.count()).select_from(model))


def make(api, body=None, role="admin", **kw):
    r = api.post(f"{V}/sessions", role=role, json=body or {"scenario": small_scenario()}, **kw)
    assert r.status_code == 201, r.text
    return r


def test_create_by_scenario_plans_revision_0(api):
    r = make(api, {"scenario": small_scenario(), "title": "<b>night & day</b>"})
    sid = r.json()["id"]
    assert r.headers["location"] == f"{V}/sessions/{sid}"
    s = api.get(f"{V}/sessions/{sid}").json()
    assert s["title"] == "<b>night & day</b>"  # stored as given
    assert s["status"] == "ready" and s["current_revision"] == 0 and s["approved"] is False
    assert set(s) >= {"id", "title", "status", "current_revision", "created_at", "created_by",
                      "updated_at", "approved"}
    review = api.get(f"{V}/sessions/{sid}/revisions/0/review")
    assert review.status_code == 200
    assert set(review.json()) >= {"status", "best", "diverse", "band_size", "diversity", "stats",
                                  "infeasibility", "diffs", "sensitivity", "skipped",
                                  "elapsed_s", "revision"}
    rev = api.get(f"{V}/sessions/{sid}/revisions/0").json()
    assert rev["job"]["status"] == "succeeded" and rev["result"]["plans"] >= 1
    with api.db() as db:
        assert db.scalar(select(Audit.action).where(Audit.session_id == sid)) == "session.create"


def test_create_by_preset_and_by_workcell_store_the_resolved_scenario(queued_api):
    api = queued_api
    r = make(api, {"preset": "case-mixed"})
    scen = api.get(f"{V}/sessions/{r.json()['id']}/scenario").json()
    assert scen == presets.load_preset("case-mixed").model_dump(mode="json")
    cell = {"name": "line 1", **presets.workcell(),
            "items": presets.preset_document("case-loose")["items"]}
    w = api.post(f"{V}/workcells", role="mes", json=cell)
    assert w.status_code == 201, w.text
    wid = w.json()["id"]
    assert api.get(f"{V}/workcells/{wid}").json()["locations"] == presets.workcell()["locations"]
    assert [c["id"] for c in api.get(f"{V}/workcells").json()] == [wid]
    goals = presets.preset_document("case-loose")["goals"]
    s = make(api, {"workcell": wid, "goals": goals, "constraints": {"must_attempt": ["g1"]}},
             role="mes")
    sc = api.get(f"{V}/sessions/{s.json()['id']}/scenario?revision=0").json()
    assert sc["constraints"]["must_attempt"] == ["g1"] and len(sc["goals"]) == len(goals)
    assert sc["locations"] == api.get(f"{V}/workcells/{wid}").json()["locations"]
    assert api.get(f"{V}/sessions/{s.json()['id']}/scenario?revision=5").status_code == 404


def test_invalid_workcell_names_its_problems(api):
    cell = {"name": "bad", **presets.workcell(),
            "items": presets.preset_document("case-loose")["items"]}
    cell["items"] = [dict(cell["items"][0], location="NOWHERE")] + cell["items"][1:]
    r = api.post(f"{V}/workcells", role="mes", json=cell)
    assert r.status_code == 422
    assert any(e["loc"].startswith("items[0]") for e in r.json()["errors"]), r.json()
    assert count(api, Audit) == 0


def test_invalid_scenario_is_422_naming_every_problem_and_stores_nothing(api):
    doc = small_scenario()
    doc["goals"][2]["t_max"] = doc["goals"][2]["t_min"] - 100
    doc["goals"][0]["importance"] = "much"
    r = api.post(f"{V}/sessions", json={"scenario": doc})
    assert r.status_code == 422
    assert r.headers["content-type"].startswith("application/problem+json")
    locs = {e["loc"] for e in r.json()["errors"]}
    assert "scenario.goals[2].t_max" in locs and "scenario.goals[0].importance" in locs, locs
    # the same paths as the command line's messages
    from planner.scenario import ScenarioError, parse_scenario

    with pytest.raises(ScenarioError) as e:
        parse_scenario(doc)
    assert {f"scenario.{p.path}" for p in e.value.problems} == locs
    assert count(api, PlanningSession) == count(api, Revision) == count(api, Job) == 0
    for body in ({}, {"preset": "case-mixed", "scenario": doc}, {"preset": "nope"},
                 {"workcell": 99}, {"preset": "case-mixed", "goals": []}):
        r = api.post(f"{V}/sessions", json=body)
        assert r.status_code == 422, (body, r.text)
        assert r.json()["errors"]
    assert count(api, PlanningSession) == 0


def test_idempotency_key(queued_api):
    api = queued_api
    body = {"preset": "case-loose"}
    a = make(api, body, headers={"Idempotency-Key": "k-1"})
    b = api.post(f"{V}/sessions", json=body, headers={"Idempotency-Key": "k-1"})
    assert b.status_code == 200 and b.json()["id"] == a.json()["id"]
    c = api.post(f"{V}/sessions", json={"preset": "case-tight"}, headers={"Idempotency-Key": "k-1"})
    assert c.status_code == 422 and c.json()["errors"][0]["loc"] == "header.Idempotency-Key"
    assert count(api, PlanningSession) == 1 and count(api, Job) == 1


def test_list_sessions_with_status_limit_cursor(queued_api):
    api = queued_api
    ids = [make(api, {"preset": "case-loose"}).json()["id"] for _ in range(5)]
    with api.db() as db:
        db.execute(update(PlanningSession).where(PlanningSession.id == ids[1]).values(status="ready"))
        db.commit()
    seen, cursor = [], None
    while True:
        page = api.get(f"{V}/sessions?limit=2" + (f"&cursor={cursor}" if cursor else "")).json()
        seen += [s["id"] for s in page["items"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert seen == ids[::-1]
    assert [s["id"] for s in api.get(f"{V}/sessions?status=ready").json()["items"]] == [ids[1]]
    assert api.get(f"{V}/sessions?cursor=abc").status_code == 422


def revise(api, sid, body, role="operator"):
    return api.post(f"{V}/sessions/{sid}/revisions", role=role, json=body)


def test_the_four_inputs_undo_and_revert(api):
    doc = presets.preset_document("case-mixed")
    doc["simulation"] = dict(doc.get("simulation", {}), samples=100)
    sid = make(api, {"scenario": doc}).json()["id"]
    g = [x["id"] for x in doc["goals"]]
    t_max = doc["goals"][3]["t_max"]
    steps = [
        ({"base": 0, "inputs": [{"kind": "x1", "goal": g[3], "t_max": t_max + 120}],
          "note": "late is fine"}, lambda s: s["goals"][3]["t_max"] == t_max + 120),
        ({"base": 1, "inputs": [{"kind": "x2", "goal": g[2]}]},
         lambda s: g[2] in s["constraints"]["must_attempt"]),
        ({"base": 2, "inputs": [{"kind": "x3", "goal": g[5]}]},
         lambda s: g[5] in s["constraints"]["must_skip"]),
        ({"base": 3, "inputs": [{"kind": "x4", "goal": g[2], "min_success": 0.9}]},
         lambda s: s["goals"][2]["min_success"] == 0.9),
    ]
    for body, check in steps:
        r = revise(api, sid, body)
        assert r.status_code == 201, r.text
        n = r.json()["number"]
        assert n == body["base"] + 1 and r.json()["inputs"] == body["inputs"]
        assert check(api.get(f"{V}/sessions/{sid}/scenario?revision={n}").json())
        assert api.get(f"{V}/sessions/{sid}/revisions/{n}/review").status_code == 200
    assert api.get(f"{V}/sessions/{sid}/revisions/1").json()["note"] == "late is fine"
    u = revise(api, sid, {"base": 4, "undo": True})
    assert u.status_code == 201 and u.json()["undo_of"] == 4
    scen = lambda n: api.get(f"{V}/sessions/{sid}/scenario?revision={n}").json()  # noqa: E731
    assert scen(5) == scen(3)
    b = revise(api, sid, {"base": 5, "revert_to": 0})
    assert b.status_code == 201 and b.json()["revert_to"] == 0 and scen(6) == scen(0)
    # a revision planned before reuses the stored result: the same review
    assert api.get(f"{V}/sessions/{sid}/revisions/6/review").json()["best"] == \
        api.get(f"{V}/sessions/{sid}/revisions/0/review").json()["best"]
    revs = api.get(f"{V}/sessions/{sid}/revisions").json()
    assert [r["number"] for r in revs] == list(range(7))
    assert [r["parent"] for r in revs] == [None, 0, 1, 2, 3, 4, 5]


def test_revision_errors(queued_api):
    api = queued_api
    sid = make(api, {"scenario": small_scenario()}).json()["id"]
    stale = revise(api, sid, {"base": 3, "undo": True})
    assert stale.status_code == 409 and stale.json()["current_revision"] == 0
    assert "current revision is 0" in stale.json()["detail"]
    bad = revise(api, sid, {"base": 0, "inputs": [{"kind": "x1", "goal": "zz", "t_max": 10}]})
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"].startswith("inputs[0]")
    bad = revise(api, sid, {"base": 0, "inputs": [{"kind": "x9", "goal": "g1"}]})
    assert bad.status_code == 422
    assert revise(api, sid, {"base": 0, "undo": True}).status_code == 422  # nothing to undo
    assert revise(api, sid, {"base": 0, "revert_to": 7}).json()["errors"][0]["loc"] == "revert_to"
    assert revise(api, sid, {"base": 0}).status_code == 422
    assert revise(api, sid, {"base": 0, "undo": True, "revert_to": 0}).status_code == 422
    assert count(api, Revision) == 1 and count(api, Job) == 1
    assert revise(api, 4242, {"base": 0, "undo": True}).status_code == 404
    assert api.get(f"{V}/sessions/{sid}/revisions/9").status_code == 404


def test_two_concurrent_revisions_on_one_base(queued_api):
    api = queued_api
    sid = make(api, {"scenario": small_scenario()}).json()["id"]

    async def both():
        transport = httpx.ASGITransport(app=api.app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            bodies = [{"base": 0, "inputs": [{"kind": "x2", "goal": "g1"}]},
                      {"base": 0, "inputs": [{"kind": "x3", "goal": "g2"}]}]
            return await asyncio.gather(*[
                c.post(f"{V}/sessions/{sid}/revisions", json=b, headers=api.h("operator"))
                for b in bodies])

    rs = asyncio.run(both())
    assert sorted(r.status_code for r in rs) == [201, 409], [r.text for r in rs]
    loser = next(r for r in rs if r.status_code == 409)
    assert loser.json()["current_revision"] == 1
    assert api.get(f"{V}/sessions/{sid}").json()["current_revision"] == 1
    with api.db() as db:
        assert db.scalar(select(func.count()).select_from(Revision)
                         .where(Revision.session_id == sid)) == 2
        assert db.scalar(select(func.count()).select_from(Job)) == 2


def test_review_202_while_planning_and_409_when_failed(queued_api):
    api = queued_api
    sid = make(api).json()["id"]
    r = api.get(f"{V}/sessions/{sid}/revisions/0/review")
    assert r.status_code == 202 and r.json()["job"]["status"] == "queued"
    assert api.get(f"{V}/sessions/{sid}/revisions/0/plans/1/task-plan").status_code == 202
    a = api.post(f"{V}/sessions/{sid}/approve", role="operator", json={"revision": 0, "choice": 1})
    assert a.status_code == 409 and "not planned" in a.json()["detail"]
    job = r.json()["job"]["id"]
    with api.db() as db:
        db.execute(update(Job).where(Job.id == job).values(status="failed", error="boom"))
        db.commit()
    r = api.get(f"{V}/sessions/{sid}/revisions/0/review")
    assert r.status_code == 409 and r.json()["job"]["status"] == "failed"


def test_jobs_cancel_retry_and_events(queued_api):
    api = queued_api
    sid = make(api).json()["id"]
    job = api.get(f"{V}/sessions/{sid}/revisions/0").json()["job"]
    got = api.get(f"{V}/jobs/{job['id']}").json()
    assert set(got) == {"id", "session", "revision", "status", "attempts", "progress", "error",
                        "created_at", "started_at", "finished_at", "heartbeat_at"}
    assert api.get(f"{V}/jobs/999").status_code == 404
    c = api.post(f"{V}/jobs/{job['id']}/cancel", role="operator")
    assert c.status_code == 202 and c.json()["status"] == "cancelled"
    assert api.get(f"{V}/sessions/{sid}/revisions/0/review").status_code == 409
    with api.client.stream("GET", f"{V}/jobs/{job['id']}/events", headers=api.h("mes")) as s:
        assert s.headers["content-type"].startswith("text/event-stream")
        text = "".join(s.iter_text())
    events = [line.split(":", 1)[1].strip() for line in text.splitlines()
              if line.startswith("event:")]
    assert events[-1] == "done" and set(events[:-1]) <= {"progress"}
    data = [line.split(":", 1)[1].strip() for line in text.splitlines()
            if line.startswith("data:")]
    assert json.loads(data[-1])["status"] == "cancelled"
    r = api.post(f"{V}/jobs/{job['id']}/retry", role="operator")
    assert r.status_code == 202 and r.json()["status"] == "queued"
    assert api.post(f"{V}/jobs/{job['id']}/retry", role="operator").status_code == 409
    with api.db() as db:
        actions = list(db.scalars(select(Audit.action).order_by(Audit.id)))
    assert actions == ["session.create", "job.cancel", "job.retry"]


def test_approve_and_read_the_approval(api):
    sid = make(api).json()["id"]
    assert api.get(f"{V}/sessions/{sid}/approval").status_code == 404
    review = api.get(f"{V}/sessions/{sid}/revisions/0/review").json()
    tp = api.get(f"{V}/sessions/{sid}/revisions/0/plans/1/task-plan")
    assert tp.status_code == 200 and tp.json() == review["task_plans"][0]
    assert api.get(f"{V}/sessions/{sid}/revisions/0/plans/99/task-plan").status_code == 404
    before = datetime.now(timezone.utc).isoformat()
    body = {"revision": 0, "choice": 1}
    assert api.post(f"{V}/sessions/{sid}/approve", role="mes", json=body).status_code == 403
    assert api.post(f"{V}/sessions/{sid}/approve", role="operator",
                    json={"revision": 0, "choice": 42}).status_code == 422
    assert api.post(f"{V}/sessions/{sid}/approve", role="operator",
                    json={"revision": 3, "choice": 1}).status_code == 409
    a = api.post(f"{V}/sessions/{sid}/approve", role="operator", json=body)
    assert a.status_code == 201, a.text
    doc = a.json()
    assert set(doc) >= {"session", "revision", "choice", "plan", "task_plan", "person_goals",
                        "source", "approved_by", "approved_at"}
    assert doc["plan"] == review["diverse"][0] and doc["task_plan"] == review["task_plans"][0]
    assert doc["approved_by"] == "token:operator-1" and doc["source"]["revision"] == 0
    assert sorted(g["goal"] for g in doc["person_goals"]) == sorted(review["diverse"][0]["skipped"])
    assert api.get(f"{V}/sessions/{sid}/approval", role="mes").json() == doc
    assert api.get(f"{V}/sessions/{sid}").json()["status"] == "approved"
    assert api.post(f"{V}/sessions/{sid}/approve", role="operator", json=body).status_code == 409
    r = revise(api, sid, {"base": 0, "inputs": [{"kind": "x2", "goal": "g1"}]})
    assert r.status_code == 409
    got = api.get(f"{V}/approvals", params={"since": before}, role="mes").json()
    assert [x["session"] for x in got] == [sid]
    assert api.get(f"{V}/approvals", params={"since": doc["approved_at"]}).json() == []
    assert api.get(f"{V}/approvals?since=yesterday").status_code == 422
    assert count(api, Approval) == 1


def test_a_422_of_the_request_names_the_field_and_the_value(queued_api):
    """Like the command line's messages: the field's path and what was sent
    (a long value cut short); a missing field has no value to show."""
    api = queued_api
    sid = make(api).json()["id"]
    r = api.get(f"{V}/sessions?limit=0")
    assert r.status_code == 422
    (e,) = r.json()["errors"]
    assert e["loc"] == "query.limit" and e["msg"].endswith("(got \"0\")"), e  # as sent: text
    r = api.get(f"{V}/sessions", params={"limit": "many<b>"})
    (e,) = r.json()["errors"]
    assert e["loc"] == "query.limit" and e["msg"].endswith('(got "many<b>")'), e
    r = api.post(f"{V}/sessions/{sid}/approve", role="operator", json={"revision": 0, "choice": "x"})
    assert r.status_code == 422
    (e,) = r.json()["errors"]
    assert e["loc"] == "choice" and e["msg"].endswith('(got "x")'), e
    r = api.post(f"{V}/sessions/{sid}/approve", role="operator", json={"choice": 1})
    (e,) = r.json()["errors"]
    assert e["loc"] == "revision" and "(got" not in e["msg"], e
    r = api.post(f"{V}/sessions/{sid}/approve", role="operator",
                 json={"revision": 0, "choice": "9" * 200})
    (e,) = r.json()["errors"]
    assert e["loc"] == "choice" and e["msg"].endswith('...)') and len(e["msg"]) < 250, e


def test_approving_an_infeasible_revision_is_409(api):
    sid = make(api).json()["id"]
    with api.db() as db:
        rev = db.scalar(select(Revision).where(Revision.session_id == sid))
        doc = db.scalar(select(ReviewDoc).where(ReviewDoc.revision_id == rev.id))
        doc.dispatches, doc.status = [], "infeasible"
        doc.document = dict(doc.document, best=None, diverse=[])
        db.commit()
    r = api.post(f"{V}/sessions/{sid}/approve", role="operator", json={"revision": 0, "choice": 1})
    assert r.status_code == 409 and "no feasible plan" in r.json()["detail"]


def test_history_json_and_csv(api):
    sid = make(api).json()["id"]
    revise(api, sid, {"base": 0, "inputs": [{"kind": "x2", "goal": "g1"}], "note": 'a "note", ok'})
    api.post(f"{V}/sessions/{sid}/approve", role="operator", json={"revision": 1, "choice": 1})
    rows = api.get(f"{V}/history").json()
    assert [(r["kind"], r["revision"]) for r in rows] == [("revision", 0), ("revision", 1),
                                                          ("approval", 1)]
    assert rows[1]["note"] == 'a "note", ok'
    only = api.get(f"{V}/history", params={"user": "operator-1"}).json()
    assert [r["kind"] for r in only] == ["revision", "approval"]
    assert api.get(f"{V}/history", params={"session": sid + 1}).json() == []
    assert api.get(f"{V}/history", params={"until": "2000-01-01T00:00:00Z"}).json() == []
    csv_r = api.get(f"{V}/history?format=csv")
    assert csv_r.headers["content-type"].startswith("text/csv")
    import csv
    import io

    table = list(csv.DictReader(io.StringIO(csv_r.text)))
    assert len(table) == 3 and table[1]["note"] == 'a "note", ok'


def test_the_same_base_twice_in_the_service_gives_one_revision(queued_api):
    """Both requests passed the base check before either wrote (the race the
    conditional UPDATE and the unique revision number close)."""
    from app.auth.service import Principal
    from app.errors import Conflict
    from app.sessions import service

    api = queued_api
    sid = make(api).json()["id"]
    who = Principal(name="op", role="operator", kind="user")
    with api.db() as db1, api.db() as db2:
        s1, s2 = db1.get(PlanningSession, sid), db2.get(PlanningSession, sid)
        service.add_revision(db=db1, settings=api.settings, principal=who, session=s1, base=0,
                             inputs=[{"kind": "x2", "goal": "g1"}])
        s2.current_revision  # still 0 in db2's view: the stale read
        with pytest.raises(Conflict) as e:
            service.add_revision(db=db2, settings=api.settings, principal=who, session=s2,
                                 base=0, inputs=[{"kind": "x3", "goal": "g2"}])
        assert e.value.extra["current_revision"] == 1
    assert count(api, Revision) == 2
