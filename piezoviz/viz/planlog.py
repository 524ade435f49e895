"""Log a plan's steps to rerun, columnar, a block of rows at a time.

A :class:`PlanLog` writes under an entity prefix of a rerun recording stream
(the entities are listed in :mod:`piezoviz.viz.recorder`): the static scene
(the curve, the robot's body), the recording's properties, and steps given as
a plan's columns, each block one ``send_columns`` call per entity, on the
timelines ``step`` and ``bench_time``; a plan's series go under ``plan/`` on
``plan_step``.  A recorded plan (:meth:`PlanLog.log_plan`) draws the robot at
each event as planned.  :class:`~piezoviz.viz.recorder.Recorder` builds on it
to log a live run.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, Final, TypedDict

import numpy as np
import numpy.typing as npt
import rerun as rr

from piezoviz import __version__
from piezoviz.pace import step_durations_s
from piezoviz.viz import scene
from piezoviz.viz import static as static_scene
from piezoviz.viz.columns import any_columns, levels, record_columns, seq_time, step_texts
from piezoviz.viz.counters import Counters
from piezoviz.viz.scene import FloatArray, PolylineDistance, RobotShape
from planner.events import Direction, Plan, StepKind

#: Rows per ``send_columns`` call when logging a plan: a block's temporaries are what a
#: plan's logging holds above idle, and larger blocks log no faster
#: (``benchmarks/bench_viz.py``, ``benchmarks/bench_run_memory.py --case save``).
BLOCK_ROWS: Final = 8_192
#: Rows logged between two waits for rerun's sink to catch up (keeps memory flat).
FLUSH_ROWS: Final = BLOCK_ROWS
#: Points of the planned path a viewer alone draws at most (evenly picked, the first and the
#: last kept), as many as stand for the target curve: a software-rendered frame draws every
#: point of the static strip each time, and a long plan's whole path is hundreds of thousands
#: of chords, far finer than the screen (the planned points around the robot stay exact).
VIEWER_PATH_POINTS: Final = 10_000

#: Steps' rows that draw the robot's arrows: (seq, kind, sector driven, direction).
StepArrows = tuple[
    npt.NDArray[np.int64], npt.NDArray[np.int8], npt.NDArray[np.int64], npt.NDArray[np.int8]
]

#: Plan metadata that :meth:`PlanLog.log_properties` names itself.
_RUN_KEYS: Final = ("curve", "alpha_deg", "ds", "actuators", "direction")


class SceneOptions(TypedDict, total=False):
    """:class:`PlanLog`'s keyword arguments (what it draws with), for a class built on it."""

    prefix: str
    actuators: int
    curve_xy: tuple[FloatArray, FloatArray] | None
    ds: float
    speed: float
    turn_rate: float


class PlanLog:
    """Logs a plan's steps, columnar, under ``prefix`` of a rerun stream.

    ``prefix`` puts every entity under ``<prefix>/`` (``""``: at the root),
    so that several runs or benches share one recording.  ``curve_xy`` is a
    dense polyline of the target curve (``Curve.sample()``): it is drawn, and
    it gives the tracking error.  ``speed`` and ``turn_rate`` time a plan
    logged without the board's times (its nominal speeds).
    """

    def __init__(
        self,
        stream: rr.RecordingStream,
        *,
        prefix: str = "",
        actuators: int = 3,
        curve_xy: tuple[FloatArray, FloatArray] | None = None,
        ds: float = 1.0,
        speed: float = scene.NOMINAL_SPEED,
        turn_rate: float = scene.NOMINAL_TURN_RATE,
    ) -> None:
        self.stream = stream
        self.prefix = prefix.strip("/")
        self.actuators = actuators
        self.speed = speed
        self.turn_rate = turn_rate
        self._distance: PolylineDistance | None = None
        self._shape = RobotShape(actuators=actuators, radius=0.4 * ds)
        if curve_xy is not None:
            xs, ys = (np.asarray(a, dtype=np.float64) for a in curve_xy)
            self._distance = PolylineDistance(xs, ys)
            self._shape = RobotShape.for_path(xs, ys, ds, actuators)
        #: The run being logged (the first run id heard; 0 in the record when unknown).
        self.run_id: int | None = None
        #: What this recorder has counted (written only through its methods, under its lock).
        self.counts = Counters()
        self._last_time = 0.0
        self._clock = 0.0  # bench time at the end of the last event logged (s)
        self._unflushed = 0  # rows logged since the last wait for the sink
        #: Chunks sent through :meth:`send_columns` (a viewer pays per chunk).
        self.chunks_sent = 0
        #: Whether the machine records (``data/...``) and a line per step are logged: what
        #: a file keeps and review reads back, which no view draws (False: a viewer alone).
        self.records = True
        self._log_static(curve_xy)

    def log_planned_path(self, points: Plan | tuple[FloatArray, FloatArray]) -> None:
        """The plan's straight moves, the chords of the curve, as one static line strip
        (``points``: a plan, or its robot's centres); a viewer alone's at most
        :data:`VIEWER_PATH_POINTS` of them, a file's every one."""
        x, y = points.points() if isinstance(points, Plan) else points
        if not self.records:
            pick = scene.thin(len(x), VIEWER_PATH_POINTS)
            x, y = x[pick], y[pick]
        static_scene.log_planned_path(self.stream, self.path, self._shape, x, y)

    def send_columns(
        self,
        entity: str,
        indexes: Iterable[rr.TimeColumnLike],
        columns: Iterable[rr.ComponentColumn],
    ) -> None:
        """``stream.send_columns``, counted: each call is one chunk, what a viewer pays for."""
        self.chunks_sent += 1
        self.stream.send_columns(entity, indexes, columns)

    # -- paths ---------------------------------------------------------------
    def path(self, relative: str) -> str:
        """The entity path of ``relative`` under this recorder's prefix."""
        return f"{self.prefix}/{relative}" if self.prefix else relative

    # -- static content --------------------------------------------------------
    def _log_static(self, curve_xy: tuple[FloatArray, FloatArray] | None) -> None:
        static_scene.log_scene(self.stream, self.path, self._shape, self.actuators, curve_xy)

    def log_properties(
        self,
        *,
        curve: str,
        actuators: int,
        alpha_deg: float,
        ds: float,
        direction: int,
        transport: str,
        extra: Mapping[str, Any] | None = None,
    ) -> None:
        """Recording properties: what this run is (curve, c, α°, Δs, D, transport, version).

        Stored as the property ``run`` (``run.<prefix>`` with a prefix).
        """
        values: dict[str, Any] = {
            "curve": curve,
            "c": actuators,
            "alpha_deg": float(alpha_deg),
            "ds": float(ds),
            "D": int(direction),
            "transport": transport,
            "piezoviz_version": __version__,
        }
        if self.prefix:
            values["prefix"] = self.prefix
        for key, value in (extra or {}).items():
            values[key] = value if isinstance(value, (int, float, str, bool)) else str(value)
        name = "run" if not self.prefix else "run." + self.prefix.replace("/", ".")
        self.stream.send_property(name, rr.AnyValues(**values))
        # Out now, before the steps: a recording cut short still says what it is.
        self.stream.flush(timeout_sec=10.0)

    def log_plan_properties(
        self, meta: Mapping[str, Any], *, events: int, first_alpha_deg: float, transport: str
    ) -> None:
        """:meth:`log_properties` of a plan of ``events`` events from what it says of itself
        (its ``meta``; α° from its first event, ``first_alpha_deg``, where ``meta`` is silent)."""
        described = meta.get("curve")
        if isinstance(described, Mapping):
            text = str(described.get("curve", described))
            extra = {f"curve_{k}": v for k, v in described.items() if k != "curve"}
        else:
            text = str(described) if described is not None else "unknown"
            extra = {}
        extra.update({k: v for k, v in meta.items() if k not in _RUN_KEYS and v is not None})
        extra["events"] = events  # what a complete run acknowledges (review: "incomplete")
        self.log_properties(
            curve=text,
            actuators=self.actuators,
            alpha_deg=float(meta.get("alpha_deg", first_alpha_deg)),
            ds=float(meta.get("ds", 0.0)),
            direction=int(meta.get("direction", 1)),
            transport=transport,
            extra=extra,
        )

    # -- recorded plans --------------------------------------------------------
    def log_plan(self, plan: Plan, *, times: FloatArray | None = None, first_seq: int = 0) -> None:
        """Log a whole plan columnar: every step's scene, metrics and text.

        ``times`` (s, one per event) is the bench time at the end of each
        event; by default the board's nominal speeds (:meth:`_times`).
        ``first_seq`` numbers the events from there (a long plan logged in parts).
        """
        for start in range(0, len(plan), BLOCK_ROWS):
            stop = min(start + BLOCK_ROWS, len(plan))
            rows = plan.slice(start, stop)
            t = self._times(rows) if times is None else np.asarray(times[start:stop], float)
            seq = np.arange(first_seq + start, first_seq + stop, dtype=np.int64)
            self._log_steps(seq, rows, t)

    def _times(self, rows: Plan) -> FloatArray:
        """Bench times at the end of ``rows``, continuing from the last event logged."""
        dt = step_durations_s(rows.kind, rows.theta_deg, rows.ds, self.turn_rate, self.speed)
        t = self._clock + np.cumsum(dt)
        if len(t):
            self._clock = float(t[-1])
            self._last_time = max(self._last_time, self._clock)
        return t

    def _log_record(
        self, seq: npt.NDArray[np.int64], rows: Plan, times: FloatArray
    ) -> list[rr.TimeColumn]:
        """The step record (``data/steps``) of ``rows``, unless :attr:`records` is off;
        returns the rows' timelines."""
        index = seq_time(seq, times)  # the timelines of every row, shared by the entities
        if not self.records:
            return index
        self.send_columns(
            self.path(scene.STEPS_RECORD),
            index,
            any_columns(
                run=np.full(len(seq), self.run_id or 0, dtype=np.int64), **record_columns(rows)
            ),
        )
        return index

    def _log_steps(
        self, seq: npt.NDArray[np.int64], rows: Plan, times: FloatArray, *, pose: bool = True
    ) -> None:
        """Log the events ``rows`` (a plan's columns) as steps ``seq`` at bench ``times``.

        The step record, θ, α, ε, planned points, text, and the robot at each
        event: its sector(s) lit and, with ``pose``, its planned pose (a live
        view draws the pose the board reports instead).
        """
        send, p = self.send_columns, self.path
        kind, direction, actuator = rows.kind, rows.direction, rows.actuator
        theta, x, y = rows.theta_deg, rows.x, rows.y
        alpha, error = rows.alpha_deg, rows.error
        index = self._log_record(seq, rows, times)
        rot = kind == StepKind.ROTATE
        if rot.any():
            colors = np.where(
                (direction[rot] == Direction.CW)[:, None],
                np.array(scene.CW_COLOR, dtype=np.uint8),
                np.array(scene.CCW_COLOR, dtype=np.uint8),
            )
            send(
                p(scene.THETA),
                seq_time(seq[rot], times[rot]),
                [
                    *rr.Scalars.columns(scalars=scene.signed_theta(theta[rot], direction[rot])),
                    *rr.SeriesPoints.columns(colors=colors),
                ],
            )
        mv = kind == StepKind.MOVE
        # A viewer alone: the moves' points carry their ε (their rows coincide: one chunk),
        # a run's start point goes alone (once a run).
        pts = kind != StepKind.ROTATE if self.records else kind == StepKind.START
        if mv.any():
            epsilon = rr.Scalars.columns(scalars=error[mv])
            if self.records:
                send(p(scene.ERROR), seq_time(seq[mv], times[mv]), epsilon)
            else:
                points = rr.Points2D.columns(positions=np.column_stack([x[mv], y[mv]]))
                send(p(scene.PLAN_POINTS), seq_time(seq[mv], times[mv]), [*points, *epsilon])
        if pts.any():
            send(
                p(scene.PLAN_POINTS),
                seq_time(seq[pts], times[pts]),
                rr.Points2D.columns(positions=np.column_stack([x[pts], y[pts]])),
            )
        if self.records:
            send(
                p(scene.EVENTS),
                index,
                rr.TextLog.columns(
                    text=step_texts(seq, rows),
                    level=levels(kind),
                ),
            )
        elif len(starts := np.flatnonzero(kind == StepKind.START)):
            # A viewer alone gets the lines its layout shows: a run's start (a note), not
            # the DEBUG line of every step.
            first = Plan.concat([rows.slice(i, i + 1) for i in starts.tolist()])
            send(
                p(scene.EVENTS),
                seq_time(seq[starts], times[starts]),
                rr.TextLog.columns(text=step_texts(seq[starts], first), level=levels(first.kind)),
            )
        send(p(scene.ALPHA), index, rr.Scalars.columns(scalars=alpha))
        sector = np.where(kind == StepKind.ROTATE, -1, np.where(kind == StepKind.MOVE, actuator, 0))
        if self.records:
            planned = (x, y, alpha) if pose else None
            self._log_robot(index, kind=kind, sector=sector, direction=direction, pose=planned)
        else:  # a viewer alone: the robot is drawn with the board's reports
            self._steps_drawn((seq, kind, sector, direction))
        self._logged(len(seq))

    def _steps_drawn(self, steps: StepArrows) -> None:
        """Steps whose arrows a viewer alone draws later, at the board's reports of them
        (:class:`~piezoviz.viz.recorder.Recorder`); a plan logged whole draws them at once."""
        raise NotImplementedError

    def _logged(self, rows: int) -> None:
        """``rows`` steps went to rerun (their scene, or their record only): counted, and a
        wait for the sink every :data:`FLUSH_ROWS`."""
        self.counts.add(steps_logged=rows)
        self._unflushed += rows
        if self._unflushed >= FLUSH_ROWS:
            # rerun's sink queues what it has not written yet: without a wait now and then,
            # steps logged faster than the file is written (a plan, or a live burst) pile up
            # in memory.  A live backlog waits meanwhile in the compact buffers instead.
            self.stream.flush(timeout_sec=60.0)
            self._unflushed = 0

    def _log_robot(
        self,
        index: list[rr.TimeColumn],
        *,
        kind: npt.NDArray[np.int8],
        sector: npt.NDArray[np.int64],
        direction: npt.NDArray[np.int8],
        pose: tuple[FloatArray, FloatArray, FloatArray] | None,
    ) -> None:
        if pose is not None:
            self._log_pose(index, *pose)
        origins, vectors, colors = self._shape.arrows(kind, sector, direction)
        self.send_columns(
            self.path(scene.AXES),
            index,
            rr.Arrows2D.columns(origins=origins, vectors=vectors, colors=colors).partition(
                np.full(len(kind), self.actuators + 1)
            ),
        )

    def _log_pose(
        self, index: list[rr.TimeColumn], x: FloatArray, y: FloatArray, alpha: FloatArray
    ) -> None:
        """The robot placed at ``(x, y)``, turned by ``alpha`` (°), one row per index row."""
        self.send_columns(
            self.path(scene.ROBOT),
            index,
            rr.Transform3D.columns(
                translation=np.column_stack([x, y, np.zeros(len(x))]).astype(np.float32),
                quaternion=scene.z_quaternions(alpha),
            ),
        )

    def _log_plan_series(
        self, seq: npt.NDArray[np.int64], rows: Plan, limit: int | None = None
    ) -> None:
        """θ, α and ε of planned steps on the ``plan_step`` timeline only (the plan ahead);
        ``limit``: at most that many rows of each series, evenly picked (a preview)."""
        send, p = self.send_columns, self.path

        def pick(mask: npt.NDArray[np.bool_]) -> npt.NDArray[np.intp]:
            at = np.flatnonzero(mask)
            return at if limit is None else at[scene.thin(len(at), limit)]

        def series(rel: str, at: npt.NDArray[np.intp], values: FloatArray) -> None:
            if len(at):
                index = [rr.TimeColumn(scene.PLAN_TIMELINE, sequence=seq[at])]
                send(p(rel), index, rr.Scalars.columns(scalars=values[at]))

        series(scene.PLAN_ALPHA, pick(np.ones(len(rows), dtype=bool)), rows.alpha_deg)
        rot = pick(rows.kind == StepKind.ROTATE)
        signed = np.zeros(len(rows))
        signed[rot] = scene.signed_theta(rows.theta_deg[rot], rows.direction[rot])
        series(scene.PLAN_THETA, rot, signed)
        series(scene.PLAN_ERROR, pick((rows.kind == StepKind.MOVE) & np.isfinite(rows.error)),
               rows.error)  # fmt: skip
