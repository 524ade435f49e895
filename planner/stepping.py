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
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.errors import PlanError, too_many_steps

FloatArray = npt.NDArray[np.float64]
PointFn = Callable[[FloatArray], tuple[FloatArray, FloatArray]]

SUBSTEPS = 16  # sub-steps per Δs when marching: a crossing shorter than Δs/16 is missed
CHUNK = 4096  # steps solved at once by the chain solver
GRID_PER_STEP = 8  # dense-sample points per step for the chain's checks
COARSE = 8  # the window's first pass (arc length only) is this many times sparser
NEWTON_ITERS = 12
REL_TOL = 1e-12  # |chord − Δs| / Δs at convergence


def norm(dx: FloatArray, dy: FloatArray) -> FloatArray:
    """√(dx² + dy²) elementwise: np.hypot's value to a rounding, 2.5–15× faster here.

    The squares are summed directly; where they would overflow or underflow
    (a length beyond 1e150 or below 1e-150) np.hypot takes over.
    """
    with np.errstate(over="ignore", under="ignore"):
        out: FloatArray = np.sqrt(dx * dx + dy * dy)
    odd = ~((out > 1e-150) & (out < 1e150))
    if odd.any():
        dx, dy = np.broadcast_arrays(dx, dy)
        out[odd] = np.hypot(dx[odd], dy[odd])
    return out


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
    why: Callable[[float], str] | None = None  # which sub-expression is not finite at t

    def not_finite(self, t: float) -> str:
        """ "; <why>" for a message about a point where the curve is not finite ("" if unknown)."""
        why = self.why(t) if self.why is not None else ""
        return f"; {why}" if why else ""

    @property
    def t_scale(self) -> float:
        """The size of the parameter's range: what a tolerance in t is relative to."""
        return max(abs(self.t0), abs(self.t1), abs(self.t1 - self.t0)) or 1.0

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


def _brent(
    g: Callable[[float], float], a: float, b: float, ga: float, gb: float, floor: float
) -> float:
    """Brent's root finder on a bracket [a, b] with g(a)·g(b) ≤ 0.

    Converged within two roundings of b, or ``floor`` (the rounding of the
    path's parameter range: no absolute tolerance, the curve sets the scale).
    """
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
        tol = 2.0 * 2.2e-16 * abs(b) + floor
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
    rounding = coordinate_rounding(xi, yi)  # of the coordinates here
    t_floor = 2.2e-16 * path.t_scale  # of the parameter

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
        x_far = x_f + sgn * (1e-9 * ds + 64 * rounding)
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
            var = "x" if path.explicit else "t"
            raise PlanError(
                f"the curve is not finite at {var} = {ts[bad]:.6g} "
                f"(x = {xs[bad]:.6g}, y = {ys[bad]:.6g}), on the way from ({xi:.6g}, {yi:.6g})"
                + path.not_finite(float(ts[bad]))
            )
        xa, ya = path.at(t_a)
        seg = norm(np.diff(np.concatenate(([xa], xs))), np.diff(np.concatenate(([ya], ys))))
        if seg.max() > ds / 4 and h > 1e-12 * max(path.t_scale, abs(t_a)):
            h /= 8.0  # too coarse to see a crossing here: walk finer
            continue
        gs = (xs - xi) ** 2 + (ys - yi) ** 2 - ds * ds
        prev = np.concatenate(([g_a], gs[:-1]))
        starts = np.concatenate(([t_a], ts[:-1]))
        for k in np.nonzero((prev < 0) != (gs < 0))[0].tolist():
            t_root = _brent(
                g, float(starts[k]), float(ts[k]), float(prev[k]), float(gs[k]), t_floor
            )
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
    if not roots and abs(g_a) <= 2 * ds * (5e-11 * ds + 64 * rounding) and path.ahead(t_a, t_i):
        # The circle meets the path at the very end of the range (a flat piece
        # ending at x_f, or a step landing on the end): a root, up to rounding.
        x, y = path.at(t_a)
        return t_a, x, y
    return roots[0] if roots else None


def _substep(path: Path, t: float, ds: float) -> float:
    """A step in t that moves about Δs/SUBSTEPS along the curve near t."""
    span = abs(path.t1 - path.t0)
    probe = max(1e-9 * max(abs(t), path.t_scale), min(span, ds) * 1e-3)
    x0, y0 = path.at(t)
    t2 = t + path.sgn * probe
    x1, y1 = path.at(t2)
    speed = math.hypot(x1 - x0, y1 - y0) / probe
    if not math.isfinite(speed) or speed <= 0:
        return probe
    return max(min(ds / SUBSTEPS / speed, span / 4), 1e-12 * max(abs(t), path.t_scale))


def _cumulative(x: FloatArray, y: FloatArray) -> FloatArray:
    s = np.empty(len(x))
    s[0] = 0.0
    np.cumsum(norm(x[1:] - x[:-1], y[1:] - y[:-1]), out=s[1:])
    return s


def coordinate_rounding(*values: float) -> float:
    """The rounding of coordinates of these sizes: 2⁻⁵² of the largest (at least of 1e-300)."""
    return 2.2e-16 * max(*(abs(v) for v in values), 1e-300)


def _ulp(x: FloatArray, y: FloatArray) -> float:
    """The rounding of the coordinates: 2⁻⁵² of the largest of them (at least of 1e-300)."""
    return 2.2e-16 * max(float(np.max(np.abs(x))), float(np.max(np.abs(y))), 1e-300)


@dataclass(slots=True)
class _Window:
    """The path ahead of t_c sampled at about equal arc length (the chain's guesses and checks)."""

    t: FloatArray
    x: FloatArray
    y: FloatArray
    s: FloatArray
    to_end: bool  # the window reaches the path's end


def _window(path: Path, t_c: float, length: float, n: int, rate: float) -> tuple[_Window, float]:
    """``length`` of arc ahead of t_c (or less, at the end) on n points; and t per unit arc.

    A coarse pass in equal steps of t finds how far the arc reaches; the window's
    points are then placed at equal arc length from it.

    ``rate`` (t per unit of arc) guesses how far in t that length reaches; it is
    corrected while the window grows, and returned for the next window.
    """
    sgn = path.sgn
    far = abs(path.t1 - t_c)
    for _ in range(60):
        want = length * rate * 1.1
        span = min(far, want)
        to_end = span >= far
        t_hi = path.t1 if to_end else t_c + sgn * span
        # A coarse pass (COARSE times sparser) measures the arc; near the end, fewer
        # points for the shorter rest (as densely as a full window).
        t = np.linspace(t_c, t_hi, max(17, min(n, int(n * span / want) + 2) // COARSE))
        x, y = path.point(t)
        s = _cumulative(x, y)
        if not np.isfinite(s[-1]):
            break  # the chain's solver and the march report where
        if s[-1] >= length or to_end:
            if s[-1] > 0:
                keep = min(length, float(s[-1]))
                m = max(17, min(n, int(n * keep / length) + 2))
                t2 = np.interp(np.linspace(0.0, keep, m), s, t)
                t2[0] = t_c
                if keep == s[-1]:
                    t2[-1] = t_hi
                x, y = path.point(t2)
                t = t2
                s = _cumulative(x, y)
                rate = abs(float(t[-1]) - t_c) / max(float(s[-1]), 1e-300)
            return _Window(t, x, y, s, to_end and s[-1] <= length), rate
        rate *= 4.0 if s[-1] <= 0 else min(4.0, 1.2 * length / float(s[-1]))
    return _Window(t, x, y, s, True), rate


def _derivative(path: Path, t: FloatArray, h: FloatArray) -> tuple[FloatArray, FloatArray]:
    """dp/dt by central differences of half-width h (one vectorised call)."""
    xs, ys = path.point(np.concatenate((t + h, t - h)))
    n = len(t)
    return (xs[:n] - xs[n:]) / (2 * h), (ys[:n] - ys[n:]) / (2 * h)


def _solve_chain(
    path: Path, t_start: float, guesses: FloatArray, ds: float, h: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, bool]:
    """Newton on the whole chain |p(t_k) − p(t_{k−1})| = Δs, t_0 = t_start fixed.

    The Jacobian is taken once, at the guesses (a simplified Newton: the
    guesses are within a small fraction of a step of the roots, so each
    iteration still gains several digits).
    """
    t = np.concatenate(([t_start], guesses))
    ok = False
    x = y = t
    px, py = _derivative(path, t, h)
    for _ in range(NEWTON_ITERS):
        x, y = path.point(t)
        dx, dy = np.diff(x), np.diff(y)
        g = dx * dx + dy * dy - ds * ds
        if not np.all(np.isfinite(g)):
            return t[1:], x[1:], y[1:], False
        # Converged: chords equal Δs to 1e-12 of Δs, or to the rounding of the coordinates.
        if np.max(np.abs(g)) <= 2 * ds * (REL_TOL * ds + 16 * _ulp(x, y)):
            ok = True
            break
        a = 2 * (dx * px[1:] + dy * py[1:])  # ∂g_k/∂t_k
        b = -2 * (dx * px[:-1] + dy * py[:-1])  # ∂g_k/∂t_{k−1}
        with np.errstate(all="ignore"):
            c = -b / a
            d = -g / a
            # δ_k = c_k δ_{k−1} + d_k, δ_0 = 0: δ = C · cumsum(d / C), C = cumprod(c).
            c[0] = 1.0
            C = np.cumprod(c)
            delta = C * np.cumsum(d / C)
        if not np.all(np.isfinite(delta)):
            return t[1:], x[1:], y[1:], False
        t = t.copy()
        t[1:] += delta
        t[1:] = path.clip(t[1:])
    return t[1:], x[1:], y[1:], ok


def chain_blocks(
    path: Path, ds: float, *, max_steps: int, paper_rule: bool = True
) -> Iterator[tuple[FloatArray, FloatArray, FloatArray]]:
    """The step points from t0 to the end, in blocks of (t, x, y); the first holds the start.

    The fast solver: windows of :data:`CHUNK` steps solved by Newton on the
    chain, checked point by point, with :func:`march` for any point that fails
    its checks and for the last steps before the end.  Every window is local
    (it samples only the path ahead of the robot), so the work per step does not
    grow with the path; every check is scaled to the coordinates' rounding, so
    it holds however small Δs is beside them.
    """
    x0, y0 = path.at(path.t0)
    yield np.array([path.t0]), np.array([x0]), np.array([y0])
    count = 0
    t_c = path.t0
    sgn = path.sgn
    rate = _initial_rate(path, ds)
    careful: list[tuple[float, float, float]] = []
    while True:
        if count > max_steps:
            raise too_many_steps(max_steps)
        want = CHUNK + 2
        win, rate = _window(path, t_c, want * ds * 1.05, GRID_PER_STEP * want + 1, rate)
        length = float(win.s[-1])
        k_fast = min(CHUNK, int(length / ds) - 1) if win.to_end else CHUNK
        good = 0
        if k_fast >= 4 and np.isfinite(length):
            guess = np.interp(ds * np.arange(1, k_fast + 1), win.s, win.t)
            h = np.maximum(np.abs(np.diff(np.concatenate(([t_c], guess)))), 1e-300) * 0.25
            h = np.concatenate((h[:1], h))
            t_k, x_k, y_k, converged = _solve_chain(path, t_c, guess, ds, h)
            if converged:
                good = _check_chain(path, t_c, t_k, x_k, y_k, win, ds, paper_rule)
                if good:
                    if careful:
                        yield _points(careful)
                        careful = []
                    yield t_k[:good], x_k[:good], y_k[:good]
                    t_c = float(t_k[good - 1])
                    count += good
        if good == k_fast and k_fast >= 4:
            continue
        # One careful step (a point that failed its checks, or the path's end); the
        # careful steps in a row go out as one block.
        nxt = march(path, t_c, ds, paper_rule=paper_rule)
        if nxt is None or (nxt[0] - t_c) * sgn <= 0:
            break
        careful.append(nxt)
        t_c = nxt[0]
        count += 1
        if len(careful) >= CHUNK:
            yield _points(careful)
            careful = []
    if careful:
        yield _points(careful)


def _points(
    steps: list[tuple[float, float, float]],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(t, x, y) columns of a list of step points."""
    a = np.array(steps, dtype=np.float64).reshape(-1, 3)
    return a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy()


def _initial_rate(path: Path, ds: float) -> float:
    """t per unit of arc near the start (a first guess for the windows)."""
    probe = max(1e-9 * max(abs(path.t0), path.t_scale), min(abs(path.t1 - path.t0), ds) * 1e-3)
    x0, y0 = path.at(path.t0)
    x1, y1 = path.at(path.t0 + path.sgn * probe)
    moved = math.hypot(x1 - x0, y1 - y0)
    return probe / moved if math.isfinite(moved) and moved > 0 else 1.0


def chain(
    path: Path, ds: float, *, max_steps: int, paper_rule: bool = True
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """All step points from t0 to the end: (t, x, y) including the start."""
    blocks = list(chain_blocks(path, ds, max_steps=max_steps, paper_rule=paper_rule))
    return (
        np.concatenate([b[0] for b in blocks]),
        np.concatenate([b[1] for b in blocks]),
        np.concatenate([b[2] for b in blocks]),
    )


def _check_chain(
    path: Path,
    t_start: float,
    t: FloatArray,
    x: FloatArray,
    y: FloatArray,
    win: _Window,
    ds: float,
    paper_rule: bool,
) -> int:
    """How many leading points of a solved chain pass every check.

    The tolerances are 1e-9 of Δs plus a few roundings of the coordinates: a
    chord between points near (4, 16) cannot be known better than ~1e-14
    however small Δs is.
    """
    sgn = path.sgn
    x_start, y_start = path.at(t_start)
    x_prev = np.concatenate(([x_start], x[:-1]))
    y_prev = np.concatenate(([y_start], y[:-1]))
    t_prev = np.concatenate(([t_start], t[:-1]))
    slack = 1e-9 * ds + 64 * _ulp(x, y)
    not_ahead = (t - t_prev) * sgn <= 0
    bad = not_ahead | ((t - path.t1) * sgn > 0)  # ahead, within the path
    chord = norm(x - x_prev, y - y_prev)
    bad |= np.abs(chord - ds) > slack
    if path.explicit:
        bad |= np.abs(x - x_prev) > ds + slack
        if paper_rule:
            y_f = path.point(x_prev + sgn * ds)[1]
            bad |= (y_f - y_prev >= 0) != (y - y_prev >= 0)
    # No earlier crossing: every dense-sample point strictly inside a step lies
    # inside that step's circle.  Up to the first point that is not ahead the points
    # run in travel order, as the samples do: the step of each sample is how many
    # points lie before it, counted by a histogram of where the points fall among
    # the samples; the samples of the steps are then a prefix of the window's.
    ordered = int(np.argmax(not_ahead)) if not_ahead.any() else len(t)
    w_order = win.t if sgn > 0 else -win.t
    where = np.searchsorted(w_order, t[:ordered] * sgn, side="right")
    step = np.cumsum(np.bincount(where, minlength=len(win.t) + 1)[: len(win.t)])
    m = int(np.searchsorted(step, ordered, side="left"))  # samples within the steps
    k = step[:m]
    wt = win.t[:m]
    # Strictly inside: after its step's start (t_start for the first) and before its end.
    strictly = (wt != t[k]) & (wt != t_start)
    dist2 = (win.x[:m] - x_prev[k]) ** 2 + (win.y[:m] - y_prev[k]) ** 2
    escaped = strictly & (dist2 > (ds + slack) ** 2)
    if escaped.any():
        bad[np.unique(k[escaped])] = True
    if not bad.any():
        return len(t)
    return int(np.argmax(bad))
