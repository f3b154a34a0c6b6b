"""A session made through the API holds the same plans and costs as
``fetchwise review --json`` on the same scenario (run as a subprocess)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from planner import presets

from .conftest import small_scenario

KEYS = ("status", "best", "diverse", "band_size", "sensitivity", "skipped")
FETCHWISE = Path(sys.executable).with_name("fetchwise")


def without_times(x):
    if isinstance(x, dict):
        return {k: without_times(v) for k, v in x.items() if k not in ("elapsed_s", "elapsed")}
    if isinstance(x, list):
        return [without_times(v) for v in x]
    return x


def case_mixed():
    doc = presets.preset_document("case-mixed")
    doc["simulation"] = dict(doc.get("simulation", {}), samples=200)
    return doc


@pytest.mark.parametrize("make_doc", [small_scenario, case_mixed], ids=["small", "case-mixed"])
def test_api_review_equals_cli_review(api, tmp_path, make_doc):
    doc = make_doc()
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(doc))
    cli = subprocess.run([str(FETCHWISE), "review", "--json", "--workers", "1", str(path)],
                         capture_output=True, text=True, timeout=300, check=True)
    expected = json.loads(cli.stdout)
    r = api.post("/api/v1/sessions", json={"scenario": doc})
    assert r.status_code == 201, r.text
    got = api.get(f"/api/v1/sessions/{r.json()['id']}/revisions/0/review")
    assert got.status_code == 200
    review = got.json()
    assert review["revision"] == 0
    for key in KEYS:
        assert without_times(review[key]) == without_times(expected[key]), key
