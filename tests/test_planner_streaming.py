"""A plan streamed in blocks is the whole plan, bit for bit; the solver's work is local."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples

from planner import ExplicitCurve, ImplicitCurve, ParametricCurve, Plan, plan, plan_blocks
from planner.events import FIELDS, StepKind
from planner.rotation import Carry, schedule
from planner.stepping import CHUNK

SETTINGS = settings(
    max_examples=examples(30), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
COLUMNS = FIELDS[1:]


def assert_identical(a: Plan, b: Plan) -> None:
    assert len(a) == len(b)
    assert a.first == b.first
    for name in COLUMNS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        # Bit for bit: compare the bytes, so that -0.0 and 0.0, or two NaNs, are told apart.
        assert x.tobytes() == y.tobytes(), name


def joined(blocks: list[Plan], size: int) -> Plan:
    assert all(len(b) == size for b in blocks[:-1])
    assert 1 <= len(blocks[-1]) <= size
    for a, b in itertools.pairwise(blocks):
        assert b.first == a.first + len(a)
    return Plan.concat(blocks)


CURVES = [
    (ExplicitCurve("x**2", -2, 2), {"alpha_deg": 120, "ds": 1}),  # Table 1
    (ExplicitCurve("x**2", -2, 2), {"alpha_deg": 120, "ds": 0.37, "land_on_end": True}),
    (ExplicitCurve("sin(x)", 0, 80), {"alpha_deg": 30, "ds": 0.01}),  # several solver windows
    (ExplicitCurve("x**3 - x", 1.5, -1.5), {"direction": -1, "ds": 0.05, "actuators": 4}),
    (ExplicitCurve("sin(3*x)", 0, 2), {"ds": 0.2, "max_error": 0.004}),
    (ParametricCurve("2*cos(t)", "sin(t)", 0, 2 * math.pi), {"ds": 0.003, "alpha_deg": 1e17}),
    (ImplicitCurve("x**2 + y**2 - 1", start=(1, 0)), {"ds": 0.05}),
    (
        ImplicitCurve("x**2/4 + y**2 - 1", start=(0, 1), end=(0, -1), orientation="cw"),
        {"ds": 0.2, "land_on_end": True},
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize(("curve", "options"), CURVES)
@pytest.mark.parametrize("size", [1, 2, 7, 1000, 1 << 20])
def test_streamed_blocks_join_to_the_whole_plan(curve, options, size) -> None:  # type: ignore[no-untyped-def]
    whole = plan(curve, **options)
    blocks = list(plan_blocks(curve, block=size, **options))
    assert_identical(joined(blocks, size), whole)
    # Every block is a plan of its own: seq numbers continue, events are views.
    assert blocks[0].event(0).seq == 0
    assert blocks[-1].event(-1).seq == len(whole) - 1
    assert list(itertools.chain.from_iterable(blocks)) == list(whole)


@st.composite
def smooth_curves(draw: st.DrawFn) -> ExplicitCurve:
    coeffs = [draw(st.floats(-1.5, 1.5)) for _ in range(draw(st.integers(1, 4)) + 1)]
    poly = " + ".join(f"({c!r})*x**{k}" for k, c in enumerate(coeffs))
    amp, freq = draw(st.floats(0, 1)), draw(st.floats(0.2, 3))
    x0 = draw(st.floats(-3, 1))
    return ExplicitCurve(f"{poly} + ({amp!r})*sin(({freq!r})*x)", x0, x0 + draw(st.floats(1, 4)))


@pytest.mark.slow
@SETTINGS
@given(
    smooth_curves(),
    st.floats(0.002, 0.2),
    st.floats(-1e6, 1e6),
    st.integers(1, 6),
    st.integers(1, 5000),
)
def test_streamed_equals_whole_on_random_curves(
    curve: ExplicitCurve, ds: float, alpha: float, c: int, size: int
) -> None:
    options = {"ds": ds, "alpha_deg": alpha, "actuators": c}
    whole = plan(curve, **options)  # type: ignore[arg-type]
    assert_identical(joined(list(plan_blocks(curve, block=size, **options)), size), whole)  # type: ignore[arg-type]


@settings(max_examples=examples(200), deadline=None)
@given(
    st.lists(st.floats(0, 360, exclude_max=True), min_size=1, max_size=60),
    st.floats(0, 360, exclude_max=True),
    st.integers(1, 8),
    st.sampled_from([1e-9, 0.5, 5.0]),
    st.lists(st.integers(1, 60), min_size=1, max_size=6),
)
def test_schedule_in_pieces_with_its_carry_is_the_schedule_at_once(
    phi: list[float], alpha0: float, c: int, tol: float, cuts: list[int]
) -> None:
    angles = np.array(phi)
    whole = schedule(angles, alpha0, c, tol)
    carry = Carry.start(alpha0)
    parts = []
    start = 0
    for n in [*cuts, len(angles)]:
        piece = angles[start : start + n]
        start += len(piece)
        if len(piece) == 0:
            continue
        s = schedule(piece, alpha0, c, tol, carry)
        assert s.carry is not None
        carry = s.carry
        parts.append(s)
    for name in ("theta_deg", "direction", "actuator", "alpha_deg", "turned"):
        got = np.concatenate([getattr(s, name) for s in parts])
        assert got.tobytes() == getattr(whole, name).tobytes(), name


def test_the_first_block_comes_before_the_rest_is_planned() -> None:
    # A long plan: the generator hands out its first block after one solver window,
    # not after the whole path (counted in evaluations of the curve, not in seconds).
    calls = 0

    def f(x: np.ndarray) -> np.ndarray:
        nonlocal calls
        calls += len(np.atleast_1d(x))
        out: np.ndarray = np.sin(x)
        return out

    blocks = plan_blocks(ExplicitCurve(f, 0, 20_000), ds=0.01, block=1000)
    before = calls
    first = next(blocks)
    assert len(first) == 1000
    # 2.4 M steps to come; one window costs a few hundred evaluations per step of it.
    assert calls - before < 400 * CHUNK
    blocks.close()


@pytest.mark.parametrize(
    ("expr", "x0", "x1", "ds"),
    [
        ("x**2", 1.0, 1.004, 4e-7),  # Δs = 1e-7 of the extent of [-2, 2]: no cliff
        ("x**2", -2.0, -1.999, 4e-8),  # coordinates near (−2, 4)
        ("sin(x)", 99_990.0, 100_000.0, 0.01),  # far from the origin
    ],
)
def test_tiny_steps_far_from_the_origin_keep_the_laws(
    expr: str, x0: float, x1: float, ds: float
) -> None:
    f = ExplicitCurve(expr, x0, x1)
    p = plan(f, ds=ds)
    px, py = p.points()
    scale = float(max(np.abs(px).max(), np.abs(py).max()))
    ulp = 2.2e-16 * scale
    # Every centre on the curve, every move Δs long: to the coordinates' rounding.
    np.testing.assert_allclose(py, f.y(px), rtol=0, atol=8 * ulp)
    np.testing.assert_allclose(np.hypot(np.diff(px), np.diff(py)), ds, rtol=1e-9, atol=128 * ulp)
    # The whole range is covered: the last point is within one step of the end.
    assert abs(px[-1] - x1) <= ds
    moves = int(np.count_nonzero(p.kind == StepKind.MOVE))
    length = float(np.sum(np.hypot(np.diff(px), np.diff(py))))
    assert moves == pytest.approx(length / ds, rel=1e-6)
