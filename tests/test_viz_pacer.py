"""One viewer's chunk budget shared: the recorders it shows send their batches in turn
through one pacer, so that more benches do not send the viewer more chunks a second."""

from __future__ import annotations

import itertools
import time

from piezoviz.viz.batcher import Pacer
from piezoviz.viz.recorder import VIEWER_CHUNKS_PER_S, live_interval, viewer_pacer


class _Member:
    """A recorder's stand-in: sends ``chunks`` a batch, noting when."""

    def __init__(self, name: str, chunks: int, calls: list[tuple[str, float, int]]) -> None:
        self.name, self.chunks, self.calls = name, chunks, calls

    def __call__(self) -> int:
        self.calls.append((self.name, time.monotonic(), self.chunks))
        return self.chunks


def _run_until(pacer: Pacer, calls: list[tuple[str, float, int]], n: int) -> None:
    deadline = time.monotonic() + 30
    while len(calls) < n and time.monotonic() < deadline:
        time.sleep(0.01)
    pacer.stop()
    assert len(calls) >= n


def test_members_of_a_pacer_send_in_turn_and_never_beyond_its_budget() -> None:
    calls: list[tuple[str, float, int]] = []
    rate = 200.0  # chunks a second
    with Pacer(rate, floor_s=0.0, name="test-pacer") as pacer:
        for name in "abc":
            pacer.add(_Member(name, 10, calls))
        _run_until(pacer, calls, 12)
    names = [c[0] for c in calls]
    # Each in its turn, none starved (from the round after the last was added).
    first = names.index("c")
    assert names[first : first + 6] == list("cab" * 2)
    # However slow the machine, never faster than the budget: a batch of 10 chunks starts
    # the next member's 10 / rate s later (less the few instructions before it is called).
    for (_, t0, sent), (_, t1, _) in itertools.pairwise(calls):
        assert t1 - t0 >= 0.8 * sent / rate


def test_a_pacers_rounds_take_at_least_its_floor_when_its_members_send_nothing() -> None:
    calls: list[tuple[str, float, int]] = []
    with Pacer(1.0, floor_s=0.05, name="test-pacer") as pacer:
        pacer.add(_Member("idle", 0, calls))
        pacer.add(_Member("idle2", 0, calls))
        _run_until(pacer, calls, 8)
    # Members that send nothing are not held by the budget, and a round still lasts the
    # floor (no busy loop).
    idle = [t for name, t, _ in calls if name == "idle"]
    # A round's members are called as the machine lets the thread run, its start on time:
    # n rounds span at least n - 1 floors, less one for the first call's delay.
    assert len(idle) >= 4
    assert idle[-1] - idle[0] >= (len(idle) - 2) * 0.05
    # Charged a chunk each at one a second, eight calls would take seven seconds.
    assert calls[7][1] - calls[0][1] < 7.0


def test_a_member_removed_is_sent_no_more() -> None:
    calls: list[tuple[str, float, int]] = []
    with Pacer(1000.0, floor_s=0.01, name="test-pacer") as pacer:
        member = _Member("a", 1, calls)
        pacer.add(member)
        pacer.add(_Member("b", 1, calls))
        _run_until_names(calls, {"a", "b"})
        pacer.remove(member)
        removed_at = time.monotonic()
        _run_until_names(calls, {"b"}, after=removed_at + 0.1)
    assert not [c for c in calls if c[0] == "a" and c[1] > removed_at + 0.05]


def _run_until_names(
    calls: list[tuple[str, float, int]], names: set[str], after: float = 0.0
) -> None:
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if names <= {c[0] for c in list(calls) if c[1] > after}:
            return
        time.sleep(0.01)
    raise AssertionError(f"not all of {names} called")


def test_a_viewers_pacer_is_its_chunk_budget_a_lone_bench_batching_as_before() -> None:
    pacer = viewer_pacer("test")
    assert pacer.chunks_per_s == VIEWER_CHUNKS_PER_S
    assert pacer.floor_s == live_interval(True, file=False)
