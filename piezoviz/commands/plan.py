"""Plan a path and print its step events: a table in the paper's columns, CSV or JSON lines.

Example (the paper's Table 1):
  piezoviz plan --curve "x**2" --x0 -2 --x-end 2 --alpha 120 --ds 1 --actuators 3 --direction 1

The plan is written as it is made, block by block, so the first lines come at
once and a plan of any length needs no more memory than one block (see
:mod:`piezoviz.plantext`).  A problem met further along the path ends the output
with one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys

from piezoviz.options.curve import add_curve_arguments, path_from_args
from piezoviz.plantext import extent, write_csv, write_jsonl, write_table


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_curve_arguments(parser)
    parser.add_argument(
        "--format",
        choices=("table", "csv", "jsonl"),
        default="table",
        help="table (the paper's columns and a summary), csv or jsonl",
    )


def run(args: argparse.Namespace) -> int:
    path = path_from_args(args)
    blocks = path.blocks()
    out = sys.stdout
    if args.format == "jsonl":
        write_jsonl(blocks, out)
    elif args.format == "csv":
        write_csv(blocks, out)
    else:
        max_events = 2 * path.robot["max_steps"] + 2
        write_table(blocks, out, extent=extent(path.curve), max_events=max_events)
    return 0
