"""The bench protocol's vocabulary, defined once: every code a message or a frame carries.

Message kinds (the msgpack tags), step kinds and turn directions (the plan's
integer codes, :mod:`planner.events`'), reject codes, board statuses and
endpoint roles are enums here; :mod:`transports.messages` types its fields by
them, :mod:`transports.canframes` codes them as the value tables of
``piezo.dbc`` (:func:`can_values`, checked against the DBC by a test), and the
board and planner compare against them, never against loose strings (a test
refuses a role or status spelt out anywhere else in the library).

Who hears what is written here once too: every message travels on one of the
bench's streams (:class:`Stream`, :data:`STREAM_OF`), put by one role (:data:`SENDER`)
and heard by the roles of :data:`HEARS`.  On zenoh a stream is a key of the
bench's namespace (:func:`stream_key`: ``piezo/<bench>/<stream>``), beside the
board's liveliness tokens (:func:`board_token`); on CAN it is a set of frames
(:mod:`transports.canframes`).  A valid bench name is defined here too.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from enum import Enum, StrEnum
from typing import Final, Literal

from planner.events import Direction, StepKind

__all__ = [
    "ALL_SECTORS",
    "ANY_BENCH",
    "BENCH_NAME",
    "BOARD_TOKEN",
    "HEARS",
    "KEY_ROOT",
    "NO_RUN",
    "SENDER",
    "STARTING",
    "STREAM_OF",
    "Direction",
    "MessageKind",
    "RejectCode",
    "Role",
    "RoleName",
    "Status",
    "StepKind",
    "Stream",
    "bench_key",
    "bench_name_problem",
    "bench_of_key",
    "board_token",
    "board_tokens",
    "can_values",
    "parse_board_token",
    "parse_stream_key",
    "sent_by",
    "stream_key",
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
    RUN = "run"  # what a run is (planner → everyone, before its steps)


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


class Stream(StrEnum):
    """A stream of the bench's messages, kept in order (a zenoh key's last chunk)."""

    STEP = "step"  # planner → board: Steps, Sync
    STOP = "stop"  # planner → board: Stop (a board takes it before anything queued)
    ACK = "ack"  # board → everyone: Ack, Reject, Heartbeat
    TELEMETRY = "telemetry"  # board → everyone: Telemetry
    RUN = "run"  # planner → everyone: RunInfo (what the run is, before its steps)


#: The stream each message travels on, by its tag.
STREAM_OF: Final[Mapping[MessageKind, Stream]] = {
    MessageKind.STEPS: Stream.STEP,
    MessageKind.SYNC: Stream.STEP,
    MessageKind.STOP: Stream.STOP,
    MessageKind.ACK: Stream.ACK,
    MessageKind.REJECT: Stream.ACK,
    MessageKind.HEARTBEAT: Stream.ACK,
    MessageKind.TELEMETRY: Stream.TELEMETRY,
    MessageKind.RUN: Stream.RUN,
}
#: The role that puts each stream.
SENDER: Final[Mapping[Stream, Role]] = {
    Stream.STEP: Role.PLANNER,
    Stream.STOP: Role.PLANNER,
    Stream.ACK: Role.BOARD,
    Stream.TELEMETRY: Role.BOARD,
    Stream.RUN: Role.PLANNER,
}
#: The streams each role hears, a Stop's first: a board its planner's commands (not the
#: run's announcement, which is for monitors), a planner its board's reports, a monitor all.
HEARS: Final[Mapping[Role, tuple[Stream, ...]]] = {
    Role.BOARD: (Stream.STOP, Stream.STEP),
    Role.PLANNER: (Stream.ACK, Stream.TELEMETRY),
    Role.MONITOR: (Stream.STOP, Stream.STEP, Stream.ACK, Stream.TELEMETRY, Stream.RUN),
}


def sent_by(role: Role) -> tuple[Stream, ...]:
    """The streams ``role`` puts, in :class:`Stream`'s order."""
    return tuple(s for s in Stream if SENDER[s] == role)


# -- the zenoh key layout ----------------------------------------------------------------
#: The first chunk of every key: ``piezo/<bench>/...``.
KEY_ROOT: Final = "piezo"
#: ``piezo/<bench>/board``: a board's liveliness token while it is up; below it
#: ``board/<id>/<instance>`` once it serves and ``board/starting/<id>/<instance>`` while
#: it claims the bench.
BOARD_TOKEN: Final = "board"
STARTING: Final = "starting"


def bench_key(bench: str) -> str:
    """``piezo/<bench>``: the namespace of one bench (``piezo/*``: of every bench)."""
    return f"{KEY_ROOT}/{bench}"


def stream_key(bench: str, stream: Stream) -> str:
    """``piezo/<bench>/<stream>``: the key a stream travels on."""
    return f"{bench_key(bench)}/{stream}"


def bench_of_key(key: str) -> str | None:
    """The bench whose namespace ``key`` is in (``piezo/<bench>/...``); None for another key."""
    parts = key.split("/")
    return parts[1] if len(parts) > 2 and parts[0] == KEY_ROOT else None


def parse_stream_key(key: str) -> tuple[str, Stream] | None:
    """(bench, stream) of a stream's key; None for any other key."""
    parts = key.split("/")
    stream = _STREAMS.get(parts[-1]) if len(parts) == 3 and parts[0] == KEY_ROOT else None
    return None if stream is None else (parts[1], stream)


_STREAMS: Final[dict[str, Stream]] = {s.value: s for s in Stream}


def board_token(bench: str, board: tuple[int, int] | None = None, *, starting: bool = False) -> str:
    """A board's liveliness token: ``piezo/<bench>/board`` (up), ``.../board/<id>/<instance>``
    (it serves) or ``.../board/starting/<id>/<instance>`` (it claims the bench); ``board``
    is (id, instance), each in 8 hex digits."""
    key = f"{bench_key(bench)}/{BOARD_TOKEN}"
    if board is None:
        return key
    chunks = f"{board[0]:08x}/{board[1]:08x}"
    return f"{key}/{STARTING}/{chunks}" if starting else f"{key}/{chunks}"


def board_tokens(bench: str) -> str:
    """The key expression of every board token of ``bench``."""
    return f"{board_token(bench)}/**"


_HEX8: Final = re.compile(r"[0-9A-Fa-f]{8}")


def parse_board_token(key: str) -> tuple[tuple[int, int], bool] | None:
    """((id, instance), starting) of a token that names a board (an id alone: instance 0);
    None for any other key."""
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != KEY_ROOT or parts[2] != BOARD_TOKEN:
        return None
    starting = parts[3] == STARTING
    chunks = parts[4:] if starting else parts[3:]
    if not 1 <= len(chunks) <= 2 or not all(_HEX8.fullmatch(c) for c in chunks):
        return None
    return (int(chunks[0], 16), int(chunks[1], 16) if len(chunks) == 2 else 0), starting


#: ``Telemetry.sector`` on a turn: every sector driven (0: none, j: sector j alone).
ALL_SECTORS: Final = -1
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
