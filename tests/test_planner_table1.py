"""The paper's Table 1, row by row, from shared/paper/table1.csv."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from planner import ExplicitCurve, plan

HERE = Path(__file__).resolve().parent
CANDIDATES = [
    HERE.parent.parent / "shared" / "paper" / "table1.csv",
    HERE / "data" / "table1.csv",
]
TABLE1 = next((p for p in CANDIDATES if p.exists()), CANDIDATES[-1])


def rows() -> list[dict[str, str]]:
    with TABLE1.open(newline="") as f:
        return list(csv.DictReader(f))


def test_table1_is_shipped_beside_the_tests() -> None:
    # The copy under tests/data must stay the paper's table.
    shipped = HERE / "data" / "table1.csv"
    assert shipped.exists()
    if CANDIDATES[0].exists():
        assert shipped.read_text() == CANDIDATES[0].read_text()


def test_reproduces_all_19_rows() -> None:
    p = plan(ExplicitCurve("x**2", x0=-2, x_end=2), alpha_deg=120, ds=1, actuators=3, direction=1)
    table = rows()
    assert len(table) == 19
    assert len(p) == 19
    for row, event in zip(table, p, strict=True):
        i = int(row["i"])
        assert event.seq == i - 1
        assert event.kind == row["kind"], f"row {i}"
        assert event.x == pytest.approx(float(row["x"]), abs=1e-5), f"row {i} x"
        assert event.y == pytest.approx(float(row["y"]), abs=1e-5), f"row {i} y"
        if row["kind"] == "rotate":
            assert row["actuators"] == "1,2,3"
            expected_dir = {"clockwise": "cw", "counterclockwise": "ccw"}[row["rotation"]]
            assert event.direction == expected_dir, f"row {i} direction"
            assert event.theta_deg == pytest.approx(float(row["theta_min_deg"]), abs=1e-5)
            assert math.radians(event.theta_deg) == pytest.approx(float(row["ds_or_rad"]), abs=1e-5)
        elif row["kind"] == "move":
            assert event.actuator == int(row["actuators"]), f"row {i} actuator"
            assert event.ds == pytest.approx(float(row["ds_or_rad"]), abs=1e-12)
            assert event.direction is None
            assert event.theta_deg == 0
        else:
            assert event.actuator == 0
            assert event.alpha_deg == 120


def test_row_12_is_the_only_clockwise_turn_and_the_actuator_changes_there() -> None:
    p = plan(ExplicitCurve("x**2", x0=-2, x_end=2), alpha_deg=120, ds=1, actuators=3)
    cw = [e.seq + 1 for e in p if e.direction == "cw"]
    assert cw == [12]
    movers = [e.actuator for e in p if e.kind == "move"]
    assert movers == [2, 2, 2, 2, 2, 3, 3, 3, 3]
    # The next move's actuator is announced on the rotate before it.
    assert p[11].actuator == 3
