"""Export a recording's step events: CSV or Parquet (one row per event), or MCAP for Foxglove.

Each row holds the plan's columns (seq, kind, actuator, direction, θ, Δs, x, y,
α, ε), the planned bench time, the pose the board measured after the event,
the bench time of the ack that covered it, the tracking error and how often the event was sent
again.  MCAP holds one channel set per bench and run with Foxglove's schemas
(a scene, θ/α/ε/tracking error series, the log).  A recording cut short (a
killed process) is exported as far as it goes, with a warning on stderr.

Example:
  piezoviz export piezo-demo.rrd --format parquet -o demo.parquet
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from piezoviz.options.files import output_file, recording_file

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


def run(args: argparse.Namespace) -> int:
    from piezoviz.errors import UsageError
    from piezoviz.viz.export import FORMATS, export

    fmt = args.format
    if fmt is None:
        suffix = args.output.suffix.lstrip(".") if args.output is not None else ""
        fmt = suffix if suffix in FORMATS else "parquet"
        if args.output is not None and suffix not in FORMATS:
            raise UsageError(
                f"piezoviz export: cannot tell the format of {args.output}: give --format"
            )
    out, recording = export(args.recording, fmt, args.output)
    if recording.warning:
        print(f"piezoviz: warning: {recording.path}: {recording.warning}", file=sys.stderr)
    runs = len(recording.runs)
    print(
        f"exported {recording.events} events of {runs} run{'s' if runs != 1 else ''} "
        f"to {out} ({fmt})"
    )
    return 0
