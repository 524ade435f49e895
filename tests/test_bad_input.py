"""Every command, the same bad input: one line on stderr, no traceback, exit 2, at once.

The commands are those ``piezoviz --help`` lists; their options are read from the
parser itself, so an option added later is walked too.  Each numeric option gets
the same table (non-numbers, empty text, NaN, infinities, negatives, zero,
out-of-range values: those its range refuses, and NaN/inf/text always); each
option with choices gets an unknown choice and an empty one; every other option
with a checked value gets an empty one.  Then the combinations no command can
honour, and the refusals whose message must name the real cause.
"""

from __future__ import annotations

import argparse
import functools
import re
import signal
import socket
import subprocess
from collections.abc import Iterator
from pathlib import Path
from types import FrameType

import pytest
from process_helpers import PIEZOVIZ

from piezoviz.cli import COMMANDS, build_parser, main
from piezoviz.options.curve import constant
from piezoviz.options.numbers import Number

#: The same bad values for every numeric option.
TABLE = ("abc", "", "nan", "inf", "-inf", "-1", "0", "0.5", "1e12", "-1e12", "99999999999999999999")
#: Refused by every numeric option, whatever its range.
ALWAYS_BAD = ("abc", "", "nan", "inf", "-inf")
#: Numeric options whose range the planner checks (before anything opens; exit 2):
#: their values reach it as plain numbers.
PLANNER_CHECKED = frozenset(
    ("--laps", "--x0", "--x-end", "--t0", "--t1")
)  # fmt: skip
#: What each command needs besides the option under test (after it, so that the
#: option is read first).
REQUIRED: dict[str, list[str]] = {
    "review": ["missing.rrd"],
    "export": ["missing.rrd"],
    "certs": ["--out", "certs-out"],
    "figure": ["-o", "fig.svg"],
}
#: A guard against a hang: a case that takes this long fails instead.
HANG_S = 30


def _listed_commands() -> list[str]:
    done = subprocess.run([*PIEZOVIZ, "--help"], capture_output=True, text=True, check=True)
    section = done.stdout.split("COMMAND\n", 1)[1].split("\noptions:", 1)[0]
    return re.findall(r"^ {4}([a-z][a-z-]*)\b", section, re.MULTILINE)


@functools.cache
def _subparsers() -> dict[str, argparse.ArgumentParser]:
    """The commands' parsers, built once: the cases only read them (main builds its own)."""
    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _action(command: str, option: str) -> argparse.Action:
    (action,) = (a for a in _subparsers()[command]._actions if a.option_strings[:1] == [option])
    return action


def _values(action: argparse.Action, value: str) -> list[str]:
    count = action.nargs if isinstance(action.nargs, int) else 1
    return [value] * count


def _numeric(action: argparse.Action) -> bool:
    return isinstance(action.type, Number) or action.type in (int, float, constant)


def _cases() -> Iterator[tuple[str, str, str]]:
    """(command, option, value) for every option of every command and every bad value."""
    for command, parser in _subparsers().items():
        for action in parser._actions:
            if not action.option_strings or action.nargs == 0:
                continue
            flag = action.option_strings[0]
            if _numeric(action):
                for value in TABLE:
                    kind = action.type
                    if isinstance(kind, Number):
                        try:
                            refused = not kind.accepts(float(value))
                        except ValueError:
                            refused = True
                        if refused or value in ALWAYS_BAD:
                            yield command, flag, value
                    elif value in ALWAYS_BAD:
                        yield command, flag, value
            elif action.choices is not None:
                yield command, flag, "nosuch"
                yield command, flag, ""
            elif action.type is not None:
                yield command, flag, ""


CASES = sorted(set(_cases()))


@pytest.fixture
def no_hang() -> Iterator[None]:
    def hung(signum: int, frame: FrameType | None) -> None:
        raise AssertionError(f"no answer within {HANG_S} s")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(HANG_S)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``argv`` in-process; it must exit 2 with one line on stderr; that line."""
    code = main(argv)
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, (argv, out, err)
    assert len(lines) == 1, (argv, err)
    assert "Traceback" not in err
    assert "internal error" not in err
    return lines[0]


@pytest.mark.slow
def test_the_walk_covers_every_listed_command() -> None:
    listed = _listed_commands()
    assert sorted(listed) == sorted(COMMANDS)
    walked = {command for command, _, _ in CASES}
    assert walked == set(listed), "a command with no checked option at all"


def test_every_numeric_option_is_range_checked_or_checked_by_the_planner() -> None:
    unchecked = {
        f"{command} {action.option_strings[0]}"
        for command, parser in _subparsers().items()
        for action in parser._actions
        if action.type in (int, float)
        and action.choices is None  # choices are checked at parse time
        and action.option_strings[0] not in PLANNER_CHECKED
    }
    assert not unchecked


@pytest.mark.usefixtures("no_hang")
@pytest.mark.parametrize(("command", "option", "value"), CASES)
def test_a_bad_value_is_one_line_and_exit_2(
    command: str,
    option: str,
    value: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    action = _action(command, option)
    line = _refused([command, option, *_values(action, value), *REQUIRED.get(command, [])], capsys)
    if option not in PLANNER_CHECKED:  # argparse names the option; the planner names its symbol
        assert f"argument {'/'.join(action.option_strings)}: " in line


@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_real_process_with_a_bad_value_prints_one_line(command: str, tmp_path: Path) -> None:
    command_, option, value = next(c for c in CASES if c[0] == command and c[2] in ("nan", ""))
    action = _action(command, option)
    argv = [command_, option, *_values(action, value), *REQUIRED.get(command, [])]
    done = subprocess.run(
        [*PIEZOVIZ, *argv],
        check=False,
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=HANG_S,
    )
    assert done.returncode == 2, done
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "Traceback" not in done.stderr


#: Combinations no command can honour: (argv, what the message says).
IMPOSSIBLE = [
    (["board", "--transport", "loopback"], "loopback reaches only this process"),
    (["stop", "--transport", "loopback"], "loopback reaches only this process"),
    (["monitor", "--transport", "loopback", "--save", "m.rrd"], "loopback reaches only"),
    (["run", "--transport", "loopback", "--board", "external"], "loopback reaches only"),
    (
        ["run", "--closed-loop", "--transport", "loopback", "--board", "external"],
        "loopback reaches",
    ),
    (["conformance", "--transport", "loopback"], "loopback transport has no board"),
    (["board", "--transport", "can"], "virtual CAN bus reaches only this process"),
    (["stop", "--transport", "can"], "virtual CAN bus reaches only this process"),
    (["monitor", "--transport", "can", "--save", "m.rrd"], "virtual CAN bus reaches only"),
    (["run", "--transport", "can", "--board", "external"], "virtual CAN bus reaches only"),
    (
        ["run", "--closed-loop", "--transport", "can", "--board", "external"],
        "virtual CAN bus reaches only",
    ),
    (["conformance", "--transport", "can"], "virtual CAN bus reaches only this process"),
    (
        ["board", "--transport", "can", "--can-interface", "virtual", "--can-channel", "x"],
        "use --can-interface remote --can-channel ws://127.0.0.1:PORT/",
    ),
    (["run", "--transport", "can", "--bench", "lab64"], "'lab64' ends in 64, and a CAN node"),
    (["dbc", "--bench", "lab100"], "'lab100' ends in 100, and a CAN node is 0..63"),
    (["board", "--transport", "can", "--connect", "tcp/127.0.0.1:1"], "--connect is a zenoh"),
    (["run", "--transport", "can", "--listen", "tcp/127.0.0.1:1"], "--listen is a zenoh"),
    (["stop", "--transport", "zenoh", "--can-node", "3"], "--can-node is a can option"),
    (["monitor", "--can-channel", "x", "--save", "m.rrd"], "--can-channel is a can option"),
    (["board", "--mode", "client", "--listen", "tcp/127.0.0.1:1"], "client (--mode client) only"),
    (["run", "--resume"], "--resume continues on an external board"),
    (["board", "--state-reset"], "--state-reset needs --state"),
    (["run", "--speed", "1", "1", "--as-fast-as-possible"], "not allowed with"),
]


@pytest.mark.usefixtures("no_hang")
@pytest.mark.parametrize(("argv", "says"), IMPOSSIBLE, ids=[" ".join(a) for a, _ in IMPOSSIBLE])
def test_an_impossible_combination_is_refused_at_once(
    argv: list[str],
    says: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    assert says in _refused(argv, capsys)


def test_python_cans_own_config_naming_the_virtual_bus_is_refused_across_processes_too(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "lab")
    line = _refused(["board", "--transport", "can"], capsys)
    assert "virtual CAN bus reaches only this process" in line
    assert "python-can-remote" in line


def test_the_message_names_the_real_cause(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert "is a directory, not a recording" in _refused(["review", str(tmp_path)], capsys)
    assert "is a directory, not a recording" in _refused(["export", str(tmp_path)], capsys)
    assert "no such recording" in _refused(["review", str(tmp_path / "gone.rrd")], capsys)
    line = _refused(["board", "--transport", "can", "--can-interface", "nosuch"], capsys)
    assert "python-can has no interface 'nosuch'" in line
    assert "virtual" in line
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        argv = ["monitor", "--serve-web", "--web-port", str(port), "--bench", "x"]
        line = _refused(argv, capsys)
    assert f"--web-port {port}: 127.0.0.1:{port} is taken" in line
    assert "$PIEZOVIZ_RENDEZVOUS" in _rendezvous_refused("tcp/", capsys)


def _rendezvous_refused(value: str, capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("PIEZOVIZ_RENDEZVOUS", value)
        return _refused(["stop", "--timeout", "0.1"], capsys)
