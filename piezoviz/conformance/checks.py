"""The conformance checks of a board's wire: heartbeats, acks, resends, refusals, ids.

Each check drives the board with a few short runs of its own (see
:mod:`piezoviz.conformance.probe`) and returns an
:class:`~piezoviz.conformance.probe.Outcome`.
"""

from __future__ import annotations

import time
from collections import Counter

from piezoviz.conformance.probe import (
    GARBAGE_RUN,
    HEARTBEAT_PERIOD_S,
    Outcome,
    Probe,
    Run,
    fmt_acks,
    no_ack,
)
from transports.messages import Ack, Heartbeat, Reject, Telemetry
from transports.protocol import NO_RUN, RejectCode, Role

__all__ = [
    "check_busy_while_leased",
    "check_gap_refused",
    "check_garbage_survived",
    "check_heartbeat",
    "check_idempotent_resend",
    "check_in_order_acks",
    "check_one_board_id",
    "check_unknown_run_refused",
]


def check_heartbeat(probe: Probe) -> Outcome:
    """Board heartbeats at the period, no gap a planner would take for a dead board."""
    name = "heartbeat"
    start = time.monotonic()
    probe.listen(probe.settings.listen_s)
    end = time.monotonic()
    times = [
        t
        for t, m in probe.heard
        if t >= start and isinstance(m, Heartbeat) and m.role == Role.BOARD
    ]
    if len(times) < 2:
        return Outcome(
            name,
            False,
            f"{len(times)} board heartbeat(s) in {end - start:.2f} s "
            f"(one every {HEARTBEAT_PERIOD_S:g} s expected)",
        )
    longest = max(b - a for a, b in zip([start, *times], [*times, end], strict=True))
    period = (times[-1] - times[0]) / (len(times) - 1)
    lost = probe.settings.heartbeat_lost_s
    passed = longest < lost and period <= 1.5 * HEARTBEAT_PERIOD_S
    return Outcome(
        name,
        passed,
        f"{len(times)} board heartbeats in {end - start:.2f} s: every {period:.3f} s, longest "
        f"silence {longest:.3f} s (expected: every {HEARTBEAT_PERIOD_S:g} s, "
        f"never {lost:g} s without)",
    )


def check_in_order_acks(probe: Probe) -> Outcome:
    """Cumulative, in-order acks of two batches sent back to back; each ack's pose is
    the pose after its step; no later heartbeat is behind an ack, telemetry never goes back."""
    name = "in-order-acks"
    since = time.monotonic()
    with probe.new_run() as run:
        run.send(0, 2)
        run.send(3, 6)
        last = run.ack_of(6)
        if last is None:
            return Outcome(
                name,
                False,
                f"{no_ack(run, 'the last', 6)}; acks seen: {fmt_acks(run.acks)}",
            )
        probe.listen(probe.settings.settle_s)  # what the board says after its ack
    seqs = [a.seq for a in run.acks]
    if seqs != sorted(seqs):
        return Outcome(name, False, f"acks out of order: {fmt_acks(run.acks)}")
    for ack in run.acks:
        if (why := run.pose_error(ack)) is not None:
            return Outcome(name, False, why)
    # Heartbeats travel in order with acks (zenoh: one key), telemetry among itself.
    acked = reported = -1
    for msg in [m for t, m in probe.heard if t >= since and getattr(m, "run", None) == run.run]:
        if isinstance(msg, Ack):
            acked = max(acked, msg.seq)
        elif isinstance(msg, Heartbeat) and msg.seq < acked:
            return Outcome(
                name,
                False,
                f"step {acked} was acknowledged, then a heartbeat said the last executed is "
                f"{msg.seq}",
            )
        elif isinstance(msg, Telemetry):
            if msg.seq < reported:
                return Outcome(
                    name, False, f"telemetry went back from step {reported} to {msg.seq}"
                )
            reported = msg.seq
    return Outcome(
        name,
        True,
        f"2 batches (0..2, 3..6) acknowledged {fmt_acks(run.acks)}, "
        "each at the pose after its step",
    )


def check_idempotent_resend(probe: Probe) -> Outcome:
    """Steps sent again are re-acknowledged, not executed; an overlap runs only its new steps."""
    name = "idempotent-resend"
    with probe.new_run() as run:
        if (why := run.first_batch(4)) is not None:
            return Outcome(name, False, why)
        run.acks.clear()
        run.send(3, 4)  # a turn and a move, both executed already
        again = run.ack_of(4)
        if again is None:
            return Outcome(name, False, f"steps 3..4 sent again: {no_ack(run, 're-sent', 4)}")
        if again.seq != 4 or (why := run.pose_error(again)) is not None:
            return Outcome(
                name,
                False,
                f"steps 3..4 sent again: {why or f'ack of {again.seq}'}",
            )
        if (why := run.goes_on(2, 6, "new")) is not None:
            return Outcome(name, False, f"steps 2..6 (2..4 done): {why}")
    return Outcome(
        name,
        True,
        "steps 3..4 sent again: acknowledged at the same pose; "
        "2..6 (2..4 done): 5..6 executed once",
    )


def check_gap_refused(probe: Probe) -> Outcome:
    """A step beyond the next expected one is refused as ``gap`` and changes nothing."""
    name = "gap-refused"
    with probe.new_run() as run:
        if (why := run.first_batch(2)) is not None:
            return Outcome(name, False, why)
        run.acks.clear()
        run.send(4, 5)  # step 3 missing
        if (why := run.refused(RejectCode.GAP, 4)) is not None:
            beyond = [a.seq for a in run.acks if a.seq > 2]
            acked = f", acks of {beyond}" if beyond else ""
            return Outcome(name, False, f"steps 4..5 after 2: {why}{acked}")
        if (why := run.goes_on(3, 5)) is not None:
            return Outcome(name, False, f"steps 3..5 after the gap: {why}")
    return Outcome(
        name,
        True,
        "steps 4..5 after 2: refused as gap of step 4; 3..5 then acknowledged at the right pose",
    )


def check_busy_while_leased(probe: Probe) -> Outcome:
    """A second run is refused as ``busy`` while the first holds the board."""
    name = "busy-while-leased"
    first = probe.new_run()
    with first:
        if first.step(0, 2) is None:
            return Outcome(name, False, no_ack(first, "the holder's", 2))
        with probe.new_run() as second:
            second.send(0, 2)
            if (why := second.refused(RejectCode.BUSY)) is not None:
                return Outcome(name, False, f"a second run while the first holds the board: {why}")
            probe.listen(probe.settings.settle_s)
            if acks := second.acks_heard():
                return Outcome(name, False, f"the refused run was acknowledged: {fmt_acks(acks)}")
            held = first.step(3, 4)
            if held is None or (why := first.pose_error(held)) is not None:
                return Outcome(
                    name, False, f"the holder after the refusal: {why or no_ack(first, 'its', 4)}"
                )
            first.release()
            taken = second.step(0, 2)
            if taken is None:
                return Outcome(
                    name,
                    False,
                    "busy while held, but after the holder released the "
                    f"board: {no_ack(second, 'the next run', 2)}",
                )
    return Outcome(
        name,
        True,
        "a second run refused as busy (nothing executed) while the first "
        "held the board; accepted once it was released",
    )


def check_unknown_run_refused(probe: Probe) -> Outcome:
    """Steps of a run that never began, and of run 0, are refused as ``unknown-run``."""
    name = "unknown-run-refused"
    settle = probe.settings.settle_s
    seen = []
    for label, run, first in (("no start step", probe.new_run(), 3), ("run id 0", None, 0)):
        target = run if run is not None else Run(probe, NO_RUN)
        target.send(first, first + 1)
        if (why := target.refused(RejectCode.UNKNOWN_RUN)) is not None:
            return Outcome(name, False, f"{label}: {why}")
        probe.listen(settle)
        if acks := target.acks_heard():
            return Outcome(name, False, f"{label}: refused, yet acknowledged: {fmt_acks(acks)}")
        seen.append(f"{label}: refused as unknown-run")
    return Outcome(name, True, ", ".join(seen) + ", nothing acknowledged")


def check_garbage_survived(probe: Probe) -> Outcome:
    """After a burst of garbage on the wire the board has executed none of it (its
    damaged start batches of :data:`GARBAGE_RUN`) and still executes a run correctly."""
    name = "garbage-survived"
    if probe.garbage is None:
        return Outcome(name, False, "this transport cannot put garbage on the wire")
    what = probe.garbage()
    probe.listen(probe.settings.settle_s)
    if executed := [m for _, m in probe.heard if isinstance(m, Ack) and m.run == GARBAGE_RUN]:
        return Outcome(name, False, f"after {what}: executed a damaged batch: {fmt_acks(executed)}")
    with probe.new_run() as run:
        if (why := run.goes_on(0, 6, "a new run")) is not None:
            return Outcome(name, False, f"after {what}: {why}")
    return Outcome(name, True, f"after {what}: a run of 7 steps acknowledged at the right pose")


def check_one_board_id(probe: Probe) -> Outcome:
    """Everything the board said in the session carries one board id (never 0)."""
    name = "one-board-id"
    probe.listen(probe.settings.settle_s)
    ids = Counter(
        m.board for _, m in probe.heard if isinstance(m, Ack | Telemetry | Reject | Heartbeat)
    )
    if not ids:
        return Outcome(name, False, "the board said nothing")
    if 0 in ids:
        return Outcome(name, False, f"{ids[0]} of {ids.total()} board messages carry no id (0)")
    if len(ids) > 1:
        listed = ", ".join(f"{i:#010x} ({n})" for i, n in ids.most_common(5))
        return Outcome(name, False, f"{len(ids)} board ids on one bench: {listed}")
    ((board, count),) = ids.items()
    return Outcome(name, True, f"all {count} board messages from board {board:#010x}")
