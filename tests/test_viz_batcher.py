"""The recorder's live batching: a bounded buffer that lists what it lets go, and a
ticker that batches at a fixed rate, one batch at a time."""

from __future__ import annotations

import threading

import numpy as np

from piezoviz.viz.batcher import LiveBuffer, Ticker


def _rows(first: int, n: int) -> np.ndarray:
    rows = np.zeros((n, 9))
    rows[:, 0] = np.arange(first, first + n)
    return rows


def test_wire_steps_past_the_byte_bound_are_let_go_oldest_first_and_listed() -> None:
    buffer = LiveBuffer(max_bytes=3 * 64 * 72)
    with buffer.lock:
        for b in range(5):
            buffer.add_steps(_rows(64 * b, 64))
    assert buffer.steps_bytes == 3 * 64 * 72
    batch = buffer.take()
    assert [int(r[0, 0]) for r in batch.steps] == [128, 192, 256]
    assert batch.let_go == [(0, 63, 64), (64, 127, 64)]
    assert (buffer.steps_bytes, buffer.take().steps) == (0, [])


def test_a_ticker_batches_until_stopped_and_never_two_at_once() -> None:
    running, calls = [0], [0]
    enough = threading.Event()
    overlap: list[int] = []

    def flush() -> None:
        running[0] += 1
        overlap.append(running[0])
        calls[0] += 1
        if calls[0] >= 5:
            enough.set()
        running[0] -= 1

    ticker = Ticker(flush, 0.001, name="test-ticker")
    ticker.start()
    for _ in range(20):
        ticker.flush_now()  # beside the thread's own batches
    assert enough.wait(10)
    ticker.stop()
    after = calls[0]
    ticker.flush_now()
    assert calls[0] == after + 1
    assert max(overlap) == 1


def test_a_woken_ticker_batches_before_it_is_due_and_stops_without_one_more() -> None:
    calls: list[float] = []
    called = threading.Event()

    def flush() -> None:
        calls.append(1.0)
        called.set()

    ticker = Ticker(flush, 3600.0, name="test-ticker")  # never due in the test
    ticker.start()
    ticker.wake()
    assert called.wait(10)
    assert len(calls) == 1
    ticker.stop()  # wakes the thread to end it: no batch of its own
    assert len(calls) == 1
