"""The operator's walk through the pages in Debian's chromium against a real
uvicorn and a real huey consumer on loopback: sign in, a session from a
preset, its review appearing, plans compared, a skipped goal forced with x2
and x4 (then attempted), the largest saving relaxed with one click (Plan 1
then costs less), undo, Plan 2 approved and read back through the API;
the admin's history and CSV; an operator kept out of the admin pages; a
form without its CSRF token refused.  And live progress: server-sent
events, the polling fallback, and a plain refresh without JavaScript."""

from __future__ import annotations

import csv
import io
import re

import httpx
import pytest
from playwright.sync_api import Page, expect

from planner.presets import random_document

# plans in a few seconds on this machine: its progress is visible
SLOW = random_document(7, 2, samples=1000, window_minutes=(10, 25))
WAIT_MS = 90_000


def sign_in(page: Page, live, name: str) -> None:
    page.goto("/login")
    page.get_by_label("Name").fill(name)
    page.get_by_label("Password").fill(live.passwords[name])
    page.get_by_role("button", name="Sign in").click()
    expect(page.get_by_role("button", name="Sign out")).to_be_visible()


def wait_review(page: Page, revision: int) -> None:
    expect(page.locator("h1")).to_contain_text(f"revision {revision}", timeout=WAIT_MS)
    page.wait_for_selector("[data-testid=summary]", timeout=WAIT_MS)


def plan_cost(page: Page, k: int) -> float:
    text = page.locator(f'[data-testid=plan-column][data-plan="{k}"] .cost').inner_text()
    return float(text.replace(",", ""))


def session_id(page: Page) -> int:
    m = re.search(r"/sessions/(\d+)", page.url)
    assert m, page.url
    return int(m.group(1))


def api(live, role: str = "mes") -> httpx.Client:
    return httpx.Client(base_url=live.url + "/api/v1", timeout=30,
                        headers={"Authorization": f"Bearer {live.tokens[role]}"})


def test_the_operators_walk(live, page, shot, browser):
    sign_in(page, live, "op")
    shot(page, "sessions")

    # a session from a preset; the review appears by itself
    page.get_by_role("link", name="New session").first.click()
    page.get_by_label(re.compile("case-mixed")).check()
    page.locator("button.primary[value=create]").click()
    wait_review(page, 0)
    page.wait_for_selector("[data-testid=floor-map]")
    sid = session_id(page)
    shot(page, "review")

    # compare plans: one column each, Plan 1 the cheapest; Plan 2 on the map
    columns = page.locator("[data-testid=plan-column]")
    n_plans = columns.count()
    assert n_plans >= 2
    costs = [plan_cost(page, k) for k in range(1, n_plans + 1)]
    assert costs[0] == min(costs)
    assert page.locator("[data-testid=goal-row]").count() == 6
    page.get_by_role("link", name="Show Plan 2").click()
    expect(page).to_have_url(re.compile(r"plan=2"))
    expect(page.locator('[data-testid=plan-column][data-plan="2"]')).to_have_class(
        re.compile("selected"))
    shot(page, "plan-2")

    # force a goal the robot skips: x2 (must do) and x4 (at least 50 %)
    skipped = [r.get_attribute("data-goal") for r in
               page.locator("[data-testid=goal-row]").all()
               if "person" in r.locator("td").nth(1).inner_text()]
    assert skipped, "Plan 1 of revision 0 leaves no goal to the person"
    gid = skipped[0]
    form = page.get_by_test_id("input-form")
    form.get_by_label(f"robot must do {gid}").check()
    form.get_by_label(f"minimum success of {gid} in percent").fill("50")
    form.get_by_label("Note").fill("the robot takes it")
    form.get_by_role("button", name="Plan again with these inputs").click()
    wait_review(page, 1)
    row = page.locator(f'[data-testid=goal-row][data-goal="{gid}"]')
    expect(row).to_contain_text("must do")
    assert re.fullmatch(r"\d+", row.locator("td").nth(1).inner_text().strip())
    shot(page, "forced")

    # relax the deadline with the largest saving: a new revision, Plan 1 cheaper
    rows = page.locator("[data-testid=sensitivity-row]")
    savings = [float(rows.nth(i).get_attribute("data-saving") or "-1")
               for i in range(rows.count())]
    assert savings[0] == max(savings) > 0
    before = plan_cost(page, 1)
    rows.first.get_by_test_id("relax").click()
    wait_review(page, 2)
    after = plan_cost(page, 1)
    assert after < before, (before, after)

    # undo: revision 3 is revision 1's constraints again (the relax undone)
    page.get_by_test_id("undo").click()
    wait_review(page, 3)
    with api(live) as c:
        revs = c.get(f"/sessions/{sid}/revisions").json()
    assert revs[3]["undo_of"] == 2 and revs[3]["constraints"] == revs[1]["constraints"]
    expect(page.get_by_test_id("revision-list").get_by_test_id("revision-row")).to_have_count(4)
    # each of its cells lays out as a table cell (a flex cell drew its own
    # rule, short of its row's, past the table's edge)
    displays = page.locator("[data-testid=revision-list] :is(th, td)").evaluate_all(
        "els => els.map(e => getComputedStyle(e).display)")
    assert set(displays) == {"table-cell"}, displays

    # approve Plan 2 (the page asks first) and read it through the API
    page.once("dialog", lambda d: d.accept())
    page.locator('[data-testid=approve][data-choice="2"]').click()
    expect(page.get_by_test_id("approval")).to_contain_text("Plan 2 of revision 3")
    shot(page, "approved")
    with api(live) as c:
        a = c.get(f"/sessions/{sid}/approval").json()
        review = c.get(f"/sessions/{sid}/revisions/3/review").json()
    assert a["choice"] == 2 and a["revision"] == 3 and a["approved_by"] == "user:op"
    assert a["cost"]["total"] == pytest.approx(review["diverse"][1]["cost"])

    # an operator cannot open the admin pages
    r = page.goto("/admin/history")
    assert r is not None and r.status == 403

    # the admin sees all of it in the history and the CSV
    admin = browser.new_context(base_url=live.url, viewport={"width": 1280, "height": 900})
    try:
        ap = admin.new_page()
        sign_in(ap, live, "admin")
        ap.goto(f"/admin/history?session={sid}")
        body = ap.locator("main").inner_text()
        assert "approved Plan 2 of revision 3" in body
        assert body.count("user:op") >= 4 or body.count("op") >= 4
        shot(ap, "history")
        r = ap.request.get(f"/admin/history.csv?session={sid}")
        assert r.status == 200 and r.headers["content-type"].startswith("text/csv")
        rows = list(csv.DictReader(io.StringIO(r.text())))
        kinds = [(x["kind"], x["revision"]) for x in rows]
        assert kinds.count(("approval", "3")) == 1
        assert {("revision", str(n)) for n in range(4)} <= set(kinds)
    finally:
        admin.close()


def test_a_form_without_its_csrf_token_is_refused(live, page, shot):
    sign_in(page, live, "op")
    page.goto("/sessions/new")
    page.evaluate("document.querySelectorAll('input[name=csrf_token]')"
                  ".forEach(e => e.remove())")
    page.locator("button.primary[value=create]").click()
    expect(page.locator("h1")).to_contain_text("Form expired")
    shot(page, "refused")
    with api(live) as c:
        titles = [s["title"] for s in c.get("/sessions?limit=200").json()["items"]]
    assert "csrf-probe" not in titles


def _post_slow(live, title: str) -> int:
    """A session that plans for a second or two; its own world samples (an
    equal scenario would reuse a stored review at once)."""
    scenario = dict(SLOW, simulation=dict(SLOW.get("simulation", {}),
                                          seed=sum(map(ord, title)) % 10_000))
    with api(live) as c:
        r = c.post("/sessions", json={"scenario": scenario, "title": title})
        assert r.status_code == 201, r.text
        return r.json()["id"]


@pytest.mark.parametrize("mode", ["sse", "polling"])
def test_live_progress_then_the_review(live, page, shot, mode):
    if mode == "polling":      # a browser (or a proxy) without server-sent events
        page.add_init_script("delete window.EventSource")
    sign_in(page, live, "op")
    sid = _post_slow(live, f"live-{mode}")
    page.goto(f"/sessions/{sid}")
    box = page.get_by_test_id("job-progress")
    expect(box).to_be_visible()
    # the box follows the job (running, a phase, nodes) without a reload ...
    expect(box).to_have_attribute("data-status", "running", timeout=WAIT_MS)
    # ... and so does the revision's row below it (it was rendered queued)
    expect(page.locator("[data-testid=revision-row] [data-job-badge]")).to_have_text("running")
    expect(box.locator('[data-field="phase"]')).not_to_have_text(
        re.compile("waiting for a worker"), timeout=WAIT_MS)
    shot(page, "progress")
    # ... and the page shows the review when it is ready
    page.wait_for_selector("[data-testid=floor-map]", timeout=WAIT_MS)
    expect(page.get_by_test_id("job-progress")).to_have_count(0)


def test_without_javascript_the_page_refreshes_itself(live, browser):
    context = browser.new_context(base_url=live.url, java_script_enabled=False)
    try:
        page = context.new_page()
        sign_in(page, live, "op")
        sid = _post_slow(live, "no-js")
        page.goto(f"/sessions/{sid}")
        assert page.locator("noscript").count() >= 1
        page.wait_for_selector("[data-testid=floor-map]", timeout=WAIT_MS)
    finally:
        context.close()


@pytest.mark.parametrize("viewport", ["tablet", "desktop"], indirect=True)
def test_the_review_at_both_widths(live, page, shot, viewport):
    sign_in(page, live, "op")
    with api(live) as c:
        sid = c.post("/sessions", json={"preset": "case-loose"}).json()["id"]
    page.goto(f"/sessions/{sid}")
    page.wait_for_selector("[data-testid=floor-map]", timeout=WAIT_MS)
    # nothing wider than the window: no sideways scrolling of the page
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= page.viewport_size["width"] + 1, width
    # every control has a name a screen reader reads
    unnamed = page.evaluate("""() => [...document.querySelectorAll(
        'input:not([type=hidden]), select, textarea, button')].filter(e => {
          const label = e.labels && e.labels.length ? e.labels[0].innerText.trim() : '';
          return !(label || e.getAttribute('aria-label') || (e.innerText || '').trim()
                   || e.getAttribute('aria-hidden') === 'true');
        }).map(e => e.outerHTML.slice(0, 80))""")
    assert not unnamed, unnamed
    shot(page, f"review-{viewport}")
