"""Property tests of the wire codecs: msgpack (zenoh) and the DBC frames (CAN).

Laws: every message encodes and decodes back (exactly for msgpack; within each
signal's stated resolution for CAN); values a frame cannot carry are refused
with a TransportError, never wrapped; garbage of any shape is counted, never
raised.
"""

from __future__ import annotations

import math
from enum import Enum, IntEnum

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from transport_helpers import close_enough, on_can

from transports import TransportError
from transports.canframes import (
    MAX_NODE,
    REJECT_CODES,
    STATUSES,
    FrameDecoder,
    FrameEncoder,
    load_database,
    node_of,
    unwrap_seq,
)
from transports.codec import CodecError, MessageCodec, kind_of
from transports.messages import (
    Ack,
    Heartbeat,
    Message,
    Reject,
    Step,
    Steps,
    Stop,
    Sync,
    Telemetry,
)
from transports.protocol import Direction, RejectCode, Role, Status, StepKind, can_values

# -- strategies within the CAN ranges (msgpack carries anything) ----------------
runs = st.integers(0, 2**32 - 1)
seqs = st.integers(-1, 2**23 - 1)
coords = st.floats(-2147.0, 2147.0)
headings = st.floats(-540.0, 540.0)
volts = st.floats(-327.0, 327.0)


@st.composite
def step_lists(draw: st.DrawFn) -> list[Step]:
    first = draw(st.integers(0, 2**20))
    kinds = draw(st.lists(st.integers(0, 2), max_size=20))
    steps = []
    for i, kind in enumerate(kinds):
        steps.append(
            Step(
                first + i,
                StepKind(kind),
                draw(st.integers(0, 15)),
                Direction(draw(st.integers(0, 2))),
                draw(st.floats(0.0, 360.0)),
                draw(st.floats(-549.0, 549.0)),
                draw(coords),
                draw(coords),
                draw(headings),
            )
        )
    return steps


boards = st.integers(0, 2**32 - 1)

messages: st.SearchStrategy[Message] = st.one_of(
    st.builds(Steps, runs, step_lists()),
    st.builds(Sync, runs, seqs, coords, coords, headings, st.integers(0, 2**64 - 1), st.booleans()),
    st.builds(Stop, runs),
    st.builds(Ack, runs, seqs, coords, coords, headings, boards),
    st.builds(
        Telemetry,
        runs,
        seqs,
        st.floats(0.0, 1e6),
        coords,
        coords,
        headings,
        st.integers(-1, 15),
        st.lists(volts, max_size=15),
        st.sampled_from(STATUSES),
        st.floats(0.0, 655.0),
        boards,
    ),
    st.builds(Reject, runs, seqs, st.sampled_from(REJECT_CODES), st.text(max_size=20), boards),
    st.builds(
        Heartbeat, st.sampled_from(tuple(Role)), st.sampled_from(STATUSES), runs, seqs, boards
    ),
)

CODEC = MessageCodec()
ENCODER = FrameEncoder(5)


def _can_trip(msg: Message, node: int = 5) -> list[Message]:
    decoder = FrameDecoder(node)
    out = []
    for arbitration_id, data in ENCODER.encode(msg):
        out += [m for _, m in decoder.feed(arbitration_id, data)]
    assert decoder.rejected == 0
    return out


# -- msgpack ---------------------------------------------------------------------
@given(messages)
def test_msgpack_round_trip_is_exact(msg: Message) -> None:
    assert CODEC.decode(CODEC.encode(msg)) == msg


def test_a_step_with_codes_of_no_kind_or_direction_decodes_for_the_board_to_refuse() -> None:
    """Another planner's unknown code reaches the board (which refuses it by reason) rather
    than the codec dropping the batch unread; the known codes decode as the enums."""
    odd = Steps(1, [Step(1, StepKind(7), 1, Direction(5), 0.0, 1.0, 0.0, 0.0, 0.0)])
    got = CODEC.decode(CODEC.encode(odd))
    assert isinstance(got, Steps)
    assert (got.steps[0].kind, got.steps[0].direction) == (7, 5)
    assert StepKind(7) not in StepKind  # no member is made up
    raw = msgspec.msgpack.encode(["steps", 1, [[1, 1, 1, 2, 5.0, 0.0, 0.0, 0.0, 0.0]]])
    plain = CODEC.decode(raw)
    assert isinstance(plain, Steps)
    assert (plain.steps[0].kind, plain.steps[0].direction) == (StepKind.ROTATE, Direction.CCW)
    assert type(plain.steps[0].kind) is StepKind


@given(messages)
def test_a_payloads_kind_is_read_from_its_first_bytes(msg: Message) -> None:
    assert kind_of(CODEC.encode(msg)) == msg.__struct_config__.tag


@given(st.binary(max_size=40))
def test_the_kind_of_garbage_is_none_or_the_tag_it_begins_with(payload: bytes) -> None:
    kind = kind_of(payload)
    if kind is not None:  # a tagged array's beginning, by chance
        assert payload[0] & 0xF0 == 0x90 or payload[0] in (0xDC, 0xDD)
        assert kind.encode("utf-8", "replace") in payload or "\ufffd" in kind


@given(st.binary(max_size=200))
def test_msgpack_garbage_is_a_codec_error(payload: bytes) -> None:
    try:
        msg = CODEC.decode(payload)
    except CodecError:
        return
    assert CODEC.decode(CODEC.encode(msg)) == msg  # by chance a valid message


@given(messages, st.integers(0, 100))
def test_truncated_msgpack_is_a_codec_error(msg: Message, cut: int) -> None:
    payload = CODEC.encode(msg)
    with pytest.raises(CodecError):
        CODEC.decode(payload[: min(cut, len(payload) - 1)])


# -- CAN frames ------------------------------------------------------------------
#: the resolution each float field is carried at (half of it is the rounding error)
RESOLUTION = {
    "theta_deg": 1e-9,
    "ds": 1e-9,
    "x": 1e-6,
    "y": 1e-6,
    "alpha_deg": 1e-9,
    "time_s": 1e-6,
    "eta_s": 0.01,
    "voltages": 0.01,
}


@pytest.mark.slow
@settings(max_examples=examples(300))
@given(messages)
def test_can_round_trip_within_resolution(msg: Message) -> None:
    got = _can_trip(msg)
    assert len(got) == 1
    expected = on_can(msg)
    assert type(got[0]) is type(expected)
    for name in expected.__struct_fields__:
        want, have = getattr(expected, name), getattr(got[0], name)
        if name == "steps":
            for w, h in zip(want, have, strict=True):
                for field in Step.__struct_fields__:
                    tol = RESOLUTION.get(field, 0.0) * (0.5 + 1e-6) + 1e-12
                    assert close_enough(getattr(h, field), getattr(w, field), tol), (field, w, h)
        else:
            tol = RESOLUTION.get(name, 0.0) * (0.5 + 1e-6) + 1e-12
            assert close_enough(have, want, tol), (name, want, have)


@given(
    st.sampled_from(
        [
            Sync(1, -1, 2148.0, 0.0, 0.0),
            Sync(1, -1, math.nan, 0.0, 0.0),
            Sync(1, -2, 0.0, 0.0, 0.0),
            Ack(2**32, 0, 0.0, 0.0, 0.0),
            Ack(1, 0, 0.0, 0.0, 541.0),
            Steps(1, [Step(1, StepKind.ROTATE, 1, Direction.CW, 361.0, 0.0, 0.0, 0.0, 0.0)]),
            Steps(1, [Step(1, StepKind.MOVE, 1, Direction.NONE, 0.0, -5001.0, 0.0, 0.0, 0.0)]),
            Steps(1, [Step(1, StepKind.MOVE, 16, Direction.NONE, 0.0, 1.0, 0.0, 0.0, 0.0)]),
            Steps(1, [Step(1, StepKind(3), 1, Direction.NONE, 0.0, 1.0, 0.0, 0.0, 0.0)]),
            Steps(1, [Step(-1, StepKind.MOVE, 1, Direction.NONE, 0.0, 1.0, 0.0, 0.0, 0.0)]),
            Telemetry(1, 1, 0.0, 0.0, 0.0, 0.0, 0, [400.0], Status.IDLE),
            Telemetry(1, 1, 0.0, 0.0, 0.0, 0.0, 0, [0.0], "dancing"),  # type: ignore[arg-type]
            Heartbeat("tester", "idle", 1, 1),  # type: ignore[arg-type]
            Reject(1, 1, "other", ""),  # type: ignore[arg-type]
        ]
    )
)
def test_can_refuses_what_it_cannot_carry(msg: Message) -> None:
    with pytest.raises(TransportError, match="CAN"):
        ENCODER.encode(msg)


@pytest.mark.parametrize(
    ("frame", "signal", "enum"),
    [
        ("REJECT", "code", RejectCode),
        ("HEARTBEAT", "status", Status),
        ("BOARD_HEADING", "status", Status),
        ("HEARTBEAT", "role", Role),
        ("STEP", "kind", StepKind),
        ("STEP", "direction", Direction),
    ],
)
def test_every_dbc_value_table_is_its_enum_and_its_range_holds_every_member(
    frame: str, signal: str, enum: type[Enum]
) -> None:
    """The DBC and transports.protocol say the same: no member missing, none extra,
    none renumbered, and the signal's range admits every member (so a new code
    cannot travel as something else)."""
    sig = load_database().get_message_by_name(frame).get_signal_by_name(signal)
    assert sig.choices is not None
    table = {int(raw): str(name) for raw, name in sig.choices.items()}
    if issubclass(enum, IntEnum):
        want = {m.value: m.name.lower() for m in enum}
    else:
        want = can_values(enum)  # type: ignore[arg-type]
    assert table == want
    assert (sig.minimum, sig.maximum) == (min(want), max(want))


def test_a_reject_code_outside_the_table_is_a_rejected_frame_not_another_code() -> None:
    encoder, decoder = FrameEncoder(1), FrameDecoder(1)
    (fid, data), board_id = encoder.encode(Reject(3, 4, RejectCode.BUSY, "", 9))
    assert decoder.feed(fid, data) == []  # the board id follows
    assert decoder.feed(*board_id) == [(1, Reject(3, 4, RejectCode.BUSY, "", 9))]
    for raw in (0, max(can_values(RejectCode)) + 1, 255):
        forged = data[:7] + bytes([raw])
        assert decoder.feed(fid, forged) == []
        assert decoder.feed(*board_id) == []
    assert decoder.rejected == 6  # each forged frame, and the board id left without it


def test_stop_has_the_highest_can_priority_of_every_frame() -> None:
    db = load_database()
    stop = db.get_message_by_name("STOP").frame_id
    assert all(stop < m.frame_id for m in db.messages if m.name != "STOP")
    ((fid, _),) = FrameEncoder(5).encode(Stop(0x1234))
    assert fid == stop | 5


def test_step_seq_wraps_at_16_bits_and_unwraps() -> None:
    steps = Steps(
        3,
        [
            Step(s, StepKind.MOVE, 1, Direction.NONE, 0.0, 1.0, 0.0, 0.0, 0.0)
            for s in range(65530, 65545)
        ],
    )
    (got,) = _can_trip(steps)
    assert isinstance(got, Steps)
    assert [s.seq for s in got.steps] == list(range(65530, 65545))


@given(st.integers(0, 2**31), st.integers(-32767, 32768))
def test_unwrap_finds_the_nearest_seq(last: int, delta: int) -> None:
    seq = max(0, last + delta)
    assert unwrap_seq(seq % 65536, last) == seq


@pytest.mark.parametrize("last", [0, 1, 32767, 32768, 65535, 10**6])
def test_unwrap_goes_forward_on_a_tie_and_never_below_zero(last: int) -> None:
    """Half the modulo away either way: forward (a board's next steps are ahead); near 0, the
    nearest seq behind would be negative, so it is the one ahead."""
    assert unwrap_seq((last + 32768) % 65536, last) == last + 32768
    for low in range(0, 65536, 4099):
        got = unwrap_seq(low, last)
        assert got >= 0
        assert got % 65536 == low
        assert -32767 <= got - last <= 32768 or last < 32767


def test_node_of_bench() -> None:
    assert node_of("bench1") == 1
    assert node_of("bench63") == 63
    assert node_of("lab0") == 0
    assert node_of("lab007") == node_of("lab7") == 7  # the number, not its spelling
    assert 0 <= node_of("lab-west") <= MAX_NODE
    assert node_of("lab-west") == node_of("lab-west")  # a CRC: the same on every machine
    assert node_of("bench3") != node_of("bench4")


@pytest.mark.parametrize(
    ("bench", "number"), [("lab64", 64), ("lab99", 99), ("lab100", 100), ("bench-2024", 2024)]
)
def test_a_bench_ending_in_a_number_beyond_the_nodes_is_refused(bench: str, number: int) -> None:
    with pytest.raises(TransportError, match=rf"^bench '{bench}' ends in {number}, and a CAN"):
        node_of(bench)


def test_frames_of_other_nodes_are_ignored_not_counted() -> None:
    decoder = FrameDecoder(6)
    for arbitration_id, data in ENCODER.encode(Ack(1, 1, 0.0, 0.0, 0.0)):
        assert decoder.feed(arbitration_id, data) == []
    assert decoder.rejected == 0


KNOWN_IDS = sorted(m.frame_id | 5 for m in load_database().messages)


@given(
    st.lists(
        st.tuples(
            st.one_of(st.sampled_from(KNOWN_IDS), st.integers(0, 0x7FF)),
            st.binary(max_size=8),
            st.booleans(),
        ),
        max_size=50,
    ),
    messages,
)
def test_can_garbage_is_counted_and_decoding_recovers(
    garbage: list[tuple[int, bytes, bool]], msg: Message
) -> None:
    decoder = FrameDecoder(None)
    for arbitration_id, data, extended in garbage:
        decoder.feed(arbitration_id, data, extended=extended)  # never raises
    decoder.flush()
    got = []
    for arbitration_id, data in ENCODER.encode(msg):
        got += [m for _, m in decoder.feed(arbitration_id, data)]
    assert got
    assert close_enough(got[-1], on_can(msg), 0.01)


@given(st.sampled_from(KNOWN_IDS), st.integers(0, 7))
def test_short_frames_are_counted(arbitration_id: int, length: int) -> None:
    decoder = FrameDecoder(None)
    assert decoder.feed(arbitration_id, bytes(length)) == []
    assert decoder.rejected == 1


@given(st.integers(0, 0x7FF).filter(lambda i: i & ~0x3F not in {k & ~0x3F for k in KNOWN_IDS}))
def test_unknown_ids_are_counted(arbitration_id: int) -> None:
    decoder = FrameDecoder(None)
    assert decoder.feed(arbitration_id, bytes(8)) == []
    assert decoder.rejected == 1


def test_out_of_range_raw_values_are_counted() -> None:
    decoder = FrameDecoder(5)
    step_id = 0x100 | 5
    batch = ENCODER.encode(
        Steps(1, [Step(1, StepKind.ROTATE, 1, Direction.CW, 10.0, 0.0, 0.0, 0.0, 0.0)])
    )
    decoder.feed(*batch[0])
    # θ raw all ones: 1099.5 ° > 360 °
    data = bytearray(batch[1][1])
    data[3:8] = b"\xff" * 5
    assert decoder.feed(step_id, bytes(data)) == []
    assert decoder.rejected == 1
