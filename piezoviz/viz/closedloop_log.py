"""Recording a closed-loop run: the open-loop plan, the re-planned steps, the measured poses.

:func:`closed_loop_recording` is :func:`piezoviz.viz.runlog.run_recording` for
``piezoviz run --closed-loop``: the open-loop plan is drawn as the planned path
(``world/plan/path``), the steps as they were re-planned and sent are logged
from the wire (the step records, ``world/plan/points``), the board's acks give
the measured path and the tracking error (``metrics/tracking_error``), as for
an open-loop run.  :meth:`ClosedLoopRecording.log_result` adds what only the
closed loop has, per move (on the ``step`` timeline, the move's seq):

* ``world/closed_loop/replanned`` — the re-planned centres, a line strip;
* ``metrics/closed_loop/tracking_error`` — the measured centre's distance from
  the path after the move (mm, the exact distance, not a polyline's);
* ``metrics/closed_loop/correction`` — how far the measured centre the move
  started from was off the previous target (mm), and
  ``metrics/closed_loop/correction_deg`` its α (°): what the step corrected;
* ``metrics/error`` — the planned ε of each re-planned chord (mm), which the
  wire does not carry (the live view logs the steps without it), with the
  run's id: ``review`` reads a closed-loop run's largest and RMS ε from it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Final

import numpy as np
import rerun as rr

from piezoviz.closedloop import ClosedLoopResult
from piezoviz.viz import scene
from piezoviz.viz.recorder import Recorder, live_interval, live_scene_rate
from piezoviz.viz.runlog import RecordingSettings
from piezoviz.viz.sinks import open_sink
from planner.closedloop import ClosedLoop
from planner.events import StepKind
from transports.messages import Message

REPLANNED: Final = "world/closed_loop/replanned"
TRACKING: Final = "metrics/closed_loop/tracking_error"
CORRECTION: Final = "metrics/closed_loop/correction"
CORRECTION_DEG: Final = "metrics/closed_loop/correction_deg"
REPLANNED_COLOR: Final = (255, 120, 0, 255)


class ClosedLoopRecording:
    """A live recorder of one closed-loop run, and the run's own entities afterwards."""

    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder

    def observe(self, msg: Message) -> None:
        """Every message the loop sends or receives."""
        self.recorder.observe(msg)

    def log_result(self, result: ClosedLoopResult) -> None:
        """The re-planned path, the exact tracking error and the corrections, per move."""
        rec = self.recorder
        rec.flush_live()
        executed = result.executed
        n = len(result.targets)
        if executed is None or n == 0:
            return
        seq = np.nonzero(executed.kind == StepKind.MOVE)[0].astype(np.int64)
        n = min(n, len(seq))
        seq = seq[:n]
        stream, path = rec.stream, rec.path
        stream.log(
            path(REPLANNED),
            rr.LineStrips2D([result.targets[:n]], colors=[REPLANNED_COLOR]),
            static=True,
        )
        index = [rr.TimeColumn(scene.STEP_TIMELINE, sequence=seq)]
        columns = (
            (TRACKING, result.tracking_error[:n]),
            (CORRECTION, np.hypot(result.correction[:n, 0], result.correction[:n, 1])),
            (CORRECTION_DEG, result.correction[:n, 2]),
        )
        for entity, values in columns:
            stream.send_columns(path(entity), index, rr.Scalars.columns(scalars=values))
        stream.send_columns(
            path(scene.ERROR),
            index,
            [
                *rr.Scalars.columns(scalars=result.epsilon[:n]),
                *rr.AnyValues.columns(run=np.full(n, result.run_id, dtype=np.int64)),
            ],
        )
        rec.note(
            f"closed loop: largest tracking error {result.max_tracking_error:.3g} mm over {n} "
            f"moves (look-ahead {result.look_ahead})"
        )
        rec.flush_live()


@contextmanager
def closed_loop_recording(
    settings: RecordingSettings, loop: ClosedLoop, *, name: str = "piezoviz run --closed-loop"
) -> Iterator[ClosedLoopRecording]:
    """A live recording of one closed-loop run to the sinks of ``settings`` (asked for)."""
    from piezoviz.viz.blueprint import live_blueprints

    spec = settings.sinks
    layout, final = live_blueprints(viewer=spec.viewer)
    with open_sink(spec, recording_name=name, blueprint=layout, final_blueprint=final) as sink:
        if sink.server is not None:
            print(f"web viewer: {sink.server.url}", flush=True)
        recorder = Recorder.for_plan(
            sink.stream,
            loop.planned,
            curve=settings.curve,
            transport=settings.transport,
            speed=settings.speed,
            turn_rate=settings.turn_rate,
            interval=live_interval(spec.viewer, file=spec.save is not None),
            scene_rate=live_scene_rate(spec.viewer, file=spec.save is not None),
        )
        with recorder:
            recorder.start_live(None)  # the steps are logged as they are re-planned and sent
            recorder.note(f"{name}: following {loop.curve.label} closed loop")
            yield ClosedLoopRecording(recorder)
