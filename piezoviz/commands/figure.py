"""Draw a figure in the seed paper's style: the curve, its chords and the robot at each step.

From the path options (as ``plan`` takes them), or ``--from FILE.rrd``: each run
of a recording, its planned steps beside the poses the board measured (the
recording is streamed: a run of more than ~20,000 events is drawn at every k-th
step point, and every k-th the board reported on, its last always).  The
robot is drawn at every step point: its centre, its ring (``--ring`` radius,
0.3 Δs by default) and the axis of the actuator that drives the next move.
Axes are in the curve's units.  ``-o`` names the output (.svg, .png or .pdf;
repeatable).

Examples (the paper's Figs. 3, 4 and 5):
  piezoviz figure --curve "x**2" --x0 -2 --x-end 2 --alpha 120 --ds 1 -o fig3.svg
  piezoviz figure --curve "x**2" --x0 -2 --x-end 2 --alpha 120 --ds 0.1 -o fig4.svg
  piezoviz figure --curve "1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5" --x0 -4 --x-end 3 \
      --alpha 30 -o fig5.png
  piezoviz figure --from piezo-demo.rrd --bench demo/fig5 -o fig5-run.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from piezoviz.figure import MAX_PIXELS
from piezoviz.options.curve import add_curve_arguments
from piezoviz.options.files import file_name, output_file
from piezoviz.options.numbers import float_in, positive_float


def _size(text: str) -> tuple[float, float]:
    try:
        w, h = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"WxH in inches, e.g. 8x5, not {text!r}") from None
    if not (0 < w <= 100 and 0 < h <= 100):
        raise argparse.ArgumentTypeError(f"WxH in inches, each 0..100, not {text!r}")
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-o",
        "--output",
        type=output_file,
        action="append",
        required=True,
        metavar="OUT",
        help="the figure file: .svg, .png or .pdf (repeatable)",
    )
    parser.add_argument(
        "--from",
        dest="recording",
        type=file_name,
        metavar="FILE.rrd",
        help="draw the runs of this recording (planned beside measured) instead of a plan",
    )
    parser.add_argument(
        "--bench", metavar="PREFIX", help="with --from: only this bench (entity prefix)"
    )
    parser.add_argument(
        "--ring", type=positive_float, metavar="R", help="ring radius (curve units)"
    )
    parser.add_argument("--title", help="the figure's title (default: the curve and its inputs)")
    parser.add_argument(
        "--size",
        type=_size,
        default=None,
        metavar="WxH",
        help="size in inches (default 8x5; 12x5 for a recorded run)",
    )
    parser.add_argument(
        "--dpi",
        type=float_in(1.0, MAX_PIXELS),
        default=None,
        metavar="N",
        help="PNG resolution (default 100)",
    )
    add_curve_arguments(parser)


def recordings_read(args: argparse.Namespace) -> list[Path]:
    """What this command reads with rerun's reader (the command line reads them guarded)."""
    return [args.recording] if args.recording is not None else []


def run(args: argparse.Namespace) -> int:
    from piezoviz.errors import UsageError
    from piezoviz.figure import (
        DEFAULT_DPI,
        DEFAULT_SIZE_IN,
        MAX_POINTS,
        RUN_SIZE_IN,
        check_output,
        check_raster,
        plan_figure,
        run_figure,
        save,
    )
    from piezoviz.notation import label_notation

    for out in args.output:
        check_output(out)
    dpi = int(args.dpi or DEFAULT_DPI)
    if args.recording is None:
        from piezoviz.options.curve import path_from_args

        path = path_from_args(args)
        size = args.size or DEFAULT_SIZE_IN
        check_raster(args.output, size, dpi)
        plan = path.plan()
        robot = path.robot
        title = args.title or (
            f"{label_notation(_describe(plan))}: α = {robot['alpha_deg']:g}°, "
            f"Δs = {robot['ds']:g}, c = {robot['actuators']}"
        )
        save(
            plan_figure(plan, path.curve, ring=args.ring, title=title, size_in=size, dpi=dpi),
            args.output,
        )
        print(
            f"drew {plan.moves} moves of {len(plan)} events to {', '.join(map(str, args.output))}"
        )
        return 0
    from piezoviz.viz.rrdfile import check_recording
    from piezoviz.viz.tables import read_events

    size = args.size or RUN_SIZE_IN
    check_raster(args.output, size, dpi)  # before the file is read: refused at once
    check_recording(args.recording)
    recording = read_events(args.recording, most=MAX_POINTS)
    runs = [r for r in recording.runs if args.bench is None or r.bench == args.bench]
    if not runs:
        benches = ", ".join(sorted({r.bench or "''" for r in recording.runs})) or "none"
        raise UsageError(
            f"piezoviz figure: no run to draw in {args.recording}"
            + (f" on bench {args.bench!r} (benches: {benches})" if args.bench else "")
        )
    if len(runs) == 1:
        outs = [list(args.output)]
    elif len(args.output) == 1:  # a file per run, named after it
        first = args.output[0]
        outs = [[first.with_name(f"{first.stem}-{_slug(r.name)}{first.suffix}")] for r in runs]
        for (out,) in outs:
            check_output(out)
    elif len(args.output) == len(runs):
        outs = [[out] for out in args.output]
    else:
        raise UsageError(
            f"piezoviz figure: {len(runs)} runs and {len(args.output)} outputs: give one -o "
            "(a file per run is named after it) or one per run"
        )
    if recording.warning:
        print(f"piezoviz: warning: {recording.path}: {recording.warning}", file=sys.stderr)
    for r, files in zip(runs, outs, strict=True):
        fig = run_figure(r, ring=args.ring, size_in=size, dpi=dpi)
        if args.title:
            fig.suptitle(args.title)
        save(fig, files)
        print(f"drew run {r.name} ({r.table.num_rows} events) to {', '.join(map(str, files))}")
    return 0


def _describe(plan: object) -> str:
    meta = dict(getattr(plan, "meta", None) or {})
    curve = meta.get("curve")
    if isinstance(curve, dict):
        return str(curve.get("curve", "curve"))
    return str(curve or "curve")


def _slug(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in name)
