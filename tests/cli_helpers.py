"""Helpers for tests of the command line run in this process (``piezoviz.cli.main``)."""

from __future__ import annotations

import io
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout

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


def run_main(*argv: str) -> subprocess.CompletedProcess[str]:
    """``piezoviz ARGV`` run in this process, its exit code and output as a process's.

    For the tests of what a command prints and returns, not of it as a process (signals,
    exit at interpreter shutdown, imports it must not pay): it saves the start of a
    Python interpreter for each.  Standard output has a byte buffer, as a process's has.
    """
    raw = io.BytesIO(), io.BytesIO()
    out, err = (io.TextIOWrapper(b, encoding="utf-8", write_through=True) for b in raw)
    with redirect_stdout(out), redirect_stderr(err):
        code = main(list(argv))
    texts = [b.getvalue().decode() for b in raw]
    return subprocess.CompletedProcess([sys.executable, "-m", "piezoviz", *argv], code, *texts)
