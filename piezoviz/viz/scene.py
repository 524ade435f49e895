"""The robot and the bench as arrays: geometry, colours and entity paths, free of rerun.

Everything here is plain numpy so that it can be computed for a million steps
at once and tested without a viewer.  Frames: the bench plane is the paper's
(x, y) plane in the curve's units; the robot's own frame has its origin at
the ring's centre and actuator 1's axis along +x, so the robot is drawn once
in that frame and placed by a 2D transform (translation (x, y), rotation α).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from piezoviz.pace import ANGULAR_SPEED_DPS, LINEAR_SPEED_MM_S
from planner.events import Direction, StepKind

FloatArray = npt.NDArray[np.float64]
ColorArray = npt.NDArray[np.uint8]
DirArray = npt.NDArray[np.int8]

# -- entity paths (relative to a recorder's prefix) ---------------------------
WORLD: Final = "world"  # the bench plane (x, y up), mirrored for rerun's y-down 2D view
CURVE: Final = "world/curve"
PLAN_POINTS: Final = "world/plan/points"
PLAN_PATH: Final = "world/plan/path"
#: Live: the planned path ahead of the executed step (a distinct style, not the robot).
PLAN_AHEAD: Final = "world/plan/ahead"
BOARD_PATH: Final = "world/board/path"
ROBOT: Final = "world/robot"
RING: Final = "world/robot/ring"
CYLINDERS: Final = "world/robot/cylinders"
#: Each actuator's axis (the driven one lit), then the driven axis or the turn's direction:
#: the robot's arrows, one entity (c + 1 arrows a row).
AXES: Final = "world/robot/axes"
THETA: Final = "metrics/theta_deg"
ALPHA: Final = "metrics/alpha_deg"
ERROR: Final = "metrics/error"
TRACKING: Final = "metrics/tracking_error"
VOLTAGE: Final = "metrics/voltage"  # one series per sector
ACKS: Final = "metrics/acks"
RESENDS: Final = "metrics/resends"
#: Steps executed that a monitor never heard on the wire (cumulative per run).
MISSED: Final = "metrics/missed"
EVENTS: Final = "log/events"
#: Machine-readable records (not drawn): what review reads back exactly.
STEPS_RECORD: Final = "data/steps"
BOARD_RECORD: Final = "data/board"
#: Live: the plan's whole series (as far as known), on :data:`PLAN_TIMELINE` only.
PLAN_THETA: Final = "plan/theta_deg"
PLAN_ALPHA: Final = "plan/alpha_deg"
PLAN_ERROR: Final = "plan/error"
#: One row per step seen again on the wire (run, seq): the resends of each step.
RESENDS_RECORD: Final = "data/resends"

# -- timelines -----------------------------------------------------------------
STEP_TIMELINE: Final = "step"
TIME_TIMELINE: Final = "bench_time"
#: The plan's own sequence, ahead of execution: a live view's ``plan/`` series live on it
#: alone, so that ``step`` and ``bench_time`` advance with what the board has executed.
PLAN_TIMELINE: Final = "plan_step"

# -- colours (RGBA) ------------------------------------------------------------
CURVE_COLOR: Final = (120, 120, 120, 255)
PLAN_COLOR: Final = (255, 200, 0, 255)
BOARD_COLOR: Final = (0, 200, 255, 255)
AHEAD_COLOR: Final = (140, 110, 255, 255)
RING_COLOR: Final = (200, 200, 210, 255)
CYLINDER_COLOR: Final = (150, 150, 160, 255)
CW_COLOR: Final = (255, 80, 200, 255)
CCW_COLOR: Final = (80, 255, 120, 255)
DIM_ALPHA: Final = 60
#: Draw order in the plane, back to front: the target curve and the plan's chords, the
#: path ahead, the planned points, what the board measured over them, the robot on top.
DRAW_CURVE: Final = 5.0
DRAW_AHEAD: Final = 10.0
DRAW_PLAN: Final = 20.0
DRAW_BOARD: Final = 30.0
DRAW_ROBOT: Final = 40.0
#: One colour per actuator (cycled past three).
ACTUATOR_COLORS: Final = ((230, 60, 60), (60, 160, 255), (250, 190, 40), (170, 90, 230))

#: The pace that dates a plan's steps where the run's is not known (:mod:`piezoviz.pace`).
NOMINAL_SPEED: Final = LINEAR_SPEED_MM_S
NOMINAL_TURN_RATE: Final = ANGULAR_SPEED_DPS


def actuator_color(j: int, alpha: int = 255) -> tuple[int, int, int, int]:
    """Colour of actuator ``j`` (1-based)."""
    r, g, b = ACTUATOR_COLORS[(j - 1) % len(ACTUATOR_COLORS)]
    return (r, g, b, alpha)


@dataclass(frozen=True, slots=True)
class RobotShape:
    """The robot drawn in its own frame: ring radii, cylinders and axes.

    ``radius`` is the ring's outer radius in curve units; the paper's robot is
    a ring plate on three cylinders placed between the actuators' axes.
    """

    actuators: int = 3
    radius: float = 0.25

    @property
    def beta_deg(self) -> float:
        """β = 360°/c, between neighbouring actuator axes."""
        return 360.0 / self.actuators

    def axis_vectors(self) -> FloatArray:
        """(c, 2): actuator j's axis in the robot frame, length 1.3 R."""
        ang = np.radians(self.beta_deg * np.arange(self.actuators))
        axes: FloatArray = 1.3 * self.radius * np.column_stack([np.cos(ang), np.sin(ang)])
        return axes

    def cylinder_centres(self) -> FloatArray:
        """(3, 2): the three contact cylinders, between the axes, at 0.7 R."""
        ang = np.radians(60.0 + 120.0 * np.arange(3))
        centres: FloatArray = 0.7 * self.radius * np.column_stack([np.cos(ang), np.sin(ang)])
        return centres

    def arrows(
        self, kind: npt.NDArray[np.int8], sector: npt.NDArray[np.int64], direction: DirArray
    ) -> tuple[FloatArray, FloatArray, ColorArray]:
        """Per step, the robot's c + 1 arrows in its own frame: (origins, vectors, colours),
        each (n·(c + 1), ·): the actuators' axes (:func:`axis_colors`), then the driven axis
        or the turn's direction (:func:`active_arrows`)."""
        n, c = len(kind), self.actuators
        origins = np.zeros((n, c + 1, 2))
        vectors = np.empty((n, c + 1, 2))
        colors = np.empty((n, c + 1, 4), dtype=np.uint8)
        vectors[:, :c] = self.axis_vectors()
        colors[:, :c] = axis_colors(kind, sector, c).reshape(n, c, 4)
        origins[:, c], vectors[:, c], colors[:, c] = active_arrows(kind, sector, direction, self)
        return origins.reshape(-1, 2), vectors.reshape(-1, 2), colors.reshape(-1, 4)

    @staticmethod
    def for_path(xs: FloatArray, ys: FloatArray, ds: float, actuators: int = 3) -> RobotShape:
        """A robot sized to be visible on this path: ~0.4 Δs, at least 3 % of its extent."""
        extent = float(max(np.ptp(xs), np.ptp(ys), ds)) if len(xs) else max(ds, 1.0)
        return RobotShape(actuators=actuators, radius=max(0.4 * ds, 0.03 * extent))


def axis_colors(kind: npt.NDArray[np.int8], sector: npt.NDArray[np.int64], c: int) -> ColorArray:
    """(n·c, 4): per step, the colour of each actuator axis.

    ``sector`` is the actuator driven (1..c), 0 for none, -1 for all (a turn).
    The driven sector has its own colour, the others are dimmed; on a turn,
    or whenever ``sector`` is -1, all are lit.
    """
    n = len(sector)
    base = np.array([actuator_color(j + 1) for j in range(c)], dtype=np.uint8)
    colors = np.broadcast_to(base, (n, c, 4)).copy()
    j = np.arange(1, c + 1)
    lit = (
        (sector[:, None] == j[None, :]) | (sector[:, None] < 0) | (kind[:, None] == StepKind.ROTATE)
    )
    colors[..., 3] = np.where(lit, 255, DIM_ALPHA)
    return colors.reshape(n * c, 4)


def active_arrows(
    kind: npt.NDArray[np.int8],
    sector: npt.NDArray[np.int64],
    direction: npt.NDArray[np.int8],
    shape: RobotShape,
) -> tuple[FloatArray, FloatArray, ColorArray]:
    """Per step, one arrow in the robot frame: (origins, vectors, colours), each (n, ·).

    A move: along the driven actuator's axis, in its colour.  A turn: tangent
    to the ring at actuator 1's axis, pointing the way the robot turns (+y for
    counterclockwise), green for ccw, magenta for cw.  No sector: a zero arrow.
    """
    n = len(kind)
    r = shape.radius
    origins = np.zeros((n, 2))
    vectors = np.zeros((n, 2))
    colors = np.zeros((n, 4), dtype=np.uint8)
    turning = (kind == StepKind.ROTATE) | (sector < 0)
    moving = ~turning & (sector > 0)
    ang = np.radians(shape.beta_deg * (np.maximum(sector, 1) - 1))
    vectors[moving, 0] = 1.8 * r * np.cos(ang[moving])
    vectors[moving, 1] = 1.8 * r * np.sin(ang[moving])
    palette = np.array([actuator_color(j + 1) for j in range(shape.actuators)], dtype=np.uint8)
    colors[moving] = palette[(sector[moving] - 1) % shape.actuators]
    sign = np.where(direction == Direction.CW, -1.0, 1.0)
    origins[turning, 0] = r
    vectors[turning, 1] = 1.2 * r * sign[turning]
    colors[turning] = np.where(
        (direction[turning] == Direction.CW)[:, None], np.array(CW_COLOR), np.array(CCW_COLOR)
    )
    return origins, vectors, colors


def signed_theta(theta_deg: FloatArray, direction: npt.NDArray[np.int8]) -> FloatArray:
    """θ with its direction as sign: + counterclockwise, − clockwise (°)."""
    return np.where(direction == Direction.CW, -theta_deg, theta_deg)


def z_quaternions(alpha_deg: FloatArray) -> npt.NDArray[np.float32]:
    """(n, 4) xyzw quaternions of a rotation by α about +z (the robot's heading)."""
    half = np.radians(alpha_deg) / 2.0
    q = np.zeros((len(alpha_deg), 4), dtype=np.float32)
    q[:, 2] = np.sin(half)
    q[:, 3] = np.cos(half)
    return q


class PolylineDistance:
    """Distance (curve units) from points to a dense polyline of the target curve.

    The tracking error of a measured pose is its distance from the curve; the
    curve is taken as a dense polyline (``Curve.sample``), so the result is
    exact for the polyline and within its sag (≈ h²κ/8 for a spacing h) of
    the true curve.  Segments are grouped ``group`` at a time under bounding
    circles: a block of points is measured exactly against the groups whose
    circle could hold a nearer segment than the best group's, so the cost is a
    few groups per point instead of every segment, and memory stays bounded.
    """

    def __init__(
        self, xs: FloatArray, ys: FloatArray, *, block: int = 256, group: int = 64
    ) -> None:
        pts = np.column_stack([np.asarray(xs, float), np.asarray(ys, float)])
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) == 0:
            raise ValueError("a polyline needs at least one finite point")
        if len(pts) == 1:
            pts = np.vstack([pts, pts])
        self._a = pts[:-1]
        self._d = pts[1:] - pts[:-1]
        self._dd = np.maximum(np.einsum("ij,ij->i", self._d, self._d), 1e-300)
        self._block = block
        m = len(self._a)
        self._group = group
        self._members = [
            np.arange(s, min(s + group, m), dtype=np.int64) for s in range(0, m, group)
        ]
        centres, radii = [], []
        for seg in self._members:
            ends = np.vstack([self._a[seg], self._a[seg] + self._d[seg]])
            centre = (ends.min(0) + ends.max(0)) / 2
            centres.append(centre)
            radii.append(np.sqrt(np.max(np.sum((ends - centre) ** 2, 1))))
        self._centres = np.array(centres)
        self._radii = np.array(radii)

    def _to_segments(self, p: FloatArray, seg: npt.NDArray[np.int64]) -> FloatArray:
        """(b,) smallest distance from each point of ``p`` (b, 2) to segments ``seg`` (b, k)."""
        rel = p[:, None, :] - self._a[seg]  # (b, k, 2)
        d = self._d[seg]
        t = np.clip(np.einsum("bki,bki->bk", rel, d) / self._dd[seg], 0.0, 1.0)
        diff = rel - t[..., None] * d
        return np.asarray(np.sqrt(np.min(np.einsum("bki,bki->bk", diff, diff), 1)))

    def __call__(self, x: FloatArray, y: FloatArray) -> FloatArray:
        q = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
        out = np.empty(len(q))
        for s in range(0, len(q), self._block):
            out[s : s + self._block] = self._block_distance(q[s : s + self._block])
        return out

    def _block_distance(self, p: FloatArray) -> FloatArray:
        m, k = len(self._a), self._group
        # A lower bound per group: the distance to its bounding circle.
        gap = np.hypot(
            p[:, None, 0] - self._centres[None, :, 0], p[:, None, 1] - self._centres[None, :, 1]
        )
        lower = np.maximum(gap - self._radii[None], 0.0)
        best = np.argmin(lower, axis=1)
        first = np.minimum(best[:, None] * k + np.arange(k, dtype=np.int64)[None], m - 1)
        upper = self._to_segments(p, first)  # exact within the most promising group
        out = np.empty(len(p))
        # Points that share their best group (neighbours along a path) share candidates.
        for g in np.unique(best):
            rows = np.flatnonzero(best == g)
            # (with a margin for rounding; the best group itself always qualifies)
            slack = upper[rows, None] * (1 + 1e-9) + 1e-12
            groups = np.flatnonzero(
                np.any(lower[rows] <= slack, axis=0) | (np.arange(len(lower[0])) == g)
            )
            seg = np.concatenate([self._members[j] for j in groups])
            out[rows] = self._to_segments(p[rows], np.broadcast_to(seg, (len(rows), len(seg))))
        return out


def thin(n: int, limit: int) -> npt.NDArray[np.intp]:
    """Indices of at most ``limit`` (≥ 2) of ``n`` points, evenly spaced, first and last kept."""
    if n <= limit:
        return np.arange(n)
    stride = -(-(n - 1) // (limit - 1))
    idx = np.arange(0, n, stride)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def missing_runs(heard: npt.NDArray[np.int64], lo: int, hi: int) -> list[tuple[int, int]]:
    """The runs ``(first, last)`` of the seqs in ``lo..hi`` (inclusive) absent from ``heard``
    (sorted, unique), in order: the steps a monitor never heard."""
    if hi < lo:
        return []
    inside = heard[(heard >= lo) & (heard <= hi)]
    # Boundaries lo-1 and hi+1 turn each hole between heard seqs into a (first, last) pair.
    edges = np.concatenate([[lo - 1], inside, [hi + 1]])
    (holes,) = np.nonzero(np.diff(edges) > 1)
    return [(int(edges[i] + 1), int(edges[i + 1] - 1)) for i in holes]
