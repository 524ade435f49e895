"""A run interrupted while it records (``run --save``, Ctrl-C) records what the board's
answer to the Stop reports: every step it executed, up to the step it stopped at."""

from __future__ import annotations

from pathlib import Path

import pytest
import rerun as rr

from piezoviz.board import VirtualBoard
from piezoviz.flow import FlowControl
from piezoviz.streaming import stream_plan
from piezoviz.viz import read_recording
from piezoviz.viz.recorder import Recorder
from planner import ExplicitCurve, plan
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Message


def test_a_run_stopped_while_recording_records_every_step_the_stop_reports(
    tmp_path: Path,
) -> None:
    p = plan(ExplicitCurve("sin(x)", x0=0, x_end=20), alpha_deg=0, ds=0.01)
    path = tmp_path / "stopped.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    notes: list[str] = []
    with (
        LoopbackTransport("stop1", "board", channel="stop1") as board_end,
        LoopbackTransport("stop1", "planner", channel="stop1") as planner,
        VirtualBoard(board_end),
        Recorder.for_plan(stream, p, interval=3600.0) as recorder,
    ):
        recorder.start_live(p)

        interrupted: list[int] = []

        def observe(msg: Message) -> None:
            recorder.observe(msg)
            if isinstance(msg, Ack) and msg.seq >= 500 and not interrupted:
                interrupted.append(msg.seq)
                raise KeyboardInterrupt  # Ctrl-C, the board well into its window

        with pytest.raises(KeyboardInterrupt):
            stream_plan(
                p,
                planner,
                FlowControl(window=512, batch=16),
                observer=observe,
                on_note=notes.append,
            )
    stream.disconnect()
    (said,) = [n for n in notes if n.startswith("stopped the board")]
    stopped_at = int(said.rsplit(" ", 1)[1])
    (run,) = read_recording(path).runs
    assert (run.acked, run.events) == (stopped_at + 1, stopped_at + 1), said
