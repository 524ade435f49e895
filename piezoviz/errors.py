"""Errors of the application layer, and how the command line reports them."""

from __future__ import annotations

import sys
import traceback

from planner.errors import PlanError
from transports.base import TransportError

#: exit codes
EXIT_FAILURE = 1  # the run itself failed (a board that never answered, steps unacknowledged)
EXIT_USAGE = 2  # usage and input errors


class PiezovizError(Exception):
    """An error of the application (board, recording, review); exit code 1."""

    exit_code = EXIT_FAILURE


class UsageError(PiezovizError):
    """Bad command line or input file; exit code 2."""

    exit_code = EXIT_USAGE


def report(exc: BaseException) -> int:
    """Print ``exc`` as one line on stderr and return its exit code.

    Errors we raise on purpose carry their own message; anything else is a bug,
    and still prints one line (set PIEZOVIZ_DEBUG=1 for the traceback).
    """
    import os

    if isinstance(exc, PlanError):
        print(f"piezoviz: plan error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if isinstance(exc, UsageError):
        print(f"{exc}", file=sys.stderr)
        return EXIT_USAGE
    if isinstance(exc, PiezovizError):
        print(f"piezoviz: {exc}", file=sys.stderr)
        return exc.exit_code
    if isinstance(exc, TransportError):
        print(f"piezoviz: transport error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    if os.environ.get("PIEZOVIZ_DEBUG"):
        traceback.print_exception(exc)
    print(f"piezoviz: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
    return EXIT_FAILURE
