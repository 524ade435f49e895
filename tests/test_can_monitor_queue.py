"""A CAN monitor that does not read keeps nothing unbounded: its reader thread takes every
frame off python-can's ``virtual`` bus as it comes (python-can's own queue of that bus is
unbounded), and its receive queue holds at most ``queue_size`` (steps, or messages) and
counts the rest as dropped; the wire's senders never wait for it."""

from __future__ import annotations

import itertools
import time

from transports.can import CanTransport
from transports.messages import Heartbeat, Step, Steps
from transports.protocol import Direction, Role, Status, StepKind

_channels = itertools.count()
BATCH = 8


def batch(first: int) -> Steps:
    return Steps(
        7,
        [
            Step(seq, StepKind.MOVE, 1, Direction.CW, 0.0, 0.1, 0.0, 0.0, 0.0)
            for seq in range(first, first + BATCH)
        ],
    )


def test_a_monitor_that_never_reads_drains_the_bus_and_holds_a_bounded_queue() -> None:
    channel = f"pz-mq{next(_channels)}"
    batches = 400
    with (
        CanTransport("lab1", "monitor", channel=channel, queue_size=100) as monitor,
        CanTransport("lab1", "planner", channel=channel) as planner,
    ):
        t0 = time.monotonic()
        for i in range(batches):
            planner.send(batch(i * BATCH))
        sent_in = time.monotonic() - t0
        # python-can's queue under the monitor empties though the monitor never reads
        deadline = time.monotonic() + 20
        while monitor.bus.queue.qsize() or monitor._decoder.pending:  # type: ignore[attr-defined]
            assert time.monotonic() < deadline, monitor.counts()
            time.sleep(0.01)
        counts = monitor.counts()
        held = 100 // BATCH  # whole batches of 8 steps in a queue of 100
        assert counts["queue_high_water"] == held * BATCH <= 100
        assert counts["dropped"] == batches - held
        got = [monitor.recv(0.5) for _ in range(held)]
        assert [m.steps[0].seq for m in got if isinstance(m, Steps)] == [
            i * BATCH for i in range(held)
        ]  # the first ones, in order: what came after a full queue was dropped
        assert monitor.recv(0.0) is None
        # room again: the next message is taken
        planner.send(Heartbeat(Role.BOARD, Status.IDLE, 0, -1, board=5))
        assert monitor.recv(5.0) == Heartbeat(Role.BOARD, Status.IDLE, 0, -1, board=5)
    print(f"\n{batches} batches sent in {sent_in:.3f} s beside a monitor that never read: {counts}")


def test_a_monitor_closes_promptly_and_its_reader_ends() -> None:
    channel = f"pz-mq{next(_channels)}"
    monitor = CanTransport("*", "monitor", channel=channel)
    reader = monitor._reader
    assert reader is not None
    assert reader.is_alive()
    t0 = time.monotonic()
    monitor.close()
    assert time.monotonic() - t0 < 1.0
    assert not reader.is_alive()
