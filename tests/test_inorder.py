"""`ordered_map`: results in the items' order, few items in flight, errors where they belong."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest
from hypothesis import given
from hypothesis import strategies as st

from piezoviz.viz.inorder import ordered_map


@given(
    st.lists(st.integers(), max_size=60),
    st.integers(min_value=1, max_value=4),
    st.integers(min_value=1, max_value=6),
)
def test_results_come_in_the_items_order(items: list[int], workers: int, ahead: int) -> None:
    assert list(ordered_map(lambda v: v * 3, items, workers=workers, ahead=ahead)) == [
        v * 3 for v in items
    ]


def test_no_more_than_ahead_items_are_taken_before_their_results_are() -> None:
    taken = 0
    most = 0
    lock = threading.Lock()

    def items() -> Iterator[int]:
        nonlocal taken
        for i in range(50):
            with lock:
                taken += 1
            yield i

    for i in ordered_map(lambda v: v, items(), workers=2, ahead=3):
        most = max(most, taken - i - 1)  # taken and not yet yielded, this one excepted
    assert most <= 2


def test_an_error_is_raised_where_its_result_would_be_and_later_work_is_not_started() -> None:
    started: list[int] = []

    def fn(v: int) -> int:
        started.append(v)
        if v == 3:
            raise ValueError("three")
        return v

    got: list[int] = []
    with pytest.raises(ValueError, match="three"):
        got.extend(ordered_map(fn, range(1000), workers=1, ahead=2))
    assert got == [0, 1, 2]
    assert max(started) <= 5  # what was in flight, not the rest of the stream
