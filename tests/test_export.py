"""`piezoviz export`: Parquet and CSV rows equal to the plan; MCAP read back by the mcap reader."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest
from bench_recording import Bench, record_plan, record_runs
from cli_helpers import run_main
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from mcap.decoder import DecoderFactory as McapDecoderFactory
from plan_helpers import PARABOLA, QUARTIC, fig5_plan, table1_plan
from viz_helpers import piezoviz

from piezoviz.viz import tables
from planner import FIELDS, ExplicitCurve, Plan
from planner import plan as planner_plan

#: The tests that share the module's recording of two runs run on one worker (the others
#: spread over the workers).
SHARES_TWO_RUNS = pytest.mark.xdist_group("export")


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("export") / "two.rrd"
    record_runs(
        path,
        [Bench("demo/table1", table1_plan(), PARABOLA), Bench("demo/fig5", fig5_plan(), QUARTIC)],
    )
    return path


#: A table's kinds: turns and moves (the planner calls a turn "rotate").
TABLE_KIND = {"start": "start", "rotate": "turn", "move": "move"}


def _assert_rows_are_the_plan(rows: dict[str, list[Any]], plan: Plan) -> None:
    assert len(rows["seq"]) == len(plan)
    for event, i in zip(plan, range(len(plan)), strict=True):
        for name in FIELDS:
            got, want = rows[name][i], getattr(event, name)
            if name == "kind":
                want = TABLE_KIND[want]
            if isinstance(want, float):
                assert got == pytest.approx(want, abs=1e-12), (name, i)
            else:
                assert got == want, (name, i)


@SHARES_TWO_RUNS
def test_parquet_rows_and_values_equal_the_plan(two_runs: Path, tmp_path: Path) -> None:
    out = tmp_path / "two.parquet"
    done = run_main("export", str(two_runs), "--format", "parquet", "-o", str(out))
    assert done.returncode == 0, done.stderr
    total = len(table1_plan()) + len(fig5_plan())
    assert f"exported {total} events of 2 runs" in done.stdout
    table = pq.read_table(out)
    benches = table.column("bench").to_pylist()
    for prefix, plan in (("demo/table1", table1_plan()), ("demo/fig5", fig5_plan())):
        part = table.filter(np.array([b == prefix for b in benches]))
        rows = part.to_pydict()
        _assert_rows_are_the_plan(rows, plan)
        # An ideal board acknowledges every step where the plan put it, each sent once.
        assert rows["measured_x"] == pytest.approx(rows["x"], abs=1e-9)
        assert rows["measured_y"] == pytest.approx(rows["y"], abs=1e-9)
        assert all(r == 0 for r in rows["resent"])
        assert max(rows["tracking_error"]) < 1e-6  # on the curve at every step point
        assert all(t is not None and t >= 0 for t in rows["ack_time_s"])
        assert len(set(rows["run"])) == 1
    meta = json.loads(table.schema.metadata[b"piezoviz.benches"])
    assert set(meta) == {"demo/table1", "demo/fig5"}
    assert all(props["curve"] for props in meta.values())
    assert pq.read_metadata(out).metadata[b"piezoviz.truncated"] == b"false"


@SHARES_TWO_RUNS
def test_csv_holds_the_same_rows(two_runs: Path, tmp_path: Path) -> None:
    out = tmp_path / "two.csv"
    done = run_main("export", str(two_runs), "-o", str(out))  # the format from the suffix
    assert done.returncode == 0, done.stderr
    rows = pcsv.read_csv(out).to_pydict()
    assert len(rows["seq"]) == len(table1_plan()) + len(fig5_plan())
    first = {k: v[:19] for k, v in rows.items()}
    plan = table1_plan()
    assert first["kind"] == [TABLE_KIND[e.kind] for e in plan]
    assert "rotate" not in rows["kind"]
    assert first["x"] == pytest.approx([e.x for e in plan.__iter__()], abs=1e-12)


def _read_csv_back(source: Any, schema: pa.Schema = tables.EVENT_SCHEMA) -> pa.Table:
    """CSV read by pyarrow's reader, each column typed as ``schema`` has it (its labels
    as plain strings): an empty cell is null, a quoted empty one the empty string."""
    types = {f.name: pa.string() if pa.types.is_dictionary(f.type) else f.type for f in schema}
    options = pcsv.ConvertOptions(
        column_types=types, strings_can_be_null=True, quoted_strings_can_be_null=False
    )
    return pcsv.read_csv(source, convert_options=options)


def _assert_same_values(got: pa.Table, want: pa.Table) -> None:
    """The same columns, nulls and values; every float the same float64, bit for bit."""
    assert got.column_names == want.column_names
    for name in want.column_names:
        g, w = got.column(name).combine_chunks(), want.column(name).combine_chunks()
        if pa.types.is_dictionary(w.type):
            w = w.cast(pa.string())
        assert g.is_null().equals(w.is_null()), name
        if pa.types.is_floating(w.type):
            gb, wb = (np.asarray(c.fill_null(0.0).to_numpy()).view(np.int64) for c in (g, w))
            assert np.array_equal(gb, wb), name
        else:
            assert g.equals(w), name


@SHARES_TWO_RUNS
def test_csv_reads_back_to_the_parquet_rows_bit_for_bit(
    two_runs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A row group (and a CSV write) per batch read: written as read, in order.
    monkeypatch.setattr(tables, "ROW_GROUP_ROWS", 1)
    csv_out, parquet_out = tmp_path / "two.csv", tmp_path / "two.parquet"
    rows = tables.write_events(two_runs, csv_out, "csv").rows
    assert rows == len(table1_plan()) + len(fig5_plan())
    tables.write_events(two_runs, parquet_out, "parquet")
    assert pq.ParquetFile(parquet_out).metadata.num_row_groups >= 2
    want = pq.read_table(parquet_out)
    assert want.column("direction").null_count > 0  # nulls are among what is compared
    _assert_same_values(_read_csv_back(csv_out), want)
    assert csv_out.read_text().splitlines()[0] == ",".join(
        f'"{name}"' for name in tables.EVENT_SCHEMA.names
    )


_ANY_FLOAT = st.floats(allow_nan=False, width=64)


@pytest.mark.slow
@settings(max_examples=examples(100), deadline=None)
@given(
    values=st.lists(st.tuples(_ANY_FLOAT, st.one_of(st.none(), _ANY_FLOAT)), min_size=1),
    label=st.text(max_size=8),
)
def test_every_float_is_written_in_a_form_that_reads_back_to_it(
    values: list[tuple[float, float | None]], label: str
) -> None:
    """Any float64 (subnormal, huge, ±0, ±inf) and null, and any text, read back as written."""
    import io

    rows = pa.table(
        {
            "label": pa.array([label] * len(values)),
            "x": pa.array([v for v, _ in values], pa.float64()),
            "maybe": pa.array([m for _, m in values], pa.float64()),
        }
    )
    text = io.BytesIO()
    tables.write_csv(rows, text, header=True)
    text.seek(0)
    _assert_same_values(_read_csv_back(text, rows.schema), rows)


def test_a_slipping_board_is_measured_off_the_plan(tmp_path: Path) -> None:
    path = tmp_path / "slip.rrd"
    record_runs(path, [Bench("slip", table1_plan(), PARABOLA, slip=0.05)])
    out = tmp_path / "slip.parquet"
    assert run_main("export", str(path), "-o", str(out)).returncode == 0
    rows = pq.read_table(out).to_pydict()
    off = [
        math.hypot(mx - x, my - y)
        for mx, my, x, y in zip(
            rows["measured_x"], rows["measured_y"], rows["x"], rows["y"], strict=True
        )
    ]
    assert max(off) > 0.01  # the board's own pose, not the plan's copied
    assert max(rows["tracking_error"]) > 0.01


class _JsonDecoders(McapDecoderFactory):
    """The mcap reader's decoder factory for JSON channels (the series)."""

    def decoder_for(self, message_encoding: str, schema: Any) -> Any:
        return json.loads if message_encoding == "json" else None


def _read_mcap(path: Path) -> tuple[dict[str, tuple[str, str]], dict[str, list[Any]], Any]:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), _JsonDecoders()])
        summary = reader.get_summary()
        assert summary is not None
        channels = {
            c.topic: (summary.schemas[c.schema_id].name, c.message_encoding)
            for c in summary.channels.values()
        }
        messages: dict[str, list[Any]] = {}
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            messages.setdefault(channel.topic, []).append((message, decoded))
        metadata = list(reader.iter_metadata())
    return channels, messages, metadata


def _times(messages: list[tuple[Any, Any]]) -> list[int]:
    return [m.log_time for m, _ in messages]


@SHARES_TWO_RUNS
def test_mcap_has_foxglove_schemas_and_one_channel_set_per_run(
    two_runs: Path, tmp_path: Path
) -> None:
    out = tmp_path / "two.mcap"
    done = run_main("export", str(two_runs), "--format", "mcap", "-o", str(out))
    assert done.returncode == 0, done.stderr
    channels, messages, metadata = _read_mcap(out)
    names = {name.rsplit("/", 1)[0] for name in channels}
    assert len(names) == 2
    assert all(n.startswith(("/demo/table1/0x", "/demo/fig5/0x")) for n in names)
    for base in names:
        assert channels[f"{base}/scene"] == ("foxglove.SceneUpdate", "protobuf")
        assert channels[f"{base}/pose"] == ("foxglove.FrameTransform", "json")
        assert channels[f"{base}/log"] == ("foxglove.Log", "json")
        for series in ("theta_deg", "alpha_deg", "error", "tracking_error"):
            assert channels[f"{base}/{series}"] == ("piezoviz.Series", "json")
    table1 = next(n for n in names if n.startswith("/demo/table1"))
    plan = table1_plan()
    # Every series value is kept: α of every event, θ of every turn, ε of every move, the
    # tracking error of every event the board reported (here: an ack per event).
    assert len(messages[f"{table1}/alpha_deg"]) == len(plan)
    assert len(messages[f"{table1}/theta_deg"]) == plan.rotations
    assert len(messages[f"{table1}/error"]) == plan.moves
    assert len(messages[f"{table1}/tracking_error"]) == len(plan)
    thetas = [d["value"] for _, d in messages[f"{table1}/theta_deg"]]
    assert [d["seq"] for _, d in messages[f"{table1}/theta_deg"]] == [
        e.seq for e in plan if e.kind == "rotate"
    ]
    signed = [e.theta_deg * (-1 if e.direction == "cw" else 1) for e in plan if e.kind == "rotate"]
    assert thetas == pytest.approx(signed)
    # The scene: the curve, the chords and the robot's body first, then the measured path.
    scene = [d for _, d in messages[f"{table1}/scene"]]
    assert {e.id for e in scene[0].entities} == {"curve", "plan", "robot"}
    assert all(e.id.startswith("measured/") for u in scene[1:] for e in u.entities)
    # The robot's pose, at a display's rate: the last one is where the run ended.
    poses = [d for _, d in messages[f"{table1}/pose"]]
    assert poses
    assert {p["child_frame_id"] for p in poses} == {f"{table1[1:]}/robot"}
    last = poses[-1]["translation"]
    assert (last["x"], last["y"]) == pytest.approx(plan.final_pose()[:2], abs=1e-9)
    logs = [d["message"] for _, d in messages[f"{table1}/log"]]
    assert any("rotate" in text for text in logs)
    assert {m.name.split("/0x")[0] for m in metadata} == {"demo/table1", "demo/fig5"}


@SHARES_TWO_RUNS
def test_mcap_times_are_the_wall_clock_and_each_event_has_its_own(
    two_runs: Path, tmp_path: Path
) -> None:
    """Log and publish times: the run's start (wall clock) plus bench time; each event's
    α on a time of its own, every channel in order (they were bench seconds from 0, and
    the events of a batch shared one)."""
    import time

    out = tmp_path / "two.mcap"
    assert run_main("export", str(two_runs), "--format", "mcap", "-o", str(out)).returncode == 0
    recorded = two_runs.stat().st_mtime_ns
    _, messages, _ = _read_mcap(out)
    for topic, found in messages.items():
        times = _times(found)
        assert times == sorted(times), topic
        assert all(m.publish_time == m.log_time for m, _ in found), topic
        # Within the hour before the recording was written, not in 1970.
        assert recorded - 3600e9 < times[0] <= recorded + 3600e9, topic
        assert times[-1] < time.time_ns() + 3600e9, topic
    for topic in (t for t in messages if t.endswith("/alpha_deg")):
        times = _times(messages[topic])
        assert len(set(times)) == len(times), topic


@SHARES_TWO_RUNS
def test_mcap_is_read_by_foxglove_s_own_reader(two_runs: Path, tmp_path: Path) -> None:
    """@mcap/core (with @mcap/support's LZ4) reads every record front to back, CRCs
    checked, and every message through the summary's indexes, in log-time order."""
    from mcap_helpers import read_with_mcap_js

    out = tmp_path / "two.mcap"
    assert run_main("export", str(two_runs), "--format", "mcap", "-o", str(out)).returncode == 0
    found = read_with_mcap_js(out)
    _, messages, _ = _read_mcap(out)
    total = sum(len(m) for m in messages.values())
    assert found["streamed"]["messages"] == found["indexed"] == total
    assert found["streamed"]["channelOutOfOrder"] == 0
    assert found["indexedOutOfOrder"] == 0
    assert found["badJson"] == 0
    assert found["statistics"]["messageCount"] == total
    counts = {topic: c["count"] for topic, c in found["channels"].items()}
    assert counts == {topic: len(m) for topic, m in messages.items()}
    table1 = next(t for t in counts if t.startswith("/demo/table1") and t.endswith("alpha_deg"))
    assert found["channels"][table1]["first"] == {"seq": 0, "value": table1_plan().alpha_deg[0]}
    assert sorted(found["metadata"]) == sorted(m.name for m in _read_mcap(out)[2])


@SHARES_TWO_RUNS
@pytest.mark.parametrize("fraction", [0.2, 0.45, 0.7])
def test_a_truncated_recording_exports_what_it_holds(
    two_runs: Path, tmp_path: Path, fraction: float
) -> None:
    cut = tmp_path / "cut.rrd"
    data = two_runs.read_bytes()
    cut.write_bytes(data[: int(len(data) * fraction)])
    out = tmp_path / "cut.parquet"
    done = run_main("export", str(cut), "-o", str(out))
    assert done.stderr.count("\n") == 1
    if done.returncode == 2:  # cut before the first step: nothing written, and why
        assert "holds no step event of a run (the recording is truncated" in done.stderr
        assert not out.exists()
        return
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr
    rows = pq.read_table(out).to_pylist()
    plans = {"demo/table1": table1_plan(), "demo/fig5": fig5_plan()}
    for row in rows:  # whatever it holds is what was planned
        event = plans[row["bench"]][row["seq"]]
        assert (row["kind"], row["x"], row["y"]) == (TABLE_KIND[event.kind], event.x, event.y)
    if fraction < 0.3:
        assert len(rows) < sum(len(p) for p in plans.values())


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.rrd"], "no such recording"),
        (["."], ". is a directory, not a recording"),
        (["{rrd}", "--format", "xlsx"], "invalid choice"),
        (["{rrd}", "-o", "out.xlsx"], "cannot tell the format"),
        (["{rrd}", "-o", "{rrd}", "--format", "csv"], "is the recording itself"),
        (["{rrd}", "-o", "nowhere/out.csv"], "no such directory"),
        (["{rrd}", "-o", ".", "--format", "csv"], "is a directory"),
        # a directory no one may create a file in (/proc refuses even root)
        (["{rrd}", "-o", "/proc/out.csv"], "cannot write /proc/out.csv"),
        (["{rrd}", "-o", "/proc/out.mcap"], "cannot write /proc/out.mcap"),
    ],
)
@SHARES_TWO_RUNS
def test_bad_input_is_one_line_and_exit_2(
    two_runs: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    done = run_main("export", *(a.replace("{rrd}", str(two_runs)) for a in args))
    assert done.returncode == 2, done
    assert message in done.stderr
    assert done.stderr.count("\n") == 1
    assert "Traceback" not in done.stderr


@SHARES_TWO_RUNS
def test_two_runs_on_one_bench_are_two_channel_sets(tmp_path: Path) -> None:
    path = tmp_path / "again.rrd"
    results = record_runs(
        path,
        [Bench("benches/lab", table1_plan(), PARABOLA), Bench("benches/lab", fig5_plan(), QUARTIC)],
    )
    parquet = tmp_path / "again.parquet"
    assert run_main("export", str(path), "-o", str(parquet)).returncode == 0
    rows = pq.read_table(parquet).to_pydict()
    runs = [f"0x{r.run_id:08x}" for r in results]
    assert [rows["run"].count(r) for r in runs] == [len(table1_plan()), len(fig5_plan())]
    out = tmp_path / "again.mcap"
    assert run_main("export", str(path), "--format", "mcap", "-o", str(out)).returncode == 0
    channels, messages, _ = _read_mcap(out)
    for run, plan in zip(runs, (table1_plan(), fig5_plan()), strict=True):
        assert len(messages[f"/benches/lab/{run}/alpha_deg"]) == len(plan)
    assert len({t.rsplit("/", 1)[0] for t in channels}) == 2


def test_a_monitors_recording_says_which_events_were_sent_again(tmp_path: Path) -> None:
    import rerun as rr

    from piezoviz.flow import plan_steps
    from piezoviz.viz.monitor import Monitor
    from transports.loopback import LoopbackTransport
    from transports.messages import Ack, Steps

    plan = table1_plan()
    steps = plan_steps(plan)
    path = tmp_path / "monitor.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with LoopbackTransport("x", "monitor", channel="resends") as transport:
        monitor = Monitor(stream, transport, interval=3600.0)
        monitor.handle("b", Steps(5, steps[:12]), now=0.0)
        monitor.handle("b", Steps(5, steps[8:12]), now=0.0)  # 8..11 again (a go-back)
        monitor.handle("b", Steps(5, steps[10:]), now=0.0)  # 10, 11 a third time
        last = len(plan) - 1
        monitor.handle("b", Ack(5, last, plan.x[last], plan.y[last], plan.alpha_deg[last]))
        monitor.close()
    stream.disconnect()
    out = tmp_path / "monitor.parquet"
    assert run_main("export", str(path), "-o", str(out)).returncode == 0
    rows = pq.read_table(out).to_pydict()
    assert rows["seq"] == list(range(len(plan)))
    want = [2 if s in (10, 11) else 1 if s in (8, 9) else 0 for s in rows["seq"]]
    assert rows["resent"] == want


def _run_save(path: Path, *args: str) -> None:
    """``piezoviz run ... --save path`` on a loopback wire, its board internal."""
    done = piezoviz("run", "--transport", "loopback", *args, "--save", str(path))
    assert done.returncode == 0, done.stderr


@pytest.mark.slow
@pytest.mark.parametrize(
    "pace",
    [
        pytest.param([], id="unpaced"),  # as fast as possible: one bench time for a batch
        pytest.param(["--speed", "360", "40"], id="paced"),
    ],
)
def test_a_run_s_mcap_gives_each_event_a_wall_clock_time_of_its_own(
    tmp_path: Path, pace: list[str]
) -> None:
    """An unpaced run's MCAP had every message at log time 0 (bench time 0, 1970); a paced
    one 371 α messages on 10 distinct times, and a log line out of order."""
    import time

    rrd, out = tmp_path / "r.rrd", tmp_path / "r.mcap"
    began = time.time_ns()
    _run_save(rrd, "--ds", "0.05", *pace)
    assert run_main("export", str(rrd), "--format", "mcap", "-o", str(out)).returncode == 0
    _, messages, _ = _read_mcap(out)
    (alpha,) = (m for t, m in messages.items() if t.endswith("/alpha_deg"))
    plan = planner_plan(PARABOLA, alpha_deg=120, ds=0.05, actuators=3, direction=1)
    assert len(alpha) == len(plan) == 371
    times = _times(alpha)
    assert len(set(times)) == len(times)
    assert times == sorted(times)
    assert began - 60e9 < times[0] < time.time_ns()  # the run's own day and time
    (log,) = (m for t, m in messages.items() if t.endswith("/log"))
    assert _times(log) == sorted(_times(log))
    assert len(log) >= len(plan)  # a line per event, and the run's notes


def _stderr_at_a_terminal(*args: str) -> tuple[int, str]:
    """``piezoviz ARGS`` with its stderr on a pseudo-terminal of 24 x 100 characters:
    (exit code, what it shows)."""
    import fcntl
    import os
    import pty
    import struct
    import subprocess
    import termios

    from viz_helpers import ENV, PIEZOVIZ

    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    try:
        proc = subprocess.Popen(
            [*PIEZOVIZ, *args], stdout=subprocess.DEVNULL, stderr=follower, env=ENV
        )
        os.close(follower)
        shown = b""
        while True:
            try:
                data = os.read(leader, 65536)
            except OSError:  # the terminal's other end closed: the process is done
                break
            if not data:
                break
            shown += data
        code = proc.wait(timeout=120)
    finally:
        os.close(leader)
    return code, shown.decode(errors="replace")


@SHARES_TWO_RUNS
@pytest.mark.slow
@pytest.mark.parametrize("command", ["export", "review"])
def test_a_progress_bar_at_a_terminal_and_none_when_piped(
    two_runs: Path, tmp_path: Path, command: str
) -> None:
    args = [command, str(two_runs)]
    if command == "export":
        args += ["-o", str(tmp_path / "two.parquet")]
    code, shown = _stderr_at_a_terminal(*args)
    assert code == 0, shown
    assert "event" in shown  # tqdm's bar: "... 204/204 [00:00, ... event/s]"
    assert f"{len(table1_plan()) + len(fig5_plan())}" in shown
    code, shown = _stderr_at_a_terminal(*args, "--no-progress")
    assert (code, shown) == (0, "")
    piped = piezoviz(*args)
    assert (piped.returncode, piped.stderr) == (0, "")


@pytest.mark.parametrize(
    ("fmt", "signum"),
    [("mcap", "SIGINT"), ("mcap", "SIGTERM"), ("csv", "SIGINT"), ("parquet", "SIGTERM")],
)
def test_an_export_interrupted_leaves_no_file_under_the_output_s_name(
    tmp_path: Path, fmt: str, signum: str
) -> None:
    """Ctrl-C (or SIGTERM) mid-export: exit 130, no output that looks whole, no temporary
    (CSV and Parquet are written by threads of their own while the main one reads)."""
    import signal
    import subprocess

    from viz_helpers import ENV, PIEZOVIZ

    rrd = tmp_path / "long.rrd"
    plan = planner_plan(ExplicitCurve("sin(x)", x0=0, x_end=60), alpha_deg=120, ds=0.01)
    record_plan(rrd, plan, ExplicitCurve("sin(x)", x0=0, x_end=60))
    out = tmp_path / f"long.{fmt}"
    proc = subprocess.Popen(
        [*PIEZOVIZ, "export", str(rrd), "--format", fmt, "-o", str(out)],
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        # A background job of a non-interactive shell ignores SIGINT: give it its default.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509
    )
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob(f".long.{fmt}.*")):  # the export has begun writing
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.01)
        proc.send_signal(getattr(signal, signum))
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert err.strip() == "piezoviz: interrupted"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.rrd"]


@SHARES_TWO_RUNS
@pytest.mark.slow
def test_two_exports_to_one_file_at_once_leave_one_whole_file(
    two_runs: Path, tmp_path: Path
) -> None:
    import subprocess

    from viz_helpers import ENV, PIEZOVIZ

    out = tmp_path / "two.parquet"
    procs = [
        subprocess.Popen(
            [*PIEZOVIZ, "export", str(two_runs), "-o", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
        )
        for _ in range(2)
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    rows = pq.read_table(out).to_pydict()
    assert len(rows["seq"]) == len(table1_plan()) + len(fig5_plan())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["two.parquet"]


def test_a_recording_of_another_program_exports_nothing_and_says_so(tmp_path: Path) -> None:
    import rerun as rr

    other = tmp_path / "other.rrd"
    stream = rr.RecordingStream("someone-else")
    stream.save(str(other))
    stream.log("points", rr.Points3D(np.zeros((3, 3))))
    stream.disconnect()
    for fmt in ("parquet", "csv", "mcap"):
        done = run_main("export", str(other), "--format", fmt, "-o", str(tmp_path / f"o.{fmt}"))
        assert done.returncode == 2, done
        assert "holds no step event" in done.stderr
        assert done.stderr.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.rrd"]
    review = run_main("review", str(other))
    assert (review.returncode, review.stdout.splitlines()[-1]) == (0, "no runs")


def test_a_late_note_of_an_early_event_keeps_the_log_in_order(tmp_path: Path) -> None:
    """A note logged at the end about the first event: at the run's latest time, not its
    event's (the log channel would go back in time)."""
    import rerun as rr

    from piezoviz.viz import Recorder
    from transports.messages import Ack

    plan = planner_plan(PARABOLA, alpha_deg=120, ds=0.01)
    path, out = tmp_path / "late.rrd", tmp_path / "late.mcap"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    with Recorder.for_plan(stream, plan, curve=PARABOLA) as rec:
        rec.start_live(plan)
        for e in plan:
            rec.observe(Ack(3, e.seq, e.x, e.y, e.alpha_deg))
        rec.flush_live()
        rec.note("about the first step, said at the end", "WARN", seq=0)
    stream.disconnect()
    assert run_main("export", str(path), "--format", "mcap", "-o", str(out)).returncode == 0
    _, messages, _ = _read_mcap(out)
    (log,) = (m for t, m in messages.items() if t.endswith("/log"))
    assert _times(log) == sorted(_times(log))
    texts = [d["message"] for _, d in log]
    assert texts[-1] == "about the first step, said at the end"
    (alpha,) = (m for t, m in messages.items() if t.endswith("/alpha_deg"))
    assert log[-1][0].log_time >= alpha[-1][0].log_time
