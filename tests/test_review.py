"""`piezoviz review`: json and table, --compare, bad input, truncated and killed recordings."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import rerun as rr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from viz_helpers import ENV, PARABOLA, fig4_plan, piezoviz, table1_plan

from piezoviz.viz import Recorder, default_blueprint, read_recording
from planner import ExplicitCurve
from planner import plan as planner_plan

REQUIRED = (
    "steps",
    "rotations",
    "moves",
    "total_rotation_deg",
    "max_error",
    "max_tracking_error",
    "acked",
    "resent",
    "final_pose",
)


@pytest.fixture
def table1_rrd(tmp_path: Path) -> Path:
    path = tmp_path / "table1.rrd"
    plan = table1_plan()
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path), default_blueprint=default_blueprint())
    with Recorder.for_plan(stream, plan, curve=PARABOLA) as rec:
        rec.log_plan(plan)
    stream.disconnect()
    return path


@pytest.fixture
def fig4_rrd(tmp_path: Path) -> Path:
    path = tmp_path / "fig4.rrd"
    plan = fig4_plan()
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with Recorder.for_plan(stream, plan, curve=PARABOLA) as rec:
        rec.log_plan(plan)
    stream.disconnect()
    return path


def test_review_json_has_the_reviewers_keys(table1_rrd: Path) -> None:
    done = piezoviz("review", str(table1_rrd), "--format", "json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert set(REQUIRED) <= set(out)
    plan = table1_plan()
    assert (out["steps"], out["rotations"], out["moves"]) == (len(plan), 9, 9)
    assert out["total_rotation_deg"] == pytest.approx(plan.total_rotation_deg)
    assert set(out["final_pose"]) == {"x", "y", "alpha_deg"}
    assert out["properties"]["curve"] == "y = x**2"
    assert out["truncated"] is False
    assert done.stderr == ""


def test_review_table_names_the_run(table1_rrd: Path) -> None:
    done = piezoviz("review", str(table1_rrd))
    assert done.returncode == 0, done.stderr
    for text in ("steps", "turns", "largest ε", "final pose", "y = x**2", "19"):
        assert text in done.stdout


def test_compare_puts_two_recordings_side_by_side(table1_rrd: Path, fig4_rrd: Path) -> None:
    done = piezoviz("review", str(table1_rrd), "--compare", str(fig4_rrd), "--format", "json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["difference"]["steps"] == out["second"]["steps"] - out["first"]["steps"] == 185 - 19
    table = piezoviz("review", str(table1_rrd), "--compare", str(fig4_rrd))
    assert table.returncode == 0
    assert "difference" in table.stdout
    assert "166" in table.stdout


@pytest.mark.parametrize("content", [None, b"", b"not a recording at all", b"RRF2\x00\x00"])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, content: bytes | None) -> None:
    path = tmp_path / "x.rrd"
    if content is not None:
        path.write_bytes(content)
    done = piezoviz("review", str(path))
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1
    assert "Traceback" not in done.stderr


def test_a_file_that_is_not_rrd_by_name_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "plan.csv"
    path.write_text("a,b\n")
    done = piezoviz("review", str(path))
    assert done.returncode == 2
    assert "not a rerun recording" in done.stderr


def test_a_truncated_recording_is_reviewed_as_far_as_it_goes(fig4_rrd: Path) -> None:
    data = fig4_rrd.read_bytes()
    cut = fig4_rrd.with_name("cut.rrd")
    cut.write_bytes(data[: len(data) * 2 // 3])
    done = piezoviz("review", str(cut), "--format", "json")
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr
    assert "truncated" in done.stderr
    out = json.loads(done.stdout)
    assert out["truncated"] is True
    assert 0 < out["steps"] <= 185


# A recording process: logs Fig. 4's plan live, one ack at a time, as a bench would.
_RECORDER = """
import sys, time
import rerun as rr
from planner import ExplicitCurve, plan
from piezoviz.viz import Recorder
from transports.messages import Ack
p = plan(ExplicitCurve("x**2", x0=-2, x_end=2), alpha_deg=120, ds=0.01)
stream = rr.RecordingStream("piezoviz-test")
stream.save(sys.argv[1])
rec = Recorder.for_plan(stream, p, interval=0.02)
rec.start_live(p)
for e in p:
    rec.observe(Ack(1, e.seq, e.x, e.y, e.alpha_deg))
    if e.seq == 300:
        time.sleep(0.5)
        stream.flush()
        print("logging", flush=True)
    time.sleep(0.002)
print("finished", flush=True)
"""


def test_a_recording_killed_mid_run_is_still_reviewed(tmp_path: Path) -> None:
    path = tmp_path / "killed.rrd"
    proc = subprocess.Popen(
        [sys.executable, "-c", _RECORDER, str(path)],
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # blocks until the process is well into the run
        assert line.strip() == "logging"
        time.sleep(0.3)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    done = piezoviz("review", str(path), "--format", "json")
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr
    out = json.loads(done.stdout)
    assert out["truncated"] is True
    assert 300 <= out["acked"] < 1859
    assert 300 <= out["steps"] < 1859


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    alpha=st.floats(0, 359.9),
    ds=st.floats(0.05, 1.5),
    direction=st.sampled_from([1, -1]),
)
def test_review_reads_back_what_was_planned(
    tmp_path: Path, alpha: float, ds: float, direction: int
) -> None:
    curve = PARABOLA if direction == 1 else ExplicitCurve("x**2", x0=2, x_end=-2)
    plan = planner_plan(curve, alpha_deg=alpha, ds=ds, actuators=3, direction=direction)
    path = tmp_path / f"p{abs(hash((alpha, ds, direction)))}.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with Recorder.for_plan(stream, plan, curve=curve) as rec:
        rec.log_plan(plan)
    stream.disconnect()
    total = read_recording(path).total()
    assert (total["steps"], total["rotations"], total["moves"]) == (
        len(plan),
        plan.rotations,
        plan.moves,
    )
    assert total["total_rotation_deg"] == pytest.approx(plan.total_rotation_deg, rel=1e-12)
    assert total["max_error"] == plan.max_error
    x, y, a = plan.final_pose()
    assert total["final_pose"] == {"x": x, "y": y, "alpha_deg": a}


def _wire_run(monitor: Any, bench: str, run: int, n: int, resend_from: int | None) -> None:
    """One run of ``n`` steps in 10-step batches, each acknowledged; the batch at
    ``resend_from`` is sent twice (its steps count as resent)."""
    from transports.messages import Ack, Step, Steps

    for first in range(0, n, 10):
        steps = [
            Step(s, 1 + s % 2, 1 + s % 3, 1, 3.0, 0.1, 0.1 * s, 0.0, 120.0)
            for s in range(first, min(first + 10, n))
        ]
        for _ in range(2 if first == resend_from else 1):
            monitor.handle(bench, Steps(run, steps), now=0.0)
        last = steps[-1].seq
        monitor.handle(bench, Ack(run, last, 0.1 * last, 0.0, 120.0), now=0.0)


def test_json_totals_add_up_over_runs_and_benches(tmp_path: Path) -> None:
    """Two runs on one bench, one on another: every top-level figure is the sum over
    ``runs`` (the benches), and each bench's the sum over its runs (``by_run``)."""
    from piezoviz.viz.monitor import Monitor
    from transports.loopback import LoopbackTransport

    path = tmp_path / "two-runs.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with LoopbackTransport("x", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=3600.0)
        _wire_run(monitor, "b1", 0xA, 100, resend_from=30)  # 10 steps resent
        _wire_run(monitor, "b1", 0xB, 50, resend_from=0)  # the next run, smaller: 10 resent
        _wire_run(monitor, "b2", 0xC, 30, resend_from=None)
        monitor.close()
    stream.disconnect()
    done = piezoviz("review", str(path), "--format", "json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    runs = out["runs"]
    assert set(runs) == {"benches/b1", "benches/b2"}
    for key in ("steps", "acked", "resent", "rotations", "moves"):
        assert out[key] == sum(r[key] for r in runs.values()), key
    assert (out["steps"], out["acked"], out["resent"]) == (180, 180, 20)
    b1 = runs["benches/b1"]
    assert b1["by_run"] == {
        "0x0000000a": {"steps": 100, "acked": 100, "resent": 10},
        "0x0000000b": {"steps": 50, "acked": 50, "resent": 10},
    }
    assert (b1["steps"], b1["acked"], b1["resent"]) == (150, 150, 20)
    assert runs["benches/b2"]["by_run"] == {"0x0000000c": {"steps": 30, "acked": 30, "resent": 0}}
