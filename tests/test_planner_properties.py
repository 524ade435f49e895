"""Laws of the method, over random smooth curves (hypothesis)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples

from planner import ExplicitCurve, ImplicitCurve, ParametricCurve, Plan, PlanError, plan
from planner.events import Direction, StepKind
from planner.rotation import schedule, schedule_reference, theta_matrix, turn
from planner.stepping import Path, march

SETTINGS = settings(
    max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@st.composite
def smooth_curves(draw: st.DrawFn) -> tuple[str, float, float, int]:
    """A random smooth y = f(x) as an expression, with a range and a direction."""
    coeffs = [draw(st.floats(-1.5, 1.5)) for _ in range(draw(st.integers(1, 4)) + 1)]
    poly = " + ".join(f"({c!r})*x**{k}" for k, c in enumerate(coeffs))
    amp = draw(st.floats(0, 1))
    freq = draw(st.floats(0.2, 3))
    phase = draw(st.floats(-3, 3))
    expr = f"{poly} + ({amp!r})*sin(({freq!r})*x + ({phase!r}))"
    x0 = draw(st.floats(-3, 1))
    length = draw(st.floats(0.5, 4))
    d = draw(st.sampled_from([1, -1]))
    return expr, x0, x0 + d * length, d


def robot() -> st.SearchStrategy[tuple[float, float, int]]:
    return st.tuples(st.floats(0, 360, exclude_max=True), st.floats(0.05, 1.0), st.integers(1, 8))


def headings(p: Plan) -> np.ndarray:
    px, py = p.points()
    return np.degrees(np.arctan2(np.diff(py), np.diff(px))) % 360.0


def check_laws(p: Plan, f: ExplicitCurve, ds: float, c: int, alpha0: float) -> None:
    beta = 360.0 / c
    px, py = p.points()
    # Every centre lies on the curve.
    np.testing.assert_allclose(py, f.y(px), atol=1e-9 * max(1.0, float(np.abs(py).max())))
    # Every move has length Δs.
    moves = p.kind == StepKind.MOVE
    np.testing.assert_allclose(p.ds[moves], ds, rtol=1e-9)
    np.testing.assert_allclose(np.hypot(np.diff(px), np.diff(py)), ds, rtol=1e-9)
    # Walk the events: θ is the smallest entry of the paper's matrix, the turn
    # lands the chosen actuator on the heading, α is bookkept as eq. 12 says.
    phi = headings(p)
    alpha = alpha0
    k = 0
    for i in range(1, len(p)):
        if p.kind[i] == StepKind.ROTATE:
            m = theta_matrix(alpha, float(phi[k]), c)
            assert p.theta_deg[i] == pytest.approx(m.min(), abs=1e-9)
            row, col = divmod(int(np.argmin(m)), 2)
            assert p.actuator[i] == row + 1
            assert (p.direction[i] == Direction.CW) == (col == 0)
            alpha = (
                alpha - p.theta_deg[i] if p.direction[i] == Direction.CW else alpha + p.theta_deg[i]
            )
            assert (p.alpha_deg[i] - alpha) % 360 == pytest.approx(0, abs=1e-7) or (
                p.alpha_deg[i] - alpha
            ) % 360 == pytest.approx(360, abs=1e-7)
        elif p.kind[i] == StepKind.MOVE:
            j = int(p.actuator[i])
            axis = alpha + beta * (j - 1)
            off = (axis - phi[k] + 180) % 360 - 180
            assert abs(off) < 1e-6, f"move {k}: actuator {j} points {off}° off the move"
            k += 1
    # The first intersection along the path: nothing of the curve between two
    # centres leaves the circle around the first.
    xs = np.linspace(px[:-1], px[1:], 33)[1:-1]
    inside = np.hypot(xs - px[:-1], f.y(xs) - py[:-1])
    assert np.all(inside <= ds * (1 + 1e-9))
    # It stops as the paper does: the next intersection would pass the end.
    last = float(px[-1])
    path = Path(f.point, last, f.x_end, explicit=True)
    if (f.x_end - last) * np.sign(f.x_end - f.x0) > 0:
        assert march(path, last, ds) is None


@SETTINGS
@given(smooth_curves(), robot())
def test_laws_on_random_smooth_curves(
    curve: tuple[str, float, float, int], params: tuple[float, float, int]
) -> None:
    expr, x0, x1, d = curve
    alpha, ds, c = params
    f = ExplicitCurve(expr, x0, x1)
    try:
        p = plan(f, alpha_deg=alpha, ds=ds, actuators=c, direction=d)
    except PlanError as exc:
        assume("no intersection ahead" not in str(exc))
        raise
    check_laws(p, f, ds, c, alpha)


@pytest.mark.slow
@settings(max_examples=examples(25), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(smooth_curves(), st.floats(0.04, 0.3))
def test_fast_chain_equals_the_careful_march(
    curve: tuple[str, float, float, int], ds: float
) -> None:
    """The vectorised solver and the step-by-step march find the same points."""
    expr, x0, x1, d = curve
    f = ExplicitCurve(expr, x0, x1)
    p = plan(f, alpha_deg=0, ds=ds, direction=d)
    px, _ = p.points()
    path = Path(f.point, x0, x1, explicit=True)
    t = x0
    careful = [t]
    while (nxt := march(path, t, ds)) is not None:
        t = nxt[0]
        careful.append(t)
    assert len(careful) == len(px)
    np.testing.assert_allclose(px, careful, atol=1e-9)


@pytest.mark.slow
@settings(max_examples=examples(300), deadline=None)
@given(
    st.lists(st.floats(0, 360, exclude_max=True), min_size=1, max_size=40),
    st.floats(0, 360, exclude_max=True),
    st.integers(1, 12),
    st.sampled_from([1e-9, 0.5, 5.0]),  # at 0, (360 + γ − φ) rounds sub-ulp turns away
)
def test_vectorised_schedule_equals_the_papers_loop(
    phi: list[float], alpha0: float, c: int, tol: float
) -> None:
    fast = schedule(np.array(phi), alpha0, c, tol)
    slow = schedule_reference(np.array(phi), alpha0, c, tol)
    np.testing.assert_array_equal(fast.turned, slow.turned)
    np.testing.assert_allclose(fast.theta_deg, slow.theta_deg, atol=1e-9)
    turned = slow.turned
    np.testing.assert_array_equal(fast.actuator[turned], slow.actuator[turned])
    np.testing.assert_array_equal(fast.direction[turned], slow.direction[turned])
    diff = (fast.alpha_deg - slow.alpha_deg + 180) % 360 - 180
    np.testing.assert_allclose(diff, 0, atol=1e-7)


def test_ties_follow_the_matrix_order() -> None:
    # c = 3, α = 0, φ = 60: cw by 60 (actuator 2... ) and ccw by 60 tie; the paper's
    # Θ read row by row decides.
    fast = schedule(np.array([60.0]), 0.0, 3)
    slow = schedule_reference(np.array([60.0]), 0.0, 3)
    assert fast.theta_deg[0] == pytest.approx(60)
    assert (fast.actuator[0], fast.direction[0]) == (slow.actuator[0], slow.direction[0])


@settings(max_examples=examples(300), deadline=None)
@given(
    st.one_of(
        st.floats(-720, 720),
        st.sampled_from([0.0, 60.0, 90.0, 120.0, 180.0, 359.999999999, 360.0]),
    ),
    st.one_of(st.floats(-1e4, 1e4), st.sampled_from([0.0, 30.0, 120.0, 360.0, -1e-300])),
    st.integers(1, 12),
    st.sampled_from([0.0, 1e-9, 0.5, 5.0]),
)
def test_one_turn_is_the_schedule_of_one_move_bit_for_bit(
    phi: float, alpha0: float, c: int, tol: float
) -> None:
    """The closed loop's per-step turn, in floats, is the vectorised schedule's row, exactly."""
    one = dataclasses.astuple(turn(phi, alpha0, c, tol))
    row = dataclasses.astuple(schedule(np.array([phi]), alpha0, c, tol).row(0))
    assert [v.hex() if isinstance(v, float) else v for v in one] == [
        v.hex() if isinstance(v, float) else v for v in row
    ]


def test_one_turn_at_a_tie_follows_the_matrix_order() -> None:
    assert turn(60.0, 0.0, 3) == schedule(np.array([60.0]), 0.0, 3).row(0)


@pytest.mark.slow
@SETTINGS
@given(smooth_curves(), robot(), st.floats(1e-4, 1e-2))
def test_max_error_bounds_every_chord(
    curve: tuple[str, float, float, int], params: tuple[float, float, int], max_error: float
) -> None:
    expr, x0, x1, d = curve
    alpha, ds, c = params
    f = ExplicitCurve(expr, x0, x1)
    try:
        p = plan(f, alpha_deg=alpha, ds=ds, actuators=c, direction=d, max_error=max_error)
    except PlanError as exc:
        assume("no intersection ahead" not in str(exc))
        raise
    moves = p.kind == StepKind.MOVE
    assert np.all(p.error[moves] <= max_error * (1 + 1e-9))
    assert np.all(p.ds[moves] <= ds * (1 + 1e-12))
    px, py = p.points()
    np.testing.assert_allclose(py, f.y(px), atol=1e-9 * max(1.0, float(np.abs(py).max())))
    np.testing.assert_allclose(np.hypot(np.diff(px), np.diff(py)), p.ds[moves], rtol=1e-9)


def test_error_is_the_largest_distance_from_chord_to_curve() -> None:
    p = plan(ExplicitCurve("x**2", -2, 2), alpha_deg=120, ds=1)
    px, py = p.points()
    eps = p.error[p.kind == StepKind.MOVE]
    for k in range(len(px) - 1):
        xs = np.linspace(px[k], px[k + 1], 20001)
        ys = xs**2
        ax, ay, bx, by = px[k], py[k], px[k + 1], py[k + 1]
        dist = np.abs((bx - ax) * (ay - ys) - (ax - xs) * (by - ay)) / math.hypot(bx - ax, by - ay)
        assert eps[k] == pytest.approx(dist.max(), rel=1e-6)


def test_land_on_end_finishes_exactly_on_the_end_point() -> None:
    p = plan(ExplicitCurve("x**2", -2, 2), alpha_deg=120, ds=1, land_on_end=True)
    assert p.final_pose()[:2] == (2.0, 4.0)
    assert 0 < p.ds[-1] < 1
    plain = plan(ExplicitCurve("x**2", -2, 2), alpha_deg=120, ds=1)
    assert p.moves == plain.moves + 1


def test_fig4_and_fig5_follow_their_curves() -> None:
    quartic = ExplicitCurve("1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5", -4, 3)
    for curve, alpha, ds in ((ExplicitCurve("x**2", -2, 2), 120, 0.1), (quartic, 30, 1.0)):
        p = plan(curve, alpha_deg=alpha, ds=ds)
        check_laws(p, curve, ds, 3, alpha)


def test_backwards_along_x() -> None:
    f = ExplicitCurve("x**2", 2, -2)
    p = plan(f, alpha_deg=0, ds=1, direction=-1)
    check_laws(p, f, 1.0, 3, 0.0)
    px, _ = p.points()
    assert np.all(np.diff(px) < 0)


def test_implicit_circle_one_lap_with_vertical_tangents() -> None:
    circle = ImplicitCurve("x**2 + y**2 - 1", start=(1.0, 0.0))
    p = plan(circle, alpha_deg=90, ds=0.1)
    px, py = p.points()
    np.testing.assert_allclose(np.hypot(px, py), 1, atol=1e-9)
    np.testing.assert_allclose(np.hypot(np.diff(px), np.diff(py)), 0.1, rtol=1e-9)
    # Once round (2π / chord angle steps) and no further.
    step_angle = 2 * math.asin(0.05)
    assert p.moves == int(2 * math.pi / step_angle)
    angles = np.unwrap(np.arctan2(py, px))
    assert np.all(np.diff(angles) > 0)  # counterclockwise from (1, 0), by D = 1... at a vertical
    assert angles[-1] < 2 * math.pi


def test_implicit_ellipse_clockwise_to_an_end_point() -> None:
    ellipse = ImplicitCurve("x**2/4 + y**2 - 1", start=(0, 1), end=(0, -1), orientation="cw")
    p = plan(ellipse, alpha_deg=0, ds=0.2, land_on_end=True)
    px, py = p.points()
    np.testing.assert_allclose(px**2 / 4 + py**2, 1, atol=1e-9)
    assert (px[-1], py[-1]) == pytest.approx((0, -1), abs=1e-9)
    assert np.all(px[1:-1] > 0)  # clockwise from the top goes through x > 0


def test_parametric_ellipse() -> None:
    curve = ParametricCurve("2*cos(t)", "sin(t)", 0, math.pi)
    p = plan(curve, alpha_deg=0, ds=0.25)
    px, py = p.points()
    np.testing.assert_allclose(px**2 / 4 + py**2, 1, atol=1e-9)
    np.testing.assert_allclose(np.hypot(np.diff(px), np.diff(py)), 0.25, rtol=1e-9)


def test_callables_scalar_or_vectorised_give_the_same_plan() -> None:
    a = plan(ExplicitCurve(math.sin, 0, 3), ds=0.3)  # scalar only: vectorised for it
    b = plan(ExplicitCurve(np.sin, 0, 3), ds=0.3)
    c = plan(ExplicitCurve("sin(x)", 0, 3), ds=0.3)
    np.testing.assert_allclose(a.x, b.x)
    np.testing.assert_allclose(b.x, c.x)


def test_near_vertical_slopes() -> None:
    # y = sqrt(1 - x²) has vertical tangents at both ends.
    f = ExplicitCurve("sqrt(1 - x**2)", -1, 1)
    p = plan(f, alpha_deg=90, ds=0.05)
    px, py = p.points()
    np.testing.assert_allclose(np.hypot(px, py), 1, atol=1e-9)
    assert p.moves == int(math.pi / (2 * math.asin(0.025)))


def test_events_view_and_columns_agree() -> None:
    p = plan(ExplicitCurve("x**2", -2, 2), alpha_deg=120, ds=0.5)
    events = list(p)
    assert [e.seq for e in events] == list(range(len(p)))
    assert events[5] == p[5] == p.event(5 - len(p))
    again = Plan.from_events(events, actuators=p.actuators)
    for name in ("kind", "actuator", "direction", "theta_deg", "ds", "x", "y", "alpha_deg"):
        np.testing.assert_array_equal(getattr(again, name), getattr(p, name))
    with pytest.raises(ValueError, match="read-only"):
        p.x[0] = 1.0


@pytest.mark.slow
@settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from([1e-9, 1e-6, 1e-3, 1.0, 1e3, 1e6]),
    st.floats(-1.5, 1.5),
    st.floats(0.05, 0.5),
    st.booleans(),
    st.sampled_from(["offset", "origin"]),
)
def test_a_scaled_curve_gives_the_scaled_plan(
    k: float, a: float, ds: float, land: bool, where: str
) -> None:
    # The method has no length scale of its own: the curve k·f(x/k) with step k·Δs is
    # the plan of f with Δs, every point times k (and the same turns), at any k.  So
    # every tolerance is scaled to the coordinates — none is absolute, none tied to Δs.
    shift = 3.0 if where == "offset" else 0.0
    f = f"({a!r})*x**3 + x**2 - sin(3*x) + ({shift!r})"
    base = plan(ExplicitCurve(f, -1.0, 1.0), ds=ds, land_on_end=land)
    scaled_f = f"({k!r})*(({a!r})*(x/{k!r})**3 + (x/{k!r})**2 - sin(3*(x/{k!r})) + ({shift!r}))"
    scaled = plan(ExplicitCurve(scaled_f, -k, k), ds=ds * k, land_on_end=land)
    assert len(scaled) == len(base)
    np.testing.assert_array_equal(scaled.kind, base.kind)
    np.testing.assert_array_equal(scaled.actuator, base.actuator)
    bx, by = base.points()
    sx, sy = scaled.points()
    size = max(1.0, float(np.abs(by).max()))
    np.testing.assert_allclose(sx / k, bx, rtol=0, atol=1e-9 * size)
    np.testing.assert_allclose(sy / k, by, rtol=0, atol=1e-9 * size)
    np.testing.assert_allclose(scaled.theta_deg, base.theta_deg, rtol=0, atol=1e-6)
    np.testing.assert_allclose(scaled.error / k, base.error, rtol=1e-6, atol=1e-12 * size)
