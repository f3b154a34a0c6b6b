"""A live service for the tests that speak to it from outside: a real
``fetchwise serve`` (uvicorn on loopback, a free port) and a real ``fetchwise
worker`` consumer as subprocesses on one temporary data dir (SQLite database
and queue, the defaults).  Used by tests/app/test_e2e.py (over HTTP with
httpx) and tests/browser/ (with a real browser).

    svc = Service(tmp_path)                     # db upgrade, an MES and an operator token
    svc.create_user("op", "operator", "pw")     # a person who logs in
    svc.start_app(); svc.start_worker()         # or svc.start()
    with svc.client("mes") as mes: ...          # httpx on /api/v1 with that role's token
    svc.close()                                 # SIGTERM, then SIGKILL of each group
"""

from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Mapping, Optional

import httpx

from tests.app.worker_fixtures import wait_for

ROOT = Path(__file__).resolve().parents[1]
FETCHWISE = str(Path(sys.executable).with_name("fetchwise"))
API = "/api/v1"

# the bearer tokens a Service makes unless told otherwise: role -> token name
DEFAULT_TOKENS = {"mes": "e2e-mes", "operator": "e2e-operator"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    """The app and the worker as subprocesses on one data dir.  Each runs in
    its own process group; stop() sends SIGTERM, waits, then SIGKILLs the
    group (a worker's processes and reaper with it).

    ``tokens`` maps a role to the name of the bearer token made for it
    (``self.tokens[role]`` is its secret, ``client(role)`` uses it); people
    made by ``create_user`` are in ``self.passwords`` (name -> password)."""

    def __init__(self, data_dir: Path, tokens: Optional[Mapping[str, str]] = None):
        self.data_dir = data_dir
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        base = {k: v for k, v in os.environ.items() if not k.startswith("FETCHWISE_")}
        self.env = dict(base, FETCHWISE_DATA_DIR=str(data_dir), FETCHWISE_WORKERS="1",
                        FETCHWISE_HEARTBEAT_S="0.5", FETCHWISE_SOLVE_TIME_LIMIT="20")
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: list = []
        self.passwords: dict[str, str] = {}
        self.run(["db", "upgrade"])
        self.tokens = {role: self.create_token(name, role)
                       for role, name in (DEFAULT_TOKENS if tokens is None else tokens).items()}

    def run(self, args: list[str], timeout: float = 60,
            input: Optional[str] = None) -> subprocess.CompletedProcess:
        r = subprocess.run([FETCHWISE, *args], env=self.env, cwd=str(ROOT), capture_output=True,
                           text=True, timeout=timeout, input=input)
        assert r.returncode == 0, r.stderr
        return r

    def create_token(self, name: str, role: str) -> str:
        """``fetchwise admin create-token NAME --role ROLE``: the token's secret."""
        return self.run(["admin", "create-token", name, "--role", role]).stdout.strip()

    def create_user(self, name: str, role: str, password: Optional[str] = None) -> str:
        """``fetchwise admin create-user NAME --role ROLE --password-stdin``
        (a random password unless given); returns the password, also kept in
        ``self.passwords[name]``."""
        if password is None:
            password = secrets.token_urlsafe(12)
        self.run(["admin", "create-user", name, "--role", role, "--password-stdin"],
                 input=password + "\n")
        self.passwords[name] = password
        return password

    def _start(self, name: str, args: list[str]) -> subprocess.Popen:
        assert name not in self.procs or self.procs[name].poll() is not None
        log = open(self.data_dir / f"{name}.log", "ab")
        self.logs.append(log)
        p = subprocess.Popen([FETCHWISE, *args], env=self.env, cwd=str(ROOT), stdout=log,
                             stderr=subprocess.STDOUT, start_new_session=True)
        self.procs[name] = p
        return p

    def start_app(self) -> None:
        p = self._start("app", ["serve", "--port", str(self.port)])

        def up():
            assert p.poll() is None, f"fetchwise serve exited ({p.returncode}):\n{self.log('app')}"
            try:
                return httpx.get(self.url + "/healthz", timeout=1).status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(up, 20, what="fetchwise serve", step=0.1)

    def start_worker(self) -> None:
        self._start("worker", ["worker", "--processes", "1"])

    def start(self) -> None:
        """The app (once it answers /healthz) and one worker."""
        self.start_app()
        self.start_worker()

    def stop(self, name: str, timeout: float = 10) -> int | None:
        """SIGTERM, then SIGKILL of the group after ``timeout``; the exit code
        of a graceful stop, else None."""
        p = self.procs.get(name)
        if p is None:
            return None
        code = None
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                code = p.wait(timeout)
            except subprocess.TimeoutExpired:
                code = None
        else:
            code = p.returncode
        try:  # children (the worker's processes, its reaper) may outlive it
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        if p.poll() is None:
            p.wait(5)
        return code

    def close(self) -> None:
        for name in list(self.procs):
            self.stop(name)
        for log in self.logs:
            log.close()

    def client(self, role: str) -> httpx.Client:
        return httpx.Client(base_url=self.url + API, timeout=10,
                            headers={"Authorization": f"Bearer {self.tokens[role]}"})

    def log(self, name: str) -> str:
        return (self.data_dir / f"{name}.log").read_text(errors="replace")
