"""A bench that is safe to put a robot on (in one process, over loopback, zenoh and CAN):
Stop, one board per bench, resume only the same plan, long steps without resends, a dead
planner's bound, bounded receive queues.  The same across processes: test_run_guards.py."""

from __future__ import annotations

import dataclasses
import itertools
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from plan_helpers import fig5_plan, table1_plan
from transport_helpers import TRANSPORTS

from piezoviz.board import BoardConfig, VirtualBoard
from piezoviz.driver import stop_board
from piezoviz.flow import FlowControl, plan_steps
from piezoviz.ports import free_port
from piezoviz.resume import board_state, resume_point
from piezoviz.runresult import BenchError, OtherPlanError, RunResult
from piezoviz.streaming import stream_plan
from planner import ExplicitCurve, Plan, plan
from transports.base import BoardConflictError, Inbox, Transport, open_transport
from transports.can import CanTransport
from transports.canframes import node_of
from transports.fingerprint import PlanFingerprint, plan_fingerprint
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Heartbeat, Message, Steps, Stop, Sync, Telemetry
from transports.protocol import RejectCode, Status

_names = itertools.count()


@contextmanager
def bench(kind: str, *roles: str, **options: int) -> Iterator[list[Transport]]:
    """A board endpoint and one endpoint per ``roles`` on a fresh bench over ``kind``."""
    name = f"s{next(_names)}"
    with ExitStack() as stack:
        opened: list[Transport] = []
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        for i, role in enumerate(("board", *roles)):
            if kind == "zenoh":
                where = {"listen": [endpoint]} if i == 0 else {"connect": [endpoint]}
                t = open_transport(kind, name, role, **where, **options)  # type: ignore[arg-type]
            elif kind == "can":
                t = open_transport(kind, name, role, channel=f"pz-{name}", **options)  # type: ignore[arg-type]
            else:
                t = LoopbackTransport(name, role, channel=name)  # type: ignore[arg-type]
            stack.callback(t.close)
            opened.append(t)
        yield opened


def in_thread(fn: object, *args: object, **kwargs: object) -> tuple[threading.Thread, list[object]]:
    """Run ``fn`` in a thread; the list gets its result or the exception it raised."""
    out: list[object] = []

    def target() -> None:
        try:
            out.append(fn(*args, **kwargs))  # type: ignore[operator]
        except Exception as exc:
            out.append(exc)

    thread = threading.Thread(target=target, name="planner")
    thread.start()
    return thread, out


def executed_steps(board: VirtualBoard, run: int) -> list[int]:
    return [s for r, lo, hi in board.executed_log if r == run for s in range(lo, hi + 1)]


#: A paced board: Fig. 5 (~ 90 steps) takes ~3 s.
PACED = BoardConfig(as_fast_as_possible=False, angular_speed_dps=300.0, linear_speed_mm_s=20.0)


# -- Stop --------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("kind", TRANSPORTS)
def test_stop_halts_at_a_step_boundary_drops_the_queue_and_only_a_resume_continues(
    kind: str,
) -> None:
    path = fig5_plan()
    n = len(path)
    with (
        bench(kind, "planner", "planner") as (board_end, planner, stopper),
        VirtualBoard(board_end, PACED, record=True) as board,
    ):
        thread, out = in_thread(stream_plan, path, planner)
        deadline = time.monotonic() + 20
        while board.last_seq < 5:
            assert time.monotonic() < deadline, "the run never began"
            time.sleep(0.005)
        heartbeat, ack = stop_board(stopper, timeout=5)
        stopped_at = heartbeat.seq
        thread.join(20)
        time.sleep(0.3)  # whatever was queued had its chance to run
        assert board.last_seq == stopped_at < n - 1  # nothing after the stop
        assert board.status == Status.STOPPED
        assert heartbeat.status == Status.STOPPED
        assert ack is None or ack.seq == stopped_at
        (error,) = out
        assert isinstance(error, BenchError)
        assert f"was stopped at step {stopped_at}" in str(error)
        run = heartbeat.run
        # A plain continuation of the stopped run is refused; the run stays where it is.
        stopper.send(Sync(run, stopped_at, 0.0, 0.0, 0.0))
        stopper.send(Steps(run, plan_steps(path)[stopped_at + 1 : stopped_at + 3]))
        seen: list[Message] = []
        deadline = time.monotonic() + 5
        while len(seen) < 2 and time.monotonic() < deadline:
            msg = stopper.recv(0.1)
            if msg is not None and getattr(msg, "code", None) == RejectCode.STOPPED:
                seen.append(msg)
        assert len(seen) == 2
        assert board.last_seq == stopped_at
        # Only an explicit resume continues, from where the board is, exactly once.
        resumed = stream_plan(path, stopper, resume=resume_point(path, board_state(stopper, 5)))
        assert resumed.complete
    assert executed_steps(board, run) == list(range(n))
    assert board.counts[run].duplicates == 0


def test_a_stop_overtakes_whatever_is_queued() -> None:
    inbox: Inbox[int] = Inbox(10)
    for i in range(5):
        inbox.put(i)
    inbox.put(99, urgent=True)
    assert [inbox.get(0) for _ in range(6)] == [99, 0, 1, 2, 3, 4]
    with (
        CanTransport("lab3", "board", channel="pz-overtake") as board,
        CanTransport("lab3", "planner", channel="pz-overtake") as planner,
    ):
        board.stops_first = True  # as a paced board asks
        steps = plan_steps(table1_plan())
        for i in range(0, 18, 3):
            planner.send(Steps(7, steps[i : i + 3]))
        planner.send(Stop(7))
        assert board.recv(5) == Stop(7)  # before the six batches ahead of it on the bus


def test_a_stop_of_another_run_changes_nothing() -> None:
    with bench("loopback") as (board_end,):
        board = VirtualBoard(board_end, record=True)
        board.handle(Steps(5, plan_steps(table1_plan())[:4]))
        board.handle(Stop(6))
        assert board.status == Status.IDLE
        board.handle(Steps(5, plan_steps(table1_plan())[4:6]))
        assert board.last_seq == 5


# -- a dead planner ----------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("kind", TRANSPORTS)
def test_a_dead_planners_board_stops_once_the_lease_lapses(kind: str) -> None:
    """A planner that sends a long batch and dies: the board executes for at most the lease
    (plus the step in progress) after the planner's last word, then nothing of the queue."""
    config = BoardConfig(
        as_fast_as_possible=False, angular_speed_dps=100.0, linear_speed_mm_s=10.0, lease_s=0.5
    )
    path = fig5_plan()  # ~ 9 s at this pace
    steps = plan_steps(path)
    longest = max(float(np.max(path.theta_deg)) / 100.0, float(np.max(path.ds)) / 10.0)
    with (
        bench(kind, "planner") as (board_end, planner),
        VirtualBoard(board_end, config, record=True) as board,
    ):
        planner.send(Sync(9, -1, steps[0].x, steps[0].y, steps[0].alpha_deg, plan=1))
        planner.send(Steps(9, steps))
        last_word = time.monotonic()  # ... and the planner is gone
        deadline = last_word + 10
        while board.status != Status.STOPPED:
            assert time.monotonic() < deadline, "the board never stopped"
            time.sleep(0.005)
        stopped_after = time.monotonic() - last_word
        stopped_at = board.last_seq
        time.sleep(1.0)
        assert board.last_seq == stopped_at  # nothing more of the queue
    bound = config.lease_s + longest + config.heartbeat_interval_s
    print(
        f"\n{kind}: a dead planner's board stopped {stopped_after:.2f} s after its last word "
        f"(bound {bound:.2f} s: lease + longest step + a heartbeat slice), at step "
        f"{stopped_at} of {len(steps) - 1}"
    )
    assert config.lease_s <= stopped_after <= bound + 0.3  # 0.3 s: this loaded machine
    assert stopped_at < len(steps) - 1


# -- one board per bench ---------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["zenoh", "can"])
def test_a_second_board_for_a_served_bench_refuses_to_start_naming_the_first(kind: str) -> None:
    with bench(kind, "board") as (first_end, second_end):
        first = VirtualBoard(first_end)
        first.claim_bench(0.6)
        with first:
            second = VirtualBoard(second_end)
            with pytest.raises(
                BoardConflictError, match=f"{first.board_id:#010x}|{first.board_id:08x}"
            ):
                second.claim_bench(0.6)


def test_two_bench_names_on_one_can_node_are_caught_and_told_to_set_can_node() -> None:
    assert node_of("lab1") == node_of("rig1") == 1
    with (
        CanTransport("lab1", "board", channel="pz-nodes") as lab,
        CanTransport("rig1", "board", channel="pz-nodes") as rig,
    ):
        first = VirtualBoard(lab)
        first.claim_bench(0.6)
        with first, pytest.raises(BoardConflictError, match="--can-node"):
            VirtualBoard(rig).claim_bench(0.6)
        with CanTransport("rig1", "board", channel="pz-nodes", node=2) as apart:
            VirtualBoard(apart).claim_bench(0.6)  # its own node: no conflict


def test_a_planner_binds_to_the_first_board_that_answers_and_ignores_another() -> None:
    """Two boards on one bench (as if the second had not been refused): the run is bound to
    one, the other's acks and telemetry are ignored (counted, one note)."""
    notes: list[str] = []
    with (
        bench("loopback", "planner", "board") as (one, planner, two),
        VirtualBoard(one, PACED, record=True) as first,
        VirtualBoard(two, PACED, record=True) as second,
    ):
        result = stream_plan(fig5_plan(), planner, on_note=notes.append)
    assert result.complete
    assert result.board_id in (first.board_id, second.board_id)
    assert result.foreign > 0
    assert sum("another board" in note for note in notes) == 1


# -- resume only the same plan ---------------------------------------------------------------
@pytest.mark.slow
@settings(max_examples=examples(50), deadline=None)
@given(st.lists(st.integers(1, 40), max_size=6))
def test_a_plans_fingerprint_is_the_same_over_any_blocks(cuts: list[int]) -> None:
    whole = fig5_plan()
    edges = sorted({0, len(whole), *(min(c * 3, len(whole)) for c in cuts)})
    blocks = [whole.slice(a, b) for a, b in itertools.pairwise(edges) if b > a]
    fp = PlanFingerprint(whole.actuators)
    for block in blocks:
        fp.update(block)
    assert fp.digest() == plan_fingerprint(whole) == plan_fingerprint(blocks)


def test_another_plan_or_robot_has_another_fingerprint() -> None:
    base = plan_fingerprint(fig5_plan())
    assert plan_fingerprint(table1_plan()) != base
    assert plan_fingerprint(fig5_plan(), actuators=4) != base
    assert plan_fingerprint(fig5_plan().slice(0, 10)) != base  # a prefix is another plan
    assert plan_fingerprint(fig5_plan()) == base


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_a_resume_with_another_plan_is_refused_and_nothing_moves(kind: str) -> None:
    path = fig5_plan()
    with (
        bench(kind, "planner", "planner") as (board_end, planner, fresh),
        VirtualBoard(board_end, record=True) as board,
    ):
        first = stream_plan(path.slice(0, 20), planner, fingerprint=plan_fingerprint(path))
        other = plan(ExplicitCurve("sin(x)", x0=0, x_end=30), alpha_deg=30, ds=1)
        heartbeat = board_state(planner, 5)
        while heartbeat.seq != 19:
            heartbeat = board_state(planner, 5)
        assert heartbeat.plan == plan_fingerprint(path)
        with pytest.raises(OtherPlanError, match=f"{plan_fingerprint(other):016x}"):
            resume_point(other, heartbeat)
        # A planner that sends it anyway: the board refuses it too.
        forged = Sync(first.run_id, 19, 0.0, 0.0, 0.0, plan=plan_fingerprint(other), resume=True)
        with pytest.raises(OtherPlanError, match="another plan"):
            stream_plan(other, planner, resume=forged)
        assert board.last_seq == 19  # nothing moved
        assert board.status == Status.STOPPED  # and nothing sent behind that sync will
        # A fresh endpoint, as a new `piezoviz run --resume` process has (without what
        # the board said to the forged attempt).
        while board_state(fresh, 5).status != Status.STOPPED:
            pass
        while fresh.recv(0.05) is not None:
            pass
        resumed = stream_plan(path, fresh, resume=resume_point(path, heartbeat))
        assert resumed.complete
    assert executed_steps(board, first.run_id) == list(range(len(path)))


@pytest.mark.slow
@pytest.mark.parametrize("kind", TRANSPORTS)
def test_a_stop_during_a_long_step_waits_for_its_announced_end(kind: str) -> None:
    path = plan(ExplicitCurve("0*x", x0=0, x_end=3), alpha_deg=0, ds=1.0)  # moves of 1 mm
    slow = BoardConfig(as_fast_as_possible=False, linear_speed_mm_s=0.5)  # 2 s each
    waits: list[Telemetry] = []
    with (
        bench(kind, "planner", "planner") as (board_end, planner, stopper),
        VirtualBoard(board_end, slow, record=True) as board,
    ):
        thread, _ = in_thread(stream_plan, path, planner)
        deadline = time.monotonic() + 20
        while board.status != Status.MOVING:  # inside the first move
            assert time.monotonic() < deadline, "the run never began"
            time.sleep(0.005)
        moving = board.last_seq
        # A stop that comes after the step's announcement: it never hears that one.
        while not isinstance(heard := stopper.recv(5.0), Telemetry) or heard.eta_s <= 0:
            assert heard is not None, "the long step was never announced"
        while stopper.recv(0.0) is not None:
            pass
        asked = time.monotonic()
        heartbeat, _ = stop_board(stopper, timeout=0.5, on_wait=waits.append)
        took = time.monotonic() - asked
        thread.join(20)
    assert heartbeat.status == Status.STOPPED
    assert heartbeat.seq == moving  # the step in progress completed, nothing after it
    assert len(waits) == 1, waits
    assert 0.0 < waits[0].eta_s <= 2.0 + 0.1
    assert took > 0.5  # beyond the timeout: the step's end was waited for


# -- one run, one planner --------------------------------------------------------------------
#: A paced board whose lease is short: a silent planner loses its run within 0.5 s.
SHORT_LEASE = dataclasses.replace(PACED, lease_s=0.5)


def long_plan() -> Plan:
    """A plan of many batches: ~3 s on a PACED board."""
    return plan(ExplicitCurve("sin(x)", x0=0, x_end=20), alpha_deg=0, ds=0.1)


def _midway(board: VirtualBoard, seq: int = 100) -> None:
    deadline = time.monotonic() + 20
    while board.last_seq < seq:
        assert time.monotonic() < deadline, "the run never began"
        time.sleep(0.005)


def _board_now(planner: Transport) -> Heartbeat:
    """The board's state now, as a planner started now hears it (older news dropped)."""
    while planner.recv(0.0) is not None:
        pass
    return board_state(planner, 5)


@pytest.mark.slow
@pytest.mark.parametrize("kind", TRANSPORTS)
def test_a_resume_while_the_runs_planner_drives_it_is_refused_and_moves_nothing(
    kind: str,
) -> None:
    path = long_plan()
    slower = dataclasses.replace(PACED, angular_speed_dps=100.0, linear_speed_mm_s=7.0)  # ~9 s
    notes: list[str] = []
    with (
        bench(kind, "planner", "planner") as (board_end, planner, other),
        VirtualBoard(board_end, slower, record=True) as board,
    ):
        thread, out = in_thread(stream_plan, path, planner)
        _midway(board)
        with pytest.raises(BenchError, match="is driven by another planner") as refused:
            stream_plan(path, other, resume=resume_point(path, _board_now(other)),
                        on_note=notes.append)  # fmt: skip
        thread.join(30)
    (first,) = out
    assert isinstance(first, RunResult), first
    assert first.complete  # the planner driving the run was not disturbed
    assert "--take-over" in str(refused.value)
    assert any("waiting up to" in n for n in notes), notes
    run = first.run_id
    assert executed_steps(board, run) == list(range(len(path)))  # each once, by one planner
    assert board.counts[run].duplicates == 0


@pytest.mark.slow
@pytest.mark.parametrize("kind", TRANSPORTS)
def test_a_take_over_ends_the_planner_driving_the_run_and_finishes_it(kind: str) -> None:
    path = long_plan()
    with (
        bench(kind, "planner", "planner") as (board_end, planner, other),
        VirtualBoard(board_end, PACED, record=True) as board,
    ):
        thread, out = in_thread(stream_plan, path, planner)
        _midway(board)
        heartbeat = _board_now(other)
        taken = stream_plan(path, other, resume=resume_point(path, heartbeat, take_over=True))
        thread.join(30)
    assert taken.complete
    (first,) = out
    assert isinstance(first, BenchError), first
    assert "was stopped at step" in str(first)
    assert executed_steps(board, taken.run_id) == list(range(len(path)))


@pytest.mark.slow
@pytest.mark.parametrize("kind", TRANSPORTS)
def test_a_resume_after_the_planner_died_waits_for_its_lease_and_goes_on(kind: str) -> None:
    path = fig5_plan()
    steps = plan_steps(path)
    run = 0x5EED
    with (
        bench(kind, "planner", "planner") as (board_end, dead, other),
        VirtualBoard(board_end, SHORT_LEASE, record=True) as board,
    ):
        dead.send(Steps(run, steps[:8]))  # a planner begins its run, then dies: not a word more
        _midway(board, 7)
        resumed = stream_plan(path, other, resume=resume_point(path, _board_now(other)))
    assert resumed.complete
    assert executed_steps(board, run) == list(range(len(path)))
    assert board.counts[run].duplicates == 0


@pytest.mark.slow
def test_a_planner_that_stalled_past_the_lease_says_the_board_stopped_its_run() -> None:
    path = fig5_plan()
    stalled = threading.Event()

    def stall(msg: Message) -> None:  # the planner's loop is held up once, for 2 s
        if not stalled.is_set() and isinstance(msg, Ack) and msg.seq >= 3:
            stalled.set()
            time.sleep(2.0)

    with (
        bench("loopback", "planner") as (board_end, planner),
        VirtualBoard(board_end, SHORT_LEASE) as board,
    ):
        with pytest.raises(BenchError) as failed:
            stream_plan(path, planner, observer=stall)
        assert board.status == Status.STOPPED
    said = str(failed.value)
    assert "this planner stalled for 2." in said, said
    assert "the board's lease of the run lapsed and the board stopped it" in said


# -- long steps ------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("kind", TRANSPORTS)
def test_long_paced_steps_are_waited_for_not_resent(kind: str) -> None:
    """Turns of up to 1 s on a board paced at 45 °/s: the board announces each long step's
    end; with the default 0.5 s ack timeout nothing is resent and nothing executed twice."""
    path = fig5_plan(x_end=-1)  # two turns of ~ 50°: > 1 s at 45 °/s
    slow = BoardConfig(as_fast_as_possible=False, angular_speed_dps=45.0, linear_speed_mm_s=5.0)
    assert float(np.max(path.theta_deg)) / 45.0 > 0.5
    notes: list[str] = []
    with (
        bench(kind, "planner") as (board_end, planner),
        VirtualBoard(board_end, slow, record=True) as board,
    ):
        result = stream_plan(path, planner, on_note=notes.append)
    print(f"\n{kind}: {result.summary().splitlines()[0]}")
    assert result.complete
    assert (result.resent, result.resends) == (0, 0), notes
    assert board.counts[result.run_id].duplicates == 0
    assert executed_steps(board, result.run_id) == list(range(len(path)))


# -- bounded queues ----------------------------------------------------------------------------
def test_a_lossy_inbox_drops_and_counts_a_waiting_one_waits_for_room() -> None:
    lossy: Inbox[int] = Inbox(3, lossy=True)
    assert [lossy.put(i) for i in range(5)] == [True, True, True, False, False]
    assert (len(lossy), lossy.dropped, lossy.high_water) == (3, 2, 3)
    waiting: Inbox[int] = Inbox(1)
    waiting.put(0)
    thread, out = in_thread(waiting.put, 1)
    time.sleep(0.05)
    assert out == []  # still waiting for room
    assert waiting.get(1) == 0
    thread.join(5)
    assert out == [True]
    assert waiting.get(1) == 1


@pytest.mark.parametrize("kind", ["loopback", "zenoh", "can"])
def test_a_monitor_that_never_reads_holds_a_bounded_queue_and_nobody_waits_for_it(
    kind: str,
) -> None:
    options = {} if kind == "loopback" else {"queue_size": 100}
    with bench(kind, "planner", "monitor", **options) as (board_end, planner, monitor):
        if kind == "loopback":
            monitor._inbox = Inbox(100, lossy=True)
        with VirtualBoard(board_end, record=True) as board:
            t0 = time.monotonic()
            result: RunResult = stream_plan(
                plan(ExplicitCurve("sin(x)", x0=0, x_end=60), ds=0.1), planner, FlowControl(batch=8)
            )
            took = time.monotonic() - t0
        deadline = time.monotonic() + 5
        while monitor.counts()["dropped"] == 0:
            assert time.monotonic() < deadline, monitor.counts()
            if kind == "can":
                monitor.recv(0.0)  # CAN decodes (and drops) when it is read
            time.sleep(0.01)
        counts = monitor.counts()
    assert result.complete
    # Steps and telemetry fill it to its size; the board's acks and heartbeats, kept, to twice.
    assert counts["queue_high_water"] <= 2 * 100 + 1
    assert counts["dropped"] > 0
    print(
        f"\n{kind}: run of {result.steps} steps in {took:.2f} s beside a stalled monitor: {counts}"
    )
    assert board.counts[result.run_id].duplicates == 0


def test_a_plan_longer_than_the_can_wire_numbers_is_refused_before_anything_is_sent() -> None:
    """HEARTBEAT and REJECT carry seq in 24 bits: a run on CAN whose events go past
    that is refused before its first message (it would fail mid-run, robot moving)."""
    from piezoviz.runresult import TooLongError
    from transports.base import TransportError
    from transports.canframes import FrameEncoder, max_seq
    from transports.messages import Heartbeat
    from transports.protocol import Role

    top = max_seq()
    FrameEncoder(1).encode(Heartbeat(Role.BOARD, Status.IDLE, 7, top, board=1))
    with pytest.raises(TransportError):
        FrameEncoder(1).encode(Heartbeat(Role.BOARD, Status.IDLE, 7, top + 1, board=1))
    base = table1_plan()
    late = dataclasses.replace(base, first=top - len(base) + 2)  # its last event is top + 1
    with bench("can", "planner") as (_board, planner):
        assert planner.max_seq == top
        sent = planner.sent
        with pytest.raises(TooLongError, match=r"#8,388,608.*up to #8,388,607"):
            stream_plan(late, planner, resume=Sync(1, late.first - 1, 0.0, 0.0, 0.0))
        assert planner.sent == sent
    for kind in ("loopback", "zenoh"):
        with bench(kind, "planner") as (_board, planner):
            assert planner.max_seq is None  # msgpack numbers any step


def test_a_closed_loop_on_can_checks_the_wire_numbers_too() -> None:
    """The closed loop on CAN: a path whose events go past the wire's numbers is refused
    before anything is sent, and one that grows past them (slip: more steps than planned)
    stops there, board stopped, with the steps before it acknowledged."""
    from piezoviz.closedloop import run_closed_loop
    from piezoviz.runresult import TooLongError
    from planner.closedloop import ClosedLoop

    loop = ClosedLoop(ExplicitCurve("x**2", x0=-2, x_end=2), alpha_deg=120, ds=0.1)
    events = len(loop.planned)
    with bench("can", "planner") as (board_end, planner):
        planner.max_seq = events - 2  # (the real bound is 8,388,607: a path that long is slow)
        sent = planner.sent
        with pytest.raises(TooLongError, match=rf"#{events - 1}.*up to #{events - 2}"):
            run_closed_loop(loop, planner)
        assert planner.sent == sent
        planner.max_seq = events - 1  # the plan fits, but 30 % slip takes more steps
        with VirtualBoard(board_end, BoardConfig(slip=0.3, seed=1), record=True) as board:
            with pytest.raises(TooLongError, match=r"closed loop stopped after step") as info:
                run_closed_loop(loop, planner)
            result = info.value.result
            assert result is not None
            assert result.acknowledged > 0
            deadline = time.monotonic() + 5
            while board.status != Status.STOPPED:
                assert time.monotonic() < deadline, "the board was not stopped"
                time.sleep(0.01)
            executed = [s for _, a, b in board.executed_log for s in range(a, b + 1)]
            assert max(executed) <= events - 1
