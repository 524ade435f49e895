"""The range-checked number types of piezoviz.options.numbers."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

import pytest
from hypothesis import given
from hypothesis import strategies as st

from piezoviz.options import numbers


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
        (numbers.seconds, "-1", "expected a number of seconds >= 0, not '-1'"),
        (numbers.positive_seconds, "0", "expected a number of seconds > 0, not '0'"),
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
