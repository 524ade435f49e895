"""`piezoviz review`: json and table, --compare, bad input, truncated and killed recordings."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import rerun as rr
from bench_recording import record_plan
from cli_helpers import run_main
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from plan_helpers import PARABOLA, fig4_plan, table1_plan
from viz_helpers import ENV, PIEZOVIZ, piezoviz

from piezoviz.viz import Recorder, read_recording
from planner import ExplicitCurve
from planner import plan as planner_plan
from transports.protocol import Direction, StepKind

REQUIRED = (
    "events",
    "turns",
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
    return record_plan(tmp_path / "table1.rrd", table1_plan(), PARABOLA, blueprint=True)


@pytest.fixture
def fig4_rrd(tmp_path: Path) -> Path:
    return record_plan(tmp_path / "fig4.rrd", fig4_plan(), PARABOLA)


def test_review_json_has_the_reviewers_keys(table1_rrd: Path) -> None:
    done = run_main("review", str(table1_rrd), "--format", "json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert set(REQUIRED) <= set(out)
    plan = table1_plan()
    assert (out["events"], out["turns"], out["moves"]) == (len(plan), 9, 9)
    assert out["total_rotation_deg"] == pytest.approx(plan.total_rotation_deg)
    assert set(out["final_pose"]) == {"x", "y", "alpha_deg"}
    assert out["properties"]["curve"] == "y = x**2"
    assert out["truncated"] is False
    assert done.stderr == ""


def test_review_table_names_the_run(table1_rrd: Path) -> None:
    done = run_main("review", str(table1_rrd))
    assert done.returncode == 0, done.stderr
    for text in ("events", "turns", "largest ε", "final pose", "y = x**2", "19"):
        assert text in done.stdout


def test_compare_puts_two_recordings_side_by_side(table1_rrd: Path, fig4_rrd: Path) -> None:
    done = run_main("review", str(table1_rrd), "--compare", str(fig4_rrd), "--format", "json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert (
        out["difference"]["events"] == out["second"]["events"] - out["first"]["events"] == 185 - 19
    )
    table = run_main("review", str(table1_rrd), "--compare", str(fig4_rrd))
    assert table.returncode == 0
    assert "difference" in table.stdout
    assert "166" in table.stdout


@pytest.mark.parametrize("content", [None, b"", b"not a recording at all", b"RRF2\x00\x00"])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, content: bytes | None) -> None:
    path = tmp_path / "x.rrd"
    if content is not None:
        path.write_bytes(content)
    done = run_main("review", str(path))
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1
    assert "Traceback" not in done.stderr


def test_a_file_that_is_not_rrd_by_name_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "plan.csv"
    path.write_text("a,b\n")
    done = run_main("review", str(path))
    assert done.returncode == 2
    assert "not a rerun recording" in done.stderr


def test_a_truncated_recording_is_reviewed_as_far_as_it_goes(fig4_rrd: Path) -> None:
    data = fig4_rrd.read_bytes()
    cut = fig4_rrd.with_name("cut.rrd")
    cut.write_bytes(data[: len(data) * 2 // 3])
    done = run_main("review", str(cut), "--format", "json")
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr
    assert "truncated" in done.stderr
    out = json.loads(done.stdout)
    assert out["truncated"] is True
    assert 0 < out["events"] <= 185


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
        rec.flush_live()  # every ack so far sent now, not by the batch thread when it gets a core
        stream.flush()
        print("logging", flush=True)
    time.sleep(0.002)
print("finished", flush=True)
"""


def test_a_recording_cut_before_its_run_began_still_says_what_the_run_was(
    tmp_path: Path,
) -> None:
    """A `run --save` killed while it logs its plan, before any step: the review shows the
    run's properties and says it never began, rather than "no runs"."""
    path = tmp_path / "early.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    recorder = Recorder(stream, actuators=3)
    recorder.log_properties(
        curve="y = sin(x)", actuators=3, alpha_deg=120.0, ds=0.01, direction=1, transport="zenoh"
    )
    stream.flush()
    data = path.read_bytes()  # the file as a kill would leave it: no footer, no steps
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data)
    done = run_main("review", str(cut))
    assert done.returncode == 0, done.stderr
    assert "y = sin(x)" in done.stdout
    assert "the recording ends before the run began" in done.stdout
    assert "no runs" not in done.stdout


@pytest.mark.slow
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
        assert line.strip() == "logging"  # 300 steps acknowledged and flushed to the file
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    done = run_main("review", str(path), "--format", "json")
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr
    out = json.loads(done.stdout)
    assert out["truncated"] is True
    assert 300 <= out["acked"] < 1859
    assert 300 <= out["events"] < 1859
    # export holds the same events, each as planned, with one warning
    parquet = tmp_path / "killed.parquet"
    done = run_main("export", str(path), "-o", str(parquet))
    assert done.returncode == 0, done.stderr
    assert done.stderr.startswith("piezoviz: warning:")
    assert len(done.stderr.splitlines()) == 1
    import pyarrow.parquet as pq

    rows = pq.read_table(parquet).to_pydict()
    assert len(rows["seq"]) == out["events"]
    plan = planner_plan(PARABOLA, alpha_deg=120, ds=0.01)
    assert rows["x"] == pytest.approx(plan.x[rows["seq"]].tolist())
    mcap = run_main("export", str(path), "--format", "mcap", "-o", str(tmp_path / "k.mcap"))
    assert mcap.returncode == 0, mcap.stderr
    assert f"exported {out['events']} events" in mcap.stdout


@settings(
    max_examples=examples(15),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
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
    assert (total["events"], total["turns"], total["moves"]) == (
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
            Step(s, StepKind(1 + s % 2), 1 + s % 3, Direction.CW, 3.0, 0.1, 0.1 * s, 0.0, 120.0)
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
    done = run_main("review", str(path), "--format", "json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    runs = out["runs"]
    assert set(runs) == {"benches/b1", "benches/b2"}
    for key in ("events", "acked", "resent", "turns", "moves"):
        assert out[key] == sum(r[key] for r in runs.values()), key
    assert (out["events"], out["acked"], out["resent"]) == (180, 180, 20)
    b1 = runs["benches/b1"]

    def counts(bench: dict[str, Any]) -> dict[str, tuple[int, int, int]]:
        return {rid: (r["events"], r["acked"], r["resent"]) for rid, r in bench["by_run"].items()}

    assert counts(b1) == {"0x0000000a": (100, 100, 10), "0x0000000b": (50, 50, 10)}
    assert (b1["events"], b1["acked"], b1["resent"]) == (150, 150, 20)
    assert counts(runs["benches/b2"]) == {"0x0000000c": (30, 30, 0)}


def _live_run(path: Path, acks: list[tuple[int, float]], *, prefix: str = "") -> None:
    """Table 1 run live, the board acknowledging ``acks`` (seq, offset of its pose in x)."""
    from transports.messages import Ack

    plan = table1_plan()
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with Recorder.for_plan(stream, plan, curve=PARABOLA, prefix=prefix) as rec:
        rec.start_live(plan)
        for seq, dx in acks:
            rec.observe(Ack(7, seq, plan.x[seq] + dx, plan.y[seq], plan.alpha_deg[seq]))
    stream.disconnect()


def test_a_failed_run_is_summarised_truthfully(tmp_path: Path) -> None:
    path = tmp_path / "failed.rrd"
    _live_run(path, [(0, 0.0), (3, 0.5), (6, 2.5)])  # the board slipped, then went silent
    out = json.loads(run_main("review", str(path), "--format", "json").stdout)
    (run,) = out["runs"][""]["by_run"].values()
    assert (run["events"], run["acked"], run["planned_events"]) == (7, 7, 19)
    assert run["complete"] is False
    assert run["max_position_difference"] == pytest.approx(2.5)
    assert run["final_pose"]["x"] == pytest.approx(table1_plan().x[6] + 2.5)
    assert run["planned_final_pose"]["x"] == pytest.approx(table1_plan().x[6])
    table = run_main("review", str(path)).stdout
    assert "INCOMPLETE" in table
    assert "7 of 19 events acknowledged" in table
    assert "nan" not in table


def test_an_empty_recording_says_no_runs(tmp_path: Path) -> None:
    path = tmp_path / "empty.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    stream.log("note", rr.TextLog("nothing ran"), static=True)
    stream.disconnect()
    done = run_main("review", str(path))
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "no runs"
    out = json.loads(run_main("review", str(path), "--format", "json").stdout)
    assert (out["events"], out["runs"], out["final_pose"], out["final_poses"]) == (0, {}, None, {})


def test_totals_keep_a_final_pose_per_bench_and_a_table_per_run(tmp_path: Path) -> None:
    from bench_recording import Bench, record_runs
    from plan_helpers import QUARTIC, fig5_plan

    path = tmp_path / "two.rrd"
    record_runs(
        path,
        [Bench("demo/table1", table1_plan(), PARABOLA), Bench("demo/fig5", fig5_plan(), QUARTIC)],
    )
    out = json.loads(run_main("review", str(path), "--format", "json").stdout)
    assert out["final_pose"] is None  # two benches: no one pose stands for both
    poses = out["final_poses"]
    assert poses["demo/table1"]["x"] == pytest.approx(table1_plan().final_pose()[0])
    assert poses["demo/fig5"]["x"] == pytest.approx(fig5_plan().final_pose()[0])
    table = run_main("review", str(path)).stdout
    assert "[all benches: 2 benches, 2 runs]" in table
    assert "final pose of demo/table1" in table
    assert "final pose of demo/fig5" in table
    assert table.count("events acknowledged") == 3  # a table per bench's run, and the total


def test_compare_goes_run_by_run_by_name_then_by_plan(tmp_path: Path) -> None:
    from bench_recording import Bench, record_runs
    from plan_helpers import QUARTIC, fig5_plan

    demo = tmp_path / "demo.rrd"
    record_runs(
        demo,
        [Bench("demo/table1", table1_plan(), PARABOLA), Bench("demo/fig5", fig5_plan(), QUARTIC)],
    )
    one = tmp_path / "one.rrd"
    record_runs(one, [Bench("", table1_plan(), PARABOLA, slip=0.05)])
    done = run_main("review", str(one), "--compare", str(demo), "--format", "json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    pairs = out["pairs"]
    matched = [p for p in pairs if p["matched_by"]]
    assert len(matched) == 1
    (pair,) = matched
    assert pair["matched_by"] == "plan"
    assert pair["first"].startswith("run/0x")
    assert pair["second"].startswith("demo/table1/0x")
    assert pair["difference"]["events"] == 0  # the same plan: Table 1 against Table 1
    assert pair["difference"]["max_position_difference"] < 0  # the slipping board was off
    assert [p["second"].split("/0x")[0] for p in pairs if not p["matched_by"]] == ["demo/fig5"]
    table = run_main("review", str(one), "--compare", str(demo)).stdout
    assert "(matched by plan)" in table
    assert "(no counterpart)" in table


def test_a_failed_runs_own_summary_has_no_nan_and_the_planned_pose_it_reached() -> None:
    """The planner's summary of a run whose board went silent after step 6, 2.5 off in x."""
    import threading

    from piezoviz.flow import FlowControl
    from piezoviz.runresult import BenchError
    from piezoviz.streaming import stream_plan
    from transports.loopback import LoopbackTransport
    from transports.messages import Ack, Heartbeat, Steps
    from transports.protocol import Role, Status

    plan = table1_plan()
    stop = threading.Event()

    def board(wire: LoopbackTransport) -> None:
        while not stop.is_set():
            msg = wire.recv(0.05)
            if isinstance(msg, Steps) and msg.steps:
                top = min(msg.steps[-1].seq, 6)
                wire.send(Ack(msg.run, top, plan.x[top] + 2.5, plan.y[top], plan.alpha_deg[top]))
            wire.send(Heartbeat(Role.BOARD, Status.IDLE, 0, -1))

    with (
        LoopbackTransport("f", "planner", channel="failed-run") as planner,
        LoopbackTransport("f", "board", channel="failed-run") as wire,
    ):
        thread = threading.Thread(target=board, args=(wire,), daemon=True)
        thread.start()
        try:
            with pytest.raises(BenchError) as caught:
                stream_plan(
                    plan, planner, FlowControl(ack_timeout=0.1, resend_limit=2, board_timeout=5.0)
                )
        finally:
            stop.set()
            thread.join(5.0)
    result = caught.value.result
    assert result is not None
    text = result.summary()
    assert "nan" not in text
    assert "7/19 events acknowledged" in text
    assert "after step 6 (the last acknowledged)" in text
    assert result.planned_pose == pytest.approx((plan.x[6], plan.y[6], plan.alpha_deg[6]))
    assert result.max_position_error == pytest.approx(2.5)
    assert result.steps_per_s > 0


def test_run_save_records_the_planners_resends(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A batch lost on the way to the board: the planner resends, and its recording says how
    many (it said 0: only the demo handed the count over)."""
    import re
    from collections.abc import Iterator
    from contextlib import contextmanager

    from transport_helpers import Dropping

    import piezoviz.commands.run as run_command
    from piezoviz.cli import main
    from piezoviz.wiring import internal_pair as real_pair
    from transports.base import Transport
    from transports.messages import Message, Steps

    batches = iter(range(1_000_000))

    def third_batch(_: int, msg: Message) -> bool:
        return isinstance(msg, Steps) and bool(msg.steps) and next(batches) == 2

    @contextmanager
    def lossy_pair(*args: Any) -> Iterator[tuple[Transport, Transport]]:
        with real_pair(*args) as (planner, board):
            yield Dropping(planner, third_batch), board

    monkeypatch.setattr(run_command, "internal_pair", lossy_pair)
    monkeypatch.setenv("CI", "1")
    path = tmp_path / "lossy.rrd"
    code = main(["run", "--batch", "3", "--ack-timeout", "0.2", "--save", str(path)])
    out = capsys.readouterr().out
    assert code == 0, out
    found = re.search(r"\((\d+) steps sent again in (\d+) go-backs?\)", out)
    assert found, out
    resent = int(found.group(1))
    assert resent > 0
    summary = read_recording(path)
    assert summary.total()["resent"] == resent
    (run,) = summary.runs
    assert (run.resent, run.acked, run.events) == (resent, 19, 19)
    # ... and which events: each step sent again, once per time (the export's column).
    from piezoviz.viz.tables import events_table, read_events

    table = events_table(read_events(path))
    per_event = table.column("resent").to_pylist()
    assert None not in per_event
    assert sum(per_event) == resent
    again = [seq for seq, n in zip(table.column("seq").to_pylist(), per_event, strict=True) if n]
    assert again
    assert min(again) >= 6  # the third batch of 3 (steps 6..8) and what followed it


def _shared(review: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the one run's figures, its bench's properties but where it was recorded)."""
    (bench,) = review["runs"].values()
    (run,) = bench["by_run"].values()
    where = ("prefix", "piezoviz_version")
    return run, {k: v for k, v in bench["properties"].items() if k not in where}


@pytest.mark.slow
def test_a_monitors_recording_reviews_as_the_runs_own(tmp_path: Path) -> None:
    """The planner announces its run (curve, α, Δs, c, D, fingerprint, events): a monitor
    plans it again and records what the run's own --save records, planned ε included."""
    from viz_helpers import monitored_router

    monitored, own = tmp_path / "monitor.rrd", tmp_path / "own.rrd"
    with monitored_router(monitored) as (client, monitor):
        done = piezoviz(
            "run", "--bench", "lab1", "--curve", "1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5",
            "--x0", "-4", "--x-end", "3", "--alpha", "30", "--save", str(own), *client,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        monitor.terminate()
        monitor.communicate(timeout=30)
        assert monitor.returncode == 0
    ra, pa = _shared(json.loads(run_main("review", str(own), "--format", "json").stdout))
    rb, pb = _shared(json.loads(run_main("review", str(monitored), "--format", "json").stdout))
    assert pa == pb
    assert pa["events"] == len(planner_plan(
        ExplicitCurve("1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5", x0=-4, x_end=3),
        alpha_deg=30, ds=1, actuators=3, direction=1,
    ))  # fmt: skip
    assert rb["max_error"] is not None  # ε, which the wire does not carry
    for key in ("run", "events", "turns", "moves", "total_rotation_deg", "max_error", "rms_error",
                "acked", "resent", "final_pose", "planned_final_pose", "planned_events",
                "complete", "max_position_difference", "max_heading_difference_deg"):  # fmt: skip
        assert ra[key] == rb[key], key
    for key in ("max_tracking_error", "rms_tracking_error"):
        assert ra[key] == pytest.approx(rb[key], abs=1e-9), key


@pytest.mark.slow
def test_review_parquet_and_analysis_report_one_tracking_error(tmp_path: Path) -> None:
    """Review's RMS tracking error was 0.0607258 and the Parquet's 0.05967 for one run (review
    counted a telemetry and an ack of one step twice), the Parquet's column was filled in 30
    of 1,859 rows and `examples/analysis.py` then said "30 events" (and named the run with an
    empty bench): one figure, over the events the board reported on, and every event's row."""
    import math
    import re

    import pyarrow.parquet as pq

    rrd, parquet = tmp_path / "r.rrd", tmp_path / "r.parquet"
    done = piezoviz(
        "run", "--transport", "loopback", "--ds", "0.01", "--noise", "0.01", "--seed", "3",
        "--save", str(rrd),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    review = json.loads(run_main("review", str(rrd), "--format", "json").stdout)
    assert run_main("export", str(rrd), "-o", str(parquet)).returncode == 0
    rows = pq.read_table(parquet).to_pydict()
    n = len(planner_plan(PARABOLA, alpha_deg=120, ds=0.01))
    assert len(rows["seq"]) == review["events"] == n == 1859
    measured = [e for e in rows["tracking_error"] if e is not None]
    reported = [x for x in rows["measured_x"] if x is not None]
    assert review["measured_events"] == len(measured) == len(reported) > 0
    rms = math.sqrt(sum(e * e for e in measured) / len(measured))
    assert review["rms_tracking_error"] == pytest.approx(rms, rel=1e-12)
    assert review["max_tracking_error"] == max(measured)
    from viz_helpers import run_example

    analysis = run_example("analysis.py", str(parquet), "--plot", str(tmp_path / "t.png"))
    assert analysis.returncode == 0, analysis.stderr
    found = re.search(
        r"^run/0x\w+: (\d+) events, (\d+) measured, largest tracking error (\S+), RMS (\S+)$",
        analysis.stdout,
        re.M,
    )
    assert found, analysis.stdout
    assert (int(found.group(1)), int(found.group(2))) == (n, len(measured))
    assert float(found.group(4)) == pytest.approx(rms, rel=1e-3)


def test_a_plan_recorded_without_a_board_is_not_called_incomplete(table1_rrd: Path) -> None:
    """`examples/record_and_review.py`'s plan, recorded with no board, ended its review with
    "INCOMPLETE 0x00000000 — 0 of 19 events acknowledged"."""
    table = run_main("review", str(table1_rrd)).stdout
    assert "INCOMPLETE" not in table
    assert "PLAN ONLY" in table
    assert "a plan of 19 events recorded without a board" in table
    out = json.loads(run_main("review", str(table1_rrd), "--format", "json").stdout)
    (run,) = out["runs"][""]["by_run"].values()
    assert (run["planned_only"], run["complete"], run["events"]) == (True, None, 19)


@pytest.mark.slow
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_a_damaged_recording_is_the_users_file_in_one_line(seed: int) -> None:
    """20 flipped bytes: review named a temporary file of its own (``piezoviz-review-….rrd``)
    and printed a Rust error trace of several hundred characters.  Review and export read it
    as far as it goes (one warning) or refuse it (one line), naming the user's file."""
    import random
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = record_plan(Path(tmp) / "fig4.rrd", fig4_plan(), PARABOLA)
        data = bytearray(path.read_bytes())
        rng = random.Random(seed)
        for i in rng.sample(range(12, len(data)), 20):
            data[i] ^= 0xFF
        damaged = Path(tmp) / "damaged.rrd"
        damaged.write_bytes(bytes(data))
        scratch = Path(tmp) / "scratch"  # the processes' temporary directory: ours to look in
        scratch.mkdir()
        for args in (["review"], ["export", "-o", str(Path(tmp) / "out.parquet")]):
            done = subprocess.run(
                [*PIEZOVIZ, args[0], str(damaged), *args[1:]],
                capture_output=True,
                text=True,
                timeout=120,
                env=dict(ENV, TMPDIR=str(scratch)),
                check=False,
            )
            assert done.returncode in (0, 2), done.stderr
            assert "Traceback" not in done.stderr
            lines = done.stderr.strip().splitlines()
            assert len(lines) <= 1, done.stderr
            if lines:  # a warning (read as far as it goes) or a refusal: of the user's file
                assert str(damaged) in lines[0]
                assert "piezoviz-" not in lines[0].replace(str(damaged), "")
                assert len(lines[0]) < 400, lines[0]
        assert list(scratch.iterdir()) == []  # a copy of the whole frames, if made, is gone


def test_compare_a_b_puts_a_first(table1_rrd: Path, fig4_rrd: Path) -> None:
    """`review --compare A B` printed B as "first"."""
    for args in (
        ["--compare", str(table1_rrd), str(fig4_rrd)],
        [str(table1_rrd), "--compare", str(fig4_rrd)],
    ):
        done = run_main("review", *args)
        assert done.returncode == 0, done.stderr
        first, second = done.stdout.splitlines()[:2]
        assert (first, second) == (f"first  {table1_rrd}", f"second {fig4_rrd}")
    done = run_main("review", "--compare", str(table1_rrd))
    assert done.returncode == 2
    assert "compares two recordings" in done.stderr


@pytest.mark.slow
@settings(
    max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(fraction=st.floats(0.02, 0.999))
def test_a_recording_cut_anywhere_reviews_to_its_last_whole_chunk_with_one_warning(
    fig4_rrd: Path, fraction: float
) -> None:
    import tempfile

    data = fig4_rrd.read_bytes()
    with tempfile.TemporaryDirectory() as tmp:
        cut = Path(tmp) / "cut.rrd"
        cut.write_bytes(data[: max(13, int(len(data) * fraction))])
        done = run_main("review", str(cut), "--format", "json")
    assert done.returncode == 0, done.stderr
    (line,) = done.stderr.splitlines()
    assert line.startswith(f"piezoviz: warning: {cut}: the recording ")
    out = json.loads(done.stdout)
    assert out["truncated"] is True
    assert 0 <= out["events"] <= len(fig4_plan())


@pytest.mark.slow
def test_an_event_logged_again_is_one_row_the_last_within_the_window(tmp_path: Path) -> None:
    """A monitor logs the wire's steps (no ε), then the same steps from the run's plan once it
    knows it: one row each, the last logged, when they are near; logged again further back
    than the reader's window, the first is kept, and the warning says how many."""
    import numpy as np
    import pyarrow.parquet as pq

    from piezoviz.viz import scene
    from piezoviz.viz.columns import any_columns, seq_time
    from piezoviz.viz.eventstream import WINDOW_ROWS

    n = WINDOW_ROWS + 8_000
    path = tmp_path / "again.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))

    def log(seq: np.ndarray[Any, Any], error: float) -> None:
        k = len(seq)
        stream.send_columns(
            scene.STEPS_RECORD,
            seq_time(seq, seq * 0.01),
            any_columns(
                run=np.full(k, 9, dtype=np.int64),
                kind=np.full(k, 2, dtype=np.int64),
                actuator=np.ones(k, dtype=np.int64),
                direction=np.zeros(k, dtype=np.int64),
                theta_deg=np.zeros(k),
                ds=np.full(k, 0.01),
                x=seq * 0.01,
                y=np.zeros(k),
                alpha_deg=np.zeros(k),
                error=np.full(k, error),
            ),
        )

    for start in range(0, n, 4_000):
        log(np.arange(start, min(start + 4_000, n)), np.nan)
    log(np.arange(n - 10, n), 0.25)  # near: replaces the rows logged just before
    log(np.arange(0, 10), 0.5)  # far: the first logging was handed on long ago
    stream.disconnect()
    done = piezoviz("review", str(path), "--format", "json")
    assert done.returncode == 0, done.stderr
    assert "10 event row(s) logged again more than" in done.stderr
    out = json.loads(done.stdout)
    assert out["events"] == n
    assert out["max_error"] == 0.25
    parquet = tmp_path / "again.parquet"
    exported = piezoviz("export", str(path), "-o", str(parquet))
    assert exported.returncode == 0, exported.stderr
    assert "logged again" in exported.stderr
    rows = pq.read_table(parquet).to_pydict()
    assert sorted(rows["seq"]) == list(range(n))
    error = dict(zip(rows["seq"], rows["error"], strict=True))
    assert [error[s] for s in range(n - 10, n)] == [0.25] * 10
    assert all(math.isnan(error[s]) for s in range(10))
