"""The layouts: a live one draws a window that moves with the cursor, the whole one everything,
and a recording watched live ends with the whole one."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from piezoviz.viz import scene
from piezoviz.viz.blueprint import (
    LIVE_LOG_LEVELS,
    LIVE_WINDOW_STEPS,
    bench_layout,
    live_blueprints,
)
from piezoviz.viz.sinks import OpenSink, SinkSpec


def _views(container: Any) -> list[Any]:
    """Every view of a layout, depth first."""
    if not isinstance(container, rrb.Container):
        return [container]
    return [view for part in container.contents for view in _views(part)]


def _ranges(archetype: Any) -> dict[str, dict[str, Any]]:
    """A VisibleTimeRanges' ranges by timeline."""
    rows = archetype.ranges.as_arrow_array().to_pylist()
    return {row["timeline"]: row["range"] for row in rows}


@pytest.fixture
def sent(monkeypatch: pytest.MonkeyPatch) -> list[rrb.Blueprint]:
    """Every blueprint a recording stream sends during the test, in order (still sent)."""
    blueprints: list[rrb.Blueprint] = []
    original = rr.RecordingStream.send_blueprint

    def spy(self: rr.RecordingStream, blueprint: Any, **kwargs: Any) -> None:
        blueprints.append(blueprint)
        original(self, blueprint, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "send_blueprint", spy)
    return blueprints


def test_a_live_layout_draws_the_last_window_of_steps_in_every_series_and_trail() -> None:
    views = _views(bench_layout("b", live=True))
    # (The plan's own series are on a timeline of their own, not the one the cursor follows.)
    series = [v for v in views if isinstance(v, rrb.TimeSeriesView) and v.origin == "/b/metrics"]
    assert len(series) == 3
    for view in series:
        window = _ranges(view.properties["VisibleTimeRanges"])[scene.STEP_TIMELINE]
        assert window == {"start": -LIVE_WINDOW_STEPS, "end": 0}, view.name
    (plane,) = [v for v in views if isinstance(v, rrb.Spatial2DView)]
    trails = plane.visualizer_overrides
    assert set(trails) == {f"/b/{scene.PLAN_POINTS}", f"/b/{scene.BOARD_PATH}"}
    for trail in trails.values():
        assert _ranges(trail)[scene.STEP_TIMELINE] == {"start": -LIVE_WINDOW_STEPS, "end": 0}
    (log,) = [v for v in views if isinstance(v, rrb.TextLogView)]
    rows: Any = log.properties["TextLogRows"]
    levels = rows.filter_by_log_level.as_arrow_array().to_pylist()
    assert levels == list(LIVE_LOG_LEVELS)
    assert "DEBUG" not in levels  # a step's line


def test_the_whole_layout_draws_everything_up_to_the_cursor() -> None:
    views = _views(bench_layout("b"))
    for view in views:
        assert "VisibleTimeRanges" not in view.properties or view.name.startswith("plan ahead")
        assert "TextLogRows" not in view.properties
    (plane,) = [v for v in views if isinstance(v, rrb.Spatial2DView)]
    for trail in plane.visualizer_overrides.values():
        start = _ranges(trail)[scene.STEP_TIMELINE]["start"]
        assert start is None or start < -(2**62), start  # from the first step


@pytest.mark.parametrize("viewer", [True, False])
def test_a_recording_watched_live_ends_with_the_whole_layout(
    tmp_path: Path, sent: list[rrb.Blueprint], viewer: bool
) -> None:
    layout, final = live_blueprints(["b"], viewer=viewer)
    with OpenSink(SinkSpec(save=tmp_path / "b.rrd"), blueprint=layout, final_blueprint=final):
        pass
    assert sent[0] is layout
    whole = sent[-1]
    assert (whole is final) if viewer else (final is None and whole is layout)
    series = [v for v in _views(whole.root_container) if isinstance(v, rrb.TimeSeriesView)]
    assert series
    assert all("VisibleTimeRanges" not in v.properties for v in series)


@pytest.mark.slow
@pytest.mark.parametrize(("bench", "laid_out"), [("lay1", True), ("*", False)])
def test_a_monitor_of_one_bench_opens_with_its_layout_before_it_hears_it(
    tmp_path: Path, sent: list[rrb.Blueprint], bench: str, laid_out: bool
) -> None:
    """`piezoviz monitor --bench NAME` sends that bench's layout when it starts (a viewer
    that met the entities first would make views of its own for them, slowly, as the run
    starts), and not again when the bench's first message comes; ``'*'`` starts with none."""
    from piezoviz.cli import main

    out = tmp_path / "m.rrd"
    assert main(["monitor", "--bench", bench, "--save", str(out), "--duration", "0.2"]) == 0
    assert sent, "no layout sent"
    # every layout sent (the sink's default and its active one; nothing heard, no other)
    for blueprint in sent:
        root = getattr(blueprint, "root_container", None)  # none: an empty layout
        planes = [v for v in _views(root) if isinstance(v, rrb.Spatial2DView)] if root else []
        assert [v.origin for v in planes] == ([f"benches/{bench}"] if laid_out else [])


@pytest.mark.parametrize("benches", [1, 2, 5, 8])
def test_a_live_layout_sends_the_chunks_it_is_counted_at(tmp_path: Path, benches: int) -> None:
    """The monitor paces its layouts by their chunks: the count is the blueprint's own (a
    layout grown by a view must say so, or its pace is wrong)."""
    from rerun.chunk import RrdReader

    from piezoviz.viz.blueprint import default_blueprint, live_layout_chunks

    names = [f"b{k}" for k in range(benches)]
    path = tmp_path / "layout.rbl"
    default_blueprint([f"benches/{n}" for n in names], names, live=True).save("t", str(path))
    reader = RrdReader(path)
    chunks = sum(1 for entry in reader.blueprints() for _ in reader.stream(store=entry))
    assert chunks == live_layout_chunks(benches)


def _whole(blueprint: rrb.Blueprint) -> bool:
    """Whether a layout is the whole one (no series of the steps bounded to a window)."""
    series = [v for v in _views(blueprint.root_container) if isinstance(v, rrb.TimeSeriesView)]
    steps = [v for v in series if not str(v.name).startswith("plan ahead")]
    assert steps
    return all("VisibleTimeRanges" not in v.properties for v in steps)


@pytest.mark.parametrize("steps_shown_whole", [10_000, 50])
@pytest.mark.parametrize("beside_a_file", [False, True])
def test_a_viewer_of_a_long_run_keeps_its_moving_window_and_a_file_gets_the_whole_layout(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    steps_shown_whole: int,
    beside_a_file: bool,
) -> None:
    """The whole layout draws every step in every frame: a viewer alone of a run longer than
    WHOLE_VIEW_STEPS keeps its window (its event log says why), a file still ends whole."""
    from piezoviz.viz import blueprint as blueprint_module
    from piezoviz.viz import sinks as sinks_module
    from piezoviz.viz.runlog import RecordingSettings, run_recording
    from planner import ExplicitCurve, plan
    from transports.messages import Ack

    monkeypatch.setattr(blueprint_module, "WHOLE_VIEW_STEPS", steps_shown_whole)
    watched = tmp_path / "viewer.rrd"  # what the viewer of --rerun-connect is sent
    monkeypatch.setattr(sinks_module, "viewer_there", lambda url, instead: True)
    monkeypatch.setattr(rr, "GrpcSink", lambda url: rr.FileSink(str(watched)))
    last: dict[int, rrb.Blueprint] = {}
    original = rr.RecordingStream.send_blueprint

    def spy(self: rr.RecordingStream, blueprint: Any, **kwargs: Any) -> None:
        last[id(self)] = blueprint
        original(self, blueprint, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "send_blueprint", spy)
    planned = plan(ExplicitCurve("sin(x)", x0=0, x_end=6), alpha_deg=120, ds=0.05)
    assert len(planned) > 50
    spec = SinkSpec(connect="rerun+http://127.0.0.1:1/proxy")
    if beside_a_file:
        spec = SinkSpec(connect=spec.connect, save=tmp_path / "run.rrd")
    with run_recording(RecordingSettings(spec), planned) as recorder:
        assert recorder is not None
        end = len(planned) - 1
        recorder.observe(Ack(1, end, float(planned.x[end]), float(planned.y[end]), 0.0))
    long = len(planned) > steps_shown_whole
    ends = sorted(_whole(blueprint) for blueprint in last.values())
    # One stream feeds the viewer, and beside a file another feeds the file.
    assert ends == ([False, True] if long else [True, True]) if beside_a_file else [not long]
    notes = [
        str(text)
        for chunk in RrdReader(watched).stream()
        if chunk.entity_path == f"/{scene.EVENTS}"
        for text in chunk.to_record_batch().column("TextLog:text").to_pylist()
    ]
    assert notes, "no event log"
    assert any("moving window" in note for note in notes) == long, notes
