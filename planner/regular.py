"""Is the path one the method can follow?  Finite, continuous, smooth (requirement 1).

The paper asks for "a continuous function with continuous first derivative".
These checks run on a dense sample of the path before any step is planned and
say where a path fails, rather than letting the root finder wander:

- not finite: a NaN or infinity at some t (x);
- a jump: a sample interval whose chord does not shrink when the interval is
  halved again and again (a continuous curve's does);
- a kink: a turn of the tangent that does not vanish when the neighbourhood
  shrinks (a smooth curve's turning angle goes to zero with the spacing).

All three are vectorised over the candidate intervals.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from planner.errors import PlanError
from planner.stepping import Path, norm

FloatArray = npt.NDArray[np.float64]

GRID = 8193
HALVINGS = 60
KINK_DEG = 5.0  # a tangent turn that stays above this at every scale is a kink
ZOOMS = 8


def _where(path: Path, t: float) -> str:
    return f"x = {t:.6g}" if path.explicit else f"t = {t:.6g}"


LARGEST = 1e150  # the largest coordinate (its square and sums of squares stay finite)


def check_regular(path: Path, ds: float) -> float:
    """Raise :class:`PlanError` naming where ``path`` is not finite, continuous or smooth.

    Returns the path's length as its sample's chords add up (a little short of the arc).
    """
    t = np.linspace(path.t0, path.t1, GRID)
    x, y = path.point(t)
    finite = np.isfinite(x) & np.isfinite(y)
    if not finite.all():
        k = int(np.argmax(~finite))
        raise PlanError(
            f"the curve is not finite at {_where(path, float(t[k]))} "
            f"(x = {x[k]:.6g}, y = {y[k]:.6g}){path.not_finite(float(t[k]))}; the robot needs "
            f"a defined path from start to end"
        )
    size = np.maximum(np.abs(x), np.abs(y))
    if float(size.max()) > LARGEST:
        k = int(np.argmax(size > LARGEST))  # the first sample beyond
        raise PlanError(
            f"the curve reaches ({x[k]:.6g}, {y[k]:.6g}) at {_where(path, float(t[k]))}: "
            f"coordinates beyond {LARGEST:g} overflow float64 when squared (the step's circle "
            f"equation); scale the curve and Δs down"
        )
    length = _check_jumps(path, t, x, y, ds)
    _check_kinks(path, t, x, y)
    return length


def _check_jumps(path: Path, t: FloatArray, x: FloatArray, y: FloatArray, ds: float) -> float:
    """Refuse a jump; the sum of the sample's chords (the path's length) otherwise."""
    chord = norm(np.diff(x), np.diff(y))
    length = float(np.sum(chord))
    # On a continuous curve neighbouring chords of an even sample are alike; a
    # chord well above a neighbour may hide a jump.
    # (Against the smaller neighbour: a jump met by a sample point splits in two.)
    before = np.concatenate((chord[:1], chord[:-1]))
    after = np.concatenate((chord[1:], chord[-1:]))
    candidates = np.nonzero(chord > 1.5 * np.minimum(before, after))[0]
    if len(candidates) == 0:
        return length
    a, b = t[candidates].copy(), t[candidates + 1].copy()
    xa, ya = x[candidates].copy(), y[candidates].copy()
    xb, yb = x[candidates + 1].copy(), y[candidates + 1].copy()
    start_chord = chord[candidates]
    for _ in range(HALVINGS):
        m = 0.5 * (a + b)
        xm, ym = path.point(m)
        go_left = np.hypot(xm - xa, ym - ya) >= np.hypot(xb - xm, yb - ym)
        b, xb, yb = np.where(go_left, m, b), np.where(go_left, xm, xb), np.where(go_left, ym, yb)
        a, xa, ya = np.where(go_left, a, m), np.where(go_left, xa, xm), np.where(go_left, ya, ym)
    final = np.hypot(xb - xa, yb - ya)
    if not np.all(np.isfinite(final)):
        k = int(np.argmax(~np.isfinite(final)))
        raise PlanError(
            f"the curve is not finite near {_where(path, float(a[k]))}"
            + path.not_finite(float(a[k]))
        )
    size = max(float(np.max(np.abs(x))), float(np.max(np.abs(y))), 1e-300)  # the curve's scale
    jumps = final > np.maximum(1e-3 * ds, 1e-9 * np.maximum(size, np.abs(ya)))
    jumps &= final > 0.25 * start_chord
    if jumps.any():
        k = int(np.argmax(jumps))
        raise PlanError(
            f"the curve is not continuous near {_where(path, float(a[k]))}: it jumps by "
            f"{final[k]:.6g} there, from ({xa[k]:.6g}, {ya[k]:.6g}) to ({xb[k]:.6g}, {yb[k]:.6g}), "
            f"which no step of Δs = {ds} can follow along the curve"
        )
    return length


def _turning(x: FloatArray, y: FloatArray) -> FloatArray:
    """Turning angle (degrees) at each interior sample point."""
    h = np.arctan2(np.diff(y), np.diff(x))
    turn = np.abs((np.diff(h) + np.pi) % (2 * np.pi) - np.pi)
    return np.degrees(turn)


def _check_kinks(path: Path, t: FloatArray, x: FloatArray, y: FloatArray) -> None:
    turn = _turning(x, y)
    candidates = np.nonzero(turn > 4 * KINK_DEG)[0] + 1
    for k in candidates[:256].tolist():
        lo, hi = float(t[k - 1]), float(t[k + 1])
        worst = 0.0
        centre = float(t[k])
        for _ in range(ZOOMS):
            ts = np.linspace(lo, hi, 33)
            xs, ys = path.point(ts)
            tt = _turning(xs, ys)
            j = int(np.argmax(tt)) + 1
            worst = float(tt[j - 1])
            centre = float(ts[j])
            lo, hi = float(ts[j - 1]), float(ts[j + 1])
            if worst < KINK_DEG:
                break
        if worst >= KINK_DEG:
            raise PlanError(
                f"the curve is not smooth near {_where(path, centre)}: its direction turns by "
                f"{worst:.3g}° at a point; the method needs a continuous first derivative there"
            )
