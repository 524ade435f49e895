"""Every example runs headless and leaves a recording that reviews."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from viz_helpers import ENV

from piezoviz.viz import read_recording

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
pytestmark = pytest.mark.slow  # each example is a process and a run


def run_example(
    script: str, *args: str, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """Run ``examples/<script> ARGS`` headless and capture its output."""
    return subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
        cwd=cwd,
        check=False,
    )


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
            r"^(\w+)/0x\w+: \d+ events, largest tracking error (\S+),", done.stdout, re.M
        )
    }
    assert largest.keys() == {"ideal", "slipping"}
    assert largest["ideal"] < 1e-5
    assert largest["slipping"] > 0.01
    assert (tmp_path / "tracking.png").stat().st_size > 0
    assert (tmp_path / "a.parquet").is_file()
