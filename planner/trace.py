"""Tracing an implicit curve F(x, y) = 0: its nodes in travel order, and points put on it.

An implicit curve has no parameter, so it is first traced: a predictor along the
tangent (−∂F/∂y, ∂F/∂x), then Newton back onto F = 0 along the gradient, in
steps a fraction of Δs long, from the start to the end point or once round a
closed curve.  Vertical tangents need no special case: nothing here assumes
y = f(x).  The trace orders the curve for :mod:`planner.implicit`, which takes
the step points on it; :func:`polish` puts a guess on the pair F(p) = 0,
|p − p_i|² = Δs² (eq. 1), :func:`project` a point onto the curve.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.curves import ImplicitCurve
from planner.errors import PlanError
from planner.stepping import coordinate_rounding

FloatArray = npt.NDArray[np.float64]

MAX_NODES = 5_000_000


@dataclass(frozen=True, slots=True)
class Trace:
    """Nodes on F = 0 in travel order, and whether the curve closed on itself."""

    x: FloatArray
    y: FloatArray
    closed: bool


def _grad(curve: ImplicitCurve, x: float, y: float) -> tuple[float, float, float]:
    """F and its gradient at (x, y), by central differences in one call."""
    h = 1e-7 * max(1.0, abs(x), abs(y))
    xs = np.array([x, x + h, x - h, x, x])
    ys = np.array([y, y, y, y + h, y - h])
    f = curve.value(xs, ys)
    with np.errstate(all="ignore"):  # F not finite here: the callers say where and why
        return float(f[0]), float((f[1] - f[2]) / (2 * h)), float((f[3] - f[4]) / (2 * h))


def project(
    curve: ImplicitCurve, x: float, y: float, *, what: str = "point"
) -> tuple[float, float]:
    """The nearest point of F = 0 along the gradient (Newton), or a PlanError."""
    f = math.nan
    for _ in range(60):
        f, fx, fy = _grad(curve, x, y)
        if not math.isfinite(f):
            why = curve.explain(x, y)
            raise PlanError(
                f"F is not finite at the {what} ({x:.6g}, {y:.6g})" + (f"; {why}" if why else "")
            )
        g2 = fx * fx + fy * fy
        if g2 == 0 or not math.isfinite(g2):
            raise PlanError(
                f"the curve {curve.label} is singular at the {what} ({x:.6g}, {y:.6g}): "
                f"its gradient is zero there, so it has no direction to follow"
            )
        dx, dy = -f * fx / g2, -f * fy / g2
        x, y = x + dx, y + dy
        if math.hypot(dx, dy) <= 1e-14 * max(1.0, abs(x), abs(y)):
            return x, y
    if abs(f) < 1e-9:
        return x, y
    raise PlanError(
        f"the {what} ({x:.6g}, {y:.6g}) is not on or near the curve {curve.label}: "
        f"Newton did not reach F = 0 from it (F = {f:.3g})"
    )


def _tangent(curve: ImplicitCurve, x: float, y: float, orient: int) -> tuple[float, float]:
    _, fx, fy = _grad(curve, x, y)
    n = math.hypot(fx, fy)
    if n == 0 or not math.isfinite(n):
        raise PlanError(f"the curve {curve.label} is singular near ({x:.6g}, {y:.6g})")
    return -fy / n * orient, fx / n * orient


def orientation_sign(curve: ImplicitCurve, direction: int) -> int:
    """+1 to travel along (−F_y, F_x), −1 the other way."""
    if curve.orientation == "ccw":
        return 1
    if curve.orientation == "cw":
        return -1
    x, y = project(curve, *curve.start, what="start")
    tx, _ = _tangent(curve, x, y, 1)
    if abs(tx) < 1e-12:
        return 1  # a vertical tangent: D says nothing, go counterclockwise
    return 1 if tx * direction > 0 else -1


#: A trace node: (x, y, unit tangent x, unit tangent y) in travel order.
Node = tuple[float, float, float, float]


def trace_nodes(
    curve: ImplicitCurve,
    *,
    spacing: float,
    direction: int = 1,
    max_length: float = math.inf,
    grow: float = 1.5,
    h_max: float | None = None,
    unit: str = "",
) -> Iterator[Node]:
    """Trace F = 0 from its start, node by node, to its end or round ``laps`` times.

    The predictor goes ``h`` along the tangent, the corrector projects back onto
    F = 0; ``h`` is halved while the projection lands too far or the tangent
    turns by more than 15°, and grows by ``grow`` up to ``h_max`` (``spacing``
    unless given) after each node.  The last node is the end point (or the
    start, after the last whole lap; or, for a fraction of a lap, the point that
    fraction of a lap's arc length past the start, :func:`planner.implicit.lap_point`).
    Raises :class:`PlanError` past ``max_length`` of curve (in ``unit``) without
    reaching it.
    """
    orient = orientation_sign(curve, direction)
    x, y = project(curve, *curve.start, what="start")
    end = None
    if curve.end is not None:
        end = project(curve, *curve.end, what="end")
    whole, fraction = divmod(curve.laps, 1.0)
    stop: Node | None = None  # where a fraction of a lap ends, passed after `whole` laps
    if end is None and fraction:
        # measured along a lap traced by this function, between its nodes by Hermite arcs
        from planner.implicit import lap_point

        px, py = lap_point(
            curve, fraction, spacing=spacing, direction=direction, max_length=max_length
        )
        if math.dist((x, y), (px, py)) <= 64 * coordinate_rounding(x, y):
            if not whole:
                raise PlanError(
                    f"{curve.laps:g} laps of {curve.label} end on its start: "
                    f"there is nothing to travel; ask for more laps"
                )
            stop = None  # the fraction is below the coordinates' rounding: whole laps
        else:
            stop = (px, py, *_tangent(curve, px, py, orient))
    top = spacing if h_max is None else h_max
    h = spacing
    x0, y0 = x, y
    t0x, t0y = _tangent(curve, x, y, orient)
    yield x, y, t0x, t0y
    travelled = 0.0
    first_step = 0.0
    nodes = 1
    laps_done = 0
    tx, ty = t0x, t0y
    while True:
        if nodes > MAX_NODES or travelled > max_length:
            goal = "its end point" if end else "its start again"
            hint = "check --end and the orientation" if end else "an open curve needs --end"
            if math.isfinite(max_length):
                hint += ", a longer one a larger max_steps or Δs"
            raise PlanError(
                f"the curve {curve.label} was traced for a length of {travelled:.6g}{unit} "
                f"without reaching {goal}; {hint}"
            )
        # Predictor along the tangent, corrector back onto F = 0.
        for _ in range(200):
            px, py = x + h * tx, y + h * ty
            try:
                qx, qy = project(curve, px, py, what="trace point")
            except PlanError:
                qx = qy = math.nan
            step = math.hypot(qx - x, qy - y) if math.isfinite(qx) else math.inf
            if step <= 1.5 * h:
                ntx, nty = _tangent(curve, qx, qy, orient)
                if ntx * tx + nty * ty > math.cos(math.radians(15)) and _straight_between(
                    curve, x, y, qx, qy, tx, ty, orient
                ):
                    break
            h /= 2
            if h < 1e-12 * max(1.0, abs(x), abs(y)):
                raise PlanError(
                    f"the curve {curve.label} cannot be followed past ({x:.6g}, {y:.6g}): "
                    f"it is not smooth there or it crosses itself"
                )
        else:  # pragma: no cover - the halving above raises first
            raise PlanError(f"cannot trace {curve.label} near ({x:.6g}, {y:.6g})")
        # Reached the end point?
        if end is not None and _passes(x, y, qx, qy, *end):
            yield end[0], end[1], *_tangent(curve, end[0], end[1], orient)
            return
        travelled += step
        first_step = first_step or step
        if end is None:
            # Back at the start of a closed curve (after leaving it)?
            at_start = (
                _pass_at(x, y, qx, qy, x0, y0)
                if travelled > 4 * first_step and ntx * t0x + nty * t0y > 0
                else None
            )
            if stop is not None:
                # Past the fraction's end on the last lap (the start counts if passed first)?
                at_stop = _pass_at(x, y, qx, qy, stop[0], stop[1])
                before = at_start is not None and at_stop is not None and at_start <= at_stop
                if (
                    at_stop is not None
                    and ntx * stop[2] + nty * stop[3] > 0
                    and laps_done + before == whole
                ):
                    yield stop
                    return
            if at_start is not None:
                laps_done += 1
                if stop is None and laps_done >= whole:
                    yield x0, y0, t0x, t0y
                    return
        x, y, tx, ty = qx, qy, ntx, nty
        yield x, y, tx, ty
        nodes += 1
        h = min(top, h * grow, max(spacing, travelled))


def _straight_between(
    curve: ImplicitCurve,
    x: float,
    y: float,
    qx: float,
    qy: float,
    tx: float,
    ty: float,
    orient: int,
) -> bool:
    """Whether the curve between two nodes bends no more than the nodes say (no S-bend).

    The chord's midpoint projected onto F = 0 must lie within a tenth of the
    chord from it, with a tangent within 15° of the first node's.
    """
    mx, my = 0.5 * (x + qx), 0.5 * (y + qy)
    try:
        px, py = project(curve, mx, my, what="trace point")
        ntx, nty = _tangent(curve, px, py, orient)
    except PlanError:
        return False
    chord = math.hypot(qx - x, qy - y)
    return math.hypot(px - mx, py - my) <= 0.1 * chord and ntx * tx + nty * ty > math.cos(
        math.radians(15)
    )


def trace(
    curve: ImplicitCurve,
    *,
    spacing: float | None,
    n_hint: int = 2000,
    direction: int = 1,
    max_length: float = math.inf,
) -> Trace:
    """Trace F = 0 from its start, in travel order, to its end or once round.

    ``spacing`` is the largest node spacing (None: the curve's size / ``n_hint``).
    """
    if spacing is None:
        # Size from a short probe: the distance to the end, else a lap guess.
        x, y = project(curve, *curve.start, what="start")
        end = None if curve.end is None else project(curve, *curve.end, what="end")
        spacing = max(1e-6, (math.dist((x, y), end) if end else 1.0) / max(n_hint, 10) * 4)
    nodes = list(trace_nodes(curve, spacing=spacing, direction=direction, max_length=max_length))
    xs = np.array([n[0] for n in nodes])
    ys = np.array([n[1] for n in nodes])
    closed = curve.end is None
    return Trace(xs, ys, closed)


def _passes(x1: float, y1: float, x2: float, y2: float, px: float, py: float) -> bool:
    """Whether the segment (x1, y1)–(x2, y2) passes by (px, py), within a tenth of its length.

    Trace nodes lie on the curve and the chords between them within h²κ/8 of it,
    so a point of the curve is "passed" when a chord comes that close to it.
    """
    return _pass_at(x1, y1, x2, y2, px, py) is not None


def _pass_at(x1: float, y1: float, x2: float, y2: float, px: float, py: float) -> float | None:
    """Where along the segment (0 < u ≤ 1) it passes by (px, py) (see :func:`_passes`), or None."""
    vx, vy = x2 - x1, y2 - y1
    ll = vx * vx + vy * vy
    if ll == 0:
        return None
    u = ((px - x1) * vx + (py - y1) * vy) / ll
    if not 0 < u <= 1:
        return None
    return u if math.hypot(x1 + u * vx - px, y1 + u * vy - py) <= 0.1 * math.sqrt(ll) else None


def polish(
    curve: ImplicitCurve, xi: float, yi: float, x: float, y: float, ds: float
) -> tuple[float, float]:
    """Newton on F(p) = 0, |p − p_i|² = Δs² (eq. 1) from a nearby guess."""
    for _ in range(40):
        f, fx, fy = _grad(curve, x, y)
        g = (x - xi) ** 2 + (y - yi) ** 2 - ds * ds
        gx, gy = 2 * (x - xi), 2 * (y - yi)
        det = fx * gy - fy * gx
        if det == 0 or not math.isfinite(det):
            break
        dx = (-f * gy + g * fy) / det
        dy = (-g * fx + f * gx) / det
        x, y = x + dx, y + dy
        if math.hypot(dx, dy) <= 1e-15 * max(1.0, abs(x), abs(y)):
            break
    return x, y


def check_on_curve(curve: ImplicitCurve, ds: float) -> None:
    """Refuse a start or end farther than Δs from the curve, with the distance."""
    for what, p in (("start", curve.start), ("end", curve.end)):
        if p is None:
            continue
        qx, qy = project(curve, *p, what=what)
        off = math.dist(p, (qx, qy))
        article = "an" if what == "end" else "a"
        if off > ds:
            raise PlanError(
                f"the {what} ({p[0]:.6g}, {p[1]:.6g}) is {off:.6g} from the curve {curve.label} "
                f"(its nearest point along the gradient is ({qx:.6g}, {qy:.6g})); "
                f"{article} {what} must lie on the curve to within one step Δs = {ds:.6g}"
            )
