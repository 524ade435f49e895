"""The range-checked number types of piezoviz.options.numbers, and every numeric option of
every command met with the extremes (huge, beyond float64, not a number)."""

from __future__ import annotations

import argparse
import functools
import math
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from piezoviz.cli import build_parser, main
from piezoviz.options import numbers
from piezoviz.options.curve import constant, point


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e6, 1e6), st.floats(0, 1e6))
def test_float_in_accepts_exactly_the_finite_values_of_its_range(
    value: float, low: float, width: float
) -> None:
    high = low + width
    for open_low in (False, True):
        for open_high in (False, True):
            parse = numbers.float_in(low, high, open_low=open_low, open_high=open_high)
            inside = math.isfinite(value) and (value > low if open_low else value >= low)
            inside = inside and (value < high if open_high else value <= high)
            if inside:
                assert parse(repr(value)) == value
            else:
                with pytest.raises(argparse.ArgumentTypeError, match="expected a number"):
                    parse(repr(value))


@given(st.integers(-(10**30), 10**30))
def test_int_in_accepts_whole_numbers_of_its_range_only(value: int) -> None:
    parse = numbers.int_in(1, 64)
    if 1 <= value <= 64:
        assert parse(str(value)) == value
    else:
        with pytest.raises(argparse.ArgumentTypeError, match=r"in \[1, 64\]"):
            parse(str(value))


@pytest.mark.parametrize("text", ["", " ", "abc", "1.5", "nan", "inf", "-inf", "1e3", "0x10"])
def test_an_integer_is_written_as_one(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=f"not {text!r}"):
        numbers.positive_int(text)


def test_base_zero_takes_hex() -> None:
    assert numbers.int_in(0, 63, base=0)("0x3f") == 63


@pytest.mark.parametrize(
    ("parse", "text", "words"),
    [
        (numbers.positive_float, "0", "expected a positive number, not '0'"),
        (numbers.positive_float, "-1", "expected a positive number, not '-1'"),
        (numbers.non_negative_float, "-0.5", "expected a number >= 0, not '-0.5'"),
        (numbers.fraction, "1", "expected a number in [0, 1), not '1'"),
        (numbers.seconds, "-1", "expected a number of seconds in [0, 1e+07], not '-1'"),
        (numbers.positive_seconds, "0", "expected a number of seconds in (0, 1e+07], not '0'"),
        (numbers.seconds, "1e300", "expected a number of seconds in [0, 1e+07], not '1e300'"),
        (numbers.port, "65536", "expected a port (0: any free port) in [0, 65535], not '65536'"),
        (numbers.non_negative_int, "-1", "expected an integer >= 0, not '-1'"),
        (numbers.int_in(high=9), "10", "expected an integer <= 9, not '10'"),
    ],
)
def test_the_message_says_what_was_expected(
    parse: Callable[[str], object], text: str, words: str
) -> None:
    with pytest.raises(argparse.ArgumentTypeError) as caught:
        parse(text)
    assert str(caught.value) == words


def test_an_option_with_a_bad_number_is_one_argparse_error() -> None:
    parser = argparse.ArgumentParser(exit_on_error=False)
    parser.add_argument("--n", type=numbers.positive_int)
    assert parser.parse_args(["--n", "3"]).n == 3
    with pytest.raises(argparse.ArgumentError, match="expected an integer >= 1, not '0'"):
        parser.parse_args(["--n", "0"])


# -- every numeric option of every command, at the extremes ---------------------------------

#: Values no numeric option may meet with a traceback: beyond float64, huge, not numbers.
OVERFLOWING = (
    "1e309", "-1e309", "1e300", "-1e300", "99999999999999999999999", "-99999999999999999999999",
    "nan", "inf", "-inf",
)  # fmt: skip
#: The commands an accepted value is run to the end by, with what they need to run cheaply:
#: the planner's options through `plan`, a run's own (flow, internal board) through a short
#: run on the loopback wire, a figure's own through a figure.
HARNESS: dict[str, list[str]] = {
    "plan": ["--format", "csv"],
    "run": ["--transport", "loopback", "--curve", "x", "--x0", "0", "--x-end", "3"],
    "figure": ["-o", "out.svg"],
}
#: The options whose value is read only beside another.
CONTEXT: dict[str, list[str]] = {
    "--laps": ["--implicit", "x**2 + y**2 - 1", "--start", "1,0"],
    "--start": ["--implicit", "x**2 + y**2 - 1"],
    "--end": ["--implicit", "x**2 + y**2 - 1", "--start", "1,0"],
    "--t0": ["--parametric", "cos(t); sin(t)"],
    "--t1": ["--parametric", "cos(t); sin(t)"],
}


@functools.cache
def _commands() -> dict[str, argparse.ArgumentParser]:
    """Every command's parser, built once: the tests only read their actions."""
    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _spelled(action: argparse.Action, value: str) -> list[str] | None:
    """The option's arguments carrying ``value``, or None for an option that takes no number."""
    kind = action.type
    if isinstance(kind, numbers.Number) or kind in (int, float, constant):
        text = value
    elif kind is point:
        text = f"{value},{value}"
    elif getattr(kind, "__name__", "") == "_size":
        text = f"{value}x{value}"
    elif getattr(kind, "__name__", "") == "_lease":
        text = value
    else:
        return None
    count = action.nargs if isinstance(action.nargs, int) else 1
    return (
        [f"{action.option_strings[0]}={text}"]
        if count == 1
        else [action.option_strings[0]] + [text] * count
    )


def _accepts(action: argparse.Action, args: list[str]) -> bool:
    """Whether the option's parser takes these arguments (its type, then its choices)."""
    values = [args[0].split("=", 1)[1]] if len(args) == 1 else args[1:]
    parse = action.type
    assert callable(parse)
    try:
        parsed = [parse(v) for v in values]
    except (argparse.ArgumentTypeError, ValueError):
        return False
    return action.choices is None or all(v in action.choices for v in parsed)


#: Commands whose options shared with another command go to the same code: the planner's
#: options of run and figure, the board's of `board` (run's internal board takes them too).
SHARED_WITH: dict[str, str] = {"run": "plan", "figure": "plan", "board": "run"}


def _options(command: str) -> set[str]:
    return {a.option_strings[0] for a in _commands()[command]._actions if a.option_strings}


def _sweep() -> list[tuple[str, str, str]]:
    cases = []
    for command, parser in _commands().items():
        shared = _options(SHARED_WITH[command]) if command in SHARED_WITH else set()
        for action in parser._actions:
            if not action.option_strings or action.nargs == 0:
                continue
            for value in OVERFLOWING:
                args = _spelled(action, value)
                if args is None:
                    continue
                option = action.option_strings[0]
                if option in shared and _accepts(action, args):
                    continue  # run through the command it is shared with
                cases.append((command, option, value))
    return cases


SWEEP = _sweep()


def test_the_sweep_covers_every_command_with_a_number() -> None:
    swept = {command for command, _, _ in SWEEP}
    assert {"plan", "run", "figure", "board", "stop", "monitor", "conformance", "certs"} <= swept


@pytest.mark.parametrize(("command", "option", "value"), SWEEP)
def test_an_extreme_number_is_refused_at_once_or_runs_cleanly(
    command: str,
    option: str,
    value: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    (action,) = (a for a in _commands()[command]._actions if a.option_strings[:1] == [option])
    args = _spelled(action, value)
    assert args is not None
    accepted = _accepts(action, args)
    if accepted:
        assert command in HARNESS, (
            f"{command} {option} accepts {value}: give it a range the command can honour"
        )
    argv = [command, *CONTEXT.get(option, []), *args, *HARNESS.get(command, [])]
    code = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "internal error" not in err
    assert "Warning" not in err, err  # numpy's warnings are lines the user did not ask for
    if not accepted:
        assert code == 2, err
        assert err.startswith(f"piezoviz {command}: argument {option}"), err
    assert code in (0, 2), err
    if code:
        assert len(err.strip().splitlines()) == 1, err
