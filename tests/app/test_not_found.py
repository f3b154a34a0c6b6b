"""A person who opens the service's root or mistypes a path is told where
the API is, in the error shape of every other answer."""


def test_an_unknown_path_names_where_the_api_is(api):
    for path in ("/", "/api/v2/sessions", "/sessions"):
        r = api.client.get(path)
        assert r.status_code == 404
        assert r.headers["content-type"].startswith("application/problem+json")
        body = r.json()
        assert body["status"] == 404 and path in body["detail"] and "/api/v1" in body["detail"]
