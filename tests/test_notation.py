"""Curve expressions in the usual notation, for figure titles (piezoviz.notation)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from piezoviz.notation import label_notation, notation
from planner.errors import PlanError
from planner.expr import Expression


@pytest.mark.parametrize(
    ("typed", "written"),
    [
        ("x**2", "x²"),
        ("x**2 + y**2 - 1", "x² + y² − 1"),
        ("1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5", "1/14·(x + 4)(x + 1)(x − 1)(x − 3) + 0.5"),
        ("3*x**2 - 2*x", "3x² − 2x"),
        ("x**-1", "x⁻¹"),
        ("x**(1/2)", "x^(1/2)"),
        ("x**2.5", "x^2.5"),
        ("(x+1)**2", "(x + 1)²"),
        ("-x**2", "−x²"),
        ("(-x)**2", "(−x)²"),
        ("x - (y - 1)", "x − (y − 1)"),
        ("x - y + 1", "x − y + 1"),
        ("x/(2*y)", "x/(2y)"),
        ("(x/2)/y", "x/2/y"),
        ("x/(y/2)", "x/(y/2)"),
        ("2*pi*t", "2πt"),
        ("2*cos(t)", "2cos(t)"),
        ("sqrt(x**2 + 1)", "√(x² + 1)"),
        ("abs(x - 1)", "|x − 1|"),
        ("atan2(y, x)", "atan2(y, x)"),
        ("x % 2", "x mod 2"),
        ("x*y", "x·y"),
        ("0.50*x", "0.50x"),  # a number as it was typed
    ],
)
def test_an_expression_is_written_as_mathematics(typed: str, written: str) -> None:
    assert notation(typed) == written


@pytest.mark.parametrize("text", ["", "a b", "x ^^ 2", "curve"])
def test_text_that_is_not_an_expression_is_left_as_it_is(text: str) -> None:
    assert notation(text) == text


def test_a_label_has_each_side_written_as_mathematics() -> None:
    assert label_notation("y = x**2") == "y = x²"
    assert label_notation("x**2+y**2-1 = 0") == "x² + y² − 1 = 0"
    assert label_notation("x(t) = cos(t); y(t) = t**2") == "x(t) = cos(t), y(t) = t²"


_LEAVES = st.sampled_from(["x", "y", "2", "0.5", "pi", "(x + 1)"])


def _expressions() -> st.SearchStrategy[str]:
    return st.recursive(
        _LEAVES,
        lambda inner: st.one_of(
            st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "**"]), inner).map(
                lambda t: f"({t[0]}) {t[1]} ({t[2]})"
            ),
            inner.map(lambda e: f"-({e})"),
            inner.map(lambda e: f"sin({e})"),
        ),
        max_leaves=8,
    )


def _evaluate(written: str, x: float, y: float) -> float:
    """The notation read back as Python (the inverse of its rules, for the test only)."""
    import re

    text = written.replace("−", "-").replace("·", "*").replace("^", "**").replace("π", "pi")
    for digit, sup in zip("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻", strict=True):
        text = text.replace(sup, f"\0{digit}")
    text = re.sub(r"((?:\0.)+)", lambda m: "**(" + m.group(1).replace("\0", "") + ")", text)
    text = re.sub(r"(\d)(?=[a-zπ(])", r"\1*", text)  # 2x, 2(, 2sin
    text = re.sub(r"\)\(", ")*(", text)
    text = re.sub(r"(?<=[xy])(?=[xy(])", "*", text)
    return float(Expression(text, ("x", "y"))(x, y))


@given(_expressions())
def test_the_notation_has_no_python_operators_and_means_the_same(typed: str) -> None:
    written = notation(typed)
    assert "**" not in written
    assert "*" not in written
    assert "-" not in written  # the minus sign, not a hyphen
    x, y = 0.7, 1.3
    try:
        want = float(Expression(typed, ("x", "y"))(x, y))
    except PlanError:  # a part without variables that is not finite: refused when typed
        assume(False)
    assume(np.isfinite(want))
    assert _evaluate(written, x, y) == pytest.approx(want, rel=1e-9, abs=1e-12)
