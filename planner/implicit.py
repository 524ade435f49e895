"""Implicit curves F(x, y) = 0: tracing, and the step points on them.

An implicit curve has no parameter, so it is first traced: a predictor along the
tangent (−∂F/∂y, ∂F/∂x), then Newton back onto F = 0 along the gradient, in
steps a fraction of Δs long, from the start to the end point or once round a
closed curve.  Vertical tangents need no special case: nothing here assumes
y = f(x).  The trace orders the curve; each step point is then the first node
where the distance from the robot reaches Δs, polished by Newton on the pair
F(p) = 0, |p − p_i|² = Δs² (eq. 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.curves import ImplicitCurve
from planner.errors import PlanError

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
    orient = orientation_sign(curve, direction)
    x, y = project(curve, *curve.start, what="start")
    end = None
    if curve.end is not None:
        end = project(curve, *curve.end, what="end")
    if spacing is None:
        # Size from a short probe: the distance to the end, else a lap guess.
        spacing = max(1e-6, (math.dist((x, y), end) if end else 1.0) / max(n_hint, 10) * 4)
    h_max = spacing
    h = h_max
    xs, ys = [x], [y]
    x0, y0 = x, y
    t0x, t0y = _tangent(curve, x, y, orient)
    travelled = 0.0
    laps_left = curve.laps
    lap_length = 0.0
    closed = False
    tx, ty = t0x, t0y
    while True:
        if len(xs) > MAX_NODES or travelled > max_length:
            raise PlanError(
                f"the curve {curve.label} was traced for {travelled:.6g} without reaching "
                + ("its end point" if end else "its start again (is it closed?)")
                + "; give an end point or check the orientation"
            )
        # Predictor along the tangent, corrector back onto F = 0.
        for _ in range(40):
            px, py = x + h * tx, y + h * ty
            try:
                qx, qy = project(curve, px, py, what="trace point")
            except PlanError:
                qx = qy = math.nan
            step = math.hypot(qx - x, qy - y) if math.isfinite(qx) else math.inf
            if step <= 1.5 * h:
                ntx, nty = _tangent(curve, qx, qy, orient)
                if ntx * tx + nty * ty > math.cos(math.radians(15)):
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
            xs.append(end[0])
            ys.append(end[1])
            break
        travelled += step
        # Back at the start of a closed curve (after leaving it)?
        if (
            end is None
            and travelled > 4 * h_max
            and _passes(x, y, qx, qy, x0, y0)
            and ntx * t0x + nty * t0y > 0
        ):
            lap_length = lap_length or travelled
            laps_left -= 1
            if laps_left <= 1e-12:
                xs.append(x0)
                ys.append(y0)
                closed = True
                break
        x, y, tx, ty = qx, qy, ntx, nty
        xs.append(x)
        ys.append(y)
        h = min(h_max, h * 1.5)
    return Trace(np.array(xs), np.array(ys), closed)


def _passes(x1: float, y1: float, x2: float, y2: float, px: float, py: float) -> bool:
    """Whether the segment (x1, y1)–(x2, y2) passes by (px, py), within a tenth of its length.

    Trace nodes lie on the curve and the chords between them within h²κ/8 of it,
    so a point of the curve is "passed" when a chord comes that close to it.
    """
    vx, vy = x2 - x1, y2 - y1
    ll = vx * vx + vy * vy
    if ll == 0:
        return False
    u = ((px - x1) * vx + (py - y1) * vy) / ll
    if not 0 < u <= 1:
        return False
    return math.hypot(x1 + u * vx - px, y1 + u * vy - py) <= 0.1 * math.sqrt(ll)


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


def steps(
    curve: ImplicitCurve, ds: float, *, direction: int, max_steps: int
) -> tuple[FloatArray, FloatArray, Trace]:
    """Step points on an implicit curve, start included, and the trace they came from.

    The start and the end must lie on the curve to within one step Δs
    (:func:`check_on_curve`).
    """
    check_on_curve(curve, ds)
    tr = trace(curve, spacing=ds / 8, direction=direction, max_length=(max_steps + 2) * ds * 4)
    nx, ny = tr.x, tr.y
    out_x, out_y = [float(nx[0])], [float(ny[0])]
    k = 0  # trace node at or behind the robot
    n = len(nx)
    while len(out_x) <= max_steps + 1:
        xi, yi = out_x[-1], out_y[-1]
        d2 = (nx[k + 1 :] - xi) ** 2 + (ny[k + 1 :] - yi) ** 2
        hit = np.nonzero(d2 >= ds * ds)[0]
        if len(hit) == 0:
            break  # the next intersection would pass the end
        j = k + 1 + int(hit[0])
        # Linear guess between nodes j−1 and j, then Newton onto both equations.
        da = math.sqrt(float((nx[j - 1] - xi) ** 2 + (ny[j - 1] - yi) ** 2))
        db = math.sqrt(float(d2[hit[0]]))
        u = 0.0 if db == da else (ds - da) / (db - da)
        gx = float(nx[j - 1] + u * (nx[j] - nx[j - 1]))
        gy = float(ny[j - 1] + u * (ny[j] - ny[j - 1]))
        x, y = polish(curve, xi, yi, gx, gy, ds)
        if (
            math.dist((x, y), (gx, gy)) > ds / 4
            or abs(math.dist((x, y), (xi, yi)) - ds) > 1e-9 * ds
        ):
            x, y = gx, gy  # Newton left the neighbourhood: keep the traced point
        out_x.append(x)
        out_y.append(y)
        k = j - 1
    else:
        raise PlanError(
            f"the plan needs more than {max_steps} steps; raise max_steps or use a larger Δs"
        )
    if n < 2:
        raise PlanError(f"the curve {curve.label} is too short to trace")
    return np.array(out_x), np.array(out_y), tr
