"""Plan a path and print its step events: a table in the paper's columns, CSV or JSON lines.

Example (the paper's Table 1):
  piezoviz plan --curve "x**2" --x0 -2 --x-end 2 --alpha 120 --ds 1 --actuators 3 --direction 1
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from typing import TextIO

from piezoviz.options.curve import add_curve_arguments, plan_from_args
from planner import FIELDS, Plan


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_curve_arguments(parser)
    parser.add_argument(
        "--format",
        choices=("table", "csv", "jsonl"),
        default="table",
        help="table (the paper's columns and a summary), csv or jsonl",
    )


def run(args: argparse.Namespace) -> int:
    p = plan_from_args(args)
    out = sys.stdout
    if args.format == "jsonl":
        write_jsonl(p, out)
    elif args.format == "csv":
        write_csv(p, out)
    else:
        write_table(p, out)
    return 0


def write_jsonl(p: Plan, out: TextIO) -> None:
    """One JSON object per event, with the contract's field names."""
    dumps = json.dumps
    out.writelines(dumps(e._asdict()) + "\n" for e in p)


def write_csv(p: Plan, out: TextIO) -> None:
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(FIELDS)
    for e in p:
        writer.writerow(["" if v is None else v for v in e])


def summary(p: Plan) -> str:
    x, y, alpha = p.final_pose()
    return (
        f"{len(p)} events: {p.rotations} turns, {p.moves} moves, "
        f"total turn {p.total_rotation_deg:.6g}°, "
        f"largest ε {p.max_error:.6g}; final pose x = {x:.6g}, y = {y:.6g}, α = {alpha:.6g}°"
    )


def write_table(p: Plan, out: TextIO) -> None:
    """The paper's Table 1 columns (i, j, rotation direction, θ_min °, Δs or θ rad, x, y), α, ε."""
    names = {None: "0", "cw": "clockwise", "ccw": "counterclockwise"}
    every = ",".join(str(j) for j in range(1, p.actuators + 1))
    header = ("i", "j", "rotation", "θmin °", "Δs / θ rad", "x", "y", "α °", "ε")
    rows = []
    for e in p:
        if e.kind == "rotate":
            cells = (
                every,
                names[e.direction],
                f"{e.theta_deg:.6f}",
                f"{math.radians(e.theta_deg):.6f}",
            )
        elif e.kind == "move":
            cells = (str(e.actuator), "0", "0", f"{e.ds:.6g}")
        else:
            cells = ("0", "0", "0", "0")
        rows.append(
            (
                str(e.seq + 1),
                *cells,
                f"{e.x:.6f}",
                f"{e.y:.6f}",
                f"{e.alpha_deg:.4f}",
                f"{e.error:.3g}",
            )
        )
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    out.write("  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True)) + "\n")
    for r in rows:
        out.write("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) + "\n")
    out.write(summary(p) + "\n")
