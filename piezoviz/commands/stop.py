"""Stop the board of a bench: it halts at its next step boundary and drops its queue.

The step in progress completes (a step is the smallest motion a board
commands); nothing queued after it is executed.  The board answers with its
last executed step and pose, and reports the status ``stopped`` until a run
begins anew or ``piezoviz run --resume`` (with the same plan) continues the
stopped one.  Prints one line: where the board stopped.  A board in the middle
of a long step says how long it has left (its telemetry's ``eta_s``): the
command says so on stderr (``stopping after the step in progress, N s``) and
waits that long beyond ``--timeout``.  Exit 0 when the board stopped, 1 when no
board answered within ``--timeout`` s (or a long step's announced end).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Final

from piezoviz.options.numbers import positive_seconds
from piezoviz.options.transport import (
    add_transport_arguments,
    refuse_in_process,
    transport_from_args,
)
from piezoviz.runresult import BenchError
from piezoviz.unheard import no_board_hint
from transports.base import Transport
from transports.messages import Ack, Heartbeat, Stop, Telemetry
from transports.protocol import NO_RUN, Role, Status

DEFAULT_TIMEOUT_S = 5.0
#: How long past a long step's announced end the board has to say it stopped (s).
STEP_END_GRACE_S: Final = 2.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_transport_arguments(parser)
    parser.add_argument(
        "--timeout",
        type=positive_seconds,
        default=DEFAULT_TIMEOUT_S,
        metavar="S",
        help=f"give up when no board answers within S s (default {DEFAULT_TIMEOUT_S:g})",
    )


def stop_board(
    transport: Transport, timeout: float, on_wait: Callable[[Telemetry], None] | None = None
) -> tuple[Heartbeat, Ack | None]:
    """Send a Stop (of whatever run) and wait for the board's ``stopped`` heartbeat.

    Returns it with the ack of its last executed step (None if the ack did not come);
    :class:`~piezoviz.runresult.BenchError` when no board answers within ``timeout`` s, or
    :data:`STEP_END_GRACE_S` after the end of the long step a board said it is in (its
    telemetry's ``eta_s``: ``on_wait`` is called with the first such telemetry heard
    after the Stop went).  Sent again every 0.5 s while unanswered (a Stop is idempotent).
    """
    deadline = time.monotonic() + timeout
    ack: Ack | None = None
    sent_at = -1.0
    said = False
    while (now := time.monotonic()) < deadline:
        if now - sent_at >= 0.5 and transport.peer_alive() is not False:
            transport.send(Stop(NO_RUN))
            sent_at = now
        msg = transport.recv(min(0.1, deadline - now))
        if isinstance(msg, Telemetry) and msg.eta_s > 0 and sent_at >= 0:
            deadline = max(deadline, time.monotonic() + msg.eta_s + STEP_END_GRACE_S)
            if not said and on_wait is not None:
                on_wait(msg)
            said = True
        elif isinstance(msg, Ack) and sent_at >= 0:
            ack = msg
        elif (
            isinstance(msg, Heartbeat)
            and msg.role == Role.BOARD
            and msg.status == Status.STOPPED
            and sent_at >= 0
        ):
            if ack is None or ack.run != msg.run:  # the ack goes first: wait a moment for it
                end = time.monotonic() + 0.2
                while (left := end - time.monotonic()) > 0 and ack is None:
                    late = transport.recv(left)
                    if isinstance(late, Ack) and late.run == msg.run:
                        ack = late
            return msg, ack
    if said:
        raise BenchError(
            f"the board of bench {transport.bench!r} announced the end of its step in progress "
            f"but did not say it stopped within {STEP_END_GRACE_S:g} s of it"
        )
    raise BenchError(
        f"no board on bench {transport.bench!r} answered a Stop within {timeout:g} s; "
        f"{no_board_hint(transport)}"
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
    where = "no run" if heartbeat.run == NO_RUN else f"run {heartbeat.run:#010x}"
    pose = "" if ack is None else f", pose x={ack.x:.6f} y={ack.y:.6f} α={ack.alpha_deg:.6f}°"
    print(
        f"bench {args.bench} stopped: board {heartbeat.board:#010x}, {where} at step "
        f"{heartbeat.seq}{pose}",
        flush=True,
    )
    return 0
