"""The service's commands (api.md section 1):

    fetchwise serve [--host H] [--port P]        the web app (uvicorn, app.main:create_app)
    fetchwise worker [--processes K]             a huey consumer (process workers) + the reaper
    fetchwise db upgrade                         alembic upgrade head
    fetchwise admin create-user NAME --role R [--password-stdin]
    fetchwise admin create-token NAME --role R   prints only the token
    fetchwise admin bootstrap                    first admin, tokens, the case study (scripts/run)
    fetchwise admin backup PATH [--force]        SQLite online backup (PostgreSQL: prints pg_dump)
    fetchwise admin restore PATH [--yes]         a backup back into place (checked first)
    fetchwise admin prune-jobs --older-than DAYS [--dry-run]   old superseded job rows

Settings come from FETCHWISE_* (app/config.py).  Usage errors exit 2 with a
message, as the planner's commands do.
"""

from __future__ import annotations

import argparse
import getpass
import logging
import os
import sys
from pathlib import Path
from typing import Optional, Sequence

from planner.cli import _positive_int  # the same check and message as the planner's options
from planner.search import usable_cpus

EXIT_OK, EXIT_ERROR, EXIT_USAGE = 0, 1, 2
# the BLAS/OpenMP pools are sized when numpy loads: one thread per process,
# the parallelism is the worker processes and the review's re-solve pool
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
ROOT = Path(__file__).resolve().parent.parent


def _port(text: str) -> int:
    n = _positive_int(text)
    if n > 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not at most 65535")
    return n


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fetchwise", description="Fetchwise web service commands.",
                                epilog="Exit status: 0 success, 1 error, 2 usage.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    s = sub.add_parser("serve", help="the web app (uvicorn)")
    s.add_argument("--host", help="default FETCHWISE_HOST (127.0.0.1)")
    s.add_argument("--port", type=_port, help="default FETCHWISE_PORT (8000)")

    w = sub.add_parser("worker", help="a job consumer (huey) and the reaper")
    w.add_argument("--processes", type=_positive_int, default=1, metavar="K",
                   help="worker processes (default 1); each review's re-solve pool gets "
                        "cores / K processes unless FETCHWISE_WORKERS is set")
    w.add_argument("--no-reaper", action="store_true",
                   help="do not run the reaper in this worker")

    d = sub.add_parser("db", help="the database")
    dsub = d.add_subparsers(dest="db_command", metavar="SUBCOMMAND", required=True)
    dsub.add_parser("upgrade", help="run the migrations (alembic upgrade head)")

    a = sub.add_parser("admin", help="users, tokens, backup, retention")
    asub = a.add_subparsers(dest="admin_command", metavar="SUBCOMMAND", required=True)
    cu = asub.add_parser("create-user", help="a person who logs in")
    cu.add_argument("name")
    cu.add_argument("--role", required=True, choices=("operator", "mes", "admin"))
    cu.add_argument("--password-stdin", action="store_true",
                    help="read the password from standard input (else prompted)")
    ct = asub.add_parser("create-token", help="a bearer token (printed once, stored hashed)")
    ct.add_argument("name")
    ct.add_argument("--role", required=True, choices=("operator", "mes", "admin"))
    asub.add_parser("bootstrap", help="on first use: the first admin, an operator's and an "
                                      "MES token, the three case-study sessions; prints how "
                                      "to log in (what scripts/run does)")
    bk = asub.add_parser("backup", help="a consistent copy of the database while the app "
                                        "runs (SQLite; PostgreSQL: prints the pg_dump command)")
    bk.add_argument("path")
    bk.add_argument("--force", action="store_true", help="replace PATH if it exists")
    rs = asub.add_parser("restore", help="put a backup in place of the database (stop the app "
                                         "and the workers first)")
    rs.add_argument("path")
    rs.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    pj = asub.add_parser("prune-jobs", help="delete finished job rows older than DAYS that a "
                                            "newer job of the same revision superseded")
    pj.add_argument("--older-than", type=_nonnegative_float, required=True, metavar="DAYS")
    pj.add_argument("--dry-run", action="store_true", help="only count them")
    return p


def _nonnegative_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not x >= 0 or x == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of days >= 0")
    return x


def main(args: Sequence[str]) -> int:
    try:
        ns = make_parser().parse_args(list(args))
    except SystemExit as e:  # argparse: 2 on a usage error, 0 for --help
        return int(e.code or 0)
    from .config import Settings

    settings = Settings()
    if ns.command == "serve":
        return cmd_serve(settings, host=ns.host, port=ns.port)
    if ns.command == "worker":
        return cmd_worker(settings, processes=ns.processes, reaper=not ns.no_reaper,
                          argv=list(args))
    if ns.command == "db":
        return cmd_db_upgrade(settings)
    if ns.admin_command == "bootstrap":
        from .bootstrap import bootstrap

        sys.stdout.write("\n".join(bootstrap(settings)) + "\n")
        return EXIT_OK
    if ns.admin_command == "backup":
        return cmd_backup(settings, ns.path, force=ns.force)
    if ns.admin_command == "restore":
        return cmd_restore(settings, ns.path, yes=ns.yes)
    if ns.admin_command == "prune-jobs":
        return cmd_prune_jobs(settings, days=ns.older_than, dry_run=ns.dry_run)
    if ns.admin_command == "create-user":
        return cmd_create_user(settings, ns.name, ns.role, password_stdin=ns.password_stdin)
    return cmd_create_token(settings, ns.name, ns.role)


def _err(msg: str) -> None:
    sys.stderr.write(f"fetchwise: {msg}\n")


# ---------------------------------------------------------------------------


def cmd_serve(settings, *, host: Optional[str], port: Optional[int]) -> int:
    import uvicorn

    from .ops import logging_config

    # every line (uvicorn's access log too) as FETCHWISE_LOG_FORMAT says (app/ops.py)
    uvicorn.run("app.main:create_app", factory=True, host=host or settings.host,
                port=port or settings.port, proxy_headers=False, log_level="info",
                log_config=logging_config(settings.log_format))
    return EXIT_OK


def cmd_worker(settings, *, processes: int, reaper: bool, argv: list[str]) -> int:
    if any(os.environ.get(v) != "1" for v in THREAD_VARS):
        # numpy is loaded already (the planner's CLI imports it): start again
        # with one BLAS/OpenMP thread per process
        env = dict(os.environ, **{v: "1" for v in THREAD_VARS})
        sys.stdout.flush()
        sys.stderr.flush()
        os.execve(sys.executable, [sys.executable, "-m", "app.cli", *argv], env)
    if settings.worker_nice:
        # planning is background work: on a machine it shares with the app,
        # the people and the MES reading come first (the pool inherits this)
        os.nice(settings.worker_nice)
    if settings.workers is None:
        # worker processes x pool size <= cores (architecture.md): the
        # cores this process may use (affinity, a container's CPU quota)
        os.environ["FETCHWISE_WORKERS"] = str(max(1, usable_cpus() // processes))
        from .config import Settings

        settings = Settings()
    from .ops import setup_logging

    setup_logging(settings.log_format)   # JSON lines or text (app/ops.py)
    if settings.huey_immediate:
        _err("FETCHWISE_HUEY_IMMEDIATE is set: there is no queue to consume")
        return EXIT_USAGE
    import multiprocessing

    from .worker.consumer import PlanningConsumer
    from .worker.queue import QueueURLError, get_tasks
    from .worker.reaper import reaper_process_main

    # the reaper is forked before the consumer starts any thread, and before
    # this process opens the queue (a child must not share its connection)
    reaper_proc = None
    if reaper:
        reaper_proc = multiprocessing.get_context("fork").Process(
            target=reaper_process_main, args=(settings,), name="fetchwise-reaper", daemon=True)
        reaper_proc.start()
    try:
        try:
            tasks = get_tasks(settings)
        except QueueURLError as e:
            _err(str(e))
            return EXIT_USAGE
        consumer = PlanningConsumer(tasks.huey, workers=processes, worker_type="process",
                                    periodic=False, initial_delay=0.05, backoff=1.2,
                                    max_delay=1.0, check_worker_health=True,
                                    health_check_interval=5)
        consumer.run()
    finally:
        if reaper_proc is not None and reaper_proc.is_alive():
            reaper_proc.terminate()
            reaper_proc.join(5)
    return EXIT_OK


def alembic_config(settings):
    from alembic.config import Config

    ini = ROOT / "alembic.ini"
    cfg = Config(str(ini)) if ini.exists() else Config()   # none in an installed wheel
    # the migrations are package data of app (app/migrations), so that an
    # installed wheel upgrades its database as a checkout does
    cfg.set_main_option("script_location", str(Path(__file__).resolve().parent / "migrations"))
    cfg.attributes["url"] = settings.db_url
    return cfg


def cmd_db_upgrade(settings) -> int:
    from alembic import command

    command.upgrade(alembic_config(settings), "head")
    return EXIT_OK


def _in_session(settings, fn):
    from .db import make_engine, make_sessionmaker, session_scope
    from .errors import AppError

    engine = make_engine(settings.db_url)
    try:
        with session_scope(make_sessionmaker(engine)) as db:
            return fn(db)
    except AppError as e:
        details = "; ".join(f"{x['loc']}: {x['msg']}" for x in e.errors)
        _err(f"{e.detail}" + (f" ({details})" if details else ""))
        return None
    finally:
        engine.dispose()


def cmd_create_user(settings, name: str, role: str, *, password_stdin: bool) -> int:
    from .auth import service as auth

    if password_stdin:
        password = sys.stdin.readline().rstrip("\r\n")
    else:
        try:
            password = getpass.getpass(f"password for {name}: ")
            again = getpass.getpass("again: ")
        except (EOFError, KeyboardInterrupt):
            _err("no password given")
            return EXIT_USAGE
        if password != again:
            _err("the passwords differ")
            return EXIT_USAGE
    if not password:
        _err("an empty password")
        return EXIT_USAGE
    user = _in_session(settings, lambda db: auth.create_user(db=db, name=name, role=role,
                                                             password=password).name)
    if user is None:
        return EXIT_USAGE
    sys.stderr.write(f"created user {user} ({role})\n")
    return EXIT_OK


def cmd_create_token(settings, name: str, role: str) -> int:
    from .auth import service as auth

    secret = _in_session(settings, lambda db: auth.create_token(db=db, name=name, role=role)[1])
    if secret is None:
        return EXIT_USAGE
    sys.stdout.write(secret + "\n")
    return EXIT_OK


# ---------------------------------------------------------------------------
# Backup, restore, retention (docs/api.md, Operations)


def cmd_backup(settings, path: str, *, force: bool) -> int:
    from .backup import BackupError, backup_sqlite, pg_commands, sqlite_path

    try:
        db_path = sqlite_path(settings.db_url)
        if db_path is None:
            dump, _ = pg_commands(settings.db_url, path)
            _err("the database is not SQLite: back it up with PostgreSQL's own client "
                 "(its major version matching the server's; the password from PGPASSWORD "
                 f"or ~/.pgpass):\n    {dump}")
            return EXIT_USAGE
        info = backup_sqlite(db_path, Path(path), overwrite=force)
    except (BackupError, OSError) as e:
        _err(str(e))
        return EXIT_USAGE if isinstance(e, BackupError) else EXIT_ERROR
    sys.stderr.write(f"backed up {db_path} to {path} ({info.describe()})\n")
    return EXIT_OK


def cmd_restore(settings, path: str, *, yes: bool) -> int:
    from .backup import BackupError, check_restorable, head_revision, pg_commands, restore_sqlite
    from .backup import sqlite_path

    cfg = alembic_config(settings)
    try:
        db_path = sqlite_path(settings.db_url)
        if db_path is None:
            _, restore = pg_commands(settings.db_url, path)
            _err("the database is not SQLite: stop the app and the workers, then restore "
                 f"with PostgreSQL's own client:\n    {restore}\nand run `fetchwise db "
                 "upgrade` if the dump is of an older revision")
            return EXIT_USAGE
        info = check_restorable(Path(path), cfg)
        sys.stderr.write(f"{path}: {info.describe()}\n")
        if not yes:
            if not sys.stdin.isatty():
                _err("restore replaces the database: pass --yes (with the app and the "
                     "workers stopped)")
                return EXIT_USAGE
            answer = input(f"replace {db_path} with it? Stop the app and the workers first. "
                           "Type yes: ")
            if answer.strip().lower() != "yes":
                _err("not restored")
                return EXIT_USAGE
        info = restore_sqlite(Path(path), db_path, cfg)
    except (BackupError, OSError, EOFError) as e:
        _err(str(e) or "no confirmation")
        return EXIT_USAGE if not isinstance(e, OSError) else EXIT_ERROR
    sys.stderr.write(f"restored {path} to {db_path} ({info.describe()})\n")
    head = head_revision(cfg)
    if info.revision != head:
        sys.stderr.write(f"the backup is at revision {info.revision}, this version's is "
                         f"{head}: run `fetchwise db upgrade` before starting the app\n")
    return EXIT_OK


def cmd_prune_jobs(settings, *, days: float, dry_run: bool) -> int:
    from datetime import timedelta

    from .jobs import service as jobs

    n = _in_session(settings, lambda db: jobs.prune(db=db, older_than=timedelta(days=days),
                                                    dry_run=dry_run))
    if n is None:
        return EXIT_ERROR
    what = "would remove" if dry_run else "removed"
    sys.stdout.write(f"{what} {n} job rows (finished more than {days:g} days ago, superseded "
                     "by a newer job of their revision)\n")
    return EXIT_OK
