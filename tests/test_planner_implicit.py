"""Implicit curves: the vectorised tracer equals the scalar one, ε and max_error on them."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from implicit_helpers import steps_reference

from planner import ImplicitCurve, PlanError, implicit, plan
from planner.curves import Orientation
from planner.events import StepKind

ORIENTATIONS: tuple[Orientation | None, ...] = ("ccw", "cw", None)
SETTINGS = settings(
    max_examples=examples(15), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@st.composite
def ellipses(draw: st.DrawFn) -> tuple[ImplicitCurve, float]:
    """A rotated, shifted ellipse with a start on it, an orientation and a step."""
    a, b = draw(st.floats(0.5, 3)), draw(st.floats(0.5, 3))
    rot, cx, cy = draw(st.floats(0, math.pi)), draw(st.floats(-5, 5)), draw(st.floats(-5, 5))
    c, s = math.cos(rot), math.sin(rot)
    u = f"((x - ({cx!r}))*({c!r}) + (y - ({cy!r}))*({s!r}))"
    v = f"(-(x - ({cx!r}))*({s!r}) + (y - ({cy!r}))*({c!r}))"
    F = f"{u}**2/({a * a!r}) + {v}**2/({b * b!r}) - 1"
    t = draw(st.floats(0, 2 * math.pi))
    start = (
        cx + a * math.cos(t) * c - b * math.sin(t) * s,
        cy + a * math.cos(t) * s + b * math.sin(t) * c,
    )
    orientation = draw(st.sampled_from(ORIENTATIONS))
    ds = draw(st.floats(0.03, 0.3)) * min(a, b)
    return ImplicitCurve(F, start=start, orientation=orientation), ds


def assert_same_points(curve: ImplicitCurve, ds: float, direction: int = 1) -> None:
    p = plan(curve, ds=ds, direction=direction)
    px, py = p.points()
    rx, ry, _ = steps_reference(curve, ds, direction=direction, max_steps=10**6)
    assert len(px) == len(rx)
    np.testing.assert_allclose(px, rx, rtol=0, atol=1e-9)
    np.testing.assert_allclose(py, ry, rtol=0, atol=1e-9)


@SETTINGS
@given(ellipses(), st.sampled_from([1, -1]))
def test_vectorised_tracer_equals_the_scalar_one_on_closed_curves(
    case: tuple[ImplicitCurve, float], direction: int
) -> None:
    curve, ds = case
    assert_same_points(curve, ds, direction)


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
