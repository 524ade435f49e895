"""The bench's messages: what a planner, a board and a monitor say to each other.

One schema for every transport.  zenoh carries them as msgpack (msgspec), CAN
as the frames of ``piezo.dbc`` (see :mod:`transports.can`).  Sequence numbers
are the plan's event ``seq``; a run is one plan sent to one board, named by a
random 32-bit ``run`` id so that a board can tell a resend from a new run.

Directions: planner → board: :class:`Steps`, :class:`Sync`, :class:`Stop`;
planner → everyone: :class:`RunInfo`;
board → everyone: :class:`Ack`, :class:`Telemetry`, :class:`Reject`,
:class:`Heartbeat`.
"""

from __future__ import annotations

from typing import Final, get_args

import msgspec

from planner.events import DIR_CCW, DIR_CW, DIR_NONE, KIND_MOVE, KIND_ROTATE, KIND_START
from transports.protocol import (
    STREAM_OF,
    Direction,
    MessageKind,
    RejectCode,
    Role,
    Status,
    StepKind,
    Stream,
)

__all__ = [
    "DIR_CCW",
    "DIR_CW",
    "DIR_NONE",
    "KEPT_STREAMS",
    "KIND_MOVE",
    "KIND_ROTATE",
    "KIND_START",
    "STREAMS",
    "Ack",
    "Heartbeat",
    "Message",
    "Reject",
    "RunInfo",
    "Step",
    "Steps",
    "Stop",
    "Sync",
    "Telemetry",
]


class Step(msgspec.Struct, frozen=True, array_like=True):
    """One step command: a plan event without its ε.

    ``kind`` and ``direction`` are the plan's codes (a code of neither enum decodes as a
    member without a name, for the board to refuse).
    ``x``, ``y``, ``alpha_deg`` are the planned pose after the step (mm, °);
    the board executes ``theta_deg``/``ds`` and integrates its own pose, and
    uses the planned pose only on a ``start`` step, which places the robot.
    """

    seq: int
    kind: StepKind
    actuator: int
    direction: Direction
    theta_deg: float
    ds: float
    x: float
    y: float
    alpha_deg: float


class Steps(msgspec.Struct, frozen=True, tag=MessageKind.STEPS.value, array_like=True):
    """A batch of consecutive steps of one run (planner → board)."""

    run: int
    steps: list[Step]


class Sync(msgspec.Struct, frozen=True, tag=MessageKind.SYNC.value, array_like=True):
    """Place the robot: the state a (fresh) board continues from (planner → board).

    ``seq`` is the last step whose effect this pose includes; the board's next
    expected step is ``seq + 1``.
    """

    run: int
    seq: int
    x: float
    y: float
    alpha_deg: float
    #: The plan's fingerprint (:func:`transports.fingerprint.plan_fingerprint`; 0: not said).
    plan: int = 0
    #: An explicit resume: continues a stopped run (a plain Sync of it is refused).
    resume: bool = False
    #: A resume that takes the run from the planner driving it now (without it, a resume of a
    #: run whose planner the board has heard within its lease is refused ``held``).
    take_over: bool = False


class Stop(msgspec.Struct, frozen=True, tag=MessageKind.STOP.value, array_like=True):
    """Halt at the next step boundary and drop the queue (planner → board).

    ``run``: only if the board is in this run (:data:`~transports.protocol.NO_RUN`:
    whatever it is doing).  The board answers with an :class:`Ack` of its last
    executed step and a :class:`Heartbeat` whose status is ``stopped``.
    """

    run: int = 0


class Ack(msgspec.Struct, frozen=True, tag=MessageKind.ACK.value, array_like=True):
    """Cumulative acknowledgement: every step of ``run`` up to ``seq`` is executed.

    The pose is the board's own (integrated) pose after ``seq``; ``board`` the
    id of the board that sent it (0: not said).
    """

    run: int
    seq: int
    x: float
    y: float
    alpha_deg: float
    board: int = 0


class Telemetry(msgspec.Struct, frozen=True, tag=MessageKind.TELEMETRY.value, array_like=True):
    """What the board drives and where it believes it is (board → everyone).

    ``time_s``: bench time (simulated when the board runs as fast as possible).
    ``sector``: 0 none, j the one sector of a move,
    :data:`~transports.protocol.ALL_SECTORS` on a turn.
    ``voltages``: the amplitude (V) driven on each sector, one per actuator.
    ``eta_s``: inside a long step (paced), the seconds until it ends (the board's
    time model): a planner waits that long before it misses an ack, ``piezoviz
    stop`` as long for the board to stop.
    """

    run: int
    seq: int
    time_s: float
    x: float
    y: float
    alpha_deg: float
    sector: int
    voltages: list[float]
    status: Status
    eta_s: float = 0.0
    board: int = 0


class Reject(msgspec.Struct, frozen=True, tag=MessageKind.REJECT.value, array_like=True):
    """A step or message the board refused, and why (board → everyone)."""

    run: int
    seq: int
    code: RejectCode
    detail: str
    board: int = 0


class Heartbeat(msgspec.Struct, frozen=True, tag=MessageKind.HEARTBEAT.value, array_like=True):
    """I am alive (CAN has no liveliness; zenoh uses a token besides); ``board`` is the
    board's id (random at its first start, kept in its state file)."""

    role: Role
    status: Status
    run: int
    seq: int
    board: int = 0
    #: The fingerprint of the plan of ``run`` (0: not known).
    plan: int = 0
    #: The board's process (random at each start, 0: not said): two boards of one id (a
    #: state file copied or shared) are told apart by it.
    instance: int = 0


class RunInfo(msgspec.Struct, frozen=True, tag=MessageKind.RUN.value, array_like=True):
    """What run ``run`` is (planner → everyone, once before its first steps).

    ``fingerprint``: the plan's (u64, :func:`transports.fingerprint.plan_fingerprint`);
    ``properties``: a JSON object of the plan's inputs (its curve described, α°,
    Δs, c, D, max_error, ...) and its ``events``.  A board needs none of it; a
    monitor records it as the run's own recording does and can plan the run
    again from it (ε is not on the wire).
    """

    run: int
    fingerprint: int
    properties: str


Message = Steps | Sync | Stop | Ack | Telemetry | Reject | Heartbeat | RunInfo


#: The stream each message travels on (:data:`~transports.protocol.STREAM_OF`, by class).
STREAMS: Final[dict[type[Message], Stream]] = {
    cls: STREAM_OF[MessageKind(cls.__struct_config__.tag)] for cls in get_args(Message)
}
#: Streams a monitor's receive queue never lets go for want of room: the board's word on
#: what it executed (acks, heartbeats, rejects), stops and runs' announcements, few and
#: small beside the steps and telemetry, and what the recording's counts rest on.
KEPT_STREAMS: Final = frozenset({Stream.STOP, Stream.ACK, Stream.RUN})
