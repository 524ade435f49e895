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
the file's footer written) when the block ends, also on an error.  The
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
from piezoviz.viz.sinks import SinkSpec, open_sink
from planner.events import Plan

if TYPE_CHECKING:
    import rerun as rr

    from piezoviz.plansource import PlanSource
    from piezoviz.runresult import RunResult
    from piezoviz.viz.recorder import Recorder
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
) -> Iterator[Recorder | None]:
    """A live recording of one run of ``plan`` to the sinks of ``settings`` (None: no sink
    asked for)."""
    spec = settings.sinks
    if not spec:
        yield None
        return
    from piezoviz.viz.blueprint import live_blueprints
    from piezoviz.viz.recorder import Recorder, live_interval, live_scene_rate

    layout, final = live_blueprints(viewer=spec.viewer)
    with open_sink(spec, recording_name=name, blueprint=layout, final_blueprint=final) as sink:
        if not sink.recording:  # the viewer asked for is not there (warned): run unlogged
            yield None
            return
        if sink.server is not None:
            print(f"web viewer: {sink.server.url}", flush=True)
        interval = live_interval(spec.viewer, file=spec.save is not None)
        scene_rate = live_scene_rate(spec.viewer, file=spec.save is not None)
        if isinstance(plan, Plan):
            recorder = Recorder.for_plan(
                sink.stream,
                plan,
                curve=settings.curve,
                transport=settings.transport,
                speed=settings.speed,
                turn_rate=settings.turn_rate,
                interval=interval,
                scene_rate=scene_rate,
            )
        else:
            recorder = _source_recorder(sink.stream, settings, plan, interval, scene_rate)
        with recorder:
            if isinstance(plan, Plan):
                recorder.start_live(plan)
            else:  # one pass for its series and path, another for the steps as executed
                recorder.log_plan_series(_window(plan))
                recorder.start_live(_window(plan))
            events = len(plan) if isinstance(plan, Plan) else plan.events
            recorder.note(f"{name}: {events} events")
            yield recorder


def _source_recorder(
    stream: rr.RecordingStream,
    settings: RecordingSettings,
    source: PlanSource,
    interval: float,
    scene_rate: float | None,
) -> Recorder:
    """:meth:`Recorder.for_plan` for a plan not held whole (its planned path comes later:
    :meth:`Recorder.log_plan_series`)."""
    from piezoviz.viz.recorder import Recorder

    # Without a curve the plan's centres stand for it: one pass more, thinned.
    points = _centres(source) if settings.curve is None else (np.empty(0), np.empty(0))
    return Recorder.for_run(
        stream,
        meta=source.meta,
        events=source.events,
        actuators=source.actuators,
        points=points,
        first_alpha_deg=source.start[2],
        curve=settings.curve,
        transport=settings.transport,
        speed=settings.speed,
        turn_rate=settings.turn_rate,
        interval=interval,
        scene_rate=scene_rate,
    )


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


def record_result(recorder: Recorder | None, result: RunResult | None) -> None:
    """Record what only the planner counted: its go-backs, and any step it sent again
    that was not recorded as it went (``Recorder.record_resent``)."""
    if recorder is not None and result is not None and result.resent:
        if result.resent > recorder.resent:
            recorder.count_resends(result.resent - recorder.resent)
        recorder.note(f"{result.resent} step(s) sent again in {result.resends} go-back(s)", "WARN")
