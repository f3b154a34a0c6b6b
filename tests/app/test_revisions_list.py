"""The revision list (API and pages) is read in a fixed number of queries;
it must say what each revision's own revision_dict says, planned, infeasible
or still queued."""

from sqlalchemy import select

from app.sessions import service
from app.sessions.models import PlanningSession, Revision


def _both(api, sid):
    with api.db() as db:
        s = db.get(PlanningSession, sid)
        fast = service.list_revisions(db=db, session=s)
        slow = [service.revision_dict(db, r) for r in db.scalars(
            select(Revision).where(Revision.session_id == sid).order_by(Revision.number))]
    return fast, slow


def test_the_batched_list_equals_each_revision_read_alone(api):
    sid = api.post("/api/v1/sessions", role="operator", json={"preset": "case-tight"}).json()["id"]
    api.post(f"/api/v1/sessions/{sid}/revisions", role="operator",
             json={"base": 0, "inputs": [{"kind": "x3", "goal": "g2"}]})
    api.post(f"/api/v1/sessions/{sid}/revisions", role="operator",
             json={"base": 1, "inputs": [{"kind": "x2", "goal": "g1"},
                                         {"kind": "x4", "goal": "g1", "min_success": 0.999}]})
    fast, slow = _both(api, sid)
    assert fast == slow
    assert [r["result"]["status"] for r in fast] == ["optimal", "optimal", "infeasible"]
    assert fast[2]["result"]["cost"] is None and fast[0]["result"]["plans"] >= 1


def test_queued_revisions_have_no_result(queued_api):
    sid = queued_api.post("/api/v1/sessions", role="operator",
                          json={"preset": "case-loose"}).json()["id"]
    fast, slow = _both(queued_api, sid)
    assert fast == slow and fast[0]["result"] is None and fast[0]["job"]["status"] == "queued"
