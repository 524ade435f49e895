"""Implicit curves: the vectorised tracer equals the scalar one, ε and max_error on them."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from implicit_helpers import steps_reference
from scipy.integrate import quad

from planner import ImplicitCurve, Plan, PlanError, implicit, plan
from planner.curves import Orientation
from planner.events import StepKind

ORIENTATIONS: tuple[Orientation | None, ...] = ("ccw", "cw", None)
SETTINGS = settings(
    max_examples=examples(15), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@dataclass(frozen=True)
class Ellipse:
    """Semi-axes a, b, turned by ``rot`` about the centre (cx, cy)."""

    a: float
    b: float
    rot: float
    cx: float
    cy: float

    def F(self) -> str:
        c, s, cx, cy = math.cos(self.rot), math.sin(self.rot), self.cx, self.cy
        u = f"((x - ({cx!r}))*({c!r}) + (y - ({cy!r}))*({s!r}))"
        v = f"(-(x - ({cx!r}))*({s!r}) + (y - ({cy!r}))*({c!r}))"
        return f"{u}**2/({self.a * self.a!r}) + {v}**2/({self.b * self.b!r}) - 1"

    def at(self, t: float) -> tuple[float, float]:
        c, s = math.cos(self.rot), math.sin(self.rot)
        u, v = self.a * math.cos(t), self.b * math.sin(t)
        return self.cx + u * c - v * s, self.cy + u * s + v * c

    def angle(self, x: float, y: float) -> float:
        """The parameter t of a point on the ellipse."""
        c, s = math.cos(self.rot), math.sin(self.rot)
        dx, dy = x - self.cx, y - self.cy
        return math.atan2((-dx * s + dy * c) / self.b, (dx * c + dy * s) / self.a)

    def arc(self, t0: float, t1: float) -> float:
        """Arc length from t0 to t1 (t1 > t0), by quadrature."""
        speed = lambda t: math.hypot(self.a * math.sin(t), self.b * math.cos(t))  # noqa: E731
        return float(quad(speed, t0, t1, epsabs=1e-13, epsrel=1e-13, limit=200)[0])


@st.composite
def rotated_ellipses(draw: st.DrawFn) -> Ellipse:
    a, b = draw(st.floats(0.5, 3)), draw(st.floats(0.5, 3))
    rot, cx, cy = draw(st.floats(0, math.pi)), draw(st.floats(-5, 5)), draw(st.floats(-5, 5))
    return Ellipse(a, b, rot, cx, cy)


@st.composite
def ellipses(draw: st.DrawFn) -> tuple[ImplicitCurve, float]:
    """A rotated, shifted ellipse with a start on it, an orientation and a step."""
    e = draw(rotated_ellipses())
    start = e.at(draw(st.floats(0, 2 * math.pi)))
    orientation = draw(st.sampled_from(ORIENTATIONS))
    ds = draw(st.floats(0.03, 0.3)) * min(e.a, e.b)
    return ImplicitCurve(e.F(), start=start, orientation=orientation), ds


def assert_same_points(curve: ImplicitCurve, ds: float, direction: int = 1) -> None:
    p = plan(curve, ds=ds, direction=direction)
    px, py = p.points()
    rx, ry, _ = steps_reference(curve, ds, direction=direction, max_steps=10**6)
    assert len(px) == len(rx)
    np.testing.assert_allclose(px, rx, rtol=0, atol=1e-9)
    np.testing.assert_allclose(py, ry, rtol=0, atol=1e-9)


@pytest.mark.slow
@SETTINGS
@given(ellipses(), st.sampled_from([1, -1]))
def test_vectorised_tracer_equals_the_scalar_one_on_closed_curves(
    case: tuple[ImplicitCurve, float], direction: int
) -> None:
    curve, ds = case
    assert_same_points(curve, ds, direction)


@pytest.mark.slow
@SETTINGS
@given(st.floats(-1, 1), st.floats(0.2, 2), st.floats(-2, -0.5), st.floats(0.5, 2),
       st.floats(0.005, 0.2))  # fmt: skip
def test_vectorised_tracer_equals_the_scalar_one_on_open_arcs(
    a: float, b: float, x0: float, x1: float, ds: float
) -> None:
    F = f"y - ({a!r})*x**3 - ({b!r})*x**2"

    def y(x: float) -> float:
        return a * x**3 + b * x**2

    assert_same_points(ImplicitCurve(F, start=(x0, y(x0)), end=(x1, y(x1))), ds)


@pytest.mark.slow
def test_many_solver_windows_still_equal_the_scalar_tracer(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Windows of 37 steps instead of 4096: the chain is cut, and joined, 60 times a lap.
    monkeypatch.setattr(implicit, "CHUNK", 37)
    assert_same_points(ImplicitCurve("x**2/9 + y**2 - 1", start=(3, 0)), 0.006)
    assert_same_points(ImplicitCurve("y - x**3", start=(-1, -1), end=(1.2, 1.728)), 0.004)


def test_eps_on_a_circle_is_the_sagitta_of_every_chord() -> None:
    for ds in (0.3, 0.01, 1e-4):
        p = plan(ImplicitCurve("x**2 + y**2 - 1", start=(1, 0)), ds=ds)
        eps = p.error[p.kind == StepKind.MOVE]
        sagitta = 1 - math.sqrt(1 - ds * ds / 4)
        np.testing.assert_allclose(eps, sagitta, rtol=1e-6, atol=1e-15)


@pytest.mark.slow
@SETTINGS
@given(ellipses(), st.floats(1e-4, 1e-2))
def test_max_error_bounds_every_chord_on_implicit_curves(
    case: tuple[ImplicitCurve, float], max_error: float
) -> None:
    curve, ds = case
    ds *= 3  # larger steps, so that max_error shortens some
    p = plan(curve, ds=ds, max_error=max_error)
    moves = p.kind == StepKind.MOVE
    assert np.all(p.error[moves] <= max_error * (1 + 1e-9))
    assert np.all(p.ds[moves] <= ds * (1 + 1e-12))
    px, py = p.points()
    np.testing.assert_allclose(curve.value(px, py), 0, atol=1e-9)
    np.testing.assert_allclose(np.hypot(np.diff(px), np.diff(py)), p.ds[moves], rtol=1e-9)


def test_max_error_shortens_steps_where_the_curve_bends() -> None:
    # An ellipse bends most at the ends of its long axis: the steps are shortest there.
    p = plan(ImplicitCurve("x**2/4 + y**2 - 1", start=(2, 0)), ds=0.5, max_error=0.01)
    moves = p.kind == StepKind.MOVE
    assert p.error[moves].max() <= 0.01
    x_end = np.abs(p.x[moves])
    assert p.ds[moves][x_end > 1.9].max() < 0.25 < p.ds[moves][x_end < 0.5].min()


@pytest.mark.parametrize(
    ("curve", "message"),
    [
        (ImplicitCurve("y - x**2", start=(0, 0)), r"an open curve needs --end"),
        (ImplicitCurve("y - x", start=(0, 0)), r"length of [0-9.e+]+ \(curve units; the bound"),
        (
            ImplicitCurve("y - x**2", start=(0, 0), end=(-1, 1), orientation="cw"),
            r"without reaching its end point; check --end and the orientation",
        ),
    ],
)
def test_an_open_curve_without_a_reachable_end_is_refused_before_any_step(
    curve: ImplicitCurve, message: str
) -> None:
    # The default bound (2e7 steps of Δs = 1) is reached by a coarse trace whose step
    # doubles: a few dozen nodes, not 2e7 (pytest would wait minutes otherwise).
    with pytest.raises(PlanError, match=message):
        plan(curve)


@pytest.mark.parametrize("laps", [1_000.0, 1e18])
def test_more_laps_than_the_step_bound_allows_are_refused_from_one_lap(laps: float) -> None:
    """The bound is checked against laps × one traced lap, not by tracing every lap
    (1e18 laps traced the circle for its whole budget: minutes in scalar Python)."""
    circle = ImplicitCurve("x**2 + y**2 - 1", start=(1, 0), laps=laps)
    refusal = rf"^{re.escape(f'{laps:g}')} laps of .* are \S+ long"
    with pytest.raises(PlanError, match=refusal) as refused:
        plan(circle, ds=0.1, max_steps=1_000)
    length = float(str(refused.value).split(" are ")[1].split()[0])
    assert length == pytest.approx(laps * 2 * math.pi, rel=0.01)


def test_laps_within_the_bound_still_go_round_that_many_times() -> None:
    p = plan(ImplicitCurve("x**2 + y**2 - 1", start=(1, 0), laps=3), ds=0.01, max_steps=10_000)
    moves = int(np.count_nonzero(p.kind == StepKind.MOVE))
    assert moves * 0.01 == pytest.approx(3 * 2 * math.pi, abs=0.02)


@pytest.mark.slow
def test_a_coarse_many_lap_window_is_solved_whole_not_step_by_step(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # 100 laps at Δs = 0.1: a window of 4096 steps runs 65 times round.  Its guesses count
    # steps in the trace's arc length (not in node chords, 0.3 % short at 15° per node),
    # and Newton refreshes its gradient, so the window converges and the careful one-by-one
    # step is left for the last few steps before the end.
    one_by_one = 0
    careful = implicit._one_step

    def counted(*args: object) -> object:
        nonlocal one_by_one
        one_by_one += 1
        return careful(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(implicit, "_one_step", counted)
    p = plan(ImplicitCurve("x**2 + y**2 - 1", start=(1, 0), laps=100), ds=0.1)
    arc = 2 * math.asin(0.05)  # the arc of each 0.1 chord
    assert 100 * 2 * math.pi / arc - 4 < p.moves < 100 * 2 * math.pi / arc
    assert one_by_one <= 8
    px, py = p.points()
    np.testing.assert_allclose(np.hypot(px, py), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.hypot(np.diff(px), np.diff(py)), 0.1, rtol=1e-12)


@pytest.mark.slow
def test_many_laps_equal_the_scalar_tracer() -> None:
    assert_same_points(ImplicitCurve("x**2/4 + y**2 - 1", start=(2, 0), laps=12), 0.1)


def travelled_arc(e: Ellipse, start: tuple[float, float], p: Plan) -> float:
    """Arc length along the ellipse from ``start`` to the plan's last point, in its travel sense
    and counting whole laps (the plan's moves, each shorter than a quarter lap, are followed)."""
    px, py = p.points()
    t = np.unwrap([e.angle(float(x), float(y)) for x, y in zip(px, py, strict=True)])
    t0, t1 = e.angle(*start), float(t[-1] - t[0]) + e.angle(*start)
    lo, hi = min(t0, t1), max(t0, t1)
    laps, rest = divmod(hi - lo, 2 * math.pi)
    return laps * e.arc(0, 2 * math.pi) + e.arc(lo, lo + rest)


@pytest.mark.slow
@SETTINGS
@given(
    rotated_ellipses(),
    st.floats(0, 2 * math.pi),
    st.sampled_from(ORIENTATIONS),
    st.integers(0, 2),
    st.floats(0.01, 0.99),
    st.booleans(),
)
def test_a_fraction_of_a_lap_ends_that_fraction_of_the_closed_curve_past_the_start(
    e: Ellipse, t: float, orientation: Orientation | None, whole: int, fraction: float,
    land: bool,
) -> None:  # fmt: skip
    laps = whole + fraction
    start = e.at(t)
    ds = 0.05 * min(e.a, e.b)
    p = plan(
        ImplicitCurve(e.F(), start=start, orientation=orientation, laps=laps),
        ds=ds, land_on_end=land,
    )  # fmt: skip
    lap = e.arc(0, 2 * math.pi)
    arc = travelled_arc(e, start, p)
    if land:  # on the arc's end, to within a millionth of a lap
        assert arc == pytest.approx(laps * lap, abs=1e-6 * lap)
    else:  # short of it by less than one step's arc
        assert laps * lap - 1.01 * ds * (1 + ds / min(e.a, e.b)) < arc <= laps * lap + 1e-6 * lap


@pytest.mark.slow
@settings(SETTINGS, max_examples=examples(6))
@given(
    rotated_ellipses(),
    st.lists(st.floats(0.05, 3), min_size=2, max_size=3, unique=True),
)
def test_the_number_of_moves_grows_with_the_laps(e: Ellipse, laps: list[float]) -> None:
    ds = 0.1 * min(e.a, e.b)
    moves = [plan(ImplicitCurve(e.F(), start=e.at(0), laps=n), ds=ds).moves for n in sorted(laps)]
    assert moves == sorted(moves)
    # About the laps' arc in steps (each step's arc is Δs, a little more where it bends).
    lap = e.arc(0, 2 * math.pi)
    for n, m in zip(sorted(laps), moves, strict=True):
        assert n * lap / (ds * 1.01) - 1 <= m <= n * lap / ds


@pytest.mark.parametrize("laps", [0.1, 0.5, 1.5])
def test_a_fraction_of_a_lap_is_not_rounded_up_to_whole_laps(laps: float) -> None:
    circle = ImplicitCurve("x**2 + y**2 - 100", start=(10, 0), laps=laps, orientation="ccw")
    p = plan(circle, ds=0.5, land_on_end=True)
    end = 2 * math.pi * laps
    assert (float(p.x[-1]), float(p.y[-1])) == pytest.approx(
        (10 * math.cos(end), 10 * math.sin(end)), abs=1e-6
    )
    assert p.moves == math.ceil(laps * 2 * math.pi * 10 / (20 * math.asin(0.025)))


def test_a_fraction_shorter_than_a_step_is_refused_unless_landing_on_its_end() -> None:
    circle = ImplicitCurve("x**2 + y**2 - 100", start=(10, 0), laps=1e-10, orientation="ccw")
    with pytest.raises(PlanError, match=r"^no intersection ahead of the start"):
        plan(circle, ds=0.5)
    p = plan(circle, ds=0.5, land_on_end=True)
    assert p.moves == 1
    assert float(p.y[-1]) == pytest.approx(2 * math.pi * 10 * 1e-10, rel=1e-6)


def test_a_fraction_below_the_coordinates_rounding_travels_nothing() -> None:
    circle = ImplicitCurve("x**2 + y**2 - 100", start=(10, 0), laps=1e-300)
    with pytest.raises(PlanError, match=r"^1e-300 laps of .* end on its start"):
        plan(circle, ds=0.5, land_on_end=True)
    again = ImplicitCurve("x**2 + y**2 - 100", start=(10, 0), laps=2 + 4e-16)
    assert plan(again, ds=0.5).moves == plan(replace(again, laps=2.0), ds=0.5).moves
