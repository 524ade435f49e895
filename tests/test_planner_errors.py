"""Bad input: a PlanError a person understands, from the library and from the command line."""

from __future__ import annotations

import math
import re
import subprocess
from fractions import Fraction

import numpy as np
import pytest
from cli_helpers import run_main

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
    """``piezoviz ARGS``, in this process (test_bad_input runs each command as a process)."""
    return run_main(*args)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["plan", "--ds", "0"], "argument --ds: expected Δs > 0, not '0'"),
        (["plan", "--ds", "abc"], "argument --ds: expected Δs > 0, not 'abc'"),
        (["plan", "--actuators", "0"], r"expected a whole number of actuators in \[1, 64\]"),
        (["plan", "--direction", "0"], r"invalid choice: 0 \(choose from 1, -1\)"),
        (["plan", "--alpha", "nan"], "expected a finite α in degrees, not 'nan'"),
        (["plan", "--x0", "2", "--x-end", "-2"], "behind the start"),
        (["plan", "--curve", "__import__('os').system('true')"], "cannot be called"),
        (["plan", "--curve", "sign(x)"], "not continuous near x = "),
        (["plan", "--curve", "log(x)"], "not finite at x = -2"),
        (["plan", "--implicit", "x**2+y**2-1"], "needs --start"),
        (["plan", "--parametric", "cos(t)"], "two expressions"),
        (["plan", "--max-steps", "2"], "bound of 2"),
        (["plan", "--max-steps", "0"], "argument --max-steps: expected an integer >= 1"),
        (["plan", "--no-such-option"], "unrecognized arguments"),
        (["plan", "--format", "xml"], "invalid choice"),
        (["no-such-command"], "invalid choice"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(args: list[str], message: str) -> None:
    assert_one_line_exit_2(cli(*args), message)


def assert_one_line_exit_2(result: subprocess.CompletedProcess[str], message: str) -> None:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert "internal error" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert re.search(message, lines[0]), lines[0]
    assert result.stdout == ""


# -- float64 only: expressions that overflow, divide by zero or leave the reals -------------


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("9**9**9", r"'9\*\*9\*\*9' overflows float64 for every x"),
        ("0/0", r"'0/0' divides by zero for every x"),
        ("1%0", r"'1%0' takes a remainder modulo zero"),
        ("x + 1/0", r"'1/0' divides by zero for every x"),
        ("10**400", r"'10\*\*400' overflows float64"),
        ("e**1000", r"'e\*\*1000' overflows float64"),
        ("(-8)**(1/3)+x", r"'\(-8\)\*\*\(1/3\)' is not a real number .*complex"),
        ("sqrt(-1)*x", r"'sqrt\(-1\)' is not a real number"),
        ("x*0**-1", r"'0\*\*-1' divides by zero"),
        ("asin(2)+x", r"'asin\(2\)' is not a real number"),
        ("1e400*x", r"the number 1e400 .* beyond float64"),
        ("1" * 400 + "*x", r"the number 1111.* beyond float64"),
    ],
)
def test_constant_sub_expressions_that_are_not_finite_are_refused_at_once(
    text: str, message: str
) -> None:
    # Every number is a float64: 9**9**9 is an overflow found at parse time, not a
    # Python big integer computed for ever.
    with pytest.raises(PlanError, match=message):
        Expression(text, ("x",))


def test_a_complex_result_is_never_truncated_to_its_real_part() -> None:
    # (-8)**(1/3) is complex in Python; in float64 it is NaN, and it is named.
    with pytest.raises(PlanError, match="not a real number"):
        plan(ExplicitCurve("(-8)**(1/3) + x", -1, 1))
    f = Expression("(x - 1)**(1/3)", ("x",))
    assert math.isnan(float(f(0.0)))
    assert "a negative number to a fractional power" in f.explain(0.0)
    assert f.explain(2.0) == ""


@pytest.mark.parametrize(
    ("curve", "message"),
    [
        (ExplicitCurve("log(x)", -1, 1), r"not finite at x = -1 .*'log\(x\)' is not a real "),
        (ExplicitCurve("1/x", -1, 1), r"not finite at x = 0 .*'1/x' divides by zero at x = 0"),
        (ExplicitCurve("exp(1000*x)", 0, 1), r"'exp\(1000\*x\)' overflows float64 at x = 0\.7"),
        (ExplicitCurve("x + 1/(x - 0.5)", 0, 1), r"'1/\(x - 0\.5\)' divides by zero at x = 0\.5"),
        (
            ParametricCurve("t", "1/(t - 0.25)", 0, 1),
            r"not finite at t = 0\.25 .*y\(t\): '1/\(t - 0\.25\)' divides by zero at t = 0\.25",
        ),
    ],
)
def test_the_sub_expression_and_the_point_where_a_curve_stops_being_finite_are_named(
    curve: ExplicitCurve | ParametricCurve, message: str
) -> None:
    with pytest.raises(PlanError, match=message):
        plan(curve, ds=0.1)


def test_implicit_f_not_finite_at_the_start_is_named() -> None:
    with pytest.raises(PlanError, match=r"not finite at the start .*'log\(x\)' .* x = -1, y = 0"):
        plan(ImplicitCurve("log(x) + y", start=(-1, 0)), ds=0.1)


# -- α of any size, starts off the curve ---------------------------------------------------


def test_a_huge_alpha_is_reduced_exactly_and_the_axes_stay_on_the_moves() -> None:
    # 1e17 is exactly 10**17, and 10**17 mod 360 = 280.
    p = plan(ExplicitCurve("x**2", -2, 2), alpha_deg=1e17, ds=0.25)
    assert p.alpha_deg[0] == 280.0
    q = plan(ExplicitCurve("x**2", -2, 2), alpha_deg=280.0, ds=0.25)
    for name in ("kind", "actuator", "direction", "theta_deg", "alpha_deg"):
        np.testing.assert_array_equal(getattr(p, name), getattr(q, name))
    for alpha in (-1e300, 1e300, -1e-300, 359.99999999999994, -720.0):
        r = plan(ExplicitCurve("x**2", -2, 2), alpha_deg=alpha, ds=0.25)
        assert 0.0 <= r.alpha_deg[0] < 360.0
        exact = float(Fraction(alpha) % 360)  # the exact residue, rounded once
        assert r.alpha_deg[0] == (0.0 if exact == 360.0 else exact)
        moves = r.kind == 2
        beta = 360.0 / r.actuators
        px, py = r.points()
        phi = np.degrees(np.arctan2(np.diff(py), np.diff(px)))
        axis = r.alpha_deg[moves] + beta * (r.actuator[moves] - 1)
        assert np.all(np.abs((axis - phi + 180) % 360 - 180) < 1e-9)


@pytest.mark.parametrize(
    ("curve", "message"),
    [
        (
            ImplicitCurve("x**2 + y**2 - 1", start=(100, 0)),
            r"the start \(100, 0\) is 99 from the curve .* within one step Δs = 0\.1",
        ),
        (
            ImplicitCurve("x**2 + y**2 - 1", start=(1, 0), end=(0, -3)),
            r"the end \(0, -3\) is 2 from the curve .*\(0, -1\)",
        ),
    ],
)
def test_an_implicit_start_or_end_off_the_curve_is_refused_with_its_distance(
    curve: ImplicitCurve, message: str
) -> None:
    with pytest.raises(PlanError, match=message):
        plan(curve, ds=0.1)
    # Within one step it is projected onto the curve.
    near = ImplicitCurve("x**2 + y**2 - 1", start=(1.05, 0))
    p = plan(near, ds=0.1)
    assert p.x[0] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["plan", "--curve", "9**9**9"], r"'9\*\*9\*\*9' overflows float64"),
        (["plan", "--curve", "0/0"], r"'0/0' divides by zero"),
        (["plan", "--curve", "1%0"], r"'1%0' takes a remainder modulo zero"),
        (["plan", "--curve", "x + 1/0"], r"'1/0' divides by zero"),
        (["plan", "--curve", "10**400"], r"'10\*\*400' overflows float64"),
        (["plan", "--curve", "e**1000"], r"'e\*\*1000' overflows float64"),
        (["plan", "--curve", "(-8)**(1/3)+x"], r"is not a real number"),
        (["plan", "--curve", "1/(x-0.5)"], r"'1/\(x-0\.5\)' divides by zero at x = 0\.5"),
        (["plan", "--x0", "2*pi*q"], r"argument --x0: .*unknown name 'q'"),
        (["plan", "--x0", "nan"], r"'nan' .*; use numbers and the constants pi, e, tau$"),
        (["plan", "--t0", "9**9**9"], r"argument --t0: .*overflows float64"),
        (["plan", "--start", "1,2,3", "--implicit", "x"], r"argument --start: expected X,Y"),
        (
            ["plan", "--implicit", "x**2+y**2-1", "--start", "100,0"],
            r"the start \(100, 0\) is 99 from the curve",
        ),
        (["plan", "--ds", "-1"], r"argument --ds: expected Δs > 0, not '-1'"),
        (["plan", "-x"], r"unrecognized arguments: -x"),
    ],
)
def test_cli_hostile_expressions_are_one_line_and_exit_2(args: list[str], message: str) -> None:
    assert_one_line_exit_2(cli(*args), message)


def test_cli_ranges_and_points_take_constant_expressions_and_leading_minus() -> None:
    csv_out = ["--land-on-end", "--format", "csv"]
    lap = cli("plan", "--parametric", "cos(t); sin(t)", "--t1", "2*pi", "--ds", "0.5", *csv_out)
    assert lap.returncode == 0, lap.stderr
    last = lap.stdout.strip().splitlines()[-1].split(",")
    assert (float(last[6]), float(last[7])) == pytest.approx((1.0, 0.0), abs=1e-12)
    half = cli(
        "plan", "--implicit", "x**2+y**2-1", "--start", "cos(0), sin(0)", "--end", "-1,0",
        *["--ds", "0.1"], *csv_out,
    )  # fmt: skip
    assert half.returncode == 0, half.stderr
    last = half.stdout.strip().splitlines()[-1].split(",")
    assert (float(last[6]), float(last[7])) == pytest.approx((-1.0, 0.0), abs=1e-9)
    neg = cli(
        *["plan", "--curve", "-x", "--x0", "-1", "--x-end", "1", "--ds", "0.5", "--format", "csv"]
    )
    assert neg.returncode == 0, neg.stderr
    rows = [r.split(",") for r in neg.stdout.strip().splitlines()[1:]]
    assert all(float(r[7]) == pytest.approx(-float(r[6])) for r in rows)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["plan", "--curve", "x", "--x0", "-1e308", "--x-end", "1e308"], r"wider than float64"),
        (
            ["plan", "--parametric", "t; t", "--t0", "-1e308", "--t1", "1e308"],
            r"range of t .*wider",
        ),
        (["plan", "--t1", "inf"], r"argument --t1: .*unknown name 'inf' .*use numbers and the "),
        (["plan", "--start", "nan,0", "--implicit", "x"], r"argument --start: .*'nan'"),
        (["plan", "--implicit", "x**2+y**2", "--start", "0,0"], r"singular at the start"),
        (["plan", "--implicit", "x*y-1", "--start", "1,1"], r"an open curve needs --end"),
        (["plan", "--ds", "1e-300"], r"about 9.29e\+300 steps"),
    ],
)
def test_cli_extreme_numbers_are_one_line_and_exit_2(args: list[str], message: str) -> None:
    assert_one_line_exit_2(cli(*args), message)


@pytest.mark.parametrize(
    ("argv", "joined"),
    [
        (["plan", "--curve", "-x"], ["plan", "--curve=-x"]),
        (["plan", "--end", "-1,0", "--alpha", "-30"], ["plan", "--end=-1,0", "--alpha=-30"]),
        (["plan", "--x0", "-pi", "--ds", "0.5"], ["plan", "--x0=-pi", "--ds", "0.5"]),
        # Not a value of a curve option: left for argparse to judge.
        (["plan", "-x"], ["plan", "-x"]),
        (["plan", "--curve", "--ds", "1"], ["plan", "--curve", "--ds", "1"]),
        (["plan", "--format", "-x"], ["plan", "--format", "-x"]),
        (["plan", "--curve"], ["plan", "--curve"]),
        # After a bare "--" nothing is an option.
        (["plan", "--", "--curve", "-x"], ["plan", "--", "--curve", "-x"]),
    ],
)
def test_leading_minus_is_joined_to_its_option(argv: list[str], joined: list[str]) -> None:
    from piezoviz.options.curve import join_leading_minus

    assert join_leading_minus(argv) == joined


@pytest.mark.parametrize(
    ("args", "column", "value"),
    [
        (["--alpha", "-30"], 8, 330.0),  # α is reduced modulo 360°: the start row's α
        (["--curve", "-x**2", "--x0", "-1", "--x-end", "1"], 7, -1.0),  # the start's y
        (["--direction", "-1", "--x0", "2", "--x-end", "-2"], 6, 2.0),  # the start's x
    ],
)
def test_cli_values_with_a_leading_minus(args: list[str], column: int, value: float) -> None:
    out = cli("plan", *args, "--ds", "0.5", "--format", "csv")
    assert out.returncode == 0, out.stderr
    start = out.stdout.splitlines()[1].split(",")
    assert float(start[column]) == pytest.approx(value)


@pytest.mark.parametrize(
    ("curve", "ds", "message"),
    [
        (ExplicitCurve("1e200*x", -1, 1), 1.0, r"reaches \(-1, -1e\+200\) at x = -1: .*overflow"),
        (ParametricCurve("t", "1e160*t", 0, 1), 0.1, r"reaches \(\S+, 1.2207e\+156\) at t = 0.0"),
        (X2, 1e200, r"Δs must be at most 1e\+150"),
    ],
)
def test_coordinates_whose_squares_overflow_are_refused(
    curve: ExplicitCurve | ParametricCurve, ds: float, message: str
) -> None:
    # The step's circle equation squares coordinates: beyond 1e150 that is inf (it was an
    # OverflowError from deep inside the careful solver).
    with pytest.raises(PlanError, match=message):
        plan(curve, ds=ds)
