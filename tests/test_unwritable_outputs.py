"""Every command that writes a file refuses a target it cannot write while it parses.

A directory, a path whose parent is missing or is a file, the proc and sys
filesystems, a read-only directory: one line naming the option and why, exit 2,
nothing written and nothing opened (no wire, no rerun and its own log line).
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from cli_helpers import assert_usage_error
from process_helpers import PIEZOVIZ

from piezoviz.cli import main

#: (command line with the target, the target's suffix) for each option that writes a file.
WRITERS: dict[str, tuple[Callable[[str], list[str]], str]] = {
    "run --save": (lambda t: ["run", "--save", t], ".rrd"),
    "run --closed-loop --save": (lambda t: ["run", "--closed-loop", "--save", t], ".rrd"),
    "monitor --save": (lambda t: ["monitor", "--save", t], ".rrd"),
    "demo --save": (lambda t: ["demo", "--save", t], ".rrd"),
    "figure -o": (lambda t: ["figure", "-o", t], ".svg"),
    "export -o": (lambda t: ["export", "rec.rrd", "-o", t], ".csv"),
    "dbc -o": (lambda t: ["dbc", "--bench", "lab1", "-o", t], ".dbc"),
    "run --can-log": (lambda t: ["run", "--transport", "can", "--can-log", t], ".log"),
    "board --can-log": (lambda t: ["board", "--transport", "can", "--can-log", t], ".log"),
    "certs --out": (lambda t: ["certs", "--bench", "A", "--out", t], ""),
}


def _directory(tmp: Path, suffix: str) -> Path:
    path = tmp / f"out{suffix}"
    path.mkdir()
    return path


def _a_file(tmp: Path, suffix: str) -> Path:
    path = tmp / f"out{suffix}"
    path.write_text("mine")
    return path


TARGETS: dict[str, Callable[[Path, str], Path]] = {
    "a directory": _directory,
    "missing parent": lambda tmp, s: tmp / "no" / "such" / f"out{s}",
    "parent is a file": lambda tmp, s: _a_file(tmp, "") / f"out{s}",
    "in proc": lambda _, s: Path("/proc") / f"piezoviz-out{s}",
    "in sys": lambda _, s: Path("/sys") / f"piezoviz-out{s}",
}


def _case(writer: str, target: str) -> bool:
    """Whether ``target`` is unwritable for ``writer`` (a directory is what certs writes into;
    its missing parents it makes)."""
    return writer != "certs --out" or target not in ("a directory", "missing parent")


@pytest.mark.parametrize(
    ("writer", "target"),
    [(w, t) for w in WRITERS for t in TARGETS if _case(w, t)] + [("certs --out", "a file")],
)
def test_an_unwritable_target_is_refused_while_parsing(
    writer: str,
    target: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "rec.rrd").write_bytes(b"")  # export's recording: parsed before -o
    argv_of, suffix = WRITERS[writer]
    make = _a_file if target == "a file" else TARGETS[target]
    path = make(tmp_path, suffix)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    argv = argv_of(str(path))
    assert_usage_error(argv, capsys)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written, no probe


def test_the_refusal_says_why(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "adir.rrd").mkdir()
    for target, why in [
        (tmp_path / "adir.rrd", f": cannot write {tmp_path / 'adir.rrd'}: it is a directory"),
        (tmp_path / "no" / "x.rrd", f": no such directory: {tmp_path / 'no'}"),
        (Path("/proc/x.rrd"), ": cannot write /proc/x.rrd: no file can be created in /proc ("),
        (Path("/sys/x.rrd"), "no file can be created in /sys (Permission denied)"),
    ]:
        assert main(["run", "--save", str(target)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("piezoviz run: argument --save: "), err
        assert why in err, err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes in a read-only directory")
def test_a_read_only_directory_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        assert_usage_error(["run", "--save", str(locked / "x.rrd")], capsys)
        assert_usage_error(["figure", "-o", str(locked / "x.svg")], capsys)
    finally:
        locked.chmod(0o755)


def test_the_default_recording_of_demo_in_an_unwritable_directory_is_refused(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir("/proc")
    assert main(["demo"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "piezoviz: cannot write piezo-demo.rrd: no file can be created in /proc "
        "(No such file or directory)"
    )


def test_a_writable_target_is_still_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    existing = tmp_path / "node.dbc"
    existing.write_text("old")
    assert main(["dbc", "--bench", "lab1", "-o", str(existing)]) == 0
    assert "BO_ " in existing.read_text()
    assert [p.name for p in tmp_path.iterdir()] == ["node.dbc"]  # no probe left behind


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "monitor"])
def test_a_real_process_says_one_line_and_nothing_of_rerun(command: str, tmp_path: Path) -> None:
    (tmp_path / "adir.rrd").mkdir()
    done = subprocess.run(
        [*PIEZOVIZ, command, "--save", "adir.rrd"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert done.returncode == 2, done
    assert done.stderr == (
        f"piezoviz {command}: argument --save: cannot write adir.rrd: it is a directory\n"
    )
    assert done.stdout == ""
