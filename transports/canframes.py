"""The bench's messages as classic CAN frames, defined in ``piezo.dbc`` and coded by cantools.

Frame ids are 11-bit: ``function << 6 | node``, where ``node`` (0..63) names
the bench, so that two benches share a bus without mixing.  The DBC defines
each frame at node 0; ``python -m cantools decode --frame-id-mask 0x7C0
transports/piezo.dbc < run.log`` decodes every node.  All signals are
little-endian (Intel); a value outside its range is refused with a
:class:`~transports.base.TransportError` before encoding, never wrapped or
clipped.

Every frame and signal, with its resolution and range, is in ``docs/protocol.md``
(its tables are rendered from ``piezo.dbc`` and checked against it by a test).

Why these resolutions: the bench is a table (units mm), so 1 nm over ±2.1 m
keeps the planned and the measured poses equal to the double-precision ones to
well under the 1e-6 the bench is checked at; θ at 1e-9 ° and Δs at 1e-9 mm
make the board's integrated pose, after thousands of steps, agree with the plan
to ~1e-7.  θ and Δs share one signal (``value``, its meaning set by ``kind``)
rather than a multiplexed pair: cantools codes a plain frame faster than a
multiplexed one, and the STEP frame is the one the bus carries per step.  Curves in
larger units must be scaled (an out-of-range x is refused).

Messages and their frames (a message's frames are sent back to back):

- ``Steps(run, steps)``: BATCH, then one STEP per step; a ``start`` step is
  followed by PLAN_POSE and PLAN_HEADING (the only planned pose the board
  uses); then BATCH_END, the run and a CRC-32 of the batch's payloads.  The
  planned pose of other steps is not on the wire: it decodes as NaN; the θ of a
  move and the Δs of a rotate decode as 0.
- ``Sync``: SYNC, PLAN_POSE, PLAN_HEADING, PLAN_ID.
- ``Stop``: STOP (one frame, the lowest id: it wins arbitration over every step).
- ``Ack``: ACK, BOARD_POSE, BOARD_HEADING (sector 0, status idle, no volts), BOARD_ID.
- ``Telemetry``: TELEMETRY, TEL_TIME, BOARD_POSE, BOARD_HEADING, ⌈n/3⌉ VOLTS, BOARD_ID.
- ``Reject``: REJECT (``detail`` is not carried: it decodes as ""), BOARD_ID.
- ``Heartbeat``: HEARTBEAT, BOARD_ID, BOARD_PLAN.
- ``RunInfo``: RUN_INFO, RUN_PLAN, then ⌈length/6⌉ RUN_TEXT (the UTF-8 properties; a
  board does not decode them, a monitor does).

A batch is decoded only whole: every planner of a bench sends as its one node,
so two planners' frames can interleave, and nothing in a STEP says whose batch
it is.  BATCH_END's CRC covers every frame of the batch (BATCH's run, count and
seq_hi included), so a STEP of another batch taken in, a frame lost or a batch
cut short never matches: the batch is dropped whole and counted, and the
planner's go-back-N sends it again.  A CRC rather than a tag of the sender in
each frame: STEP's 64 bits are all used, and a tag would not catch a frame that
is lost or out of place.
"""

from __future__ import annotations

import functools
import math
import zlib
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from importlib import resources
from typing import Any, Final, TypeVar

import cantools

from transports.base import TransportError
from transports.messages import (
    Ack,
    Heartbeat,
    Message,
    Reject,
    RunInfo,
    Step,
    Steps,
    Stop,
    Sync,
    Telemetry,
)
from transports.protocol import (
    HEARS,
    RejectCode,
    Role,
    Status,
    StepKind,
    Stream,
    can_values,
    sent_by,
)

MAX_NODE: Final = 63
NODE_BITS: Final = 6
NODE_MASK: Final = (1 << NODE_BITS) - 1
#: ``cantools decode --frame-id-mask`` that ignores the node.
FRAME_ID_MASK: Final = 0x7FF & ~NODE_MASK

STEP_SEQ_MODULO: Final = 1 << 16
MAX_STEP_SEQ: Final = (1 << 32) - 1
MAX_BATCH: Final = 65535
MAX_THETA: Final = 360.0
MAX_PLAN: Final = (1 << 64) - 1
VOLTS_PER_FRAME: Final = 3
TEXT_PER_FRAME: Final = 6
MAX_TEXT: Final = 65535

#: The value tables of the frames' enumerated signals (raw value → name), from the enums.
REJECT_TABLE: Final = can_values(RejectCode)
STATUS_TABLE: Final = can_values(Status)
ROLE_TABLE: Final = can_values(Role)
REJECT_CODES: Final = tuple(RejectCode)
STATUSES: Final = tuple(Status)
ROLES: Final = tuple(Role)
_RAW: Final[dict[str, int]] = {
    **{f"code:{name}": raw for raw, name in REJECT_TABLE.items()},
    **{f"status:{name}": raw for raw, name in STATUS_TABLE.items()},
    **{f"role:{name}": raw for raw, name in ROLE_TABLE.items()},
}

#: The frames of each stream of :mod:`transports.protocol` (a message's frames travel on
#: its stream; a board's pose, heading and id frames on both of its streams).
STREAM_FRAMES: Final[dict[Stream, frozenset[str]]] = {
    Stream.STEP: frozenset(
        {"SYNC", "BATCH", "STEP", "PLAN_POSE", "PLAN_HEADING", "PLAN_ID", "BATCH_END"}
    ),
    Stream.STOP: frozenset({"STOP"}),
    Stream.ACK: frozenset(
        {"ACK", "REJECT", "HEARTBEAT", "BOARD_POSE", "BOARD_HEADING", "BOARD_ID", "BOARD_PLAN"}
    ),
    Stream.TELEMETRY: frozenset(
        {"TELEMETRY", "TEL_TIME", "BOARD_POSE", "BOARD_HEADING", "VOLTS", "BOARD_ID"}
    ),
    Stream.RUN: frozenset({"RUN_INFO", "RUN_PLAN", "RUN_TEXT"}),
}


def frames_heard(role: Role) -> frozenset[str]:
    """The frames an endpoint of ``role`` decodes: those of the streams it hears."""
    return frozenset().union(*(STREAM_FRAMES[s] for s in HEARS[role]))


#: What a board hears: its planner's commands (not the run's announcement).
PLANNER_FRAMES: Final = frames_heard(Role.BOARD)
#: The run's announcement (for monitors: a board does not decode it).
RUN_FRAMES: Final = STREAM_FRAMES[Stream.RUN]
#: Every frame a board sends.
BOARD_FRAMES: Final = frozenset().union(*(STREAM_FRAMES[s] for s in sent_by(Role.BOARD)))
#: The longest ``Telemetry.eta_s`` a TEL_TIME frame carries (s); longer is sent as this.
MAX_ETA_S: Final = 655.35

Frame = tuple[int, bytes]
StrEnumT = TypeVar("StrEnumT", bound=StrEnum)
#: the first frame of a multi-frame message -> the frames that follow it
_STARTS: Final = {
    "SYNC": ("PLAN_POSE", "PLAN_HEADING", "PLAN_ID"),
    "BATCH": (),
    "ACK": ("BOARD_POSE", "BOARD_HEADING", "BOARD_ID"),
    "TELEMETRY": ("TEL_TIME", "BOARD_POSE", "BOARD_HEADING", "BOARD_ID"),
    "REJECT": ("BOARD_ID",),
    "HEARTBEAT": ("BOARD_ID", "BOARD_PLAN"),
    "RUN_INFO": ("RUN_PLAN",),
}
_WORD: Final = (1 << 32) - 1
NAN: Final = math.nan
# A frame is coded per step: the kinds as plain ints, looked up once (an enum member is
# slow to reach through its class, and slower to compare than an int).
_START: Final = StepKind.START.value
_ROTATE: Final = StepKind.ROTATE.value
_MOVE: Final = StepKind.MOVE.value


@functools.cache
def load_database() -> cantools.database.can.Database:
    """The frames of ``transports/piezo.dbc`` (parsed once: read it, never change it)."""
    text = resources.files("transports").joinpath("piezo.dbc").read_text(encoding="utf-8")
    db = cantools.database.load_string(text, database_format="dbc")
    assert isinstance(db, cantools.database.can.Database)
    return db


@functools.cache
def max_seq() -> int:
    """The largest sequence number a run on CAN may reach: every board message that
    names a step must be able to say it, and HEARTBEAT's and REJECT's ``seq`` are the
    narrowest (24 bits, signed: −1 is "none")."""
    db = load_database()
    tops = [
        db.get_message_by_name(m).get_signal_by_name("seq").maximum for m in ("HEARTBEAT", "REJECT")
    ]
    assert None not in tops, "piezo.dbc gives every seq signal its range"
    return int(min(t for t in tops if t is not None))


def node_of(bench: str) -> int:
    """The CAN node of a bench: the number its name ends in (``lab7`` and ``lab007`` → 7),
    or for a name that ends in none a CRC of it (``rig`` → 57).

    A name ending in a number beyond the nodes (``lab64``, ``lab100``) is refused
    (:class:`TransportError`): it would read as a node it cannot be; give the node
    explicitly instead.
    """
    digits = len(bench) - len(bench.rstrip("0123456789"))
    if not digits:
        return zlib.crc32(bench.encode()) % (MAX_NODE + 1)
    number = int(bench[-digits:])
    if number > MAX_NODE:
        raise TransportError(
            f"bench {bench!r} ends in {number}, and a CAN node is 0..{MAX_NODE}: end its "
            f"name in its node (0..{MAX_NODE}), or give the node (--can-node N)"
        )
    return number


class _Frame:
    """One DBC message, pre-built: its id at node 0 and its signals' ranges."""

    def __init__(self, message: Any) -> None:
        self.message = message
        self.name: str = message.name
        self.base_id: int = message.frame_id
        self.length: int = message.length
        self.from_board = self.name in BOARD_FRAMES
        self.ranges: tuple[tuple[str, float, float], ...] = tuple(
            (s.name, s.minimum, s.maximum) for s in message.signals
        )
        # Decoding scales raw integers by dividing by 10**k (the DBC's factor is
        # 10**-k): the nearest double to the decimal value, so 44962630000 raw
        # decodes as 44.96263, not 44.962630000000004.
        # Only signals that need scaling or whose range is narrower than their
        # bits are looked at after decoding (a frame is decoded per step).
        raw = []
        for s in message.signals:
            lo, hi = round(s.minimum / s.scale), round(s.maximum / s.scale)
            bits_lo = -(1 << (s.length - 1)) if s.is_signed else 0
            bits_hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
            if s.scale != 1 or (lo, hi) != (bits_lo, bits_hi):
                raw.append((s.name, None if s.scale == 1 else round(1 / s.scale), lo, hi))
        self.raw: tuple[tuple[str, float | None, int, int], ...] = tuple(raw)

    def check(self, data: Mapping[str, float]) -> None:
        """Refuse a value outside its signal's range (NaN included)."""
        for name, lo, hi in self.ranges:
            value = data.get(name)
            if value is not None and not lo <= value <= hi:
                raise TransportError(
                    f"CAN {self.name}.{name} = {value!r} is outside {lo} .. {hi}: "
                    f"the frame cannot carry it (see transports/canframes.py)"
                )

    def encode(self, node: int, data: Mapping[str, float]) -> Frame:
        self.check(data)
        return self.base_id | node, self.message.encode(data, strict=False)

    def decode(self, payload: bytes) -> dict[str, float] | None:
        """The signals of ``payload``, or None when it is not a valid frame."""
        if len(payload) != self.length:
            return None
        try:
            values: dict[str, float] = self.message.decode(
                payload, decode_choices=False, scaling=False
            )
        except (cantools.database.errors.DecodeError, KeyError, ValueError):
            return None
        for name, divisor, lo, hi in self.raw:
            raw = values[name]
            if not lo <= raw <= hi:
                return None
            if divisor is not None:
                values[name] = raw / divisor
        return values


def _raw(signal: str, value: str) -> int:
    """The raw CAN value of an enumerated ``signal`` (code, status, role)."""
    raw = _RAW.get(f"{signal}:{value}")
    if raw is None:
        raise TransportError(f"CAN cannot carry {signal} {value!r}: not in its value table")
    return raw


def _member(table: dict[int, str], enum: type[StrEnumT], raw: float) -> StrEnumT:
    """The member of ``enum`` whose raw CAN value is ``raw``; ValueError if none (the
    frame is rejected, never decoded as something else)."""
    name = table.get(int(raw))
    if name is None:
        raise ValueError(f"{raw} is not in the value table of {enum.__name__}")
    return enum(name)


def _plan_words(plan: int) -> dict[str, float]:
    """A 64-bit plan fingerprint as the two words of PLAN_ID / BOARD_PLAN."""
    if not 0 <= plan <= MAX_PLAN:
        raise TransportError(f"CAN carries a plan fingerprint 0 .. 2⁶⁴-1, not {plan}")
    return {"plan_lo": plan & _WORD, "plan_hi": plan >> 32}


def _eta(eta_s: float) -> float:
    """``Telemetry.eta_s`` as TEL_TIME carries it: advice, so clipped to 0 .. MAX_ETA_S."""
    return min(max(eta_s, 0.0), MAX_ETA_S) if math.isfinite(eta_s) else MAX_ETA_S


def unwrap_seq(low: int, last: int) -> int:
    """The full sequence number whose low 16 bits are ``low``, nearest to ``last``: a tie
    (half the modulo away) goes forward, and a sequence number is never negative."""
    half = STEP_SEQ_MODULO // 2
    seq = last + (low - last + half - 1) % STEP_SEQ_MODULO - (half - 1)
    return seq if seq >= 0 else seq + STEP_SEQ_MODULO


class FrameEncoder:
    """Messages → frames of one node."""

    def __init__(self, node: int) -> None:
        if not 0 <= node <= MAX_NODE:
            raise TransportError(f"CAN node must be 0..{MAX_NODE}, not {node}")
        self.node = node
        db = load_database()
        self.frames = {m.name: _Frame(m) for m in db.messages}

    def encode(self, msg: Message) -> list[Frame]:
        """The frames of ``msg``, in sending order; TransportError if one cannot carry it."""
        f, n = self.frames, self.node
        if isinstance(msg, Steps):
            return self._steps(msg)
        if isinstance(msg, Sync):
            return [
                f["SYNC"].encode(n, {"run": msg.run, "seq": msg.seq}),
                *self._pose(
                    "PLAN", msg.x, msg.y, msg.alpha_deg, resume=msg.resume, take_over=msg.take_over
                ),
                f["PLAN_ID"].encode(n, _plan_words(msg.plan)),
            ]
        if isinstance(msg, Stop):
            return [f["STOP"].encode(n, {"run": msg.run})]
        if isinstance(msg, Ack):
            return [
                f["ACK"].encode(n, {"run": msg.run, "seq": msg.seq}),
                *self._pose("BOARD", msg.x, msg.y, msg.alpha_deg, status=0),
                self._board_id(msg.board),
            ]
        if isinstance(msg, Telemetry):
            return self._telemetry(msg)
        if isinstance(msg, Reject):
            code = _raw("code", msg.code)
            return [
                f["REJECT"].encode(n, {"run": msg.run, "seq": msg.seq, "code": code}),
                self._board_id(msg.board),
            ]
        if isinstance(msg, RunInfo):
            return self._run_info(msg)
        if isinstance(msg, Heartbeat):
            data = {
                "run": msg.run,
                "seq": msg.seq,
                "role": _raw("role", msg.role),
                "status": _raw("status", msg.status),
            }
            return [
                f["HEARTBEAT"].encode(n, data),
                self._board_id(msg.board, msg.instance),
                f["BOARD_PLAN"].encode(n, _plan_words(msg.plan)),
            ]
        raise TransportError(f"not a bench message: {type(msg).__name__}")

    def _board_id(self, board: int, instance: int = 0) -> Frame:
        return self.frames["BOARD_ID"].encode(self.node, {"board": board, "instance": instance})

    def _pose(
        self,
        who: str,
        x: float,
        y: float,
        alpha: float,
        *,
        status: int | None = None,
        sector: int = 0,
        n_volts: int = 0,
        resume: bool = False,
        take_over: bool = False,
    ) -> list[Frame]:
        heading: dict[str, float] = {"alpha": alpha}
        if status is not None:
            heading.update(sector=sector, status=status, n_volts=n_volts)
        else:
            heading.update(resume=int(resume), take_over=int(take_over))
        return [
            self.frames[f"{who}_POSE"].encode(self.node, {"x": x, "y": y}),
            self.frames[f"{who}_HEADING"].encode(self.node, heading),
        ]

    def _steps(self, msg: Steps) -> list[Frame]:
        batch, step_frame, n = self.frames["BATCH"], self.frames["STEP"], self.node
        end = self.frames["BATCH_END"]
        frames: list[Frame] = []
        for first in range(0, max(len(msg.steps), 1), MAX_BATCH):
            chunk = msg.steps[first : first + MAX_BATCH]
            seq_hi = chunk[0].seq >> 16 if chunk else 0
            begins = len(frames)
            frames.append(batch.encode(n, {"run": msg.run, "count": len(chunk), "seq_hi": seq_hi}))
            for step in chunk:
                if not 0 <= step.seq <= MAX_STEP_SEQ:
                    raise TransportError(
                        f"CAN STEP.seq = {step.seq} is outside 0 .. {MAX_STEP_SEQ}"
                    )
                data: dict[str, float] = {
                    "seq": step.seq % STEP_SEQ_MODULO,
                    "kind": step.kind,
                    "direction": step.direction,
                    "actuator": step.actuator,
                }
                if step.kind == _ROTATE:
                    if not 0.0 <= step.theta_deg <= MAX_THETA:
                        raise TransportError(
                            f"CAN STEP θ = {step.theta_deg!r} ° is outside 0 .. {MAX_THETA} °"
                        )
                    data["value"] = step.theta_deg
                elif step.kind == _MOVE:
                    data["value"] = step.ds
                elif step.kind == _START:
                    data["value"] = 0
                else:
                    raise TransportError(f"CAN STEP.kind = {step.kind} is not start/rotate/move")
                frames.append(step_frame.encode(n, data))
                if step.kind == _START:
                    frames += self._pose("PLAN", step.x, step.y, step.alpha_deg)
            crc = zlib.crc32(b"".join(data for _, data in frames[begins:]))
            frames.append(end.encode(n, {"run": msg.run, "crc": crc}))
        return frames

    def _run_info(self, msg: RunInfo) -> list[Frame]:
        f, n = self.frames, self.node
        text = msg.properties.encode("utf-8")
        if len(text) > MAX_TEXT:
            raise TransportError(f"CAN carries at most {MAX_TEXT} bytes of run properties")
        frames = [
            f["RUN_INFO"].encode(n, {"run": msg.run, "length": len(text)}),
            f["RUN_PLAN"].encode(n, _plan_words(msg.fingerprint)),
        ]
        for index, at in enumerate(range(0, len(text), TEXT_PER_FRAME)):
            part = text[at : at + TEXT_PER_FRAME].ljust(TEXT_PER_FRAME, b"\0")
            data = {"index": index, **{f"b{k}": part[k] for k in range(TEXT_PER_FRAME)}}
            frames.append(f["RUN_TEXT"].encode(n, data))
        return frames

    def _telemetry(self, msg: Telemetry) -> list[Frame]:
        f, n = self.frames, self.node
        volts = list(msg.voltages)
        if len(volts) > 15:
            raise TransportError(f"CAN carries at most 15 sector voltages, not {len(volts)}")
        status = _raw("status", msg.status)
        frames = [
            f["TELEMETRY"].encode(n, {"run": msg.run, "seq": msg.seq}),
            f["TEL_TIME"].encode(n, {"time": msg.time_s, "eta": _eta(msg.eta_s)}),
            *self._pose(
                "BOARD",
                msg.x,
                msg.y,
                msg.alpha_deg,
                status=status,
                sector=msg.sector,
                n_volts=len(volts),
            ),
        ]
        for index in range(0, len(volts), VOLTS_PER_FRAME):
            three = [*volts[index : index + VOLTS_PER_FRAME], 0.0, 0.0][:VOLTS_PER_FRAME]
            data = {"index": index, "v0": three[0], "v1": three[1], "v2": three[2]}
            frames.append(f["VOLTS"].encode(n, data))
        frames.append(self._board_id(msg.board))
        return frames


@dataclass
class _Partial:
    """A multi-frame message being assembled: which frames it still expects."""

    kind: str
    values: dict[str, Any]
    expect: deque[str]
    steps: list[Step] = field(default_factory=list)
    left: int = 0  # STEP frames still to come (a batch)
    crc: int = 0  # of the payloads so far (a batch: what BATCH_END must carry)
    volts: list[float] = field(default_factory=list)
    text: bytearray = field(default_factory=bytearray)


@dataclass
class _Stream:
    """What one node's sender (planner or board) is in the middle of."""

    partial: _Partial | None = None
    last_seq: int = -1


class FrameDecoder:
    """Frames → messages, assembled per node and sender.

    :meth:`feed` returns the messages a frame completes, as ``(node,
    message)``; a frame that is not one of ours, does not decode, is out of
    range or arrives out of place is counted in :attr:`rejected`, and so is a
    batch that is dropped whole: its BATCH_END does not match (a frame of
    another batch in it, or one lost), or it never ends (another message
    begins, or :meth:`flush`).  ``accept``
    limits which frames are decoded (a board decodes only planner frames);
    frames of other nodes than ``node`` (None: any) are ignored, not counted.
    """

    def __init__(self, node: int | None, accept: frozenset[str] | None = None) -> None:
        self.node = node
        self.rejected = 0
        db = load_database()
        self.by_id = {m.frame_id: _Frame(m) for m in db.messages}
        self._step_frame = next(f for f in self.by_id.values() if f.name == "STEP")
        self.accept = accept if accept is not None else PLANNER_FRAMES | BOARD_FRAMES | RUN_FRAMES
        self._streams: dict[tuple[int, bool], _Stream] = {}

    def feed(
        self, arbitration_id: int, data: bytes | bytearray, *, extended: bool = False
    ) -> list[tuple[int, Message]]:
        node = arbitration_id & NODE_MASK
        if self.node is not None and node != self.node:
            return []
        frame = None if extended else self.by_id.get(arbitration_id & ~NODE_MASK)
        if frame is None:
            self.rejected += 1
            return []
        if frame.name not in self.accept:
            return []
        payload = bytes(data)
        values = frame.decode(payload)
        if values is None:
            self.rejected += 1
            return []
        stream = self._streams.get((node, frame.from_board))
        if stream is None:
            stream = self._streams[node, frame.from_board] = _Stream()
        p = stream.partial
        if frame is self._step_frame and p is not None and p.expect and p.expect[0] == "STEP":
            # the common case, one frame per step: straight to the batch
            p.expect.popleft()
            p.crc = zlib.crc32(payload, p.crc)
            try:
                self._step(stream, p, values)
            except ValueError:
                self.rejected += 1
                stream.partial = None
            return []
        out: list[Message] = []
        try:
            self._consume(stream, frame.name, values, payload, out)
        except (ValueError, IndexError):
            self.rejected += 1
            stream.partial = None
        return [(node, m) for m in out]

    def flush(self) -> None:
        """Give up waiting: every message still missing frames is dropped and counted
        (a batch is never handed over in part)."""
        for stream in self._streams.values():
            self._abandon(stream)

    @property
    def pending(self) -> bool:
        """Whether a message is missing frames (see :meth:`flush`)."""
        return any(s.partial is not None for s in self._streams.values())

    def _abandon(self, stream: _Stream) -> None:
        if stream.partial is not None:
            stream.partial = None
            self.rejected += 1

    def _consume(  # noqa: PLR0912, PLR0915  one branch per DBC frame kind, in the protocol's order
        self, stream: _Stream, name: str, v: dict[str, Any], payload: bytes, out: list[Message]
    ) -> None:
        if name == "STOP":
            out.append(Stop(int(v["run"])))
            return
        starts = _STARTS
        if name in starts:
            self._abandon(stream)
            new = _Partial(name, dict(v), deque(starts[name]))
            if name == "SYNC":
                stream.last_seq = int(v["seq"])
            if name == "RUN_INFO":
                new.expect.extend(["RUN_TEXT"] * -(-int(v["length"]) // TEXT_PER_FRAME))
            if name == "BATCH":
                new.left = int(v["count"])
                new.crc = zlib.crc32(payload)
                new.expect.append("STEP" if new.left else "BATCH_END")
            stream.partial = new
            return
        p = stream.partial
        if p is None or not p.expect or p.expect[0] != name:
            self.rejected += 1  # a continuation frame out of place
            return
        p.expect.popleft()
        if name == "BATCH_END":
            stream.partial = None
            if int(v["run"]) != int(p.values["run"]) or int(v["crc"]) != p.crc:
                self.rejected += 1  # not this batch's frames: none of its steps are taken
            else:
                out.append(Steps(int(p.values["run"]), p.steps))
            return
        if p.kind == "BATCH":
            p.crc = zlib.crc32(payload, p.crc)
        if name == "STEP":
            self._step(stream, p, v)
        elif name in ("PLAN_POSE", "BOARD_POSE"):
            p.values["x"], p.values["y"] = v["x"], v["y"]
        elif name == "PLAN_HEADING":
            p.values["alpha"] = v["alpha"]
            p.values["resume"] = bool(v["resume"])
            p.values["take_over"] = bool(v["take_over"])
            if p.kind == "BATCH":
                s = p.steps[-1]
                p.steps[-1] = Step(
                    s.seq, s.kind, s.actuator, s.direction, 0.0, 0.0,
                    p.values["x"], p.values["y"], v["alpha"],
                )  # fmt: skip
        elif name == "BOARD_HEADING":
            p.values.update(v)
            if p.kind == "TELEMETRY":  # the VOLTS frames come before BOARD_ID
                p.expect.extendleft(["VOLTS"] * -(-int(v["n_volts"]) // VOLTS_PER_FRAME))
        elif name == "TEL_TIME":
            p.values["time"], p.values["eta"] = v["time"], v["eta"]
        elif name in ("PLAN_ID", "BOARD_PLAN", "RUN_PLAN"):
            p.values["plan"] = int(v["plan_lo"]) | int(v["plan_hi"]) << 32
        elif name == "BOARD_ID":
            p.values["board"] = int(v["board"])
            p.values["instance"] = int(v["instance"])
        elif name == "VOLTS":
            if int(v["index"]) != len(p.volts):
                raise ValueError("VOLTS out of order")
            p.volts += [v["v0"], v["v1"], v["v2"]]
        elif name == "RUN_TEXT":
            if int(v["index"]) * TEXT_PER_FRAME != len(p.text):
                raise ValueError("RUN_TEXT out of order")
            p.text += bytes(int(v[f"b{k}"]) for k in range(TEXT_PER_FRAME))
        if not p.expect:
            stream.partial = None
            out.append(self._complete(p))

    def _step(self, stream: _Stream, p: _Partial, v: dict[str, Any]) -> None:
        if p.steps:
            seq = unwrap_seq(int(v["seq"]), stream.last_seq)
        else:  # the batch's first step: BATCH has the high bits
            seq = int(p.values["seq_hi"]) << 16 | int(v["seq"])
        stream.last_seq = seq
        kind = v["kind"]
        value = v["value"]
        if kind == _ROTATE:
            if not 0.0 <= value <= MAX_THETA:
                raise ValueError("θ out of range")
            step = Step(seq, kind, v["actuator"], v["direction"], value, 0.0, NAN, NAN, NAN)
        else:
            ds = value if kind == _MOVE else 0.0
            step = Step(seq, kind, v["actuator"], v["direction"], 0.0, ds, NAN, NAN, NAN)
        p.steps.append(step)
        p.left -= 1
        if kind == _START:
            p.expect.extend(("PLAN_POSE", "PLAN_HEADING"))
        p.expect.append("STEP" if p.left > 0 else "BATCH_END")

    @staticmethod
    def _complete(p: _Partial) -> Message:
        v = p.values
        run = int(v["run"])
        if p.kind == "SYNC":
            return Sync(
                run, int(v["seq"]), v["x"], v["y"], v["alpha"], v["plan"], v["resume"],
                v["take_over"],
            )  # fmt: skip
        if p.kind == "RUN_INFO":  # bad UTF-8 is a ValueError: the frames are rejected
            text = bytes(p.text[: int(v["length"])]).decode("utf-8")
            return RunInfo(run, int(v["plan"]), text)
        board = int(v["board"])
        if p.kind == "ACK":
            return Ack(run, int(v["seq"]), v["x"], v["y"], v["alpha"], board)
        if p.kind == "REJECT":
            code = _member(REJECT_TABLE, RejectCode, v["code"])
            return Reject(run, int(v["seq"]), code, "", board)
        if p.kind == "HEARTBEAT":
            return Heartbeat(
                _member(ROLE_TABLE, Role, v["role"]),
                _member(STATUS_TABLE, Status, v["status"]),
                run,
                int(v["seq"]),
                board,
                v["plan"],
                int(v["instance"]),
            )
        n = int(v["n_volts"])
        return Telemetry(
            run, int(v["seq"]), v["time"], v["x"], v["y"], v["alpha"],
            int(v["sector"]), p.volts[:n], _member(STATUS_TABLE, Status, v["status"]),
            v["eta"], board,
        )  # fmt: skip
