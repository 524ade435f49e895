"""Logging for a run: one context around it that records it to the sinks asked for.

The run command builds a :class:`RecordingSettings` (from the settings it converted
its options into) and wraps its run::

    with run_recording(settings, plan) as observer:
        result = stream_plan(plan, transport, observer=observer, ...)

``plan`` is a whole :class:`~planner.Plan`, or a
:class:`~piezoviz.plansource.PlanSource` that is never held whole: its series and
planned path (thinned) are logged before the run from one pass over its blocks,
and the steps the board executes are taken from another, a few blocks at a time
(a :class:`~piezoviz.viz.planwindow.PlanWindow`, as a monitor does).

``observer`` is None when no sink was asked for (nothing is imported or
logged then); otherwise a live :class:`~piezoviz.viz.recorder.Recorder` that
logs every ack and telemetry of the run, and is closed (its last batch sent,
the file's footer written) when the block ends, also on an error.  A viewer beside
``--save`` gets a stream and a recorder of its own (a
:class:`~piezoviz.viz.tee.RecorderTee` of the two): the file everything, as when it
records alone, the viewer what its views draw, as when it watches alone.  The
planner's own counts are only known to it: pass ``Recorder.record_resent`` as
``stream_plan``'s ``on_resend`` (each step sent again is then recorded as it
goes) and hand the result over with :func:`record_result` before the block ends.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from piezoviz.viz.planwindow import PlanWindow
from piezoviz.viz.scene import NOMINAL_SPEED, NOMINAL_TURN_RATE, FloatArray
from piezoviz.viz.sinks import OpenSink, SinkSpec, open_sink
from planner.events import Plan

if TYPE_CHECKING:
    import rerun as rr

    from piezoviz.plansource import PlanSource
    from piezoviz.runresult import RunResult
    from piezoviz.viz.recorder import Recorder
    from piezoviz.viz.tee import RecorderTee
    from planner.curves import Curve


@dataclass(frozen=True, slots=True)
class RecordingSettings:
    """What a run's recording needs besides the plan: where it goes and what it shows."""

    sinks: SinkSpec
    #: the curve followed (None: the plan's own points stand for it)
    curve: Curve | None = None
    #: the wire's kind, stored as a recording property
    transport: str = "unknown"
    #: the board's pace, which gives the plan's bench times: turns (°/s) and moves (mm/s)
    turn_rate: float = NOMINAL_TURN_RATE
    speed: float = NOMINAL_SPEED


@contextmanager
def run_recording(
    settings: RecordingSettings, plan: Plan | PlanSource, *, name: str = "piezoviz run"
) -> Iterator[Recorder | RecorderTee | None]:
    """A live recording of one run of ``plan`` to the sinks of ``settings`` (None: no sink
    asked for)."""
    spec = settings.sinks
    if not spec:
        yield None
        return
    from piezoviz.viz.blueprint import live_blueprints
    from piezoviz.viz.tee import RecorderTee

    layout, final = live_blueprints(viewer=spec.viewer)
    with open_sink(
        spec, recording_name=name, blueprint=layout, final_blueprint=final, split_viewer=True
    ) as sink:
        if not sink.recording:  # the viewer asked for is not there (warned): run unlogged
            yield None
            return
        if sink.server is not None:
            print(f"web viewer: {sink.server.url}", flush=True)
        recorder: Recorder | RecorderTee
        if sink.viewer_stream is None:
            file = spec.save is not None
            recorder = _live_recorder(sink.stream, settings, plan, viewer=spec.viewer, file=file)
        else:  # each stream recorded as when it is alone
            recorder = _live_recorder(sink.stream, settings, plan, viewer=False, file=True)
            try:
                watched = _live_recorder(sink.viewer_stream, settings, plan, viewer=True)
            except BaseException:
                recorder.close()
                raise
            recorder = RecorderTee(recorder, watched)
        with recorder:
            events = len(plan) if isinstance(plan, Plan) else plan.events
            recorder.note(f"{name}: {events} events")
            try:
                yield recorder
            finally:
                _keep_window_of_a_long_run(sink, recorder)


def _keep_window_of_a_long_run(sink: OpenSink, recorder: Recorder | RecorderTee) -> None:
    """A viewer alone of a run of more than :data:`WHOLE_VIEW_STEPS` steps keeps its moving
    window when the run ends: the whole layout would draw every step in every frame, and a
    frame of a software-rendered viewer would then take seconds.  Its event log says so."""
    from piezoviz.viz.blueprint import WHOLE_VIEW_STEPS
    from piezoviz.viz.tee import RecorderTee

    if not sink.spec.viewer:
        return
    watched = recorder.viewer if isinstance(recorder, RecorderTee) else recorder
    watched.flush_live()  # the acks of the last batch counted too
    if watched.acked <= WHOLE_VIEW_STEPS:
        return
    sink.keep_viewer_layout()
    watched.note(
        f"{watched.acked:,} steps: the views keep their moving window (a viewer draws at most "
        f"{WHOLE_VIEW_STEPS:,} at once); move the time cursor, widen a view's time range, or "
        "open a recording of the run (--save) to see all of it"
    )


def _live_recorder(
    stream: rr.RecordingStream,
    settings: RecordingSettings,
    plan: Plan | PlanSource,
    *,
    viewer: bool,
    file: bool = False,
) -> Recorder:
    """A recorder of the run of ``plan`` to ``stream``, its live batches started, logging
    for a ``viewer``, a ``file``, or both (:func:`~piezoviz.viz.recorder.live_interval`).
    A plan not held whole has its planned path drawn from a pass of its own
    (:meth:`Recorder.log_plan_series`), and its steps taken from another as executed."""
    from piezoviz.viz.recorder import (
        FILE_SERIES_ROWS,
        Recorder,
        RecorderOptions,
        live_interval,
        live_scene_rate,
    )

    options: RecorderOptions = {
        "speed": settings.speed,
        "turn_rate": settings.turn_rate,
        "interval": live_interval(viewer, file=file),
        "scene_rate": live_scene_rate(viewer, file=file),
    }
    if file and not viewer:  # a file alone: fewer, larger chunks (rerun's sink pays per chunk)
        options["series_rows"] = FILE_SERIES_ROWS
    curve, transport = settings.curve, settings.transport
    if isinstance(plan, Plan):
        recorder = Recorder.for_plan(stream, plan, curve=curve, transport=transport, **options)
        recorder.start_live(plan)
        return recorder
    # Without a curve the plan's centres stand for it: one pass more, thinned.
    points = _centres(plan) if curve is None else (np.empty(0), np.empty(0))
    recorder = Recorder.for_run(
        stream,
        meta=plan.meta,
        events=plan.events,
        actuators=plan.actuators,
        points=points,
        first_alpha_deg=plan.start[2],
        curve=curve,
        transport=transport,
        **options,
    )
    recorder.log_plan_series(_window(plan))
    recorder.start_live(_window(plan))
    return recorder


def _window(source: PlanSource) -> PlanWindow:
    """The plan of ``source`` read forward from its first block, its fingerprint checked."""
    return PlanWindow(
        source.blocks(),
        events=source.events,
        actuators=source.actuators,
        fingerprint=source.fingerprint,
    )


def _centres(source: PlanSource) -> tuple[FloatArray, FloatArray]:
    """The robot's centres of the plan of ``source``, thinned (one pass, a block held)."""
    window = _window(source)
    window.drain()
    return window.path()


def record_result(recorder: Recorder | RecorderTee | None, result: RunResult | None) -> None:
    """Record what only the planner counted: its go-backs, and any step it sent again
    that was not recorded as it went (``Recorder.record_resent``)."""
    if recorder is not None and result is not None and result.resent:
        if result.resent > recorder.resent:
            recorder.count_resends(result.resent - recorder.resent)
        recorder.note(f"{result.resent} step(s) sent again in {result.resends} go-back(s)", "WARN")
