"""`piezoviz plan` output: the block writers equal the plain per-event writers, and stream."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys
from typing import Any

import pytest

from piezoviz.plantext import summary, write_csv, write_jsonl, write_table
from planner import ExplicitCurve, ImplicitCurve, ParametricCurve, Plan, plan, plan_blocks
from planner.events import FIELDS


def reference_jsonl(p: Plan) -> str:
    """The contract, one event at a time with the json module."""
    return "".join(json.dumps(e._asdict()) + "\n" for e in p)


def reference_csv(p: Plan) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(FIELDS)
    for e in p:
        writer.writerow(["" if v is None else v for v in e])
    return out.getvalue()


def reference_table(p: Plan) -> str:
    """The table cell by cell, widths from every row (the writer before streaming)."""
    names = {None: "0", "cw": "clockwise", "ccw": "counterclockwise"}
    every = ",".join(str(j) for j in range(1, p.actuators + 1))
    header = ("i", "j", "rotation", "θmin °", "Δs / θ rad", "x", "y", "α °", "ε")
    rows = []
    for e in p:
        if e.kind == "rotate":
            rad = f"{math.radians(e.theta_deg):.6f}"
            cells = (every, names[e.direction], f"{e.theta_deg:.6f}", rad)
        elif e.kind == "move":
            cells = (str(e.actuator), "0", "0", f"{e.ds:.6g}")
        else:
            cells = ("0", "0", "0", "0")
        xy = (f"{e.x:.6f}", f"{e.y:.6f}", f"{e.alpha_deg:.4f}", f"{e.error:.3g}")
        rows.append((str(e.seq + 1), *cells, *xy))
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in [header, *rows]]
    return "\n".join(lines) + "\n" + summary(p) + "\n"


#: The longest path of PLANS (about 7,300 events).
LONG = ExplicitCurve("sin(x)", 0, 30)
PLANS = [
    (ExplicitCurve("x**2", -2, 2), {"alpha_deg": 120, "ds": 1}),
    (ExplicitCurve("-x", -3, 3), {"alpha_deg": -90, "ds": 2**0.5}),  # whole-number x and y
    (LONG, {"ds": 0.01, "actuators": 5}),
    (ParametricCurve("cos(t)", "sin(t)", 0, 2 * math.pi), {"ds": 0.5, "land_on_end": True}),
    (ImplicitCurve("x**2/4 + y**2 - 1", start=(2, 0)), {"ds": 0.05, "alpha_deg": 1e17}),
]


def parsed_jsonl(text: str) -> list[list[tuple[type, object]]]:
    return [[(type(v), v) for v in json.loads(line).values()] for line in text.splitlines()]


def parsed_csv(text: str) -> list[list[object]]:
    rows = list(csv.reader(io.StringIO(text)))
    floats = range(4, len(FIELDS))
    header: list[object] = list(rows[0])
    return [header] + [[float(c) if i in floats else c for i, c in enumerate(r)] for r in rows[1:]]


def _block_cases() -> list[Any]:
    """Every plan in blocks of 1, 333 and all; in blocks of 1 (a writer's call per event,
    milliseconds each) the long path goes to x = 3 only: the same kinds of events."""
    cases = []
    for block in (1, 333, 1 << 20):
        for i, (curve, options) in enumerate(PLANS):
            short = ExplicitCurve("sin(x)", 0, 3) if block == 1 and curve is LONG else curve
            marks = [pytest.mark.slow] if curve is LONG else []
            cases.append(
                pytest.param(short, options, block, id=f"plan{i}-block{block}", marks=marks)
            )
    return cases


@pytest.mark.slow
@pytest.mark.parametrize(("curve", "options", "block"), _block_cases())
def test_block_writers_write_what_the_per_event_writers_write(curve, options, block) -> None:  # type: ignore[no-untyped-def]
    # The same values, read back bit for bit, of the same JSON types (pyarrow's shortest
    # text may differ from Python's repr: 1.2e-05 is "0.000012", 1e-07 is "1e-7").
    whole = plan(curve, **options)
    out = io.StringIO()
    write_jsonl(plan_blocks(curve, block=block, **options), out)
    assert parsed_jsonl(out.getvalue()) == parsed_jsonl(reference_jsonl(whole))
    out = io.StringIO()
    write_csv(plan_blocks(curve, block=block, **options), out)
    assert parsed_csv(out.getvalue()) == parsed_csv(reference_csv(whole))
    out = io.StringIO()
    write_table(whole, out)
    assert out.getvalue() == reference_table(whole)


def test_every_jsonl_float_reads_back_as_the_same_float() -> None:
    p = plan(ExplicitCurve("x**3/7 - x", -2, 3), alpha_deg=33.3, ds=0.013)
    out = io.StringIO()
    write_jsonl(p, out)
    rows = [json.loads(line) for line in out.getvalue().splitlines()]
    assert len(rows) == len(p)
    for name in FIELDS[4:]:
        column = getattr(p, name)
        assert all(type(r[name]) is float for r in rows), name
        assert [r[name] for r in rows] == column.tolist(), name


def test_table_rows_of_later_blocks_are_in_the_first_blocks_columns() -> None:
    p = plan(ExplicitCurve("x**2", -2, 2), ds=0.01)
    out = io.StringIO()
    write_table(plan_blocks(ExplicitCurve("x**2", -2, 2), ds=0.01, block=100), out)
    lines = out.getvalue().splitlines()
    assert len(lines) == 1 + len(p) + 1
    assert {len(line) for line in lines[1:-1]} == {len(lines[0])}
    assert lines[-1] == summary(p)


@pytest.mark.slow
def test_plan_writes_its_first_lines_long_before_the_plan_is_made() -> None:
    # 4 M steps (about 8 M events): the first rows come while the planner still works.
    cmd = [sys.executable, "-m", "piezoviz", "plan", "--ds", "1e-6", "--format", "csv"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        header = proc.stdout.readline()
        first = proc.stdout.readline()
        assert header.strip() == ",".join(FIELDS)
        assert first.startswith("0,start,0,,")
        assert proc.poll() is None, "the planner finished before its first row was read"
    finally:
        proc.kill()
        proc.communicate(timeout=60)


@pytest.mark.parametrize("actuators", [3, 1_000, 10**9])
def test_a_turn_row_names_every_actuator_in_a_bounded_cell(actuators: int) -> None:
    """c = 10⁹ is a plan like any other: its table must not list 10⁹ numbers per turn."""
    out = io.StringIO()
    write_table(plan(ExplicitCurve("x**2", -2, 2), alpha_deg=120, ds=1, actuators=actuators), out)
    turns = [line for line in out.getvalue().splitlines() if "clockwise" in line]
    assert turns
    want = "1,2,3" if actuators == 3 else f"1..{actuators}"
    assert all(line.split()[1] == want and len(line) < 200 for line in turns)


@pytest.mark.parametrize(
    "curve",
    [
        ExplicitCurve("x**2/100", 0, 300),  # x and y grow 100-fold after the first block
        ExplicitCurve("-x**3/1000", 0, 60),  # and y gains a minus
    ],
)
def test_table_columns_hold_the_later_blocks_of_a_growing_curve(curve: ExplicitCurve) -> None:
    from piezoviz.plantext import extent

    whole = plan(curve, ds=0.5)
    out = io.StringIO()
    write_table(plan_blocks(curve, ds=0.5, block=50), out, extent=extent(curve))
    lines = out.getvalue().splitlines()
    assert len(lines) == 1 + len(whole) + 1
    assert {len(line) for line in lines[:-1]} == {len(lines[0])}
    # The cells are those of the whole plan's table, only wider.
    alone = io.StringIO()
    write_table(whole, alone)
    assert [r.split() for r in lines] == [r.split() for r in alone.getvalue().splitlines()]


@pytest.mark.slow
def test_the_plan_command_sizes_its_table_on_the_curve() -> None:
    cmd = [sys.executable, "-m", "piezoviz", "plan", "--curve", "x**2/100", "--x0", "0"]
    out = subprocess.run([*cmd, "--x-end", "300", "--ds", "0.002"], capture_output=True,
                         text=True, timeout=120, check=True)  # fmt: skip
    lines = out.stdout.splitlines()
    assert len(lines) > 2 * 65_536  # more than one block
    assert {len(line) for line in lines[:-1]} == {len(lines[0])}
