"""A person who mistypes a path is told what is there: under /api in the
error shape of every other API answer, naming where the API is; elsewhere
as a page; the root is the sessions page (sign-in first)."""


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
