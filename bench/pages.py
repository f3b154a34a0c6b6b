"""Benchmark of the review page, server side: a real `fetchwise serve`
(uvicorn) and `fetchwise worker` on a fresh data dir (SQLite, the defaults),
a signed-in person's browser-like client (httpx, one keep-alive connection)
on loopback.

For the case study (6 goals) and a 12-goal session, the review page
`/sessions/{id}` is read --repeat times: time to first byte (the response
head arrives: the page is rendered before it is sent) and full (the whole
body read), median and p95, and its size; against two baselines read the
same way in the same run: `/healthz` (the bare cost of a request) and the
review's JSON from the API (`/api/v1/.../review`, the same stored data
without the page).  In-process, the parts of one render: the stored reads,
the view (review_view: goals, plans, pictures) and the template.

Targets (issue 8): median full render at most 100 ms for the case study,
250 ms for 12 goals.

    .venv/bin/python bench/pages.py            # 50 reads each
    .venv/bin/python bench/pages.py --quick    # 10 reads each
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tables import f_num, table  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from api import Service  # noqa: E402

from planner.presets import random_document  # noqa: E402

FW = str(Path(sys.executable).with_name("fetchwise"))
PASSWORD = "bench-pages-password"


def wait_review(client: httpx.Client, url: str, sid: int) -> None:
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        r = client.get(f"{url}/api/v1/sessions/{sid}/revisions/0/review")
        if r.status_code == 200:
            return
        if r.status_code != 202:
            raise RuntimeError(f"review answered {r.status_code}: {r.text[:300]}")
        time.sleep(0.05)
    raise RuntimeError("the review did not come")


def timed(client: httpx.Client, url: str, n: int) -> tuple[list[float], list[float], int]:
    ttfb, full = [], []
    size = 0
    for _ in range(n):
        t0 = time.perf_counter()
        with client.stream("GET", url) as r:
            t1 = time.perf_counter()
            body = r.read()
            t2 = time.perf_counter()
        if r.status_code != 200:
            raise RuntimeError(f"{url} answered {r.status_code}")
        ttfb.append(t1 - t0)
        full.append(t2 - t0)
        size = len(body)
    return ttfb, full, size


def p95(xs: list[float]) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(0.95 * (len(s) - 1))))]


def in_process_parts(data_dir: Path, sid: int, n: int) -> dict[str, float]:
    """Median ms of the parts of one render, in this process, on the same
    database: the stored reads, review_view, the template."""
    os.environ["FETCHWISE_DATA_DIR"] = str(data_dir)
    from app.config import Settings
    from app.db import make_engine, make_sessionmaker
    from app.sessions import pages, service
    from app.sessions.models import PlanningSession
    from app.web import templates

    settings = Settings(data_dir=data_dir)
    factory = make_sessionmaker(make_engine(settings.db_url))
    reads, views, renders = [], [], []
    for _ in range(n):
        with factory() as db:
            t0 = time.perf_counter()
            s = db.get(PlanningSession, sid)
            rev = service.revision_row(db=db, session=s, number=s.current_revision)
            revd = service.revision_dict(db, rev)
            doc, _ = service.review_of(db=db, session=s, number=s.current_revision)
            revisions = service.list_revisions(db=db, session=s)
            t1 = time.perf_counter()
            view = pages.review_view(scenario=rev.scenario, document=doc.document, plan_k=1)
            t2 = time.perf_counter()
            templates.get_template("review.html").render(
                session=service.session_dict(s), rev=revd, n=s.current_revision,
                current=s.current_revision, read_only=False, is_current=True, view=view,
                job=None, progress={}, failed=None, approval=None, revisions=revisions,
                scenario_goals=pages._scenario_goals(rev.scenario), form={}, form_errors={},
                general_errors=[], banner=None, relax_step=300.0, planning=False,
                user=None, can_operate=True, is_admin=False, csrf_token="x",
                csrf_field="csrf_token")
            t3 = time.perf_counter()
        reads.append(t1 - t0)
        views.append(t2 - t1)
        renders.append(t3 - t2)
    return {"reads": 1000 * statistics.median(reads), "view": 1000 * statistics.median(views),
            "template": 1000 * statistics.median(renders)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--quick", action="store_true", help="10 reads each")
    args = ap.parse_args()
    n = 10 if args.quick else args.repeat
    cases = [("case-mixed", 6, {"preset": "case-mixed"}, 100.0),
             ("random-12-0", 12, {"scenario": random_document(12, 0, samples=1000)}, 250.0)]
    rows, parts_rows = [], []
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp)
        svc = Service(data)
        try:
            subprocess.run([FW, "admin", "create-user", "bench", "--role", "operator",
                            "--password-stdin"], env=svc.env, input=PASSWORD + "\n",
                           text=True, check=True, capture_output=True)
            api = httpx.Client(headers=svc.headers, timeout=60)
            browser = httpx.Client(timeout=60)
            page = browser.get(svc.url + "/login")
            csrf = page.text.split('name="csrf-token" content="', 1)[1].split('"', 1)[0]
            r = browser.post(svc.url + "/login", data={"name": "bench", "password": PASSWORD,
                                                       "csrf_token": csrf})
            assert r.status_code == 303, r.text
            sids = {}
            for name, goals, body, _ in cases:
                r = api.post(svc.url + "/api/v1/sessions", json=dict(body, title=name))
                r.raise_for_status()
                sids[name] = r.json()["id"]
                wait_review(api, svc.url, sids[name])
            base_ttfb, base_full, _ = timed(browser, svc.url + "/healthz", n)
            base = statistics.median(base_full)
            rows.append(["/healthz (baseline)", "-", str(n),
                         f_num(1000 * statistics.median(base_ttfb), ".1f"),
                         f_num(1000 * statistics.median(base_full), ".1f"),
                         f_num(1000 * p95(base_full), ".1f"), "-", "1.0", "-", "-"])
            for name, goals, _, target in cases:
                sid = sids[name]
                j_ttfb, j_full, j_size = timed(
                    api, f"{svc.url}/api/v1/sessions/{sid}/revisions/0/review", n)
                rows.append([f"{name} review JSON", str(goals), str(n),
                             f_num(1000 * statistics.median(j_ttfb), ".1f"),
                             f_num(1000 * statistics.median(j_full), ".1f"),
                             f_num(1000 * p95(j_full), ".1f"), f"{j_size / 1024:.0f}",
                             f_num(statistics.median(j_full) / base, ".1f"), "-", "-"])
                t, f, size = timed(browser, f"{svc.url}/sessions/{sid}", n)
                med = 1000 * statistics.median(f)
                rows.append([f"{name} review page", str(goals), str(n),
                             f_num(1000 * statistics.median(t), ".1f"), f_num(med, ".1f"),
                             f_num(1000 * p95(f), ".1f"), f"{size / 1024:.0f}",
                             f_num(statistics.median(f) / base, ".1f"), f"{target:.0f}",
                             "PASS" if med <= target else "MISS"])
                parts = in_process_parts(data, sid, n)
                parts_rows.append([name, str(goals), f_num(parts["reads"], ".1f"),
                                   f_num(parts["view"], ".1f"), f_num(parts["template"], ".1f"),
                                   f_num(sum(parts.values()), ".1f")])
        finally:
            svc.close()
    print("Review page over loopback (ms; ratio = median full / median full of /healthz)")
    print(table(["read", "goals", "n", "ttfb med", "full med", "full p95", "KiB", "ratio",
                 "target", "result"], rows, right={1, 2, 3, 4, 5, 6, 7, 8}))
    print()
    print("One render in process (median ms)")
    print(table(["session", "goals", "stored reads", "review_view", "template", "total"],
                parts_rows, right={1, 2, 3, 4, 5}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
