"""`piezoviz export`: Parquet and CSV rows equal to the plan; MCAP read back by the mcap reader."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest
from bench_recording import Bench, record_runs
from cli_helpers import run_main
from mcap.decoder import DecoderFactory as McapDecoderFactory
from plan_helpers import PARABOLA, QUARTIC, fig5_plan, table1_plan

from planner import FIELDS, Plan


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("export") / "two.rrd"
    record_runs(
        path,
        [Bench("demo/table1", table1_plan(), PARABOLA), Bench("demo/fig5", fig5_plan(), QUARTIC)],
    )
    return path


def _assert_rows_are_the_plan(rows: dict[str, list[Any]], plan: Plan) -> None:
    assert len(rows["seq"]) == len(plan)
    for event, i in zip(plan, range(len(plan)), strict=True):
        for name in FIELDS:
            got, want = rows[name][i], getattr(event, name)
            if isinstance(want, float):
                assert got == pytest.approx(want, abs=1e-12), (name, i)
            else:
                assert got == want, (name, i)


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
    meta = json.loads(table.schema.metadata[b"piezoviz.runs"])
    assert {name.split("/0x")[0] for name in meta} == {"demo/table1", "demo/fig5"}
    assert all(props["curve"] for props in meta.values())


def test_csv_holds_the_same_rows(two_runs: Path, tmp_path: Path) -> None:
    out = tmp_path / "two.csv"
    done = run_main("export", str(two_runs), "-o", str(out))  # the format from the suffix
    assert done.returncode == 0, done.stderr
    rows = pcsv.read_csv(out).to_pydict()
    assert len(rows["seq"]) == len(table1_plan()) + len(fig5_plan())
    first = {k: v[:19] for k, v in rows.items()}
    plan = table1_plan()
    assert first["kind"] == [e.kind for e in plan]
    assert first["x"] == pytest.approx([e.x for e in plan.__iter__()], abs=1e-12)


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
        assert channels[f"{base}/log"] == ("foxglove.Log", "protobuf")
        for series in ("theta_deg", "alpha_deg", "error", "tracking_error"):
            assert channels[f"{base}/{series}"] == ("piezoviz.Series", "json")
    table1 = next(n for n in names if n.startswith("/demo/table1"))
    plan = table1_plan()
    assert len(messages[f"{table1}/alpha_deg"]) == len(plan)
    assert len(messages[f"{table1}/theta_deg"]) == plan.rotations
    assert len(messages[f"{table1}/error"]) == plan.moves
    thetas = [d["value"] for _, d in messages[f"{table1}/theta_deg"]]
    assert [d["seq"] for _, d in messages[f"{table1}/theta_deg"]] == [
        e.seq for e in plan if e.kind == "rotate"
    ]
    signed = [e.theta_deg * (-1 if e.direction == "cw" else 1) for e in plan if e.kind == "rotate"]
    assert thetas == pytest.approx(signed)
    # The scene: the curve and the chords first, then the robot at every measured pose.
    scene = [d for _, d in messages[f"{table1}/scene"]]
    assert {e.id for e in scene[0].entities} == {"curve", "plan"}
    robots = [e for update in scene[1:] for e in update.entities if e.id == "robot"]
    assert len(robots) == len(plan)
    last = robots[-1].arrows[0].pose.position
    assert (last.x, last.y) == pytest.approx(plan.final_pose()[:2], abs=1e-9)
    logs = [d.message for _, d in messages[f"{table1}/log"]]
    assert any("rotate" in text for text in logs)
    assert {m.name.split("/0x")[0] for m in metadata} == {"demo/table1", "demo/fig5"}


@pytest.mark.parametrize("fraction", [0.2, 0.45, 0.7])
def test_a_truncated_recording_exports_what_it_holds(
    two_runs: Path, tmp_path: Path, fraction: float
) -> None:
    cut = tmp_path / "cut.rrd"
    data = two_runs.read_bytes()
    cut.write_bytes(data[: int(len(data) * fraction)])
    out = tmp_path / "cut.parquet"
    done = run_main("export", str(cut), "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr
    assert done.stderr.count("\n") == 1
    rows = pq.read_table(out).to_pylist()
    plans = {"demo/table1": table1_plan(), "demo/fig5": fig5_plan()}
    for row in rows:  # whatever it holds is what was planned
        event = plans[row["bench"]][row["seq"]]
        assert (row["kind"], row["x"], row["y"]) == (event.kind, event.x, event.y)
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
def test_bad_input_is_one_line_and_exit_2(
    two_runs: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    done = run_main("export", *(a.replace("{rrd}", str(two_runs)) for a in args))
    assert done.returncode == 2, done
    assert message in done.stderr
    assert done.stderr.count("\n") == 1
    assert "Traceback" not in done.stderr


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
