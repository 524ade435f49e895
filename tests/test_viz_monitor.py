"""The monitor: many wire messages become few rerun chunks (rerun's file sink keeps an
index entry per chunk, so chunks, not messages, are what a long recording's memory grows
with); batches are long when only a file records."""

from __future__ import annotations

import itertools
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest
import rerun as rr
from rerun.chunk import RrdReader

from piezoviz.viz import read_recording
from piezoviz.viz.batcher import Pacer
from piezoviz.viz.monitor import Monitor
from piezoviz.viz.recorder import (
    ALONE_ENTITIES,
    BATCH_ROWS,
    FILE_INTERVAL,
    LIVE_INTERVAL,
    MONITOR_FILE_INTERVAL,
    VIEWER_CHUNKS_PER_S,
    live_interval,
    live_scene_rate,
)
from piezoviz.viz.sinks import SinkSpec
from piezoviz.viz.summary_text import format_table
from planner.events import Plan
from transports.loopback import LoopbackTransport
from transports.messages import Ack, RunInfo, Step, Steps, Telemetry
from transports.protocol import Direction, Status, StepKind

RUN = 0x5EED


def _feed(monitor: Monitor, bench: str, batches: int, size: int = 64, first: int = 0) -> None:
    """``batches`` Steps of ``size`` steps (from batch ``first``), each acknowledged;
    telemetry every 10th."""
    for b in range(first, first + batches):
        steps = [
            Step(s, StepKind(1 + s % 2), 1 + s % 3, Direction.CW, 3.0, 0.01, 0.01 * s, 0.0, 120.0)
            for s in range(b * size, (b + 1) * size)
        ]
        monitor.handle(bench, Steps(RUN, steps), now=float(b))
        last = steps[-1].seq
        monitor.handle(bench, Ack(RUN, last, 0.01 * last, 0.0, 120.0), now=float(b))
        if b % 10 == 0:
            tel = Telemetry(
                RUN, last, 0.1 * b, 0.01 * last, 0.0, 120.0, 1, [100.0, 0, 0], Status.MOVING
            )
            monitor.handle(bench, tel, now=float(b))


def test_one_batch_of_many_messages_is_one_chunk_per_entity(tmp_path: Path) -> None:
    path = tmp_path / "monitor.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with LoopbackTransport("b1", "monitor") as transport:
        # A batch period longer than the test: everything goes out in close()'s one batch.
        monitor = Monitor(stream, transport, interval=3600.0)
        _feed(monitor, "b1", batches=200)
        assert all(s.recorder.interval == 3600.0 for s in monitor.benches.values())
        monitor.close()
    stream.disconnect()
    chunks = Counter(ch.entity_path for ch in RrdReader(path).stream() if not ch.is_static)
    assert chunks["/benches/b1/data/steps"] == 1
    # ~420 messages: one chunk per entity (the event log: the steps' lines and the notes).
    assert chunks.pop("/benches/b1/log/events") == 2
    assert len(chunks) > 10
    assert set(chunks.values()) == {1}, chunks
    run = read_recording(path).runs[0]
    assert (run.events, run.acked, run.resent) == (200 * 64, 200 * 64, 0)


def test_a_viewer_and_a_file_each_batch_at_their_own_period() -> None:
    assert not SinkSpec(save=Path("a.rrd")).viewer
    assert SinkSpec(save=Path("a.rrd"), connect="rerun+http://127.0.0.1:1/proxy").viewer
    assert SinkSpec(serve_web=True).viewer
    assert SinkSpec(spawn=True).viewer
    # A viewer's batches are a chunk budget (one a second: what its ingestion keeps up
    # with); a file's period bounds its sink's index and what a kill loses.
    assert live_interval(viewer=True) == LIVE_INTERVAL
    # A viewer alone: a batch period from its chunk budget, never shorter.
    alone = live_interval(viewer=True, file=False)
    assert alone >= LIVE_INTERVAL
    assert ALONE_ENTITIES / alone <= VIEWER_CHUNKS_PER_S
    assert live_interval(viewer=True, monitor=True, file=False) == alone
    assert live_interval(viewer=False) == FILE_INTERVAL
    # A monitor's file-only batches are longer still (and cut by size: BATCH_ROWS).
    assert live_interval(viewer=False, monitor=True) == MONITOR_FILE_INTERVAL > FILE_INTERVAL
    assert live_interval(viewer=True, monitor=True) == LIVE_INTERVAL


def test_benches_of_one_monitor_share_its_pacer_and_lose_nothing(tmp_path: Path) -> None:
    """Each bench's recorder batches through the one pacer (none of its own thread), and
    every step of every bench is recorded."""
    path = tmp_path / "paced.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with (
        Pacer(10_000.0, floor_s=0.01, name="test-pacer") as pacer,
        LoopbackTransport("b1", "monitor") as transport,
    ):
        monitor = Monitor(stream, transport, pacer=pacer)
        for bench in ("b1", "b2", "b3"):
            _feed(monitor, bench, batches=4)
        recorders = [s.recorder for s in monitor.benches.values()]
        assert len(pacer._members) == 3
        deadline = time.monotonic() + 30  # the pacer sends them (nothing else batches)
        while any(r.chunks_sent == 0 for r in recorders) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert all(r.chunks_sent > 0 for r in recorders)
        assert all(r._ticker._thread is None for r in recorders)
        monitor.close()
        assert pacer._members == []  # a recorder closed leaves it
    stream.disconnect()
    recording = read_recording(path)
    assert sorted((r.prefix, r.events, r.acked) for r in recording.runs) == [
        (f"benches/{b}", 4 * 64, 4 * 64) for b in ("b1", "b2", "b3")
    ]


class _HeldPacer:
    """A pacer that sends nothing itself: the test calls its members' batches."""

    def __init__(self) -> None:
        self.members: list[Callable[[], int]] = []

    def add(self, member: Callable[[], int]) -> None:
        self.members.append(member)

    def remove(self, member: Callable[[], int]) -> None:
        self.members.remove(member)


def test_a_viewer_alones_first_batch_of_a_run_is_charged_as_a_steady_one(tmp_path: Path) -> None:
    """The batch that logs a run's first steps also carries the run's start once (its note):
    for a viewer alone the pacer is charged no more than the live entities' chunks for it,
    so the next batch comes a period later; every later batch is charged what it sent."""
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(tmp_path / "start.rrd"))
    pacer = _HeldPacer()
    with LoopbackTransport("b1", "monitor") as transport:
        monitor = Monitor(
            stream,
            transport,
            pacer=pacer,  # type: ignore[arg-type]  # what a recorder uses of a pacer
            scene_rate=live_scene_rate(True, file=False),
        )
        _feed(monitor, "b1", batches=4)
        (batch,) = pacer.members
        recorder = monitor.benches["b1"].recorder
        before = recorder.chunks_sent
        first_charge, first_sent = batch(), recorder.chunks_sent - before
        _feed(monitor, "b1", batches=4, first=4)
        before = recorder.chunks_sent
        later_charge, later_sent = batch(), recorder.chunks_sent - before
        assert first_sent > ALONE_ENTITIES, first_sent  # the run's note beside the live entities
        assert first_charge == ALONE_ENTITIES
        assert later_charge == later_sent > 0
        monitor.close()
    stream.disconnect()


def test_a_monitor_batches_before_it_is_due_once_enough_steps_wait(tmp_path: Path) -> None:
    """A fast run is logged in batches of ~BATCH_ROWS steps, whatever the batch period."""
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(tmp_path / "early.rrd"))
    with LoopbackTransport("b1", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=3600.0)  # never due in the test
        _feed(monitor, "b1", batches=BATCH_ROWS // 64 - 1)
        recorder = monitor.benches["b1"].recorder
        assert recorder.steps_logged == 0  # not enough yet
        _feed(monitor, "b1", batches=1, first=BATCH_ROWS // 64 - 1)
        deadline = time.monotonic() + 30
        while recorder.steps_logged == 0 and time.monotonic() < deadline:
            time.sleep(0.01)  # the batching thread's count
        assert recorder.steps_logged > 0
        monitor.close()
    stream.disconnect()


def test_the_stop_lines_count_each_benchs_steps_and_acks(tmp_path: Path) -> None:
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(tmp_path / "monitor.rrd"))
    with LoopbackTransport("b1", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=3600.0)
        _feed(monitor, "b1", batches=3)
        _feed(monitor, "b2", batches=2)
        monitor.handle(
            "b1",
            Steps(RUN + 1, [Step(0, StepKind.START, 0, Direction.NONE, 0.0, 0.0, 0.0, 0.0, 120.0)]),
        )
        monitor.handle(
            "b1",
            Steps(RUN + 1, [Step(0, StepKind.START, 0, Direction.NONE, 0.0, 0.0, 0.0, 0.0, 120.0)]),
        )
        monitor.close()
    stream.disconnect()
    assert monitor.summary() == [  # none of them announced: steps without their plan
        "bench b1: 2 run(s), 193 steps and 192 acks recorded, 1 resent, "
        "0 executed but not recorded, 2 run(s) recorded without their announcement",
        "bench b2: 1 run(s), 128 steps and 128 acks recorded, 0 resent, "
        "0 executed but not recorded, 1 run(s) recorded without their announcement",
    ]


def test_a_lossy_inbox_bounded_by_bytes_drops_what_does_not_fit_and_counts_it() -> None:
    from transports.base import Inbox

    inbox: Inbox[bytes] = Inbox(1000, lossy=True, max_bytes=100, size=len)
    assert [inbox.put(b"x" * 40) for _ in range(4)] == [True, True, False, False]
    assert (len(inbox), inbox.bytes, inbox.dropped) == (2, 80, 2)
    assert inbox.get(0) == b"x" * 40
    assert inbox.put(b"y" * 60)  # room again
    assert inbox.bytes == 100
    big: Inbox[bytes] = Inbox(10, lossy=True, max_bytes=10, size=len)
    assert big.put(b"z" * 50)  # one item larger than the bound still passes when empty
    assert not big.put(b"z")


def test_a_plan_window_gives_the_plan_row_for_row_holding_a_few_blocks() -> None:
    from piezoviz.viz.planwindow import PlanWindow
    from planner import ExplicitCurve, plan, plan_blocks
    from transports.fingerprint import plan_fingerprint

    curve = ExplicitCurve("x**2", x0=-2, x_end=2)
    whole = plan(curve, alpha_deg=120, ds=0.002)
    window = PlanWindow(
        plan_blocks(curve, alpha_deg=120, ds=0.002, block=500),
        events=len(whole),
        actuators=3,
        fingerprint=plan_fingerprint(whole),
    )
    for lo in range(0, len(whole), 700):
        part = window.slice(lo, lo + 700)
        assert part.first == lo
        for name in ("kind", "actuator", "theta_deg", "x", "y", "alpha_deg", "error"):
            expected = getattr(whole, name)[lo : lo + 700]
            assert (getattr(part, name) == expected).all(), (lo, name)
        window.release(lo + 700)
        assert window.held() <= 700 + 2 * 500
    assert window.verified is True
    x, y = window.path()
    px, py = whole.points()
    assert (x[0], y[0], x[-1], y[-1]) == (px[0], py[0], px[-1], py[-1])


def test_a_drained_plan_window_holds_one_block_at_a_time() -> None:
    """What a run's recording does with its plan before the run (Recorder.log_plan_series):
    every block seen once, in order, none kept beyond the next, the path and check whole."""
    from piezoviz.viz.planwindow import PlanWindow
    from planner import ExplicitCurve, plan, plan_blocks
    from transports.fingerprint import plan_fingerprint

    curve = ExplicitCurve("x**2", x0=-2, x_end=2)
    whole = plan(curve, alpha_deg=120, ds=0.002)
    seen: list[tuple[int, int, int]] = []
    window = PlanWindow(
        plan_blocks(curve, alpha_deg=120, ds=0.002, block=300),
        events=len(whole),
        actuators=3,
        fingerprint=plan_fingerprint(whole),
    )
    window.on_block = lambda block: seen.append((block.first, len(block), window.held()))
    window.drain()
    assert [first for first, _, _ in seen] == list(range(0, len(whole), 300))
    assert all(held == n for _, n, held in seen)  # only the block just pulled
    assert window.held() == 0
    assert (window.finished, window.verified, window.pulled) == (True, True, len(whole))
    x, y = window.path()
    px, py = whole.points()
    assert (x == px).all()  # below PATH_POINTS: every centre
    assert (y == py).all()


def test_a_plan_window_of_another_plan_is_not_verified() -> None:
    from piezoviz.viz.planwindow import PlanWindow
    from planner import ExplicitCurve, plan_blocks

    curve = ExplicitCurve("x**2", x0=-2, x_end=2)
    blocks = plan_blocks(curve, alpha_deg=120, ds=0.01)
    window = PlanWindow(blocks, events=10**6, actuators=3, fingerprint=12345)
    assert len(window.slice(0, 10**6)) < 10**6  # shorter than announced
    assert window.verified is False


def test_a_recorder_behind_lets_its_backlog_go_as_a_recorded_gap(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The live thread never runs (a long interval): past MAX_BACKLOG_BYTES of wire steps
    the oldest are let go, with a warning in the recording and to on_warning."""
    from piezoviz.viz import recorder as recorder_module

    monkeypatch.setattr(recorder_module, "MAX_BACKLOG_BYTES", 64 * 72 * 10)  # 10 batches
    path = tmp_path / "behind.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    warnings: list[str] = []
    with LoopbackTransport("b1", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=3600.0, on_warning=warnings.append)
        _feed(monitor, "b1", batches=30)
        recorder = monitor.benches["b1"].recorder
        assert recorder._live.steps_bytes <= 64 * 72 * 10
        monitor.close()
    stream.disconnect()
    assert recorder.let_go == 20 * 64
    assert any("let go 1,280 step(s)" in w for w in warnings), warnings
    assert recorder.missed == 20 * 64  # executed, acked, never recorded: the gap
    summary = read_recording(path)
    run = summary.runs[0]
    assert (run.events, run.acked) == (10 * 64, 30 * 64)
    assert run.missed == 20 * 64  # review says so
    assert "1,280 executed events not recorded" in format_table(summary)


def test_a_plan_windows_columns_are_its_slices_columns() -> None:
    from piezoviz.viz.planwindow import PlanWindow
    from planner import ExplicitCurve, plan_blocks

    curve = ExplicitCurve("x**2", x0=-1, x_end=1)
    window = PlanWindow(plan_blocks(curve, ds=0.01, block=50), events=10**6, actuators=3)
    for lo, hi in ((0, 10), (30, 170), (160, 161)):
        kind, x = window.columns(lo, hi, "kind", "x")
        part = window.slice(lo, hi)
        assert (kind == part.kind).all()
        assert (x == part.x).all()
    window.release(150)
    with pytest.raises(ValueError, match="released"):
        window.slice(100, 120)


def _announced_run(path: Path, info: RunInfo, sent: Plan) -> list[str]:
    """A monitor hears ``info``, then the steps of ``sent`` and the ack of its last, and
    records to ``path``; returns its warnings."""
    from piezoviz.flow import plan_steps

    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    warnings: list[str] = []
    with LoopbackTransport("b1", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=3600.0, on_warning=warnings.append)
        monitor.handle("b", info, now=0.0)
        monitor.handle("b", Steps(info.run, plan_steps(sent)), now=0.0)
        last = len(sent) - 1
        monitor.handle("b", Ack(info.run, last, sent.x[last], sent.y[last], sent.alpha_deg[last]))
        monitor.close()
    stream.disconnect()
    return warnings


def test_an_announcement_that_plans_again_to_another_plan_is_a_warning(tmp_path: Path) -> None:
    """The plan is checked against its fingerprint once its last block is pulled: another
    plan is said, in the recording and to on_warning."""
    from plan_helpers import table1_plan

    from piezoviz.runinfo import run_info

    plan = table1_plan()
    warnings = _announced_run(tmp_path / "lie.rrd", run_info(plan, 0x99, fingerprint=12345), plan)
    assert any("is not the plan announced" in w for w in warnings), warnings


def test_wire_steps_that_are_not_the_announced_plan_are_recorded_from_the_wire(
    tmp_path: Path,
) -> None:
    """An announcement of one plan and the steps of another on the wire: at the first step
    that differs the monitor says so and records the wire's steps."""
    from plan_helpers import table1_plan

    from piezoviz.runinfo import run_info
    from planner import ExplicitCurve, plan

    sent = plan(ExplicitCurve("x**2", x0=0.5, x_end=2), alpha_deg=120, ds=0.1)
    path = tmp_path / "other.rrd"
    warnings = _announced_run(path, run_info(table1_plan(), 0x98), sent)
    assert any("differs from the wire's steps at #0" in w for w in warnings), warnings
    (run,) = read_recording(path).runs
    assert run.planned_final_pose is not None
    assert run.planned_final_pose["x"] == pytest.approx(sent.x[-1])


def test_a_monitor_lays_out_its_benches_off_its_receive_thread_one_layout_for_many(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A layout costs tens of ms and more as benches add up: it is made and sent from a
    thread of its own, and benches heard together make one layout, which has them all."""
    import threading

    import piezoviz.viz.monitor as monitor_module
    from transports.messages import Heartbeat
    from transports.protocol import Role

    made: list[tuple[str, list[str]]] = []
    sent: list[str] = []

    def layout(
        prefixes: list[str], *, names: list[str], live: bool = False
    ) -> rr.blueprint.Blueprint:
        made.append((threading.current_thread().name, list(names)))
        return rr.blueprint.Blueprint()

    monkeypatch.setattr(monitor_module, "default_blueprint", layout)
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(tmp_path / "layout.rrd"))
    benches = [f"b{i}" for i in range(8)]
    with LoopbackTransport("*", "monitor") as transport:
        monitor = Monitor(
            stream,
            transport,
            interval=3600.0,
            on_blueprint=lambda _bp: sent.append(threading.current_thread().name),
        )
        for bench in benches:
            monitor.handle(bench, Heartbeat(Role.BOARD, Status.IDLE, 0, -1, board=1))
        deadline = time.monotonic() + 20
        while not (made and made[-1][1] == benches):  # the layout of them all, while live
            assert time.monotonic() < deadline, made
            time.sleep(0.01)
        monitor.close()
    stream.disconnect()
    here = threading.current_thread().name
    assert all(thread != here for thread, _ in made), made
    assert len(made) < len(benches)
    assert len(sent) == len(made)


def test_a_live_monitor_sends_its_next_layout_once_the_last_has_had_its_time(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Benches heard one after another: a live layout waits until the chunks of the one
    before have had their time at the viewer's pace (each replaces the last whole), so that
    they make a few layouts, the last of them all, not one a bench."""
    import piezoviz.viz.monitor as monitor_module
    from piezoviz.viz.blueprint import live_layout_chunks
    from transports.messages import Heartbeat
    from transports.protocol import Role

    rate = live_layout_chunks(1) / 1.0  # a layout of one bench: 1 s
    monkeypatch.setattr(monitor_module, "LAYOUT_CHUNKS_PER_S", rate)
    made: list[tuple[float, list[str]]] = []
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(tmp_path / "layout.rrd"))
    benches = [f"b{i}" for i in range(6)]
    with LoopbackTransport("*", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=3600.0, live=True)
        monitor.on_blueprint = lambda _bp: made.append((time.monotonic(), list(monitor._laid_out)))
        monitor._layout.start()
        for bench in benches:  # one every 0.3 s: ten times a layout's pace
            monitor.handle(bench, Heartbeat(Role.BOARD, Status.IDLE, 0, -1, board=1))
            time.sleep(0.3)
        deadline = time.monotonic() + 30
        while not (made and made[-1][1] == benches):
            assert time.monotonic() < deadline, made
            time.sleep(0.01)
        live = list(made)
        monitor.close()  # (then the whole layout)
    stream.disconnect()
    for (at, names), (next_at, _) in itertools.pairwise(live):
        assert next_at - at >= live_layout_chunks(len(names)) / rate - 0.05, live
    assert len(live) <= 3, live
