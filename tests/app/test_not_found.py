"""A person who mistypes a path is told what is there: under /api in the
error shape of every other API answer, naming where the API is; elsewhere
as a page (with the navigation of whoever is signed in); the root is the
sessions page (sign-in first)."""

from sqlalchemy import select

from app.auth import service as auth_service
from app.auth.models import User

from .pages_fixtures import check_html, site  # noqa: F401


def test_an_unknown_api_path_names_where_the_api_is(api):
    for path in ("/api/v2/sessions", "/api/sessions", "/api/v1/nope"):
        r = api.client.get(path)
        assert r.status_code == 404
        assert r.headers["content-type"].startswith("application/problem+json")
        body = r.json()
        assert body["status"] == 404 and path in body["detail"] and "/api/v1" in body["detail"]


def test_an_unknown_page_is_a_404_page(api):
    for path in ("/sessions", "/nope", "/admin"):
        r = api.client.get(path)
        assert r.status_code == 404, path
        assert r.headers["content-type"].startswith("text/html")
        assert path in r.text and 'href="/"' in r.text


def test_the_root_asks_a_stranger_to_sign_in(api):
    r = api.client.get("/", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/login?next=%2F"
    assert api.client.get("/login").status_code == 200


def test_an_unknown_page_keeps_the_navigation_of_who_is_signed_in(site):
    # no page's dependency runs for a path that is no page: the error page
    # looks up the session itself, so a signed-in person keeps the
    # navigation and the sign-out, and is not offered "Sign in"
    for role, name in (("admin", "ana"), ("operator", "oto")):
        r = site[role].get("/sessions")
        assert r.status_code == 404
        assert '<nav aria-label="Main">' in r.text and 'action="/logout"' in r.text, role
        assert f"{name} <small>({role})</small>" in r.text
        assert 'href="/login"' not in r.text
        assert ('href="/admin/users"' in r.text) == (role == "admin")
        assert "/sessions/new" in check_html(r.text)
    r = site.stranger().get("/sessions")
    assert r.status_code == 404
    assert '<nav aria-label="Main">' not in r.text and 'href="/login"' in r.text


def test_an_unknown_page_for_a_disabled_person_shows_no_navigation(site):
    # the lookup is every page's: a cookie of a person made inactive since
    # is a stranger's (no navigation, "Sign in")
    with site.api.db() as db:
        user = db.scalar(select(User).where(User.name == "oto"))
        auth_service.update_user(db=db, user=user, active=False)
        db.commit()
    r = site["operator"].get("/nope")
    assert r.status_code == 404
    assert '<nav aria-label="Main">' not in r.text and 'href="/login"' in r.text
