"""The step points on an implicit curve F(x, y) = 0, in blocks, vectorised.

The curve is traced (:mod:`planner.trace`) and each step point is the first
node where the distance from the robot reaches Δs, polished by Newton on the
pair F(p) = 0, |p − p_i|² = Δs² (eq. 1): here for thousands of steps at once
(:func:`step_blocks`), or one by one where ε must stay under a bound
(:func:`shortened_blocks`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from planner.curves import ImplicitCurve
from planner.errors import PlanError, shorter_step, too_many_steps
from planner.stepping import coordinate_rounding, norm
from planner.trace import FloatArray, Node, check_on_curve, polish, project, trace_nodes

NODE_STEPS = 512  # trace nodes at most this many steps apart (and 15° of turn)
CHUNK = 4096  # steps solved at once
SCAN = 32  # steps per sub-block of the chain's linear recurrence (its products stay O(1))
NEWTON_ITERS = 10
REFRESH = 3  # iterations between fresh gradients in the chain's Newton


def _hermite_length(
    x: FloatArray, y: FloatArray, tx: FloatArray, ty: FloatArray, chord: FloatArray
) -> FloatArray:
    """Arc length of each cubic Hermite piece between consecutive nodes (3-point Gauss).

    The pieces' tangents are the nodes' unit tangents times the chord.  Arc
    length, not the chord, is what the windows' guesses count steps in: a chord
    is short of the arc by θ²/24 of it (0.3 % at 15° of turn per node), an error
    that would add up over thousands of steps.
    """
    out = np.zeros(len(chord))
    for u, w in ((0.5 - 0.5 * math.sqrt(0.6), 5 / 18), (0.5, 8 / 18),
                 (0.5 + 0.5 * math.sqrt(0.6), 5 / 18)):  # fmt: skip
        d00, d10, d01, d11 = (
            6 * u * u - 6 * u,
            3 * u * u - 4 * u + 1,
            6 * u - 6 * u * u,
            3 * u * u - 2 * u,
        )
        dx = d00 * x[:-1] + d10 * chord * tx[:-1] + d01 * x[1:] + d11 * chord * tx[1:]
        dy = d00 * y[:-1] + d10 * chord * ty[:-1] + d01 * y[1:] + d11 * chord * ty[1:]
        out += w * norm(dx, dy)
    return out


class _Trace:
    """Trace nodes pulled on demand, with arc length and cubic Hermite interpolation."""

    def __init__(self, nodes: Iterator[Node]) -> None:
        self._nodes = nodes
        self.done = False
        first = next(nodes)
        self.x = np.array([first[0]])
        self.y = np.array([first[1]])
        self.tx = np.array([first[2]])
        self.ty = np.array([first[3]])
        self.s = np.array([0.0])  # arc length of the Hermite curve at each node
        self.chord = np.zeros(0)  # node-to-node chords (the Hermite tangents' scale)
        self.base = 0.0  # arc length dropped from the front (nodes behind the robot)

    def extend(self, until: float) -> None:
        """Pull nodes until the trace reaches arc length ``until`` (or its end)."""
        got: list[Node] = []
        reach = float(self.s[-1])
        last_x, last_y = float(self.x[-1]), float(self.y[-1])
        while not self.done and reach < until:
            try:
                node = next(self._nodes)
            except StopIteration:
                self.done = True
                break
            reach += math.hypot(node[0] - last_x, node[1] - last_y)
            last_x, last_y = node[0], node[1]
            got.append(node)
        if got:
            arr = np.array(got)
            x = np.concatenate((self.x[-1:], arr[:, 0]))
            y = np.concatenate((self.y[-1:], arr[:, 1]))
            tx = np.concatenate((self.tx[-1:], arr[:, 2]))
            ty = np.concatenate((self.ty[-1:], arr[:, 3]))
            chord = norm(np.diff(x), np.diff(y))
            arc = _hermite_length(x, y, tx, ty, chord)
            self.s = np.concatenate((self.s, self.s[-1] + np.cumsum(arc)))
            self.chord = np.concatenate((self.chord, chord))
            self.x = np.concatenate((self.x, x[1:]))
            self.y = np.concatenate((self.y, y[1:]))
            self.tx = np.concatenate((self.tx, tx[1:]))
            self.ty = np.concatenate((self.ty, ty[1:]))

    def drop_before(self, s: float) -> None:
        """Forget nodes wholly behind arc length ``s`` (memory stays bounded)."""
        k = int(np.searchsorted(self.s, s, side="right")) - 2
        if k > 0:
            self.x, self.y = self.x[k:], self.y[k:]
            self.tx, self.ty = self.tx[k:], self.ty[k:]
            self.s = self.s[k:]
            self.chord = self.chord[k:]

    def at(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Points and unit tangents at arc lengths ``s`` (cubic Hermite between nodes)."""
        j = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, max(len(self.s) - 2, 0))
        if len(self.s) < 2:
            n = len(s)
            return (np.full(n, self.x[0]), np.full(n, self.y[0]), np.full(n, self.tx[0]),
                    np.full(n, self.ty[0]))  # fmt: skip
        arc = self.s[j + 1] - self.s[j]
        u = np.clip((s - self.s[j]) / np.where(arc > 0, arc, 1.0), 0.0, 1.0)
        h = self.chord[j]
        u2, u3 = u * u, u * u * u
        h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
        x = h00 * self.x[j] + h10 * h * self.tx[j] + h01 * self.x[j + 1] + h11 * h * self.tx[j + 1]
        y = h00 * self.y[j] + h10 * h * self.ty[j] + h01 * self.y[j + 1] + h11 * h * self.ty[j + 1]
        d00, d10, d01, d11 = 6 * u2 - 6 * u, 3 * u2 - 4 * u + 1, -6 * u2 + 6 * u, 3 * u2 - 2 * u
        dx = d00 * self.x[j] / h + d10 * self.tx[j] + d01 * self.x[j + 1] / h + d11 * self.tx[j + 1]
        dy = d00 * self.y[j] / h + d10 * self.ty[j] + d01 * self.y[j + 1] / h + d11 * self.ty[j + 1]
        length = norm(dx, dy)
        length = np.where(length > 0, length, 1.0)
        return x, y, dx / length, dy / length

    def curvature(self, s: FloatArray) -> FloatArray:
        """|dθ/ds| between the nodes around each arc length (for chord → arc)."""
        if len(self.s) < 2:
            return np.zeros(len(s))
        j = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
        dot = np.clip(self.tx[j] * self.tx[j + 1] + self.ty[j] * self.ty[j + 1], -1.0, 1.0)
        h = self.s[j + 1] - self.s[j]
        out: FloatArray = np.arccos(dot) / np.where(h > 0, h, np.inf)
        return out


def _gradient(curve: ImplicitCurve, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """∇F at many points by central differences (one vectorised call)."""
    h = 1e-7 * np.maximum(1.0, np.maximum(np.abs(x), np.abs(y)))
    n = len(x)
    f = curve.value(np.concatenate((x + h, x - h, x, x)), np.concatenate((y, y, y + h, y - h)))
    return (f[:n] - f[n : 2 * n]) / (2 * h), (f[2 * n : 3 * n] - f[3 * n :]) / (2 * h)


def _recurrence(a: FloatArray, b: FloatArray) -> FloatArray:
    """σ_k = a_k + b_k σ_{k−1}, σ_{−1} = 0, in sub-blocks whose products stay O(1).

    (One cumulative product over thousands of |b| < 1 would underflow.)
    """
    n = len(a)
    pad = (-n) % SCAN
    a2 = np.concatenate((a, np.zeros(pad))).reshape(-1, SCAN)
    b2 = np.concatenate(([1.0], b[1:], np.ones(pad))).reshape(-1, SCAN)  # b_0 meets σ_{−1} = 0
    with np.errstate(all="ignore"):
        c = np.cumprod(b2, axis=1)
        local = c * np.cumsum(a2 / c, axis=1)
    carry = np.zeros(len(a2))
    last_local, last_c = local[:, -1].tolist(), c[:, -1].tolist()
    s = 0.0
    for i in range(1, len(a2)):
        s = last_local[i - 1] + last_c[i - 1] * s
        carry[i] = s
    out: FloatArray = (local + c * carry[:, None]).ravel()[:n]
    return out


def _solve_chain(
    curve: ImplicitCurve, x0: float, y0: float, gx: FloatArray, gy: FloatArray, ds: float
) -> tuple[FloatArray, FloatArray, bool]:
    """Newton on the chain F(q_k) = 0, |q_k − q_{k−1}|² = Δs² (eq. 1), q_0 fixed.

    Each step's 2 × 2 system couples to the step before only through the scalar
    σ_k = 2 d_k · δ_{k−1}, a linear recurrence solved for all k at once.  The
    gradient is taken at the guesses and again every :data:`REFRESH` iterations
    (guesses far along a long chain can be off by a good part of a step, where
    the guesses' gradient makes Newton linear and slow).
    """
    x, y = gx.copy(), gy.copy()
    fx, fy = _gradient(curve, x, y)
    ok = False
    scale = max(1.0, float(np.max(np.abs(x))), float(np.max(np.abs(y))))
    for it in range(NEWTON_ITERS):
        if it and it % REFRESH == 0:
            fx, fy = _gradient(curve, x, y)
        f = curve.value(x, y)
        xp = np.concatenate(([x0], x[:-1]))
        yp = np.concatenate(([y0], y[:-1]))
        dx, dy = x - xp, y - yp
        with np.errstate(all="ignore"):
            g = dx * dx + dy * dy - ds * ds
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(g))):
            return x, y, False
        grad = norm(fx, fy)
        off = np.abs(f) / np.where(grad > 0, grad, np.inf)
        slack = 1e-12 * ds + 16 * 2.2e-16 * scale
        if np.max(off) <= slack and np.max(np.abs(g)) <= 2 * ds * slack:
            ok = True
            break
        with np.errstate(all="ignore"):
            det = 2 * (fx * dy - fy * dx)
            # δ_k = a_k + c_k σ_k with a = J⁻¹(−F, −G), c = J⁻¹(0, 1).
            ax = (-f * 2 * dy + g * fy) / det
            ay = (f * 2 * dx - g * fx) / det
            cx, cy = -fy / det, fx / det
            # σ_{k+1} = 2 d_{k+1}·a_k + (2 d_{k+1}·c_k) σ_k, σ_0 = 0.
            a_rec = np.concatenate(([0.0], 2 * (dx[1:] * ax[:-1] + dy[1:] * ay[:-1])))
            b_rec = np.concatenate(([0.0], 2 * (dx[1:] * cx[:-1] + dy[1:] * cy[:-1])))
            sigma = _recurrence(a_rec, b_rec)
            ddx, ddy = ax + cx * sigma, ay + cy * sigma
        if not (np.all(np.isfinite(ddx)) and np.all(np.isfinite(ddy))):
            return x, y, False
        x, y = x + ddx, y + ddy
    return x, y, ok


def step_blocks(
    curve: ImplicitCurve,
    ds: float,
    *,
    direction: int,
    max_steps: int,
    land_on_end: bool = False,
) -> Iterator[tuple[FloatArray, FloatArray, FloatArray]]:
    """Step points on an implicit curve in blocks (x, y, ε); x, y begin with the point
    the block's first move starts from (the start itself in the first block).

    The curve is traced lazily with nodes up to :data:`NODE_STEPS` steps apart
    (and 15° of turn), the nodes carry their tangents, and a cubic Hermite
    through them gives each window's guesses; Newton on the whole chain of
    :data:`CHUNK` steps then puts them on F = 0 at Δs from each other
    (:func:`_solve_chain`).  A step that fails its checks, and the last steps
    before the end, are taken one by one (:func:`_one_step`).
    The open-curve check (:func:`check_closes`) runs first.
    """
    tr = _open_trace(curve, ds, direction, max_steps)
    x_c, y_c = float(tr.x[0]), float(tr.y[0])
    s_c = 0.0
    count = 0
    first = True
    pending_x: list[float] = [x_c]
    pending_y: list[float] = [y_c]
    while True:
        if count > max_steps:
            raise too_many_steps(max_steps)
        tr.extend(s_c + (CHUNK + 8) * ds * 1.2)
        room = float(tr.s[-1]) - s_c
        k_fast = CHUNK if not tr.done else min(CHUNK, int(room / ds) - 3)
        good = 0
        if k_fast >= 4:
            kappa = tr.curvature(s_c + ds * np.arange(1, k_fast + 1, dtype=np.float64))
            half = np.clip(kappa * ds / 2, 0.0, 1.0)
            arc = np.where(half > 1e-8, ds * np.arcsin(half) / np.where(half > 0, half, 1.0), ds)
            s_guess = s_c + np.cumsum(arc)
            gx, gy, gtx, gty = tr.at(s_guess)
            x, y, ok = _solve_chain(curve, x_c, y_c, gx, gy, ds)
            if ok:
                good = _check(tr, x_c, y_c, x, y, gx, gy, gtx, gty, s_c, s_guess, ds)
            if good:
                bx = np.concatenate((pending_x, x[:good]))
                by = np.concatenate((pending_y, y[:good]))
                yield bx, by, _deviation(curve, bx, by)
                first = False
                pending_x, pending_y = [float(x[good - 1])], [float(y[good - 1])]
                x_c, y_c = pending_x[0], pending_y[0]
                k = good - 1
                s_c = float(s_guess[k] + (x[k] - gx[k]) * gtx[k] + (y[k] - gy[k]) * gty[k])
                count += good
                tr.drop_before(s_c - 2 * ds)
        if good == k_fast and k_fast >= 4:
            continue
        nxt = _one_step(curve, tr, x_c, y_c, s_c, ds)
        if nxt is None:
            break
        if first:
            first = False
        x_n, y_n, s_n = nxt
        bx, by = np.array([x_c, x_n]), np.array([y_c, y_n])
        yield bx, by, _deviation(curve, bx, by)
        pending_x, pending_y = [x_n], [y_n]
        x_c, y_c, s_c = x_n, y_n, s_n
        count += 1
    if first and not land_on_end:
        return  # no step at all: the planner says so
    ex, ey = float(tr.x[-1]), float(tr.y[-1])
    if land_on_end and math.dist((x_c, y_c), (ex, ey)) > _landing_slack(ds, x_c, y_c, ex, ey):
        bx, by = np.array([x_c, ex]), np.array([y_c, ey])
        yield bx, by, _deviation(curve, bx, by)


def _landing_slack(ds: float, *coords: float) -> float:
    """How near the end the last point may be and no landing step be added."""
    return 1e-9 * ds + 64 * coordinate_rounding(*coords)


def _open_trace(curve: ImplicitCurve, ds: float, direction: int, max_steps: int) -> _Trace:
    """The checks before any step (start and end on the curve, the curve closes), and its trace."""
    check_on_curve(curve, ds)
    budget = (max_steps + 2) * ds * 1.1
    length = check_closes(curve, ds, direction, budget)
    nodes = trace_nodes(
        curve, spacing=min(NODE_STEPS * ds, max(ds, length / 64)), direction=direction,
        max_length=budget, unit=" (curve units)",
    )  # fmt: skip
    return _Trace(nodes)


def shortened_blocks(
    curve: ImplicitCurve,
    ds: float,
    max_error: float,
    *,
    direction: int,
    max_steps: int,
    land_on_end: bool = False,
) -> Iterator[tuple[FloatArray, FloatArray, FloatArray]]:
    """Like :func:`step_blocks`, with each step Δs or shorter so that ε ≤ max_error.

    One step at a time: the step's radius shrinks by √(max_error / ε) until its
    chord keeps within max_error of the curve (requirement 4).
    """
    tr = _open_trace(curve, ds, direction, max_steps)
    x_c, y_c, s_c = float(tr.x[0]), float(tr.y[0]), 0.0
    xs, ys, es = [x_c], [y_c], []
    count = 0
    while True:
        if count > max_steps:
            raise too_many_steps(max_steps)
        r = ds
        best: tuple[float, float, float, float] | None = None
        for _ in range(60):
            nxt = _one_step(curve, tr, x_c, y_c, s_c, r)
            if nxt is None:
                break
            eps = float(_deviation(curve, np.array([x_c, nxt[0]]), np.array([y_c, nxt[1]]))[0])
            if eps <= max_error:
                best = (*nxt, eps)
                break
            r = shorter_step(r, eps, max_error, ds, x_c, y_c)
        if best is None:
            break
        x_c, y_c, s_c, eps = best
        xs.append(x_c)
        ys.append(y_c)
        es.append(eps)
        count += 1
        if len(es) == 256:
            yield np.array(xs), np.array(ys), np.array(es)
            xs, ys, es = [x_c], [y_c], []
            tr.drop_before(s_c - 2 * ds)
    if es:
        yield np.array(xs), np.array(ys), np.array(es)
    ex, ey = float(tr.x[-1]), float(tr.y[-1])
    if (
        land_on_end
        and count
        and math.dist((x_c, y_c), (ex, ey)) > _landing_slack(ds, x_c, y_c, ex, ey)
    ):
        bx, by = np.array([x_c, ex]), np.array([y_c, ey])
        yield bx, by, _deviation(curve, bx, by)


def _check(
    tr: _Trace,
    x0: float,
    y0: float,
    x: FloatArray,
    y: FloatArray,
    gx: FloatArray,
    gy: FloatArray,
    gtx: FloatArray,
    gty: FloatArray,
    s_c: float,
    s_guess: FloatArray,
    ds: float,
) -> int:
    """How many leading points of a solved chain pass every check.

    Each point near its guess on the trace (the same branch), each move forward
    along the trace's tangent, and along the move the curve turning by less
    than 60° from the chord, so the distance from the step's start grows
    along the curve and the point is the circle's first crossing.
    """
    xp = np.concatenate(([x0], x[:-1]))
    yp = np.concatenate(([y0], y[:-1]))
    dx, dy = x - xp, y - yp
    bad = norm(x - gx, y - gy) > ds / 4
    bad |= dx * gtx + dy * gty <= 0
    # The tangent at the nodes inside each move, against the move's chord.
    inside = (tr.s > s_c) & (tr.s < s_guess[-1])
    if inside.any():
        s_nodes = tr.s[inside]
        k = np.clip(np.searchsorted(s_guess, s_nodes, side="left"), 0, len(x) - 1)
        cos = (tr.tx[inside] * dx[k] + tr.ty[inside] * dy[k]) / ds
        turned = cos < 0.5
        if turned.any():
            bad[k[turned]] = True
    # The chord directions of neighbouring moves (a kink would show here).
    cos_moves = (dx[1:] * dx[:-1] + dy[1:] * dy[:-1]) / (ds * ds)
    bad[1:] |= cos_moves < 0.5
    if not bad.any():
        return len(x)
    return int(np.argmax(bad))


def _one_step(
    curve: ImplicitCurve, tr: _Trace, xi: float, yi: float, s_c: float, ds: float
) -> tuple[float, float, float] | None:
    """The next step point one at a time, or None at the end."""
    tr.extend(s_c + 4 * ds)
    s_end = float(tr.s[-1])
    stop = min(s_end, s_c + 3 * ds)
    n = max(16, int(48 * (stop - s_c) / ds))
    s = np.linspace(s_c, stop, n + 1)
    nx, ny, _, _ = tr.at(s)
    if stop >= s_end:
        nx[-1], ny[-1] = float(tr.x[-1]), float(tr.y[-1])
    d2 = (nx[1:] - xi) ** 2 + (ny[1:] - yi) ** 2
    hit = np.nonzero(d2 >= ds * ds)[0]
    if len(hit) == 0:
        return None  # the next intersection would pass the end
    j = 1 + int(hit[0])
    da = math.sqrt(float((nx[j - 1] - xi) ** 2 + (ny[j - 1] - yi) ** 2))
    db = math.sqrt(float(d2[hit[0]]))
    u = 0.0 if db == da else (ds - da) / (db - da)
    gx = float(nx[j - 1] + u * (nx[j] - nx[j - 1]))
    gy = float(ny[j - 1] + u * (ny[j] - ny[j - 1]))
    x, y = polish(curve, xi, yi, gx, gy, ds)
    if math.dist((x, y), (gx, gy)) > ds / 4 or abs(math.dist((x, y), (xi, yi)) - ds) > 1e-9 * ds:
        x, y = gx, gy  # Newton left the neighbourhood: keep the traced point
    return x, y, float(s[j - 1] + u * (s[j] - s[j - 1]))


def _deviation(curve: ImplicitCurve, x: FloatArray, y: FloatArray) -> FloatArray:
    """ε of each move x[k] → x[k+1]: the largest distance between the chord and the curve.

    Points at a quarter, half and three quarters of each chord are projected onto
    F = 0 (Newton steps along the gradient, vectorised); a parabola through
    their three distances gives the largest (exact for a circular arc, whose
    distances there are ¾ε, ε, ¾ε).
    """
    n = len(x) - 1
    u = np.array([0.25, 0.5, 0.75])
    cx = (x[:-1, None] + (x[1:] - x[:-1])[:, None] * u[None, :]).ravel()
    cy = (y[:-1, None] + (y[1:] - y[:-1])[:, None] * u[None, :]).ravel()
    px, py = cx, cy
    fx, fy = _gradient(curve, px, py)
    g2 = fx * fx + fy * fy
    moved: list[FloatArray] = []
    for k in range(3):
        # Newton along the gradient at the chord's points; the second step reuses it
        # (on a fine plan it then moves by ~ε²κ, far below ε's rounding), and only if
        # that step was not tiny beside the first does a third take a fresh gradient.
        if k == 2:
            if not np.any(moved[1] > 1e-5 * moved[0]):
                break
            fx, fy = _gradient(curve, px, py)
            g2 = fx * fx + fy * fy
        f = curve.value(px, py)
        with np.errstate(all="ignore"):
            step = np.where(g2 > 0, f / g2, 0.0)
        moved.append(np.abs(step) * np.sqrt(g2))
        px, py = px - step * fx, py - step * fy
    d = norm(px - cx, py - cy).reshape(n, 3)
    d0, d1, d2 = d[:, 0], d[:, 1], d[:, 2]
    denom = d0 - 2 * d1 + d2
    with np.errstate(all="ignore"):
        peak = np.where(denom < 0, d1 - 0.125 * (d0 - d2) ** 2 / denom, d1)
    out: FloatArray = np.maximum(d.max(axis=1), np.nan_to_num(peak))
    return out


def check_closes(curve: ImplicitCurve, ds: float, direction: int, budget: float) -> float:
    """Refuse, within a second, a curve that does not reach its end (or close) in ``budget``.

    Returns the length a coarse trace found (:func:`coarse_length`, about the
    path's).  A closed curve of other than one lap is traced once round: its laps ×
    that lap must fit in the budget.
    """
    if curve.end is None and curve.laps != 1:
        lap = check_closes(replace(curve, laps=1.0), ds, direction, budget)
        if curve.laps * lap > budget:
            raise PlanError(
                f"{curve.laps:g} laps of {curve.label} are {curve.laps * lap:.6g} long "
                f"(curve units): more than the bound of (max_steps + 2) × Δs × 1.1 = "
                f"{budget:.6g}; use fewer laps, a larger Δs or raise max_steps"
            )
        return curve.laps * lap
    return coarse_length(
        curve, spacing=16 * ds, direction=direction, max_length=budget,
        unit=" (curve units; the bound is (max_steps + 2) × Δs × 1.1)",
    )  # fmt: skip


def coarse_length(
    curve: ImplicitCurve, *, spacing: float, direction: int, max_length: float, unit: str = ""
) -> float:
    """The length of the curve's path by a coarse trace, in a few dozen nodes.

    Its step starts at ``spacing`` and doubles while the curve is straight enough
    (15° per node, no S-bend between nodes), so it runs along an open curve's far
    reaches quickly; its node chords are short of the arc by up to 0.3 %.
    """
    length = 0.0
    last: Node | None = None
    for node in trace_nodes(
        curve, spacing=spacing, direction=direction, max_length=max_length, grow=2.0,
        h_max=math.inf, unit=unit,
    ):  # fmt: skip
        if last is not None:
            length += math.hypot(node[0] - last[0], node[1] - last[1])
        last = node
    return length


#: Trace nodes a lap for :func:`lap_point` (the point's arc length is then within
#: about 1e-7 of a lap on a smooth curve).
LAP_NODES = 256


def lap_point(
    curve: ImplicitCurve, fraction: float, *, spacing: float, direction: int, max_length: float
) -> tuple[float, float]:
    """The point of a closed curve ``fraction`` (0 < fraction < 1) of a lap past its start.

    The fraction is of the lap's arc length, in the direction of travel: a coarse
    lap gives its length, a lap of :data:`LAP_NODES` nodes its arc length
    (cubic Hermite between nodes, :class:`_Trace`), and Newton puts the point
    found at that fraction of it onto F = 0.  The answer is kept for the same
    arguments (a run plans its path twice, once to learn it and once to send it).
    """
    args = (curve, fraction, spacing, direction, max_length)
    try:
        return _lap_point_kept(*args)
    except TypeError:  # a curve whose F cannot be hashed: computed each time
        return _lap_point(*args)


def _lap_point(
    curve: ImplicitCurve, fraction: float, spacing: float, direction: int, max_length: float
) -> tuple[float, float]:
    lap = replace(curve, laps=1.0)
    length = coarse_length(lap, spacing=spacing, direction=direction, max_length=max_length)
    fine = _Trace(
        trace_nodes(lap, spacing=length / LAP_NODES, direction=direction, max_length=max_length)
    )
    fine.extend(math.inf)
    x, y, _, _ = fine.at(np.array([fraction * float(fine.s[-1])]))
    return project(curve, float(x[0]), float(y[0]), what="end of the last lap")


_lap_point_kept = functools.lru_cache(maxsize=16)(_lap_point)
