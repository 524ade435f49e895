"""Stop the board of a bench and wait for its answer: the one Stop of piezoviz.

A Stop halts a board at its next step boundary (the step in progress
completes) and drops its queue; the board answers with an ack of its last
executed step and a heartbeat whose status is ``stopped``.  A board in the
middle of a long step says how long it has left (its telemetry's ``eta_s``),
and the wait grows by that much.  ``piezoviz stop`` and the lab page
(:mod:`piezoviz.lab`) both stop a bench through :func:`stop_board`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Final

from piezoviz.runresult import BenchError
from piezoviz.unheard import no_board_hint
from transports.base import Transport
from transports.messages import Ack, Heartbeat, Stop, Telemetry
from transports.protocol import NO_RUN, Role, Status

__all__ = [
    "DEFAULT_TIMEOUT_S",
    "STEP_END_GRACE_S",
    "BoardInFaultError",
    "describe_stop",
    "stop_board",
]

#: How long a Stop waits for its board's answer unless told (s).
DEFAULT_TIMEOUT_S: Final = 5.0
#: How long past a long step's announced end the board has to say it stopped (s).
STEP_END_GRACE_S: Final = 2.0


class BoardInFaultError(BenchError):
    """The board answered a Stop with ``fault``: it executes nothing more (nor stops)."""


def stop_board(
    transport: Transport, timeout: float, on_wait: Callable[[Telemetry], None] | None = None
) -> tuple[Heartbeat, Ack | None]:
    """Send a Stop (of whatever run) and wait for the board's ``stopped`` heartbeat.

    Returns it with the ack of its last executed step (None if the ack did not come);
    :class:`~piezoviz.runresult.BenchError` when no board answers within ``timeout`` s, or
    :data:`STEP_END_GRACE_S` after the end of the long step a board said it is in (its
    telemetry's ``eta_s``: ``on_wait`` is called with the first such telemetry heard
    after the Stop went); :class:`BoardInFaultError` when the board says ``fault``
    instead (a state file it cannot save: it has stopped executing, and will never say
    ``stopped``).  Sent again every 0.5 s while unanswered (a Stop is idempotent).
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
        elif isinstance(msg, Heartbeat) and msg.role == Role.BOARD and sent_at >= 0:
            if msg.status == Status.FAULT:
                raise BoardInFaultError(
                    f"the board {msg.board:#010x} of bench {transport.bench!r} is in fault "
                    f"after step {msg.seq}: it executes nothing more (see its own output for why)"
                )
            if msg.status != Status.STOPPED:
                continue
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


def describe_stop(heartbeat: Heartbeat, ack: Ack | None) -> str:
    """Where a board stopped, in one line: ``board 0x..., run 0x... at step N, pose x=...``."""
    where = "no run" if heartbeat.run == NO_RUN else f"run {heartbeat.run:#010x}"
    pose = "" if ack is None else f", pose x={ack.x:.6f} y={ack.y:.6f} α={ack.alpha_deg:.6f}°"
    return f"board {heartbeat.board:#010x}, {where} at step {heartbeat.seq}{pose}"
