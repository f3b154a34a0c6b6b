"""The browser reaches the live service: /healthz shows its JSON, and a path
that does not exist renders the app's 404 (whatever it is today)."""

from __future__ import annotations


def test_healthz_in_the_browser(live, page, shot):
    r = page.goto("/healthz")
    assert r is not None and r.status == 200
    assert r.url == live.url + "/healthz"
    assert '"status"' in page.locator("body").inner_text()
    shot(page, "healthz")


def test_an_unknown_path_renders_the_404(page, shot):
    r = page.goto("/no-such-page")
    assert r is not None and r.status == 404
    assert page.locator("body").inner_text().strip()
    shot(page, "not-found")
