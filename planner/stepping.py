"""The step points: circle–curve intersections, one after another (eq. 1).

From the robot's centre p_i on the path, the next centre is where the circle of
radius Δs around p_i meets the path, ahead of p_i (eqs. 1–5).  On a curve
p(t) (explicit curves have t = x) this is the root of

    g(t) = |p(t) − p_i|² − Δs²,   t ahead of t_i,

and the paper's choice of the forward intersection is, where several qualify,
the first one along the path.

Two solvers, one answer:

- :func:`march` is the safeguarded one: it walks the curve from t_i in
  sub-steps much shorter than Δs, brackets the first sign change of g and
  refines it with Brent's method.  It also applies the paper's direction test
  (eqs. 2–5) for y = f(x), and serves as the fallback of the fast solver.
- :func:`chain` is the fast one.  The points are sequential, but the whole
  chain g_k(t_{k-1}, t_k) = 0 is a lower-bidiagonal system: Newton's method on
  all of it at once needs only a linear recurrence per iteration, which numpy
  solves with a cumulative product and sum.  Arc-length guesses start it; every
  point is then checked (ahead, on the circle, no earlier crossing on a dense
  sample, the paper's direction test) and the first point that fails is done by
  :func:`march` instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.errors import PlanError

FloatArray = npt.NDArray[np.float64]
PointFn = Callable[[FloatArray], tuple[FloatArray, FloatArray]]

SUBSTEPS = 16  # sub-steps per Δs when marching: a crossing shorter than Δs/16 is missed
CHUNK = 4096  # steps solved at once by the chain solver
GRID_PER_STEP = 8  # dense-sample points per step for the chain's checks
NEWTON_ITERS = 12
REL_TOL = 1e-12  # |chord − Δs| / Δs at convergence


def sign(v: float) -> int:
    """The paper's sign: sign(0) = +1 (eqs. 2–5)."""
    return 1 if v >= 0 else -1


@dataclass(frozen=True, slots=True)
class Path:
    """A curve as the solvers see it: p(t) on [t0, t1] (t1 < t0 travels backwards).

    ``explicit`` marks y = f(x) with t = x, where the paper's direction test
    applies.
    """

    point: PointFn
    t0: float
    t1: float
    explicit: bool = False

    @property
    def sgn(self) -> int:
        return 1 if self.t1 > self.t0 else -1

    def at(self, t: float) -> tuple[float, float]:
        x, y = self.point(np.array([t]))
        return float(x[0]), float(y[0])

    def ahead(self, t: float, of: float) -> bool:
        return (t - of) * self.sgn > 0

    def clip(self, t: FloatArray) -> FloatArray:
        lo, hi = min(self.t0, self.t1), max(self.t0, self.t1)
        return np.clip(t, lo, hi)


def _brent(g: Callable[[float], float], a: float, b: float, ga: float, gb: float) -> float:
    """Brent's root finder on a bracket [a, b] with g(a)·g(b) ≤ 0."""
    if ga == 0.0:
        return a
    if gb == 0.0:
        return b
    c, gc = a, ga
    d = e = b - a
    for _ in range(100):
        if gb * gc > 0:
            c, gc = a, ga
            d = e = b - a
        if abs(gc) < abs(gb):
            a, b, c = b, c, b
            ga, gb, gc = gb, gc, gb
        tol = 2.0 * 2.2e-16 * abs(b) + 1e-15
        m = 0.5 * (c - b)
        if abs(m) <= tol or gb == 0.0:
            return b
        if abs(e) >= tol and abs(ga) > abs(gb):
            s = gb / ga
            if a == c:
                p, q = 2.0 * m * s, 1.0 - s
            else:
                q, r = ga / gc, gb / gc
                p = s * (2.0 * m * q * (q - r) - (b - a) * (r - 1.0))
                q = (q - 1.0) * (r - 1.0) * (s - 1.0)
            if p > 0:
                q = -q
            p = abs(p)
            if 2.0 * p < min(3.0 * m * q - abs(tol * q), abs(e * q)):
                e, d = d, p / q
            else:
                d = e = m
        else:
            d = e = m
        a, ga = b, gb
        b += d if abs(d) > tol else math.copysign(tol, m)
        gb = g(b)
    return b


def march(
    path: Path,
    t_i: float,
    ds: float,
    *,
    paper_rule: bool = True,
    centre: tuple[float, float] | None = None,
) -> tuple[float, float, float] | None:
    """The next step point from t_i: (t, x, y), or None when the path ends first.

    Walks the curve ahead of t_i in sub-steps of about Δs/16 of arc, collects the
    sign changes of g and refines each with Brent.  For y = f(x) with
    ``paper_rule`` it returns the first root whose move directions equal the
    predicted ones (eqs. 2–5), or the first root if none does; otherwise the
    first root along the path.  ``centre`` is the circle's centre when it is
    not p(t_i) (a measured robot centre off the curve, within Δs of p(t_i)).
    """
    xi, yi = path.at(t_i) if centre is None else centre
    sgn = path.sgn

    def g(t: float) -> float:
        x, y = path.at(t)
        return (x - xi) ** 2 + (y - yi) ** 2 - ds * ds

    # Predicted direction (eqs. 2–3): from x_f = x_i + D·Δs on y = f(x).
    d_y = 0
    t_stop = path.t1
    if path.explicit:
        x_f = xi + sgn * ds
        if paper_rule:
            y_f = path.at(x_f)[1]
            d_y = sign(y_f - yi) if math.isfinite(y_f) else 0
        # |x_{i+1} − x_i| ≤ Δs: no intersection lies further than x_f (a hair
        # beyond, for a flat curve whose root is x_f itself, up to rounding).
        x_far = x_f + sgn * 1e-9 * ds
        t_stop = x_far if (x_far - path.t1) * sgn < 0 else path.t1

    # Step size in t: about Δs/SUBSTEPS of arc, from the local speed.
    h = _substep(path, t_i, ds)
    roots: list[tuple[float, float, float]] = []
    t_a, g_a = t_i, -ds * ds
    block = 64
    while (t_stop - t_a) * sgn > 0:
        ts: FloatArray = t_a + sgn * h * np.arange(1, block + 1, dtype=np.float64)
        past = (ts - t_stop) * sgn >= 0
        if past.any():
            ts = ts[: int(np.argmax(past)) + 1]
            ts[-1] = t_stop
        xs, ys = path.point(ts)
        if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ys))):
            bad = int(np.argmax(~(np.isfinite(xs) & np.isfinite(ys))))
            raise PlanError(
                f"the curve is not finite at t = {ts[bad]:.6g} "
                f"(x = {xs[bad]:.6g}, y = {ys[bad]:.6g}), on the way from ({xi:.6g}, {yi:.6g})"
            )
        xa, ya = path.at(t_a)
        seg = np.hypot(
            np.diff(np.concatenate(([xa], xs))),
            np.diff(np.concatenate(([ya], ys))),
        )
        if seg.max() > ds / 4 and h > 1e-12 * max(1.0, abs(t_a)):
            h /= 8.0  # too coarse to see a crossing here: walk finer
            continue
        gs = (xs - xi) ** 2 + (ys - yi) ** 2 - ds * ds
        prev = np.concatenate(([g_a], gs[:-1]))
        starts = np.concatenate(([t_a], ts[:-1]))
        for k in np.nonzero((prev < 0) != (gs < 0))[0].tolist():
            t_root = _brent(g, float(starts[k]), float(ts[k]), float(prev[k]), float(gs[k]))
            x, y = path.at(t_root)
            if not path.ahead(t_root, t_i):
                continue
            if not paper_rule or not path.explicit:
                return t_root, x, y
            roots.append((t_root, x, y))
            if sign(y - yi) == d_y:
                return t_root, x, y
        t_a, g_a = float(ts[-1]), float(gs[-1])
        if seg.max() < ds / (4 * SUBSTEPS):
            h *= 2.0
    if not roots and abs(g_a) <= 1e-10 * ds * ds and path.ahead(t_a, t_i):
        # The circle meets the path at the very end of the range (a flat piece
        # ending at x_f, or a step landing on the end): a root, up to rounding.
        x, y = path.at(t_a)
        return t_a, x, y
    return roots[0] if roots else None


def _substep(path: Path, t: float, ds: float) -> float:
    """A step in t that moves about Δs/SUBSTEPS along the curve near t."""
    span = abs(path.t1 - path.t0)
    probe = max(1e-9 * max(1.0, abs(t)), min(span, ds) * 1e-3)
    x0, y0 = path.at(t)
    t2 = t + path.sgn * probe
    x1, y1 = path.at(t2)
    speed = math.hypot(x1 - x0, y1 - y0) / probe
    if not math.isfinite(speed) or speed <= 0:
        return probe
    return max(min(ds / SUBSTEPS / speed, span / 4), 1e-12 * max(1.0, abs(t)))


def arc_table(path: Path, n: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """t, x, y and cumulative chord length s on n points equally spaced in arc length.

    Two passes: equal steps in t, then resampled at equal arc length.
    """
    t = np.linspace(path.t0, path.t1, n)
    x, y = path.point(t)
    s = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    if s[-1] > 0:
        t = np.interp(np.linspace(0.0, s[-1], n), s, t)
        t[0], t[-1] = path.t0, path.t1
        x, y = path.point(t)
        s = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    return t, x, y, s


def _derivative(path: Path, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """dp/dt by central differences (one vectorised call)."""
    h = 1e-6 * np.maximum(1.0, np.abs(t))
    xs, ys = path.point(np.concatenate((t + h, t - h)))
    n = len(t)
    return (xs[:n] - xs[n:]) / (2 * h), (ys[:n] - ys[n:]) / (2 * h)


def _solve_chain(
    path: Path, t_start: float, guesses: FloatArray, ds: float
) -> tuple[FloatArray, FloatArray, FloatArray, bool]:
    """Newton on the whole chain |p(t_k) − p(t_{k−1})| = Δs, t_0 = t_start fixed."""
    t = np.concatenate(([t_start], guesses))
    ok = False
    x = y = t
    for _ in range(NEWTON_ITERS):
        x, y = path.point(t)
        dx, dy = np.diff(x), np.diff(y)
        g = dx * dx + dy * dy - ds * ds
        if not np.all(np.isfinite(g)):
            return t[1:], x[1:], y[1:], False
        # Converged: chords equal Δs to 1e-12 of Δs, or to the rounding of the coordinates.
        scale = max(1.0, float(np.max(np.abs(x))), float(np.max(np.abs(y))))
        if np.max(np.abs(g)) <= 2 * ds * (REL_TOL * ds + 16 * 2.2e-16 * scale):
            ok = True
            break
        px, py = _derivative(path, t)
        a = 2 * (dx * px[1:] + dy * py[1:])  # ∂g_k/∂t_k
        b = -2 * (dx * px[:-1] + dy * py[:-1])  # ∂g_k/∂t_{k−1}
        with np.errstate(all="ignore"):
            c = -b / a
            d = -g / a
            # δ_k = c_k δ_{k−1} + d_k, δ_0 = 0: δ = C · cumsum(d / C), C = cumprod(c).
            cc = np.concatenate(([1.0], c[1:]))
            C = np.cumprod(cc)
            delta = C * np.cumsum(d / C)
        if not np.all(np.isfinite(delta)):
            return t[1:], x[1:], y[1:], False
        t = t.copy()
        t[1:] += delta
        t[1:] = path.clip(t[1:])
    return t[1:], x[1:], y[1:], ok


def chain(
    path: Path, ds: float, *, max_steps: int, paper_rule: bool = True
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """All step points from t0 to the end: (t, x, y) including the start.

    The fast solver: chunks of :data:`CHUNK` steps by Newton on the chain,
    checked point by point, with :func:`march` for any point that fails its
    checks and for the last steps before the end.
    """
    x0, y0 = path.at(path.t0)
    ts: list[FloatArray] = [np.array([path.t0])]
    xs: list[FloatArray] = [np.array([x0])]
    ys: list[FloatArray] = [np.array([y0])]
    count = 0
    t_c = path.t0
    sgn = path.sgn
    while True:
        if count > max_steps:
            raise PlanError(
                f"the plan needs more than {max_steps} steps; raise max_steps or use a larger Δs"
            )
        # The remaining path, sampled densely in arc length.
        remaining = Path(path.point, t_c, path.t1, path.explicit)
        coarse_t, _, _, coarse_s = arc_table(remaining, 2049)
        length = float(coarse_s[-1])
        k_fast = min(CHUNK, int(length / ds) - 2)
        done_fast = 0
        if k_fast >= 4:
            span = min(length, (k_fast + 2) * ds * 1.05)
            t_hi = float(np.interp(span, coarse_s, coarse_t))
            grid_t, grid_x, grid_y, grid_s = arc_table(
                Path(path.point, t_c, t_hi, path.explicit), GRID_PER_STEP * (k_fast + 2) + 1
            )
            guess = np.interp(ds * np.arange(1, k_fast + 1), grid_s, grid_t)
            t_k, x_k, y_k, converged = _solve_chain(path, t_c, guess, ds)
            if converged:
                good = _check_chain(
                    path, t_c, t_k, x_k, y_k, grid_t, grid_x, grid_y, ds, paper_rule
                )
                done_fast = good
                if good:
                    ts.append(t_k[:good])
                    xs.append(x_k[:good])
                    ys.append(y_k[:good])
                    t_c = float(t_k[good - 1])
                    count += good
        if done_fast == k_fast and k_fast >= 4:
            continue
        # One careful step (a point that failed its checks, or the path's end).
        nxt = march(path, t_c, ds, paper_rule=paper_rule)
        if nxt is None:
            break
        t_n, x_n, y_n = nxt
        if (t_n - t_c) * sgn <= 0:
            break
        ts.append(np.array([t_n]))
        xs.append(np.array([x_n]))
        ys.append(np.array([y_n]))
        t_c = t_n
        count += 1
    return np.concatenate(ts), np.concatenate(xs), np.concatenate(ys)


def _check_chain(
    path: Path,
    t_start: float,
    t: FloatArray,
    x: FloatArray,
    y: FloatArray,
    grid_t: FloatArray,
    grid_x: FloatArray,
    grid_y: FloatArray,
    ds: float,
    paper_rule: bool,
) -> int:
    """How many leading points of a solved chain pass every check."""
    sgn = path.sgn
    x_start, y_start = path.at(t_start)
    x_prev = np.concatenate(([x_start], x[:-1]))
    y_prev = np.concatenate(([y_start], y[:-1]))
    t_prev = np.concatenate(([t_start], t[:-1]))
    bad = (t - t_prev) * sgn <= 0  # ahead
    bad |= (t - path.t1) * sgn > 0  # within the path
    chord = np.hypot(x - x_prev, y - y_prev)
    bad |= np.abs(chord - ds) > 1e-9 * ds
    if path.explicit:
        bad |= np.abs(x - x_prev) > ds * (1 + 1e-12)
        if paper_rule:
            y_f = path.point(x_prev + sgn * ds)[1]
            d_y = np.where(y_f - y_prev >= 0, 1, -1)
            r_y = np.where(y - y_prev >= 0, 1, -1)
            bad |= d_y != r_y
    # No earlier crossing: every dense-sample point strictly inside a step lies
    # inside that step's circle.
    order = t * sgn
    step = np.searchsorted(order, grid_t * sgn, side="left")
    inside = step < len(t)
    step = np.minimum(step, len(t) - 1)
    strictly = inside & ((grid_t - t_prev[step]) * sgn > 0) & ((t[step] - grid_t) * sgn > 0)
    dist2 = (grid_x - x_prev[step]) ** 2 + (grid_y - y_prev[step]) ** 2
    escaped = strictly & (dist2 > (ds * (1 + 1e-9)) ** 2)
    if escaped.any():
        bad[np.unique(step[escaped])] = True
    if not bad.any():
        return len(t)
    return int(np.argmax(bad))
