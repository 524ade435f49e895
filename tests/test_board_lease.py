"""The lease as a pure state machine, the board's use of it under a hostile clock, and the
state file's atomic, checked record."""

from __future__ import annotations

import math
import queue
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples

from piezoviz.board import (
    RECORD_SIZE,
    BoardConfig,
    Lease,
    SavedState,
    StateFile,
    StateFileError,
    Verdict,
    VirtualBoard,
    read_state,
)
from transports.base import Transport
from transports.messages import Ack, Message, Reject, Step, Steps
from transports.protocol import Direction, RejectCode, Status, StepKind

A, B = 0xA, 0xB


# -- the state machine -----------------------------------------------------------------------
def test_a_run_holds_the_board_until_released_stopped_or_silent_for_the_lease() -> None:
    lease = Lease(2.0)
    assert lease.admit(A, 0.0) is Verdict.BEGIN
    lease.begin(A, 0.0)
    assert lease.admit(A, 1.9) is Verdict.CONTINUE
    assert lease.admit(B, 1.9) is Verdict.BUSY
    assert lease.live(1.99)  # one reading, one answer
    assert not lease.live(2.0)
    assert lease.lapsed(2.0)
    assert not lease.lapsed(1.99)
    lease.heard(1.5)
    assert lease.admit(B, 3.0) is Verdict.BUSY
    assert lease.admit(B, 3.5) is Verdict.BEGIN
    lease.release()
    assert lease.admit(B, 1.6) is Verdict.BEGIN
    lease.begin(B, 1.6)
    assert lease.admit(A, 10.0) is Verdict.STALE  # a left run never comes back


def test_executing_counts_as_holding_and_a_stopped_run_continues_only_by_a_resume() -> None:
    lease = Lease(1.0)
    lease.begin(A, 0.0)
    lease.executing_batch(True)
    assert lease.admit(B, 100.0) is Verdict.BUSY  # mid-batch, however late
    assert lease.lapsed(100.0)  # ... but the holder's planner is silent: the board stops
    lease.stop()
    assert not lease.live(0.5)
    assert lease.admit(B, 0.5) is Verdict.BEGIN  # a stopped board is free for a new run
    assert lease.admit(A, 0.5) is Verdict.STOPPED
    assert lease.admit(A, 0.5, resume=True) is Verdict.CONTINUE
    lease.resume(0.5)
    assert lease.live(1.4)


def test_without_a_lease_nothing_holds_and_nothing_lapses() -> None:
    lease = Lease(0.0)
    lease.begin(A, 0.0)
    assert lease.admit(B, 0.0) is Verdict.BEGIN
    assert not lease.lapsed(1e9)


_events = st.lists(
    st.tuples(
        st.sampled_from(["begin", "heard", "release", "stop", "resume", "exec", "idle"]),
        st.sampled_from([A, B, A + B]),
        st.floats(0.0, 10.0),
    ),
    max_size=30,
)


def apply(lease: Lease, event: str, run: int, t: float) -> None:
    """One event of a drawn history at clock reading ``t``."""
    if event == "begin" and lease.admit(run, t) is Verdict.BEGIN:
        lease.begin(run, t)
    elif event == "heard":
        lease.heard(t)
    elif event == "release":
        lease.release()
    elif event == "stop":
        lease.stop()
    elif event == "resume":
        lease.resume(t)
    elif event == "restore":
        lease.restore(run, t, stopped=False)
    elif event in ("exec", "idle"):
        lease.executing_batch(event == "exec")


@pytest.mark.slow
@settings(max_examples=examples(300), deadline=None)
@given(_events, st.floats(0.0, 20.0))
def test_every_decision_is_a_function_of_the_state_and_one_clock_reading(
    events: list[tuple[str, int, float]], now: float
) -> None:
    """Laws: the holder is never BUSY to itself; at most one run is live; a live board
    makes every other run BUSY or STALE; a left run is STALE whatever the clock."""
    lease = Lease(2.0)
    for event, run, t in events:
        apply(lease, event, run, t)
    for run in (A, B, A + B):
        verdict = lease.admit(run, now)
        assert verdict is lease.admit(run, now)  # pure
        if run == lease.run:
            assert verdict in (Verdict.CONTINUE, Verdict.STOPPED)
        elif run in lease.left:
            assert verdict is Verdict.STALE
        else:
            assert (verdict is Verdict.BUSY) == lease.live(now)


# -- the board under a clock that jumps between any two readings ------------------------------
class Queued(Transport):
    """A board endpoint fed by the test; keeps what the board sends."""

    name = "queued"

    def __init__(self) -> None:
        super().__init__("test", "board")
        self.inbox: queue.Queue[Message] = queue.Queue()
        self.out: list[Message] = []

    def send(self, msg: Message) -> None:
        self.out.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[str, Message] | None:
        try:
            return "test", self.inbox.get(timeout=timeout)
        except queue.Empty:
            return None


class Jumping:
    """A clock that moves ``step`` s at every reading: no two readings agree."""

    def __init__(self, step: float) -> None:
        self.now, self.step = 0.0, step

    def __call__(self) -> float:
        self.now += self.step
        return self.now


def move(seq: int) -> Step:
    return Step(seq, StepKind.MOVE, 1, Direction.NONE, 0.0, 1.0, 0.0, 0.0, 0.0)


def start() -> Step:
    return Step(0, StepKind.START, 0, Direction.NONE, 0.0, 0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("jump", [0.0, 0.99, 1.0, 1.01, 1e6])
def test_another_run_mid_paced_batch_is_answered_whatever_the_clock_does(jump: float) -> None:
    """Regression: the board once read the clock twice for one decision; with the lease
    ending between the readings, the look-ahead inside a paced batch re-entered the
    batch's lock and the board hung for ever.  Now: one reading per decision, no lock;
    the intruder is refused at once (executing holds the board), and the batch either
    completes or, when the clock says the holder's planner has been silent for the
    lease, stops at a step boundary."""
    wire = Queued()
    config = BoardConfig(as_fast_as_possible=False, linear_speed_mm_s=200.0, lease_s=1.0)
    board = VirtualBoard(wire, config, clock=Jumping(jump))
    wire.inbox.put(Steps(A, [start(), *(move(i) for i in range(1, 21))]))  # ~0.1 s
    wire.inbox.put(Steps(B, [start()]))  # seen by the batch's first look-ahead
    with board:
        deadline = time.monotonic() + 10
        while not any(isinstance(m, Ack) and m.seq == board.last_seq for m in wire.out[-3:]):
            assert time.monotonic() < deadline, "the board never finished the batch (a hang?)"
            time.sleep(0.001)
    refusals = [m for m in wire.out if isinstance(m, Reject)]
    assert [(m.run, m.code) for m in refusals] == [(B, RejectCode.BUSY)]
    assert board.run == A
    if jump < 1.0 / 3:  # a planner never silent for the lease: the batch completes
        assert board.last_seq == 20
    else:  # the lease lapsed at the first boundary read after it: stopped there
        assert board.last_seq < 20
        assert board.status == Status.STOPPED


# -- the state file -----------------------------------------------------------------------------
def test_a_saved_state_reads_back_and_survives_a_new_state_file(tmp_path: Path) -> None:
    path = tmp_path / "board.state"
    state = SavedState(7, 41, 1.5, -2.0, 359.5, 12.25, 0xBEEF, 0xF00D, stopped=True)
    writer = StateFile(path)
    writer.save(state)
    writer.close()
    assert read_state(path) == state
    assert path.stat().st_size == RECORD_SIZE
    assert not (tmp_path / "board.state.tmp").exists()


def test_a_reader_never_sees_a_torn_record_while_a_board_saves(tmp_path: Path) -> None:
    path = tmp_path / "board.state"
    writer = StateFile(path)
    writer.save(SavedState(1, 0, 0.0, 0.0, 0.0, 0.0, 1))
    done = threading.Event()

    def save_forever() -> None:
        seq = 0
        while not done.is_set():
            seq += 1
            writer.save(SavedState(1, seq, seq * 0.5, -seq * 0.5, 0.0, float(seq), 1))

    thread = threading.Thread(target=save_forever)
    thread.start()
    try:
        seen = set()
        for _ in range(2000):
            got = read_state(path)  # never a StateFileError: old or new, never half
            assert got is not None
            assert got.x == got.last * 0.5
            seen.add(got.last)
    finally:
        done.set()
        thread.join()
        writer.close()
    assert len(seen) > 1


@pytest.mark.parametrize("size", [0, 1, 10, RECORD_SIZE - 1, RECORD_SIZE + 1])
def test_a_state_file_of_the_wrong_size_is_refused(tmp_path: Path, size: int) -> None:
    path = tmp_path / "board.state"
    path.write_bytes(b"PZB2" + bytes(max(0, size - 4)) if size >= 4 else bytes(size))
    with pytest.raises(StateFileError, match="not a piezoviz board state file"):
        read_state(path)
    assert read_state(path, reset=True) is None


def test_a_missing_state_file_is_a_new_board_and_reading_it_creates_nothing(
    tmp_path: Path,
) -> None:
    path = tmp_path / "board.state"
    assert read_state(path) is None
    assert not path.exists()  # so that the board reading it next sees it missing too
    board = VirtualBoard(Queued(), state_file=path)
    board.close_state()
    assert read_state(path) is not None


@pytest.mark.parametrize(
    ("where", "why"),
    [
        ("missing-dir/board.state", "cannot create the board state file .*: no such directory"),
        ("a-file/board.state", "cannot open the board state file .*: Not a directory"),
    ],
)
def test_a_state_file_that_cannot_be_created_is_refused(
    tmp_path: Path, where: str, why: str
) -> None:
    (tmp_path / "a-file").write_text("")
    with pytest.raises(StateFileError, match=f"^{why}"):
        read_state(tmp_path / where)


def test_a_board_restarted_on_its_state_keeps_its_id(tmp_path: Path) -> None:
    path = tmp_path / "board.state"
    first = VirtualBoard(Queued(), state_file=path)
    first.handle(Steps(A, [start(), move(1)]))
    first.close_state()  # it crashed: the kernel releases the file's lock
    second = VirtualBoard(Queued(), state_file=path)
    assert second.board_id == first.board_id
    assert (second.run, second.last_seq) == (A, 1)
    assert VirtualBoard(Queued()).board_id != first.board_id
    assert math.isfinite(second.pose.x)
    assert isinstance(first.transport, Queued)
    assert [m for m in first.transport.out if isinstance(m, Ack)][-1].seq == 1
    second.close_state()


@settings(max_examples=examples(300), deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(["begin", "heard", "release", "stop", "resume", "restore"]),
                  st.floats(0.0, 10.0)),
        max_size=20,
    ),
    st.floats(0.0, 20.0),
)  # fmt: skip
def test_driven_means_a_planner_spoke_within_the_lease_and_holds_the_run(
    events: list[tuple[str, float]], now: float
) -> None:
    lease = Lease(2.0)
    last_word: float | None = None  # when a planner last spoke (None: none since the state)
    for event, t in events:
        began = event == "begin" and lease.admit(A, t) is Verdict.BEGIN
        heard = event == "heard" and not lease.released
        apply(lease, event, A, t)
        if began or heard or event == "resume":
            last_word = t
        elif event == "restore":
            last_word = None
    holds = lease.run == A and not lease.released and not lease.stopped
    spoke = last_word is not None and now - last_word < 2.0
    assert lease.driven(now) == (holds and spoke)
