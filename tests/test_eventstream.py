"""The streaming reader's own laws: the seqs a run has taken, as intervals."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from piezoviz.viz.eventstream import SeqSet


@given(
    adds=st.lists(st.lists(st.integers(0, 300), max_size=40), max_size=12),
    probe=st.lists(st.integers(-5, 305), max_size=60),
)
def test_a_seq_set_holds_exactly_the_seqs_added(adds: list[list[int]], probe: list[int]) -> None:
    taken = SeqSet()
    seen: set[int] = set()
    for i, seqs in enumerate(adds):
        taken.add(np.array(sorted(seqs) if i % 2 else seqs, dtype=np.int64))
        seen |= set(seqs)
    assert taken.contains(np.array(probe, dtype=np.int64)).tolist() == [s in seen for s in probe]
    # Its intervals stay few: sorted, apart (never touching), one per stretch of seqs.
    assert np.all(taken.lo < taken.hi)
    assert np.all(taken.hi[:-1] < taken.lo[1:])
    stretches = sum(1 for s in seen if s - 1 not in seen)
    assert len(taken.lo) == stretches


def test_a_run_of_ten_million_seqs_in_order_is_one_interval() -> None:
    taken = SeqSet()
    for start in range(0, 10_000_000, 8_192):
        taken.add(np.arange(start, min(start + 8_192, 10_000_000), dtype=np.int64))
    assert (taken.lo.tolist(), taken.hi.tolist()) == ([0], [10_000_000])
    taken.add(np.array([12_000_000, 5], dtype=np.int64))  # a gap, and one taken again
    assert (taken.lo.tolist(), taken.hi.tolist()) == ([0, 12_000_000], [10_000_000, 12_000_001])
