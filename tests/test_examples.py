"""Every example runs headless and leaves a recording that reviews."""

from __future__ import annotations

from pathlib import Path

import pytest
from viz_helpers import run_example

from piezoviz.viz import read_recording

pytestmark = pytest.mark.slow  # each example is a process and a run


@pytest.mark.parametrize(
    ("script", "steps", "expect"),
    [
        ("record_and_review.py", 19, "final pose"),
        ("custom_curve.py", 61, "largest tracking error"),
        ("live_monitoring.py", 185, "185/185 events acknowledged"),
    ],
)
def test_example_runs_and_records(tmp_path: Path, script: str, steps: int, expect: str) -> None:
    out = tmp_path / "example.rrd"
    done = run_example(script, "--out", str(out), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert expect in done.stdout
    summary = read_recording(out)
    assert not summary.truncated
    assert summary.total()["events"] == steps


def test_the_record_and_review_example_says_its_plan_ran_on_no_board(tmp_path: Path) -> None:
    """It ended with "INCOMPLETE 0x00000000 — 0 of 19 events acknowledged"."""
    done = run_example("record_and_review.py", "--out", str(tmp_path / "t.rrd"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "INCOMPLETE" not in done.stdout
    assert "a plan of 19 events recorded without a board" in done.stdout


def test_the_slipping_board_drifts_off_the_curve(tmp_path: Path) -> None:
    totals = {}
    for slip in ("0", "0.05"):
        out = tmp_path / f"slip{slip}.rrd"
        done = run_example("custom_curve.py", "--out", str(out), "--slip", slip)
        assert done.returncode == 0, done.stderr
        totals[slip] = read_recording(out).total()["max_tracking_error"]
    assert totals["0"] < 1e-5
    assert totals["0.05"] > 0.05


def test_the_analysis_example_reads_the_parquet_export(tmp_path: Path) -> None:
    import re

    done = run_example("analysis.py", "--out", str(tmp_path / "a.rrd"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    largest = {
        m.group(1): float(m.group(2))
        for m in re.finditer(
            r"^(\w+)/0x\w+: 111 events, 111 measured, largest tracking error (\S+),",
            done.stdout,
            re.M,
        )
    }
    assert largest.keys() == {"ideal", "slipping"}
    assert largest["ideal"] < 1e-5
    assert largest["slipping"] > 0.01
    assert (tmp_path / "tracking.png").stat().st_size > 0
    assert (tmp_path / "a.parquet").is_file()
