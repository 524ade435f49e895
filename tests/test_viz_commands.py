"""`piezoviz demo` and `monitor` to .rrd files, read back with review and rerun's reader."""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_helpers import run_main
from plan_helpers import fig4_plan, fig5_plan, table1_plan
from process_helpers import (
    STARTUP_S,
    Proc,
    held,
    release,
    spawn,
    state_last_seq,
    wait_until,
)
from rerun.chunk import RrdReader
from viz_helpers import ENV, PIEZOVIZ, column, monitored_router, piezoviz, read_columns

from piezoviz.errors import UsageError
from piezoviz.ports import free_port
from piezoviz.streaming import stream_plan
from piezoviz.viz.runlog import run_recording
from piezoviz.viz.scene import signed_theta
from piezoviz.viz.summary import read_recording
from planner.events import StepKind

#: The tests that share the module's recording of the demo run on one worker (the others,
#: each a few processes and their waits, spread over the workers).
SHARES_THE_DEMO = pytest.mark.xdist_group("viz_commands")


@pytest.fixture(scope="module")
def demo_rrd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("demo") / "demo.rrd"
    done = piezoviz("demo", "--save", str(path), "--no-progress")
    assert done.returncode == 0, done.stderr
    assert f"rerun {path}" in done.stdout
    return path


__all__ = ["spawn"]  # the fixture: processes killed when a test ends
#: What a monitor imports once it runs.
MONITOR = ("piezoviz.commands.monitor", "piezoviz.viz.monitor", "rerun", "transports.zenoh")


@SHARES_THE_DEMO
@pytest.mark.slow
def test_demo_records_every_scenario_with_the_planners_numbers(demo_rrd: Path) -> None:
    done = run_main("review", str(demo_rrd), "--format", "json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["blueprint"] is True
    plans = {"demo/table1": table1_plan(), "demo/fig4": fig4_plan(), "demo/fig5": fig5_plan()}
    assert list(out["runs"]) == list(plans)
    for prefix, plan in plans.items():
        run = out["runs"][prefix]
        assert (run["events"], run["turns"], run["moves"]) == (
            len(plan),
            plan.rotations,
            plan.moves,
        )
        assert run["acked"] == len(plan)
        assert run["max_error"] == pytest.approx(plan.max_error, abs=0)
        assert run["total_rotation_deg"] == pytest.approx(plan.total_rotation_deg)
        assert run["max_tracking_error"] < 1e-5  # the ideal board stays on the curve
        assert run["properties"]["transport"] == "zenoh"
        assert plan.meta is not None
        assert run["properties"]["ds"] == plan.meta["ds"]
        # Every step's lit sector drawn once, every turn and move plotted once, and the
        # robot at every pose the board reported (live: the measured pose, not the plan's).
        assert run["rows"]["world/robot/axes"] == len(plan)
        assert run["rows"]["world/robot"] == run["rows"]["data/board"]
        assert run["rows"]["metrics/theta_deg"] == plan.rotations
        assert run["rows"]["metrics/error"] == plan.moves
        assert run["rows"]["data/board"] >= len(plan)  # an ack per step (and telemetry)
    assert out["events"] == sum(len(p) for p in plans.values())


@SHARES_THE_DEMO
@pytest.mark.slow
def test_demo_theta_and_epsilon_read_back_with_rerun_equal_the_planners(demo_rrd: Path) -> None:
    cols = read_columns(demo_rrd)
    for name, plan in (("table1", table1_plan()), ("fig5", fig5_plan())):
        rot, mv = plan.kind == StepKind.ROTATE, plan.kind == StepKind.MOVE
        theta = column(cols, f"/demo/{name}/metrics/theta_deg", "Scalars:scalars")
        assert np.array_equal(theta, signed_theta(plan.theta_deg, plan.direction)[rot])
        eps = column(cols, f"/demo/{name}/metrics/error", "Scalars:scalars")
        assert np.array_equal(eps, plan.error[mv])
    assert RrdReader(demo_rrd).blueprints()


def test_the_demo_batches_at_the_period_of_its_sinks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A file alone batches at a file's period (few chunks in its index), not a viewer's."""
    from piezoviz.cli import main
    from piezoviz.viz.recorder import Recorder, live_interval

    periods: list[float] = []
    init = Recorder.__init__

    def spy(self: Recorder, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        periods.append(self.interval)

    monkeypatch.setattr(Recorder, "__init__", spy)
    monkeypatch.setattr(
        "tqdm.tqdm.monitor_interval", 0
    )  # no thread of tqdm's in the test's process
    out = tmp_path / "demo.rrd"
    assert main(["demo", "--save", str(out), "--scenario", "table1", "--no-progress"]) == 0
    assert periods == [live_interval(viewer=False)]


@pytest.mark.slow
def test_demo_writes_piezo_demo_rrd_by_default(tmp_path: Path) -> None:
    done = subprocess.run(
        [*PIEZOVIZ, "demo", "--scenario", "table1", "--no-progress"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "piezo-demo.rrd").stat().st_size > 0
    assert "rerun piezo-demo.rrd" in done.stdout


@pytest.mark.slow
def test_spawn_without_a_display_says_what_to_do_instead(tmp_path: Path) -> None:
    env = {k: v for k, v in ENV.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run(
        [*PIEZOVIZ, "demo", "--spawn", "--no-progress"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        check=False,
    )
    assert done.returncode == 2
    assert "display" in done.stderr
    assert "--save" in done.stderr
    assert "--serve-web" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def _demo(client: list[str], bench: str, scenario: str, tmp_path: Path) -> None:
    done = piezoviz(
        "demo", "--scenario", scenario, "--bench", bench, "--no-progress",
        "--save", str(tmp_path / f"{bench}.rrd"), *client,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr


@pytest.mark.slow
def test_monitor_records_a_bench_that_comes_and_goes(tmp_path: Path) -> None:
    path = tmp_path / "monitor.rrd"
    with monitored_router(path) as (client, monitor):
        for bench, scenario in (("benchA", "table1"), ("benchB", "fig5"), ("benchA", "table1")):
            _demo(client, bench, scenario, tmp_path)
        monitor.terminate()  # SIGTERM: a clean stop, footer written
        out, err = monitor.communicate(timeout=30)
        assert monitor.returncode == 0, err
        assert "benchA, benchB" in out
        n, m = len(table1_plan()), len(fig5_plan())
        assert f"bench benchA: 2 run(s), {2 * n} steps and {2 * n} acks recorded" in out
        assert f"bench benchB: 1 run(s), {m} steps and {m} acks recorded" in out
    done = run_main("review", str(path), "--format", "json")
    assert done.returncode == 0, done.stderr
    runs = json.loads(done.stdout)["runs"]
    assert set(runs) == {"benches/benchA", "benches/benchB"}
    # benchA ran Table 1 twice (two runs, one bench path); benchB Fig. 5 once.
    assert runs["benches/benchA"]["events"] == 2 * len(table1_plan())
    assert runs["benches/benchB"]["events"] == len(fig5_plan())
    assert runs["benches/benchB"]["turns"] == fig5_plan().rotations
    assert runs["benches/benchB"]["total_rotation_deg"] == pytest.approx(
        fig5_plan().total_rotation_deg
    )
    # Acks add up over benchA's two runs, each run's under by_run.
    assert runs["benches/benchA"]["acked"] == 2 * len(table1_plan())
    by_run = runs["benches/benchA"]["by_run"]
    assert len(by_run) == 2
    assert [r["acked"] for r in by_run.values()] == [len(table1_plan())] * 2
    assert [r["events"] for r in by_run.values()] == [len(table1_plan())] * 2
    events = runs["benches/benchA"]["rows"]["log/events"]
    assert events > 2 * len(table1_plan())  # the steps, the runs, the board online


def _recorded(path: Path, prefix: str, key: str) -> int | None:
    """One total of ``prefix``'s runs in the recording at ``path``, still being written."""
    with contextlib.suppress(UsageError):  # no header written yet
        for bench in read_recording(path).benches:
            if bench.prefix == prefix:
                value: int = bench.total()[key]
                return value
    return None


def _wait_until_recorded(path: Path, prefix: str, steps: int, timeout: float = 30.0) -> None:
    """Until the recording at ``path`` (still being written) holds ``steps`` steps of
    ``prefix`` and their acks: what a monitor's live batches have flushed to the file."""
    deadline = time.monotonic() + timeout
    seen: dict[str, int] = {}
    while time.monotonic() < deadline:
        with contextlib.suppress(UsageError):  # no header written yet
            for bench in read_recording(path).benches:
                if bench.prefix == prefix:
                    seen = {k: bench.total()[k] for k in ("events", "acked")}
            if seen == {"events": steps, "acked": steps}:
                return
        time.sleep(0.05)
    raise AssertionError(f"{path.name} held {seen or 'nothing'} of {prefix} after {timeout} s")


@pytest.mark.slow
def test_a_killed_monitor_leaves_a_reviewable_recording(tmp_path: Path) -> None:
    path = tmp_path / "killed.rrd"
    with monitored_router(path) as (client, monitor):
        _demo(client, "benchK", "fig4", tmp_path)
        _wait_until_recorded(path, "benches/benchK", len(fig4_plan()))
        monitor.send_signal(signal.SIGKILL)
        monitor.wait(timeout=10)
    done = piezoviz("review", str(path), "--format", "json")
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr
    out = json.loads(done.stdout)
    assert out["truncated"] is True
    assert out["runs"]["benches/benchK"]["events"] == len(fig4_plan())
    assert out["runs"]["benches/benchK"]["acked"] == len(fig4_plan())


def _run_parser() -> argparse.ArgumentParser:
    from piezoviz.commands import run as run_command

    parser = argparse.ArgumentParser()
    run_command.add_arguments(parser)
    return parser


def test_a_run_wrapped_in_run_recording_is_recorded(tmp_path: Path) -> None:
    """What `piezoviz run --save FILE.rrd` does once the command wraps its run (viz.runlog)."""
    from piezoviz.board import VirtualBoard
    from piezoviz.commands.run import settings_from_args
    from piezoviz.wiring import internal_pair

    path = tmp_path / "run.rrd"
    settings = settings_from_args(
        _run_parser().parse_args(
            ["--curve", "x**2", "--x0", "-2", "--x-end", "2", "--ds", "0.1", "--save", str(path)]
        )
    )
    plan = settings.path.plan()
    assert settings.board is not None
    with (
        run_recording(settings.recording, plan) as observer,
        internal_pair(settings.wire.wire, settings.wire.bench) as (planner, board_wire),
        VirtualBoard(board_wire, settings.board),
    ):
        assert observer is not None
        result = stream_plan(plan, planner, observer=observer)
    assert result.complete
    out = read_recording(path).as_dict()
    assert (out["events"], out["turns"], out["acked"]) == (len(plan), plan.rotations, len(plan))
    assert out["properties"]["transport"] == "zenoh"
    assert out["max_error"] == pytest.approx(plan.max_error, abs=0)


def _planned(path: Path) -> dict[str, Any]:
    """What a recording says of the plan, whatever the board did: the plan/ series by
    plan_step, the step record's planned columns by step, the static planned path."""
    out: dict[str, Any] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        entity = chunk.entity_path
        if chunk.is_static and entity.endswith("world/plan/path"):
            out[entity] = batch.column("LineStrips2D:strips").to_pylist()
        elif entity.startswith("/plan/") and not chunk.is_static:
            steps = batch.column("plan_step").to_pylist()
            values = batch.column("Scalars:scalars").to_pylist()
            out.setdefault(entity, {}).update(zip(steps, values, strict=True))
        elif entity.endswith("data/steps") and not chunk.is_static:
            names = ("kind", "actuator", "direction", "theta_deg", "ds", "x", "y", "alpha_deg")
            rows = zip(*(batch.column(n).to_pylist() for n in ("step", *names)), strict=True)
            out.setdefault(entity, {}).update((row[0], row[1:]) for row in rows)
    return out


def test_a_run_recorded_from_its_blocks_records_what_the_whole_plan_did(tmp_path: Path) -> None:
    """`piezoviz run --save` hands the recording a PlanSource (the plan in blocks, never
    whole): its plan/ series, step record and planned path are the whole plan's, and
    review reads the same θ, ε and counts."""
    from piezoviz.board import VirtualBoard
    from piezoviz.commands.run import settings_from_args
    from piezoviz.plansource import PlanSource
    from piezoviz.wiring import internal_pair

    argv = ["--curve", "sin(x)", "--x0", "0", "--x-end", "6", "--ds", "0.05"]
    recorded = {}
    for how in ("whole", "blocks"):
        path = tmp_path / f"{how}.rrd"
        settings = settings_from_args(_run_parser().parse_args([*argv, "--save", str(path)]))
        whole = settings.path.plan()
        blocks = functools.partial(settings.path.blocks, 17)
        plan = whole if how == "whole" else PlanSource.scan(blocks)
        assert settings.board is not None
        with (
            run_recording(settings.recording, plan) as observer,
            internal_pair(settings.wire.wire, settings.wire.bench) as (planner, board_wire),
            VirtualBoard(board_wire, settings.board),
        ):
            assert observer is not None
            assert stream_plan(plan, planner, observer=observer).complete
        recorded[how] = (_planned(path), read_recording(path).as_dict(), len(whole))
    (a, ra, n), (b, rb, _) = recorded["whole"], recorded["blocks"]
    assert n > 5 * 17  # several blocks
    assert set(a) == set(b) == {
        "/world/plan/path", "/plan/theta_deg", "/plan/alpha_deg", "/plan/error", "/data/steps",
    }  # fmt: skip
    assert len(a["/plan/alpha_deg"]) == len(a["/data/steps"]) == n
    assert a == b
    for key in ("events", "turns", "moves", "total_rotation_deg", "max_error", "rms_error",
                "acked", "max_position_difference", "properties"):  # fmt: skip
        assert ra[key] == rb[key], key


def test_a_recording_without_a_curve_draws_the_plans_centres_from_its_blocks(
    tmp_path: Path,
) -> None:
    """RecordingSettings without a curve: the plan's centres stand for it, also when the
    plan comes in blocks (one pass more over them)."""
    from piezoviz.plansource import PlanSource
    from piezoviz.viz.runlog import RecordingSettings
    from piezoviz.viz.sinks import SinkSpec
    from planner import ExplicitCurve, plan, plan_blocks

    curve = ExplicitCurve("sin(x)", x0=0, x_end=6)
    whole = plan(curve, ds=0.05)
    statics = []
    for how in ("whole", "blocks"):
        path = tmp_path / f"{how}.rrd"
        source = PlanSource.scan(lambda: plan_blocks(curve, ds=0.05, block=17))
        with run_recording(
            RecordingSettings(SinkSpec(save=path)), whole if how == "whole" else source
        ):
            pass  # nothing run: what is drawn before the first step
        statics.append(
            {
                c.entity_path: c.to_record_batch().column("LineStrips2D:strips").to_pylist()
                for c in RrdReader(path).stream()
                if c.is_static and c.entity_path in ("/world/curve", "/world/plan/path")
            }
        )
    assert set(statics[0]) == {"/world/curve", "/world/plan/path"}
    assert statics[0] == statics[1]
    assert len(statics[0]["/world/curve"][0][0]) == len(whole.points()[0])


@pytest.mark.slow
def test_piezoviz_run_save_records_the_run(tmp_path: Path) -> None:
    path = tmp_path / "run.rrd"
    done = piezoviz("run", "--curve", "x**2", "--x0", "-2", "--x-end", "2", "--save", str(path))
    assert done.returncode == 0, done.stderr
    out = json.loads(run_main("review", str(path), "--format", "json").stdout)
    assert (out["events"], out["acked"]) == (len(table1_plan()), len(table1_plan()))
    assert out["blueprint"] is True


@pytest.mark.slow
def test_a_monitor_started_mid_run_records_the_whole_run(
    spawn: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    """The steps sent before it joined were not heard: it has the run's announcement (asked
    of its planner, or said again) and records every step from the plan."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    client = ["--bench", "late", "--mode", "client", "--connect", endpoint]
    path, state = tmp_path / "late.rrd", tmp_path / "board.state"
    n = len(fig4_plan())
    spawn([*PIEZOVIZ, "router", "--listen", endpoint]).wait_for_line("router listening")
    # paced: the run lasts ~3 s; the state file shows the board's progress
    board = [*PIEZOVIZ, "board", *client, "--speed", "90", "10", "--state", str(state)]
    spawn(board).wait_for_line("ready")
    monitor = held(spawn, [*PIEZOVIZ, "monitor", "--save", str(path), *client], MONITOR)
    run = spawn([*PIEZOVIZ, "run", "--board", "external", "--curve", "x**2", "--x0", "-2",
                 "--x-end", "2", "--ds", "0.1", *client])  # fmt: skip
    wait_until(lambda: state_last_seq(state) >= 10, STARTUP_S, "the board to execute steps")
    release(monitor)
    monitor.wait_for_line("monitoring")
    assert state_last_seq(state) < n - 1, "the run ended before the monitor began"
    code, _out, err = run.finish(timeout=60)
    assert code == 0, err
    wait_until(lambda: _recorded(path, "benches/late", "acked") == n, 30, "the last ack recorded")
    code, _out, err = monitor.stop(timeout=30)
    assert code == 0, err
    bench = read_recording(path).as_dict()["runs"]["benches/late"]
    assert bench["acked"] == n  # acks are cumulative: the last one covers every step
    assert bench["rows"]["data/board"] > 0  # the board's reports from the moment it joined
    assert bench["events"] == n  # from the plan: those sent before it joined too
    assert bench["properties"].get("announced") is not False
    (run_summary,) = read_recording(path).runs
    assert run_summary.missed == 0


@pytest.mark.slow
def test_sigterm_stops_a_serving_monitor_and_its_web_viewer() -> None:
    import psutil
    from viz_helpers import communicate_or_kill, running

    proc = subprocess.Popen(
        [*PIEZOVIZ, "monitor", "--bench", "quiet", "--serve-web"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    servers: list[psutil.Process] = []
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().startswith("web viewer: http://127.0.0.1:")
        assert "monitoring" in proc.stdout.readline()
        servers = psutil.Process(proc.pid).children(recursive=True)
        assert servers, "no rerun server process"
        proc.terminate()  # SIGTERM: stop recording and serving, not linger for a Ctrl-C
    finally:
        out, err = communicate_or_kill(proc)
    assert proc.returncode == 0, err
    assert "heard 0 messages" in out
    assert not running(servers)
