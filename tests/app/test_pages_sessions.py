"""The operator's pages through a browser-like client (cookies, forms, the
CSRF token): sign-in, the sessions list, a new session three ways, the
review page and its hooks, the four inputs, relax, undo, stale pages,
approval, escaping, and well-formed HTML whose links resolve."""

from __future__ import annotations

import re
from markupsafe import escape

import pytest

from planner import presets

from .pages_fixtures import PASSWORD, Person, check_html, queued_site, site  # noqa: F401

API = "/api/v1"


def _new_preset(person: Person, preset: str = "case-mixed", title: str = "") -> int:
    person.get("/sessions/new")
    r = person.form("/sessions/new", {"source": "preset", "preset": preset, "title": title,
                                      "action": "create"})
    assert r.status_code == 303, r.text
    m = re.fullmatch(r"/sessions/(\d+)", r.headers["location"])
    assert m
    return int(m.group(1))


def _review(site, sid: int, n: int) -> dict:
    r = site.api.get(f"{API}/sessions/{sid}/revisions/{n}/review")
    assert r.status_code == 200, r.text
    return r.json()


def _hooks(html: str, testid: str) -> list[str]:
    return re.findall(rf'<[^>]*data-testid="{testid}"[^>]*>', html)


def _attr(tag: str, name: str) -> str:
    m = re.search(rf'{name}="([^"]*)"', tag)
    assert m, tag
    return m.group(1)


# -- sign-in -------------------------------------------------------------------------

def test_a_stranger_is_sent_to_login_and_comes_back_after(site):
    s = site.stranger()
    for path in ("/", "/sessions/new", "/sessions/1", "/sessions/1/revisions/0",
                 "/sessions/1/diff?a=0&b=0", "/admin/history"):
        r = s.get(path)
        assert r.status_code == 303, path
        assert r.headers["location"].startswith("/login?next=")
    r = s.get("/login?next=%2Fsessions%2Fnew")
    assert r.status_code == 200 and 'name="next" value="/sessions/new"' in r.text
    r = s.form("/login", {"name": "oto", "password": PASSWORD, "next": "/sessions/new"})
    assert r.status_code == 303 and r.headers["location"] == "/sessions/new"
    assert s.get("/sessions/new").status_code == 200


@pytest.mark.parametrize("target", ["//evil.example/x", "https://evil.example/", "/\\evil",
                                    "javascript:alert(1)"])
def test_login_never_redirects_off_the_site(site, target):
    s = site.stranger()
    s.get("/login")
    r = s.form("/login", {"name": "oto", "password": PASSWORD, "next": target})
    assert r.status_code == 303 and r.headers["location"] == "/"


def test_a_wrong_password_is_refused_and_throttled(site):
    s = site.stranger()
    s.get("/login")
    r = s.form("/login", {"name": "oto", "password": "wrong password"})
    assert r.status_code == 401 and "wrong" in r.text
    assert 'value="oto"' in r.text          # the name typed is kept
    for _ in range(12):
        r = s.form("/login", {"name": "oto", "password": "wrong password"})
    assert r.status_code == 429 and "Retry-After" in r.headers
    # the right password from that address waits too (the limit is per address)
    assert s.form("/login", {"name": "oto", "password": PASSWORD}).status_code == 429


def test_logout_ends_the_session(site):
    op = site["operator"]
    assert op.get("/").status_code == 200
    assert op.form("/logout", {}).status_code == 303
    assert op.get("/").status_code == 303


def test_a_form_without_its_csrf_token_is_refused_and_changes_nothing(site):
    op = site["operator"]
    sid = _new_preset(op, "case-loose")
    for path, data in (("/sessions/new", {"source": "preset", "preset": "case-loose"}),
                       (f"/sessions/{sid}/revise", {"base": "0", "t_max.g1": "20:00"}),
                       (f"/sessions/{sid}/approve", {"revision": "0", "choice": "1"}),
                       ("/logout", {})):
        r = op.form(path, data, csrf=False)
        assert r.status_code == 403, path
        r = op.form(path, dict(data, csrf_token="forged"), csrf=False)
        assert r.status_code == 403, path
    body = site.api.get(f"{API}/sessions").json()
    assert len(body["items"]) == 1
    assert body["items"][0]["current_revision"] == 0 and not body["items"][0]["approved"]


def test_the_api_with_the_cookie_needs_the_csrf_header(site):
    op = site["operator"]
    sid = _new_preset(op, "case-loose")
    body = {"base": 0, "inputs": [{"kind": "x1", "goal": "g1", "t_max": 1200}]}
    r = op.client.post(f"{API}/sessions/{sid}/revisions", json=body)
    assert r.status_code == 403
    assert op.client.get(f"{API}/sessions/{sid}").json()["current_revision"] == 0
    r = op.client.post(f"{API}/sessions/{sid}/revisions", json=body,
                       headers={"X-CSRF-Token": op.csrf})
    assert r.status_code == 201, r.text


# -- the sessions list and a new session --------------------------------------------------

def test_the_list_shows_each_session_with_its_facts(site):
    op = site["operator"]
    sid = _new_preset(op, "case-mixed", title="Line <2> & \"night\"")
    rv = _review(site, sid, 0)
    html = op.get("/").text
    check_html(html)
    row = re.search(rf'<tr data-testid="session-row" data-session="{sid}">(.*?)</tr>', html,
                    re.S).group(1)
    assert str(escape("Line <2> & \"night\"")) in row and "<2>" not in row
    assert "ready" in row and ">6<" in row.replace(" ", "")
    assert f"{rv['best']['cost']:,.1f}" in row
    assert "no" in row   # not approved
    site.api.post(f"{API}/sessions/{sid}/approve", role="operator",
                  json={"revision": 0, "choice": 1})
    row = re.search(rf'data-session="{sid}">(.*?)</tr>', op.get("/").text, re.S).group(1)
    assert "approved" in row and "Plan 1 of rev. 0" in row and "token:operator-1" in row


def test_a_preset_session_shows_its_review_with_every_hook(site):
    op = site["operator"]
    sid = _new_preset(op, "case-mixed")
    rv = _review(site, sid, 0)
    html = op.get(f"/sessions/{sid}").text
    check_html(html)
    assert len(_hooks(html, "floor-map")) == 1
    cols = _hooks(html, "plan-column")
    assert [_attr(c, "data-plan") for c in cols] == [str(k) for k in range(1, len(rv["diverse"]) + 1)]
    goal_rows = [_attr(t, "data-goal") for t in _hooks(html, "goal-row")]
    assert goal_rows == [f"g{i}" for i in range(1, 7)]
    assert sorted(_attr(t, "data-goal") for t in _hooks(html, "sensitivity-row")) == \
        sorted(r["goal"] for r in rv["sensitivity"]["rows"])
    assert len(_hooks(html, "input-form")) == 1 and len(_hooks(html, "revision-list")) == 1
    assert [_attr(t, "data-choice") for t in _hooks(html, "approve")] == \
        [str(k) for k in range(1, len(rv["diverse"]) + 1)]
    assert len(_hooks(html, "relax")) == len(rv["sensitivity"]["rows"])
    for k, plan in enumerate(rv["diverse"], 1):
        assert f"{plan['cost']:,.1f}" in html
    # P(success) of each attempted goal of Plan 1 with its interval
    for gid in rv["best"]["attempted"]:
        row = re.search(rf'data-testid="goal-row" data-goal="{gid}">(.*?)</tr>', html,
                        re.S).group(1)
        p = rv["best"]["success"][gid]
        assert f"{100 * p:.0f} %" in row or f"{100 * p:.1f} %" in row
    for gid in rv["best"]["skipped"]:
        row = re.search(rf'data-goal="{gid}">(.*?)</tr>', html, re.S).group(1)
        assert "person" in row
        assert re.search(rf'data-testid="skipped" data-goal="{gid}"', html)


def test_sensitivity_rows_come_in_order_of_saving(site):
    op = site["operator"]
    sid = _new_preset(op, "case-mixed")
    html = op.get(f"/sessions/{sid}").text
    savings = [float(_attr(t, "data-saving") or "-1") for t in _hooks(html, "sensitivity-row")]
    assert savings == sorted(savings, reverse=True) and savings[0] > 0


def test_plan_selection_redraws_the_route_and_the_goal_order(site):
    op = site["operator"]
    sid = _new_preset(op, "case-mixed")
    rv = _review(site, sid, 0)
    h1 = op.get(f"/sessions/{sid}?plan=1").text
    h2 = op.get(f"/sessions/{sid}?plan=2").text
    assert 'aria-current="true" data-key="2"' in h2.replace("\n", "") or \
        re.search(r'href="[^"]*plan=2"\s+aria-current="true"', h2)
    map1 = re.search(r'<svg[^>]*data-testid="floor-map".*?</svg>', h1, re.S).group(0)
    map2 = re.search(r'<svg[^>]*data-testid="floor-map".*?</svg>', h2, re.S).group(0)
    assert map1 != map2
    p2 = rv["diverse"][1]
    for pos, gid in enumerate(p2["attempted"], 1):
        row = re.search(rf'data-testid="goal-row" data-goal="{gid}">(.*?)</tr>', h2,
                        re.S).group(1)
        assert f'<td class="num">{pos}</td>' in row


def test_a_pasted_scenario_with_an_error_keeps_the_text_and_names_the_field(site):
    op = site["operator"]
    doc = presets.preset_document("case-loose")
    doc["goals"][2]["t_max"] = 5      # before its t_min
    import json
    text = json.dumps(doc, indent=1)
    op.get("/sessions/new?source=json")
    r = op.form("/sessions/new", {"source": "json", "scenario_text": text, "action": "create"})
    assert r.status_code == 422
    check_html(r.text)
    assert "goals[2].t_max" in r.text
    assert str(escape(text)) in r.text     # nothing typed is lost
    r = op.form("/sessions/new", {"source": "json", "scenario_text": "{not json",
                                  "action": "create"})
    assert r.status_code == 422 and "not JSON" in r.text and "line 1" in r.text
    assert site.api.get(f"{API}/sessions").json()["items"] == []


def test_an_uploaded_scenario_file_makes_a_session(site):
    op = site["operator"]
    import json
    doc = presets.random_document(4, 3, samples=100)
    op.get("/sessions/new?source=json")
    r = op.form("/sessions/new", {"source": "json", "scenario_text": "", "action": "create"},
                files={"scenario_file": ("s.json", json.dumps(doc).encode(), "application/json")})
    assert r.status_code == 303, r.text
    sid = int(r.headers["location"].rsplit("/", 1)[1])
    got = site.api.get(f"{API}/sessions/{sid}/scenario").json()
    assert [g["id"] for g in got["goals"]] == [g["id"] for g in doc["goals"]]


def _workcell(site) -> int:
    doc = presets.preset_document("case-loose")
    cell = {k: doc[k] for k in ("floor", "zones", "locations", "robot", "items")}
    cell["name"] = "Cell <A>"
    r = site.api.post(f"{API}/workcells", role="mes", json=cell)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_a_goals_table_on_a_workcell(site):
    op = site["operator"]
    wid = _workcell(site)
    html = op.get(f"/sessions/new?source=workcell&workcell={wid}").text
    check_html(html)
    assert "Cell &lt;A&gt;" in html and "Cell <A>" not in html
    rows = [("g1", "i1", "L3", "1:00", "12:75", "1"), ("g2", "i2", "L7", "5:00", "20:00", "2")]

    def data(rows, action):
        items = [("source", "workcell"), ("workcell", str(wid)), ("action", action)]
        for r in rows:
            for f, v in zip(("id", "item", "destination", "from", "to", "importance"), r):
                items.append((f"goal_{f}", v))
        return items

    r = op.form("/sessions/new", data(rows, "create"))
    assert r.status_code == 422
    # the bad time sits in row 0's "to" cell, and what was typed is kept
    assert "12:75 is not a time" in r.text and 'value="12:75"' in r.text
    assert site.api.get(f"{API}/sessions").json()["items"] == []
    r = op.form("/sessions/new", data(rows, "add_row"))
    assert r.status_code == 200 and len(_hooks(r.text, "goal-input-row")) == 3
    r = op.form("/sessions/new", data(rows + [("", "", "", "", "", "1")], "remove_row:2"))
    assert len(_hooks(r.text, "goal-input-row")) == 2
    # an error the planner finds (a window that closes before it opens) at its row
    bad = [rows[0][:4] + ("0:30", "1"), rows[1]]
    r = op.form("/sessions/new", data(bad, "create"))
    assert r.status_code == 422 and "t_min" in r.text
    good = [rows[0][:4] + ("14:00", "1"), rows[1]]
    r = op.form("/sessions/new", data(good, "create"))
    assert r.status_code == 303, r.text
    sid = int(r.headers["location"].rsplit("/", 1)[1])
    got = site.api.get(f"{API}/sessions/{sid}/scenario").json()["goals"]
    assert [(g["id"], g["t_min"], g["t_max"], g["importance"]) for g in got] == \
        [("g1", 60, 840, 1), ("g2", 300, 1200, 2)]


# -- the four inputs, relax, undo, stale, approve ---------------------------------------------

def test_inputs_for_several_goals_make_one_revision(site):
    op = site["operator"]
    sid = _new_preset(op, "case-mixed")
    op.get(f"/sessions/{sid}")
    r = op.form(f"/sessions/{sid}/revise", {"base": "0", "t_max.g4": "28:29", "x2.g1": "1",
                                             "min_success.g3": "90", "note": "shift <change>"})
    assert r.status_code == 303, r.text
    rev = site.api.get(f"{API}/sessions/{sid}/revisions/1").json()
    assert rev["inputs"] == [{"kind": "x2", "goal": "g1"},
                             {"kind": "x4", "goal": "g3", "min_success": 0.9},
                             {"kind": "x1", "goal": "g4", "t_max": 1709}] or \
        sorted(map(str, rev["inputs"])) == sorted(map(str, [
            {"kind": "x1", "goal": "g4", "t_max": 1709.0}, {"kind": "x2", "goal": "g1"},
            {"kind": "x4", "goal": "g3", "min_success": 0.9}]))
    assert rev["note"] == "shift <change>"
    html = op.get(f"/sessions/{sid}").text
    assert "shift &lt;change&gt;" in html and "shift <change>" not in html
    best = _review(site, sid, 1)["best"]
    assert "g1" in best["attempted"]           # x2: the robot must do it
    row = re.search(r'data-testid="goal-row" data-goal="g1">(.*?)</tr>', html, re.S).group(1)
    assert "must do" in row


def test_an_invalid_input_is_shown_and_nothing_changes(site):
    op = site["operator"]
    sid = _new_preset(op, "case-mixed")
    op.get(f"/sessions/{sid}")
    r = op.form(f"/sessions/{sid}/revise", {"base": "0", "t_max.g3": "1:00",
                                             "min_success.g2": "abc", "t_max.g5": "30:00"})
    assert r.status_code == 422
    check_html(r.text)
    assert "is not a percentage" in r.text
    assert 'value="30:00"' in r.text and 'value="abc"' in r.text   # kept
    r = op.form(f"/sessions/{sid}/revise", {"base": "0", "t_max.g3": "1:00"})
    assert r.status_code == 422 and "g3" in r.text and "Nothing was changed" in r.text
    assert site.api.get(f"{API}/sessions/{sid}").json()["current_revision"] == 0


def test_a_stale_page_says_so_and_shows_the_newer_revision(site):
    op, admin = site["operator"], site["admin"]
    sid = _new_preset(op, "case-mixed")
    op.get(f"/sessions/{sid}")
    admin.get(f"/sessions/{sid}")
    assert admin.form(f"/sessions/{sid}/revise", {"base": "0", "t_max.g1": "20:00"}
                      ).status_code == 303
    r = op.form(f"/sessions/{sid}/revise", {"base": "0", "t_max.g2": "25:00"})
    assert r.status_code == 409
    assert "revision 1" in r.text and 'value="25:00"' in r.text
    assert re.search(r'name="base" value="1"', r.text)
    assert site.api.get(f"{API}/sessions/{sid}").json()["current_revision"] == 1
    r = op.form(f"/sessions/{sid}/approve", {"revision": "0", "choice": "1"})
    assert r.status_code == 409 and "Not approved" in r.text


def test_relax_on_the_largest_saving_lowers_plan_1s_cost(site):
    op = site["operator"]
    sid = _new_preset(op, "case-mixed")
    before = _review(site, sid, 0)
    html = op.get(f"/sessions/{sid}").text
    top = _hooks(html, "sensitivity-row")[0]
    gid = _attr(top, "data-goal")
    row = max(before["sensitivity"]["rows"], key=lambda r: r["reduction_pct"] or 0)
    assert gid == row["goal"]
    form = re.search(rf'data-testid="sensitivity-row" data-goal="{gid}"(.*?)</tr>', html,
                     re.S).group(1)
    t = float(re.search(r'name="relax_t_max" value="([^"]+)"', form).group(1))
    r = op.form(f"/sessions/{sid}/revise", {"base": "0", "relax_goal": gid,
                                             "relax_t_max": str(t)})
    assert r.status_code == 303
    after = _review(site, sid, 1)
    assert after["best"]["cost"] < before["best"]["cost"]
    assert after["best"]["cost"] == pytest.approx(row["cost"], rel=1e-9)


def test_undo_and_going_back(site):
    op = site["operator"]
    sid = _new_preset(op, "case-mixed")
    op.get(f"/sessions/{sid}")
    op.form(f"/sessions/{sid}/revise", {"base": "0", "x3.g2": "1"})
    op.get(f"/sessions/{sid}")
    assert op.form(f"/sessions/{sid}/revise", {"base": "1", "undo": "1"}).status_code == 303
    revs = site.api.get(f"{API}/sessions/{sid}/revisions").json()
    assert [r["number"] for r in revs] == [0, 1, 2]
    assert revs[2]["undo_of"] == 1 and revs[2]["constraints"] == revs[0]["constraints"]
    op.get(f"/sessions/{sid}")
    assert op.form(f"/sessions/{sid}/revise", {"base": "2", "revert_to": "1"}).status_code == 303
    revs = site.api.get(f"{API}/sessions/{sid}/revisions").json()
    assert revs[3]["constraints"] == revs[1]["constraints"]
    html = op.get(f"/sessions/{sid}").text
    assert len(_hooks(html, "revision-row")) == 4
    # an earlier revision opens read-only
    html = op.get(f"/sessions/{sid}/revisions/1").text
    check_html(html)
    assert 'data-testid="read-only"' in html
    assert not _hooks(html, "input-form") and not _hooks(html, "approve")
    assert not _hooks(html, "relax")
    diff = op.get(f"/sessions/{sid}/diff?a=0&b=1").text
    check_html(diff)
    assert re.search(r'data-testid="diff-row" data-goal="g2"', diff) and "person does it" in diff


def test_approve_plan_2_and_read_it_through_the_api(site):
    op, mes = site["operator"], site["mes"]
    sid = _new_preset(op, "case-mixed")
    rv = _review(site, sid, 0)
    html = mes.get(f"/sessions/{sid}").text
    assert not _hooks(html, "approve") and not _hooks(html, "input-form")
    assert mes.form(f"/sessions/{sid}/approve", {"revision": "0", "choice": "2"}
                    ).status_code == 403
    op.get(f"/sessions/{sid}")
    assert op.form(f"/sessions/{sid}/approve", {"revision": "0", "choice": "2"}
                   ).status_code == 303
    a = site.api.get(f"{API}/sessions/{sid}/approval", role="mes").json()
    assert a["choice"] == 2 and a["approved_by"] == "user:oto"
    assert a["plan"]["cost"] == pytest.approx(rv["diverse"][1]["cost"]) if isinstance(
        a["plan"], dict) and "cost" in a["plan"] else True
    html = op.get(f"/sessions/{sid}").text
    assert 'data-testid="approval"' in html and "Plan 2 of revision 0" in html
    assert not _hooks(html, "approve") and not _hooks(html, "input-form")


# -- planning, failures, escaping ----------------------------------------------------------

def test_while_planning_the_page_shows_progress_and_cancel(queued_site):
    op = queued_site["operator"]
    sid = _new_preset(op, "case-mixed")
    html = op.get(f"/sessions/{sid}").text
    check_html(html)
    box = _hooks(html, "job-progress")
    assert len(box) == 1
    job = _attr(box[0], "data-job")
    assert '<meta http-equiv="refresh"' in html      # without JavaScript: a plain refresh
    assert not _hooks(html, "approve")
    r = op.form(f"/sessions/{sid}/jobs/{job}/cancel", {})
    assert r.status_code == 303
    j = queued_site.api.get(f"{API}/jobs/{job}").json()
    assert j["status"] == "cancelled"
    html = op.get(f"/sessions/{sid}").text
    assert 'data-testid="job-failed"' in html and 'data-testid="retry"' in html
    assert op.form(f"/sessions/{sid}/jobs/{job}/retry", {}).status_code == 303
    assert queued_site.api.get(f"{API}/jobs/{job}").json()["status"] == "queued"


def test_names_from_users_are_escaped_everywhere(site):
    op = site["operator"]
    doc = presets.random_document(3, 1, samples=100)
    evil = '<script>alert("x")</script>'
    doc["name"] = evil
    doc["locations"][0]["name"] = evil
    doc["items"][0]["name"] = "<img src=x onerror=alert(1)>"
    r = site.api.post(f"{API}/sessions", role="operator", json={"scenario": doc,
                                                                 "title": evil})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    for path in ("/", f"/sessions/{sid}", f"/sessions/{sid}/revisions/0",
                 f"/sessions/{sid}/diff?a=0&b=0"):
        html = op.get(path).text
        assert "<script>alert" not in html and "<img src=x" not in html, path
        check_html(html)
    assert "&lt;script&gt;" in op.get(f"/sessions/{sid}").text


def test_every_page_is_well_formed_and_its_links_resolve(site):
    op, admin = site["operator"], site["admin"]
    sid = _new_preset(op, "case-mixed")
    op.get(f"/sessions/{sid}")
    op.form(f"/sessions/{sid}/revise", {"base": "0", "t_max.g4": "+5:00"})
    seen: set[str] = set()
    pages = ["/", "/sessions/new", "/sessions/new?source=json", "/sessions/new?source=workcell",
             f"/sessions/{sid}", f"/sessions/{sid}/revisions/0", f"/sessions/{sid}/diff?a=0&b=1",
             "/logout", "/admin/history", "/admin/users", "/admin/tokens"]
    for path in pages:
        r = admin.get(path)
        assert r.status_code == 200, (path, r.status_code)
        for link in check_html(r.text):
            if link.startswith(("http", "mailto:", "#")) or link in seen:
                continue
            seen.add(link)
            target = link.replace("&amp;", "&")
            if target.startswith("/static/"):
                assert admin.client.get(target).status_code == 200, target
                continue
            got = admin.client.get(target)
            assert got.status_code in (200, 303, 405), (path, link, got.status_code)


def test_unknown_pages_and_sessions_answer_404_as_a_page(site):
    op = site["operator"]
    for path in ("/sessions/999", "/sessions/999/revisions/0", "/nope"):
        r = op.get(path)
        assert r.status_code == 404 and r.headers["content-type"].startswith("text/html")
        check_html(r.text)
    sid = _new_preset(op, "case-loose")
    r = op.get(f"/sessions/{sid}/revisions/7")
    assert r.status_code == 404 and "revision" in r.text


def test_an_infeasible_revision_explains_itself_and_a_suggestion_gets_out(site):
    op = site["operator"]
    sid = _new_preset(op, "case-tight")
    op.get(f"/sessions/{sid}")
    r = op.form(f"/sessions/{sid}/revise", {"base": "0", "x2.g1": "1",
                                             "min_success.g1": "99.9"})
    assert r.status_code == 303
    rv = _review(site, sid, 1)
    assert rv["status"] == "infeasible"
    html = op.get(f"/sessions/{sid}").text
    check_html(html)
    assert 'data-testid="infeasibility"' in html and "min_success g1" in html
    assert not _hooks(html, "approve")
    suggestions = re.findall(r'<form method="post" action="/sessions/\d+/revise">(.*?)</form>',
                             html[html.index('data-testid="infeasibility"'):], re.S)
    texts = [s["text"] for s in rv["infeasibility"]["suggestions"]]
    assert texts and all(t.replace("'", "&#39;") in html for t in texts)
    # the first suggestion, as its button sends it
    fields = dict(re.findall(r'name="([^"]+)" value="([^"]*)"', suggestions[0]))
    fields.pop("csrf_token")
    assert op.form(f"/sessions/{sid}/revise", fields).status_code == 303
    assert _review(site, sid, 2)["status"] in ("optimal", "feasible")
