"""Browser tests: Debian's chromium (/usr/bin/chromium, which scripts/test
installs when it is missing), driven by pytest-playwright, against a live
service: a real ``fetchwise serve`` on loopback and a real ``fetchwise worker``
on their own temporary data dir (tests/live.py), one per pytest(-xdist) worker
process, started when its first browser test needs it and stopped at the end.
Playwright never downloads a browser of its own.

Writing a page test
-------------------
The fixtures:

* ``live`` (session): the ``tests.live.Service``; ``live.url`` is its root.
  People who log in: ``admin`` (role admin) and ``op`` (operator), their
  passwords in ``live.passwords[name]``; an MES bearer token named
  ``viewer-mes`` in ``live.tokens["mes"]`` (``live.client("mes")`` is httpx
  on /api/v1 with it, to make sessions the pages then show).
* ``page``, ``context``, ``browser`` ... (pytest-playwright's; playwright
  and the browser here per module, see below): a fresh context (no
  cookies) per test.  ``base_url`` is ``live.url``, so
  ``page.goto("/login")`` works; the viewport is the desktop one (1280x900).
* ``viewport``: ask for it to change the page's size; the desktop size
  unless parametrized, e.g. both sizes:
  ``@pytest.mark.parametrize("viewport", ["tablet", "desktop"], indirect=True)``
  (``VIEWPORTS``: tablet 768x1024, desktop 1280x900).  A whole context at
  a size: ``@pytest.mark.browser_context_args(viewport={"width": 768, "height": 1024})``.
* ``shot(page, name)``: a full-page PNG screenshot, saved as
  ``test-artifacts/browser/<module>.<test>[-<params>].<name>.png`` under the
  repository root (the test's id keeps names unique across xdist workers;
  CI keeps the directory as an artifact); returns the path.  A failing test
  that used ``page`` is also shot, as ``....FAILED.png``.

For example, signing in as ``op`` (test_walkthrough.py's ``sign_in``)::

    from playwright.sync_api import expect

    def test_sessions_after_sign_in(live, page, shot):
        page.goto("/login")
        page.get_by_label("Name").fill("op")
        page.get_by_label("Password").fill(live.passwords["op"])
        page.get_by_role("button", name="Sign in").click()
        expect(page.get_by_role("button", name="Sign out")).to_be_visible()
        shot(page, "sessions")

The service is shared by the tests of one xdist worker: make what a test
needs (a session, a revision) in the test, and do not count rows others made.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright

from tests.live import ROOT, Service

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-quic",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
]
VIEWPORTS = {"tablet": {"width": 768, "height": 1024},
             "desktop": {"width": 1280, "height": 900}}
ARTIFACTS = ROOT / "test-artifacts" / "browser"

# people and tokens of the live service
USERS = {"admin": "admin", "op": "operator"}   # name -> role
TOKENS = {"mes": "viewer-mes"}                  # role -> token name


# Playwright's sync API marks its asyncio loop as running in the main thread
# from start to stop, between its calls too: while it runs, asyncio.run()
# refuses to start and code that looks for a running loop finds it.  Under
# pytest-playwright's session scope that would last for every later test of
# the same xdist worker (the app's tests among them), so playwright, and the
# browser with it, live for one module of browser tests here instead (about
# 1 s to start each).  browser_context_args is rebuilt rather than extended:
# pytest-playwright's asks for its session-scoped playwright.


@pytest.fixture(scope="module")
def playwright():
    with sync_playwright() as pw:
        yield pw


@pytest.fixture(scope="module")
def browser_type(playwright, browser_name):
    return getattr(playwright, browser_name)


@pytest.fixture(scope="module")
def launch_browser(browser_type_launch_args, browser_type):
    def launch(**kwargs):
        return browser_type.launch(**{**browser_type_launch_args, **kwargs})

    return launch


@pytest.fixture(scope="module")
def browser(launch_browser):
    browser = launch_browser()
    yield browser
    browser.close()


@pytest.fixture(scope="session")
def browser_type_launch_args(browser_type_launch_args):
    if not os.access(CHROMIUM, os.X_OK):
        pytest.fail(f"{CHROMIUM} is missing: the browser tests need Debian's chromium "
                    "(scripts/test installs it; or: apt-get install chromium fonts-dejavu-core)",
                    pytrace=False)
    headless = browser_type_launch_args.get("headless", True)
    args = [a for a in CHROMIUM_ARGS if headless or a != "--headless"]
    return {**browser_type_launch_args, "executable_path": CHROMIUM, "headless": headless,
            "args": args}


@pytest.fixture(scope="module")
def browser_context_args(playwright, device, base_url):
    args = dict(playwright.devices[device]) if device else {}
    return {"viewport": VIEWPORTS["desktop"], **args, "base_url": base_url}


@pytest.fixture(scope="session")
def live(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("live"), tokens=TOKENS)
    try:
        for name, role in USERS.items():
            svc.create_user(name, role)
        svc.start()
        yield svc
    finally:
        svc.close()


@pytest.fixture(scope="session")
def base_url(live) -> str:
    return live.url


@pytest.fixture
def viewport(request, page) -> str:
    name = getattr(request, "param", "desktop")
    page.set_viewport_size(VIEWPORTS[name])
    return name


def _test_id(item) -> str:
    """module.test[-params] of a test, safe as a file name (pytest-playwright's
    browser_name left out: there is only chromium)."""
    params = getattr(getattr(item, "callspec", None), "id", "")
    params = "-".join(p for p in params.split("-") if p != "chromium") if params else ""
    name = f"{item.module.__name__.rsplit('.', 1)[-1]}.{item.originalname}"
    if params:
        name += f"-{params}"
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _screenshot(page, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(path), full_page=True)
    return path


@pytest.fixture
def shot(request):
    prefix = _test_id(request.node)
    taken: set[str] = set()

    def take(page, name: str) -> Path:
        assert re.fullmatch(r"[A-Za-z0-9_-]+", name), \
            f"a screenshot's name is letters, digits, _ and -: {name!r}"
        assert name not in taken, f"screenshot {name!r} taken twice in {request.node.nodeid}"
        taken.add(name)
        return _screenshot(page, ARTIFACTS / f"{prefix}.{name}.png")

    return take


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    if report.when == "call" and report.failed:
        page = getattr(item, "funcargs", {}).get("page")
        if page is not None and not page.is_closed():
            try:
                path = _screenshot(page, ARTIFACTS / f"{_test_id(item)}.FAILED.png")
                report.sections.append(("screenshot", str(path.relative_to(ROOT))))
            except Exception as e:  # a crashed browser: the failure itself says more
                report.sections.append(("screenshot", f"none: {e}"))
    return report
