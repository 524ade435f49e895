"""The recorder: a plan logged columnar, a live run logged in micro-batches, read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from plan_helpers import PARABOLA, table1_plan
from rerun.chunk import RrdReader
from viz_helpers import column, read_columns, static_entities

from piezoviz.viz import Recorder, default_blueprint, read_recording
from piezoviz.viz.scene import signed_theta
from planner.events import Plan
from transports.messages import Ack, Reject, Step, Steps, Telemetry
from transports.protocol import Direction, RejectCode, Status, StepKind


def _record(path: Path, plan: Plan, *, prefix: str = "") -> None:
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path), default_blueprint=default_blueprint([prefix]))
    with Recorder.for_plan(stream, plan, curve=PARABOLA, prefix=prefix, transport="none") as rec:
        rec.log_plan(plan)
    stream.disconnect()


def test_a_recorded_plan_has_one_row_per_event_per_entity(tmp_path: Path) -> None:
    plan = table1_plan()
    path = tmp_path / "t1.rrd"
    _record(path, plan)
    cols = read_columns(path)
    n, rotations, moves = len(plan), plan.rotations, plan.moves
    assert len(column(cols, "/data/steps", "step")) == n
    assert len(column(cols, "/metrics/alpha_deg", "step")) == n
    assert len(column(cols, "/metrics/theta_deg", "step")) == rotations
    assert len(column(cols, "/metrics/error", "step")) == moves
    assert len(column(cols, "/world/plan/points", "step")) == moves + 1  # + the start
    for entity in ("/world/robot", "/world/robot/axes", "/log/events"):
        assert len(column(cols, entity, "step")) == n
    assert {"/world/curve", "/world/robot/ring", "/world/robot/cylinders"} <= static_entities(path)


def test_recorded_theta_and_epsilon_equal_the_planners(tmp_path: Path) -> None:
    plan = table1_plan()
    path = tmp_path / "t1.rrd"
    _record(path, plan)
    cols = read_columns(path)
    rot, mv = plan.kind == StepKind.ROTATE, plan.kind == StepKind.MOVE
    theta = column(cols, "/metrics/theta_deg", "Scalars:scalars")
    assert theta == pytest.approx(signed_theta(plan.theta_deg, plan.direction)[rot], abs=0)
    assert column(cols, "/metrics/error", "Scalars:scalars") == pytest.approx(plan.error[mv], abs=0)
    assert column(cols, "/data/steps", "theta_deg") == pytest.approx(plan.theta_deg, abs=0)
    # Table 1's only clockwise turn is its row 12 (seq 11): the only negative θ.
    assert np.flatnonzero(theta < 0).tolist() == [int(np.flatnonzero(np.flatnonzero(rot) == 11)[0])]


def test_blueprint_and_properties_are_in_the_recording(tmp_path: Path) -> None:
    plan = table1_plan()
    path = tmp_path / "t1.rrd"
    _record(path, plan, prefix="demo/table1")
    reader = RrdReader(path)
    assert reader.blueprints(), "no blueprint stored"
    summary = read_recording(path)
    props = summary.benches[0].properties
    assert props["curve"] == "y = x**2"
    assert (props["c"], props["alpha_deg"], props["ds"], props["D"]) == (3, 120.0, 1.0, 1)
    assert props["transport"] == "none"
    assert props["piezoviz_version"]
    assert summary.benches[0].prefix == "demo/table1"


def test_review_of_a_recorded_plan_equals_the_plan(tmp_path: Path) -> None:
    plan = table1_plan()
    path = tmp_path / "t1.rrd"
    _record(path, plan)
    total = read_recording(path).total()
    assert (total["events"], total["turns"], total["moves"]) == (19, 9, 9)
    assert total["total_rotation_deg"] == pytest.approx(plan.total_rotation_deg)
    assert total["max_error"] == pytest.approx(plan.max_error)
    x, y, alpha = plan.final_pose()
    assert total["final_pose"] == pytest.approx({"x": x, "y": y, "alpha_deg": alpha})
    assert total["acked"] == 0
    assert total["max_tracking_error"] is None


def _board_messages(plan: Plan, run: int, offset: float) -> list[Ack | Telemetry]:
    """What a board with a constant lateral offset would report: an ack and telemetry per step."""
    out: list[Ack | Telemetry] = []
    for e in plan:
        out.append(Ack(run, e.seq, e.x, e.y + offset, e.alpha_deg))
        sector = -1 if e.kind == "rotate" else (e.actuator if e.kind == "move" else 0)
        out.append(
            Telemetry(
                run,
                e.seq,
                0.1 * e.seq,
                e.x,
                e.y + offset,
                e.alpha_deg,
                sector,
                [100.0, 0.0, 0.0],
                Status.MOVING,
            )
        )
    return out


def test_a_live_run_logs_acks_the_measured_path_and_the_tracking_error(tmp_path: Path) -> None:
    plan = table1_plan()
    path = tmp_path / "live.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with Recorder.for_plan(stream, plan, curve=PARABOLA, transport="loopback") as rec:
        rec.start_live(plan)
        for msg in _board_messages(plan, run=7, offset=0.0):
            rec.observe(msg)
        rec.observe(Reject(7, 3, RejectCode.GAP, "expected 2"))
        rec.note("board offline", "WARN")
    stream.disconnect()
    cols = read_columns(path)
    n = len(plan)
    assert len(column(cols, "/metrics/acks", "step")) == n
    assert column(cols, "/metrics/acks", "Scalars:scalars")[-1] == n
    assert len(column(cols, "/metrics/tracking_error", "step")) == 2 * n  # acks + telemetry
    assert len(column(cols, "/metrics/voltage", "step")) == n
    # One entity, a series per sector: each row holds every sector's amplitude, in order.
    volts = np.concatenate(cols["/metrics/voltage"]["Scalars:scalars"]).reshape(n, 3)
    assert (volts == [100.0, 0.0, 0.0]).all()
    assert len(column(cols, "/data/steps", "step")) == n
    summary = read_recording(path).total()
    assert summary["acked"] == n
    assert summary["events"] == n
    assert summary["max_tracking_error"] < 1e-6  # an ideal board stays on the curve
    bench = read_recording(path).benches[0]
    assert bench.rows["log/events"] == n + 2  # one line per step, the reject, the note


def test_tracking_error_is_the_boards_distance_from_the_curve(tmp_path: Path) -> None:
    plan = table1_plan()
    path = tmp_path / "off.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with Recorder.for_plan(stream, plan, curve=PARABOLA) as rec:
        rec.start_live(plan)
        # The start pose (0, -0.5) is 0.5 below the parabola's vertex region (y = x² ≥ 0).
        rec.observe(Ack(1, 0, 0.0, -0.5, 0.0))
    stream.disconnect()
    assert read_recording(path).total()["max_tracking_error"] == pytest.approx(0.5, abs=1e-6)


def test_wire_steps_without_a_plan_are_logged_and_resends_counted(tmp_path: Path) -> None:
    plan = table1_plan()
    steps = [
        Step(
            e.seq,
            StepKind(plan.kind[e.seq]),
            e.actuator,
            Direction(plan.direction[e.seq]),
            e.theta_deg,
            e.ds,
            e.x,
            e.y,
            e.alpha_deg,
        )
        for e in plan
    ]
    path = tmp_path / "wire.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with Recorder(stream, prefix="benches/b1") as rec:
        rec.start_live(None)
        rec.observe(Steps(5, steps[:10]))
        rec.flush_live()
        rec.observe(Steps(5, steps[6:]))  # 4 steps sent again
    stream.disconnect()
    run = read_recording(path).runs[0]
    assert run.prefix == "benches/b1"
    assert (run.events, run.turns, run.resent) == (len(plan), plan.rotations, 4)
    assert run.total_rotation_deg == pytest.approx(plan.total_rotation_deg)
    assert run.max_error is None  # ε does not travel on the wire


def test_a_recorded_plans_bench_time_is_the_boards_own_time_model() -> None:
    """One time model: the recorder's bench time of a plan is what a default board takes
    for each step (its physics), summed."""
    from piezoviz.board import BoardConfig
    from piezoviz.flow import plan_steps
    from piezoviz.pace import step_duration_s
    from piezoviz.viz import Recorder
    from planner import ExplicitCurve, plan

    p = plan(ExplicitCurve("x**2", x0=-1, x_end=1), alpha_deg=120, ds=0.05)
    config = BoardConfig()
    board = np.cumsum(
        [
            step_duration_s(s, config.angular_speed_dps, config.linear_speed_mm_s)
            for s in plan_steps(p)
        ]
    )
    recorder = Recorder(rr.RecordingStream("piezoviz-test"))
    assert recorder._times(p) == pytest.approx(board, rel=1e-12, abs=1e-15)
