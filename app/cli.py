"""The ``fetchwise`` command: the planner's commands (``solve``, ``review``,
``refine``, ...; planner/cli.py) and the service's (``serve``, ``worker``,
``db``, ``admin``).  The service's commands live here because the planner
must not import the app."""

from __future__ import annotations

import sys
from typing import Optional, Sequence

from planner import cli as planner_cli

SERVICE_COMMANDS = ("serve", "worker", "db", "admin")


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in SERVICE_COMMANDS:
        from . import commands  # the web stack is imported only when needed

        return commands.main(args)
    status = planner_cli.main(args)
    if args[:1] in (["-h"], ["--help"]):
        sys.stdout.write("\nthe web service: fetchwise serve | worker | db upgrade | admin "
                         "(each with --help)\n")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
