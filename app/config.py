"""Settings from the environment (prefix ``FETCHWISE_``) or a ``.env`` file
(api.md section 1).  Secrets never live in the repository: the secret key is
generated once and kept in the data directory when it is not given."""

from __future__ import annotations

import os
import secrets
from functools import cached_property
from pathlib import Path
from typing import Literal, Optional

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="FETCHWISE_", env_file=".env",
                                      extra="ignore")

    data_dir: Path = Field(Path("./var"), description="where the SQLite files and the key live")
    database_url: Optional[str] = Field(None, description="SQLAlchemy URL of the database")
    queue_url: Optional[str] = Field(None, description="huey storage: sqlite:///..., redis://..., "
                                                       "or a postgresql URL")
    host: str = "127.0.0.1"
    port: int = 8000
    secret_key: Optional[str] = Field(None, description="signs session cookies; generated once "
                                                        "and kept in the data dir when unset")
    admin_password: Optional[str] = Field(None, description="the first admin's password")
    solve_time_limit: float = Field(60.0, gt=0, description="seconds per search of a job")
    search_memory_bytes: Optional[int] = Field(
        None, gt=0, description="bytes of sample times a job's search may hold: beyond it "
        "the search sheds the open nodes of larger bound (keeping their least bound as its "
        "proven bound), and stops with its best plan and gap (stopped_by memory) only when "
        "that cannot help; unset: the planner's 1.25 GiB")
    heartbeat_s: float = Field(5.0, gt=0)
    stale_s: float = Field(30.0, gt=0)
    workers: Optional[int] = Field(None, ge=1, description="processes for a review's re-solves; "
                                   "with 2 or more, the scenario's own solve uses a second "
                                   "process too: its local search beside the branch and bound "
                                   "(9 to 15 goals) or a second local search beside its own "
                                   "(16 or more), then the branch and bound's partner")
    worker_nice: int = Field(10, ge=0, le=19, description="how much lower the planning "
                             "workers' CPU priority is than the app's (0: the same)")
    max_body_bytes: int = 1 << 20
    https_only: bool = Field(False, description="send the pages' cookies only over HTTPS "
                             "(set it behind a TLS proxy)")
    queue_name: str = "fetchwise"
    webhook_retry_delays: list[float] = Field(
        [5, 30, 120, 600, 3600], min_length=1,
        description="seconds before each retry of a webhook delivery that failed; "
                    "len + 1 attempts in all (JSON list, e.g. [5, 30])")
    webhook_timeout_s: float = Field(5.0, gt=0, description="seconds a webhook "
                                     "receiver has to answer one delivery")
    huey_immediate: bool = Field(False, description="run jobs in the web process (tests only)")
    # operations (app/ops.py, docs/api.md "Operations")
    log_format: Literal["json", "text"] = Field("json", description="the service's log lines: "
                                                "one JSON object each, or text for people")
    metrics_token: Optional[str] = Field(None, description="the bearer token a Prometheus "
                                         "scraper sends to GET /metrics")
    metrics_job_window_s: float = Field(3600.0, gt=0, description="fetchwise_job_run_seconds "
                                        "covers the jobs finished in this many seconds")

    def ensure_data_dir(self) -> Path:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        return self.data_dir

    @cached_property
    def db_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{self.ensure_data_dir().resolve() / 'fetchwise.db'}"

    @cached_property
    def q_url(self) -> str:
        if self.queue_url:
            return self.queue_url
        return f"sqlite:///{self.ensure_data_dir().resolve() / 'queue.db'}"

    @cached_property
    def key(self) -> str:
        if self.secret_key:
            return self.secret_key
        path = self.ensure_data_dir() / "secret_key"
        if not path.exists():
            write_secret(path, secrets.token_urlsafe(48))
        return path.read_text().strip()


def write_secret(path: Path, text: str) -> bool:
    """Create ``path`` holding ``text``, readable by its owner only from the
    start (mode 600 at creation, never wider), and appearing whole: written
    to a private temporary file, then hard-linked into place, so that a
    reader never sees it half written.  False when ``path`` existed already
    (another process made it first; its content stands)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
        return True
    finally:
        tmp.unlink()


def get_settings() -> Settings:
    return Settings()
