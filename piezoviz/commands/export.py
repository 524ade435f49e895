"""Export a recording's step events: CSV or Parquet (one row per event), or MCAP for Foxglove.

Each row holds the plan's columns (seq, kind, actuator, direction, θ, Δs, x, y,
α, ε), the planned bench time, the pose the board measured after the event,
the bench time of the ack that covered it, the tracking error and how often the event was sent
again.  MCAP holds one channel set per bench and run with Foxglove's schemas
(a scene and the robot's pose, θ/α/ε/tracking error series, the log) on the
wall clock.  The recording is read and written a batch at a time (any length
in the same memory); the output appears under its name only once whole (Ctrl-C and
SIGTERM leave none).  A recording cut short (a killed process) is exported as far as it goes, with a
warning on stderr.  A progress bar goes to stderr at a terminal.

Example:
  piezoviz export piezo-demo.rrd --format parquet -o demo.parquet
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from piezoviz.options.files import output_file, recording_file
    from piezoviz.options.progress import add_progress_argument

    parser.add_argument(
        "recording", type=recording_file, metavar="FILE.rrd", help="the recording to export"
    )
    parser.add_argument(
        "--format",
        choices=("csv", "parquet", "mcap"),
        help="output format (default: from -o's suffix, else parquet)",
    )
    parser.add_argument(
        "-o",
        "--output",
        type=output_file,
        metavar="OUT",
        help="output file (default: FILE.<format>)",
    )
    add_progress_argument(parser)


def recordings_read(args: argparse.Namespace) -> list[Path]:
    """What this command reads with rerun's reader (the command line reads them guarded)."""
    return [args.recording]


def writes_in(args: argparse.Namespace) -> list[Path]:
    """Where this command writes its output (beside the recording when no ``-o``)."""
    return [args.output.parent] if args.output is not None else []


def run(args: argparse.Namespace) -> int:
    from piezoviz.errors import UsageError
    from piezoviz.options.progress import progress_bar
    from piezoviz.signals import on_signals
    from piezoviz.viz.export import FORMATS, export

    fmt = args.format
    if fmt is None:
        suffix = args.output.suffix.lstrip(".") if args.output is not None else ""
        fmt = suffix if suffix in FORMATS else "parquet"
        if args.output is not None and suffix not in FORMATS:
            raise UsageError(
                f"piezoviz export: cannot tell the format of {args.output}: give --format"
            )
    # SIGTERM as Ctrl-C: the half-written output goes, no file is left under its name.
    with (
        on_signals(),
        progress_bar(f"exporting {args.recording.name}", wanted=not args.no_progress) as progress,
    ):
        out, written = export(args.recording, fmt, args.output, progress)
    if written.warning:
        print(f"piezoviz: warning: {args.recording}: {written.warning}", file=sys.stderr)
    runs = len(written.runs)
    print(
        f"exported {written.rows} events of {runs} run{'s' if runs != 1 else ''} to {out} ({fmt})"
    )
    return 0
