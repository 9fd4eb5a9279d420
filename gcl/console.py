"""Progress lines for people: stderr, one line each (stdout carries the results)."""

from __future__ import annotations

import sys


def log(message: str) -> None:
    """One progress line on stderr (stdout carries the results)."""
    print(message, file=sys.stderr, flush=True)
