"""The bench protocol's vocabulary, defined once: every code a message or a frame carries.

Message kinds (the msgpack tags), step kinds and turn directions (the plan's
integer codes), reject codes, board statuses and endpoint roles are enums here;
:mod:`transports.messages` types its fields by them, :mod:`transports.canframes`
codes them as the value tables of ``piezo.dbc`` (:func:`can_values`, checked
against the DBC by a test), and the board and planner compare against them,
never against loose strings.  A valid bench name is defined here too.
"""

from __future__ import annotations

import re
from enum import Enum, IntEnum, StrEnum
from typing import Final, Literal

from planner.events import DIR_CCW, DIR_CW, DIR_NONE, KIND_MOVE, KIND_ROTATE, KIND_START

__all__ = [
    "ANY_BENCH",
    "BENCH_NAME",
    "NO_RUN",
    "Direction",
    "MessageKind",
    "RejectCode",
    "Role",
    "RoleName",
    "Status",
    "StepKind",
    "bench_name_problem",
    "can_values",
]


class MessageKind(StrEnum):
    """The tag of each message in its msgpack form (``["steps", run, ...]``)."""

    STEPS = "steps"
    SYNC = "sync"
    STOP = "stop"
    ACK = "ack"
    TELEMETRY = "tel"
    REJECT = "reject"
    HEARTBEAT = "hb"
    STOPPED = "stopped"
    RUN = "run"  # what a run is (planner → everyone, before its steps)


class StepKind(IntEnum):
    """What a step does (``Step.kind``; the plan's codes)."""

    START = KIND_START  # place the robot at the step's planned pose
    ROTATE = KIND_ROTATE  # all sectors, a travelling wave: turn on the spot by θ
    MOVE = KIND_MOVE  # one sector: slide Δs along its actuator's axis


class Direction(IntEnum):
    """Which way a rotate turns (``Step.direction``; the plan's codes)."""

    NONE = DIR_NONE
    CW = DIR_CW
    CCW = DIR_CCW


class RejectCode(StrEnum):
    """Why a board refused a message (``Reject.code``)."""

    GAP = "gap"  # a step beyond the next expected one
    UNKNOWN_KIND = "unknown-kind"
    BAD_ACTUATOR = "bad-actuator"
    BAD_DIRECTION = "bad-direction"
    BAD_VALUE = "bad-value"
    UNKNOWN_RUN = "unknown-run"  # the board is not in this run
    STALE_RUN = "stale-run"  # the board has left this run for another
    BUSY = "busy"  # another run holds the board
    STOPPED = "stopped"  # the board was stopped: only a resume continues
    OTHER_PLAN = "other-plan"  # a resume with another plan than the board's run
    HELD = "held"  # a resume of a run whose planner drives it now (take it over to go on)


class Status(StrEnum):
    """What a board is doing (``Heartbeat.status``, ``Telemetry.status``)."""

    IDLE = "idle"
    ROTATING = "rotating"
    MOVING = "moving"
    FAULT = "fault"
    STOPPED = "stopped"  # halted by a Stop or a lapsed lease; waits for a resume
    #: Claiming its bench before it serves (CAN: CANopen's boot-up heartbeat); never
    #: executes, never acknowledges: a planner does not take it for its bench's board.
    STARTING = "starting"


class Role(StrEnum):
    """What an endpoint is on a bench's wire."""

    PLANNER = "planner"
    BOARD = "board"
    MONITOR = "monitor"


#: The spellings a role is given in (``Transport(bench, "board")``).
RoleName = Literal["planner", "board", "monitor"]

#: Run id meaning "no run" (heartbeats and telemetry of a fresh board).
NO_RUN: Final = 0

#: A bench name: letters, digits, '-' and '_', not beginning with '-' (it is a zenoh key
#: chunk, names a CAN node and follows ``--bench`` on a command line).
BENCH_NAME: Final = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]{0,63}")
#: What a monitor listens to for every bench.
ANY_BENCH: Final = "*"


def bench_name_problem(name: str, *, any_allowed: bool = True) -> str | None:
    """Why ``name`` is not a bench name (None when it is); ``'*'`` only if ``any_allowed``."""
    if name == ANY_BENCH:
        return None if any_allowed else "only a monitor can listen to every bench ('*')"
    if BENCH_NAME.fullmatch(name) is None:
        return (
            f"bad bench name {name!r}: use 1 to 64 letters, digits, '-' and '_', "
            "not beginning with '-' "
            "('*' alone: every bench, for a monitor)"
        )
    return None


#: The CAN value of each member of an enum that travels in a frame.  Codes and
#: statuses count from their first member; reject code 0 is never sent.
_CAN_FIRST: Final[dict[type[Enum], int]] = {RejectCode: 1, Status: 0, Role: 0}


def can_values(enum: type[RejectCode | Status | Role]) -> dict[int, str]:
    """The value table of ``enum`` in ``piezo.dbc`` (raw value → name), in order."""
    first = _CAN_FIRST[enum]
    return {first + i: member.value for i, member in enumerate(enum)}
