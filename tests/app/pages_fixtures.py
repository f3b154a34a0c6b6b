"""Fixtures of the page tests: people with passwords, one browser-like
client each (its own cookie jar), signed in through the real /login form,
and form posts that carry the page's CSRF token as a browser's would."""

from __future__ import annotations

import re
from dataclasses import dataclass
from html.parser import HTMLParser
from typing import Any, Iterator, Optional

import pytest
from fastapi.testclient import TestClient

from app.auth import service as auth_service

from .conftest import Api, make_api

PASSWORD = "correct horse battery"
PEOPLE = {"admin": "ana", "operator": "oto", "mes": "mia"}   # role -> user name


class Person:
    """One signed-in browser: ``get``/``post`` keep its cookies; ``form``
    posts with the CSRF token of the last page it read."""

    def __init__(self, api: Api, name: str):
        self.api = api
        self.name = name
        self.client = TestClient(api.app, raise_server_exceptions=False,
                                 follow_redirects=False)
        self.csrf: Optional[str] = None

    def login(self, password: str = PASSWORD) -> Any:
        self.get("/login")
        r = self.form("/login", {"name": self.name, "password": password})
        assert r.status_code == 303, r.text
        return r

    def get(self, path: str, **kw: Any):
        r = self.client.get(path, **kw)
        m = re.search(r'<meta name="csrf-token" content="([^"]+)"', r.text)
        if m:
            self.csrf = m.group(1)
        return r

    def form(self, path: str, data: dict[str, Any] | list[tuple[str, Any]],
             *, csrf: bool = True, files: Any = None, follow: bool = False):
        items = list(data.items()) if isinstance(data, dict) else list(data)
        if csrf:
            if self.csrf is None:
                self.get("/login")
            items.append(("csrf_token", self.csrf))
        r = self.client.post(path, data=_to_form(items), files=files, follow_redirects=follow)
        m = re.search(r'<meta name="csrf-token" content="([^"]+)"', r.text or "")
        if m:
            self.csrf = m.group(1)
        return r


def _to_form(items: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in items:
        if k in out:
            if not isinstance(out[k], list):
                out[k] = [out[k]]
            out[k].append(v)
        else:
            out[k] = v
    return out


@dataclass
class Site:
    api: Api
    people: dict[str, Person]   # role -> signed-in person

    def __getitem__(self, role: str) -> Person:
        return self.people[role]

    def stranger(self) -> Person:
        return Person(self.api, "nobody")


def make_site(api: Api) -> Site:
    with api.db() as db:
        for role, name in PEOPLE.items():
            auth_service.create_user(db=db, name=name, role=role, password=PASSWORD)
        db.commit()
    people = {}
    for role, name in PEOPLE.items():
        p = Person(api, name)
        p.login()
        people[role] = p
    return Site(api, people)


@pytest.fixture
def site(tmp_path) -> Iterator[Site]:
    """The app (huey immediate: a job is planned within the request that made
    it) with an admin, an operator and an mes person, each signed in."""
    a = make_api(tmp_path)
    with a.client:
        yield make_site(a)
    a.app.state.engine.dispose()


@pytest.fixture
def queued_site(tmp_path) -> Iterator[Site]:
    """As ``site``, but jobs stay queued (no consumer)."""
    a = make_api(tmp_path, immediate=False)
    with a.client:
        yield make_site(a)
    a.app.state.engine.dispose()


class _Checker(HTMLParser):
    """Well-formedness of the HTML the pages write: every non-void element
    closed in order, ids unique, attributes not repeated."""

    VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta",
            "source", "track", "wbr", "path", "circle", "line", "rect", "polyline",
            "polygon", "ellipse", "stop", "use"}
    OPTIONAL_END = {"p", "li", "option", "tr", "td", "th", "thead", "tbody"}

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.problems: list[str] = []
        self.ids: set[str] = set()
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        names = [a for a, _ in attrs]
        if len(names) != len(set(names)):
            self.problems.append(f"<{tag}> repeats an attribute: {names}")
        d = dict(attrs)
        if "id" in d:
            if d["id"] in self.ids:
                self.problems.append(f"id {d['id']!r} twice")
            self.ids.add(d["id"])
        for key in ("href", "action", "src"):
            if d.get(key):
                self.links.append(d[key])
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):
        self.handle_starttag(tag, attrs)
        if tag not in self.VOID and self.stack and self.stack[-1] == tag:
            self.stack.pop()

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        while self.stack and self.stack[-1] != tag and self.stack[-1] in self.OPTIONAL_END:
            self.stack.pop()
        if not self.stack or self.stack[-1] != tag:
            self.problems.append(f"</{tag}> closes {self.stack[-1] if self.stack else 'nothing'}")
            return
        self.stack.pop()


def check_html(text: str) -> list[str]:
    """The links of a page (href, action, src), after asserting that it is
    well formed."""
    c = _Checker()
    c.feed(text)
    c.close()
    assert not c.problems, c.problems[:10]
    assert not [t for t in c.stack if t not in _Checker.OPTIONAL_END], c.stack
    return c.links
