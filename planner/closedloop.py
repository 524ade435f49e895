"""Closed-loop stepping: the paper's step planned from where the robot really is.

The paper plans every step from the last *planned* centre.  Its step works from
any centre within Δs of the path, though: intersect the circle of radius Δs
around the robot's *measured* centre with the path (eq. 1), take the forward
intersection (eqs. 2–5), and turn from the *measured* α by the smallest angle of
Θ (eqs. 8–12).  :class:`ClosedLoop` does exactly that, one step at a time, with
the planner's own solvers (:func:`~planner.stepping.march` from an off-path
centre, :func:`~planner.rotation.schedule` for one move), so on a robot that
goes where it is told it plans the open-loop plan again.

A measured centre farther than Δs from the path has no intersection to aim at:
:class:`OffPathError`, never a guess.  The path's end, D, c and ``land_on_end``
behave as in :func:`~planner.plan`; an implicit curve F(x, y) = 0 is followed
on its trace, each intersection polished onto F = 0 as the planner does.
:func:`path_distance` is the tracking error: the distance of points from the
path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Final

import numpy as np
import numpy.typing as npt

from planner.curves import Curve, ImplicitCurve
from planner.errors import PlanError
from planner.events import Direction, Plan
from planner.plan import ANGLE_TOL_DEG, MAX_STEPS, _deviation_param, _path_of, plan
from planner.rotation import turn
from planner.stepping import Path, _substep, march
from planner.trace import polish, project, trace

__all__ = ["ClosedLoop", "OffPathError", "Step", "path_distance"]

FloatArray = npt.NDArray[np.float64]

#: How far along the path (in Δs) the nearest point to a measured centre is looked for,
#: each way from the last target.
SEARCH_STEPS: Final = 4.0
ZOOMS: Final = 6  # parabola refinements of the nearest point


class OffPathError(PlanError):
    """The measured centre is farther than Δs from the path: no step can be planned."""


@dataclass(frozen=True, slots=True)
class Step:
    """One closed-loop step: the turn from the measured α, then the move to ``target``.

    ``start`` is the measured pose it was planned from (x, y mm, α °);
    ``off_path`` that centre's distance from the path (mm); ``t`` the target's
    curve parameter (x for y = f(x)); ``phi_deg`` the move's heading;
    ``theta_deg`` / ``direction`` / ``actuator`` the turn (θ 0 and
    ``turned`` False when at or below the tolerance); ``alpha_deg`` actuator
    1's axis after the turn; ``ds`` the move (Δs, shorter only when landing on
    the end); ``t_start`` the curve parameter nearest the start (ε of the
    chord is :meth:`ClosedLoop.deflection`'s, for many steps at once).
    """

    start: tuple[float, float, float]
    off_path: float
    t: float
    x: float
    y: float
    phi_deg: float
    theta_deg: float
    direction: Direction
    actuator: int
    alpha_deg: float
    turned: bool
    ds: float
    t_start: float


class ClosedLoop:
    """Plans each next step of ``curve`` from a measured pose (see the module doc).

    The arguments are :func:`~planner.plan`'s; the open-loop plan is made once
    (:attr:`planned`): it checks the inputs and the path, and is what a
    recording shows as "planned".  Call :meth:`next_step` with each measured
    pose until it returns None (the path's end).
    """

    def __init__(
        self,
        curve: Curve,
        *,
        alpha_deg: float = 120.0,
        ds: float = 1.0,
        actuators: int = 3,
        direction: int = 1,
        land_on_end: bool = False,
        angle_tol_deg: float = ANGLE_TOL_DEG,
        max_steps: int = MAX_STEPS,
    ) -> None:
        self.planned: Plan = plan(
            curve,
            alpha_deg=alpha_deg,
            ds=ds,
            actuators=actuators,
            direction=direction,
            land_on_end=land_on_end,
            angle_tol_deg=angle_tol_deg,
            max_steps=max_steps,
        )
        self.curve = curve
        self.implicit = curve if isinstance(curve, ImplicitCurve) else None
        self.path: Path = _remembering(
            _polyline(curve, ds, direction, max_steps)
            if isinstance(curve, ImplicitCurve)
            else _path_of(curve, direction)
        )
        self.ds = float(ds)
        self.actuators = int(actuators)
        self.land_on_end = land_on_end
        self.angle_tol_deg = float(angle_tol_deg)
        self.max_steps = max_steps
        self.t = self.path.t0  # the last target's parameter: the robot's progress
        self.steps = 0
        self.done = False
        self._h = _substep(self.path, self.path.t0, self.ds)  # t per Δs/16 of arc, near t

    @property
    def start_pose(self) -> tuple[float, float, float]:
        """Where the robot is placed before the first step (the plan's start)."""
        return (
            float(self.planned.x[0]),
            float(self.planned.y[0]),
            float(self.planned.alpha_deg[0]),
        )

    def nearest(self, x: float, y: float) -> tuple[float, float]:
        """(t, distance) of the path point nearest (x, y), near the robot's progress."""
        path = self.path
        self._h = _substep(path, self.t, self.ds)
        span = SEARCH_STEPS * 16 * self._h
        lo, hi = sorted((self.t - span, self.t + span))
        return _nearest_one(path, float(x), float(y), lo, hi, 33)

    def next_step(self, x: float, y: float, alpha_deg: float) -> Step | None:
        """The step from the measured pose (x, y, α), or None at the path's end.

        Raises :class:`OffPathError` when (x, y) is farther than Δs from the path.
        """
        if self.done:
            return None
        if not all(map(math.isfinite, (x, y, alpha_deg))):
            raise OffPathError(f"the measured pose ({x}, {y}, {alpha_deg}°) is not finite")
        if self.steps >= self.max_steps:
            raise PlanError(
                f"the closed loop needs more than {self.max_steps} steps; raise max_steps"
            )
        path, ds = self.path, self.ds
        t_near, off = self.nearest(x, y)
        if off > ds:
            raise OffPathError(
                f"the measured centre ({x:.6g}, {y:.6g}) is {off:.3g} from the path, farther "
                f"than Δs = {ds:g}: no step can be planned from it"
            )
        nxt = march(path, t_near, ds, centre=(x, y))
        if nxt is not None and self.implicit is not None:
            nxt = (nxt[0], *_onto(self.implicit, (x, y), nxt[1:], ds))
        if nxt is None:
            self.done = True
            if not self.land_on_end:
                return None
            ex, ey = path.at(path.t1)
            if math.dist((x, y), (ex, ey)) <= 1e-9 * max(ds, 1.0):
                return None
            nxt = (path.t1, ex, ey)
        t_n, x_n, y_n = nxt
        phi = math.degrees(math.atan2(y_n - y, x_n - x)) % 360.0  # eqs. 6–7
        rot = turn(phi, alpha_deg, self.actuators, self.angle_tol_deg)
        turned = rot.turned
        self.t = t_n
        self.steps += 1
        return Step(
            start=(x, y, alpha_deg % 360.0),
            off_path=off,
            t=t_n,
            x=x_n,
            y=y_n,
            phi_deg=phi,
            theta_deg=rot.theta_deg,
            direction=rot.direction if turned else Direction.NONE,
            actuator=rot.actuator,
            alpha_deg=rot.alpha_deg,
            turned=turned,
            ds=math.hypot(x_n - x, y_n - y),
            t_start=t_near,
        )

    def deflection(self, steps: list[Step]) -> FloatArray:
        """ε of each step's chord: its largest distance from the path (the paper's
        requirement 4), from the measured start to the target, for all at once."""
        n = len(steps)
        if n == 0:
            return np.zeros(0)
        t = np.array([(s.t_start, s.t) for s in steps]).ravel()
        x = np.array([(s.start[0], s.x) for s in steps]).ravel()
        y = np.array([(s.start[1], s.y) for s in steps]).ravel()
        # As a chain start → target → next start → …: every other link is a step.
        eps: FloatArray = _deviation_param(self.path, t, x, y)[::2]
        return eps

    def distance(
        self, x: npt.ArrayLike, y: npt.ArrayLike, near: npt.ArrayLike | None = None
    ) -> FloatArray:
        """The distance of each point (x, y) from the path (the tracking error).

        ``near``: for each point, a curve parameter it is known to be near (the
        target of the step that put it there, :attr:`Step.t`, in travel order):
        the search is then local (a few Δs each way), linear in the points;
        without it, the whole path is searched.
        """
        if near is None:
            d = path_distance(self.path, x, y)
        else:
            t = np.asarray(near, dtype=np.float64)
            gap = np.abs(np.diff(t, prepend=self.path.t0))
            gap = np.maximum(gap, np.median(gap) if len(gap) else 0.0)
            d = _nearest(
                self.path,
                np.asarray(x, dtype=np.float64),
                np.asarray(y, dtype=np.float64),
                t - SEARCH_STEPS * gap,
                t + SEARCH_STEPS * gap,
                33,
            )[1]
        if self.implicit is None:
            return d
        # The trace's chords lie within a sagitta of F = 0: the foot point on F = 0 itself.
        curve = self.implicit
        for i, (px, py) in enumerate(zip(np.atleast_1d(x), np.atleast_1d(y), strict=True)):
            try:
                fx, fy = project(curve, float(px), float(py))
            except PlanError:
                continue
            d[i] = min(d[i], math.hypot(fx - px, fy - py))
        return d


def _remembering(path: Path, keep: int = 16) -> Path:
    """``path`` whose p(t) of one t remembers up to ``keep`` recent answers.

    A step asks for p(t) of the same t several times (the search's answer is
    where the march starts; the march's root is the next step's progress), each
    a full evaluation of the curve.  The key is t's bits, so −0 is not 0; the
    answers are copied, in and out, so that no caller shares them.
    """
    point = path.point
    seen: dict[bytes, tuple[FloatArray, FloatArray]] = {}

    def remembered(t: FloatArray) -> tuple[FloatArray, FloatArray]:
        if np.shape(t) != (1,):
            return point(t)
        key = np.asarray(t, dtype=np.float64).tobytes()
        got = seen.get(key)
        if got is None:
            x, y = point(t)
            got = (np.array(x, dtype=np.float64), np.array(y, dtype=np.float64))
            if len(seen) >= keep:
                seen.clear()  # one step's worth is all that is asked again
            seen[key] = got
        return got[0].copy(), got[1].copy()

    return replace(path, point=remembered)


def _polyline(curve: ImplicitCurve, ds: float, direction: int, max_steps: int) -> Path:
    """F(x, y) = 0 as a path: its trace (nodes Δs/8 apart at most, as the planner
    traces it), linear between nodes, parametrised by the node index."""
    tr = trace(curve, spacing=ds / 8, direction=direction, max_length=(max_steps + 2) * ds * 4)
    index = np.arange(len(tr.x), dtype=np.float64)
    nx, ny = tr.x, tr.y

    def point(u: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.interp(u, index, nx), np.interp(u, index, ny)

    return Path(point, 0.0, float(len(nx) - 1))


def _onto(
    curve: ImplicitCurve, centre: tuple[float, float], guess: tuple[float, float], ds: float
) -> tuple[float, float]:
    """The intersection on F = 0 itself near the trace's (eq. 1, Newton: as the planner)."""
    x, y = polish(curve, *centre, *guess, ds)
    if math.dist((x, y), guess) > ds / 4 or abs(math.dist((x, y), centre) - ds) > 1e-9 * ds:
        return guess  # Newton left the neighbourhood: keep the traced point
    return x, y


def _nearest(
    path: Path, x: FloatArray, y: FloatArray, lo: FloatArray, hi: FloatArray, n: int
) -> tuple[FloatArray, FloatArray]:
    """Per point, the t in [lo, hi] nearest it on the path and the distance.

    A grid of ``n`` samples finds the nearest one; parabolas through the squared
    distance at t − h, t, t + h (h shrinking) then place the minimum.
    """
    with np.errstate(over="ignore", invalid="ignore"):  # a point at 1e300: d² is inf
        return _nearest_in(path, x, y, lo, hi, n)


def _nearest_in(
    path: Path, x: FloatArray, y: FloatArray, lo: FloatArray, hi: FloatArray, n: int
) -> tuple[FloatArray, FloatArray]:
    a, b = path.clip(np.minimum(lo, hi)), path.clip(np.maximum(lo, hi))
    rows = np.arange(len(x))
    u = np.linspace(0.0, 1.0, n)
    ts = a[:, None] + (b - a)[:, None] * u[None, :]
    px, py = path.point(ts.ravel())
    d2 = (px.reshape(ts.shape) - x[:, None]) ** 2 + (py.reshape(ts.shape) - y[:, None]) ** 2
    t = ts[rows, np.argmin(np.where(np.isfinite(d2), d2, np.inf), axis=1)]
    h = (b - a) / (n - 1)
    floor = 1e-12 * np.maximum(1.0, np.abs(t))
    lo_t, hi_t = min(path.t0, path.t1), max(path.t0, path.t1)
    sides = np.array([-1.0, 0.0, 1.0])[:, None]
    for _ in range(ZOOMS):
        h = np.minimum(np.maximum(h, floor), 0.5 * (hi_t - lo_t))
        # The three probes inside the path: a probe clipped onto an end repeats the
        # middle one, and the parabola then puts the minimum beyond that end.
        centre = np.clip(t, lo_t + h, hi_t - h)
        probe = centre[None, :] + sides * h[None, :]
        qx, qy = path.point(probe.ravel())
        q = (qx.reshape(3, -1) - x[None, :]) ** 2 + (qy.reshape(3, -1) - y[None, :]) ** 2
        curv = q[0] - 2 * q[1] + q[2]
        with np.errstate(all="ignore"):
            shift = np.clip(np.where(curv > 0, 0.5 * (q[0] - q[2]) / curv, 0.0), -1.0, 1.0)
        moved = np.clip(centre + shift * h, lo_t, hi_t)
        h = np.abs(moved - t) * 0.5 + h * 1e-3
        t = moved
        if np.all(h <= floor):
            break
    px, py = path.point(t)
    return t, np.hypot(px - x, py - y)


def _nearest_one(
    path: Path, x: float, y: float, lo: float, hi: float, n: int
) -> tuple[float, float]:
    """:func:`_nearest` of one point, equal to it bit for bit (the tests hold it so).

    The closed loop asks for one point a step: the zooms in plain floats cost a
    fraction of numpy's on arrays of one or three.  ``min(max(v, a), b)`` with
    the value first is ``np.clip``'s (a NaN value stays NaN), ``d * d`` is
    numpy's ``d ** 2``.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        a, b = path.clip(np.array([min(lo, hi), max(lo, hi)])).tolist()
        ts = a + (b - a) * np.linspace(0.0, 1.0, n)
        px, py = path.point(ts)
        d2 = (px - x) ** 2 + (py - y) ** 2
        t = float(ts[np.argmin(np.where(np.isfinite(d2), d2, np.inf))])
        h = (b - a) / (n - 1)
        floor = 1e-12 * max(abs(t), 1.0)
        lo_t, hi_t = min(path.t0, path.t1), max(path.t0, path.t1)
        half = 0.5 * (hi_t - lo_t)
        for _ in range(ZOOMS):
            h = min(max(h, floor), half)
            centre = min(max(t, lo_t + h), hi_t - h)
            qx, qy = path.point(np.array([centre - h, centre, centre + h]))
            (x0, x1, x2), (y0, y1, y2) = qx.tolist(), qy.tolist()
            q0 = (x0 - x) * (x0 - x) + (y0 - y) * (y0 - y)
            q1 = (x1 - x) * (x1 - x) + (y1 - y) * (y1 - y)
            q2 = (x2 - x) * (x2 - x) + (y2 - y) * (y2 - y)
            curv = q0 - 2 * q1 + q2
            shift = min(max(0.5 * (q0 - q2) / curv, -1.0), 1.0) if curv > 0 else 0.0
            moved = min(max(centre + shift * h, lo_t), hi_t)
            h = abs(moved - t) * 0.5 + h * 1e-3
            t = moved
            if h <= floor:
                break
        px, py = path.point(np.array([t]))
        return t, float(np.hypot(px - x, py - y)[0])


def path_distance(
    path: Path, x: npt.ArrayLike, y: npt.ArrayLike, samples: int = 20_001
) -> FloatArray:
    """The distance of each point (x, y) from ``path``: a dense sample, then zoomed in."""
    xs = np.atleast_1d(np.asarray(x, dtype=np.float64))
    ys = np.atleast_1d(np.asarray(y, dtype=np.float64))
    t = np.linspace(path.t0, path.t1, samples)
    px, py = path.point(t)
    near = np.empty(len(xs), dtype=np.int64)
    chunk = max(1, 131_072 // samples)
    # d² in two buffers reused chunk by chunk, small enough to stay in the cache: the
    # values of the plain expression (numpy's d ** 2 is d * d) without its temporaries.
    d2, dy = np.empty((2, min(chunk, len(xs)), samples))
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(0, len(xs), chunk):
            m = min(chunk, len(xs) - i)
            a, b = d2[:m], dy[:m]
            np.subtract(px[None, :], xs[i : i + m, None], out=a)
            np.multiply(a, a, out=a)
            np.subtract(py[None, :], ys[i : i + m, None], out=b)
            np.multiply(b, b, out=b)
            np.add(a, b, out=a)
            near[i : i + m] = np.argmin(a, axis=1)
    lo = t[np.maximum(near - 1, 0)]
    hi = t[np.minimum(near + 1, samples - 1)]
    return _nearest(path, xs, ys, lo, hi, 17)[1]
