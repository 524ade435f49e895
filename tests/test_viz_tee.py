"""A viewer beside ``--save``: the file gets everything, as when it records alone; the viewer
gets its own stream, what a viewer alone gets (its views' entities, not the records)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import rerun as rr
from rerun.chunk import RrdReader

from piezoviz.viz import read_recording, scene
from piezoviz.viz import sinks as sinks_module
from piezoviz.viz.export import export
from piezoviz.viz.runlog import RecordingSettings, record_result, run_recording
from piezoviz.viz.sinks import SinkSpec
from piezoviz.viz.summary_text import format_table
from piezoviz.viz.tee import RecorderTee
from planner import ExplicitCurve, plan
from planner.events import Plan
from transports.messages import Ack

RUN = 0x5EED
VIEWER = "rerun+http://127.0.0.1:1/proxy"


@pytest.fixture
def viewer_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The viewer of ``--rerun-connect`` as a file: what it would have been sent."""
    path = tmp_path / "viewer.rrd"
    monkeypatch.setattr(sinks_module, "viewer_there", lambda url, instead: True)
    monkeypatch.setattr(rr, "GrpcSink", lambda url: rr.FileSink(str(path)))
    return path


def _record(spec: SinkSpec, planned: Plan) -> Any:
    """A run of ``planned`` acknowledged in a few acks (no telemetry: nominal times, the
    same in every recording), recorded to ``spec``."""
    with run_recording(RecordingSettings(spec), planned) as recorder:
        assert recorder is not None
        for seq in range(0, len(planned), 97):
            recorder.observe(Ack(RUN, seq, float(planned.x[seq]), float(planned.y[seq]), 0.0))
        last = len(planned) - 1
        recorder.observe(Ack(RUN, last, float(planned.x[last]), float(planned.y[last]), 0.0))
        record_result(recorder, None)
        return recorder


def _entities(path: Path) -> set[str]:
    return {ch.entity_path for ch in RrdReader(path).stream() if not ch.is_static}


def test_a_viewer_beside_a_file_gets_its_own_stream_as_if_alone_the_file_everything(
    tmp_path: Path, viewer_file: Path
) -> None:
    planned = plan(ExplicitCurve("sin(x)", x0=0, x_end=6), alpha_deg=120, ds=0.05)
    both, alone = tmp_path / "both.rrd", tmp_path / "alone.rrd"
    tee = _record(SinkSpec(save=both, connect=VIEWER), planned)
    assert isinstance(tee, RecorderTee)
    _record(SinkSpec(save=alone), planned)

    # The file beside the viewer is what a file alone is: the same review, the same export.
    def review(path: Path) -> str:
        return format_table(read_recording(path)).split("\n", 1)[1]  # after its name

    assert review(both) == review(alone)
    csv_both = export(both, "csv", tmp_path / "both.csv")[0].read_text()
    assert csv_both == export(alone, "csv", tmp_path / "alone.csv")[0].read_text()
    assert read_recording(both).runs[0].events == len(planned)
    # The viewer's stream is a viewer alone's: its views' entities, no records.
    watched = _entities(viewer_file)
    viewer_file.rename(tmp_path / "beside.rrd")
    _record(SinkSpec(connect=VIEWER), planned)
    assert watched == _entities(viewer_file)
    assert f"/{scene.STEPS_RECORD}" not in watched
    assert f"/{scene.BOARD_RECORD}" not in watched
    assert f"/{scene.STEPS_RECORD}" in _entities(both)
