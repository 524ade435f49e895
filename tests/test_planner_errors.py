"""Bad input: a PlanError a person understands, from the library and from the command line."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from planner import ExplicitCurve, Expression, ImplicitCurve, ParametricCurve, PlanError, plan

X2 = ExplicitCurve("x**2", -2, 2)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"ds": 0}, "Δs must be > 0"),
        ({"ds": -1}, "Δs must be > 0"),
        ({"ds": math.nan}, "Δs must be finite"),
        ({"actuators": 0}, "at least one actuator"),
        ({"actuators": 2.5}, "whole number"),
        ({"alpha_deg": math.inf}, "α must be finite"),
        ({"alpha_deg": math.nan}, "α must be finite"),
        ({"direction": 0}, "direction D must be 1"),
        ({"direction": 2}, "direction D must be 1"),
        ({"max_error": -1.0}, "max_error must be a number > 0"),
        ({"max_steps": 3}, "more than the bound of 3"),
        ({"ds": 1e-9}, "more than the bound"),
    ],
)
def test_bad_parameters(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(PlanError, match=message):
        plan(X2, **kwargs)  # type: ignore[arg-type]


def test_end_behind_the_start() -> None:
    with pytest.raises(PlanError, match=r"end x = -2.0 is behind the start x = 2.0 for D = 1"):
        plan(ExplicitCurve("x**2", 2, -2), direction=1)
    with pytest.raises(PlanError, match="empty"):
        plan(ExplicitCurve("x**2", 1, 1))


@pytest.mark.parametrize(
    ("expr", "x0", "x1", "message"),
    [
        ("log(x)", -1, 1, r"not finite at x = -1"),
        ("1/x", -1, 1, r"not finite at x = 0 "),
        ("1/x", -1, 1.3, r"not continuous near x = [-0-9.e]+: it jumps"),
        ("sqrt(x)", -1, 1, "not finite"),
        ("sign(x - 0.3)", -1, 1, r"not continuous near x = 0\.3"),
        ("abs(x - 0.25)", -1, 1, r"not smooth near x = 0\.25"),
        ("exp(1000*x)", 0, 1, "not finite"),
    ],
)
def test_curves_the_robot_cannot_follow(expr: str, x0: float, x1: float, message: str) -> None:
    with pytest.raises(PlanError, match=message):
        plan(ExplicitCurve(expr, x0, x1), ds=0.1)


def test_no_intersection_ahead() -> None:
    with pytest.raises(PlanError, match=r"no intersection ahead of the start \(-2, 4\)"):
        plan(ExplicitCurve("x**2", -2, -1.9), ds=5)


def test_callable_that_raises() -> None:
    def broken(x: float) -> float:
        raise RuntimeError("sensor offline")

    with pytest.raises(PlanError, match="sensor offline"):
        plan(ExplicitCurve(broken, 0, 1))


def test_implicit_errors() -> None:
    with pytest.raises(PlanError, match="not on or near the curve"):
        plan(ImplicitCurve("x**2 + y**2 + 1", start=(1, 1)))  # no real points
    with pytest.raises(PlanError, match="singular"):
        plan(ImplicitCurve("x**2 - y**2", start=(0, 0)))
    with pytest.raises(PlanError, match="start again"):
        # An open curve with no end: it never returns to the start.
        plan(ImplicitCurve("y - x", start=(0, 0)), ds=0.5, max_steps=50)


def test_parametric_errors() -> None:
    with pytest.raises(PlanError, match="empty"):
        ParametricCurve("t", "t", 1, 1)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("__import__('os')", "cannot be called|unknown function"),
        ("x.__class__", "attribute access"),
        ("().__class__.__bases__[0]", "attribute access|not allowed"),
        ("open('/etc/passwd')", "unknown function 'open'"),
        ("eval('1')", "unknown function 'eval'"),
        ("x if x else 1", "IfExp"),
        ("[x for x in range(3)]", "ListComp"),
        ("lambda: 1", "Lambda"),
        ("'abc'", "not a number"),
        ("x ^ 2", "use \\*\\* for powers"),
        ("y", "unknown name 'y'"),
        ("sin", "a function needs parentheses"),
        ("sin(x, 2)", r"sin\(\) takes 1 argument"),
        ("x**", "cannot parse"),
        ("", "empty"),
        ("x" + "+x" * 2000, "characters long"),
        ("-" * 100 + "x", "nested too deeply"),
    ],
)
def test_expressions_outside_the_whitelist_are_refused(text: str, message: str) -> None:
    with pytest.raises(PlanError, match=message):
        Expression(text, ("x",))


def test_expressions_evaluate_whole_arrays() -> None:
    import numpy as np

    f = Expression("1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5", ("x",))
    xs = np.linspace(-4, 3, 5)
    np.testing.assert_allclose(f(xs), (xs + 4) * (xs + 1) * (xs - 1) * (xs - 3) / 14 + 0.5)
    g = Expression("hypot(x, y) - 1 + pi*0", ("x", "y"))
    assert float(g(np.array(3.0), np.array(4.0))) == 4.0


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "piezoviz", *args],
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["plan", "--ds", "0"], "Δs must be > 0"),
        (["plan", "--ds", "abc"], "invalid float value: 'abc'"),
        (["plan", "--actuators", "0"], "at least one actuator"),
        (["plan", "--direction", "0"], "direction D must be 1"),
        (["plan", "--alpha", "nan"], "α must be finite"),
        (["plan", "--x0", "2", "--x-end", "-2"], "behind the start"),
        (["plan", "--curve", "__import__('os').system('true')"], "cannot be called"),
        (["plan", "--curve", "sign(x)"], "not continuous near x = "),
        (["plan", "--curve", "log(x)"], "not finite at x = -2"),
        (["plan", "--implicit", "x**2+y**2-1"], "needs --start"),
        (["plan", "--parametric", "cos(t)"], "two expressions"),
        (["plan", "--max-steps", "2"], "bound of 2"),
        (["plan", "--no-such-option"], "unrecognized arguments"),
        (["plan", "--format", "xml"], "invalid choice"),
        (["no-such-command"], "invalid choice"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(args: list[str], message: str) -> None:
    result = cli(*args)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert __import__("re").search(message, lines[0]), lines[0]
    assert result.stdout == ""
