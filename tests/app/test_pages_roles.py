"""Roles on every page route (api.md section 2 for people in a browser):
a stranger is sent to /login, the wrong role gets 403, a route missing from
the table below fails the first test."""

from __future__ import annotations

import re

from .pages_fixtures import site  # noqa: F401
from .test_api_auth import OPS, PUBLIC, app_routes

R, M, A = "operator", "mes", "admin"
ALL = {R, M, A}
OPERATE = {R, A}
OPEN = "anyone"            # login and logout work without a session

PAGE_ROLES = {
    ("GET", "/login"): OPEN,
    ("POST", "/login"): OPEN,
    ("GET", "/logout"): OPEN,
    ("POST", "/logout"): OPEN,
    ("GET", "/"): ALL,
    ("GET", "/sessions/new"): ALL,
    ("POST", "/sessions/new"): ALL,
    ("GET", "/sessions/{session_id}"): ALL,
    ("GET", "/sessions/{session_id}/revisions/{number}"): ALL,
    ("GET", "/sessions/{session_id}/diff"): ALL,
    ("POST", "/sessions/{session_id}/revise"): OPERATE,
    ("POST", "/sessions/{session_id}/approve"): OPERATE,
    ("POST", "/sessions/{session_id}/jobs/{job_id}/{action}"): OPERATE,
    ("GET", "/admin/history"): {A},
    ("GET", "/admin/history.csv"): {A},
    ("GET", "/admin/users"): {A},
    ("POST", "/admin/users"): {A},
    ("POST", "/admin/users/{user_id}/active"): {A},
    ("POST", "/admin/users/{user_id}/password"): {A},
    ("POST", "/admin/users/{user_id}/role"): {A},
    ("GET", "/admin/tokens"): {A},
    ("POST", "/admin/tokens"): {A},
    ("POST", "/admin/tokens/{token_id}/revoke"): {A},
    ("GET", "/admin/webhooks"): {A},
    ("POST", "/admin/webhooks/deliveries/{delivery_id}/retry"): {A},
}


def page_routes(app):
    return {r for r in app_routes(app) if not r[1].startswith("/api/") and r[1] not in PUBLIC
            and r not in OPS}


def concrete(path: str) -> str:
    return re.sub(r"\{action\}", "cancel", re.sub(r"\{[a-z_]+_id\}|\{number\}", "1", path))


def test_every_page_route_is_listed(site):
    routes = page_routes(site.api.app)
    assert routes == set(PAGE_ROLES), (sorted(routes - set(PAGE_ROLES)),
                                       sorted(set(PAGE_ROLES) - routes))


def test_a_stranger_is_sent_to_login(site):
    s = site.stranger()
    s.get("/login")                      # a CSRF token, as a browser would have
    for (method, path), roles in sorted(PAGE_ROLES.items()):
        if roles == OPEN:
            continue
        r = s.get(concrete(path)) if method == "GET" else s.form(concrete(path), {})
        assert r.status_code == 303, (method, path, r.status_code)
        assert r.headers["location"].startswith("/login?next="), (method, path)


def test_the_wrong_role_gets_403_and_the_right_one_gets_past(site):
    site.api.post("/api/v1/sessions", role="operator", json={"preset": "case-loose"})
    for (method, path), roles in sorted(PAGE_ROLES.items()):
        if roles == OPEN:
            continue
        for role in sorted(ALL):
            p = site[role]
            p.get("/")
            r = p.get(concrete(path)) if method == "GET" else p.form(concrete(path), {})
            if role in roles:
                assert r.status_code not in (401, 403), (method, path, role, r.status_code)
            else:
                assert r.status_code == 403, (method, path, role, r.status_code)
                assert r.headers["content-type"].startswith("text/html")
