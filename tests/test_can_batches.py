"""A batch on CAN is executed whole and checked, or not at all.

Every planner of a bench sends as the bench's one node and a STEP frame does not say
whose batch it is, so two planners' frames can interleave and an interrupted planner
leaves half a batch on the bus.  BATCH_END's CRC-32 of the batch's frames is what tells:
a batch with a frame of another batch in it, or cut short, is dropped whole and counted,
never executed in part, and the planner's go-back-N sends it again.
"""

from __future__ import annotations

import itertools
import random
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from transport_helpers import close_enough, on_can, sample_steps

import transports.can
from piezoviz.board import VirtualBoard
from piezoviz.flow import FlowControl
from piezoviz.streaming import stream_plan
from planner import ExplicitCurve, plan
from transports.can import CanTransport
from transports.canframes import Frame, FrameDecoder, FrameEncoder, load_database
from transports.messages import Ack, Message, Reject, Steps
from transports.protocol import RejectCode

NODE = 3
BENCH = f"batches{NODE}"
ENCODER = FrameEncoder(NODE)
_DB = load_database()
STEP_ID = _DB.get_message_by_name("STEP").frame_id | NODE
END_ID = _DB.get_message_by_name("BATCH_END").frame_id | NODE


def feed(decoder: FrameDecoder, frames: Sequence[Frame]) -> list[Message]:
    return [msg for arbitration_id, data in frames for _, msg in decoder.feed(arbitration_id, data)]


def cut_before_end(frames: list[Frame]) -> list[Frame]:
    """A batch's frames without its last STEP and what follows it (a planner killed)."""
    last_step = max(i for i, (arbitration_id, _) in enumerate(frames) if arbitration_id == STEP_ID)
    return frames[:last_step]


def with_their_step(ours: Steps, theirs: Steps, seq: int) -> list[Frame]:
    """Our batch's frames with our STEP ``seq`` replaced by theirs of the same ``seq``."""
    mine = ENCODER.encode(ours)
    their_step = next(
        frame
        for frame, step in zip(
            (f for f in ENCODER.encode(theirs) if f[0] == STEP_ID), theirs.steps, strict=True
        )
        if step.seq == seq
    )
    steps = [i for i, frame in enumerate(mine) if frame[0] == STEP_ID]
    at = steps[[s.seq for s in ours.steps].index(seq)]
    assert mine[at] != their_step, "the two batches' steps must differ"
    return [*mine[:at], their_step, *mine[at + 1 :]]


OURS = sample_steps(7, 0, 6)
#: Another planner's batch of the same steps' numbers, each a different step.
THEIRS = Steps(
    9,
    [
        s.__class__(s.seq, s.kind, s.actuator, s.direction, s.theta_deg / 2, s.ds * 3, s.x, s.y,
                    s.alpha_deg)
        for s in sample_steps(9, 0, 6).steps
    ],
)  # fmt: skip


# -- the decoder --------------------------------------------------------------------------


def test_a_foreign_step_with_the_expected_seq_is_not_taken_into_a_batch() -> None:
    decoder = FrameDecoder(NODE)
    assert feed(decoder, with_their_step(OURS, THEIRS, 3)) == []
    assert decoder.rejected == 1
    assert not decoder.pending
    # the batch sent again, whole, is taken
    (got,) = feed(decoder, ENCODER.encode(OURS))
    assert close_enough(got, on_can(OURS))


def test_a_half_batch_is_never_handed_over() -> None:
    decoder = FrameDecoder(NODE)
    assert feed(decoder, cut_before_end(ENCODER.encode(OURS))) == []
    assert decoder.pending
    decoder.flush()  # what PARTIAL_TIMEOUT does
    assert not decoder.pending
    assert decoder.rejected == 1
    # cut short by the next planner's batch: dropped, and theirs taken whole
    assert feed(decoder, cut_before_end(ENCODER.encode(OURS))) == []
    (got,) = feed(decoder, ENCODER.encode(THEIRS))
    assert close_enough(got, on_can(THEIRS))
    assert decoder.rejected == 2


def test_a_batch_whose_end_names_another_run_or_check_is_dropped() -> None:
    frames = ENCODER.encode(OURS)
    other = ENCODER.encode(Steps(8, OURS.steps))
    for end in (other[-1], (END_ID, frames[-1][1][:4] + bytes(4))):
        decoder = FrameDecoder(NODE)
        assert feed(decoder, [*frames[:-1], end]) == []
        assert decoder.rejected == 1


def test_an_empty_batch_ends_too() -> None:
    frames = ENCODER.encode(Steps(7, []))
    assert [f[0] & ~0x3F for f in frames] == [
        _DB.get_message_by_name(n).frame_id for n in ("BATCH", "BATCH_END")
    ]
    decoder = FrameDecoder(NODE)
    assert feed(decoder, frames[:1]) == []
    assert feed(decoder, frames[1:]) == [Steps(7, [])]


def _interleavings(rng: random.Random, a: list[Frame], b: list[Frame]) -> list[Frame]:
    """``a`` and ``b`` merged at random, each in its own order."""
    merged: list[Frame] = []
    i = j = 0
    while i < len(a) or j < len(b):
        if j == len(b) or (i < len(a) and rng.random() < 0.5):
            merged.append(a[i])
            i += 1
        else:
            merged.append(b[j])
            j += 1
    return merged


@st.composite
def two_batches(draw: st.DrawFn) -> tuple[Steps, Steps]:
    """Two planners' batches of one bench: other runs, overlapping sequence numbers (so
    that each has STEP frames whose seq the other's batch expects)."""
    first = draw(st.integers(0, 8))
    count = draw(st.integers(0, 8))
    other_first = draw(st.integers(max(0, first - 4), first + 4))
    other_count = draw(st.integers(0, 8))
    ours = sample_steps(draw(st.integers(1, 2**32 - 1)), first, count)
    theirs = sample_steps(draw(st.integers(1, 2**32 - 1)), other_first, other_count)
    if draw(st.booleans()):  # the same steps, only the run differs
        theirs = Steps(theirs.run, ours.steps)
    return ours, theirs


@given(batches=two_batches(), rng=st.randoms(use_true_random=False), cut=st.integers(0, 3))
@settings(max_examples=examples(500), deadline=None)
def test_any_interleaving_of_two_batches_yields_only_whole_batches_of_their_own(
    batches: tuple[Steps, Steps], rng: random.Random, cut: int
) -> None:
    """Whatever the order their frames meet on the bus, and either cut short: what the
    decoder hands over is one of the two batches, whole, each step that batch's own; a
    batch whose frames met no frame of the other is handed over."""
    ours, theirs = batches
    a, b = ENCODER.encode(ours), ENCODER.encode(theirs)
    if cut & 1:
        a = a[: rng.randrange(len(a))]  # the planner killed mid-batch
    if cut & 2:
        b = b[: rng.randrange(len(b))]
    merged = _interleavings(rng, a, b)
    decoder = FrameDecoder(NODE)
    got = feed(decoder, merged)
    decoder.flush()
    whole = [on_can(ours), on_can(theirs)]
    for msg in got:
        assert isinstance(msg, Steps)
        assert any(close_enough(msg, w) for w in whole), (msg, whole)
    assert len(got) <= 2

    def untouched(frames: list[Frame], complete: bool) -> bool:
        """All of the batch's frames came, back to back."""
        if not complete or not frames:
            return False
        at = merged.index(frames[0])
        return merged[at : at + len(frames)] == frames

    for sent, frames, complete in ((ours, a, not cut & 1), (theirs, b, not cut & 2)):
        if untouched(frames, complete):
            assert any(close_enough(msg, on_can(sent)) for msg in got), (sent, merged)


# -- a board on the bus --------------------------------------------------------------------


def new_channel() -> str:
    return f"batches-{uuid.uuid4().hex[:8]}"


@contextmanager
def bench(
    channel: str | None = None, planner_bus: can.BusABC | None = None
) -> Iterator[tuple[VirtualBoard, can.BusABC, CanTransport]]:
    """A virtual board on a CAN bus of its own (``channel``); a raw bus to put frames on; a
    planner (on ``planner_bus``, when given: a bus of ``channel``)."""
    channel = channel or new_channel()
    with (
        CanTransport(BENCH, "board", channel=channel) as board_end,
        VirtualBoard(board_end) as board,
        can.Bus(interface="virtual", channel=channel) as raw,
        CanTransport(BENCH, "planner", channel=channel, bus=planner_bus) as planner,
    ):
        yield board, raw, planner


def put(raw: can.BusABC, frames: Sequence[Frame]) -> None:
    for arbitration_id, data in frames:
        raw.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))


def answer(planner: CanTransport, run: int, seq: int) -> Ack | Reject:
    """The board's first ack of ``run`` reaching ``seq`` (or a refusal of the run)."""
    while (msg := planner.recv(timeout=5.0)) is not None:
        if isinstance(msg, Reject) and msg.run == run:
            return msg
        if isinstance(msg, Ack) and msg.run == run and msg.seq >= seq:
            return msg
    raise AssertionError(f"the board did not answer run {run} within 5 s")


def test_a_board_executes_no_foreign_step() -> None:
    with bench() as (board, raw, planner):
        put(raw, ENCODER.encode(OURS))
        reference = answer(planner, OURS.run, 5)
    with bench() as (board, raw, planner):
        put(raw, with_their_step(OURS, THEIRS, 3))
        put(raw, ENCODER.encode(OURS))  # the planner's go-back-N
        got = answer(planner, OURS.run, 5)
        assert board.counts[OURS.run].executed == 6
    assert isinstance(reference, Ack)
    assert isinstance(got, Ack)
    assert (got.x, got.y, got.alpha_deg) == (reference.x, reference.y, reference.alpha_deg)


def test_a_half_batch_left_by_an_interrupted_planner_moves_nothing() -> None:
    with bench() as (board, raw, planner):
        put(raw, cut_before_end(ENCODER.encode(OURS)))  # killed mid-batch
        put(raw, ENCODER.encode(THEIRS))  # the next planner's run
        got = answer(planner, THEIRS.run, 5)
        assert isinstance(got, Ack), got  # not busy: run 7 never began
        assert OURS.run not in board.counts


def test_a_half_batch_is_given_up_after_the_partial_timeout_unexecuted(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(transports.can, "PARTIAL_TIMEOUT", 0.2)
    channel = new_channel()
    with (
        CanTransport(BENCH, "board", channel=channel) as board_end,
        can.Bus(interface="virtual", channel=channel) as raw,
    ):
        put(raw, cut_before_end(ENCODER.encode(OURS)))
        assert board_end.recv(timeout=1.0) is None  # given up after 0.2 s, not handed over
        assert board_end.rejected == 1
        put(raw, ENCODER.encode(OURS))
        got = board_end.recv(timeout=5.0)
        assert got is not None
        assert close_enough(got, on_can(OURS))


class ForeignStepBus(can.interfaces.virtual.VirtualBus):
    """A virtual bus on which the ``nth`` STEP frame sent is another planner's step of the
    same seq: its value changed, its seq kept (what an interleaving can put in a batch)."""

    def __init__(self, channel: Any, *, nth: int, **kwargs: Any) -> None:
        super().__init__(channel, **kwargs)
        self.steps = itertools.count()
        self.nth = nth
        self.replaced = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == STEP_ID and next(self.steps) == self.nth:
            data = bytearray(msg.data)
            data[3:8] = (123_456_789).to_bytes(5, "little", signed=True)  # 0.123456789
            msg = can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False)
            self.replaced += 1
        super().send(msg, timeout)


@pytest.mark.parametrize("nth", [5, 18])  # in a batch in the middle; in the last batch
def test_a_batch_dropped_for_a_foreign_step_is_sent_again_and_executed_once(nth: int) -> None:
    p = plan(ExplicitCurve("x**2", x0=-2, x_end=2), alpha_deg=120, ds=1, actuators=3, direction=1)
    channel = new_channel()
    with (
        ForeignStepBus(channel, nth=nth) as bus,
        bench(channel, bus) as (board, _, planner),
    ):
        result = stream_plan(p, planner, FlowControl(window=8, batch=4, ack_timeout=0.5))
        counts = board.counts[result.run_id]
        rejected = board.transport.rejected
    assert bus.replaced == 1
    assert result.acknowledged == len(p)
    assert result.resends >= 1
    assert counts.executed == len(p)  # each step once, none of them the foreign one
    assert rejected >= 1  # the batch, dropped whole
    assert result.max_position_error <= 1e-6
    assert set(result.rejects) <= {RejectCode.GAP}
