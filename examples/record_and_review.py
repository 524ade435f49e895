"""Record a plan to an .rrd file and review it, from Python.

Plans the paper's Table 1 (y = x², α = 120°, Δs = 1), logs it columnar with a
:class:`piezoviz.viz.Recorder` (the default layout stored in the file), then
reads the file back with :func:`piezoviz.viz.read_recording`, rerun's own
reader underneath, and prints what a reviewer wants first.

    python examples/record_and_review.py --out table1.rrd
    rerun table1.rrd            # where there is a screen
"""

from __future__ import annotations

import argparse
from pathlib import Path

import rerun as rr

from piezoviz.viz import Recorder, default_blueprint, read_recording
from piezoviz.viz.summary_text import format_table
from planner import ExplicitCurve, plan


def main(out: Path) -> None:
    curve = ExplicitCurve("x**2", x0=-2, x_end=2)
    steps = plan(curve, alpha_deg=120, ds=1, actuators=3, direction=1)

    stream = rr.RecordingStream("piezoviz")
    stream.save(str(out), default_blueprint=default_blueprint())
    with Recorder.for_plan(stream, steps, curve=curve, transport="none") as recorder:
        recorder.log_plan(steps)  # one send_columns per entity, not one call per step
    stream.disconnect()  # writes the file's footer

    summary = read_recording(out)
    print(format_table(summary))
    assert summary.total()["events"] == len(steps)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("table1.rrd"), help="recording to write")
    main(parser.parse_args().out)
