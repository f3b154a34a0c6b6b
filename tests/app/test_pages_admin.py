"""The admin's pages: /admin/history (and its CSV), /admin/users and
/admin/tokens: who may see them, what they list, what their forms change
(and audit), escaping, CSRF, and that every page is well formed with links
that resolve."""

from __future__ import annotations

import csv
import html
import io
import re
from datetime import datetime, timedelta, timezone
from urllib.parse import parse_qs, urlsplit

import pytest
from markupsafe import escape
from sqlalchemy import select

from app.auth.models import Audit, Token, User

from .pages_fixtures import PASSWORD, Person, check_html, site  # noqa: F401

V = "/api/v1"
FORMULA_NOTE = '=HYPERLINK("http://x")'
ADMIN_PAGES = ("/admin/history", "/admin/history.csv", "/admin/users", "/admin/tokens")


# -- helpers -------------------------------------------------------------------------

def user_id(site, name: str) -> int:
    with site.api.db() as db:
        return db.scalar(select(User.id).where(User.name == name))


def user_row(site, name: str) -> User:
    with site.api.db() as db:
        return db.scalar(select(User).where(User.name == name))


def tokens(site) -> list[Token]:
    with site.api.db() as db:
        return list(db.scalars(select(Token).order_by(Token.id)))


def audits(site, action: str) -> list[Audit]:
    with site.api.db() as db:
        return list(db.scalars(select(Audit).where(Audit.action == action).order_by(Audit.id)))


def make_history(site) -> int:
    """A session planned at once (huey immediate), a revision with a
    formula for a note, and an approval: three history rows."""
    r = site.api.post(f"{V}/sessions", role="operator", json={"preset": "case-loose"})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    r = site.api.post(f"{V}/sessions/{sid}/revisions", role="operator", json={
        "base": 0, "inputs": [{"kind": "x1", "goal": "g1", "t_max": 1200}],
        "note": FORMULA_NOTE})
    assert r.status_code == 201, r.text
    r = site.api.post(f"{V}/sessions/{sid}/approve", role="operator",
                      json={"revision": 1, "choice": 1})
    assert r.status_code == 201, r.text
    return sid


ROW = re.compile(r'<tr data-testid="history-row" data-at="([^"]+)" data-session="(\d+)" '
                 r'data-kind="(\w+)" data-revision="(\d+)">')


def page_rows(text: str) -> list[tuple[str, int, str, int]]:
    return [(at, int(s), k, int(n)) for at, s, k, n in ROW.findall(text)]


def csv_rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def as_tuples(table: list[dict[str, str]]) -> list[tuple[str, int, str, int]]:
    return [(r["at"], int(r["session"]), r["kind"], int(r["revision"])) for r in table]


def csv_link(text: str) -> str:
    m = re.search(r'<a class="button" href="([^"]+)" download data-testid="history-csv">',
                  text)
    assert m, "no Download CSV link"
    return html.unescape(m.group(1))


def field_error(text: str, field_id: str) -> str:
    m = re.search(rf'<span class="field-error" id="{field_id}"[^>]*>([^<]*)</span>', text)
    assert m, f"no error at {field_id}"
    return html.unescape(m.group(1))


def issue(admin: Person, name: str, role: str = "mes"):
    admin.get("/admin/tokens")
    return admin.form("/admin/tokens", {"name": name, "role": role})


def secret_of(text: str) -> str:
    m = re.search(r'data-testid="token-secret"[^>]*>([^<]+)</p>', text)
    assert m, "no secret on the page"
    return m.group(1).strip()


# -- who may --------------------------------------------------------------------------

def admin_posts(site) -> list[tuple[str, dict]]:
    ana, oto = user_id(site, "ana"), user_id(site, "oto")
    token = tokens(site)[0].id
    return [("/admin/users", {"name": "intruder", "role": "admin", "password": "x" * 12,
                              "password2": "x" * 12}),
            (f"/admin/users/{oto}/password", {"password": "y" * 12}),
            (f"/admin/users/{oto}/role", {"role": "admin"}),
            (f"/admin/users/{ana}/active", {"active": "no"}),
            ("/admin/tokens", {"name": "sneaky", "role": "admin"}),
            (f"/admin/tokens/{token}/revoke", {"confirm": "yes"})]


@pytest.mark.parametrize("role", ["operator", "mes"])
def test_operator_and_mes_get_403_on_every_admin_page_and_post(site, role):
    person = site[role]
    for path in ADMIN_PAGES:
        r = person.get(path)
        assert r.status_code == 403, (path, r.status_code)
        assert "this page is for the role admin" in r.text
        check_html(r.text)
    person.get("/")                      # a fresh CSRF token: only the role is at fault
    before = (len(tokens(site)), [(u.name, u.role, u.active) for u in
                                  [user_row(site, n) for n in ("ana", "oto", "mia")]])
    for path, data in admin_posts(site):
        r = person.form(path, data)
        assert r.status_code == 403, (path, r.status_code)
        assert "for the role admin" in r.text, path
    after = (len(tokens(site)), [(u.name, u.role, u.active) for u in
                                 [user_row(site, n) for n in ("ana", "oto", "mia")]])
    assert after == before
    assert user_row(site, "intruder") is None
    assert all(t.revoked_at is None for t in tokens(site))
    assert not audits(site, "user.create") and not audits(site, "token.create")


def test_a_stranger_is_sent_to_sign_in(site):
    stranger = site.stranger()
    for path in ADMIN_PAGES:
        r = stranger.get(path)
        assert r.status_code == 303, path
        assert r.headers["location"] == "/login?next=" + path.replace("/", "%2F")
    r = stranger.get("/admin/history?session=3")
    assert r.headers["location"] == "/login?next=%2Fadmin%2Fhistory%3Fsession%3D3"
    stranger.get("/login")               # a valid CSRF token, but nobody signed in
    for path, data in admin_posts(site):
        r = stranger.form(path, data)
        assert r.status_code == 303, path
        assert r.headers["location"].startswith("/login?next=")
    assert user_row(site, "intruder") is None and len(tokens(site)) == 3


# -- history -------------------------------------------------------------------------

def test_history_lists_revisions_and_approvals_and_the_csv_has_the_same_rows(site):
    sid = make_history(site)
    admin = site["admin"]
    r = admin.get("/admin/history")
    assert r.status_code == 200
    check_html(r.text)
    rows = page_rows(r.text)
    assert [(s, k, n) for _, s, k, n in rows] == [(sid, "approval", 1), (sid, "revision", 1),
                                                  (sid, "revision", 0)]   # newest first
    assert "3 rows, newest first." in r.text
    # the links of each row, the inputs in words, who, the note (escaped) and the choice
    assert f'href="/sessions/{sid}"' in r.text
    assert f'href="/sessions/{sid}/revisions/1"' in r.text
    assert "g1: deadline → 20:00" in r.text
    assert "revision 1: x1(g1, t_max 20:00)" in r.text
    assert "approved Plan 1 of revision 1" in r.text
    assert '<span class="nowrap">operator-1</span> <small class="muted">token</small>' in r.text
    assert str(escape(FORMULA_NOTE)) in r.text           # as Jinja escapes it
    # the CSV: the same filter, attachment, the same rows oldest first
    link = csv_link(r.text)
    assert link == "/admin/history.csv"
    c = admin.get(link)
    assert c.status_code == 200
    assert c.headers["content-type"].startswith("text/csv")
    assert c.headers["content-disposition"] == 'attachment; filename="fetchwise-history.csv"'
    table = csv_rows(c.text)
    assert as_tuples(table) == rows[::-1]
    assert [r["user"] for r in table] == ["token:operator-1"] * 3
    assert table[1]["description"] == "revision 1: x1(g1, t_max 20:00)"
    assert table[2]["choice"] == "1" and table[1]["choice"] == ""
    # the formula note is text in a spreadsheet: a leading quote, in the
    # page's CSV and in the API's
    assert table[1]["note"] == "'" + FORMULA_NOTE
    api_table = csv_rows(site.api.get(f"{V}/history?format=csv").text)
    assert api_table[1]["note"] == "'" + FORMULA_NOTE
    assert site.api.get(f"{V}/history").json()[1]["note"] == FORMULA_NOTE   # JSON as typed


def test_history_filters_narrow_the_page_and_the_csv(site):
    sid = make_history(site)
    other = site.api.post(f"{V}/sessions", role="mes", json={"preset": "case-loose"}).json()["id"]
    admin = site["admin"]
    today = datetime.now(timezone.utc).date()
    day = timedelta(days=1)

    def check(params: dict, expected: list[tuple[int, str, int]]) -> None:
        r = admin.get("/admin/history", params=params)
        assert r.status_code == 200, (params, r.text)
        check_html(r.text)
        rows = page_rows(r.text)
        assert [(s, k, n) for _, s, k, n in rows] == expected, params
        if rows:
            link = csv_link(r.text)
            q = {k: v[0] for k, v in parse_qs(urlsplit(link).query).items()}
            assert q == {k: str(v) for k, v in params.items() if str(v)}, link
            assert as_tuples(csv_rows(admin.get(link).text)) == rows[::-1], params
        else:
            assert "No revisions or approvals match the filter." in r.text
            assert 'data-testid="history-csv"' not in r.text

    everything = [(other, "revision", 0), (sid, "approval", 1), (sid, "revision", 1),
                  (sid, "revision", 0)]
    check({}, everything)
    check({"session": sid}, everything[1:])
    check({"session": other}, everything[:1])
    check({"session": other + 1}, [])
    check({"user": "mes-1"}, everything[:1])
    check({"user": "token:operator-1"}, everything[1:])
    check({"user": "operator-1", "session": other}, [])
    check({"user": "ana"}, [])
    check({"since": today.isoformat(), "until": today.isoformat()}, everything)  # the whole day
    check({"until": today.isoformat()}, everything)
    check({"since": (today + day).isoformat()}, [])
    check({"until": (today - day).isoformat()}, [])
    check({"session": "", "user": "", "since": "", "until": ""}, everything)  # an empty form


@pytest.mark.parametrize("params, field, message", [
    ({"session": "abc"}, "session", "a whole number"),
    ({"session": "-1"}, "session", "a whole number"),
    ({"session": "99999999999"}, "session", "a whole number"),
    ({"since": "2026-13-01"}, "since", "a date like"),
    ({"until": "yesterday"}, "until", "a date like"),
    ({"since": "2026-03-02", "until": "2026-03-01"}, "until", "before the from date"),
    ({"user": "u" * 121}, "user", "at most 120"),
])
def test_an_invalid_filter_is_shown_next_to_its_field(site, params, field, message):
    make_history(site)
    admin = site["admin"]
    r = admin.get("/admin/history", params=params)
    assert r.status_code == 422
    check_html(r.text)
    assert message in field_error(r.text, f"e-{field}")
    assert f'id="f-{field}"' in r.text and 'aria-invalid="true"' in r.text
    assert page_rows(r.text) == [] and 'data-testid="history-csv"' not in r.text
    given = next(iter(params.values())) if field != "until" else params["until"]
    assert f'value="{escape(given)}"' in r.text   # what was typed stays in the field
    c = admin.get("/admin/history.csv", params=params)
    assert c.status_code == 422 and not c.headers["content-type"].startswith("text/csv")


def test_history_shows_the_newest_thousand_and_the_csv_has_all(site, monkeypatch):
    from app.history import pages

    sid = make_history(site)
    monkeypatch.setattr(pages, "SHOWN", 2)
    r = site["admin"].get("/admin/history", params={"session": sid})
    assert [(k, n) for _, _, k, n in page_rows(r.text)] == [("approval", 1), ("revision", 1)]
    assert "The newest 2 of 3 rows that match the filter; the CSV has all of them." in r.text
    assert len(csv_rows(site["admin"].get(csv_link(r.text)).text)) == 3


# -- escaping --------------------------------------------------------------------------

def test_names_are_escaped_on_the_pages(site):
    admin = site["admin"]
    evil_user, evil_token = "<script>alert(1)</script>", '"><img src=x>'
    admin.get("/admin/users")
    r = admin.form("/admin/users", {"name": evil_user, "role": "operator",
                                    "password": PASSWORD, "password2": PASSWORD},
                   follow=True)
    assert r.status_code == 200
    for page in (r, admin.get("/admin/users")):
        check_html(page.text)
        assert evil_user not in page.text
        assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page.text
    assert "&lt;script&gt;alert(1)&lt;/script&gt; is added as operator" in r.text
    issued = issue(admin, evil_token)
    assert issued.status_code == 201
    for page in (issued, admin.get("/admin/tokens")):
        check_html(page.text)
        assert evil_token not in page.text
        assert "&#34;&gt;&lt;img src=x&gt;" in page.text
    # typed into the history filter, it comes back escaped too
    h = admin.get("/admin/history", params={"user": evil_token})
    check_html(h.text)
    assert evil_token not in h.text and 'value="&#34;&gt;&lt;img src=x&gt;"' in h.text
    # a message code from the URL is one fixed sentence; unknown codes show nothing
    r = admin.get("/admin/users", params={"done": "<b>pwned</b>", "user": 1})
    assert "pwned" not in r.text and 'data-testid="done"' not in r.text


# -- people ---------------------------------------------------------------------------

def add(admin: Person, name: str, role: str = "operator", password: str = "a fine password",
        again: str | None = None):
    admin.get("/admin/users")
    return admin.form("/admin/users", {"name": name, "role": role, "password": password,
                                       "password2": password if again is None else again})


def test_adding_a_person_then_signing_in_as_them(site):
    admin = site["admin"]
    r = add(admin, " eve ", role="mes")            # the name is trimmed, as sign-in trims it
    assert r.status_code == 303
    eve = user_row(site, "eve")
    assert (eve.role, eve.active, eve.password_hash is not None) == ("mes", True, True)
    assert r.headers["location"] == f"/admin/users?done=user-added&user={eve.id}"
    page = admin.get(r.headers["location"])
    assert "eve is added as mes: they can sign in now." in page.text
    assert f'data-user="eve" data-id="{eve.id}"' in page.text
    [a] = audits(site, "user.create")
    assert (a.actor, a.detail) == ("user:ana", {"user": "eve", "role": "mes"})
    person = Person(site.api, "eve")
    person.login("a fine password")
    assert person.get("/").status_code == 200
    assert person.get("/admin/users").status_code == 403     # an mes person


def test_adding_a_person_shows_each_mistake_next_to_its_field(site):
    admin = site["admin"]
    r = add(admin, "eve", password="a fine password", again="a fine passw0rd")
    assert r.status_code == 422 and "the two passwords differ" in field_error(
        r.text, "new-password2-e")
    assert 'value="eve"' in r.text                        # the name is kept, never a password
    assert "a fine password" not in r.text
    r = add(admin, "eve", password="short")
    assert r.status_code == 422 and "at least 8 characters" in field_error(
        r.text, "new-password-e")
    r = add(admin, "oto")
    assert r.status_code == 409 and "a user named 'oto' exists" in field_error(
        r.text, "new-name-e")
    r = add(admin, "   ")
    assert r.status_code == 422 and "1 to 100 characters" in field_error(r.text, "new-name-e")
    r = add(admin, "eve", role="root")
    assert r.status_code == 422 and "must be one of" in field_error(r.text, "new-role-e")
    check_html(r.text)
    assert user_row(site, "eve") is None and not audits(site, "user.create")


def test_resetting_a_password_changes_which_one_works(site):
    admin = site["admin"]
    oto = user_id(site, "oto")
    admin.get("/admin/users")
    r = admin.form(f"/admin/users/{oto}/password", {"password": "short"})
    assert r.status_code == 422 and "at least 8 characters" in field_error(r.text, f"pw-e-{oto}")
    assert '<details class="change" open>' in r.text       # that person's forms stay open
    r = admin.form(f"/admin/users/{oto}/password", {"password": "a brand new one"})
    assert r.status_code == 303
    assert "oto's password is changed" in html.unescape(admin.get(r.headers["location"]).text)
    old = Person(site.api, "oto")
    old.get("/login")
    assert old.form("/login", {"name": "oto", "password": PASSWORD}).status_code == 401
    Person(site.api, "oto").login("a brand new one")
    [a] = audits(site, "user.update")
    assert (a.actor, a.detail) == ("user:ana", {"user": "oto", "password_changed": True})


def test_changing_a_role_takes_effect_at_the_next_click(site):
    admin, oto = site["admin"], site["operator"]
    assert oto.get("/admin/users").status_code == 403
    admin.get("/admin/users")
    r = admin.form(f"/admin/users/{user_id(site, 'oto')}/role", {"role": "admin"})
    assert r.status_code == 303
    assert "oto is now admin" in admin.get(r.headers["location"]).text
    assert oto.get("/admin/users").status_code == 200
    [a] = audits(site, "user.update")
    assert a.detail == {"user": "oto", "role": "admin", "password_changed": False}


def test_deactivating_signs_them_out_at_the_next_request(site):
    admin, oto = site["admin"], site["operator"]
    assert oto.get("/").status_code == 200
    admin.get("/admin/users")
    r = admin.form(f"/admin/users/{user_id(site, 'oto')}/active", {"active": "no"})
    assert r.status_code == 303
    page = admin.get(r.headers["location"])
    assert "oto is switched off" in page.text
    r = oto.get("/")
    assert r.status_code == 303 and r.headers["location"] == "/login?next=%2F"
    again = Person(site.api, "oto")
    again.get("/login")
    assert again.form("/login", {"name": "oto", "password": PASSWORD}).status_code == 401
    [a] = audits(site, "user.update")
    assert a.detail == {"user": "oto", "active": False, "password_changed": False}
    # switched on again, the person signs in again
    admin.get("/admin/users")
    assert admin.form(f"/admin/users/{user_id(site, 'oto')}/active",
                      {"active": "yes"}).status_code == 303
    Person(site.api, "oto").login()


def test_an_admin_cannot_deactivate_or_demote_themself(site):
    admin = site["admin"]
    me = user_id(site, "ana")
    page = admin.get("/admin/users")
    assert "You cannot change your own role or switch yourself off" in page.text
    r = admin.form(f"/admin/users/{me}/active", {"active": "no"})
    assert r.status_code == 409 and "you cannot switch yourself off" in r.text
    r = admin.form(f"/admin/users/{me}/role", {"role": "operator"})
    assert r.status_code == 409 and "you cannot change your own role" in r.text
    check_html(r.text)
    ana = user_row(site, "ana")
    assert (ana.role, ana.active) == ("admin", True)
    assert admin.get("/admin/users").status_code == 200
    assert not audits(site, "user.update")
    # another admin can
    admin.get("/admin/users")
    admin.form(f"/admin/users/{user_id(site, 'oto')}/role", {"role": "admin"})
    oto = site["operator"]
    oto.get("/admin/users")
    assert oto.form(f"/admin/users/{me}/active", {"active": "no"}).status_code == 303
    assert admin.get("/admin/users").status_code == 303


# -- tokens ---------------------------------------------------------------------------

def test_issuing_a_token_shows_its_secret_once_and_revoking_stops_it(site):
    admin = site["admin"]
    r = issue(admin, "mes-line-9", role="mes")
    assert r.status_code == 201
    assert r.headers["cache-control"] == "no-store"
    assert "location" not in r.headers
    check_html(r.text)
    secret = secret_of(r.text)
    assert "shown this once" in r.text
    bearer = {"Authorization": f"Bearer {secret}"}
    assert site.api.client.get(f"{V}/sessions", headers=bearer).status_code == 200
    listing = admin.get("/admin/tokens")
    assert secret not in listing.text and 'data-testid="token-secret"' not in listing.text
    token = tokens(site)[-1]
    assert (token.name, token.role, token.created_by) == ("mes-line-9", "mes",
                                                          user_id(site, "ana"))
    assert f"<code>{secret[:8]}…</code>" in listing.text
    [a] = audits(site, "token.create")
    assert (a.actor, a.detail) == ("user:ana", {"token": token.id, "name": "mes-line-9",
                                                "role": "mes"})
    # revoking needs the box ticked
    r = admin.form(f"/admin/tokens/{token.id}/revoke", {})
    assert r.status_code == 422 and "tick the box to confirm" in r.text
    assert site.api.client.get(f"{V}/sessions", headers=bearer).status_code == 200
    r = admin.form(f"/admin/tokens/{token.id}/revoke", {"confirm": "yes"})
    assert r.status_code == 303
    assert r.headers["location"] == f"/admin/tokens?done=token-revoked&token={token.id}"
    page = admin.get(r.headers["location"])
    assert "The token mes-line-9 is revoked" in page.text
    assert site.api.client.get(f"{V}/sessions", headers=bearer).status_code == 401
    [a] = audits(site, "token.revoke")
    assert a.detail == {"token": token.id, "name": "mes-line-9"}
    row = re.search(rf'<tr data-testid="token-row" data-id="{token.id}">(.*?)</tr>',
                    page.text, re.S).group(1)
    assert "revoked" in row and "/revoke" not in row   # no revoke button any more


def test_an_invalid_token_form_is_shown_next_to_its_field(site):
    admin = site["admin"]
    r = issue(admin, "  ")
    assert r.status_code == 422 and "1 to 100" in field_error(r.text, "token-name-e")
    r = issue(admin, "x", role="root")
    assert r.status_code == 422 and "must be one of" in field_error(r.text, "token-role-e")
    assert 'data-testid="token-secret"' not in r.text and len(tokens(site)) == 3


# -- CSRF ----------------------------------------------------------------------------

def test_a_post_without_the_csrf_token_is_403_and_changes_nothing(site):
    admin = site["admin"]
    admin.get("/admin/users")
    oto, token = user_id(site, "oto"), tokens(site)[0]
    for path, data in [
            ("/admin/users", {"name": "eve", "role": "admin", "password": PASSWORD,
                              "password2": PASSWORD}),
            (f"/admin/users/{oto}/password", {"password": "a brand new one"}),
            (f"/admin/users/{oto}/role", {"role": "admin"}),
            (f"/admin/users/{oto}/active", {"active": "no"}),
            ("/admin/tokens", {"name": "sneaky", "role": "admin"}),
            (f"/admin/tokens/{token.id}/revoke", {"confirm": "yes"})]:
        r = admin.form(path, data, csrf=False)
        assert r.status_code == 403, path
        assert "security token is missing" in r.text
        r = admin.form(path, dict(data, csrf_token="forged"), csrf=False)
        assert r.status_code == 403, path
    assert user_row(site, "eve") is None
    o = user_row(site, "oto")
    assert (o.role, o.active) == ("operator", True)
    Person(site.api, "oto").login()                    # the old password still works
    assert len(tokens(site)) == 3 and tokens(site)[0].revoked_at is None
    assert not audits(site, "user.create") and not audits(site, "user.update")
    assert not audits(site, "token.create") and not audits(site, "token.revoke")


# -- every page well formed, every link resolves ----------------------------------------

def test_every_admin_page_is_well_formed_and_its_links_resolve(site):
    sid = make_history(site)
    admin = site["admin"]
    pages = {"/admin/history": admin.get("/admin/history"),
             "/admin/history?session": admin.get("/admin/history", params={"session": sid}),
             "/admin/history (invalid)": admin.get("/admin/history", params={"since": "x"}),
             "/admin/users": admin.get("/admin/users"),
             "/admin/tokens": admin.get("/admin/tokens")}
    pages["issued"] = issue(admin, "mes-line-2")
    pages["added"] = admin.get(add(admin, "eve").headers["location"])
    pages["revoked"] = admin.get(admin.form(
        f"/admin/tokens/{tokens(site)[0].id}/revoke", {"confirm": "yes"}).headers["location"])
    links: set[str] = set()
    for name, r in pages.items():
        assert r.status_code in (200, 201, 422), (name, r.status_code)
        assert r.headers["content-type"].startswith("text/html"), name
        found = check_html(r.text)
        assert found, name
        links.update(found)
    assert {"/admin/history.csv", f"/sessions/{sid}", f"/sessions/{sid}/revisions/1",
            "/admin/users", "/admin/tokens", "/admin/history"} <= links
    for link in sorted(links):
        if link.startswith("#"):
            continue
        r = admin.get(link)
        # a POST form's action answers a GET with 405; nothing is missing or broken
        assert r.status_code not in (404, 500), (link, r.status_code)
        assert r.status_code < 500, (link, r.status_code)


@pytest.mark.parametrize("text", ["=1+1", "+1", "-1", "@SUM(A1)", "\tx", "\rx"])
def test_a_cell_that_would_start_a_formula_gets_a_quote(text):
    from app.history.service import csv_cell, to_csv

    assert csv_cell(text) == "'" + text
    row = {"at": "2026-01-01T00:00:00.000Z", "session": 1, "kind": "revision", "revision": 1,
           "user": text, "description": "d", "note": text, "choice": None, "inputs": []}
    [back] = csv_rows(to_csv([row]))
    assert back["note"] == back["user"] == "'" + text


def test_plain_cells_and_numbers_are_left_alone():
    from app.history.service import csv_cell

    assert [csv_cell(v) for v in ("a note", "", " =x", 3, None)] == ["a note", "", " =x", 3,
                                                                    None]


def test_inputs_in_words():
    from app.history.pages import input_words

    assert [input_words(i) for i in (
        {"kind": "x1", "goal": "g4", "t_max": 1709}, {"kind": "x2", "goal": "g3"},
        {"kind": "x3", "goal": "g6"}, {"kind": "x4", "goal": "g3", "min_success": 0.9})] == [
        "g4: deadline → 28:29", "g3: the robot must attempt it", "g6: the person takes it over",
        "g3: success at least 90 % when attempted"]
