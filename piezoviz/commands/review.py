"""Review a recording: per bench a table of its runs (events, turns, moves, ε, tracking error,
acks, resends, planned against measured, final pose) and their total, then the recording's.

Reads the ``.rrd`` with rerun's own reader.  ``--compare OTHER.rrd`` puts a
second recording beside it run by run (the same bench, else the same plan),
with the differences (other − first).  A
recording cut short (a killed process) is reviewed as far as it goes, with a
warning on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from piezoviz.options.files import recording_file

    parser.add_argument(
        "recording", type=recording_file, metavar="FILE.rrd", help="the recording to review"
    )
    parser.add_argument(
        "--compare",
        type=recording_file,
        metavar="OTHER.rrd",
        help="a second recording to compare with",
    )
    parser.add_argument(
        "--format", choices=("table", "json"), default="table", help="output format"
    )


def run(args: argparse.Namespace) -> int:
    from piezoviz.viz.review import compare_dict, format_compare, format_table, read_recording

    first = read_recording(args.recording)
    second = read_recording(args.compare) if args.compare is not None else None
    for summary in (first, second):
        if summary is not None and summary.warning:
            print(f"piezoviz: warning: {summary.path}: {summary.warning}", file=sys.stderr)
    if args.format == "json":
        out = first.as_dict() if second is None else compare_dict(first, second)
        print(json.dumps(out, indent=2, allow_nan=False, default=str))
    else:
        print(format_table(first) if second is None else format_compare(first, second))
    return 0
