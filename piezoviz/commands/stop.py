"""Stop the board of a bench: it halts at its next step boundary and drops its queue.

The step in progress completes (a step is the smallest motion a board
commands); nothing queued after it is executed.  The board answers with its
last executed step and pose, and reports the status ``stopped`` until a run
begins anew or ``piezoviz run --resume`` (with the same plan) continues the
stopped one.  Prints one line: where the board stopped.  A board in the middle
of a long step says how long it has left (its telemetry's ``eta_s``): the
command says so on stderr (``stopping after the step in progress, N s``) and
waits that long beyond ``--timeout``.  Exit 0 when the board stopped, 1 when no
board answered within ``--timeout`` s (or a long step's announced end), or it
answered that it is in fault.
"""

from __future__ import annotations

import argparse
import sys

from piezoviz.driver import STOP_TIMEOUT_S, describe_stop, stop_board
from piezoviz.options.numbers import positive_seconds
from piezoviz.options.transport import (
    add_transport_arguments,
    refuse_in_process,
    transport_from_args,
)
from transports.messages import Telemetry
from transports.protocol import Role


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_transport_arguments(parser)
    parser.add_argument(
        "--timeout",
        type=positive_seconds,
        default=STOP_TIMEOUT_S,
        metavar="S",
        help=f"give up when no board answers within S s (default {STOP_TIMEOUT_S:g})",
    )


def run(args: argparse.Namespace) -> int:
    refuse_in_process(args, "piezoviz stop", "a board is never in the same process as stop")

    def waiting(tel: Telemetry) -> None:
        print(
            f"piezoviz stop: board {tel.board:#010x} of bench {args.bench} is stopping after "
            f"the step in progress, {tel.eta_s:.1f} s",
            file=sys.stderr,
            flush=True,
        )

    with transport_from_args(args, Role.PLANNER) as transport:
        heartbeat, ack = stop_board(transport, args.timeout, waiting)
    print(f"bench {args.bench} stopped: {describe_stop(heartbeat, ack)}", flush=True)
    return 0
