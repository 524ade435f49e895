"""Logging for ``piezoviz run``: the sink options and one context around the run.

The run command adds the sink options and wraps its run::

    add_sink_arguments(parser)          # before add_transport_arguments (--connect)
    ...
    with run_recording(args, plan) as observer:
        result = stream_plan(plan, transport, observer=observer, ...)

``observer`` is None when no sink was asked for (nothing is imported or
logged then); otherwise a live :class:`~piezoviz.viz.recorder.Recorder` that
logs every ack and telemetry of the run, and is closed (its last batch sent,
the file's footer written) when the block ends, also on an error.  The
planner's own counts are only known to it: pass ``Recorder.record_resent`` as
``stream_plan``'s ``on_resend`` (each step sent again is then recorded as it
goes) and hand the result over with :func:`record_result` before the block ends.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

from piezoviz.options.sinks import open_sink, sink_from_args
from planner.events import Plan

if TYPE_CHECKING:
    from piezoviz.bench import RunResult
    from piezoviz.viz.recorder import Recorder


@contextmanager
def run_recording(
    args: argparse.Namespace, plan: Plan, *, name: str = "piezoviz run"
) -> Iterator[Recorder | None]:
    """A live recording of one run to the sinks of ``args`` (None: no sink asked for)."""
    spec = sink_from_args(args)
    if not spec:
        yield None
        return
    from piezoviz.options.curve import curve_from_args
    from piezoviz.viz.blueprint import default_blueprint
    from piezoviz.viz.recorder import Recorder, live_interval
    from piezoviz.viz.scene import NOMINAL_SPEED, NOMINAL_TURN_RATE

    # The board's pace (--speed DEG_PER_S MM_PER_S) gives the plan's bench times.
    pace = getattr(args, "speed", None)
    turn_rate, speed = (
        (float(pace[0]), float(pace[1])) if pace else (NOMINAL_TURN_RATE, NOMINAL_SPEED)
    )
    with open_sink(spec, recording_name=name, blueprint=default_blueprint()) as sink:
        if not sink.recording:  # the viewer asked for is not there (warned): run unlogged
            yield None
            return
        if sink.server is not None:
            print(f"web viewer: {sink.server.url}", flush=True)
        recorder = Recorder.for_plan(
            sink.stream,
            plan,
            curve=curve_from_args(args),
            transport=str(getattr(args, "transport", "unknown")),
            speed=speed,
            turn_rate=turn_rate,
            interval=live_interval(spec.viewer),
        )
        with recorder:
            recorder.start_live(plan)
            recorder.note(f"{name}: {len(plan)} events")
            yield recorder


def record_result(recorder: Recorder | None, result: RunResult | None) -> None:
    """Record what only the planner counted: its go-backs, and any step it sent again
    that was not recorded as it went (``Recorder.record_resent``)."""
    if recorder is not None and result is not None and result.resent:
        if result.resent > recorder.resent:
            recorder.count_resends(result.resent - recorder.resent)
        recorder.note(f"{result.resent} step(s) resent in {result.resends} go-back(s)", "WARN")
