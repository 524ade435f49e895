"""A recorder's counts: the resend rule, and counts written from many threads add up."""

from __future__ import annotations

import threading

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from piezoviz.viz.counters import Counters, fresh_steps


@given(st.lists(st.integers(0, 200), max_size=60), st.integers(-1, 50))
def test_a_step_is_fresh_when_beyond_every_seq_before_it(seqs: list[int], seen: int) -> None:
    fresh = fresh_steps(np.array(seqs, dtype=np.int64), seen)
    best = seen
    for seq, is_fresh in zip(seqs, fresh.tolist(), strict=True):
        assert is_fresh == (seq > best)
        best = max(best, seq)


def test_a_go_back_counts_its_steps_as_resent_across_batches() -> None:
    counts = Counters()
    assert counts.see(np.arange(0, 8)).all()
    again = counts.see(np.array([4, 5, 6, 7, 8, 9]))
    assert again.tolist() == [False] * 4 + [True] * 2
    assert (counts.resent, counts.seen) == (4, 9)
    assert counts.advance_acked(5) == 0
    assert counts.advance_acked(3) == 6  # an older ack: nothing new
    assert counts.acked_top == 5


def test_counts_written_from_many_threads_add_up() -> None:
    counts = Counters()

    def work() -> None:
        for _ in range(2000):
            counts.add(resent=1, steps_logged=2)
            counts.advance_acked(counts.acked_top + 1)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert (counts.resent, counts.steps_logged) == (8000, 16000)
