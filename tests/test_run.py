"""Streaming plans to a board: end to end over every transport, flow control, faults, resume."""

from __future__ import annotations

import importlib.util
import itertools
import math
import random
import threading
import time
import weakref
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager

import pytest
from plan_helpers import fig5_plan, pose_close, table1_plan
from transport_helpers import TRANSPORTS, Dropping

from piezoviz.board import BoardConfig, VirtualBoard
from piezoviz.flow import FlowControl, plan_steps
from piezoviz.plansource import PlanSource
from piezoviz.ports import free_port
from piezoviz.resume import board_state, resume_point
from piezoviz.runresult import BenchError, OtherPlanError, RunResult
from piezoviz.streaming import stream_plan
from planner import ExplicitCurve, Plan, plan, plan_blocks
from transports.base import Transport, open_transport
from transports.fingerprint import plan_fingerprint
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Heartbeat, Message, Reject, Steps, Sync, Telemetry
from transports.protocol import Role, Status

_names = itertools.count()
CRASHED = 0xC0FFEE  # the run id of a planner that crashes
RUN_A, RUN_B = 0xA, 0xB


@contextmanager
def transport_pair(kind: str) -> Iterator[tuple[Transport, Transport]]:
    """(planner, board) endpoints of one fresh bench over ``kind``."""
    bench = f"t{next(_names)}"
    with ExitStack() as stack:
        if kind == "zenoh":
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            board = open_transport(kind, bench, "board", listen=[endpoint])
            stack.callback(board.close)
            planner = open_transport(kind, bench, "planner", connect=[endpoint])
        elif kind == "can":
            channel = f"pz-{bench}"
            board = open_transport(kind, bench, "board", interface="virtual", channel=channel)
            stack.callback(board.close)
            planner = open_transport(kind, bench, "planner", interface="virtual", channel=channel)
        else:
            board = LoopbackTransport(bench, "board", channel=bench)
            stack.callback(board.close)
            planner = LoopbackTransport(bench, "planner", channel=bench)
        stack.callback(planner.close)
        yield planner, board


@pytest.fixture(autouse=True)
def nothing_left_open() -> Iterator[None]:
    """After each test: no board thread, loopback endpoint or zenoh session left open."""
    yield
    deadline = time.monotonic() + 5
    while [t for t in threading.enumerate() if t.name.startswith("board-")]:
        assert time.monotonic() < deadline, "a board thread was left running"
        time.sleep(0.01)
    assert not any(LoopbackTransport._endpoints.values()), "a loopback endpoint was left open"
    zenoh_module = importlib.import_module("transports.zenoh")
    assert not list(zenoh_module._OPEN), "a zenoh transport was left open"


def assert_exactly_once(plan: Plan, board: VirtualBoard, result: RunResult) -> None:
    """Every step acknowledged, executed once and in order; the pose is the plan's."""
    n = len(plan)
    assert result.complete
    assert result.acknowledged == n
    assert result.last_acked_seq == n - 1
    counts = board.counts[result.run_id]
    assert counts.executed == n
    executed = [
        s for run, a, b in board.executed_log if run == result.run_id for s in range(a, b + 1)
    ]
    assert executed == list(range(n))
    assert pose_close(board.pose, plan.final_pose(), 1e-6)
    assert pose_close(result.measured_pose, plan.final_pose(), 1e-6)
    assert result.max_position_error <= 1e-6
    assert result.max_heading_error_deg <= 1e-6
    assert len(result.latencies_s) == n
    assert all(lat >= 0.0 for lat in result.latencies_s)


@pytest.mark.parametrize("kind", TRANSPORTS)
@pytest.mark.parametrize("make", [table1_plan, fig5_plan], ids=["table1", "fig5"])
def test_the_papers_paths_run_end_to_end(kind: str, make: Callable[[], Plan]) -> None:
    plan = make()
    acks: list[int] = []

    def observe(msg: Message) -> None:
        if isinstance(msg, Ack):
            acks.append(msg.seq)

    with (
        transport_pair(kind) as (planner, board_end),
        VirtualBoard(board_end, record=True) as board,
    ):
        result = stream_plan(
            plan, planner, FlowControl(window=8, batch=3, board_timeout=10), observer=observe
        )
    assert_exactly_once(plan, board, result)
    assert result.sent == len(plan)
    assert result.resent == 0
    assert board.counts[result.run_id].duplicates == 0
    assert board.counts[result.run_id].rejected == 0
    assert acks == sorted(acks)
    assert acks[-1] == len(plan) - 1
    assert result.planned_pose == plan.final_pose()


@pytest.mark.parametrize(("window", "batch"), [(1, 1), (2, 1), (5, 2), (64, 64), (4096, 7)])
def test_any_window_and_batch_deliver_every_step_once(window: int, batch: int) -> None:
    plan = fig5_plan()
    with (
        transport_pair("loopback") as (planner, board_end),
        VirtualBoard(board_end, record=True) as board,
    ):
        result = stream_plan(plan, planner, FlowControl(window=window, batch=batch))
    assert_exactly_once(plan, board, result)
    assert result.messages >= math.ceil(len(plan) / batch)


@pytest.mark.parametrize(
    ("drop_steps", "drop_acks", "resends"),
    [
        ({0}, set(), True),  # the start batch
        ({3}, set(), True),  # a middle batch: the next one is a gap
        ({6}, set(), True),  # the last batch
        (set(), {2}, False),  # a middle ack: the next, cumulative one covers it
        (set(), {6}, True),  # the last ack (one ack per batch: 7)
        (set(), set(range(10)), True),  # every ack for a while
        ({1, 2, 5}, {4}, True),
    ],
)
def test_lost_batches_and_acks_are_resent_and_nothing_runs_twice(
    drop_steps: set[int], drop_acks: set[int], resends: bool
) -> None:
    plan = table1_plan()  # 19 steps, batches of 3: 7 batches
    with transport_pair("loopback") as (planner, board_end):
        acks_seen = itertools.count()
        lossy_board = Dropping(
            # the acks of steps (not the run's opening Sync's, of seq -1)
            board_end,
            lambda i, m: isinstance(m, Ack) and m.seq >= 0 and next(acks_seen) in drop_acks,
        )
        batches_seen = itertools.count()
        lossy_planner = Dropping(
            planner, lambda i, m: isinstance(m, Steps) and next(batches_seen) in drop_steps
        )
        with VirtualBoard(lossy_board, BoardConfig(heartbeat_interval_s=10), record=True) as board:
            result = stream_plan(
                plan, lossy_planner, FlowControl(window=6, batch=3, ack_timeout=0.05)
            )
    assert_exactly_once(plan, board, result)
    assert (result.resent > 0) == resends
    assert lossy_planner.withheld == len(drop_steps)


def test_no_board_is_an_error_after_the_board_timeout() -> None:
    with LoopbackTransport("lonely", "planner", channel="lonely") as planner:
        t0 = time.monotonic()
        with pytest.raises(BenchError, match=r"no board on bench 'lonely' within 0\.2 s") as info:
            stream_plan(table1_plan(), planner, FlowControl(board_timeout=0.2))
        assert time.monotonic() - t0 < 5
    assert info.value.result is not None
    assert info.value.result.acknowledged == 0


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_a_board_that_never_answers_is_an_error_after_a_timeout(kind: str) -> None:
    # zenoh and loopback see the board endpoint (then no ack comes); CAN sees no heartbeat.
    with (
        transport_pair(kind) as (planner, _silent_board),
        pytest.raises(BenchError, match=r"said nothing|not acknowledged|no board") as info,
    ):
        stream_plan(
            table1_plan(), planner, FlowControl(ack_timeout=0.05, resend_limit=3, board_timeout=0.5)
        )
    result = info.value.result
    assert result is not None
    assert result.acknowledged == 0
    assert result.resent > 0 or "no board" in str(info.value)


def test_a_step_the_board_cannot_do_fails_the_run_with_the_boards_reason() -> None:
    plan = table1_plan()  # uses actuators 2 and 3
    with (
        transport_pair("loopback") as (planner, board_end),
        VirtualBoard(board_end, BoardConfig(actuators=2)),
        pytest.raises(BenchError, match=r"bad-actuator: step 11: actuator 3 not in 1\.\.2") as info,
    ):
        stream_plan(plan, planner, FlowControl(window=1, batch=1))
    assert info.value.result is not None
    assert info.value.result.acknowledged == 11  # step 11 turns towards actuator 3


def test_a_replaced_board_is_re_synchronised_and_the_run_finishes() -> None:
    """A fresh board in the middle of a run learns the last acknowledged state by a Sync."""
    plan = fig5_plan()
    with transport_pair("loopback") as (planner, first_end):
        first = VirtualBoard(first_end, record=True).start()
        boards = [first]

        def observe(msg: Message) -> None:
            if isinstance(msg, Ack) and msg.seq >= 10 and len(boards) == 1:
                first.stop()
                first_end.close()  # the board is gone ...
                second_end = LoopbackTransport(planner.bench, "board", channel=planner.bench)
                boards.append(VirtualBoard(second_end, record=True).start())  # ... a fresh one

        try:
            # One batch in flight: the board that goes has acknowledged all it executed.
            # (the new board has a new id: the planner takes it once the old one was
            # silent for BOARD_SILENT_S, meanwhile resending)
            result = stream_plan(
                plan,
                planner,
                FlowControl(window=2, batch=2, ack_timeout=0.05, resend_limit=100),
                observer=observe,
            )
        finally:
            for board in boards:
                board.stop()
                board.transport.close()
        first, second = boards
    run = result.run_id
    assert result.complete
    assert result.syncs >= 1
    done = [
        s
        for b in (first, second)
        for r, lo, hi in b.executed_log
        if r == run
        for s in range(lo, hi + 1)
    ]
    assert sorted(done) == list(range(len(plan)))  # each step executed once, over both boards
    assert pose_close(second.pose, plan.final_pose(), 1e-6)


@pytest.mark.parametrize("board_survives", [True, False])
def test_a_run_resumed_from_its_last_ack_repeats_no_step(board_survives: bool) -> None:
    plan = fig5_plan()

    class PlannerCrashError(Exception):
        pass

    last: list[Ack] = []

    def crash(msg: Message) -> None:
        if isinstance(msg, Ack) and msg.seq >= 0:
            last.append(msg)
            if msg.seq >= 12:
                raise PlannerCrashError

    with (
        transport_pair("loopback") as (planner, board_end),
        VirtualBoard(board_end, record=True) as board,
    ):
        # A surviving board may be ahead of the last ack the planner saw (window 4);
        # a fresh board can only continue exactly once from a last ack that is its last step.
        window = 4 if board_survives else 1
        with pytest.raises(PlannerCrashError):
            stream_plan(
                plan,
                planner,
                FlowControl(window=window, batch=2 if board_survives else 1),
                observer=crash,
            )
        ack = last[-1]
        resume = Sync(ack.run, ack.seq, ack.x, ack.y, ack.alpha_deg)
        if board_survives:
            result = stream_plan(plan, planner, FlowControl(window=4, batch=3), resume=resume)
            executed = board.counts[ack.run].executed
            final = board.pose
        else:
            board.stop()
            fresh = VirtualBoard(board_end, record=True).start()
            result = stream_plan(plan, planner, FlowControl(window=4, batch=3), resume=resume)
            fresh.stop()
            executed = board.counts[ack.run].executed + fresh.counts[ack.run].executed
            final = fresh.pose
    assert result.complete
    assert result.acknowledged == len(plan) - 1 - ack.seq
    assert executed == len(plan)
    assert pose_close(final, plan.final_pose(), 1e-6)


def test_bad_arguments_are_refused() -> None:
    with LoopbackTransport("args", "planner", channel="args") as planner:
        for kwargs in ({"window": 0}, {"batch": 0}, {"ack_timeout": 0.0}, {"resend_limit": -1}):
            with pytest.raises(ValueError, match="must be"):
                FlowControl(**kwargs)
        with pytest.raises(ValueError, match="begins with its start event"):
            stream_plan(table1_plan().slice(1), planner)
        with pytest.raises(ValueError, match="outside the plan"):
            stream_plan(table1_plan(), planner, resume=Sync(1, 99, 0.0, 0.0, 0.0))


def test_resume_point_is_the_boards_own_last_step() -> None:
    plan = fig5_plan()
    fp = plan_fingerprint(plan)
    sync = resume_point(plan, Heartbeat(Role.BOARD, Status.STOPPED, 7, 12, 3, fp))
    here = (float(plan.x[12]), float(plan.y[12]), float(plan.alpha_deg[12]))
    assert sync == Sync(7, 12, *here, plan=fp, resume=True)  # an explicit resume, of this plan
    with pytest.raises(BenchError, match="no run to resume"):
        resume_point(plan, Heartbeat(Role.BOARD, Status.IDLE, 0, -1))
    with pytest.raises(BenchError, match="not the same plan"):
        resume_point(plan, Heartbeat(Role.BOARD, Status.IDLE, 7, 99))
    other = plan_fingerprint(table1_plan())
    with pytest.raises(OtherPlanError, match=f"plan {other:016x}, this plan is {fp:016x}"):
        resume_point(plan, Heartbeat(Role.BOARD, Status.IDLE, 7, 12, 3, other))


def test_a_planner_learns_the_boards_state_from_its_heartbeat() -> None:
    plan = table1_plan()
    with (
        transport_pair("loopback") as (planner, board_end),
        VirtualBoard(board_end, BoardConfig(heartbeat_interval_s=0.02)),
    ):
        # the planner of the whole plan "crashes" after step 8
        first = stream_plan(plan.slice(0, 9), planner, fingerprint=plan_fingerprint(plan))
        heartbeat = board_state(planner, timeout=5)
        while heartbeat.seq != 8:
            heartbeat = board_state(planner, timeout=5)
        result = stream_plan(plan, planner, resume=resume_point(plan, heartbeat))
    assert heartbeat.run == first.run_id
    assert result.complete
    assert result.acknowledged == len(plan) - 9
    assert pose_close(result.measured_pose, plan.final_pose(), 1e-6)
    with (
        LoopbackTransport("none", "planner", channel="none") as alone,
        pytest.raises(BenchError, match="no board heartbeat"),
    ):
        board_state(alone, timeout=0.1)


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_with_linger_an_observer_sees_the_boards_final_idle_telemetry(kind: str) -> None:
    plan = table1_plan()
    seen: list[Message] = []
    with transport_pair(kind) as (planner, board_end), VirtualBoard(board_end):
        stream_plan(plan, planner, FlowControl(board_timeout=10), observer=seen.append, linger=2.0)
    final = seen[-1]
    assert isinstance(final, Telemetry)
    assert (final.seq, final.status, final.sector) == (len(plan) - 1, "idle", 0)
    assert pose_close((final.x, final.y, final.alpha_deg), plan.final_pose(), 1e-6)


class Faulty(Transport):
    """Wraps a transport: drops, duplicates and reorders (holds back) a fraction of what it
    sends, seeded.  Held messages go out after the next one, or at the next receive."""

    def __init__(self, inner: Transport, rate: float, seed: int) -> None:
        super().__init__(inner.bench, inner.role)
        self.inner, self.rate = inner, rate
        self.rng = random.Random(seed)
        self.held: list[Message] = []
        self.faults = Counter[str]()
        self.lock = threading.Lock()

    def send(self, msg: Message) -> None:
        with self.lock:
            r = self.rng.random()
            out: list[Message] = []
            if r < self.rate:
                self.faults["drop"] += 1
            elif r < 2 * self.rate:
                self.faults["dup"] += 1
                out = [msg, msg]
            elif r < 3 * self.rate:
                self.faults["reorder"] += 1
                self.held.append(msg)
            else:
                out = [msg]
            if out:
                out, self.held = out + self.held, []
        for m in out:
            self.inner.send(m)

    def _recv_internal(self, timeout: float | None) -> tuple[str, Message] | None:
        with self.lock:
            held, self.held = self.held, []
        for m in held:
            self.inner.send(m)
        return self.inner.recv_from(min(timeout or 0.01, 0.01))

    def peer_alive(self) -> bool | None:
        return self.inner.peer_alive()


def exactly_once_counts(plan: Plan, board: VirtualBoard, result: RunResult) -> dict[str, int]:
    """The fault tests' counts: sent, acknowledged, executed, resent, lost, duplicated."""
    done = [s for run, a, b in board.executed_log if run == result.run_id for s in range(a, b + 1)]
    return {
        "sent": result.sent,
        "acknowledged": result.acknowledged,
        "executed": len(done),
        "resent": result.resent,
        "lost": len(set(range(len(plan))) - set(done)),
        "duplicated": len(done) - len(set(done)),
    }


def sine_plan() -> Plan:
    """A longer path (485 events), for fault counts that mean something."""
    return plan(ExplicitCurve("sin(x)", x0=0, x_end=20), alpha_deg=0, ds=0.1)


LOSSY = [
    *(
        pytest.param(make, kind, seed, id=f"{make.__name__[:-5]}-{kind}-{seed}")
        for make in (table1_plan, fig5_plan)
        for kind, seed in [*(("loopback", seed) for seed in range(4)), ("zenoh", 0), ("can", 0)]
    ),
    *(
        pytest.param(sine_plan, kind, 0, id=f"sine-{kind}-0")
        for kind in ("loopback", "zenoh", "can")
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize(("make", "kind", "seed"), LOSSY)
def test_ten_percent_lost_duplicated_and_reordered_both_ways_still_runs_exactly_once(
    make: Callable[[], Plan], kind: str, seed: int
) -> None:
    """10 % of the messages each way are dropped, 10 % sent twice, 10 % held back (sent
    after a later one): the run still executes every step once, in order.  (No resend
    limit: on a loaded machine a burst of losses and a stall must not end the run; the
    board timeout still bounds it.)"""
    plan = make()
    n = len(plan)
    with transport_pair(kind) as (planner, board_end):
        lossy_planner = Faulty(planner, 0.1, seed)
        lossy_board = Faulty(board_end, 0.1, seed + 100)
        with VirtualBoard(
            lossy_board, BoardConfig(heartbeat_interval_s=0.05), record=True
        ) as board:
            result = stream_plan(
                plan,
                lossy_planner,
                FlowControl(
                    window=6, batch=2, ack_timeout=0.03, resend_limit=1_000_000, board_timeout=20
                ),
            )
    counts = exactly_once_counts(plan, board, result)
    faults = lossy_planner.faults + lossy_board.faults
    print(f"\n10 % faults ({kind}, seed {seed}, {n} steps):", counts, "injected:", dict(faults))
    assert_exactly_once(plan, board, result)
    assert counts == {
        "sent": n + result.resent,
        "acknowledged": n,
        "executed": n,
        "resent": result.resent,
        "lost": 0,
        "duplicated": 0,
    }
    assert min(faults[f] for f in ("drop", "dup", "reorder")) > 0
    assert sum(lossy_planner.faults.values()) > 0
    assert sum(lossy_board.faults.values()) > 0


# -- one controller per bench ------------------------------------------------------------------
@contextmanager
def streaming(plan: Plan, transport: Transport, **options: int) -> Iterator[list[RunResult]]:
    """``stream_plan`` in a thread while the body runs; the list gets its result."""
    results: list[RunResult] = []
    thread = threading.Thread(
        target=lambda: results.append(stream_plan(plan, transport, FlowControl(**options))),
        name="planner",
    )
    thread.start()
    try:
        yield results
    finally:
        thread.join(30)


@pytest.mark.slow
def test_a_second_planner_on_a_busy_bench_is_refused_and_nothing_of_it_runs() -> None:
    plan = fig5_plan()
    paced = BoardConfig(as_fast_as_possible=False, angular_speed_dps=900.0, linear_speed_mm_s=20.0)
    with (
        transport_pair("loopback") as (first_end, board_end),
        LoopbackTransport(first_end.bench, "planner", channel=first_end.bench) as second_end,
        VirtualBoard(board_end, paced, record=True) as board,
    ):
        with streaming(plan, first_end, window=8, batch=2) as results:
            deadline = time.monotonic() + 10
            while board.last_seq < 3:
                assert time.monotonic() < deadline, "the first run did not start"
                time.sleep(0.005)
            with pytest.raises(BenchError, match=r"bench \S+ is busy: run 0x\w{8} is in progress; "
                               r"wait for it or stop it") as refused:  # fmt: skip
                stream_plan(plan, second_end, FlowControl(window=8, batch=2))
        [result] = results
        assert f"run {result.run_id:#010x} is in progress" in str(refused.value)
        second = refused.value.result
        assert second is not None
        assert second.acknowledged == 0
        assert second.rejects["busy"] >= 1
        assert second.run_id not in board.counts  # not one of its steps executed
        assert_exactly_once(plan, board, result)
        assert board.counts[result.run_id].rejected == 0
        # The first planner released the board when done: the next run is accepted at once.
        again = stream_plan(plan, second_end, FlowControl(window=8, batch=2))
        assert again.complete
        assert board.counts[again.run_id].executed == len(plan)


@pytest.mark.slow
def test_a_paced_board_refuses_another_run_at_once_even_inside_the_first_batch() -> None:
    """Not after the holder's backlog: the refusal comes before the holder's batch is done."""
    steps = plan_steps(fig5_plan())
    # A lease longer than the batch: this planner says nothing while it runs.
    paced = BoardConfig(
        as_fast_as_possible=False, angular_speed_dps=300.0, linear_speed_mm_s=10.0, lease_s=60
    )
    seen: list[tuple[int, str]] = []
    with (
        transport_pair("loopback") as (planner, board_end),
        VirtualBoard(board_end, paced) as board,
    ):
        planner.send(Steps(RUN_A, steps))  # one long batch: a new run
        planner.send(Steps(RUN_A, []))  # ... and its end, queued behind the batch
        planner.send(Steps(RUN_B, steps[:3]))  # another run, while the batch runs
        deadline = time.monotonic() + 20
        while not seen or seen[-1] != (len(steps) - 1, "ack"):
            assert time.monotonic() < deadline
            msg = planner.recv(0.1)
            if isinstance(msg, Reject) and msg.run == RUN_B:
                seen.append((msg.seq, msg.code))
            elif isinstance(msg, Ack) and msg.run == RUN_A:
                seen.append((msg.seq, "ack"))
        assert board.holder == 0  # released
    assert seen.index((0, "busy")) < seen.index((len(steps) - 1, "ack"))  # before it ended


def test_a_crashed_planners_lease_expires_and_the_next_run_is_accepted() -> None:
    plan = table1_plan()
    steps = plan_steps(plan)
    config = BoardConfig(lease_s=0.5)  # the shortest `piezoviz board --lease` takes
    with (
        transport_pair("loopback") as (planner, board_end),
        VirtualBoard(board_end, config, record=True) as board,
    ):
        planner.send(Steps(CRASHED, steps[:5]))  # a planner that dies without a word
        deadline = time.monotonic() + 5
        while board.holder != CRASHED:
            assert time.monotonic() < deadline
            time.sleep(0.005)
        with pytest.raises(BenchError, match="is busy: run 0x00c0ffee is in progress"):
            stream_plan(plan, planner)
        while board.holder == CRASHED:  # nothing renews the crashed run's lease
            assert time.monotonic() < deadline
            time.sleep(0.01)
        result = stream_plan(plan, planner)
    assert_exactly_once(plan, board, result)
    assert board.counts[CRASHED].executed == 5


def test_a_waiting_planner_keeps_its_lease_however_long_the_board_takes() -> None:
    """A paced board works longer than its lease on each batch; the planner, with nothing
    to send, renews its lease; an intruder meanwhile is refused."""
    plan = table1_plan()
    slow = BoardConfig(
        as_fast_as_possible=False,
        angular_speed_dps=250.0,
        linear_speed_mm_s=10.0,
        lease_s=0.5,
        ack_interval_s=10.0,  # one ack per batch
    )
    half = len(plan) // 2 + 1
    with (
        transport_pair("loopback") as (planner, board_end),
        LoopbackTransport(planner.bench, "planner", channel=planner.bench) as other,
        VirtualBoard(board_end, slow, record=True) as board,
        streaming(plan, planner, batch=half) as results,
    ):
        deadline = time.monotonic() + 20
        while board.last_seq < 1:  # the run has begun: the intruder comes while it is busy
            assert time.monotonic() < deadline, "the run never began"
            time.sleep(0.005)
        other.send(Steps(0x0BAD, plan_steps(plan)[:1]))  # an intruder, queued meanwhile
    [result] = results
    assert board.bench_time_s > 2 * slow.lease_s  # two batches, each longer than the lease
    assert_exactly_once(plan, board, result)
    assert result.keepalives >= 1
    assert 0x0BAD not in board.counts
    assert board.busy_refusals == 1


# -- a plan streamed block by block ---------------------------------------------------------------
class Pulls:
    """``plan_blocks`` of a sine path, recording when each block is pulled and how many blocks
    are alive then (a planner that holds blocks keeps them alive)."""

    def __init__(self, board: list[VirtualBoard], block: int = 50) -> None:
        self.board, self.block = board, block
        self.pulled: list[tuple[int, int]] = []  # (block's first seq, board's last seq then)
        self.columns: list[weakref.ref[object]] = []  # (a Plan has no weak references: its x)
        self.most_alive = 0

    def __call__(self) -> Iterator[Plan]:
        self.pulled.clear()
        for b in plan_blocks(SINE, alpha_deg=0.0, ds=0.1, block=self.block):
            self.columns.append(weakref.ref(b.x))
            alive = sum(ref() is not None for ref in self.columns)
            self.most_alive = max(self.most_alive, alive)
            self.pulled.append((b.first, self.board[0].last_seq if self.board else -1))
            yield b
            del b


SINE = ExplicitCurve("sin(x)", x0=0, x_end=60)


def test_a_streamed_plan_runs_as_the_whole_plan_pulled_as_the_window_needs_it() -> None:
    whole = plan(SINE, alpha_deg=0.0, ds=0.1)
    boards: list[VirtualBoard] = []
    pulls = Pulls(boards)
    source = PlanSource.scan(pulls)
    assert (source.events, source.fingerprint) == (len(whole), plan_fingerprint(whole))
    assert source.final_pose == whole.final_pose()
    assert source.start == (float(whole.x[0]), float(whole.y[0]), float(whole.alpha_deg[0]))
    window = 64
    with (
        transport_pair("loopback") as (planner, board_end),
        VirtualBoard(board_end, record=True) as board,
    ):
        boards.append(board)
        result = stream_plan(source, planner, FlowControl(window=window, batch=8))
    assert_exactly_once(whole, board, result)
    assert len(pulls.pulled) == math.ceil(len(whole) / pulls.block)
    # A block is pulled once the window reaches it: never more than a window ahead of the
    # board (the planner's last ack is at most the board's last step).
    assert all(first <= at + 1 + window for first, at in pulls.pulled), pulls.pulled
    assert pulls.most_alive <= 3  # the block being converted, and the scan's first and last


def test_a_streamed_plan_resumes_where_the_whole_plan_would() -> None:
    whole = plan(SINE, alpha_deg=0.0, ds=0.1)
    source = PlanSource.scan(Pulls([]))
    with (
        transport_pair("loopback") as (planner, board_end),
        VirtualBoard(board_end, BoardConfig(heartbeat_interval_s=0.02), record=True) as board,
    ):
        stop_at = 333
        first = stream_plan(whole.slice(0, stop_at + 1), planner, fingerprint=source.fingerprint)
        heartbeat = board_state(planner, timeout=5)
        while heartbeat.seq != stop_at:
            heartbeat = board_state(planner, timeout=5)
        resume = resume_point(source, heartbeat)
        assert resume == resume_point(whole, heartbeat)
        result = stream_plan(source, planner, FlowControl(window=16, batch=4), resume=resume)
    assert heartbeat.run == first.run_id
    assert result.complete
    assert result.acknowledged == len(whole) - stop_at - 1
    executed = [s for _, a, b in board.executed_log for s in range(a, b + 1)]
    assert executed == list(range(len(whole)))
    assert pose_close(result.measured_pose, whole.final_pose(), 1e-6)


def test_blocks_that_are_not_the_announced_plan_fail_the_run_in_one_line() -> None:
    """A PlanSource whose blocks come out shorter the second time (a planner that is not
    deterministic) fails the run with a BenchError, the board released, never a hang."""
    whole = plan(SINE, alpha_deg=0.0, ds=0.1)
    calls = iter(range(10))

    def blocks() -> Iterator[Plan]:
        halves = [whole.slice(0, 200), whole.slice(200)]
        return iter(halves if next(calls) == 0 else halves[:1])

    source = PlanSource.scan(blocks)
    with (
        transport_pair("loopback") as (planner, board_end),
        VirtualBoard(board_end, record=True) as board,
        pytest.raises(
            BenchError, match="not the plan announced: the plan's blocks end at event 200"
        ) as info,
    ):
        stream_plan(source, planner, FlowControl(window=32, batch=8))
    assert info.value.result is not None
    assert info.value.result.acknowledged <= 200
    executed = [s for _, a, b in board.executed_log for s in range(a, b + 1)]
    assert executed == list(range(len(executed)))


def test_a_plan_of_one_block_is_planned_once() -> None:
    """A plan that fits in one block is kept from the first pass (no more memory than the
    window's own block) instead of being planned again."""
    whole = plan(SINE, alpha_deg=0.0, ds=0.1)
    calls: list[int] = []

    def blocks() -> Iterator[Plan]:
        calls.append(1)
        return plan_blocks(SINE, alpha_deg=0.0, ds=0.1)

    source = PlanSource.scan(blocks)
    with (
        transport_pair("loopback") as (planner, board_end),
        VirtualBoard(board_end, record=True) as board,
    ):
        result = stream_plan(source, planner)
    assert_exactly_once(whole, board, result)
    assert len(calls) == 1
