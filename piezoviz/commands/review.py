"""Review a recording: per bench a table of its runs (events, turns, moves, ε, tracking error,
acks, resends, planned against measured, final pose) and their total, then the recording's.

Reads the ``.rrd`` with rerun's own reader, chunk by chunk (a recording of any
length in the same memory).  ``review A --compare B`` (or ``review --compare A
B``) puts B beside A run by run (the same bench, else the same plan): A is the
*first*, B the *second*, and each difference is second − first.  A recording
cut short (a killed process) is reviewed as far as it goes, with a warning on
stderr.  A progress bar goes to stderr at a terminal.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from piezoviz.options.files import recording_file
    from piezoviz.options.progress import add_progress_argument

    parser.add_argument(
        "recording",
        type=recording_file,
        nargs="?",
        metavar="FILE.rrd",
        help="the recording to review (the first of a comparison)",
    )
    parser.add_argument(
        "--compare",
        type=recording_file,
        nargs="+",
        metavar="OTHER.rrd",
        help="compare with OTHER.rrd (the second); `--compare A B` compares A (first) with B",
    )
    parser.add_argument(
        "--format", choices=("table", "json"), default="table", help="output format"
    )
    add_progress_argument(parser)


def recordings_read(args: argparse.Namespace) -> list[Path]:
    """What this command reads with rerun's reader (the command line reads them guarded)."""
    return ([args.recording] if args.recording is not None else []) + (args.compare or [])


def run(args: argparse.Namespace) -> int:
    from piezoviz.errors import UsageError
    from piezoviz.options.progress import progress_bar
    from piezoviz.viz.compare import compare_dict, format_compare
    from piezoviz.viz.summary import read_recording
    from piezoviz.viz.summary_text import format_table

    files = ([args.recording] if args.recording is not None else []) + (args.compare or [])
    if not files:
        raise UsageError("piezoviz review: give a recording (FILE.rrd)")
    if args.compare is not None and len(files) != 2:
        raise UsageError(
            f"piezoviz review: --compare compares two recordings, not {len(files)}: "
            "`review A --compare B` or `review --compare A B`"
        )
    summaries = []
    for path in files:
        with progress_bar(f"reading {path.name}", wanted=not args.no_progress) as progress:
            summaries.append(read_recording(path, progress))
    for summary in summaries:
        if summary.warning:
            print(f"piezoviz: warning: {summary.path}: {summary.warning}", file=sys.stderr)
    first = summaries[0]
    second = summaries[1] if len(summaries) > 1 else None
    if args.format == "json":
        out = first.as_dict() if second is None else compare_dict(first, second)
        print(json.dumps(out, indent=2, allow_nan=False, default=str))
    else:
        print(format_table(first) if second is None else format_compare(first, second))
    return 0
