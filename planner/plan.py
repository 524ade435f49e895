"""The trajectory planner of Bansevicius, Drukteiniene and Kulvietis (2009).

:func:`plan` turns a curve and the robot's parameters into a :class:`~planner.events.Plan`:

1. the step points, circle–curve intersections Δs apart (eq. 1, :mod:`planner.stepping`,
   :mod:`planner.implicit`);
2. the heading φ of each move (eqs. 6–7: atan2, in [0°, 360°));
3. the rotation schedule: θ_min, its direction and the active actuator (eqs. 8–12,
   :mod:`planner.rotation`);
4. the deflection ε of each move: the largest distance between its chord and the curve
   (the paper's requirement 4), optionally bounded by shortening the step (``max_error``).

:func:`plan_blocks` streams the plan as consecutive :class:`~planner.events.Plan`
blocks, so a plan of any length is made, printed or sent in constant memory;
:func:`plan` joins them.  Both are the same plan, bit for bit, whatever the
block size: the solvers work in windows of their own and every value of an
event depends only on its neighbourhood and on the integer/angle state carried
between windows (:class:`~planner.rotation.Carry`).
"""

from __future__ import annotations

import math
from collections.abc import Generator, Iterator
from typing import Any, TypedDict, Unpack

import numpy as np
import numpy.typing as npt

from planner.curves import Curve, ExplicitCurve, ImplicitCurve, ParametricCurve
from planner.errors import PlanError, shorter_step, too_many_steps
from planner.events import Direction, Plan, StepKind
from planner.implicit import shortened_blocks, step_blocks
from planner.regular import LARGEST, check_regular
from planner.rotation import Carry, reduce_deg, schedule
from planner.stepping import Path, chain_blocks, coordinate_rounding, march, norm
from planner.trace import project

FloatArray = npt.NDArray[np.float64]

ANGLE_TOL_DEG = 1e-9  # a turn at or below this is not made (no rotate event)
MAX_STEPS = 20_000_000
EPS_SAMPLES = 9  # samples per move for ε, refined by a parabola through the largest
BLOCK = 65_536  # events per block of a streamed plan (the default)
SHORTENED_CHUNK = 256  # steps per block when max_error shortens steps one by one


def _check_inputs(
    alpha_deg: float,
    ds: float,
    actuators: int,
    direction: int,
    angle_tol_deg: float,
    max_error: float | None,
    max_steps: int,
) -> None:
    if isinstance(actuators, bool) or not isinstance(actuators, int | np.integer):
        raise PlanError(f"the number of actuators c must be a whole number, got {actuators!r}")
    if actuators < 1:
        raise PlanError(f"the robot needs at least one actuator (c ≥ 1), got c = {actuators}")
    if actuators > np.iinfo(np.int64).max:  # the events' actuator column is int64
        raise PlanError(f"the number of actuators c must fit in 64 bits, got c = {actuators}")
    for name, value in (("α", alpha_deg), ("Δs", ds), ("the angular tolerance", angle_tol_deg)):
        if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
            raise PlanError(f"{name} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise PlanError(f"{name} must be finite, got {value}")
    if ds <= 0:
        raise PlanError(f"the step Δs must be > 0, got {ds}")
    if ds > LARGEST:
        raise PlanError(f"the step Δs must be at most {LARGEST:g} (Δs² must fit float64), got {ds}")
    if direction not in (1, -1):
        raise PlanError(
            f"the direction D must be 1 (x increases) or -1 (x decreases), got {direction!r}"
        )
    if angle_tol_deg < 0:
        raise PlanError(f"the angular tolerance must be ≥ 0, got {angle_tol_deg}")
    if max_error is not None and not (math.isfinite(max_error) and max_error > 0):
        raise PlanError(f"max_error must be a number > 0, got {max_error}")
    if not isinstance(max_steps, int) or max_steps < 1:
        raise PlanError(f"max_steps must be a whole number ≥ 1, got {max_steps!r}")


def _path_of(curve: Curve, direction: int) -> Path:
    if isinstance(curve, ExplicitCurve):
        if curve.x_end == curve.x0:
            raise PlanError(f"the path is empty: it starts and ends at x = {curve.x0}")
        if (curve.x_end - curve.x0) * direction < 0:
            way = "increases" if direction == 1 else "decreases"
            raise PlanError(
                f"the end x = {curve.x_end} is behind the start x = {curve.x0} "
                f"for D = {direction} (x {way}); swap them or use D = {-direction}"
            )
        return Path(curve.point, curve.x0, curve.x_end, explicit=True, why=curve.explain)
    if isinstance(curve, ParametricCurve):
        return Path(curve.point, curve.t0, curve.t1, why=curve.explain)
    raise PlanError(f"cannot plan on a {type(curve).__name__}")


def _deviation_param(path: Path, t: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
    """ε of each move between consecutive step points of a p(t) curve.

    The curve at EPS_SAMPLES − 2 points strictly inside each move (its ends are
    the chord's own), the distance of each to the chord, and a parabola through
    the largest and its neighbours for the peak, taken once more on the curve.
    """
    n = len(t) - 1
    if n <= 0:
        return np.zeros(0)
    u = np.linspace(0.0, 1.0, EPS_SAMPLES)
    dt = t[1:] - t[:-1]
    ts = t[:-1, None] + dt[:, None] * u[None, 1:-1]
    sx, sy = path.point(ts.ravel())
    ax, ay = x[:-1], y[:-1]
    vx, vy = x[1:] - ax, y[1:] - ay
    inner = _chord_distance(sx.reshape(n, -1), sy.reshape(n, -1), ax, ay, vx, vy)
    d = np.zeros((n, EPS_SAMPLES))
    d[:, 1:-1] = inner
    k = np.clip(np.argmax(d, axis=1), 1, EPS_SAMPLES - 2)
    rows = np.arange(n)
    d0, d1, d2 = d[rows, k - 1], d[rows, k], d[rows, k + 1]
    denom = d0 - 2 * d1 + d2
    with np.errstate(all="ignore"):
        shift = np.where(denom < 0, 0.5 * (d0 - d2) / denom, 0.0)
    shift = np.clip(np.nan_to_num(shift), -1.0, 1.0)
    u_star = u[k] + shift * (u[1] - u[0])
    px, py = path.point(t[:-1] + dt * u_star)
    d_star = _seg_distance(px, py, ax, ay, x[1:], y[1:])
    best: FloatArray = np.maximum(d1, np.nan_to_num(d_star))
    return best


def _chord_distance(
    px: FloatArray, py: FloatArray, ax: FloatArray, ay: FloatArray, vx: FloatArray, vy: FloatArray
) -> FloatArray:
    """Distance from rows of points p to the segments a → a + v, one segment per row.

    The perpendicular distance |v × (p − a)| / |v| where p projects inside its
    segment (every sample of a smooth, short move); the distance to the nearer
    end elsewhere.
    """
    qx = px - ax[:, None]
    qy = py - ay[:, None]
    ll = vx * vx + vy * vy
    dot = qx * vx[:, None]
    dot += qy * vy[:, None]
    cross = qx * vy[:, None]
    cross -= qy * vx[:, None]
    with np.errstate(all="ignore"):
        out: FloatArray = np.abs(cross) * (1.0 / np.sqrt(ll))[:, None]
    outside = (dot < 0) | (dot > ll[:, None]) | ~(ll > 0)[:, None]
    if outside.any():
        rows = np.nonzero(outside.any(axis=1))[0]
        out[rows] = _seg_distance(
            px[rows], py[rows], ax[rows, None], ay[rows, None],
            (ax + vx)[rows, None], (ay + vy)[rows, None],
        )  # fmt: skip
    return out


def _seg_distance(
    px: FloatArray, py: FloatArray, ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray
) -> FloatArray:
    """Distance from points p to the segments a–b (broadcasting)."""
    vx, vy = bx - ax, by - ay
    ll = vx * vx + vy * vy
    with np.errstate(all="ignore"):
        u = np.clip(((px - ax) * vx + (py - ay) * vy) / np.where(ll > 0, ll, 1.0), 0.0, 1.0)
    out: FloatArray = norm(ax + u * vx - px, ay + u * vy - py)
    return out


def _shortened_steps(
    path: Path, ds: float, max_error: float, max_steps: int
) -> Iterator[tuple[FloatArray, FloatArray, FloatArray]]:
    """Step points where each step is Δs or shorter, so that ε ≤ max_error (requirement 4).

    In blocks of (t, x, y) like :func:`~planner.stepping.chain_blocks`; the first holds the start.
    """
    t_c = path.t0
    x_c, y_c = path.at(t_c)
    yield np.array([t_c]), np.array([x_c]), np.array([y_c])
    count = 0
    ts: list[float] = []
    xs: list[float] = []
    ys: list[float] = []
    while True:
        if count > max_steps:
            raise too_many_steps(max_steps)
        r = ds
        best: tuple[float, float, float] | None = None
        for _ in range(60):
            nxt = march(path, t_c, r)
            if nxt is None:
                break
            t_n, x_n, y_n = nxt
            eps = float(
                _deviation_param(
                    path, np.array([t_c, t_n]), np.array([x_c, x_n]), np.array([y_c, y_n])
                )[0]
            )
            if eps <= max_error:
                best = nxt
                break
            r = shorter_step(r, eps, max_error, ds, x_c, y_c)
        if best is None:
            break
        t_c, x_c, y_c = best
        ts.append(t_c)
        xs.append(x_c)
        ys.append(y_c)
        count += 1
        if len(ts) == SHORTENED_CHUNK:
            yield np.array(ts), np.array(xs), np.array(ys)
            ts, xs, ys = [], [], []
    if ts:
        yield np.array(ts), np.array(xs), np.array(ys)


#: Blocks of step points with each move's ε: (x, y, ε); x and y begin with the point
#: the block's first move starts from (the start itself in the first block).
PointBlocks = Iterator[tuple[FloatArray, FloatArray, FloatArray]]


def _param_points(
    path: Path,
    blocks: Iterator[tuple[FloatArray, FloatArray, FloatArray]],
    land_on_end: bool,
    ds: float,
) -> PointBlocks:
    """ε for each block of a p(t) curve's step points, and the landing step if asked."""
    t_p, x_p, y_p = next(blocks)
    for t, x, y in blocks:
        if len(t) == 0:
            continue
        tt = np.concatenate((t_p[-1:], t))
        xx = np.concatenate((x_p[-1:], x))
        yy = np.concatenate((y_p[-1:], y))
        yield xx, yy, _deviation_param(path, tt, xx, yy)
        t_p, x_p, y_p = t, x, y
    if land_on_end:
        ex, ey = path.at(path.t1)
        last = (float(x_p[-1]), float(y_p[-1]))
        if math.dist(last, (ex, ey)) > 1e-9 * ds + 64 * coordinate_rounding(*last, ex, ey):
            tt = np.array([t_p[-1], path.t1])
            xx, yy = np.array([x_p[-1], ex]), np.array([y_p[-1], ey])
            yield xx, yy, _deviation_param(path, tt, xx, yy)


class _Assembler:
    """Events from consecutive blocks of step points, with the schedule carried between them."""

    def __init__(self, alpha0: float, actuators: int, tol: float, meta: dict[str, Any]) -> None:
        self.carry = Carry.start(alpha0)
        self.actuators = actuators
        self.tol = tol
        self.meta = meta
        self.seq = 0

    def block(self, px: FloatArray, py: FloatArray, eps: FloatArray) -> Plan:
        p = _assemble(
            px,
            py,
            eps,
            carry=self.carry,
            actuators=self.actuators,
            angle_tol_deg=self.tol,
            meta=self.meta,
            with_start=self.seq == 0,
            first=self.seq,
        )
        self.carry = p[1]
        self.seq += len(p[0])
        return p[0]


def _reslice(blocks: Iterator[Plan], size: int) -> Generator[Plan, None, None]:
    """The same events in blocks of exactly ``size`` (the last one shorter)."""
    pending: list[Plan] = []
    count = 0
    for b in blocks:
        pending.append(b)
        count += len(b)
        while count >= size:
            whole = pending[0] if len(pending) == 1 else Plan.concat(pending)
            yield whole.slice(0, size)
            rest = whole.slice(size)
            pending = [rest] if len(rest) else []
            count = len(rest)
    if count:
        yield pending[0] if len(pending) == 1 else Plan.concat(pending)


def plan_blocks(
    curve: Curve,
    *,
    alpha_deg: float = 120.0,
    ds: float = 1.0,
    actuators: int = 3,
    direction: int = 1,
    land_on_end: bool = False,
    max_error: float | None = None,
    angle_tol_deg: float = ANGLE_TOL_DEG,
    max_steps: int = MAX_STEPS,
    block: int = BLOCK,
) -> Generator[Plan, None, None]:
    """The plan of :func:`plan`, as consecutive blocks of ``block`` events (the last shorter).

    The keywords are :func:`plan`'s (see there), with their defaults.
    The inputs and the curve are checked before this returns (a
    :class:`PlanError` then); a problem met further along the path (a point
    where the curve stops being finite between the checks' samples, too many
    steps) is raised by the iterator when the planner reaches it, after the
    blocks before it.  ``Plan.concat(list(plan_blocks(...)))`` equals
    ``plan(...)`` bit for bit, for every ``block``.
    """
    _check_inputs(alpha_deg, ds, actuators, direction, angle_tol_deg, max_error, max_steps)
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise PlanError(f"the block size must be a whole number ≥ 1, got {block!r}")
    if not isinstance(curve, Curve):
        raise PlanError(f"plan() needs a curve (ExplicitCurve, ...), got {type(curve).__name__}")
    meta: dict[str, Any] = {
        "curve": curve.describe(),
        "alpha_deg": float(alpha_deg),
        "ds": float(ds),
        "actuators": int(actuators),
        "direction": int(direction),
        "land_on_end": bool(land_on_end),
        "max_error": max_error,
    }
    start: tuple[float, float]
    points: PointBlocks
    if isinstance(curve, ImplicitCurve):
        start = project(curve, *curve.start, what="start")
        if max_error is None:
            points = step_blocks(
                curve, ds, direction=direction, max_steps=max_steps, land_on_end=land_on_end
            )
        else:
            points = shortened_blocks(
                curve, ds, max_error, direction=direction, max_steps=max_steps,
                land_on_end=land_on_end,
            )  # fmt: skip
    else:
        path = _path_of(curve, direction)
        length = check_regular(path, ds)
        if length / ds > max_steps:
            raise PlanError(
                f"the path is {length:.6g} long: about {length / ds:.3g} steps of Δs = {ds}, "
                f"more than the bound of {max_steps}; use a larger Δs or raise max_steps"
            )
        steps = (
            chain_blocks(path, ds, max_steps=max_steps)
            if max_error is None
            else _shortened_steps(path, ds, max_error, max_steps)
        )
        start = path.at(path.t0)
        points = _param_points(path, steps, land_on_end, ds)
    assembler = _Assembler(reduce_deg(alpha_deg), actuators, angle_tol_deg, meta)

    def events() -> Iterator[Plan]:
        for px, py, eps in points:
            yield assembler.block(px, py, eps)
        if assembler.seq == 0:
            raise PlanError(
                f"no intersection ahead of the start ({start[0]:.6g}, {start[1]:.6g}): the whole "
                f"path to its end lies within Δs = {ds} of it; use a smaller Δs, "
                f"or land on the end"
            )

    return _reslice(events(), block)


class PlanOptions(TypedDict, total=False):
    """The keywords of :func:`plan` (and of :func:`plan_blocks`, which also takes ``block``)."""

    alpha_deg: float
    ds: float
    actuators: int
    direction: int
    land_on_end: bool
    max_error: float | None
    angle_tol_deg: float
    max_steps: int


def plan(curve: Curve, **options: Unpack[PlanOptions]) -> Plan:
    """Plan the robot's steps along ``curve``: the blocks of :func:`plan_blocks`, joined.

    ``alpha_deg`` (α): actuator 1's axis to the x axis at the start, degrees
    (any finite value: it is reduced exactly modulo 360°; default 120); ``ds``
    (Δs): the step, in the curve's units (default 1); ``actuators`` (c): β =
    360°/c (default 3); ``direction`` (D): 1 — x increases, −1 — x decreases
    (for parametric curves the parameter's range sets the way; for implicit
    ones D picks the way at the start unless the curve has an orientation).
    The run stops as the paper's does — before a step whose intersection would
    pass the end — unless ``land_on_end``, which adds a shorter last step onto
    the end point.  ``max_error`` shortens any step whose chord would deviate
    from the curve by more than that.  ``angle_tol_deg``: turns at or below it
    are not made; ``max_steps``: the bound on the number of steps.  Raises
    :class:`PlanError` for anything that cannot be planned.  The whole plan in
    memory: :func:`plan_blocks` streams it.
    """
    blocks = list(plan_blocks(curve, **options))
    return blocks[0] if len(blocks) == 1 else Plan.concat(blocks)


def assemble(
    px: FloatArray,
    py: FloatArray,
    eps: FloatArray,
    *,
    alpha_deg: float,
    actuators: int,
    angle_tol_deg: float = ANGLE_TOL_DEG,
    meta: dict[str, Any] | None = None,
) -> Plan:
    """Events from the step points: start, then (rotate?, move) per step, as columns."""
    return _assemble(
        px,
        py,
        eps,
        carry=Carry.start(alpha_deg),
        actuators=actuators,
        angle_tol_deg=angle_tol_deg,
        meta=meta,
        with_start=True,
        first=0,
    )[0]


def _assemble(
    px: FloatArray,
    py: FloatArray,
    eps: FloatArray,
    *,
    carry: Carry,
    actuators: int,
    angle_tol_deg: float,
    meta: dict[str, Any] | None,
    with_start: bool,
    first: int,
) -> tuple[Plan, Carry]:
    """Events of the moves px[k] → px[k+1]: (rotate?, move) each, after a start row if asked."""
    dx, dy = np.diff(px), np.diff(py)
    phi = np.degrees(np.arctan2(dy, dx)) % 360.0  # eqs. 6–7, in [0°, 360°)
    sched = schedule(phi, carry.alpha_deg, actuators, angle_tol_deg, carry)
    n = len(phi)
    turned = sched.turned
    head = 1 if with_start else 0
    # Row of each step's move: after the start row and every earlier rotate/move.
    per_step = 1 + turned.astype(np.int64)
    move_row = np.cumsum(per_step) - (1 - head)
    rot_row = move_row[turned] - 1
    total = head + n + int(turned.sum())

    kind = np.full(total, StepKind.MOVE, dtype=np.int8)
    actuator = np.zeros(total, dtype=np.int64)
    direction = np.full(total, Direction.NONE, dtype=np.int8)
    theta = np.zeros(total)
    ds_col = np.zeros(total)
    x = np.empty(total)
    y = np.empty(total)
    alpha = np.empty(total)
    error = np.zeros(total)

    if with_start:
        kind[0] = StepKind.START
        x[0], y[0], alpha[0] = px[0], py[0], carry.alpha_deg

    kind[rot_row] = StepKind.ROTATE
    actuator[rot_row] = sched.actuator[turned]
    direction[rot_row] = sched.direction[turned]
    theta[rot_row] = sched.theta_deg[turned]
    x[rot_row] = px[:-1][turned]
    y[rot_row] = py[:-1][turned]
    alpha[rot_row] = sched.alpha_deg[turned]

    actuator[move_row] = sched.actuator
    ds_col[move_row] = norm(dx, dy)
    x[move_row] = px[1:]
    y[move_row] = py[1:]
    alpha[move_row] = sched.alpha_deg
    error[move_row] = eps
    plan_block = Plan(
        kind,
        actuator,
        direction,
        theta,
        ds_col,
        x,
        y,
        alpha,
        error,
        actuators=actuators,
        meta=meta,
        first=first,
    )
    assert sched.carry is not None
    return plan_block, sched.carry
