"""``fetchwise serve | worker | db | admin``: not yet built."""

from __future__ import annotations

import sys


def main(args: list[str]) -> int:
    sys.stderr.write(f"fetchwise {args[0]}: the web service is not built yet\n")
    return 2
