"""The monitor: many wire messages become few rerun chunks (rerun's file sink keeps an
index entry per chunk, so chunks, not messages, are what a long recording's memory grows
with); batches are long when only a file records."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import rerun as rr
from rerun.chunk import RrdReader

from piezoviz.viz import read_recording
from piezoviz.viz.monitor import Monitor
from piezoviz.viz.recorder import FILE_INTERVAL, LIVE_INTERVAL, live_interval
from piezoviz.viz.sinks import SinkSpec
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Step, Steps, Telemetry
from transports.protocol import Status

RUN = 0x5EED


def _feed(monitor: Monitor, bench: str, batches: int, size: int = 64) -> None:
    """``batches`` Steps of ``size`` steps, each acknowledged; telemetry every 10th."""
    for b in range(batches):
        steps = [
            Step(s, 1 + s % 2, 1 + s % 3, 1, 3.0, 0.01, 0.01 * s, 0.0, 120.0)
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


def test_a_file_only_recording_batches_long_a_viewer_short() -> None:
    assert not SinkSpec(save=Path("a.rrd")).viewer
    assert SinkSpec(save=Path("a.rrd"), connect="rerun+http://127.0.0.1:1/proxy").viewer
    assert SinkSpec(serve_web=True).viewer
    assert SinkSpec(spawn=True).viewer
    assert live_interval(viewer=False) == FILE_INTERVAL > 10 * LIVE_INTERVAL
    assert live_interval(viewer=True) == LIVE_INTERVAL <= 0.02


def test_the_stop_lines_count_each_benchs_steps_and_acks(tmp_path: Path) -> None:
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(tmp_path / "monitor.rrd"))
    with LoopbackTransport("b1", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=3600.0)
        _feed(monitor, "b1", batches=3)
        _feed(monitor, "b2", batches=2)
        monitor.handle("b1", Steps(RUN + 1, [Step(0, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 120.0)]))
        monitor.handle("b1", Steps(RUN + 1, [Step(0, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 120.0)]))
        monitor.close()
    stream.disconnect()
    assert monitor.summary() == [
        "bench b1: 2 run(s), 193 steps and 192 acks recorded, 1 resent, 0 executed but not heard",
        "bench b2: 1 run(s), 128 steps and 128 acks recorded, 0 resent, 0 executed but not heard",
    ]
