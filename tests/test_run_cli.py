"""Bad input on the command line of ``piezoviz board`` and ``piezoviz run``.

Every case prints one line on stderr and exits 2 (usage or input: unknown options,
bad numbers, a ``--state`` file that is not ours or cannot be read) or 1 (the run
failed: ``--resume`` with no board to resume); never a traceback, never a hang.
Most cases go through :func:`piezoviz.cli.main` in this process (fast); a few run
``python -m piezoviz`` to show the same of a real process.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from piezoviz.cli import main

PIEZOVIZ = [sys.executable, "-m", "piezoviz"]

BAD_NUMBERS = [
    *(["board", *bad] for bad in (
        ["--actuators", "0"], ["--actuators", "65"], ["--actuators", "three"],
        ["--speed", "0", "10"], ["--speed", "90"], ["--speed", "90", "-1"],
        ["--slip", "1"], ["--slip", "-0.1"], ["--noise", "-1"], ["--noise", "nan"],
        ["--noise", "1e300"], ["--amplitude", "inf"], ["--frequency", "0"], ["--seed", "1.5"],
        ["--lease", "-1"], ["--lease", "0.1"], ["--lease", "soon"], ["--lease", "inf"],
    )),
    *(["run", *bad] for bad in (
        ["--window", "0"], ["--window", "1.5"], ["--batch", "x"], ["--ack-timeout", "0"],
        ["--ack-timeout", "nan"], ["--resend-limit", "-1"], ["--board-timeout", "inf"],
        ["--board", "maybe"], ["--slip", "2"], ["--speed", "1", "0"],
    )),
]  # fmt: skip

UNKNOWN = [
    ["board", "--bogus"],
    ["board", "--board", "external"],  # an option of run, not of board
    ["board", "--state"],  # no file given
    ["run", "--bogus"],
    ["run", "--lease", "2"],  # an option of board, not of run
    ["run", "--state", "x"],
    ["run", "--resume"],  # --resume continues on an external board only
]


def one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert "internal error" not in err
    return lines[0]


@pytest.mark.parametrize("argv", BAD_NUMBERS, ids=" ".join)
def test_a_bad_number_is_one_line_and_exit_2(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    line = one_line(capsys)
    assert line.startswith(f"piezoviz {argv[0]}: argument {argv[1]}"), line


@pytest.mark.parametrize("argv", UNKNOWN, ids=" ".join)
def test_an_unknown_or_misplaced_option_is_one_line_and_exit_2(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    assert one_line(capsys).startswith("piezoviz")


def _foreign(tmp: Path) -> Path:
    path = tmp / "notes.txt"
    path.write_text("some notes of mine, not a board's state, and long enough to read\n")
    return path


def _short(tmp: Path) -> Path:
    path = tmp / "cut.state"
    path.write_bytes(b"PZB1" + bytes(20))  # our magic, but cut short
    return path


def _long(tmp: Path) -> Path:
    path = tmp / "long.state"
    path.write_bytes(b"PZB1" + bytes(100))  # our magic, but too long to be ours
    return path


def _empty(tmp: Path) -> Path:
    path = tmp / "empty.state"
    path.write_bytes(b"")  # a fresh board's file is missing, never empty
    return path


def _fifo(tmp: Path) -> Path:
    path = tmp / "pipe"
    os.mkfifo(path)
    return path


def _directory(tmp: Path) -> Path:
    return tmp


def _missing_directory(tmp: Path) -> Path:
    return tmp / "no" / "such" / "dir" / "board.state"


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (_foreign, "is not a piezoviz board state file"),
        (_short, "is not a piezoviz board state file"),
        (_long, "is not a piezoviz board state file"),
        (_empty, r"is not a piezoviz board state file \(it is empty\); --state-reset starts"),
        (_fifo, "is not a regular file"),
        (_directory, "cannot open the board state file .*: Is a directory"),
        (_missing_directory, "cannot open the board state file .*: No such file or directory"),
        (lambda _: Path("/dev/null"), "is not a regular file"),
        (lambda _: Path("/proc/board.state"), "cannot open the board state file /proc/board"),
    ],
    ids=[
        "foreign",
        "cut-short",
        "too-long",
        "empty",
        "fifo",
        "directory",
        "missing-dir",
        "dev-null",
        "proc",
    ],
)
def test_a_state_file_that_is_not_ours_or_unreadable_is_one_line_and_exit_2(
    make: object, reason: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert callable(make)
    path = make(tmp_path)
    before = path.read_bytes() if path.is_file() else None
    assert main(["board", "--transport", "loopback", "--state", str(path)]) == 2
    line = one_line(capsys)
    assert line.startswith("piezoviz board: "), line
    assert re.search(reason, line), line
    if before is not None:
        assert path.read_bytes() == before  # a file that is not ours is left as it was


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads a file whatever its mode")
def test_an_unreadable_state_file_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "board.state"
    path.write_bytes(b"")
    path.chmod(0)
    assert main(["board", "--transport", "loopback", "--state", str(path)]) == 2
    assert "cannot open the board state file" in one_line(capsys)


# loopback and the virtual CAN bus: refused (test_bad_input)
@pytest.mark.parametrize("transport", ["zenoh"])
def test_resume_with_no_board_is_one_line_and_exit_1(
    transport: str, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", "--board", "external", "--resume", "--board-timeout", "0.3"]
    assert main([*argv, "--transport", transport]) == 1
    line = one_line(capsys)
    assert line == (
        "piezoviz: no board heartbeat on bench 'bench1' within 0.3 s; is `piezoviz board` running?"
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "code"),
    [
        (["board", "--lease", "0.1"], 2),
        (["board", "--transport", "loopback", "--state", "/dev/null"], 2),
        (["run", "--window", "0"], 2),
        (["run", "--board", "external", "--resume", "--board-timeout", "0.3"], 1),
    ],
    ids=lambda value: " ".join(value) if isinstance(value, list) else f"exit {value}",
)
def test_the_same_of_a_real_process(argv: list[str], code: int) -> None:
    done = subprocess.run(
        [*PIEZOVIZ, *argv], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == code, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "Traceback" not in done.stderr
