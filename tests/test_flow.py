"""The flow-control pieces on their own: FlowControl, Window, AckClock, LatencySample."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples

from piezoviz.flow import AckClock, FlowControl, LatencySample, Window, plan_steps
from planner import ExplicitCurve, Plan, plan, plan_blocks

CURVE = ExplicitCurve("x**2", x0=-2.0, x_end=2.0)


def whole() -> Plan:
    return plan(CURVE, ds=0.05)


def blocks(size: int) -> Iterator[Plan]:
    return plan_blocks(CURVE, ds=0.05, block=size)


class Counting:
    """An iterator of blocks that counts how many were pulled."""

    def __init__(self, it: Iterator[Plan]) -> None:
        self.it, self.pulled = it, 0

    def __iter__(self) -> Counting:
        return self

    def __next__(self) -> Plan:
        block = next(self.it)
        self.pulled += 1
        return block


def test_flow_control_is_frozen_and_checked() -> None:
    flow = FlowControl()
    with pytest.raises(dataclasses.FrozenInstanceError):
        flow.window = 3  # type: ignore[misc]
    for bad in ({"window": 0}, {"batch": 0}, {"ack_timeout": 0.0}, {"board_timeout": -1.0}):
        with pytest.raises(ValueError, match="must be"):
            FlowControl(**bad)
    with pytest.raises(ValueError, match="resend_limit >= 0"):
        FlowControl(resend_limit=-1)
    with pytest.raises(ValueError, match="must be"):
        FlowControl(ack_timeout=math.nan)
    narrow = FlowControl(window=100, batch=64).for_events(10)
    assert (narrow.window, narrow.batch) == (10, 10)


def test_plan_steps_number_a_blocks_steps_from_its_first() -> None:
    p = whole()
    steps = plan_steps(p)
    assert [s.seq for s in steps] == list(range(len(p)))
    block = p.slice(5, 9)
    assert [s.seq for s in plan_steps(block)] == [5, 6, 7, 8]
    assert plan_steps(block) == steps[5:9]
    assert plan_steps(p, 3, 6) == steps[3:6]


@settings(max_examples=examples(60), deadline=None)
@given(
    size=st.integers(1, 40),
    batch=st.integers(1, 9),
    window=st.integers(1, 30),
    script=st.lists(st.tuples(st.sampled_from(["send", "ack", "rewind"]), st.integers(0, 40))),
)
def test_a_window_sends_the_plans_steps_in_order_and_goes_back_to_the_first_unacked(
    size: int, batch: int, window: int, script: list[tuple[str, int]]
) -> None:
    """Whatever the block size, sends, acks and rewinds, the window hands out exactly the
    plan's steps from ``next``, holds at most a window and a block, and a rewind resends from
    the first unacknowledged step."""
    reference = plan_steps(whole())
    n = len(reference)
    w = Window(blocks(size), n)
    high = 0
    for action, k in script:
        if action == "send":
            limit = w.acked + 1 + window
            first = w.next
            steps, again = w.take(limit, batch, 1.0)
            assert steps == reference[first : min(first + batch, limit, n)]
            assert again == max(0, min(first + len(steps), high) - first)
            high = max(high, first + len(steps))
        elif action == "ack" and w.next > w.acked + 1:
            seq = w.acked + 1 + k % (w.next - w.acked - 1)
            before = w.acked
            latencies = w.ack(seq, 3.0)
            assert latencies is not None
            assert len(latencies) == seq - before
            assert w.acked == seq
            assert w.step(seq) == reference[seq]
            assert w.ack(seq, 4.0) is None  # a stale ack advances nothing
        elif action == "rewind":
            given_up = w.rewind(2.0)
            assert given_up >= 0
            assert w.next == w.acked + 1
        assert w.held <= window + batch + size + 1
        assert w.acked < w.next <= n


def test_a_window_pulls_blocks_only_as_it_needs_them() -> None:
    n = len(whole())
    counting = Counting(blocks(10))
    w = Window(counting, n)
    assert counting.pulled == 1
    steps, _ = w.take(5, 5, 0.0)
    assert [s.seq for s in steps] == [0, 1, 2, 3, 4]
    assert counting.pulled == 1
    w.take(25, 20, 0.0)
    assert counting.pulled == 3  # steps 5..24: blocks 0..2
    lat = w.ack(24, 0.5)
    assert lat is not None
    np.testing.assert_allclose(lat, 0.5)
    assert w.held <= 6  # the last acknowledged step and what remains of its block


def test_a_resumed_window_starts_after_the_acknowledged_step() -> None:
    reference = plan_steps(whole())
    w = Window(blocks(7), len(reference), acked=30)
    assert w.step(30) == reference[30]  # the last acknowledged step: its planned pose
    steps, again = w.take(40, 4, 0.0)
    assert steps == reference[31:35]
    assert again == 0
    with pytest.raises(ValueError, match="outside the plan"):
        Window(blocks(7), len(reference), acked=len(reference))


def test_an_ack_past_what_was_sent_counts_unsent_steps_with_no_latency() -> None:
    w = Window(blocks(8), len(whole()))
    w.take(4, 4, 1.0)
    lat = w.ack(20, 2.0)  # a board further along (a resume): steps 4..20 never sent here
    assert lat is not None
    assert len(lat) == 21
    np.testing.assert_allclose(lat[:4], 1.0)
    assert np.isnan(lat[4:]).all()
    assert w.next == 21


def test_blocks_that_do_not_make_the_plan_are_refused() -> None:
    p = whole()
    short = iter([p.slice(0, 10)])
    w = Window(short, len(p))
    with pytest.raises(ValueError, match="end at event 10"):
        w.take(20, 20, 0.0)
    gap = iter([p.slice(0, 10), p.slice(11, 20)])
    w = Window(gap, len(p))
    with pytest.raises(ValueError, match="does not follow 10"):
        w.take(20, 20, 0.0)


def test_the_ack_clock_times_out_and_gives_up_after_the_limit() -> None:
    clock = AckClock(FlowControl(ack_timeout=0.5, resend_limit=2), now=10.0)
    assert not clock.due(10.4)
    assert clock.wait_s(10.2) == pytest.approx(0.3)
    assert clock.due(10.5)
    clock.timed_out(10.5)
    clock.timed_out(11.0)
    assert clock.exhausted
    clock.acked(11.2)  # progress clears the count
    assert not clock.exhausted
    clock.progress(20.0)  # a long step announced to end at 20 s
    assert not clock.due(20.4)
    assert clock.due(20.5)


def test_the_latency_sample_keeps_every_latency_up_to_its_size_then_a_fair_sample() -> None:
    small = LatencySample(size=100)
    small.add(np.arange(60.0))
    assert list(small.values) == list(range(60))
    big = LatencySample(size=1000, seed=1)
    values = np.random.default_rng(2).exponential(1.0, 200_000)
    for part in np.array_split(values, 397):
        big.add(part)
    assert big.count == len(values)
    assert len(big.values) == 1000
    assert np.percentile(big.values, 50) == pytest.approx(np.percentile(values, 50), rel=0.15)
    assert np.percentile(big.values, 99) == pytest.approx(np.percentile(values, 99), rel=0.3)


def test_a_gap_is_stale_when_its_step_was_sent_before_the_last_rewind() -> None:
    w = Window(blocks(10), len(whole()))
    w.take(8, 8, 1.0)  # steps 0..7 sent at t = 1
    assert w.ack(2, 1.1) is not None  # srtt from this ack: 0.0125 s
    assert not w.stale_gap(5, 2.0)  # sent, unacknowledged, no rewind yet: a real gap
    assert w.stale_gap(2, 2.0)  # already acknowledged
    assert w.stale_gap(9, 2.0)  # never sent
    assert w.stale_gap(10_000, 2.0)  # not in the plan
    w.rewind(3.0)
    assert w.stale_gap(5, 3.5)  # sent at t = 1, before the rewind: the resend answers it
    w.take(8, 8, 3.0)  # resent at the rewind
    assert w.stale_gap(5, 3.01)  # within a round trip of the rewind
    assert not w.stale_gap(5, 3.5)
