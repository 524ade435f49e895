"""The virtual driver board: execution, pose integration, refusals, idempotence, threads."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import TypeVar

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from plan_helpers import fig5_plan, pose_close, table1_plan

from piezoviz.board import (
    BoardConfig,
    Drive,
    StateFileError,
    VirtualBoard,
    sector_drive,
    sector_voltages,
)
from piezoviz.flow import plan_steps
from transports.base import Transport, TransportError
from transports.messages import (
    Ack,
    Heartbeat,
    Message,
    Reject,
    Step,
    Steps,
    Stop,
    Sync,
    Telemetry,
)
from transports.protocol import ALL_SECTORS, Direction, RejectCode, Role, Status, StepKind

RUN = 0x1234
M = TypeVar("M", Ack, Reject, Telemetry, Heartbeat)


class Recorder(Transport):
    """A board endpoint that keeps what the board sends (nothing arrives by itself)."""

    name = "recorder"

    def __init__(self) -> None:
        super().__init__("test", "board")
        self.out: list[Message] = []

    def send(self, msg: Message) -> None:
        self.out.append(msg)
        self.sent += 1

    def _recv_internal(self, timeout: float | None) -> tuple[str, Message] | None:
        time.sleep(min(timeout or 0.0, 0.005))
        return None

    def of(self, cls: type[M]) -> list[M]:
        return [m for m in self.out if isinstance(m, cls)]


@pytest.fixture
def board() -> VirtualBoard:
    return VirtualBoard(Recorder())


def rec(board: VirtualBoard) -> Recorder:
    assert isinstance(board.transport, Recorder)
    return board.transport


def start(seq: int = 0, x: float = 0.0, y: float = 0.0, alpha: float = 0.0) -> Step:
    return Step(seq, StepKind.START, 0, Direction.NONE, 0.0, 0.0, x, y, alpha)


def rotate(seq: int, theta: float, direction: Direction = Direction.CCW, actuator: int = 1) -> Step:
    return Step(seq, StepKind.ROTATE, actuator, direction, theta, 0.0, 0.0, 0.0, 0.0)


def move(seq: int, actuator: int, ds: float = 1.0) -> Step:
    return Step(seq, StepKind.MOVE, actuator, Direction.NONE, 0.0, ds, 0.0, 0.0, 0.0)


# -- the drive -------------------------------------------------------------------------------
@pytest.mark.parametrize("c", [3, 4, 6])
def test_a_rotate_drives_every_sector_with_phases_360_over_c_apart(c: int) -> None:
    ccw = sector_drive(
        StepKind.ROTATE, 1, Direction.CCW, actuators=c, amplitude_v=50, frequency_hz=1e3
    )
    cw = sector_drive(
        StepKind.ROTATE, 1, Direction.CW, actuators=c, amplitude_v=50, frequency_hz=1e3
    )
    beta = 360.0 / c
    assert ccw.amplitudes == (50.0,) * c
    assert ccw.phases_deg == pytest.approx([(k * beta) % 360 for k in range(c)])
    assert cw.phases_deg == pytest.approx([(-k * beta) % 360 for k in range(c)])
    assert ccw.phases_deg != cw.phases_deg  # the direction sets the phase order


def test_a_move_drives_its_actuators_sector_alone() -> None:
    drive = sector_drive(
        StepKind.MOVE, 2, Direction.NONE, actuators=3, amplitude_v=80, frequency_hz=1e3
    )
    assert drive.amplitudes == (0.0, 80.0, 0.0)
    assert sector_drive(
        StepKind.START, 0, 0, actuators=3, amplitude_v=80, frequency_hz=1
    ).amplitudes == (
        0.0,
        0.0,
        0.0,
    )


def test_sector_voltages_are_harmonic_and_sum_to_zero_on_a_three_phase_turn() -> None:
    drive = sector_drive(
        StepKind.ROTATE, 1, Direction.CCW, actuators=3, amplitude_v=10, frequency_hz=50
    )
    for t in (0.0, 0.0013, 0.007):
        v = sector_voltages(drive, t)
        assert sum(v) == pytest.approx(0.0, abs=1e-9)
        assert v[0] == pytest.approx(10 * math.sin(2 * math.pi * 50 * t))
    assert sector_voltages(Drive((5.0,), (90.0,), 1.0), 0.0) == pytest.approx([5.0])


# -- pose integration --------------------------------------------------------------------------
def test_start_places_rotate_turns_and_move_slides_along_the_actuator_axis(
    board: VirtualBoard,
) -> None:
    board.handle(Steps(RUN, [start(0, 1.0, 2.0, 10.0), rotate(1, 20.0, Direction.CCW)]))
    assert board.pose == pytest.approx((1.0, 2.0, 30.0))
    board.handle(Steps(RUN, [rotate(2, 50.0, Direction.CW)]))
    assert board.pose.alpha_deg == pytest.approx(340.0)  # cw subtracts, kept in [0, 360)
    board.handle(Steps(RUN, [move(3, 2, 2.0)]))  # actuator 2's axis: 340 + 120 = 100°
    x, y, _ = board.pose
    assert (x, y) == pytest.approx(
        (1.0 + 2 * math.cos(math.radians(100)), 2 + 2 * math.sin(math.radians(100)))
    )
    acks = rec(board).of(Ack)
    assert [a.seq for a in acks] == [1, 2, 3]
    assert acks[-1] == Ack(RUN, 3, x, y, board.pose.alpha_deg, board.board_id)


@pytest.mark.parametrize("make", [table1_plan, fig5_plan], ids=["table1", "fig5"])
@pytest.mark.parametrize("batch", [1, 7, 64])
def test_the_integrated_pose_follows_the_plan_within_1e_6(make: object, batch: int) -> None:
    p = make()  # type: ignore[operator]
    board = VirtualBoard(Recorder(), record=True)
    steps = plan_steps(p)
    for i in range(0, len(steps), batch):
        board.handle(Steps(RUN, steps[i : i + batch]))
        acked = steps[min(i + batch, len(steps)) - 1].seq
        ack = rec(board).of(Ack)[-1]
        assert isinstance(ack, Ack)
        assert ack.seq == acked
        assert pose_close(
            (ack.x, ack.y, ack.alpha_deg), (p.x[acked], p.y[acked], p.alpha_deg[acked]), 1e-6
        )
    assert pose_close(board.pose, p.final_pose(), 1e-6)
    assert board.counts[RUN].executed == len(p)
    assert board.executed_log == [
        (RUN, i, min(i + batch, len(p)) - 1) for i in range(0, len(p), batch)
    ]


# -- idempotence and refusals ------------------------------------------------------------------
def test_a_repeated_step_is_acknowledged_again_not_executed(board: VirtualBoard) -> None:
    board.handle(Steps(RUN, [start(), rotate(1, 30.0), move(2, 1)]))
    before = board.pose
    board.handle(Steps(RUN, [rotate(1, 30.0), move(2, 1)]))
    assert board.pose == before
    board.handle(Steps(RUN, [move(2, 1), rotate(3, 10.0)]))  # overlapping resend
    assert board.pose.alpha_deg == pytest.approx(40.0)
    counts = board.counts[RUN]
    assert (counts.executed, counts.duplicates, counts.rejected) == (4, 3, 0)
    assert [m.seq for m in rec(board).of(Ack)] == [2, 2, 3]


def _refused(board: VirtualBoard, msg: Steps | Sync, code: str) -> Reject:
    state = (board.pose, board.run, board.last_seq)
    board.handle(msg)
    rejects = rec(board).of(Reject)
    assert rejects, f"nothing refused, expected {code}"
    reject = rejects[-1]
    assert isinstance(reject, Reject)
    assert reject.code == code
    assert (board.pose, board.run, board.last_seq) == state
    return reject


def test_a_sequence_gap_is_refused_and_changes_nothing(board: VirtualBoard) -> None:
    board.handle(Steps(RUN, [start(), rotate(1, 30.0)]))
    reject = _refused(board, Steps(RUN, [move(3, 1), move(4, 1)]), "gap")
    assert reject.seq == 3
    assert "expected 2" in reject.detail
    assert board.counts[RUN].rejected == 1


@pytest.mark.parametrize(
    ("step", "code"),
    [
        (move(1, 4), "bad-actuator"),
        (move(1, 0), "bad-actuator"),
        (rotate(1, 10.0, actuator=9), "bad-actuator"),
        (Step(1, StepKind(7), 1, Direction.NONE, 0.0, 1.0, 0.0, 0.0, 0.0), "unknown-kind"),
        (rotate(1, 10.0, direction=Direction.NONE), "bad-direction"),
        (rotate(1, math.nan), "bad-value"),
        (move(1, 1, -1.0), "bad-value"),
        (move(1, 1, math.inf), "bad-value"),
        (start(1, math.nan), "bad-value"),
    ],
)
def test_what_the_board_cannot_do_is_refused(board: VirtualBoard, step: Step, code: str) -> None:
    board.handle(Steps(RUN, [start()]))
    reject = _refused(board, Steps(RUN, [step, move(2, 1)]), code)
    assert reject.seq == 1
    assert board.counts[RUN].executed == 1  # the step after the refused one is not looked at


def test_steps_executed_before_a_refusal_in_the_same_batch_stand(board: VirtualBoard) -> None:
    board.handle(Steps(RUN, [start(), move(1, 1), move(2, 5), move(3, 2)]))
    assert board.last_seq == 1
    assert rec(board).of(Ack)[-1].seq == 1
    assert rec(board).of(Reject)[-1].seq == 2


def test_steps_of_a_run_the_board_is_not_in_are_refused(board: VirtualBoard) -> None:
    _refused(board, Steps(RUN, [move(1, 1)]), "unknown-run")  # fresh board, no start
    board.handle(Steps(RUN, [start(0, 5.0, 5.0)]))
    board.handle(Steps(RUN, []))  # RUN's planner is done: the board is free
    _refused(board, Steps(RUN + 1, [move(7, 1)]), "unknown-run")
    _refused(board, Sync(0, 3, 0.0, 0.0, 0.0), "unknown-run")  # 0 means no run


def test_a_new_run_with_a_start_begins_and_the_old_run_is_stale(board: VirtualBoard) -> None:
    board.handle(Steps(RUN, [start(), move(1, 1)]))
    board.handle(Steps(RUN, []))  # end of run
    board.handle(Steps(RUN + 1, [start(0, 9.0, 9.0, 45.0)]))
    assert (board.run, board.last_seq, board.pose) == (RUN + 1, 0, (9.0, 9.0, 45.0))
    _refused(board, Steps(RUN, [start(), move(1, 1)]), "stale-run")  # a late duplicate
    _refused(board, Sync(RUN, 1, 0.0, 0.0, 0.0), "stale-run")
    assert board.counts[RUN].executed == 2
    assert board.counts[RUN + 1].executed == 1


def test_a_sync_places_a_fresh_board_and_never_moves_a_board_back(board: VirtualBoard) -> None:
    board.handle(Sync(RUN, 10, 1.0, 2.0, 370.0))
    assert (board.run, board.last_seq, board.pose) == (RUN, 10, (1.0, 2.0, 10.0))
    board.handle(Steps(RUN, [move(11, 1), move(12, 1)]))
    pose = board.pose
    board.handle(Sync(RUN, 11, 0.0, 0.0, 0.0))  # older than the board's state
    assert (board.last_seq, board.pose) == (12, pose)
    assert rec(board).of(Ack)[-1] == Ack(RUN, 12, *pose, board.board_id)
    board.handle(Sync(RUN, 20, 3.0, 4.0, 5.0))  # newer: the planner knows better
    assert (board.last_seq, board.pose) == (20, (3.0, 4.0, 5.0))
    assert board.counts[RUN].syncs == 3


@settings(max_examples=examples(60), deadline=None)
@given(data=st.data())
def test_any_resend_schedule_executes_every_step_exactly_once(data: st.DataObject) -> None:
    """Law: whatever prefix-overlapping batches arrive, the result is one in-order execution."""
    steps = plan_steps(table1_plan())
    n = len(steps)
    board = VirtualBoard(Recorder(), record=True)
    done = 0
    while done < n:
        lo = data.draw(st.integers(0, done), label="lo")  # resend from anywhere acknowledged
        hi = data.draw(st.integers(done + 1, n), label="hi")
        board.handle(Steps(RUN, steps[lo:hi]))
        done = hi
    counts = board.counts[RUN]
    assert counts.executed == n
    assert counts.rejected == 0
    segments = board.executed_log
    assert [s for _, a, b in segments for s in range(a, b + 1)] == list(range(n))
    reference = VirtualBoard(Recorder())
    reference.handle(Steps(RUN, steps))
    assert board.pose == reference.pose


# -- one controller per bench: the lease ------------------------------------------------------
def _held(board: VirtualBoard) -> tuple[tuple[float, float, float], int, int, int]:
    return (board.pose, board.run, board.last_seq, board.counts[RUN].executed)


def test_a_live_run_holds_the_board_another_run_is_refused_as_busy(board: VirtualBoard) -> None:
    board.handle(Steps(RUN, [start(0, 1.0, 2.0), move(1, 1)]))
    assert board.holder == RUN
    held = _held(board)
    for other in (
        Steps(RUN + 1, [start(0, 9.0, 9.0)]),  # a new run's start
        Sync(RUN + 1, 5, 9.0, 9.0, 9.0),  # a new run's sync
        Steps(RUN + 1, [move(7, 1)]),  # steps of a run the board is not in
    ):
        reject = _refused(board, other, "busy")
        assert reject.run == RUN + 1
        assert f"run {RUN:#010x} is in progress" in reject.detail
    assert _held(board) == held
    assert RUN + 1 not in board.counts  # nothing of the refused run is executed, or known
    assert board.busy_refusals == 3
    board.handle(Steps(RUN, [move(2, 2)]))  # the holder continues
    board.handle(Sync(RUN, 0, 0.0, 0.0, 0.0))  # and may re-sync (resume)
    assert (board.last_seq, board.counts[RUN].executed) == (2, 3)


def test_the_end_of_a_run_frees_the_board_at_once(board: VirtualBoard) -> None:
    board.handle(Steps(RUN, [start(), move(1, 1)]))
    board.handle(Steps(RUN + 7, []))  # another run's end says nothing about this one
    assert board.holder == RUN
    board.handle(Steps(RUN, []))
    assert board.holder == 0
    board.handle(Steps(RUN, [move(1, 1)]))  # a late duplicate of the run does not hold it again
    assert board.holder == 0
    board.handle(Steps(RUN + 1, [start(0, 3.0, 4.0)]))
    assert (board.run, board.holder, board.pose) == (RUN + 1, RUN + 1, (3.0, 4.0, 0.0))


class Clock:
    """A clock that moves only when told (s)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_silent_runs_lease_expires_and_a_new_run_is_accepted() -> None:
    clock = Clock()
    board = VirtualBoard(Recorder(), BoardConfig(lease_s=2.0), clock=clock)
    board.handle(Steps(RUN, [start(), move(1, 1)]))
    clock.now += 1.5
    _refused(board, Steps(RUN + 1, [start()]), "busy")
    board.handle(Sync(RUN, 1, 0.0, 0.0, 0.0))  # the planner's keep-alive renews the lease
    clock.now += 1.5
    _refused(board, Steps(RUN + 1, [start()]), "busy")
    clock.now += 0.6  # the planner crashed: nothing renews it
    assert board.holder == 0
    board.handle(Sync(RUN + 1, 4, 1.0, 1.0, 1.0))  # a new run (by a sync) is accepted
    assert (board.run, board.last_seq, board.holder) == (RUN + 1, 4, RUN + 1)
    _refused(board, Steps(RUN, [move(2, 1)]), "stale-run")  # the old run cannot come back


def test_without_a_lease_a_new_run_takes_over_at_once() -> None:
    board = VirtualBoard(Recorder(), BoardConfig(lease_s=0.0))
    board.handle(Steps(RUN, [start(), move(1, 1)]))
    assert board.holder == 0
    board.handle(Steps(RUN + 1, [start(0, 3.0, 4.0)]))
    assert board.run == RUN + 1


def test_a_board_restarted_on_its_state_holds_the_saved_run_for_a_lease(tmp_path: Path) -> None:
    state = tmp_path / "board.state"
    clock = Clock()
    first = VirtualBoard(Recorder(), state_file=state, clock=clock)
    first.handle(Steps(RUN, [start(), move(1, 1)]))
    first.close_state()  # it crashed: the kernel releases the file's lock
    clock.now += 60.0  # long after the crash
    second = VirtualBoard(Recorder(), state_file=state, clock=clock)
    assert second.holder == RUN  # its planner gets a lease to come back ...
    _refused(second, Steps(RUN + 1, [start()]), "busy")  # ... before anyone else
    clock.now += 2.0
    assert second.holder == 0
    second.close_state()


# -- imperfection ---------------------------------------------------------------------------------
def _final_pose(config: BoardConfig) -> tuple[float, float, float]:
    board = VirtualBoard(Recorder(), config)
    board.handle(Steps(RUN, plan_steps(fig5_plan())))
    return board.pose


def test_seeded_imperfection_is_reproducible_and_off_by_default() -> None:
    ideal = _final_pose(BoardConfig())
    assert pose_close(ideal, fig5_plan().final_pose(), 1e-6)
    a = _final_pose(BoardConfig(slip=0.02, noise=0.01, seed=7))
    b = _final_pose(BoardConfig(slip=0.02, noise=0.01, seed=7))
    c = _final_pose(BoardConfig(slip=0.02, noise=0.01, seed=8))
    assert a == b
    assert a != c
    assert not pose_close(a, ideal, 1e-3)


def test_slip_alone_shortens_every_move() -> None:
    board = VirtualBoard(Recorder(), BoardConfig(slip=0.1, seed=1))
    board.handle(Steps(RUN, [start(), move(1, 1, 2.0)]))
    assert board.pose == pytest.approx((1.8, 0.0, 0.0))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"slip": 1.0},
        {"slip": -0.1},
        {"noise": -1.0},
        {"actuators": 0},
        {"angular_speed_dps": 0.0},
        {"lease_s": -1.0},
        {"lease_s": math.inf},
    ],
)
def test_a_bad_config_is_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=r"must|fraction|deviation"):
        BoardConfig(**kwargs)  # type: ignore[arg-type]


# -- telemetry, heartbeats, bench time, threads -------------------------------------------------
def test_telemetry_reports_the_drive_and_the_idle_state_follows() -> None:
    transport = Recorder()
    config = BoardConfig(telemetry_interval_s=0.01, heartbeat_interval_s=0.05, amplitude_v=42.0)
    with VirtualBoard(transport, config) as board:
        board.handle(Steps(RUN, [start(), rotate(1, 30.0, Direction.CW, actuator=2)]))
        deadline = time.monotonic() + 5
        while not any(isinstance(m, Telemetry) and m.status == "idle" for m in transport.out):
            assert time.monotonic() < deadline, "no idle telemetry"
            time.sleep(0.005)
    tel = [m for m in transport.out if isinstance(m, Telemetry)]
    busy = tel[0]
    assert (busy.run, busy.seq, busy.sector, busy.status) == (RUN, 1, ALL_SECTORS, "rotating")
    assert busy.voltages == [42.0, 42.0, 42.0]
    assert busy.alpha_deg == pytest.approx(330.0)
    idle = tel[-1]
    assert (idle.sector, idle.voltages, idle.status) == (0, [0.0, 0.0, 0.0], "idle")
    beats = [m for m in transport.out if isinstance(m, Heartbeat)]
    assert beats
    assert beats[-1] == Heartbeat(
        Role.BOARD, Status.IDLE, RUN, 1, board.board_id, instance=board.instance
    )


def test_bench_time_is_theta_over_omega_plus_ds_over_v() -> None:
    board = VirtualBoard(Recorder(), BoardConfig(angular_speed_dps=10.0, linear_speed_mm_s=4.0))
    board.handle(Steps(RUN, [start(), rotate(1, 30.0), move(2, 1, 2.0)]))
    assert board.bench_time_s == pytest.approx(3.0 + 0.5)


def test_a_paced_board_acknowledges_inside_a_batch() -> None:
    config = BoardConfig(
        as_fast_as_possible=False,
        angular_speed_dps=1e4,
        linear_speed_mm_s=1e3,
        ack_interval_s=0.001,
    )
    board = VirtualBoard(Recorder(), config)
    board.handle(Steps(RUN, [start(), *(move(i, 1, 1.0) for i in range(1, 21))]))  # ~20 ms
    acks = [m.seq for m in rec(board).of(Ack)]
    assert acks[-1] == 20
    assert len(acks) > 2
    assert acks == sorted(acks)
    assert board.bench_time_s == pytest.approx(20 * 1e-3)


def test_ack_every_n_steps() -> None:
    board = VirtualBoard(Recorder(), BoardConfig(ack_every=4))
    board.handle(Steps(RUN, [start(), *(move(i, 1) for i in range(1, 10))]))
    assert [m.seq for m in rec(board).of(Ack)] == [3, 7, 9]


def test_a_board_thread_starts_and_stops_promptly_and_ignores_other_messages() -> None:
    transport = Recorder()
    board = VirtualBoard(transport).start()
    with pytest.raises(RuntimeError):
        board.start()
    board.handle(Ack(RUN, 1, 0.0, 0.0, 0.0))
    t0 = time.monotonic()
    board.stop()
    assert time.monotonic() - t0 < 1.0
    assert board.ignored == 1
    assert not [t for t in threading.enumerate() if t.name.startswith("board-")]


# -- the state file (exactly once across a board crash) -----------------------------------------
def test_a_board_restarted_on_its_state_file_continues_where_it_was(tmp_path: Path) -> None:
    state = tmp_path / "board.state"
    steps = plan_steps(fig5_plan())
    first = VirtualBoard(Recorder(), state_file=state)
    first.handle(Steps(RUN, steps[:10]))
    pose = first.pose
    # "killed": nothing more written, and the kernel releases the file's lock
    first.close_state()
    second = VirtualBoard(Recorder(), state_file=state)
    assert (second.run, second.last_seq, second.pose) == (RUN, 9, pose)
    second.handle(Sync(RUN, 5, 0.0, 0.0, 0.0))  # the planner's last ack was older
    assert rec(second).of(Ack)[-1] == Ack(RUN, 9, *pose, second.board_id)
    second.handle(Steps(RUN, steps[6:]))
    assert second.counts[RUN].executed == len(steps) - 10
    assert pose_close(second.pose, fig5_plan().final_pose(), 1e-6)
    second.close_state()


def test_a_torn_or_foreign_state_file(tmp_path: Path) -> None:
    state = tmp_path / "board.state"
    board = VirtualBoard(Recorder(), state_file=state)
    board.handle(Steps(RUN, [start(0, 1.0, 1.0)]))
    board.close_state()
    data = bytearray(state.read_bytes())
    for bit in (0, 8 * 20 + 3, 8 * len(data) - 1):  # one flipped bit anywhere: refused
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        state.write_bytes(bytes(flipped))
        with pytest.raises(StateFileError, match=r"checksum|not a piezoviz board state file"):
            VirtualBoard(Recorder(), state_file=state)
    fresh = VirtualBoard(Recorder(), state_file=state, state_reset=True)  # told to start afresh
    assert (fresh.run, fresh.last_seq) == (0, -1)
    fresh.close_state()
    assert VirtualBoard(Recorder(), state_file=state).board_id == fresh.board_id  # saved anew
    foreign = tmp_path / "notes.txt"
    foreign.write_text("not a board state, just some text that is long enough to read")
    with pytest.raises(ValueError, match="not a piezoviz board state file"):
        VirtualBoard(Recorder(), state_file=foreign)
    foreign.write_bytes(b"PZB1" + bytes(10))  # our magic, but cut short
    with pytest.raises(ValueError, match="not a piezoviz board state file"):
        VirtualBoard(Recorder(), state_file=foreign)
    with pytest.raises(ValueError, match="cannot open the board state file"):
        VirtualBoard(Recorder(), state_file=tmp_path / "no" / "such" / "dir")


# -- garbage that decodes: the board refuses it, never raises, never leaves a finite pose --------
_floats = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, 1.0, 360.0, 1e300])
_ints = st.integers(-(2**63), 2**64 - 1) | st.integers(-2, 20)
_steps = st.builds(Step, _ints, _ints, _ints, _ints, _floats, _floats, _floats, _floats, _floats)
_messages = st.builds(Steps, _ints, st.lists(_steps, max_size=5)) | st.builds(
    Sync, _ints, _ints, _floats, _floats, _floats
)


@pytest.mark.slow
@settings(max_examples=examples(300), deadline=None)
@given(st.lists(_messages, max_size=8))
def test_any_decodable_message_is_executed_or_refused_and_the_pose_stays_finite(
    messages: list[Steps | Sync],
) -> None:
    board = VirtualBoard(Recorder())
    board.handle(Steps(RUN, [start(0, 1.0, 2.0, 3.0)]))
    for msg in messages:
        board.handle(msg)
        assert all(map(math.isfinite, board.pose))
        assert 0.0 <= board.pose.alpha_deg < 360.0


class Flaky(Recorder):
    """A wire that refuses every other send."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0

    def send(self, msg: Message) -> None:
        self.calls += 1
        if self.calls % 2:
            raise TransportError("the bus refused a frame")
        super().send(msg)


def test_a_failing_wire_is_counted_and_retried_the_board_keeps_serving() -> None:
    transport = Flaky()
    with VirtualBoard(transport, BoardConfig(heartbeat_interval_s=0.01)) as board:
        deadline = time.monotonic() + 5
        while board.wire_errors < 3 or not transport.of(Heartbeat):
            assert time.monotonic() < deadline, "the board stopped serving"
            time.sleep(0.01)
    assert "refused" in board.last_wire_error


# -- one run, one planner: a resume of a run its planner drives is refused 'held' ----------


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
    assert board.held_refusals == 1
    board.handle(Steps(RUN, [move(3, 3)]))  # the planner that drives it goes on
    assert board.last_seq == 3
    clock.now += 2.0  # ... then falls silent for the lease: a resume goes on
    board.handle(Sync(RUN, 3, 0.0, 0.0, 0.0, resume=True))
    assert rec(board).of(Ack)[-1].seq == 3
    board.handle(Steps(RUN, [move(4, 1)]))
    assert board.last_seq == 4


def test_a_batch_of_a_stopped_run_is_refused_stopped_and_counted() -> None:
    """A planner's batch that was on the way when its Stop arrived moves nothing: it is
    refused ``stopped`` and counted apart from the other refusals."""
    board = _driven(Clock())
    board.handle(Stop(RUN))
    reject = _refused(board, Steps(RUN, [move(3, 3), move(4, 1)]), RejectCode.STOPPED)
    assert "resume it to go on" in reject.detail
    assert board.last_seq == 2
    assert (board.stopped_refusals, board.busy_refusals, board.held_refusals) == (1, 0, 0)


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
