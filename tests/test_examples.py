"""Every example runs headless and leaves a recording that reviews."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from viz_helpers import ENV

from piezoviz.viz import read_recording

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize(
    ("script", "steps", "expect"),
    [
        ("record_and_review.py", 19, "final pose"),
        ("custom_curve.py", 61, "largest tracking error"),
        ("live_monitoring.py", 185, "185/185 steps acknowledged"),
    ],
)
def test_example_runs_and_records(tmp_path: Path, script: str, steps: int, expect: str) -> None:
    out = tmp_path / "example.rrd"
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
        cwd=tmp_path,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert expect in done.stdout
    summary = read_recording(out)
    assert not summary.truncated
    assert summary.total()["events"] == steps


def test_the_slipping_board_drifts_off_the_curve(tmp_path: Path) -> None:
    totals = {}
    for slip in ("0", "0.05"):
        out = tmp_path / f"slip{slip}.rrd"
        done = subprocess.run(
            [sys.executable, str(EXAMPLES / "custom_curve.py"), "--out", str(out), "--slip", slip],
            capture_output=True,
            text=True,
            timeout=120,
            env=ENV,
            check=False,
        )
        assert done.returncode == 0, done.stderr
        totals[slip] = read_recording(out).total()["max_tracking_error"]
    assert totals["0"] < 1e-5
    assert totals["0.05"] > 0.05
