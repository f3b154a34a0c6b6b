"""A database that does not answer gives a clear 503 (problem+json under
/api, an HTML page elsewhere), with Retry-After, never a 500: here the
app's sessions are pointed at a PostgreSQL port where nothing listens, as
while the database restarts.  (The real restart, with recovery, is
tests/distributed/test_pg_restart.py.)"""

from __future__ import annotations

from app.db import make_engine, make_sessionmaker

from .pages_fixtures import site  # noqa: F401

DEAD = "postgresql+psycopg://postgres@127.0.0.1:9/nothing?connect_timeout=2"


def _database_goes_away(api) -> None:
    api.app.state.sessionmaker = make_sessionmaker(make_engine(DEAD))


def test_api_answers_503_problem_json_while_the_database_is_down(site):  # noqa: F811
    api = site.api
    assert api.get("/api/v1/sessions", role="mes").status_code == 200
    _database_goes_away(api)
    r = api.get("/api/v1/sessions", role="mes")
    assert r.status_code == 503, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.headers["retry-after"] == "2"
    body = r.json()
    assert body["status"] == 503 and body["title"] == "Service unavailable"
    assert "database" in body["detail"] and "psycopg" not in r.text  # no driver internals
    r = api.post("/api/v1/sessions", role="mes", json={"preset": "case-mixed"})
    assert r.status_code == 503, r.text


def test_a_page_answers_an_html_503_while_the_database_is_down(site):  # noqa: F811
    person = site["operator"]
    assert person.get("/").status_code == 200
    _database_goes_away(site.api)
    r = person.get("/")
    assert r.status_code == 503, r.text
    assert r.headers["content-type"].startswith("text/html")
    assert "database" in r.text and "Traceback" not in r.text
