"""The closed loop: each step planned from the board's measured pose."""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import random
import threading
import time
import warnings
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from viz_helpers import column as column_of
from viz_helpers import piezoviz, read_columns, static_entities

from piezoviz.board import BoardConfig, NoiseModel, VirtualBoard, motion
from piezoviz.cli import main
from piezoviz.closedloop import ClosedLoopResult, run_closed_loop
from piezoviz.flow import FlowControl
from piezoviz.ports import free_port
from piezoviz.runresult import BenchError
from piezoviz.streaming import stream_plan
from piezoviz.viz import read_recording
from piezoviz.viz.tables import read_events
from planner import ExplicitCurve, ImplicitCurve, ParametricCurve, PlanError
from planner.closedloop import ClosedLoop, OffPathError, _nearest, _nearest_one, _remembering
from planner.stepping import Path as PlannerPath
from transports.base import Transport, open_transport
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Message, Step, Steps, Stop, Sync
from transports.protocol import NO_RUN, Direction, Status, StepKind

FIG5 = "(x + 4)*(x + 1)*(x - 1)*(x - 3)/14 + 0.5"
_names = itertools.count()


def fig5(ds: float = 0.01) -> ClosedLoop:
    return ClosedLoop(ExplicitCurve(FIG5, -4, 3), alpha_deg=30, ds=ds)


@contextmanager
def bench(kind: str = "loopback") -> Iterator[tuple[Transport, Transport]]:
    """(planner, board) endpoints of a fresh bench."""
    name = f"cl{next(_names)}"
    with ExitStack() as stack:
        if kind == "zenoh":
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            board = stack.enter_context(open_transport(kind, name, "board", listen=[endpoint]))
            planner = stack.enter_context(open_transport(kind, name, "planner", connect=[endpoint]))
        elif kind == "can":
            channel = f"pz-{name}"
            board = stack.enter_context(
                open_transport(kind, name, "board", interface="virtual", channel=channel)
            )
            planner = stack.enter_context(
                open_transport(kind, name, "planner", interface="virtual", channel=channel)
            )
        else:
            board = stack.enter_context(LoopbackTransport(name, "board", channel=name))
            planner = stack.enter_context(LoopbackTransport(name, "planner", channel=name))
        yield planner, board


def closed(loop: ClosedLoop, config: BoardConfig, kind: str = "loopback") -> ClosedLoopResult:
    with bench(kind) as (planner, board), VirtualBoard(board, config):
        return run_closed_loop(loop, planner)


def assert_equal_to_plan(
    result: ClosedLoopResult, loop: ClosedLoop, tol: float = 1e-9, tol_deg: float = 1e-9
) -> None:
    executed, planned = result.executed, loop.planned
    assert executed is not None
    assert len(executed) == len(planned)
    assert np.array_equal(executed.kind, planned.kind)
    assert np.array_equal(executed.actuator, planned.actuator)
    assert np.array_equal(executed.direction, planned.direction)
    for column in ("x", "y", "ds"):
        assert np.max(np.abs(getattr(executed, column) - getattr(planned, column))) < tol
    assert np.max(np.abs(executed.theta_deg - planned.theta_deg)) < tol_deg
    turn = (executed.alpha_deg - planned.alpha_deg + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(turn)) < tol_deg


# -- the ideal board: the open-loop plan again ---------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("kind", ["loopback", "zenoh", "can"])
def test_ideal_board_closed_loop_is_the_open_loop_plan(kind: str) -> None:
    loop = ClosedLoop(
        ExplicitCurve("x**2", -2, 2), alpha_deg=120, ds=1 if kind != "loopback" else 0.01
    )
    result = closed(loop, BoardConfig(), kind)
    assert result.complete
    assert loop.done
    # zenoh and loopback carry the pose as float64; CAN frames in steps of 1e-6 mm
    # (piezo.dbc), and each step is planned from that pose: the plan to that resolution.
    tol = 1e-9 if kind != "can" else 2e-6
    assert_equal_to_plan(result, loop, tol, 1e-9 if kind != "can" else math.degrees(2 * tol / 1))
    assert result.max_tracking_error < tol


@pytest.mark.slow
def test_ideal_board_fig5_and_backwards_and_landing() -> None:
    loop = fig5()
    result = closed(loop, BoardConfig())
    assert_equal_to_plan(result, loop)
    # The re-planned chords' ε are the plan's (ε does not travel: the loop keeps it).
    moves = loop.planned.kind == 2
    assert len(result.epsilon) == moves.sum()
    assert np.max(np.abs(result.epsilon - loop.planned.error[moves])) < 1e-9
    assert result.executed is not None
    assert np.isfinite(result.executed.error).all()
    assert f"re-planned chords' {loop.planned.max_error:.3g} mm" in result.summary()
    back = ClosedLoop(ExplicitCurve("sin(x)", 3, -3), alpha_deg=200, ds=0.05, direction=-1)
    assert_equal_to_plan(closed(back, BoardConfig()), back)
    land = ClosedLoop(ExplicitCurve("x**2", -2, 2), alpha_deg=120, ds=1, land_on_end=True)
    result = closed(land, BoardConfig())
    assert_equal_to_plan(result, land)
    assert result.measured[-1, :2] == pytest.approx((2.0, 4.0), abs=1e-9)


@pytest.mark.slow
def test_ideal_board_implicit_curves() -> None:
    circle = ClosedLoop(ImplicitCurve("x**2 + y**2 - 1", start=(1, 0)), alpha_deg=90, ds=0.05)
    assert_equal_to_plan(closed(circle, BoardConfig()), circle)
    arc = ImplicitCurve("x**2/4 + y**2 - 1", start=(2, 0), end=(-2, 0), orientation="ccw")
    half = ClosedLoop(arc, alpha_deg=0, ds=0.02, land_on_end=True)
    assert_equal_to_plan(closed(half, BoardConfig()), half)


# -- slip and noise: bounded, far below open loop ------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize(("slip", "noise"), [(0.02, 0.0), (0.02, 0.01), (0.02, 0.05)])
def test_slip_stays_within_the_bound_and_far_below_open_loop(slip: float, noise: float) -> None:
    """Over the wire, on the board (bounded noise, its default), the closed loop's bound."""
    ds = 0.01
    config = BoardConfig(slip=slip, noise=noise, seed=3)
    loop = fig5(ds)
    result = closed(loop, config)
    bound = 2 * (slip + noise) * ds + loop.planned.max_error
    assert result.complete
    assert loop.done
    assert len(result.tracking_error) >= loop.planned.moves - 2
    assert result.max_tracking_error <= bound
    # Open loop on the same seeded board, every move acknowledged (so every pose is seen).
    seen: list[Ack] = []
    with (
        bench() as (planner, board),
        VirtualBoard(board, dataclasses.replace(config, ack_every=1)),
    ):
        stream_plan(
            loop.planned, planner, observer=lambda m: seen.append(m) if isinstance(m, Ack) else None
        )
    open_error = loop.distance([a.x for a in seen], [a.y for a in seen]).max()
    assert open_error >= 50 * result.max_tracking_error


@pytest.mark.slow
def test_every_step_starts_where_the_board_said_and_moves_ds() -> None:
    loop = fig5()
    result = closed(loop, BoardConfig(slip=0.02, noise=0.01, seed=5))
    executed = result.executed
    assert executed is not None
    moves = executed.ds[executed.kind == 2]
    assert np.allclose(moves, 0.01, rtol=1e-9)
    # Each step was planned from the pose the board reported after the step before.
    starts = np.array(list(result.correction[1:, :2])) + result.targets[:-1]
    assert np.allclose(starts, result.measured[:-1, :2], atol=1e-12)


# -- a property: random smooth curves, slips and seeds, on the robot's own physics ---
def follow(
    loop: ClosedLoop,
    slip: float,
    noise: float,
    seed: int,
    model: NoiseModel = NoiseModel.BOUNDED,
    rng: type[random.Random] = random.Random,
) -> tuple[np.ndarray, list[float]]:
    """Run ``loop`` on the board's motion model directly (no wire): measured centres, Δs's."""
    integrate = motion(
        loop.actuators, 90.0, 10.0, slip=slip, noise=noise, noise_model=model, rng=rng(seed)
    )
    x, y, a = loop.start_pose
    t = 0.0
    centres, moves = [], []
    seq = itertools.count(1)
    while (step := loop.next_step(x, y, a)) is not None:
        wire = []
        if step.turned:
            wire.append(
                Step(
                    next(seq),
                    StepKind.ROTATE,
                    step.actuator,
                    step.direction,
                    step.theta_deg,
                    0.0,
                    0,
                    0,
                    0,
                )
            )
        wire.append(
            Step(next(seq), StepKind.MOVE, step.actuator, Direction.NONE, 0.0, step.ds, 0, 0, 0)
        )
        moves.append(step.ds)
        x, y, a, t = integrate(wire, x, y, a, t)
        centres.append((x, y))
    return np.array(centres), moves


def follow_open(loop: ClosedLoop, slip: float, noise: float, seed: int) -> np.ndarray:
    """The centres after each move of ``loop``'s open-loop plan on the same motion model."""
    p = loop.planned
    integrate = motion(loop.actuators, 90.0, 10.0, slip=slip, noise=noise, rng=random.Random(seed))
    columns = (p.kind, p.actuator, p.direction, p.theta_deg, p.ds, p.x, p.y, p.alpha_deg)
    x = y = a = t = 0.0
    centres = []
    for seq, row in enumerate(zip(*(c.tolist() for c in columns), strict=True)):
        x, y, a, t = integrate([Step(seq, *row)], x, y, a, t)
        if row[0] == 2:
            centres.append((x, y))
    return np.array(centres)


class Corners(random.Random):
    """Draws only at the ends of [0, 1): every bounded error at its largest, either way."""

    def random(self) -> float:
        return 0.0 if super().random() < 0.5 else 1.0 - 2.0**-53


@pytest.mark.slow
@settings(max_examples=examples(30), deadline=None)
@given(
    amp=st.floats(0.0, 1.0),
    freq=st.floats(0.2, 1.5),
    phase=st.floats(-math.pi, math.pi),
    quad=st.floats(-0.6, 0.6),
    alpha=st.floats(0.0, 360.0),
    ds=st.sampled_from([0.02, 0.05]),
    slip=st.floats(0.0, 0.08),
    noise=st.one_of(st.just(0.0), st.just(0.05), st.floats(0.0, 0.05)),
    seed=st.integers(0, 2**16),
    worst=st.booleans(),
    actuators=st.sampled_from([2, 3, 4, 6]),
)
def test_property_the_bound_is_a_law_of_the_bounded_noise(
    amp: float,
    freq: float,
    phase: float,
    quad: float,
    alpha: float,
    ds: float,
    slip: float,
    noise: float,
    seed: int,
    worst: bool,
    actuators: int,
) -> None:
    """Largest tracking error ≤ 2·(slip + noise)·Δs + the planned largest ε (the bound),
    with the board's own draws or (``worst``) every error at an end of its bound.

    Why it holds for c ≥ 2: every step aims at a point of the path Δs from the
    measured centre, turning from the measured α, so only that step's own error
    counts.  A turn is then at most 90° and only slips (θ·slip rad), a move errs
    by at most noise rad in direction and noise in length: it lands within
    Δs·|1 − ρ·e^{iδ}| of its aim (ρ ∈ (1 − slip)(1 ± noise), |δ| ≤ π/2·slip + noise),
    below 2·(slip + noise)·Δs for slip, noise ≤ 0.4 (c = 1 turns up to 180°).

    The law is a step's: x in [-1, 1] with any phase shows the shapes a longer span
    would, and quad up to ±0.6 the slopes of ±0.3 over [-2, 2] (and twice the bend).
    """
    curve = ExplicitCurve(f"{amp}*sin({freq}*x + {phase}) + {quad}*x**2", -1, 1)
    loop = ClosedLoop(curve, alpha_deg=alpha, ds=ds, actuators=actuators)
    centres, moves = follow(loop, slip, noise, seed, rng=Corners if worst else random.Random)
    if noise == 0.0:
        assert np.allclose(moves, ds, rtol=1e-9)
    else:  # a move that fell short lands nearer: the next one starts off the path
        assert max(moves) <= ds * (1 + 1e-9)
    error = loop.distance(centres[:, 0], centres[:, 1])
    assert error.max() <= 2 * (slip + noise) * ds + loop.planned.max_error + 1e-12
    # With Gaussian noise each step's error is still that step's own: never Δs off the path.
    noisy = ClosedLoop(curve, alpha_deg=alpha, ds=ds, actuators=actuators)
    centres, _ = follow(noisy, slip, 0.01, seed, NoiseModel.GAUSSIAN)
    assert loop.distance(centres[:, 0], centres[:, 1]).max() < 0.1 * ds


@pytest.mark.parametrize("actuators", [2, 3, 4, 6])
@pytest.mark.parametrize(("slip", "noise"), [(0.0, 0.05), (0.08, 0.05), (0.02, 0.01), (0.08, 0.0)])
@pytest.mark.parametrize("signs", list(itertools.product((-1, 1), repeat=3)))
def test_the_bound_holds_for_the_largest_turn_and_the_worst_draws(
    actuators: int, slip: float, noise: float, signs: tuple[int, int, int]
) -> None:
    """A line along x, the robot placed for the largest first turn (β/2), and the draws
    at the corners of the bound in every combination of signs (a step draws two)."""
    ends = {-1: 0.0, 1: 1.0 - 2.0**-53}

    class Worst(random.Random):
        draws = itertools.cycle(ends[s] for s in signs)

        def random(self) -> float:
            return next(self.draws)

    ds = 0.05
    loop = ClosedLoop(ExplicitCurve("0*x", 0, 1), alpha_deg=180 / actuators, ds=ds,
                      actuators=actuators)  # fmt: skip
    centres, _ = follow(loop, slip, noise, 0, rng=Worst)
    assert loop.planned.theta_deg[1] == pytest.approx(180 / actuators)  # the largest turn
    error = np.abs(centres[:, 1])  # the distance from y = 0
    assert error.max() <= 2 * (slip + noise) * ds
    if noise:
        assert error.max() > 0.9 * noise * ds  # the worst case was reached


@pytest.mark.slow
@settings(max_examples=examples(6), deadline=None)
@given(seed=st.integers(0, 2**16), noise=st.sampled_from([0.01, 0.05]))
def test_property_fig5_closed_loop_is_within_the_bound_and_50x_below_open_loop(
    seed: int, noise: float
) -> None:
    """The closed loop's goal on Fig. 5's path (Δs = 0.01, slip 0.02) over seeds: the
    open loop's error adds up (slip shortens every move), the closed loop's does not."""
    slip, ds = 0.02, 0.01
    loop = fig5(ds)
    centres, _ = follow(loop, slip, noise, seed)
    closed_error = loop.distance(centres[:, 0], centres[:, 1]).max()
    assert closed_error <= 2 * (slip + noise) * ds + loop.planned.max_error
    opened = follow_open(loop, slip, noise, seed)
    assert loop.distance(opened[:, 0], opened[:, 1]).max() >= 50 * closed_error


@pytest.mark.slow
@settings(max_examples=examples(10), deadline=None)
@given(
    radius=st.floats(0.5, 1.0),  # the tighter bends: a larger circle is a straighter path
    ds=st.sampled_from([0.02, 0.05]),
    slip=st.floats(0.0, 0.08),
    noise=st.floats(0.0, 0.05),
    seed=st.integers(0, 2**16),
)
def test_property_implicit_slip_never_accumulates(
    radius: float, ds: float, slip: float, noise: float, seed: int
) -> None:
    loop = ClosedLoop(ImplicitCurve(f"x**2 + y**2 - {radius**2}", start=(radius, 0)), ds=ds)
    centres, moves = follow(loop, slip, noise, seed)
    assert max(moves) <= ds * (1 + 1e-9)
    error = loop.distance(centres[:, 0], centres[:, 1])
    assert error.max() <= 2 * (slip + noise) * ds + loop.planned.max_error + 1e-12


@settings(max_examples=examples(15), deadline=None)
@given(
    radius=st.floats(0.5, 3.0),
    alpha=st.floats(0.0, 360.0),
    ds=st.sampled_from([0.05, 0.2]),
    actuators=st.sampled_from([1, 2, 3, 4, 6]),
)
def test_property_ideal_closed_loop_replans_the_plan(
    radius: float, alpha: float, ds: float, actuators: int
) -> None:
    curve = ParametricCurve(f"{radius}*cos(t)", f"{radius}*sin(t)", 0.0, 3.0)
    loop = ClosedLoop(curve, alpha_deg=alpha, ds=ds, actuators=actuators)
    centres, _ = follow(loop, 0.0, 0.0, 0)
    px, py = loop.planned.points()
    assert len(centres) == len(px) - 1
    assert np.max(np.hypot(centres[:, 0] - px[1:], centres[:, 1] - py[1:])) < 1e-9


@pytest.mark.parametrize("end", [-4.0, 3.0])
@pytest.mark.parametrize("inside", [0.0, 1e-4, 2e-3])
@pytest.mark.parametrize("offset", [-1e-3, 1e-5, 6e-4])
def test_the_tracking_error_near_an_end_of_the_path_is_exact(
    end: float, inside: float, offset: float
) -> None:
    """Seed 11 reported 7.4e-4 for a centre 6e-6 from Fig. 5 near its end: a probe
    clipped onto the end made the nearest point's parabola step past the end."""
    loop = fig5()
    f = ExplicitCurve(FIG5, -4, 3)
    t = end + inside if end < 0 else end - inside
    (fx, fm, fp), (fy, ym, yp) = f.point(np.array([t, t - 1e-7, t + 1e-7]))
    dx, dy = fp - fm, yp - ym
    norm = math.hypot(dx, dy)
    px, py = fx - offset * dy / norm, fy + offset * dx / norm  # off the curve along its normal
    lo, hi = (end, end + 0.1) if end < 0 else (end - 0.1, end)
    for _ in range(3):  # dense samples, zoomed in twice: the distance to ~1e-14
        grid = np.linspace(lo, hi, 200_001)
        gx, gy = f.point(grid)
        d = np.hypot(gx - px, gy - py)
        k = int(np.argmin(d))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    exact = float(d.min())
    # As in a run: the targets of the steps before (or after) it, 0.005 apart in x.
    run = t - 0.005 * np.arange(20, 0, -1) if end > 0 else t + 0.005 * np.arange(1, 21)
    near = np.append(run, t) if end > 0 else np.insert(run, 0, t)
    xs, ys = f.point(near)
    xs[-1 if end > 0 else 0], ys[-1 if end > 0 else 0] = px, py
    got = loop.distance(xs, ys, near)[-1 if end > 0 else 0]
    assert got == pytest.approx(exact, rel=1e-6, abs=1e-12)
    assert loop.distance([px], [py])[0] == pytest.approx(exact, rel=1e-6, abs=1e-12)


_PATHS = {
    "Fig. 5": lambda: fig5().path,
    "backwards x²": lambda: (
        ClosedLoop(ExplicitCurve("x**2", 2, -2), alpha_deg=0, ds=0.05, direction=-1).path
    ),
    "circle (trace)": lambda: (
        ClosedLoop(ImplicitCurve("x**2 + y**2 - 1", (1, 0)), alpha_deg=0, ds=0.1).path
    ),
}


@functools.cache
def _path(which: str) -> PlannerPath:
    return _PATHS[which]()


@settings(max_examples=examples(200), deadline=None)
@given(
    which=st.sampled_from(sorted(_PATHS)),
    where=st.floats(-0.1, 1.1),
    width=st.floats(0.0, 0.3),
    offset=st.one_of(st.floats(-2.0, 2.0), st.sampled_from([0.0, 1e-9, 1e300, -1e300])),
    n=st.sampled_from([17, 33]),
)
def test_property_the_one_point_search_is_the_vectorised_one_bit_for_bit(
    which: str, where: float, width: float, offset: float, n: int
) -> None:
    """The closed loop's nearest point of one centre, in floats, is the array search's."""
    path = _path(which)
    span = path.t1 - path.t0
    lo = path.t0 + where * span
    hi = lo + width * span  # may lie outside the path, or before lo
    x, y = path.at(min(max(lo, path.t0), path.t1) if span > 0 else max(min(lo, path.t0), path.t1))
    x, y = x + offset, y - 0.5 * offset
    t, d = _nearest(path, np.array([x]), np.array([y]), np.array([lo]), np.array([hi]), n)
    one = _nearest_one(path, x, y, lo, hi, n)
    assert (one[0].hex(), one[1].hex()) == (float(t[0]).hex(), float(d[0]).hex())


def test_the_remembered_path_answers_as_the_curve_and_shares_nothing() -> None:
    calls: list[int] = []

    def point(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        calls.append(len(t))
        return t, np.cos(t)

    path = _remembering(PlannerPath(point, -1.0, 1.0))
    x, y = path.point(np.array([-0.0]))
    x[0], y[0] = 5.0, 5.0  # a caller's writes stay its own
    again = path.point(np.array([-0.0]))
    assert (again[0][0].hex(), again[1][0]) == ((-0.0).hex(), 1.0)
    assert path.point(np.array([0.0]))[0][0].hex() == (0.0).hex()  # −0 is not 0
    assert calls == [1, 1]
    assert path.point(np.array([0.0, 0.5]))[1].tolist() == [1.0, math.cos(0.5)]
    assert calls == [1, 1, 2]


# -- what cannot be planned stops the run -------------------------------------------
class LyingBoard(LoopbackTransport):
    """A board whose acks after step ``after`` put the robot ``offset`` away (a bad sensor)."""

    def __init__(self, bench: str, *, after: int, offset: float) -> None:
        super().__init__(bench, "board", channel=bench)
        self.after, self.offset = after, offset
        self.heard: list[Message] = []

    def send(self, msg: Message) -> None:
        if isinstance(msg, Ack) and msg.seq > self.after:
            msg = Ack(msg.run, msg.seq, msg.x, msg.y + self.offset, msg.alpha_deg)
        super().send(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[str, Message] | None:
        got = super()._recv_internal(timeout)
        if got is not None:
            self.heard.append(got[1])
        return got


def test_a_measured_centre_off_the_path_stops_with_one_line_and_frees_the_board() -> None:
    name = f"cl{next(_names)}"
    loop = fig5()
    with (
        LyingBoard(name, after=20, offset=0.5) as board_side,
        LoopbackTransport(name, "planner", channel=name) as planner,
        VirtualBoard(board_side, BoardConfig()) as board,
    ):
        with pytest.raises(BenchError) as caught:
            run_closed_loop(loop, planner)
        text = str(caught.value)
        assert "\n" not in text
        assert "from the path, farther than Δs = 0.01: no step can be planned" in text
        result = caught.value.result
        assert isinstance(result, ClosedLoopResult)
        # Nothing was sent after the bad measurement: the board executed just what was acked.
        assert board.last_seq == result.last_acked_seq
        deadline = time.monotonic() + 5
        while board.status != Status.STOPPED:  # the board takes the Stop in its own thread
            assert time.monotonic() < deadline, "the board was not stopped"
            time.sleep(0.01)
        assert isinstance(board_side.heard[-1], Stop)  # the board was told to stop
        assert board_side.heard[-1].run == result.run_id
        assert result.stopped
        sent = [m for m in board_side.heard if isinstance(m, Steps)]
        assert max(s.seq for m in sent for s in m.steps) == result.last_acked_seq
    assert board.holder == NO_RUN


def test_a_measured_centre_at_1e300_is_refused_without_numpy_warnings() -> None:
    """`run --closed-loop --noise 1e300` printed ten RuntimeWarning lines (squared
    distances overflowing) around its one-line refusal."""
    name = f"cl{next(_names)}"
    with (
        warnings.catch_warnings(),
        LyingBoard(name, after=20, offset=1e300) as board_side,
        LoopbackTransport(name, "planner", channel=name) as planner,
        VirtualBoard(board_side, BoardConfig()),
    ):
        warnings.simplefilter("error")
        with pytest.raises(BenchError, match=r"is 1e\+300 from the path") as caught:
            run_closed_loop(fig5(), planner)
        result = caught.value.result
        assert isinstance(result, ClosedLoopResult)
        assert result.max_tracking_error == pytest.approx(1e300)
        assert result.rms_tracking_error <= result.max_tracking_error < math.inf


def test_a_lost_board_stops_the_run() -> None:
    loop = fig5()
    with bench() as (planner, board_side):
        board = VirtualBoard(board_side, BoardConfig())
        board.start()
        acks = 0

        def lose_board() -> None:
            board.stop()
            board_side.close()

        def kill_after_ten(msg: Message) -> None:
            nonlocal acks
            if isinstance(msg, Ack):
                acks += 1
                if acks == 10:
                    threading.Thread(target=lose_board).start()

        with pytest.raises(BenchError, match=r"is lost|said nothing"):
            run_closed_loop(loop, planner, FlowControl(board_timeout=1.0), observer=kill_after_ten)
        board.stop()


def test_what_the_closed_loop_refuses() -> None:
    with pytest.raises(PlanError, match="Δs must be > 0"):
        ClosedLoop(ExplicitCurve("x**2", -2, 2), ds=0.0)  # the planner's checks
    loop = fig5()
    x, y, a = loop.start_pose
    with pytest.raises(OffPathError, match="farther than"):
        loop.next_step(x, y + 0.02, a)
    with pytest.raises(OffPathError, match="not finite"):
        loop.next_step(math.nan, y, a)
    with (
        LoopbackTransport(f"cl{next(_names)}", "planner") as planner,
        pytest.raises(ValueError, match="look_ahead"),
    ):
        run_closed_loop(loop, planner, look_ahead=-1)


@pytest.mark.slow
def test_look_ahead_keeps_steps_in_flight_and_stays_close() -> None:
    loop = fig5()
    result = None
    with (
        bench() as (planner, board),
        VirtualBoard(board, BoardConfig(slip=0.02, noise=0.01, seed=3)),
    ):
        result = run_closed_loop(loop, planner, look_ahead=3)
    assert result.complete
    assert loop.done
    # The errors of look-ahead + 1 steps add up before a correction.
    assert result.max_tracking_error <= 4 * 2 * 0.03 * 0.01


# -- the command line ------------------------------------------------------------------
@pytest.mark.parametrize("transport", ["zenoh", "can"])
def test_run_closed_loop_command(transport: str, capsys: pytest.CaptureFixture[str]) -> None:
    extra = (
        ["--can-interface", "virtual", "--can-channel", f"pz-cli{next(_names)}"]
        if transport == "can"
        else []
    )
    code = main(
        ["run", "--closed-loop", "--transport", transport, *extra, "--bench", f"cl{next(_names)}",
         "--slip", "0.02", "--seed", "1", "--ds", "0.1"]
    )  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    assert "closed loop (look-ahead 0)" in out
    assert "tracking error largest" in out


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--resume", "--board", "external"], "--resume"),
        (["--max-error", "0.01"], "--max-error"),
        (["--implicit", "x**2 + y**2 - 1"], "--start"),
    ],
)
def test_run_closed_loop_refuses_with_one_line(
    argv: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["run", "--closed-loop", "--transport", "loopback", *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1
    assert says in err


# -- the example: both modes recorded, then compared --------------------------------------
@pytest.mark.slow
def test_example_records_both_modes_and_compares(tmp_path: Path) -> None:
    from viz_helpers import run_example

    done = run_example("closed_loop.py", "--out", str(tmp_path / "fig5.rrd"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "largest tracking error" in done.stdout
    opened = read_recording(tmp_path / "fig5-open.rrd").total()
    closed_loop = read_recording(tmp_path / "fig5-closed.rrd").total()
    # (review counts "steps"; on the recordings branch, "events")
    assert opened.get("events", opened.get("steps")) == len(fig5().planned)
    assert closed_loop["max_tracking_error"] * 50 <= opened["max_tracking_error"]


def test_the_run_follows_its_own_board_only() -> None:
    """A second board on the bench (a misconfiguration): its poses are never used."""
    loop = ClosedLoop(ExplicitCurve("x**2", -2, 2), alpha_deg=120, ds=0.05)
    with (
        bench() as (planner, board),
        VirtualBoard(board, BoardConfig()),
        LoopbackTransport(board.bench, "board", channel=board.bench) as other,
        VirtualBoard(other, BoardConfig(slip=0.5, seed=1)),
    ):
        result = run_closed_loop(loop, planner)
    assert result.foreign > 0
    assert result.board_id != 0
    assert result.max_tracking_error <= 2 * 0.5 * 0.05  # whichever board it bound to
    assert result.complete


def test_a_replaced_board_is_heard_once_the_old_one_is_silent() -> None:
    """A fresh board (a new id) in the middle of a run: once the bound board has been silent
    for BOARD_SILENT_S the run binds to the new one, which no longer knows the run: the loop
    stops saying so (the pose is unknown), not after its resends to a board it ignored."""
    loop = fig5()
    with bench() as (planner, first_end):
        first = VirtualBoard(first_end).start()
        boards = [first]

        def observe(msg: Message) -> None:
            if isinstance(msg, Ack) and msg.seq >= 10 and len(boards) == 1:
                first.stop()
                first_end.close()  # the board is gone ...
                second_end = LoopbackTransport(planner.bench, "board", channel=planner.bench)
                boards.append(VirtualBoard(second_end).start())  # ... a fresh one

        try:
            with pytest.raises(BenchError, match="no longer knows run") as failed:
                run_closed_loop(
                    loop,
                    planner,
                    FlowControl(ack_timeout=0.05, resend_limit=100),
                    observer=observe,
                )
        finally:
            for board in boards:
                board.stop()
                board.transport.close()
    result = failed.value.result
    assert result is not None
    assert result.board_id == boards[1].board_id != boards[0].board_id


def test_an_interrupt_stops_the_board() -> None:
    loop = fig5()
    name = f"cl{next(_names)}"
    with (
        LyingBoard(name, after=10**9, offset=0.0) as board_side,
        LoopbackTransport(name, "planner", channel=name) as planner,
        VirtualBoard(board_side, BoardConfig()) as board,
    ):
        acks = 0

        def interrupt(msg: Message) -> None:
            nonlocal acks
            if isinstance(msg, Ack):
                acks += 1
                if acks == 5:
                    raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            run_closed_loop(loop, planner, observer=interrupt)
        deadline = time.monotonic() + 5
        while board.status != Status.STOPPED:
            assert time.monotonic() < deadline, "the board was not stopped"
            time.sleep(0.01)
        assert any(isinstance(m, Stop) for m in board_side.heard)
        assert board.last_seq <= 2 * 5 + 2


@pytest.mark.slow
def test_the_recording_shows_planned_replanned_measured_and_corrections(tmp_path: Path) -> None:
    out = tmp_path / "closed.rrd"
    done = piezoviz(
        "run", "--closed-loop", "--transport", "loopback", "--bench", f"cl{next(_names)}",
        "--curve", FIG5, "--x0", "-4", "--x-end", "3", "--alpha", "30", "--ds", "0.01",
        "--slip", "0.02", "--noise", "0.01", "--seed", "3", "--save", str(out),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    static = static_entities(out)
    assert {"/world/plan/path", "/world/closed_loop/replanned", "/world/curve"} <= static
    cols = read_columns(out)
    tracking = column_of(cols, "/metrics/closed_loop/tracking_error", "Scalars:scalars")
    correction = column_of(cols, "/metrics/closed_loop/correction", "Scalars:scalars")
    moves = len(tracking)
    assert moves > fig5().planned.moves  # a slipping robot needs more steps than planned
    assert len(correction) == moves
    assert 0 < tracking.max() <= 2 * 0.03 * 0.01 + fig5().planned.max_error
    assert correction.max() > 0  # each step started off its predecessor's target
    assert "/world/board/path" in cols  # the measured path, from the acks
    # The planned ε of each re-planned chord (the wire has none), and review reads it.
    eps = column_of(cols, "/metrics/error", "Scalars:scalars")
    eps = eps[np.isfinite(eps)]
    assert len(eps) == moves
    assert 0 < eps.max() <= 2 * 0.03 * 0.01 + fig5().planned.max_error  # it starts off the path
    table = read_events(out).runs[0].table
    kinds = np.array(table.column("kind").to_pylist())
    exported = np.array(table.column("error").to_pylist(), dtype=np.float64)[kinds == "move"]
    assert np.isfinite(exported).all()  # export's per-event ε too
    assert np.array_equal(np.sort(exported), np.sort(eps))
    summary = read_recording(out).total()
    assert summary["max_error"] == pytest.approx(eps.max())
    assert summary["rms_error"] == pytest.approx(np.sqrt(np.mean(eps**2)))
    # review's figure comes from the acks the recorder drew (a sample when they come fast,
    # distances to the curve's polyline): never above the exact largest error.
    assert 0 < summary["max_tracking_error"] <= tracking.max() * 1.01


def test_no_board_is_one_line_after_the_board_timeout() -> None:
    loop = fig5()
    name = f"cl{next(_names)}"
    with (
        LoopbackTransport(name, "planner", channel=name) as planner,  # nobody else on it
        pytest.raises(BenchError, match="no board on bench") as caught,
    ):
        run_closed_loop(loop, planner, FlowControl(board_timeout=0.3))
    result = caught.value.result
    assert isinstance(result, ClosedLoopResult)
    assert result.acknowledged == 0
    assert len(result.targets) == 0


def test_a_busy_bench_refuses_the_closed_loop_and_its_stop_leaves_the_holder_alone() -> None:
    loop = fig5()
    with bench() as (planner, board_side), VirtualBoard(board_side, BoardConfig()) as board:
        holder = 0xAB
        planner.send(Sync(holder, -1, 0.0, 0.0, 0.0))  # another run takes the board
        deadline = time.monotonic() + 5
        while board.holder != holder:
            assert time.monotonic() < deadline, "the other run did not take the board"
            time.sleep(0.01)
        with pytest.raises(BenchError, match="is busy"):
            run_closed_loop(loop, planner, run_id=0xCD)
        assert board.holder == holder  # our Stop was of our run only
        assert board.status != Status.STOPPED
        assert board.counts[holder].executed == 0


@pytest.fixture(autouse=True)
def _no_endpoint_left_open() -> Iterator[None]:
    """Every loopback endpoint a test opens is closed when it ends."""
    yield
    assert not any(LoopbackTransport._endpoints.values()), "a loopback endpoint was left open"
