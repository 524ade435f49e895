"""A curve of your own, from Python: plan it, run it on a board with slip, see the error.

A sine wave y = sin(x) for x from 0 to 2π, with α = 0° and Δs = 0.25, runs on
an in-process bench (the loopback wire) against a virtual board that loses 2 %
of every turn and move.  The recorder logs the run live; the review shows how
far the board's measured pose drifted from the curve (the tracking error) next
to the planned deflection ε.

    python examples/custom_curve.py --out sine.rrd
"""

from __future__ import annotations

import argparse
from pathlib import Path

import rerun as rr

from piezoviz.board import BoardConfig, VirtualBoard
from piezoviz.streaming import stream_plan
from piezoviz.viz import Recorder, default_blueprint, read_recording
from planner import ExplicitCurve, plan
from transports.base import open_transport


def main(out: Path, slip: float = 0.02) -> None:
    curve = ExplicitCurve("sin(x)", x0=0.0, x_end=6.283)
    steps = plan(curve, alpha_deg=0.0, ds=0.25, actuators=3, direction=1)
    config = BoardConfig(actuators=3, slip=slip, ack_every=1)

    stream = rr.RecordingStream("piezoviz")
    stream.save(str(out), default_blueprint=default_blueprint())
    recorder = Recorder.for_plan(stream, steps, curve=curve, transport="loopback")
    with (
        recorder,
        open_transport("loopback", "sine", "board", channel="example") as board_wire,
        open_transport("loopback", "sine", "planner", channel="example") as planner,
        VirtualBoard(board_wire, config),
    ):
        recorder.start_live(steps)
        result = stream_plan(steps, planner, observer=recorder.observe, on_note=recorder.note)
    stream.disconnect()

    total = read_recording(out).total()
    print(f"{len(steps)} events, {result.acknowledged} acknowledged")
    print(f"largest planned ε:       {total['max_error']:.4g}")
    print(f"largest tracking error:  {total['max_tracking_error']:.4g} (slip {slip:.0%})")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("sine.rrd"), help="recording to write")
    parser.add_argument("--slip", type=float, default=0.02, help="share of each step lost")
    args = parser.parse_args()
    main(args.out, args.slip)
