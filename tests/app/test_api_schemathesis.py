"""schemathesis in-process over the OpenAPI document: no 5xx, and every
response matches its documented schema (a few examples per operation, an
admin token; jobs are queued and never planned here)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import schemathesis
from hypothesis import HealthCheck, Phase, settings
from schemathesis.checks import not_a_server_error, response_schema_conformance

from .conftest import make_api

_api = make_api(Path(tempfile.mkdtemp(prefix="fetchwise-fuzz-")), immediate=False)
# a session and a workcell to find, so that some requests get past the 404s
_api.post("/api/v1/sessions", json={"preset": "case-loose"})

schema = (schemathesis.openapi.from_asgi("/api/v1/openapi.json", _api.app,
                                         headers=_api.h("admin"))
          # a live event stream of a queued job never ends; revoking the
          # fuzzer's own token would end the run (both tested elsewhere)
          .exclude(path="/api/v1/jobs/{job_id}/events")
          .exclude(method="DELETE", path="/api/v1/tokens/{token_id}"))


@schema.parametrize()
@settings(max_examples=8, deadline=None, derandomize=True,
          phases=[Phase.explicit, Phase.generate],
          suppress_health_check=list(HealthCheck))
def test_no_server_error_and_responses_match_their_schema(case):
    case.call_and_validate(headers=_api.h("admin"),
                           checks=[not_a_server_error, response_schema_conformance])
