"""Load benchmark over loopback: C concurrent clients against two
`fetchwise serve` processes while a `fetchwise worker` plans 4 jobs, on
SQLite (database and queue, the defaults) and on PostgreSQL with a Redis
queue (the machine's servers; a database and a huey name of its own,
dropped and deleted at the end).

Each client owns one session and talks to one of the two apps (every other
client to the other): it reads the session, its planned review, its job and
the session list in turn, waiting --think seconds between two requests (an
operator's tablet or an MES polling), and posts one revision every 10 s
(alternately relaxing a deadline and setting it back: the first is planned
by the worker, the later ones reuse a stored review of the same scenario).
Meanwhile the worker (2 processes, a re-solve pool of 1 each: 2 = the
cores) plans 4 larger sessions posted at the start.  After --seconds the
clients stop; the jobs are given up to 120 s more to finish.

Printed per database: requests, throughput, p50 / p95 / p99 / max latency
and errors per kind and for all reads; jobs done.  Target (issue 9): p95 of
reads < 100 ms, 0 errors, every job done: PASS or MISS.  Bounded: --clients
threads for --seconds seconds, loopback only.

    .venv/bin/python bench/load.py                 # 50 clients, 60 s, both databases
    .venv/bin/python bench/load.py --quick         # 10 clients, 10 s
    .venv/bin/python bench/load.py --db postgres --seconds 30
"""

from __future__ import annotations

import argparse
import os
import random
import secrets
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Optional

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tables import f_num, table  # noqa: E402
from api import free_port, pct  # noqa: E402  (bench/api.py)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
FW = str(ROOT / ".venv" / "bin" / "fetchwise")
API = "/api/v1"
PG_ADMIN = os.environ.get("FETCHWISE_TEST_PG", "postgresql://postgres@127.0.0.1:5432/postgres")
REDIS_URL = os.environ.get("FETCHWISE_TEST_REDIS", "redis://127.0.0.1:6379/0")
REVISION_EVERY_S = 10.0
READS = ("session", "review", "job", "sessions")


class Deployment:
    """Two apps and one worker on one database and queue."""

    def __init__(self, kind: str, data_dir: Path, *, worker_processes: int = 2,
                 env: Optional[dict] = None):
        self.kind = kind
        self.data_dir = data_dir
        self.db_name = self.queue_name = None
        base = {k: v for k, v in os.environ.items() if not k.startswith("FETCHWISE_")}
        self.env = dict(base, FETCHWISE_DATA_DIR=str(data_dir), FETCHWISE_HEARTBEAT_S="1",
                        FETCHWISE_WORKERS="1", OMP_NUM_THREADS="1", **(env or {}))
        if kind == "postgres":
            import psycopg

            self.db_name = f"fw_bench_{secrets.token_hex(5)}"
            self.queue_name = f"fwbench{secrets.token_hex(5)}"
            with psycopg.connect(PG_ADMIN, autocommit=True) as c:
                c.execute(f'CREATE DATABASE "{self.db_name}"')
            host = PG_ADMIN.split("://", 1)[1].rsplit("/", 1)[0]
            self.env.update(FETCHWISE_DATABASE_URL=f"postgresql+psycopg://{host}/{self.db_name}",
                            FETCHWISE_QUEUE_URL=REDIS_URL, FETCHWISE_QUEUE_NAME=self.queue_name)
        self.db_url = self.env.get("FETCHWISE_DATABASE_URL",
                                   f"sqlite:///{data_dir.resolve() / 'fetchwise.db'}")
        self._run(["db", "upgrade"])
        self.token = self._run(["admin", "create-token", "bench", "--role", "operator"]).strip()
        self.headers = {"Authorization": f"Bearer {self.token}"}
        self.log = open(data_dir / "service.log", "w")
        self.procs: list[subprocess.Popen] = []
        self.urls = []
        for _ in range(2):
            port = free_port()
            self.procs.append(self._popen(["serve", "--port", str(port)]))
            self.urls.append(f"http://127.0.0.1:{port}")
        for url in self.urls:
            self._wait_up(url)

    def _run(self, args: list[str]) -> str:
        return subprocess.run([FW, *args], env=self.env, check=True, capture_output=True,
                              text=True, cwd=str(ROOT)).stdout

    def _popen(self, args: list[str]) -> subprocess.Popen:
        return subprocess.Popen([FW, *args], env=self.env, stdout=self.log,
                                stderr=subprocess.STDOUT, cwd=str(ROOT),
                                start_new_session=True)

    def _wait_up(self, url: str) -> None:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError(f"the app at {url} did not start (see {self.data_dir}/service.log)")

    def start_worker(self, processes: int) -> None:
        self.procs.append(self._popen(["worker", "--processes", str(processes)]))

    def job_counts(self) -> dict[str, int]:
        from sqlalchemy import func, select

        from app.db import make_engine
        from app.jobs.models import Job

        engine = make_engine(self.db_url)
        try:
            with engine.connect() as c:
                return dict(c.execute(select(Job.status, func.count()).group_by(Job.status)).all())
        finally:
            engine.dispose()

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.log.close()
        if self.db_name:
            import psycopg
            import redis

            with psycopg.connect(PG_ADMIN, autocommit=True) as c:
                c.execute(f'DROP DATABASE IF EXISTS "{self.db_name}" WITH (FORCE)')
            r = redis.Redis.from_url(REDIS_URL)
            keys = list(r.scan_iter(match=f"*{self.queue_name}*", count=1000))
            if keys:
                r.delete(*keys)


def wait_planned(d: Deployment, c: httpx.Client, sid: int, n: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        r = c.get(f"{d.urls[0]}{API}/sessions/{sid}/revisions/{n}/review", headers=d.headers)
        if r.status_code == 200:
            return
        time.sleep(0.1)
    raise RuntimeError(f"session {sid} revision {n} was not planned in {timeout} s")


def run_one(kind: str, args) -> dict:
    from planner.presets import random_document

    with tempfile.TemporaryDirectory(prefix=f"fetchwise-load-{kind}-") as tmp:
        d = Deployment(kind, Path(tmp))
        try:
            d.start_worker(args.worker_processes)
            c = httpx.Client(timeout=30)
            # each client's own session, planned before the clock starts
            doc = random_document(4, 11, samples=200)
            t_max = doc["goals"][0]["t_max"]
            sessions = []
            for i in range(args.clients):
                r = c.post(f"{d.urls[i % 2]}{API}/sessions", headers=d.headers,
                           json={"scenario": doc, "title": f"client {i}"})
                r.raise_for_status()
                sessions.append(r.json()["id"])
            for sid in sessions:
                wait_planned(d, c, sid, 0, 120)
            jobs0 = {}
            for sid in sessions:
                rev = c.get(f"{d.urls[0]}{API}/sessions/{sid}/revisions/0",
                            headers=d.headers).json()
                jobs0[sid] = rev["job"]["id"]
            before = d.job_counts()
            # the 4 jobs that plan during the run (each a few seconds alone)
            big = [random_document(9, s, samples=300, window_minutes=(10, 25))
                   for s in range(1, 5)]
            for i, b in enumerate(big):
                c.post(f"{d.urls[i % 2]}{API}/sessions", headers=d.headers,
                       json={"scenario": b, "title": f"plans {i}"}).raise_for_status()
            lat: dict[str, list[float]] = {k: [] for k in (*READS, "revision")}
            errors: dict[str, int] = {k: 0 for k in lat}
            samples: list[str] = []
            lock = threading.Lock()
            t_start = time.monotonic()
            stop_at = t_start + args.seconds
            rng = random.Random(1)
            offsets = [rng.uniform(0, REVISION_EVERY_S) for _ in sessions]

            def client(i: int, sid: int) -> None:
                url = d.urls[i % 2] + API
                paths = {"session": f"/sessions/{sid}",
                         "review": f"/sessions/{sid}/revisions/0/review",
                         "job": f"/jobs/{jobs0[sid]}",
                         "sessions": "/sessions?limit=20"}
                base, n, k = 0, 0, i
                next_rev = t_start + offsets[i]
                with httpx.Client(base_url=url, headers=d.headers, timeout=15) as h:
                    while time.monotonic() < stop_at:
                        if time.monotonic() >= next_rev:
                            what = "revision"
                            n += 1
                            body = {"base": base, "inputs": [
                                {"kind": "x1", "goal": "g1",
                                 "t_max": t_max + (60 if n % 2 else 0)}]}
                            fn = lambda: h.post(f"/sessions/{sid}/revisions", json=body)  # noqa
                            ok_codes = (201,)
                            next_rev += REVISION_EVERY_S
                        else:
                            what = READS[k % len(READS)]
                            k += 1
                            fn = lambda: h.get(paths[what])  # noqa
                            ok_codes = (200,)
                        t0 = time.perf_counter()
                        try:
                            r = fn()
                            ok = r.status_code in ok_codes
                            if ok and what == "revision":
                                base = r.json()["number"]
                            bad = None if ok else f"{what} {r.status_code} {r.text[:120]}"
                        except httpx.HTTPError as e:
                            ok, bad = False, f"{what} {type(e).__name__}"
                        dt = time.perf_counter() - t0
                        with lock:
                            lat[what].append(dt)
                            errors[what] += not ok
                            if bad and len(samples) < 5:
                                samples.append(bad)
                        time.sleep(args.think)

            threads = [threading.Thread(target=client, args=(i, sid))
                       for i, sid in enumerate(sessions)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            wall = time.monotonic() - t_start
            at_end = d.job_counts()
            # every job (the 4, the clients' revisions) given up to 120 s more
            drain_t0 = time.monotonic()
            while time.monotonic() - drain_t0 < 120:
                counts = d.job_counts()
                if not counts.get("queued") and not counts.get("running"):
                    break
                time.sleep(0.5)
            drained = time.monotonic() - drain_t0
            final = d.job_counts()
            c.close()
        finally:
            d.close()
    total = sum(final.values())
    return {"kind": kind, "lat": lat, "errors": errors, "wall": wall, "samples": samples,
            "jobs_total": total, "jobs_new": total - sum(before.values()),
            "jobs_done_at_end": at_end.get("succeeded", 0) - before.get("succeeded", 0),
            "jobs_done": final.get("succeeded", 0), "jobs_bad": total - final.get("succeeded", 0),
            "drain_s": drained}


def report(res: dict, args) -> list[str]:
    lat, errors, wall = res["lat"], res["errors"], res["wall"]
    rows = []
    reads: list[float] = []
    for kind, xs in lat.items():
        if kind in READS:
            reads += xs
        rows.append([kind, str(len(xs)), f_num(len(xs) / wall, ".1f"),
                     f_num(pct(xs, 50) * 1e3, ".1f"), f_num(pct(xs, 95) * 1e3, ".1f"),
                     f_num(pct(xs, 99) * 1e3, ".1f"), f_num(max(xs) * 1e3 if xs else None, ".1f"),
                     str(errors[kind])])
    every = [x for xs in lat.values() for x in xs]
    read_err = sum(errors[k] for k in READS)
    for name, xs, err in (("all reads", reads, read_err),
                          ("all", every, sum(errors.values()))):
        rows.append([name, str(len(xs)), f_num(len(xs) / wall, ".1f"),
                     f_num(pct(xs, 50) * 1e3, ".1f"), f_num(pct(xs, 95) * 1e3, ".1f"),
                     f_num(pct(xs, 99) * 1e3, ".1f"), f_num(max(xs) * 1e3 if xs else None, ".1f"),
                     str(err)])
    label = ("SQLite (database and queue)" if res["kind"] == "sqlite"
             else "PostgreSQL + Redis queue")
    print(f"{label}: {args.clients} clients for {wall:.0f} s against 2 app processes, "
          f"each waiting {args.think:g} s between requests, one revision per client per "
          f"{REVISION_EVERY_S:g} s; worker --processes {args.worker_processes} planning 4 "
          "9-goal sessions and the revisions")
    print(table(["request", "count", "per s", "p50 ms", "p95 ms", "p99 ms", "max ms", "errors"],
                rows, {1, 2, 3, 4, 5, 6, 7}))
    print(f"jobs: {res['jobs_new']} during the run (4 sessions + revisions), "
          f"{res['jobs_done_at_end']} done when the clients stopped, all "
          f"{res['jobs_done']}/{res['jobs_total']} succeeded {res['drain_s']:.1f} s later"
          + (f", {res['jobs_bad']} not" if res["jobs_bad"] else ""))
    if res["samples"]:
        print("first errors: " + "; ".join(res["samples"]))
    p95 = pct(reads, 95) * 1e3
    ok = p95 < 100 and not sum(errors.values()) and not res["jobs_bad"]
    line = (f"target {res['kind']}: reads p95 < 100 ms, 0 errors, every job done: "
            f"p95 {p95:.1f} ms, {sum(errors.values())} errors, "
            f"{res['jobs_done']}/{res['jobs_total']} jobs -> {'PASS' if ok else 'MISS'}")
    print(line)
    print()
    return [line]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="10 clients for 10 s")
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--think", type=float, default=0.5,
                    help="seconds each client waits between two requests (default 0.5)")
    ap.add_argument("--db", default="sqlite,postgres",
                    help="comma-separated: sqlite, postgres (default both)")
    ap.add_argument("--worker-processes", type=int, default=2)
    args = ap.parse_args()
    if args.quick:
        args.clients, args.seconds = 10, 10.0
    if not 1 <= args.clients <= 200 or not 0 < args.seconds <= 600:
        ap.error("--clients 1..200, --seconds up to 600")
    lines = []
    for kind in args.db.split(","):
        lines += report(run_one(kind.strip(), args), args)
    print("\n".join(lines))
    return 0 if all(line.endswith("PASS") for line in lines) else 1


if __name__ == "__main__":
    sys.exit(main())
