"""Roles and credentials on every route, tokens, users, the rate limit, the
body limit, problem+json, health checks."""

from __future__ import annotations

import re


from app.main import create_app

R, M, A = "operator", "mes", "admin"
ALL = {R, M, A}
OPERATE = {R, A}
V = "/api/v1"

# every route of the app and the roles that may use it (api.md section 2);
# a route missing here fails test_every_route_is_listed
ROLES = {
    ("GET", f"{V}/presets"): ALL,
    ("GET", f"{V}/presets/{{name}}"): ALL,
    ("POST", f"{V}/workcells"): {M, A},
    ("GET", f"{V}/workcells"): ALL,
    ("GET", f"{V}/workcells/{{workcell_id}}"): ALL,
    ("POST", f"{V}/sessions"): ALL,
    ("GET", f"{V}/sessions"): ALL,
    ("GET", f"{V}/sessions/{{session_id}}"): ALL,
    ("GET", f"{V}/sessions/{{session_id}}/scenario"): ALL,
    ("GET", f"{V}/sessions/{{session_id}}/revisions"): ALL,
    ("POST", f"{V}/sessions/{{session_id}}/revisions"): OPERATE,
    ("GET", f"{V}/sessions/{{session_id}}/revisions/{{number}}"): ALL,
    ("GET", f"{V}/sessions/{{session_id}}/revisions/{{number}}/review"): ALL,
    ("GET", f"{V}/sessions/{{session_id}}/revisions/{{number}}/plans/{{k}}/task-plan"): ALL,
    ("POST", f"{V}/sessions/{{session_id}}/approve"): OPERATE,
    ("GET", f"{V}/sessions/{{session_id}}/approval"): ALL,
    ("GET", f"{V}/approvals"): ALL,
    ("GET", f"{V}/jobs/{{job_id}}"): ALL,
    ("GET", f"{V}/jobs/{{job_id}}/events"): ALL,
    ("POST", f"{V}/jobs/{{job_id}}/cancel"): OPERATE,
    ("POST", f"{V}/jobs/{{job_id}}/retry"): OPERATE,
    ("GET", f"{V}/history"): {A},
    ("GET", f"{V}/users"): {A},
    ("POST", f"{V}/users"): {A},
    ("PATCH", f"{V}/users/{{user_id}}"): {A},
    ("GET", f"{V}/tokens"): {A},
    ("POST", f"{V}/tokens"): {A},
    ("DELETE", f"{V}/tokens/{{token_id}}"): {A},
    ("POST", f"{V}/webhooks"): {M, A},
    ("GET", f"{V}/webhooks"): {M, A},
    ("GET", f"{V}/webhooks/{{webhook_id}}"): {M, A},
    ("DELETE", f"{V}/webhooks/{{webhook_id}}"): {M, A},
    ("GET", f"{V}/webhooks/{{webhook_id}}/deliveries"): {M, A},
    ("GET", f"{V}/openapi.json"): ALL,
    ("GET", f"{V}/docs"): ALL,
}
PUBLIC = {"/healthz", "/readyz"}
# outside /api and not a page: the Prometheus scrape (docs/api.md, Operations).
# Its scrape token (FETCHWISE_METRICS_TOKEN) and a direct loopback client
# are tested in test_ops.py; among the roles only an admin reads it
OPS = {("GET", "/metrics"): {A}}
ROLES.update(OPS)


def app_routes(app):
    """(method, path) of every route, included routers flattened."""
    out = set()

    def walk(routes):
        for r in routes:
            if hasattr(r, "effective_route_contexts"):
                walk(r.effective_route_contexts())
            elif hasattr(r, "routes") and not hasattr(r, "methods"):
                walk(r.routes)
            else:
                for m in getattr(r, "methods", None) or ():
                    if m != "HEAD":
                        out.add((m, getattr(r, "path_format", r.path)))

    walk(app.routes)
    return out


def concrete(path: str) -> str:
    return re.sub(r"\{[a-z_]+\}", "999999", path.replace("{name}", "case-mixed"))


def api_routes(app):
    """The API's routes and the health checks (the pages have their own
    table in test_pages_roles.py)."""
    return {r for r in app_routes(app) if r[1].startswith("/api/") or r[1] in PUBLIC
            or r in OPS}


def test_every_route_is_listed(api):
    routes = api_routes(api.app)
    unlisted = {r for r in routes if r not in ROLES and r[1] not in PUBLIC}
    assert not unlisted, f"routes without a role entry: {sorted(unlisted)}"
    assert set(ROLES) <= routes


def test_every_route_needs_credentials(api):
    for method, path in sorted(api_routes(api.app)):
        if path in PUBLIC:
            continue
        r = api.client.request(method, concrete(path), json={})
        assert r.status_code == 401, (method, path, r.status_code)
        assert r.headers["content-type"].startswith("application/problem+json")
        assert r.json()["status"] == 401


def test_wrong_role_is_403_on_every_route(api):
    for method, path in sorted(api_routes(api.app)):
        if path in PUBLIC:
            continue
        for role in sorted(ALL - ROLES[(method, path)]):
            r = api.client.request(method, concrete(path), json={}, headers=api.h(role))
            assert r.status_code == 403, (method, path, role, r.status_code)
        for role in sorted(ROLES[(method, path)]):
            r = api.client.request(method, concrete(path), json={}, headers=api.h(role))
            assert r.status_code not in (401, 403), (method, path, role, r.status_code)


def test_public_routes(api):
    assert api.client.get("/healthz").json() == {"status": "ok"}
    r = api.client.get("/readyz")
    assert r.status_code == 200 and r.json()["database"] == "ok"
    doc = api.get(f"{V}/openapi.json", role="mes").json()
    assert "/api/v1/sessions" in doc["paths"]
    assert api.get(f"{V}/docs", role="mes").status_code == 200


def test_readyz_503_when_the_database_is_gone(tmp_path):
    from app.config import Settings

    app = create_app(Settings(data_dir=tmp_path, database_url=f"sqlite:///{tmp_path}/no/such/dir/x.db",
                              huey_immediate=True))
    from fastapi.testclient import TestClient

    r = TestClient(app).get("/readyz")
    assert r.status_code == 503 and r.json()["database"] == "unavailable"


def test_invalid_and_revoked_tokens(api):
    r = api.client.get(f"{V}/sessions", headers={"Authorization": "Bearer nope"})
    assert r.status_code == 401
    made = api.post(f"{V}/tokens", json={"name": "mes-line-2", "role": "mes"})
    assert made.status_code == 201
    secret = made.json()["token"]
    hdr = {"Authorization": f"Bearer {secret}"}
    assert api.client.get(f"{V}/sessions", headers=hdr).status_code == 200
    listed = api.get(f"{V}/tokens").json()
    assert all("token" not in t and "token_hash" not in t for t in listed)
    assert secret[:8] in [t["prefix"] for t in listed]
    # stored as a hash: the secret appears nowhere in the database
    with api.db() as db:
        from app.auth.models import Token
        from sqlalchemy import select

        assert secret not in [t.token_hash for t in db.scalars(select(Token))]
    assert api.client.delete(f"{V}/tokens/{made.json()['id']}", headers=api.h("admin")).status_code == 204
    assert api.client.get(f"{V}/sessions", headers=hdr).status_code == 401
    assert api.client.delete(f"{V}/tokens/424242", headers=api.h("admin")).status_code == 404


def test_users(api):
    r = api.post(f"{V}/users", json={"name": "ana", "role": "operator",
                                     "password": "correct horse battery"})
    assert r.status_code == 201 and r.json()["role"] == "operator"
    assert "correct horse" not in r.text and "password_hash" not in r.text
    assert api.post(f"{V}/users", json={"name": "ana", "role": "mes"}).status_code == 409
    bad = api.post(f"{V}/users", json={"name": "bo", "role": "boss"})
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == "role"
    uid = r.json()["id"]
    p = api.client.patch(f"{V}/users/{uid}", json={"role": "mes"}, headers=api.h("admin"))
    assert p.status_code == 200 and p.json()["role"] == "mes"
    assert [u["name"] for u in api.get(f"{V}/users").json()] == ["ana"]
    from app.auth.service import verify_password

    with api.db() as db:
        assert verify_password(db=db, name="ana", password="correct horse battery").role == "mes"
        assert verify_password(db=db, name="ana", password="wrong") is None
        assert verify_password(db=db, name="nobody", password="wrong") is None


def test_failed_token_checks_are_rate_limited(api):
    bad = {"Authorization": "Bearer wrong-token"}
    codes = [api.client.get(f"{V}/sessions", headers=bad).status_code for _ in range(12)]
    assert codes[:10] == [401] * 10 and codes[10:] == [429, 429]
    r = api.client.get(f"{V}/sessions", headers=bad)
    assert r.headers["content-type"].startswith("application/problem+json")
    assert int(r.headers["retry-after"]) >= 1
    # only failures are throttled: a good token from the same address passes
    assert api.get(f"{V}/sessions").status_code == 200


def test_rate_limiter_window():
    from app.deps import RateLimiter

    now = [0.0]
    lim = RateLimiter(max_failures=2, window_s=10, clock=lambda: now[0])
    lim.failed("a"), lim.failed("a")
    assert lim.retry_after("a") is not None and lim.retry_after("b") is None
    now[0] = 10.5
    assert lim.retry_after("a") is None


def test_body_over_1_mib_is_413(api):
    big = b'{"title": "' + b"x" * (1 << 20) + b'"}'
    r = api.post(f"{V}/sessions", content=big, headers={"Content-Type": "application/json"})
    assert r.status_code == 413
    assert r.headers["content-type"].startswith("application/problem+json")

    def chunks():  # no Content-Length: the streamed body is counted
        for _ in range(17):
            yield b"x" * 65536

    r = api.post(f"{V}/sessions", content=chunks(), headers={"Content-Type": "application/json"})
    assert r.status_code == 413
    with api.db() as db:
        from app.sessions.models import PlanningSession

        assert db.query(PlanningSession).count() == 0


def test_problem_json_shapes(api):
    r = api.get(f"{V}/sessions/12345")
    assert r.status_code == 404
    body = r.json()
    assert set(body) >= {"type", "title", "status", "detail"} and body["status"] == 404
    r = api.post(f"{V}/sessions/1/revisions", role="operator", json={"base": "x"})
    assert r.status_code in (404, 422)
    r = api.get(f"{V}/sessions?limit=0")
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == "query.limit"
    r = api.get(f"{V}/no-such-route")
    assert r.status_code == 404 and r.headers["content-type"].startswith("application/problem+json")


def test_internal_errors_carry_no_traceback(api, monkeypatch):
    from app.sessions import service

    def boom(**kw):
        raise RuntimeError("secret internals at /srv/x.py line 3")

    monkeypatch.setattr(service, "list_sessions", boom)
    r = api.get(f"{V}/sessions")
    assert r.status_code == 500
    assert r.headers["content-type"].startswith("application/problem+json")
    assert "secret internals" not in r.text and "Traceback" not in r.text
