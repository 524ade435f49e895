"""One run, one planner: a board refuses a resume of a run whose planner it has heard within
its lease (``held``), unless the resume takes the run over, which stops it first so that the
planner driving it hears ``stopped``.  A board restarted on its state has heard no planner."""

from __future__ import annotations

from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
from test_board import Clock, Recorder, _refused, move, rec, start
from test_board_lease import apply

from piezoviz.board import BoardConfig, Lease, Verdict, VirtualBoard
from transports.messages import Ack, Heartbeat, Reject, Steps, Stop, Sync
from transports.protocol import RejectCode, Status

RUN = 0x1234


def _driven(clock: Clock, **config: float) -> VirtualBoard:
    board = VirtualBoard(Recorder(), BoardConfig(**config), clock=clock)  # type: ignore[arg-type]
    board.handle(Steps(RUN, [start(), move(1, 1), move(2, 2)]))
    return board


def test_a_resume_while_the_runs_planner_drives_it_is_refused_held() -> None:
    clock = Clock()
    board = _driven(clock)
    clock.now += 1.0  # its planner spoke 1 s ago: within the 2 s lease
    reject = _refused(board, Sync(RUN, 2, 0.0, 0.0, 0.0, resume=True), RejectCode.HELD)
    assert "driven by its planner right now" in reject.detail
    assert "1.00 s ago" in reject.detail
    board.handle(Steps(RUN, [move(3, 3)]))  # the planner that drives it goes on
    assert board.last_seq == 3
    clock.now += 2.0  # ... then falls silent for the lease: a resume goes on
    board.handle(Sync(RUN, 3, 0.0, 0.0, 0.0, resume=True))
    assert rec(board).of(Ack)[-1].seq == 3
    board.handle(Steps(RUN, [move(4, 1)]))
    assert board.last_seq == 4


def test_a_take_over_stops_the_run_for_the_planner_driving_it_then_resumes_it() -> None:
    clock = Clock()
    board = _driven(clock)
    clock.now += 0.1
    out = rec(board).out
    before = len(out)
    board.handle(Sync(RUN, 2, 0.0, 0.0, 0.0, resume=True, take_over=True))
    said = out[before:]
    stopped = [m for m in said if isinstance(m, Heartbeat) and m.status == Status.STOPPED]
    assert stopped, said  # the planner that drove the run hears it was stopped ...
    assert isinstance(said[-1], Ack)  # ... and the new one its resume acknowledged after
    assert said.index(stopped[0]) < len(said) - 1
    assert board.status == Status.IDLE
    assert any("taken over by another planner" in why for why in board.stops)
    board.handle(Steps(RUN, [move(3, 1)]))
    assert board.last_seq == 3


def test_a_stopped_or_released_run_resumes_at_once() -> None:
    clock = Clock()
    board = _driven(clock)
    board.handle(Steps(RUN, []))  # its planner is done
    board.handle(Sync(RUN, 2, 0.0, 0.0, 0.0, resume=True))
    assert rec(board).of(Ack)[-1].seq == 2
    board.handle(Steps(RUN, [move(3, 1)]))  # the resumer drives it now
    board.handle(Stop(RUN))  # piezoviz stop
    board.handle(Sync(RUN, 3, 0.0, 0.0, 0.0, resume=True))
    board.handle(Steps(RUN, [move(4, 1)]))
    assert board.last_seq == 4
    assert not [m for m in rec(board).out if isinstance(m, Reject)]


def test_a_board_restarted_on_its_state_has_heard_no_planner(tmp_path: Path) -> None:
    clock = Clock()
    state = tmp_path / "board.state"
    first = VirtualBoard(Recorder(), state_file=state, clock=clock)
    first.handle(Steps(RUN, [start(), move(1, 1)]))
    first.close_state()  # killed: the kernel releases the lock
    second = VirtualBoard(Recorder(), state_file=state, clock=clock)
    assert second.holder == RUN  # held against other runs for a lease ...
    second.handle(Sync(RUN, 1, 0.0, 0.0, 0.0, resume=True))  # ... but resumable at once
    assert rec(second).of(Ack)[-1].seq == 1
    second.close_state()


@settings(max_examples=300, deadline=None)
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
        began = event == "begin" and lease.admit(RUN, t) is Verdict.BEGIN
        heard = event == "heard" and not lease.released
        apply(lease, event, RUN, t)
        if began or heard or event == "resume":
            last_word = t
        elif event == "restore":
            last_word = None
    holds = lease.run == RUN and not lease.released and not lease.stopped
    spoke = last_word is not None and now - last_word < 2.0
    assert lease.driven(now) == (holds and spoke)
