"""Helpers for tests of the command line run in this process (``piezoviz.cli.main``)."""

from __future__ import annotations

import pytest

from piezoviz.cli import main


def assert_usage_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """``piezoviz ARGV`` exits 2 with one line on stderr that names the command, no output."""
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"piezoviz {argv[0]}: ")
