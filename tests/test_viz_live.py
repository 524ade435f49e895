"""A live view follows the robot, not the plan; a monitor that misses data says so.

The robot, its lit sector and the θ/α/ε rows are logged at the steps the board has
executed (acknowledged) and drawn at the pose it reports; the plan ahead is a path
and ``plan/`` series on a timeline of their own.  Gaps in the wire's sequence numbers
and messages a transport let go are warnings in the recording and to ``on_warning``.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr
from hypothesis import given
from hypothesis import strategies as st
from plan_helpers import PARABOLA, fig4_plan, table1_plan
from rerun.chunk import RrdReader

from piezoviz.flow import plan_steps
from piezoviz.viz import Recorder, read_recording, scene, wiretracker
from piezoviz.viz.monitor import Monitor, dropped_count
from piezoviz.viz.wiretracker import GAP_GRACE
from planner import plan as make_plan
from planner.events import Plan, StepKind
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Step, Steps, Telemetry
from transports.protocol import Status

RUN = 0x1234


def _chunks(path: Path) -> dict[str, list[Any]]:
    """entity path -> record batches of its temporal chunks."""
    out: dict[str, list[Any]] = {}
    for chunk in RrdReader(path).stream():
        if not chunk.is_static:
            out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def _col(batches: list[Any], name: str) -> list[Any]:
    """A column's values over the batches (a one-element list: its element)."""
    values = [v for b in batches if name in b.schema.names for v in b.column(name).to_pylist()]
    return [v[0] if isinstance(v, list) and len(v) == 1 else v for v in values]


def _texts(path: Path, prefix: str = "") -> list[str]:
    return [str(t) for t in _col(_chunks(path)[f"{prefix}/log/events"], "TextLog:text")]


def _wire(plan: Plan) -> list[Step]:
    return plan_steps(plan)


def _fine() -> list[Step]:
    """Fig. 4's parabola at Δs = 0.01: ~1,000 wire steps."""
    return _wire(make_plan(PARABOLA, alpha_deg=120, ds=0.01, actuators=3, direction=1))


def test_a_live_plan_is_drawn_up_to_the_executed_step_at_the_measured_pose(
    tmp_path: Path,
) -> None:
    plan = fig4_plan()
    done, offset = 40, 0.25  # the board has executed 0..39, 0.25 above the plan
    path = tmp_path / "live.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with Recorder.for_plan(stream, plan, curve=PARABOLA) as rec:
        rec.start_live(plan)
        ahead = _wire(plan)[done : done + 20]
        rec.observe(Steps(RUN, ahead))
        rec.observe(Steps(RUN, ahead))  # sent again (go-back-N): recorded, not "now"
        for e in list(plan)[:done]:
            rec.observe(Ack(RUN, e.seq, e.x, e.y + offset, e.alpha_deg))
            rec.observe(
                Telemetry(RUN, e.seq, 0.01 * e.seq, e.x, e.y + offset, e.alpha_deg, 1,
                          [100.0, 0.0, 0.0], Status.MOVING)
            )  # fmt: skip
    stream.disconnect()
    chunks = _chunks(path)
    assert len(_col(chunks["/data/resends"], "seq")) == 20
    # Nothing on the timelines the viewer follows goes beyond the executed step...
    for entity, batches in chunks.items():
        steps = _col(batches, scene.STEP_TIMELINE)
        if steps:
            assert max(steps) <= done, entity  # notes sit at the next step to execute
    rot = plan.kind[:done] == StepKind.ROTATE
    assert len(_col(chunks["/metrics/theta_deg"], "Scalars:scalars")) == int(rot.sum())
    assert len(_col(chunks["/metrics/alpha_deg"], "Scalars:scalars")) == done
    # ...the robot stands where the board said, not where the plan puts it...
    translations = np.array(_col(chunks["/world/robot"], "Transform3D:translation"))
    assert translations[-1, :2] == pytest.approx([plan.x[done - 1], plan.y[done - 1] + offset])
    assert np.all(np.abs(translations[:, 1] - offset - np.interp(
        translations[:, 0], plan.x[: done], plan.y[: done])) < 0.05)  # fmt: skip
    # ...the plan's whole series are there, on their own timeline...
    plan_steps = _col(chunks["/plan/alpha_deg"], scene.PLAN_TIMELINE)
    assert sorted(plan_steps) == list(range(len(plan)))
    assert scene.STEP_TIMELINE not in chunks["/plan/alpha_deg"][0].schema.names
    assert len(_col(chunks["/plan/theta_deg"], "Scalars:scalars")) == plan.rotations
    # ...and the path ahead runs from the robot to the plan's end.
    strips = _col(chunks["/world/plan/ahead"], "LineStrips2D:strips")
    last = np.array(strips[-1])
    assert last[0] == pytest.approx(translations[-1, :2], abs=1e-6)
    assert last[-1] == pytest.approx([plan.x[-1], plan.y[-1]], abs=1e-6)
    assert 2 < len(last) <= 513


def test_a_recorded_plan_still_draws_the_robot_at_every_planned_event(tmp_path: Path) -> None:
    plan = table1_plan()
    path = tmp_path / "t1.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with Recorder.for_plan(stream, plan, curve=PARABOLA) as rec:
        rec.log_plan(plan)
    stream.disconnect()
    chunks = _chunks(path)
    robot = np.array(_col(chunks["/world/robot"], "Transform3D:translation"))
    assert robot[:, :2] == pytest.approx(np.column_stack([plan.x, plan.y]), abs=1e-6)
    assert "/world/plan/ahead" not in chunks
    assert "/plan/alpha_deg" not in chunks


def _monitor(path: Path, **kw: Any) -> tuple[Monitor, rr.RecordingStream, LoopbackTransport]:
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    transport = LoopbackTransport("b1", "monitor")
    return Monitor(stream, transport, interval=3600.0, **kw), stream, transport


def test_a_monitor_draws_wire_steps_when_executed_and_warns_of_a_gap(tmp_path: Path) -> None:
    steps = _fine()
    path = tmp_path / "gap.rrd"
    warnings: list[str] = []
    monitor, stream, transport = _monitor(path, on_warning=warnings.append)
    # Steps 64..127 never reach the monitor (the board gets them: its ack covers them).
    monitor.handle("b1", Steps(RUN, steps[:64]))
    monitor.handle("b1", Steps(RUN, steps[128:192]))
    rec = monitor.benches["b1"].recorder
    rec.flush_live()
    assert rec.steps_logged == 0  # heard, not executed: nothing on the step timeline yet
    monitor.handle("b1", Ack(RUN, 191, steps[191].x, steps[191].y, steps[191].alpha_deg))
    monitor.close()
    transport.close()
    stream.disconnect()
    assert rec.missed == 64
    assert any("gap: 64 step(s)" in w and "#64-#127" in w for w in warnings), warnings
    assert any("gap: 64 step(s)" in t for t in _texts(path, "/benches/b1"))
    missed = _col(_chunks(path)["/benches/b1/metrics/missed"], "Scalars:scalars")
    assert missed == [64.0]
    assert "0 resent, 64 executed but not recorded" in monitor.summary()[0]
    summary = read_recording(path).runs[0]
    assert summary.events == 128
    assert summary.acked == 192


def test_steps_heard_after_their_ack_are_no_gap(tmp_path: Path) -> None:
    steps = _fine()
    path = tmp_path / "late.rrd"
    warnings: list[str] = []
    monitor, stream, transport = _monitor(path, on_warning=warnings.append)
    monitor.handle("b1", Steps(RUN, steps[:64]))
    rec = monitor.benches["b1"].recorder
    # The ack travels on another key and overtakes the steps it covers.
    monitor.handle("b1", Ack(RUN, 127, steps[127].x, steps[127].y, steps[127].alpha_deg))
    rec.flush_live()
    monitor.handle("b1", Steps(RUN, steps[64:128]))
    rec.flush_live()
    monitor.close()
    transport.close()
    stream.disconnect()
    assert (rec.missed, warnings) == (0, [])
    assert read_recording(path).runs[0].events == 128
    assert GAP_GRACE > 0.1  # the wait that lets a late step in


def test_a_monitor_that_joins_mid_run_counts_what_came_before_as_not_recorded(
    tmp_path: Path,
) -> None:
    """Steps the board executed before the monitor heard the run are not in the recording:
    counted as such, never a silent hole (an announced run is recorded from its plan)."""
    steps = _fine()
    path = tmp_path / "join.rrd"
    warnings: list[str] = []
    monitor, stream, transport = _monitor(path, on_warning=warnings.append)
    monitor.handle("b1", Ack(RUN, 99, steps[99].x, steps[99].y, steps[99].alpha_deg))
    monitor.handle("b1", Steps(RUN, steps[100:164]))
    monitor.handle("b1", Ack(RUN, 163, steps[163].x, steps[163].y, steps[163].alpha_deg))
    monitor.close()
    transport.close()
    stream.disconnect()
    assert any("gap: 100 step(s)" in w and "#0-#99" in w for w in warnings), warnings
    run = read_recording(path).runs[0]
    assert (run.events, run.missed, run.acked) == (64, 100, 164)


class _Dropping(LoopbackTransport):
    """A loopback transport whose bounded queue has let ``lost`` messages go."""

    lost = 0

    def counts(self) -> dict[str, int]:
        return {**super().counts(), "dropped": self.lost}


def test_messages_the_transport_let_go_are_warned_of(tmp_path: Path) -> None:
    path = tmp_path / "drop.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    warnings: list[str] = []
    with _Dropping("b1", "monitor") as transport:
        transport.lost = 5  # before the monitor started: not its loss
        monitor = Monitor(stream, transport, interval=3600.0, on_warning=warnings.append)
        monitor.handle("b1", Steps(RUN, _wire(table1_plan())[:4]))
        assert monitor.check_drops() == 0
        transport.lost = 12
        assert monitor.check_drops() == 7
        assert monitor.check_drops() == 0  # said once
        monitor.close()
    stream.disconnect()
    assert len(warnings) == 1
    assert "let go 7 message(s)" in warnings[0]
    assert any("let go 7 message(s)" in t for t in _texts(path, "/benches/b1"))
    assert monitor.summary()[-1] == "the transport let go 7 message(s): see the warnings"


def test_drop_counters_are_found_by_name() -> None:
    assert dropped_count({"sent": 3, "received": 9, "rejected": 2}) == 0
    assert dropped_count({"received": 9, "dropped": 2, "queue_overflows": 3}) == 5


@given(st.sets(st.integers(0, 60)), st.integers(0, 60), st.integers(0, 60))
def test_missing_runs_are_exactly_the_seqs_not_heard(heard: set[int], lo: int, hi: int) -> None:
    runs = scene.missing_runs(np.array(sorted(heard), dtype=np.int64), lo, hi)
    expected = [s for s in range(lo, hi + 1) if s not in heard]
    assert [s for a, b in runs for s in range(a, b + 1)] == expected
    assert all(a <= b for a, b in runs)
    assert all(b1 + 1 < a2 for (_, b1), (a2, _) in itertools.pairwise(runs))


@given(st.integers(0, 5000), st.integers(2, 600))
def test_thin_keeps_the_ends_and_at_most_the_limit(n: int, limit: int) -> None:
    idx = scene.thin(n, limit)
    assert len(idx) <= max(limit, 0) or n <= limit
    if n:
        assert idx[0] == 0
        assert idx[-1] == n - 1
        assert np.all(np.diff(idx) > 0)


def test_steps_ahead_stay_bounded_resent_or_never_acknowledged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from piezoviz.viz import wiretracker

    steps = _fine()
    path = tmp_path / "ahead.rrd"
    warnings: list[str] = []
    monitor, stream, transport = _monitor(path, on_warning=warnings.append)
    monitor.handle("b1", Steps(RUN, steps[:256]))
    rec = monitor.benches["b1"].recorder
    for _ in range(20):  # a planner going back over its window, the board silent
        monitor.handle("b1", Steps(RUN, steps[:256]))
        rec.flush_live()
    assert rec.wire.ahead_rows == 256  # one row per step, however often it is sent
    monkeypatch.setattr(wiretracker, "MAX_AHEAD", 300)
    # No ack for so long: the oldest are recorded at once (not drawn), down to half, said once.
    monitor.handle("b1", Steps(RUN, steps[256:512]))
    rec.flush_live()
    assert (rec.wire.ahead_rows, rec.spilled) == (150, 362)
    assert len(warnings) == 1
    assert "acks more than 300 steps after the planner's steps" in warnings[0]
    last = steps[511]  # the acks come at last: the steps recorded early are no gap
    monitor.handle("b1", Ack(RUN, last.seq, last.x, last.y, last.alpha_deg))
    monitor.close()
    transport.close()
    stream.disconnect()
    assert "362 step(s) recorded without their scene" in warnings[-1]
    summary = read_recording(path).runs[0]
    assert (summary.events, summary.acked, rec.missed) == (512, 512, 0)  # every step, once
    assert not [w for w in warnings if "gap" in w]
    assert rec.resent == 20 * 256


def test_many_gaps_make_one_warning_not_a_flood(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Every gap is decided at the close, however slowly the machine runs this loop.
    monkeypatch.setattr(wiretracker, "GAP_GRACE", 3600.0)
    steps = _fine()
    path = tmp_path / "gaps.rrd"
    warnings: list[str] = []
    monitor, stream, transport = _monitor(path, on_warning=warnings.append)
    for b in range(0, 10, 2):  # batches 1, 3, 5, 7, 9 of 64 steps lost on the way
        monitor.handle("b1", Steps(RUN, steps[64 * b : 64 * (b + 1)]))
        last = steps[64 * (b + 2) - 1]
        monitor.handle("b1", Ack(RUN, last.seq, last.x, last.y, last.alpha_deg))
        rec = monitor.benches["b1"].recorder
        rec.flush_live()
    monitor.close()
    transport.close()
    stream.disconnect()
    assert rec.missed == 5 * 64
    assert len(warnings) == 1, warnings
    assert "gap: 320 step(s)" in warnings[0]
    assert "#64-#127, #192-#255, #320-#383, #448-#511 and 1 more" in warnings[0]
