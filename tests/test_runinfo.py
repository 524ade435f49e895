"""A run's announcement (RunInfo): planned again to the same plan, carried by every wire."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from plan_helpers import PARABOLA, fig5_plan, table1_plan

from piezoviz.runinfo import properties_of, replan, run_info
from planner import ExplicitCurve, ImplicitCurve, ParametricCurve
from planner import plan as planner_plan
from transports.canframes import PLANNER_FRAMES, FrameDecoder, FrameEncoder
from transports.codec import MessageCodec
from transports.fingerprint import plan_fingerprint
from transports.loopback import LoopbackTransport
from transports.messages import RunInfo, Steps


@pytest.mark.parametrize(
    "curve",
    [
        PARABOLA,
        ExplicitCurve("1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5", x0=-4, x_end=3),
        ParametricCurve("cos(t)", "sin(t)", 0.0, 3.0),
        ImplicitCurve("x**2 + y**2 - 1", start=(1.0, 0.0)),
    ],
)
def test_an_announced_plan_plans_again_to_itself(curve: object) -> None:
    p = planner_plan(curve, alpha_deg=30, ds=0.2, actuators=3, direction=1)  # type: ignore[arg-type]
    info = run_info(p, 0x1234)
    assert properties_of(info)["events"] == len(p)
    again = replan(info)
    assert again is not None
    assert plan_fingerprint(again[0]) == plan_fingerprint(p) == info.fingerprint
    assert again[0].error.tolist() == pytest.approx(p.error.tolist(), nan_ok=True)


def test_another_plan_has_another_fingerprint() -> None:
    assert plan_fingerprint(table1_plan()) != plan_fingerprint(fig5_plan())
    changed = planner_plan(PARABOLA, alpha_deg=120.001, ds=1, actuators=3, direction=1)
    assert plan_fingerprint(changed) != plan_fingerprint(table1_plan())


@pytest.mark.parametrize(
    "properties",
    [
        "not json",
        "[1, 2]",
        json.dumps({"curve": {"type": "explicit", "curve": "y = x**2", "x0": -2, "x_end": 2}}),
        json.dumps(
            {
                "curve": {"type": "explicit", "curve": "my label", "x0": -2, "x_end": 2},
                "alpha_deg": 120,
                "ds": 1,
                "actuators": 3,
                "direction": 1,
            }
        ),
        json.dumps(
            {
                "curve": {"type": "explicit", "curve": "y = __import__('os')", "x0": 0, "x_end": 1},
                "alpha_deg": 0,
                "ds": 1,
                "actuators": 3,
                "direction": 1,
            }
        ),
    ],
)
def test_an_announcement_that_does_not_plan_again_is_refused(properties: str) -> None:
    assert replan(RunInfo(1, 0, properties)) is None


def test_a_lying_fingerprint_is_refused() -> None:
    info = run_info(table1_plan(), 7)
    assert replan(RunInfo(info.run, info.fingerprint ^ 1, info.properties)) is None


@given(
    run=st.integers(0, 2**32 - 1),
    fingerprint=st.integers(0, 2**64 - 1),
    text=st.text(max_size=300),
)
def test_can_frames_carry_a_run_info_exactly(run: int, fingerprint: int, text: str) -> None:
    msg = RunInfo(run, fingerprint, text)
    frames = FrameEncoder(9).encode(msg)
    assert len(frames) == 2 + -(-len(text.encode()) // 6)
    decoder = FrameDecoder(None)
    out = [m for arbitration, data in frames for m in decoder.feed(arbitration, data)]
    assert out == [(9, msg)]
    assert MessageCodec().decode(MessageCodec().encode(msg)) == msg  # zenoh's payload


def test_a_board_on_can_does_not_decode_the_announcement() -> None:
    frames = FrameEncoder(1).encode(run_info(table1_plan(), 5))
    board = FrameDecoder(1, PLANNER_FRAMES)
    assert [m for i, d in frames for m in board.feed(i, d)] == []
    assert board.rejected == 0
    assert not board.pending


def test_can_refuses_a_run_info_text_cut_short_or_not_utf8() -> None:
    frames = FrameEncoder(2).encode(RunInfo(1, 2, "é" * 10))
    decoder = FrameDecoder(None)
    broken = [*frames[:-1], (frames[-1][0], b"\x00\x00\xff\xfe\xfd\xfc\xfb\xfa")]
    assert [m for i, d in broken for m in decoder.feed(i, d)] == []
    assert decoder.rejected == 1


def test_on_loopback_only_monitors_hear_the_announcement() -> None:
    info = run_info(table1_plan(), 3)
    with (
        LoopbackTransport("a", "planner", channel="ri") as planner,
        LoopbackTransport("a", "board", channel="ri") as board,
        LoopbackTransport("a", "planner", channel="ri") as other_planner,
        LoopbackTransport("a", "monitor", channel="ri") as monitor,
    ):
        planner.send(info)
        planner.send(Steps(3, []))
        assert monitor.recv(1.0) == info
        assert isinstance(board.recv(1.0), Steps)  # the steps only
        assert other_planner.recv(0.05) is None


def test_a_monitor_on_can_records_the_announced_run(tmp_path: Path) -> None:
    """Over one CAN bus (python-can's virtual): the monitor has the run's properties and ε."""
    import threading
    import time
    import uuid

    import rerun as rr

    from piezoviz.board import BoardConfig, VirtualBoard
    from piezoviz.streaming import stream_plan
    from piezoviz.viz import read_recording
    from piezoviz.viz.monitor import Monitor
    from transports.can import CanTransport

    channel = f"runinfo-{uuid.uuid4().hex}"
    path = tmp_path / "can-monitor.rrd"
    plan = table1_plan()
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    stop = threading.Event()
    with (
        CanTransport("bench3", "monitor", channel=channel) as heard,
        CanTransport("bench3", "board", channel=channel) as wire,
        CanTransport("bench3", "planner", channel=channel) as planner,
        VirtualBoard(wire, BoardConfig(ack_every=1)),
    ):
        monitor = Monitor(stream, heard)
        listener = threading.Thread(target=monitor.run, kwargs={"should_stop": stop.is_set})
        listener.start()
        try:
            result = stream_plan(plan, planner, linger=0.3)
            deadline = time.monotonic() + 20.0
            while (state := monitor.benches.get("bench3")) is None or state.recorder.acked < len(
                plan
            ):  # the monitor has heard the last ack
                assert time.monotonic() < deadline, "the monitor never heard the whole run"
                if state is not None:
                    state.recorder.flush_live()
                stop.wait(0.02)
        finally:
            stop.set()
            listener.join(10.0)
        monitor.close()
    stream.disconnect()
    assert result.complete
    summary = read_recording(path)
    (bench,) = summary.benches
    assert bench.properties["curve"] == "y = x**2"
    assert bench.properties["events"] == len(plan)
    (run,) = bench.runs
    assert run.max_error == pytest.approx(plan.max_error)  # planned again: ε is known
    assert (run.events, run.acked) == (len(plan), len(plan))


def test_an_announcement_heard_after_the_first_steps_still_plans_the_run(tmp_path: Path) -> None:
    """zenoh orders samples per key only: the run's first batch may reach a monitor before
    its announcement.  The run is recorded whole, with ε, and its resends still add up."""
    import rerun as rr

    from piezoviz.flow import plan_steps
    from piezoviz.viz import read_recording
    from piezoviz.viz.monitor import Monitor
    from transports.messages import Ack

    plan = table1_plan()
    steps = plan_steps(plan)
    run = 0x77
    path = tmp_path / "late.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with LoopbackTransport("x", "monitor", channel="late") as transport:
        monitor = Monitor(stream, transport, interval=3600.0)

        def ack(seq: int) -> Ack:
            return Ack(run, seq, plan.x[seq], plan.y[seq], plan.alpha_deg[seq])

        monitor.handle("b", Steps(run, steps[:10]), now=0.0)
        monitor.handle("b", Steps(run, steps[5:10]), now=0.0)  # 5 resent before the news
        monitor.benches["b"].recorder.flush_live()  # already logged from the wire
        monitor.handle("b", ack(9), now=0.0)
        monitor.handle("b", run_info(plan, run), now=0.0)
        monitor.handle("b", Steps(run, steps[10:]), now=0.0)
        monitor.handle("b", Steps(run, steps[15:]), now=0.0)  # 4 more resent
        monitor.handle("b", ack(len(plan) - 1), now=0.0)
        monitor.close()
    stream.disconnect()
    (bench,) = read_recording(path).benches
    assert bench.properties["events"] == len(plan)
    (summary,) = bench.runs
    assert (summary.events, summary.acked, summary.resent) == (len(plan), len(plan), 9)
    assert summary.max_error == pytest.approx(plan.max_error)
    assert summary.complete is True
