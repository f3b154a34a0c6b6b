"""Benchmark of the web service over loopback: a real `fetchwise serve`
(uvicorn) and a real `fetchwise worker` (huey consumer) on a fresh data
directory (SQLite database and queue, the defaults).

Two tables:

* POST to review readable: a case-study session posted through the API,
  timed until its review answers 200, against `fetchwise review --json` of
  the same preset run in its own process (the service's overhead = the
  difference); best of --repeat.
* Reads under load: while the worker plans a hard session, C clients
  (threads, one HTTP connection each) read the session list, a session, a
  review and a job for --seconds seconds, each waiting --think seconds
  between two reads (a person's or an MES's pace; 0: back to back, which
  measures the service's capacity): requests per second, p50 / p95 / max
  latency and errors, per kind of read and in all.

Targets (issue 7): reads p95 < 50 ms with 20 clients while a job plans,
0 errors; POST to review readable at most 0.5 s more than the CLI.

    .venv/bin/python bench/api.py            # 20 clients, 30 s
    .venv/bin/python bench/api.py --quick    # 5 clients, 5 s
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tables import f_num, table  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FW = str(ROOT / ".venv" / "bin" / "fetchwise")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    """`fetchwise serve` and `fetchwise worker` on a temporary data dir."""

    def __init__(self, data_dir: Path):
        self.port = free_port()
        self.env = dict(os.environ, FETCHWISE_DATA_DIR=str(data_dir),
                        FETCHWISE_PORT=str(self.port), FETCHWISE_HEARTBEAT_S="1",
                        OMP_NUM_THREADS="1")
        self.url = f"http://127.0.0.1:{self.port}"
        subprocess.run([FW, "db", "upgrade"], env=self.env, check=True, capture_output=True)
        self.token = subprocess.run([FW, "admin", "create-token", "bench", "--role", "operator"],
                                    env=self.env, check=True, capture_output=True,
                                    text=True).stdout.strip()
        self.log = open(data_dir / "service.log", "w")
        self.procs = [
            subprocess.Popen([FW, "worker", "--processes", "1"], env=self.env,
                             stdout=self.log, stderr=subprocess.STDOUT),
            subprocess.Popen([FW, "serve", "--port", str(self.port)], env=self.env,
                             stdout=self.log, stderr=subprocess.STDOUT),
        ]
        self.headers = {"Authorization": f"Bearer {self.token}"}
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError("the app did not start (see service.log)")

    def close(self) -> None:
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        self.log.close()


def post_until_review(svc: Service, body: dict, client: httpx.Client) -> tuple[float, dict]:
    t0 = time.perf_counter()
    r = client.post(svc.url + "/api/v1/sessions", json=body, headers=svc.headers)
    r.raise_for_status()
    sid = r.json()["id"]
    while True:
        rv = client.get(f"{svc.url}/api/v1/sessions/{sid}/revisions/0/review",
                        headers=svc.headers)
        if rv.status_code == 200:
            return time.perf_counter() - t0, rv.json()
        if rv.status_code not in (202,):
            raise RuntimeError(f"review answered {rv.status_code}: {rv.text[:300]}")
        time.sleep(0.01)


def cli_review_s(preset: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([FW, "review", preset, "--json"], check=True, capture_output=True)
    return time.perf_counter() - t0


def reads_under_load(svc: Service, clients: int, seconds: float, sid: int, job: int,
                     hard_sid: int, think: float) -> dict[str, list[float]]:
    paths = {
        "sessions": "/api/v1/sessions?limit=20",
        "session": f"/api/v1/sessions/{sid}",
        "review": f"/api/v1/sessions/{sid}/revisions/0/review",
        "job": f"/api/v1/jobs/{job}",
        "planning": f"/api/v1/sessions/{hard_sid}",
    }
    kinds = list(paths)
    lat: dict[str, list[float]] = {k: [] for k in kinds}
    errors: dict[str, int] = {k: 0 for k in kinds}
    lock = threading.Lock()
    stop_at = time.monotonic() + seconds

    def client_loop(n: int) -> None:
        with httpx.Client(base_url=svc.url, headers=svc.headers, timeout=10) as c:
            i = n
            while time.monotonic() < stop_at:
                kind = kinds[i % len(kinds)]
                i += 1
                t0 = time.perf_counter()
                try:
                    ok = c.get(paths[kind]).status_code == 200
                except httpx.HTTPError:
                    ok = False
                dt = time.perf_counter() - t0
                with lock:
                    lat[kind].append(dt)
                    errors[kind] += not ok
                if think:
                    time.sleep(think)

    threads = [threading.Thread(target=client_loop, args=(n,)) for n in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    lat["_errors"] = [float(errors[k]) for k in kinds]  # type: ignore[assignment]
    return lat


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))] if xs else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="5 clients for 5 s, one repeat")
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--think", type=str, default="0.25,0",
                    help="seconds each client waits between two reads, one load table per "
                         "value (default 0.25,0: a person's or an MES's pace, and back to "
                         "back, the service's capacity)")
    args = ap.parse_args()
    if args.quick:
        args.clients, args.seconds, args.repeat = 5, 5.0, 1

    with tempfile.TemporaryDirectory(prefix="fetchwise-bench-") as tmp:
        svc = Service(Path(tmp))
        try:
            client = httpx.Client(timeout=30)
            rows = []
            readable: dict[str, float] = {}
            for preset in ("case-loose", "case-tight", "case-mixed"):
                api = min(post_until_review(svc, {"preset": preset}, client)[0]
                          for _ in range(args.repeat))
                cli = min(cli_review_s(preset) for _ in range(args.repeat))
                readable[preset] = api - cli
                rows.append([preset, f_num(api, ".3f"), f_num(cli, ".3f"),
                             f_num(api - cli, "+.3f"), f_num(api / cli, ".2f")])
            print("POST to review readable (best of %d): the API against `fetchwise review "
                  "--json` in its own process" % args.repeat)
            print(table(["preset", "API s", "CLI s", "overhead s", "ratio"], rows, {1, 2, 3, 4}))
            print()

            # a session to read, and a hard one that keeps the worker planning
            _, doc = post_until_review(svc, {"preset": "case-mixed"}, client)
            sessions = client.get(svc.url + "/api/v1/sessions", headers=svc.headers).json()
            sid = sessions["items"][0]["id"]
            rev = client.get(f"{svc.url}/api/v1/sessions/{sid}/revisions/0",
                             headers=svc.headers).json()
            job = rev["job"]["id"] if isinstance(rev.get("job"), dict) else rev.get("job")
            sys.path.insert(0, str(ROOT))
            from planner.presets import random_document

            hard = client.post(svc.url + "/api/v1/sessions", headers=svc.headers, json={
                "scenario": random_document(14, 2, window_minutes=(10, 25))}).json()
            time.sleep(0.5)
            targets = []
            for think in [float(x) for x in args.think.split(",")]:
                lat = reads_under_load(svc, args.clients, args.seconds, sid, job, hard["id"],
                                       think)
                errors = lat.pop("_errors")
                planning = client.get(f"{svc.url}/api/v1/sessions/{hard['id']}",
                                      headers=svc.headers).json()["status"]
                rows = []
                every: list[float] = []
                for (kind, xs), err in zip(lat.items(), errors):
                    every += xs
                    rows.append([kind, str(len(xs)), f_num(len(xs) / args.seconds, ".0f"),
                                 f_num(pct(xs, 50) * 1e3, ".1f"), f_num(pct(xs, 95) * 1e3, ".1f"),
                                 f_num(max(xs) * 1e3 if xs else None, ".1f"), str(int(err))])
                rows.append(["all", str(len(every)), f_num(len(every) / args.seconds, ".0f"),
                             f_num(pct(every, 50) * 1e3, ".1f"),
                             f_num(pct(every, 95) * 1e3, ".1f"),
                             f_num(max(every) * 1e3, ".1f"), str(int(sum(errors)))])
                pace = (f"each waiting {think:g} s between reads" if think
                        else "back to back (the capacity)")
                print(f"Reads under load: {args.clients} clients for {args.seconds:g} s, {pace}, "
                      f"while the worker plans a 14-goal session (still '{planning}' at the end)")
                print(table(["read", "requests", "per s", "p50 ms", "p95 ms", "max ms", "errors"],
                            rows, {1, 2, 3, 4, 5, 6}))
                print()
                p95 = pct(every, 95) * 1e3
                targets.append([f"reads p95 < 50 ms, 0 errors ({pace})",
                                f"{p95:.1f} ms, {int(sum(errors))} errors",
                                "PASS" if p95 < 50 and not sum(errors) else "MISS"])
            worst = max(readable.values())
            print("Targets")
            print(table(["target", "measured", "result"], targets + [
                ["POST to review readable <= CLI + 0.5 s", f"worst overhead {worst:+.3f} s",
                 "PASS" if worst <= 0.5 else "MISS"],
            ], set()))
        finally:
            svc.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
