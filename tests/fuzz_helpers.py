"""Generators of wire garbage for the decoders' fuzz tests (and ``benchmarks/fuzz_decoders.py``).

Hypothesis strategies: :func:`messages` (valid messages that both wires can carry),
:func:`zenoh_inputs` (``(key suffix, payload)``: random bytes, valid payloads, on the
right or a wrong key, truncated, extended, with a flipped byte or a replaced field) and
:func:`can_frame_lists` (frames: random ids, lengths and data, extended ids, valid frames
of whole messages with a frame dropped, repeated, mutated or cut short; with the messages
sent, :func:`can_streams_sent`).  Hypothesis
draws a seeded ``Random``; the messages and their variants come from it
(:func:`random_message`, :func:`zenoh_variants`, :func:`can_stream`), so that one
example yields many cases at the cost of a few ``random()`` calls each.  The feeding
loops :func:`fuzz_payloads` and :func:`fuzz_can_frames` let no exception but the
decoder's own refusal pass, check that the refusals that are certain are counted, and
keep a :class:`Tally`.
"""

from __future__ import annotations

import math
import random
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Final

import msgspec
from hypothesis import strategies as st

from transports.canframes import (
    MAX_NODE,
    NODE_MASK,
    REJECT_CODES,
    ROLES,
    STATUSES,
    FrameDecoder,
    FrameEncoder,
)
from transports.codec import CodecError, MessageCodec
from transports.messages import Ack, Heartbeat, Message, Reject, Step, Steps, Sync, Telemetry
from transports.protocol import Direction, StepKind

#: The CAN node the generated frames are sent as.
CAN_NODE: Final = 5
SUFFIXES: Final = ("step", "ack", "telemetry", "board", "nonsense")
_ENCODER: Final = FrameEncoder(CAN_NODE)
#: Frame ids (node 0) that piezo.dbc defines, and their lengths.
FRAME_LENGTHS: Final = {f.base_id: f.length for f in _ENCODER.frames.values()}


@dataclass
class Tally:
    """Cases fed and refusals counted, per decoder."""

    cases: Counter[str] = field(default_factory=Counter)
    rejects: Counter[str] = field(default_factory=Counter)

    def add(self, what: str, cases: int, rejects: int) -> None:
        self.cases[what] += cases
        self.rejects[what] += rejects

    def line(self, what: str) -> str:
        return f"{self.cases[what]:,} cases tried, {self.rejects[what]:,} rejected (counted)"

    def report(self) -> str:
        return "; ".join(f"{what}: {self.line(what)}" for what in sorted(self.cases))


# -- valid messages, on the grids both wires carry exactly ---------------------------------


def _grid(lo: float, hi: float, resolution: float) -> st.SearchStrategy[float]:
    scale = round(1 / resolution)
    return st.integers(round(lo * scale), round(hi * scale)).map(lambda raw: raw / scale)


_RUN = st.integers(0, 2**32 - 1)
_SEQ = st.integers(-1, 2**23 - 1)
_MM = _grid(-2147.0, 2147.0, 1e-6)
_DEG = _grid(-540.0, 540.0, 1e-9)


@st.composite
def _steps(draw: st.DrawFn) -> Steps:
    first = draw(st.integers(0, 2**32 - 70))
    kinds = draw(
        st.lists(st.sampled_from((StepKind.START, StepKind.ROTATE, StepKind.MOVE)), max_size=6)
    )
    steps = []
    for seq, kind in enumerate(kinds, start=first):
        theta = draw(_grid(0.0, 360.0, 1e-9)) if kind == StepKind.ROTATE else 0.0
        ds = draw(_grid(-549.0, 549.0, 1e-9)) if kind == StepKind.MOVE else 0.0
        pose = (draw(_MM), draw(_MM), draw(_DEG))
        steps.append(
            Step(
                seq,
                kind,
                draw(st.integers(0, 15)),
                Direction(draw(st.integers(0, 2))),
                theta,
                ds,
                *pose,
            )
        )
    return Steps(draw(_RUN), steps)


def messages() -> st.SearchStrategy[Message]:
    """Valid messages that zenoh and CAN both carry (CAN-sized values, on CAN's grids)."""
    volts = st.lists(_grid(-327.0, 327.0, 0.01), max_size=15)
    return st.one_of(
        _steps(),
        st.builds(Sync, _RUN, _SEQ, _MM, _MM, _DEG),
        st.builds(Ack, _RUN, _SEQ, _MM, _MM, _DEG),
        st.builds(
            Telemetry,
            _RUN,
            _SEQ,
            _grid(0, 2.8e8, 1e-6),
            _MM,
            _MM,
            _DEG,
            st.integers(-1, 15),
            volts,
            st.sampled_from(STATUSES),
        ),
        st.builds(Reject, _RUN, _SEQ, st.sampled_from(REJECT_CODES), st.just("")),
        st.builds(Heartbeat, st.sampled_from(ROLES), st.sampled_from(STATUSES), _RUN, _SEQ),
    )


def _on_grid(rng: random.Random, lo: float, hi: float, resolution: float) -> float:
    scale = round(1 / resolution)
    return rng.randint(round(lo * scale), round(hi * scale)) / scale


def random_message(rng: random.Random) -> Message:
    """What :func:`messages` draws, from a ``Random`` (cheaper by far than hypothesis)."""
    run, seq = rng.randrange(2**32), rng.randrange(-1, 2**23)

    def pose() -> tuple[float, float, float]:
        return (
            _on_grid(rng, -2147.0, 2147.0, 1e-6),
            _on_grid(rng, -2147.0, 2147.0, 1e-6),
            _on_grid(rng, -540.0, 540.0, 1e-9),
        )

    pick = rng.randrange(6)
    if pick == 0:
        first, steps = rng.randrange(2**32 - 70), []
        for k in range(rng.randrange(7)):
            kind = StepKind(rng.randrange(3))
            theta = _on_grid(rng, 0.0, 360.0, 1e-9) if kind == StepKind.ROTATE else 0.0
            ds = _on_grid(rng, -549.0, 549.0, 1e-9) if kind == StepKind.MOVE else 0.0
            direction = Direction(rng.randrange(3))
            steps.append(Step(first + k, kind, rng.randrange(16), direction, theta, ds, *pose()))
        return Steps(run, steps)
    if pick == 1:
        return Sync(run, seq, *pose())
    if pick == 2:
        return Ack(run, seq, *pose())
    if pick == 3:
        volts = [_on_grid(rng, -327.0, 327.0, 0.01) for _ in range(rng.randrange(16))]
        time_s = _on_grid(rng, 0.0, 2.8e8, 1e-6)
        sector, status = rng.randrange(-1, 16), rng.choice(STATUSES)
        return Telemetry(run, seq, time_s, *pose(), sector, volts, status)
    if pick == 4:
        return Reject(run, seq, rng.choice(REJECT_CODES), "")
    return Heartbeat(rng.choice(ROLES), rng.choice(STATUSES), run, seq)


# -- zenoh payloads ------------------------------------------------------------------------
# Hypothesis draws a valid message and a seeded Random; the Random makes many wrong
# variants of its encoding cheaply (a hypothesis draw costs ~1000 times a random() call).

_CODEC: Final = MessageCodec()
_SUFFIX_OF: Final = {
    Steps: "step", Sync: "step", Ack: "ack", Reject: "ack", Heartbeat: "ack",
    Telemetry: "telemetry",
}  # fmt: skip
MUTATIONS: Final = ("valid", "key", "cut", "extend", "flip", "field", "random")


def _any_value(rng: random.Random) -> Any:
    """A msgpack value of any type, often one that no field takes."""
    pick = rng.randrange(8)
    if pick == 0:
        return None
    if pick == 1:
        return rng.random() < 0.5
    if pick == 2:
        return rng.choice((-(2**63), -1, 0, 2**31, 2**32, 2**63, 2**64 - 1, rng.getrandbits(40)))
    if pick == 3:
        return rng.choice((math.nan, math.inf, -math.inf, -0.0, 1e308, rng.uniform(-1e3, 1e3)))
    if pick == 4:
        return "".join(chr(rng.randrange(32, 0x2FF)) for _ in range(rng.randrange(8)))
    if pick == 5:
        return rng.randbytes(rng.randrange(8))
    if pick == 6:
        return [rng.randrange(-5, 5) for _ in range(rng.randrange(4))]
    return {"k": rng.randrange(3)}


def _replace_field(value: Any, rng: random.Random, depth: int = 0) -> Any:
    """``value`` (msgpack's nested lists) with one element somewhere replaced, or removed."""
    if not isinstance(value, list) or not value or depth > 2 or rng.random() < 0.2:
        return _any_value(rng)
    i = rng.randrange(len(value))
    if rng.random() < 0.1:
        return value[:i] + value[i + 1 :]  # a field missing
    return [*value[:i], _replace_field(value[i], rng, depth + 1), *value[i + 1 :]]


def flip(data: bytes, rng: random.Random) -> bytes:
    """``data`` with one byte changed."""
    if not data:
        return bytes([rng.randrange(256)])
    i = rng.randrange(len(data))
    return data[:i] + bytes([data[i] ^ rng.randrange(1, 256)]) + data[i + 1 :]


def zenoh_variants(rng: random.Random, n: int) -> list[tuple[str, bytes]]:
    """``n`` ``(key suffix, payload)`` pairs made from a random message: valid, or wrong in
    one way."""
    msg = random_message(rng)
    payload = _CODEC.encode(msg)
    right = _SUFFIX_OF[type(msg)]
    out = []
    for _ in range(n):
        how = rng.choice(MUTATIONS)
        suffix, data = right, payload
        if how == "key":
            suffix = rng.choice([s for s in SUFFIXES if s != right])
        elif how == "cut":
            data = payload[: rng.randrange(len(payload))]
        elif how == "extend":
            data = payload + rng.randbytes(rng.randrange(1, 16))
        elif how == "flip":
            data = flip(payload, rng)
        elif how == "field":
            data = msgspec.msgpack.encode(_replace_field(msgspec.msgpack.decode(payload), rng))
        elif how == "random":
            suffix, data = rng.choice(SUFFIXES), rng.randbytes(rng.randrange(96))
        out.append((suffix, data))
    return out


def zenoh_inputs(n: int = 24) -> st.SearchStrategy[list[tuple[str, bytes]]]:
    """Lists of ``n`` ``(key suffix, payload)`` pairs (see :func:`zenoh_variants`)."""
    return st.builds(zenoh_variants, st.randoms(use_true_random=False), st.just(n))


def fuzz_payloads(codec: MessageCodec, payloads: list[bytes], tally: Tally, what: str) -> None:
    """Decode each payload: a message or a CodecError, nothing else."""
    rejects = 0
    for payload in payloads:
        try:
            codec.decode(payload)
        except CodecError:
            rejects += 1
    tally.add(what, len(payloads), rejects)


# -- CAN frames ----------------------------------------------------------------------------

Frame = tuple[int, bytes, bool]  # arbitration id, data, extended id


def _frames_of(msg: Message) -> list[Frame]:
    return [(arbitration_id, data, False) for arbitration_id, data in _ENCODER.encode(msg)]


def garbage_frame(rng: random.Random) -> Frame:
    """One frame of garbage: any id and data, an extended id, or a known id with random data."""
    pick = rng.randrange(3)
    if pick == 0:
        return rng.randrange(0x800), rng.randbytes(rng.randrange(9)), False
    if pick == 1:
        return rng.randrange(0x20000000), rng.randbytes(rng.randrange(9)), True
    base = rng.choice(sorted(FRAME_LENGTHS))  # out-of-range signals, unknown codes
    return base | rng.randrange(MAX_NODE + 1), rng.randbytes(8), False


def damaged(frames: list[Frame], rng: random.Random) -> list[Frame]:
    """A message's frames, whole or with a frame dropped, repeated, swapped, changed, cut
    short or sent as another node."""
    frames = list(frames)
    how = rng.choice(("whole", "drop", "repeat", "swap", "flip", "cut", "node"))
    i = rng.randrange(len(frames))
    arbitration_id, data, _ = frames[i]
    if how == "drop":
        del frames[i]
    elif how == "repeat":
        frames.insert(i, frames[i])
    elif how == "swap":
        j = rng.randrange(len(frames))
        frames[i], frames[j] = frames[j], frames[i]
    elif how == "flip":
        frames[i] = (arbitration_id, flip(data, rng), False)
    elif how == "cut":
        frames[i] = (arbitration_id, data[: rng.randrange(len(data))], False)
    elif how == "node":
        node = rng.randrange(MAX_NODE + 1)
        frames = [((a & ~NODE_MASK) | node, d, x) for a, d, x in frames]
    return frames


def can_stream_of(
    rng: random.Random, messages: int, garbage: int
) -> tuple[list[Frame], list[Message]]:
    """``messages`` random messages' frames (each whole or damaged) with ``garbage``
    frames between them, and the messages."""
    sent = [random_message(rng) for _ in range(messages)]
    parts = [damaged(_frames_of(msg), rng) for msg in sent]
    parts += [[garbage_frame(rng)] for _ in range(garbage)]
    rng.shuffle(parts)
    return [frame for part in parts for frame in part], sent


def can_stream(rng: random.Random, messages: int, garbage: int) -> list[Frame]:
    """The frames of :func:`can_stream_of`."""
    return can_stream_of(rng, messages, garbage)[0]


def can_frame_lists(garbage: int = 16) -> st.SearchStrategy[list[Frame]]:
    """Streams of frames (see :func:`can_stream`): a few messages in ``garbage`` frames."""
    return st.builds(
        can_stream, st.randoms(use_true_random=False), st.integers(1, 3), st.just(garbage)
    )


def can_streams_sent(garbage: int = 16) -> st.SearchStrategy[tuple[list[Frame], list[Message]]]:
    """:func:`can_frame_lists` with the messages whose frames (whole or damaged) they hold."""
    return st.builds(
        can_stream_of, st.randoms(use_true_random=False), st.integers(1, 3), st.just(garbage)
    )


def certainly_rejected(frame: Frame) -> bool:
    """A frame no decoder takes: extended id, an id piezo.dbc lacks, or the wrong length."""
    arbitration_id, data, extended = frame
    length = FRAME_LENGTHS.get(arbitration_id & ~NODE_MASK)
    return extended or length is None or len(data) != length


def fuzz_can_frames(
    decoder: FrameDecoder, frames: list[Frame], tally: Tally, what: str
) -> list[Message]:
    """Feed each frame (no exception may escape); a certain refusal counts exactly one.
    Returns the messages decoded."""
    before = decoder.rejected
    decoded: list[Message] = []
    for frame in frames:
        counted = decoder.rejected
        decoded += [msg for _, msg in decoder.feed(frame[0], frame[1], extended=frame[2])]
        if certainly_rejected(frame):
            assert decoder.rejected == counted + 1, f"{frame} refused without being counted"
    decoder.flush()
    tally.add(what, len(frames), decoder.rejected - before)
    return decoded
