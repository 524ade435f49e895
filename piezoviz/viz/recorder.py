"""Log a bench to rerun: plans columnar, live runs in micro-batches.

A :class:`Recorder` writes one bench (one run, or one bench of a monitor)
under an entity prefix of a rerun recording stream::

    world/curve              the target curve (static line strip)
    world/plan/path          the plan's straight moves, chords of the curve (static)
    world/plan/points        the planned centres, one per start/move
    world/board/path         the poses the board reports (acks, telemetry), one point each
    world/board/pose         the board's latest reported pose
    world/robot              the robot (2D transform: (x, y), rotation α): planned, or measured
    world/robot/{ring,cylinders}   its body, static in its own frame
    world/robot/axes         each actuator's axis; the driven one lit, the others dimmed
    world/robot/active       the driven axis on a move; on a turn, the turn direction
    metrics/theta_deg        θ of each turn (°, + ccw / − cw)
    metrics/alpha_deg        α, actuator 1's heading (°)
    metrics/error            planned deflection ε of each move (curve units)
    metrics/tracking_error   distance of the board's pose from the curve (curve units)
    metrics/voltage/{j}      amplitude driven on sector j (V)
    metrics/acks, metrics/resends   steps acknowledged, steps resent (counts)
    log/events               text: steps, warnings, board online/offline
    data/steps, data/board   the same numbers as plain columns, for review
    world/plan/ahead         live: the planned path ahead of the executed step
    plan/{theta_deg,alpha_deg,error}   live: the plan's whole series (timeline ``plan_step``)
    metrics/missed           a monitor: steps executed that it never heard (a gap)
    data/resends             each step seen again on the wire (a monitor's count per step)

on the timelines ``step`` (the plan's sequence number) and ``bench_time`` (the
board's time, or nominal speeds for a plan without a board).  A recorded plan
(:meth:`Recorder.log_plan`) draws the robot at each event as planned.  A live
view draws what the board has *done*: the steps' rows (θ, α, ε, text, lit
sector) are logged when the board acknowledges them, the robot at the poses
the board reports (acks and telemetry), so ``step`` and ``bench_time`` advance
with execution and a viewer that follows the timeline shows now.  What is sent
but not executed yet is the path ahead (``world/plan/ahead``), and the plan's
full series are under ``plan/`` on a timeline of their own, ``plan_step``.

A plan is already columnar, so :meth:`Recorder.log_plan` sends it with
``send_columns`` in blocks.  Live messages (:meth:`Recorder.observe`, the
bench's observer) are buffered and sent as columns by a background thread
every ``interval`` seconds (10 ms by default), so an ack reaches the viewer
within a few tens of milliseconds whatever the rate.  Nothing is kept per step
once it is executed and sent (a monitor keeps the wire's steps until the board
executes them, at most :data:`MAX_AHEAD`); but rerun's file sink keeps an index entry per chunk
until it writes the footer, so a recording that only goes to a file batches
every :data:`FILE_INTERVAL` instead (:func:`live_interval`; a monitor every
:data:`MONITOR_FILE_INTERVAL`, or as soon as :data:`BATCH_ROWS` steps wait), which
keeps the memory of a long run flat.  A recorder that falls behind drops rather than holds:
see :data:`MAX_BACKLOG_BYTES` and :data:`MAX_LAG`.

The recorder logs; its helpers each do one job: :mod:`piezoviz.viz.static` (the
static scene), :mod:`piezoviz.viz.columns` (conversions to columns),
:mod:`piezoviz.viz.batcher` (what waits for the next batch, and the batching
thread), :mod:`piezoviz.viz.counters` (its counts under one lock, and the resend
rule) and :mod:`piezoviz.viz.planwindow` (a plan held a few blocks at a time).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any, Final

import numpy as np
import numpy.typing as npt
import rerun as rr

from piezoviz import __version__
from piezoviz.board.physics import step_durations_s
from piezoviz.viz import scene
from piezoviz.viz import static as static_scene
from piezoviz.viz.batcher import LiveBuffer, Ticker
from piezoviz.viz.columns import (
    STEP_FIELDS,
    any_columns,
    levels,
    seq_time,
    step_rows,
    step_texts,
    wire_plan,
)
from piezoviz.viz.counters import Counters
from piezoviz.viz.planwindow import PlanWindow
from piezoviz.viz.scene import FloatArray, PolylineDistance, RobotShape
from planner.curves import Curve
from planner.events import DIR_CW, KIND_MOVE, KIND_ROTATE, Plan
from transports.messages import Ack, Heartbeat, Message, Reject, Steps, Telemetry

#: Rows per ``send_columns`` call when logging a plan (bounds the temporaries).  Measured
#: on a 1 M-event plan to a file: 8,192-row blocks hold ~25 MB above idle and log ~300 k
#: rows/s; 65,536-row blocks ~100 MB, and are slower.
BLOCK_ROWS: Final = 8_192
#: Rows per ``send_columns`` call of live steps (bounds the temporaries of a backlog).
LIVE_BLOCK_ROWS: Final = 16_384
#: Rows logged between two waits for rerun's sink to catch up (keeps memory flat).
FLUSH_ROWS: Final = BLOCK_ROWS
#: Seconds between two live batches when a viewer watches (an ack reaches it within ~tens of ms).
LIVE_INTERVAL: Final = 0.01
#: Seconds between two live batches when only a file records.  rerun's file sink keeps
#: an index entry (~0.5-3 kB) for every chunk it writes until the footer, and every
#: batch is one chunk per entity (~15): at 10 ms a recording grows ~0.5 MB/s whatever the
#: step rate; at 0.25 s, 25x less.  (A kill loses at most this much more.)
FILE_INTERVAL: Final = 0.25
#: A monitor's batch period when only a file records.  It hears another process's run at
#: the board's rate, so its batches are also cut by size (:data:`BATCH_ROWS`): a fast run
#: is logged in batches of ~16 k steps (what a batch holds stays small, and a run's first
#: batch is not late), a slow one every 0.5 s (few chunks: rerun keeps a little for each).
#: Measured on the 1 M-step soak (``benchmarks/soak.py``): zenoh ``--window 512`` (109-125 k
#: steps/s) +5.4 % to +8.8 % from 10 % of the run to 98 % and no step let go in 7 runs,
#: against 0.25 s batches +6.8 % to +17 % and 5-22 k steps let go in 3 runs of 15, and
#: 0.1 s ones +6.1 % to +9.5 %; CAN (8.4 k steps/s, 118 s): +8.8 %, against +30.6 % with
#: 0.1 s batches and +10.2 % to +14.8 % with 0.25 s ones.
MONITOR_FILE_INTERVAL: Final = 0.5
#: Steps heard (on the wire, or acknowledged) that start a monitor's batch before it is
#: due (a recorder's ``batch_rows``; a run's recorder batches by its period only).
BATCH_ROWS: Final = 16_384
#: Acks of one live batch drawn at most (the measured path, tracking error).
MAX_REPORTS: Final = 256
#: Points of the polyline that stands for the curve (tracking error within its sag).
CURVE_SAMPLES: Final = 10_000
#: Points of the path ahead drawn at most (thinned evenly beyond that).
AHEAD_POINTS: Final = 512
#: Steps ahead of execution a monitor keeps at most (a planner's window is 4,096; 72 bytes
#: a step: 4.5 MiB); beyond, the oldest go to the step record undrawn, with a warning (a
#: monitor that hears the acks far behind the steps, or not at all).
MAX_AHEAD: Final = 65_536
#: Bytes of wire steps heard and not yet taken by the live thread (72 a step) a recorder
#: holds at most: a recorder that falls further behind lets the oldest go, a recorded gap
#: (a warning, and the executed steps never heard are counted as missed).
MAX_BACKLOG_BYTES: Final = 4 * 2**20
#: Executed steps a recorder with the plan draws at most in one batch: a recorder further
#: behind puts the oldest in the step record only, without their scene (a warning).
MAX_LAG: Final = 65_536
#: How far a wire step may be from the plan planned again (mm, °) and still be its step:
#: the CAN frames' resolution is 1e-6.
PLAN_MATCH: Final = 1e-5
#: Seconds a monitor waits for a step it has not heard after its ack before calling it a
#: gap: steps and acks travel on different keys, and either may arrive first.
GAP_GRACE: Final = 1.0
#: Seconds between two warnings of gaps (those in between are summed into the next).
GAP_WARN_EVERY: Final = 1.0

#: Plan metadata that :meth:`Recorder.log_properties` names itself.
_RUN_KEYS: Final = ("curve", "alpha_deg", "ds", "actuators", "direction")


def live_interval(viewer: bool, *, monitor: bool = False) -> float:
    """Seconds between live batches: short for a ``viewer`` (latency), long for a file only
    (rerun's file sink keeps an index entry per chunk: fewer, larger chunks keep memory flat),
    longer still for a ``monitor``, whose batches are also cut by size
    (:data:`MONITOR_FILE_INTERVAL`)."""
    if viewer:
        return LIVE_INTERVAL
    return MONITOR_FILE_INTERVAL if monitor else FILE_INTERVAL


class Recorder:
    """Logs plans and live bench messages of one bench to a rerun stream.

    ``prefix`` puts every entity under ``<prefix>/`` (``""``: at the root),
    so that several runs or benches share one recording.  ``curve_xy`` is a
    dense polyline of the target curve (``Curve.sample()``): it is drawn, and
    it gives the tracking error.  Use as a context manager, or call
    :meth:`close`, which sends what is still buffered and stops the thread.
    ``on_warning`` is called with every warning of data lost on the way (a
    gap in the wire's steps, steps let go), which also goes to the event log.
    """

    def __init__(
        self,
        stream: rr.RecordingStream,
        *,
        prefix: str = "",
        actuators: int = 3,
        curve_xy: tuple[FloatArray, FloatArray] | None = None,
        ds: float = 1.0,
        interval: float = LIVE_INTERVAL,
        speed: float = scene.NOMINAL_SPEED,
        turn_rate: float = scene.NOMINAL_TURN_RATE,
        on_warning: Callable[[str], None] | None = None,
        batch_rows: int | None = None,
    ) -> None:
        self.stream = stream
        #: Called with each warning about lost data (gaps) besides the event log.
        self.on_warning = on_warning
        #: Steps waiting that start a batch before it is due (None: none do).
        self.batch_rows = batch_rows
        self.prefix = prefix.strip("/")
        self.actuators = actuators
        self.interval = interval
        self.speed = speed
        self.turn_rate = turn_rate
        self._distance: PolylineDistance | None = None
        self._shape = RobotShape(actuators=actuators, radius=0.4 * ds)
        if curve_xy is not None:
            xs, ys = (np.asarray(a, dtype=np.float64) for a in curve_xy)
            self._distance = PolylineDistance(xs, ys)
            self._shape = RobotShape.for_path(xs, ys, ds, actuators)
        self._plan: Plan | PlanWindow | None = None
        #: The run being logged (the first run id heard; 0 in the record when unknown).
        self.run_id: int | None = None
        #: What is heard and not yet sent; its lock also guards the run id and the notes.
        self._live = LiveBuffer(MAX_BACKLOG_BYTES)
        self._lock = self._live.lock
        #: The batching thread (started by :meth:`start_live`).
        self._ticker = Ticker(
            self._flush_live, interval, name=f"piezoviz-recorder-{self.prefix or 'root'}"
        )
        self._ahead: list[FloatArray] = []  # fresh wire steps not executed yet (no plan)
        self._ahead_rows = 0
        self._first_heard: int | None = None  # the first step heard on the wire
        #: Executed ranges still open to late steps: [deadline, lo, hi, seqs heard so far].
        self._pending: list[tuple[float, int, int, list[npt.NDArray[np.int64]]]] = []
        self._holes: list[tuple[int, int]] = []  # the first gaps not warned of yet
        self._gap_runs = self._gap_steps = self._gap_last = 0  # and how many, up to where
        self._gap_warned_at = -float("inf")
        self._ahead_dirty = False  # the path ahead is to be drawn again
        self._board_time = False  # a telemetry gave the board's own time
        #: What this recorder has counted (written only through its methods, under its lock).
        self.counts = Counters()
        self._catch_up = -1  # executed before this recorder took over: to log (take_over)
        self._blocks_pulled = 0  # of a PlanWindow
        self._series_logged = False  # the plan's series and path are logged (log_plan_series)
        self._last_time = 0.0
        self._last_pose: tuple[float, float, float] | None = None
        self._clock = 0.0  # bench time at the end of the last event logged (s)
        self._unflushed = 0  # rows logged since the last wait for the sink
        self._behind_new = 0
        self._behind_warned_at = -float("inf")
        self._let_go_new = (0, 2**63, -1)  # not warned of yet: (steps, first, last)
        self._let_go_warned_at = -float("inf")
        self._spilled: list[npt.NDArray[np.int64]] = []  # their seqs, until acknowledged
        self._closed = False
        self._log_static(curve_xy)

    @classmethod
    def for_plan(
        cls,
        stream: rr.RecordingStream,
        plan: Plan,
        *,
        curve: Curve | None = None,
        prefix: str = "",
        transport: str = "none",
        speed: float = scene.NOMINAL_SPEED,
        turn_rate: float = scene.NOMINAL_TURN_RATE,
        interval: float = LIVE_INTERVAL,
        on_warning: Callable[[str], None] | None = None,
    ) -> Recorder:
        """A recorder for ``plan``: the curve drawn (dense polyline), the properties sent.

        Without ``curve`` the plan's own points stand for the curve (the
        tracking error is then the distance from the chords).
        """
        return cls.for_run(
            stream,
            meta=dict(plan.meta or {}),
            events=len(plan),
            actuators=plan.actuators,
            points=plan.points(),
            first_alpha_deg=float(plan.alpha_deg[0]) if len(plan) else 0.0,
            curve=curve,
            prefix=prefix,
            transport=transport,
            speed=speed,
            turn_rate=turn_rate,
            interval=interval,
            on_warning=on_warning,
        )

    @classmethod
    def for_run(
        cls,
        stream: rr.RecordingStream,
        *,
        meta: Mapping[str, Any],
        events: int,
        actuators: int,
        points: tuple[FloatArray, FloatArray],
        first_alpha_deg: float = 0.0,
        curve: Curve | None = None,
        prefix: str = "",
        transport: str = "none",
        speed: float = scene.NOMINAL_SPEED,
        turn_rate: float = scene.NOMINAL_TURN_RATE,
        interval: float = LIVE_INTERVAL,
        on_warning: Callable[[str], None] | None = None,
        batch_rows: int | None = None,
    ) -> Recorder:
        """:meth:`for_plan` from what a plan says of itself (its ``meta``, its length, c,
        the robot's centres ``points``), for a plan not held whole (a :class:`PlanWindow`)."""
        meta = dict(meta)
        curve_xy = curve.sample(CURVE_SAMPLES) if curve is not None else points
        recorder = cls(
            stream,
            prefix=prefix,
            actuators=actuators,
            curve_xy=curve_xy,
            ds=float(meta.get("ds", 1.0)),
            interval=interval,
            speed=speed,
            turn_rate=turn_rate,
            on_warning=on_warning,
            batch_rows=batch_rows,
        )
        if len(points[0]):  # else it is drawn as the plan is pulled
            recorder.log_planned_path(points)
        described = meta.get("curve")
        if isinstance(described, Mapping):
            text = str(described.get("curve", described))
            extra = {f"curve_{k}": v for k, v in described.items() if k != "curve"}
        else:
            text = str(described) if described is not None else "unknown"
            extra = {}
        extra.update({k: v for k, v in meta.items() if k not in _RUN_KEYS and v is not None})
        extra["events"] = events  # what a complete run acknowledges (review: "incomplete")
        recorder.log_properties(
            curve=text,
            actuators=actuators,
            alpha_deg=float(meta.get("alpha_deg", first_alpha_deg)),
            ds=float(meta.get("ds", 0.0)),
            direction=int(meta.get("direction", 1)),
            transport=transport,
            extra=extra,
        )
        return recorder

    def log_planned_path(self, points: Plan | tuple[FloatArray, FloatArray]) -> None:
        """The plan's straight moves, the chords of the curve, as one static line strip
        (``points``: a plan, or its robot's centres)."""
        x, y = points.points() if isinstance(points, Plan) else points
        static_scene.log_planned_path(self.stream, self.path, self._shape, x, y)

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
        """The step record (``data/steps``) of ``rows``; returns the rows' timelines."""
        index = seq_time(seq, times)  # the timelines of every row, shared by the entities
        self.stream.send_columns(
            self.path(scene.STEPS_RECORD),
            index,
            any_columns(
                run=np.full(len(seq), self.run_id or 0, dtype=np.int64),
                kind=rows.kind.astype(np.int64),
                actuator=rows.actuator,
                direction=rows.direction.astype(np.int64),
                theta_deg=rows.theta_deg,
                ds=rows.ds,
                x=rows.x,
                y=rows.y,
                alpha_deg=rows.alpha_deg,
                error=rows.error,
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
        send, p = self.stream.send_columns, self.path
        kind, direction, actuator = rows.kind, rows.direction, rows.actuator
        theta, x, y = rows.theta_deg, rows.x, rows.y
        alpha, error = rows.alpha_deg, rows.error
        index = self._log_record(seq, rows, times)
        rot = kind == KIND_ROTATE
        if rot.any():
            colors = np.where(
                (direction[rot] == DIR_CW)[:, None],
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
        mv = kind == KIND_MOVE
        if mv.any():
            send(
                p(scene.ERROR), seq_time(seq[mv], times[mv]), rr.Scalars.columns(scalars=error[mv])
            )
        pts = kind != KIND_ROTATE
        if pts.any():
            send(
                p(scene.PLAN_POINTS),
                seq_time(seq[pts], times[pts]),
                rr.Points2D.columns(positions=np.column_stack([x[pts], y[pts]])),
            )
        send(
            p(scene.EVENTS),
            index,
            rr.TextLog.columns(
                text=step_texts(seq, rows),
                level=levels(kind),
            ),
        )
        send(p(scene.ALPHA), index, rr.Scalars.columns(scalars=alpha))
        sector = np.where(kind == KIND_ROTATE, -1, np.where(kind == KIND_MOVE, actuator, 0))
        planned = (x, y, alpha) if pose else None
        self._log_robot(index, kind=kind, sector=sector, direction=direction, pose=planned)
        self._logged(len(seq))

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
        send, p, n, c = self.stream.send_columns, self.path, len(kind), self.actuators
        if pose is not None:
            self._log_pose(index, *pose)
        send(
            p(scene.AXES),
            index,
            rr.Arrows2D.columns(colors=scene.axis_colors(kind, sector, c)).partition(np.full(n, c)),
        )
        origins, vectors, colors = scene.active_arrows(kind, sector, direction, self._shape)
        send(
            p(scene.ACTIVE),
            index,
            rr.Arrows2D.columns(origins=origins, vectors=vectors, colors=colors),
        )

    def _log_pose(
        self, index: list[rr.TimeColumn], x: FloatArray, y: FloatArray, alpha: FloatArray
    ) -> None:
        """The robot placed at ``(x, y)``, turned by ``alpha`` (°), one row per index row."""
        self.stream.send_columns(
            self.path(scene.ROBOT),
            index,
            rr.Transform3D.columns(
                translation=np.column_stack([x, y, np.zeros(len(x))]).astype(np.float32),
                quaternion=scene.z_quaternions(alpha),
            ),
        )

    # -- live ------------------------------------------------------------------
    def log_plan_series(self, window: PlanWindow) -> None:
        """Pull the whole plan of ``window`` once, a block at a time (each let go once
        logged): its series under ``plan/`` and its planned path (thinned to
        :data:`~piezoviz.viz.planwindow.PATH_POINTS`), as :meth:`start_live` logs a whole
        plan's, without holding it.  Then :meth:`start_live` with a fresh window of the same
        plan logs its steps as they are executed (and not its series again)."""
        window.on_block = self._log_block_series
        window.drain()
        self.log_planned_path(window.path())
        self._series_logged = True

    def _log_block_series(self, block: Plan) -> None:
        for start in range(0, len(block), BLOCK_ROWS):
            part = block.slice(start, start + BLOCK_ROWS)
            self._log_plan_series(part.seq, part)

    def start_live(self, plan: Plan | PlanWindow | None = None) -> None:
        """Start the live batches; ``plan``, when known, gives θ and ε per acked step.

        The plan's whole series go to ``plan/`` on the ``plan_step`` timeline at
        once (a :class:`PlanWindow`'s block by block, as it pulls them, unless
        :meth:`log_plan_series` logged them); ``step`` and ``bench_time`` get each
        step as the board executes it.
        """
        self._plan = plan
        if isinstance(plan, PlanWindow):
            plan.on_block = self._on_block
            self._ahead_dirty = True
        elif plan is not None and len(plan):
            for start in range(0, len(plan), BLOCK_ROWS):
                stop = min(start + BLOCK_ROWS, len(plan))
                seq = np.arange(start, stop, dtype=np.int64)
                self._log_plan_series(seq, plan.slice(start, stop))
            self._ahead_dirty = True
        self._ticker.start()

    def _on_block(self, block: Plan) -> None:
        """A block of a :class:`PlanWindow` pulled: its series, the planned path (after the
        first block, and whole after the last: a static strip is sent whole each time, and
        each costs the recording its size), and, at the end, whether it is the plan
        announced."""
        window = self._plan
        assert isinstance(window, PlanWindow)
        if not self._series_logged:
            self._log_block_series(block)
            self._blocks_pulled += 1
            if window.finished or self._blocks_pulled == 1:
                self.log_planned_path(window.path())
        if window.verified is False:
            why = window.problem or "its fingerprint is another"
            self._warn(
                f"the run's plan, planned again by this monitor, is not the plan announced "
                f"({why}): ε and the planned path of this recording are not the run's"
            )

    def observe(self, msg: Message) -> None:
        """Take one bench message (the bench's observer callback); cheap, thread-safe."""
        rows = self.batch_rows
        with self._lock:
            if self.run_id is None and isinstance(msg, (Steps, Ack, Telemetry)) and msg.run:
                self.run_id = msg.run
            if isinstance(msg, Telemetry):
                self._live.add_telemetry(msg)
            elif isinstance(msg, Ack):
                self._live.add_ack(msg)
                if rows is not None and msg.seq - self._acked >= rows:
                    self._ticker.wake()
            elif isinstance(msg, Steps):
                # Compact at once: a backlog (steps arriving faster than rerun takes them)
                # holds 72 bytes a step, not a few hundred of Python objects; bounded.
                self._live.add_steps(step_rows(msg.steps))
                if rows is not None and self._live.steps_bytes >= rows * STEP_FIELDS * 8:
                    self._ticker.wake()
            elif isinstance(msg, Reject):
                self._live.add_text(
                    (
                        self._now_step(),
                        self._last_time,
                        "WARN",
                        f"board rejected #{msg.seq}: {msg.code} {msg.detail}",
                    )
                )
            elif isinstance(msg, Heartbeat) and msg.status == "fault":
                self._live.add_text(
                    (self._now_step(), self._last_time, "ERROR", f"{msg.role} reports a fault")
                )

    __call__ = observe

    def _now_step(self) -> int:
        """The step the board is at (the next to execute): where a live note goes."""
        return max(self._acked + 1, 0)

    def _warn(self, text: str, *, seq: int | None = None) -> None:
        """A warning about data lost on the way: the event log, and ``on_warning``."""
        prefix = f"{self.prefix}: " if self.prefix else ""
        self.note(text, "WARN", seq=seq)
        if self.on_warning is not None:
            self.on_warning(prefix + text)

    def note(self, text: str, level: str = "INFO", *, seq: int | None = None) -> None:
        """A line of the event log (warnings, board online/offline, ...)."""
        with self._lock:
            step = self._now_step() if seq is None else seq
            self._live.add_text((max(step, 0), self._last_time, level, text))

    def hand_over(self) -> None:
        """Forget the wire's steps not executed yet, and the gaps not yet decided: a
        recorder of the same run with its plan takes over (:meth:`take_over`) and logs
        them as they are executed.  Call before :meth:`close`."""
        with self._ticker.exclusive():
            self._flush_live()
            self._ahead, self._ahead_rows, self._spilled = [], 0, []
            self._pending = []

    def take_over(self, previous: Recorder) -> None:
        """Continue the run ``previous`` (closed) was recording: the run id, the steps it saw
        on the wire, the resends it counted, the board's time and pose.  The events it saw
        executed are logged again, from this recorder's plan, in the next batch (the last
        logged row wins)."""
        with self._lock:
            self.run_id = previous.run_id
            self.counts.continue_from(previous.counts)
            self._last_time, self._board_time = previous._last_time, previous._board_time
            self._last_pose = previous._last_pose
            self._catch_up = previous._acked

    def count_resends(self, steps: int) -> None:
        """``steps`` more steps were sent again (the planner's resend counter)."""
        self.counts.add(resent=steps)
        with self._lock:
            line = f"resent {steps} step(s)"
            self._live.add_text((self._now_step(), self._last_time, "WARN", line))
            self._live.mark_resends()

    def record_resent(self, first: int, end: int) -> None:
        """The planner sent steps ``first`` .. ``end − 1`` again (a go-back): counted, and
        each recorded as a resend of its step (``stream_plan``'s ``on_resend``)."""
        self.counts.add(resent=end - first)
        with self._lock:
            self._live.add_resent_range(first, end)

    def flush_live(self) -> None:
        """Send everything buffered now (the background thread calls this every ``interval``)."""
        self._ticker.flush_now()

    def _flush_live(self) -> None:
        batch = self._live.take()
        telemetry, acks, steps, let_go = batch.telemetry, batch.acks, batch.steps, batch.let_go
        resends_dirty, ranges = batch.resends_dirty, batch.resent_ranges
        if self._catch_up > self._acked and self._plan is not None:
            lo = self.counts.advance_acked(self._catch_up)
            self._log_executed(lo, self._catch_up)
        self._catch_up = -1
        if let_go:
            self._report_let_go(let_go)
        if steps:
            self._take_wire_steps(steps)
        if telemetry:
            self._last_time = max(self._last_time, *(r.time_s for r in telemetry))
            self._board_time = True
            self._log_voltages(telemetry)
        if acks:
            self._log_acks(acks)
        if acks or telemetry:
            self._log_reports(acks, telemetry)
        if self._pending:
            self._check_gaps()
        if self._ahead_dirty:
            self._ahead_dirty = False
            self._log_ahead()
        if ranges:
            self._log_resent_steps(np.concatenate([np.arange(a, b) for a, b in ranges]))
        if resends_dirty:
            self._log_count(scene.RESENDS, [self._now_step()], [float(self.counts.resent)])
        texts = self._live.take_texts()  # last: those of this batch's gaps, and any new notes
        if texts:
            seq_t, t_t, levels, lines = zip(*texts, strict=True)
            self.stream.send_columns(
                self.path(scene.EVENTS),
                seq_time(seq_t, t_t),
                rr.TextLog.columns(text=list(lines), level=list(levels)),
            )

    def _report_let_go(self, batches: list[tuple[int, int, int]], *, final: bool = False) -> None:
        """Wire steps let go unread: counted, and a warning at most every
        :data:`GAP_WARN_EVERY` s (a gap: those the board executes are counted as not heard,
        and drawn from its reports)."""
        count = sum(n for _, _, n in batches)
        self.counts.add(let_go=count)
        new = self._let_go_new
        if batches:
            first, last = min(a for a, _, _ in batches), max(b for _, b, _ in batches)
            new = (new[0] + count, min(new[1], first), max(new[2], last))
            # Heard, then let go: executed, they are a gap, not steps before the monitor joined.
            self._first_heard = min(
                first, self._first_heard if self._first_heard is not None else first
            )
        now = time.monotonic()
        if new[0] and (final or now - self._let_go_warned_at >= GAP_WARN_EVERY):
            self._let_go_warned_at = now
            self._warn(
                f"the monitor fell behind: let go {new[0]:,} step(s) heard on the wire "
                f"(#{new[1]}-#{new[2]}; {self.let_go:,} in all) rather than hold them"
            )
            new = (0, 2**63, -1)
        self._let_go_new = new

    def _log_resent_steps(self, again: npt.NDArray[np.int64]) -> None:
        """A record per step sent again, at the step being executed (a resend is of steps
        ahead: the timeline a viewer follows stays at now); its seq is the step's."""
        self.stream.send_columns(
            self.path(scene.RESENDS_RECORD),
            seq_time(np.full(len(again), self._now_step()), np.full(len(again), self._last_time)),
            any_columns(run=np.full(len(again), self.run_id or 0, dtype=np.int64), seq=again),
        )

    def _take_wire_steps(self, batches: list[FloatArray]) -> None:
        """Steps seen on the wire: resends counted; without the plan, kept until executed.

        Fresh steps (beyond every seq seen before them) go to the ``plan/``
        series at once and wait in the buffer ahead until an ack covers them.
        """
        rows = np.concatenate(batches) if len(batches) > 1 else batches[0]
        if not len(rows):
            return
        seq = rows[:, 0].astype(np.int64)
        # A step is new if its seq is beyond every seq seen before it; the rest are resends.
        fresh = self.counts.see(seq)
        if not fresh.all():
            self._log_count(scene.RESENDS, [self._now_step()], [float(self.counts.resent)])
            self._log_resent_steps(seq[~fresh])
        if isinstance(self._plan, PlanWindow):
            self._check_against_plan(rows, self._plan)
        if self._plan is not None:
            return
        if self._first_heard is None:
            self._first_heard = int(seq.min())
        late = seq <= self._acked
        if late.any():
            self._log_late(rows[late])
        # Not executed yet: wait ahead.
        waiting = rows[~late]
        if len(waiting):
            self._ahead.append(waiting)
            self._ahead_rows += len(waiting)
            self._ahead_dirty = True
            self._bound_ahead()
        if fresh.any():
            keep = rows[fresh]
            for lo in range(0, len(keep), LIVE_BLOCK_ROWS):
                part = keep[lo : lo + LIVE_BLOCK_ROWS]
                self._log_plan_series(part[:, 0].astype(np.int64), wire_plan(part, self.actuators))

    def _check_against_plan(self, rows: FloatArray, window: PlanWindow) -> None:
        """Wire steps against the plan planned again: at the first that differs (kind,
        actuator, or the planned pose, where the wire carries it, beyond its resolution),
        say so and record the wire's steps from then on (those heard before and not yet
        executed are a gap)."""
        seq = rows[:, 0].astype(np.int64)
        ok = (seq >= window.released) & (seq < len(window))
        if not ok.any():
            return
        rows, seq = rows[ok], seq[ok]
        lo, hi = int(seq.min()), int(seq.max()) + 1
        kind, actuator, x, y, alpha = window.columns(
            lo, hi, "kind", "actuator", "x", "y", "alpha_deg"
        )
        at = seq - lo
        with np.errstate(invalid="ignore"):  # a wire without a value (CAN's turns): NaN
            near = [
                np.isnan(wire) | (np.abs(d) <= PLAN_MATCH)
                for wire, d in (
                    (rows[:, 6], x[at] - rows[:, 6]),
                    (rows[:, 7], y[at] - rows[:, 7]),
                    (rows[:, 8], (alpha[at] - rows[:, 8] + 180.0) % 360.0 - 180.0),
                )
            ]
        same = (kind[at] == rows[:, 1]) & (actuator[at] == rows[:, 2]) & near[0] & near[1] & near[2]
        if same.all():
            return
        first = int(seq[np.argmin(same)])
        self._warn(
            f"the run's plan, planned again by this monitor, differs from the wire's steps at "
            f"#{first}: recording the wire's steps from here"
        )
        self._plan = None  # wire steps from now on
        self._first_heard = first

    def _log_late(self, rows: FloatArray) -> None:
        """Steps heard after their ack (another key, another queue): logged if still missing."""
        seq = rows[:, 0].astype(np.int64)
        take = np.zeros(len(rows), dtype=bool)
        for _deadline, lo, hi, heard in self._pending:
            inside = (seq >= lo) & (seq <= hi) & ~take
            if inside.any():
                known = np.concatenate(heard) if heard else np.empty(0, dtype=np.int64)
                new = inside & ~np.isin(seq, known)
                take |= new
                heard.append(seq[new])
        if take.any():
            self._log_wire_executed(rows[take])

    def _bound_ahead(self) -> None:
        """Keep at most :data:`MAX_AHEAD` steps ahead: past it, the lowest go to the step
        record now, down to half of it (recorded, not drawn: their acks come too late to
        draw them), with a warning."""
        if self._ahead_rows <= MAX_AHEAD:
            return
        rows = np.concatenate(self._ahead)
        _, first = np.unique(rows[:, 0].astype(np.int64), return_index=True)
        rows = rows[first]  # one row per seq, in order
        spill = rows[: max(len(rows) - MAX_AHEAD // 2, 0)]  # down to half: not every batch
        keep = rows[len(spill) :]
        self._ahead, self._ahead_rows = [keep], len(keep)
        if not len(spill):
            return
        seq = spill[:, 0].astype(np.int64)
        self._log_record(seq, wire_plan(spill, self.actuators), np.full(len(seq), self._last_time))
        self._logged(len(seq))
        self._spilled.append(seq)
        if not self.spilled:
            self._warn(
                f"this monitor hears the board's acks more than {MAX_AHEAD:,} steps after "
                "the planner's steps: steps that far ahead go to the step record without "
                "their scene (counted at the end)"
            )
        self.counts.add(spilled=len(seq))

    def _log_plan_series(self, seq: npt.NDArray[np.int64], rows: Plan) -> None:
        """θ, α and ε of planned steps on the ``plan_step`` timeline only (the plan ahead)."""
        send, p = self.stream.send_columns, self.path
        index = [rr.TimeColumn(scene.PLAN_TIMELINE, sequence=seq)]
        send(p(scene.PLAN_ALPHA), index, rr.Scalars.columns(scalars=rows.alpha_deg))
        rot = rows.kind == KIND_ROTATE
        if rot.any():
            send(
                p(scene.PLAN_THETA),
                [rr.TimeColumn(scene.PLAN_TIMELINE, sequence=seq[rot])],
                rr.Scalars.columns(
                    scalars=scene.signed_theta(rows.theta_deg[rot], rows.direction[rot])
                ),
            )
        mv = (rows.kind == KIND_MOVE) & np.isfinite(rows.error)
        if mv.any():
            send(
                p(scene.PLAN_ERROR),
                [rr.TimeColumn(scene.PLAN_TIMELINE, sequence=seq[mv])],
                rr.Scalars.columns(scalars=rows.error[mv]),
            )

    def _executed_times(self, rows: Plan) -> FloatArray:
        """Bench times of steps just executed: the board's latest reported time (s), or,
        from a board that sends no telemetry, nominal speeds."""
        if self._board_time:
            return np.full(len(rows), self._last_time)
        return self._times(rows)

    def _log_executed(self, lo: int, top: int) -> None:
        """Log the steps ``lo..top`` the board has just executed (acknowledged)."""
        if self._plan is not None:
            hi = min(top + 1, len(self._plan))
            # Fallen behind by more than MAX_LAG steps: the oldest go to the step record only.
            scened = max(lo, hi - MAX_LAG)
            # A recorder cut by size logs its batch in one block; a run's, in plan blocks.
            block = self.batch_rows or BLOCK_ROWS
            for start in range(lo, hi, block):
                stop = min(start + block, hi)
                cut = min(max(scened, start), stop)
                rows = self._plan.slice(start, stop)
                if cut > start:
                    self._log_behind(
                        np.arange(start, cut, dtype=np.int64), rows.slice(0, cut - start)
                    )
                if stop > cut:
                    rest = rows.slice(cut - start)
                    seq = np.arange(cut, stop, dtype=np.int64)
                    self._log_steps(seq, rest, self._executed_times(rest), pose=False)
                if isinstance(self._plan, PlanWindow):
                    self._plan.release(stop)
            if hi > lo:
                self._ahead_dirty = True
            return
        done: FloatArray = np.empty((0, STEP_FIELDS))
        if self._ahead:
            ahead = np.concatenate(self._ahead) if len(self._ahead) > 1 else self._ahead[0]
            at = ahead[:, 0].astype(np.int64)
            later = at > top
            self._ahead = [ahead[later]] if later.any() else []
            self._ahead_rows = int(np.count_nonzero(later))
            done = ahead[~later & (at >= lo)]
        self._ahead_dirty = True
        heard = [self._log_wire_executed(done)]
        if self._spilled:  # recorded ahead of their acks: heard, not a gap
            spilled = np.concatenate(self._spilled)
            heard.append(spilled[(spilled >= lo) & (spilled <= top)])
            later_spilled = spilled[spilled > top]
            self._spilled = [later_spilled] if len(later_spilled) else []
        # Whether a step of lo..top was never heard is known only after a grace period.
        self._pending.append((time.monotonic() + GAP_GRACE, lo, top, heard))

    def _log_behind(self, seq: npt.NDArray[np.int64], rows: Plan) -> None:
        """Executed steps the recorder is too far behind to draw: to the step record only
        (a review counts them), counted in :attr:`behind`, with a warning."""
        self._log_record(seq, rows, self._executed_times(rows))
        self.counts.add(behind=len(seq))
        self._logged(len(seq))
        self._behind_new += len(seq)
        self._warn_behind()

    def _warn_behind(self, *, final: bool = False) -> None:
        now = time.monotonic()
        if self._behind_new and (final or now - self._behind_warned_at >= GAP_WARN_EVERY):
            self._behind_warned_at = now
            self._warn(
                f"the monitor fell behind: {self._behind_new:,} executed step(s) recorded "
                f"without their scene ({self.behind:,} in all); they are in the step record"
            )
            self._behind_new = 0

    def _record_unexecuted(self) -> None:
        """At the end: steps heard but never acknowledged go to the step record (not drawn),
        so that a review counts every step heard, with one note saying how many."""
        if not self._ahead:
            return
        rows = np.concatenate(self._ahead)
        self._ahead, self._ahead_rows = [], 0
        _, first = np.unique(rows[:, 0].astype(np.int64), return_index=True)
        rows = rows[first]
        seq = rows[:, 0].astype(np.int64)
        plan = wire_plan(rows, self.actuators)
        self._log_record(seq, plan, np.full(len(seq), self._last_time))
        self._logged(len(seq))
        with self._lock:
            self._live.add_text(
                (
                    int(seq[0]),
                    self._last_time,
                    "WARN",
                    f"{len(seq):,} step(s) heard but not acknowledged when the recording ended "
                    f"(#{seq[0]}-#{seq[-1]}): in the step record, not drawn",
                )
            )

    def _log_wire_executed(self, rows: FloatArray) -> npt.NDArray[np.int64]:
        """Log executed wire steps, one per seq, in order; returns their seqs."""
        _, first = np.unique(rows[:, 0].astype(np.int64), return_index=True)
        rows = rows[first]
        for start in range(0, len(rows), LIVE_BLOCK_ROWS):
            part = rows[start : start + LIVE_BLOCK_ROWS]
            plan = wire_plan(part, self.actuators)
            seq = part[:, 0].astype(np.int64)
            self._log_steps(seq, plan, self._executed_times(plan), pose=False)
        return rows[:, 0].astype(np.int64)

    def _check_gaps(self, *, final: bool = False) -> None:
        """Count the executed steps never heard, once their grace period is over; warn at
        most every :data:`GAP_WARN_EVERY` s (and at the end) of the gaps since the last."""
        now = time.monotonic()
        holes: list[tuple[int, int]] = []
        while self._pending and (final or self._pending[0][0] <= now):
            _deadline, lo, hi, heard = self._pending.pop(0)
            if self._first_heard is None or hi < self._first_heard:
                continue  # nothing of the run heard yet: a monitor that joined late
            seqs = np.unique(np.concatenate(heard)) if heard else np.empty(0, dtype=np.int64)
            holes += scene.missing_runs(seqs, max(lo, self._first_heard), hi)
        if holes:
            count = sum(b - a + 1 for a, b in holes)
            self.counts.add(missed=count)
            self._log_count(scene.MISSED, [holes[-1][1]], [float(self.missed)])
            # What the next warning says: the first few gaps, how many, and the last.
            self._holes = (self._holes + holes)[:4]
            self._gap_runs += len(holes)
            self._gap_steps += count
            self._gap_last = holes[-1][1]
        if self._gap_runs and (final or now - self._gap_warned_at >= GAP_WARN_EVERY):
            self._gap_warned_at = now
            spans = ", ".join(f"#{a}" if a == b else f"#{a}-#{b}" for a, b in self._holes)
            more = f" and {self._gap_runs - 4} more" if self._gap_runs > 4 else ""
            run = f"run 0x{self.run_id:08x}" if self.run_id else "the run"
            self._warn(
                f"gap: {self._gap_steps:,} step(s) of {run} executed but not heard by this "
                f"monitor ({spans}{more}; {self.missed:,} in all); the robot is drawn from the "
                "board's reports",
                seq=self._gap_last,
            )
            self._holes, self._gap_runs, self._gap_steps = [], 0, 0

    def _log_ahead(self) -> None:
        """The planned path from the robot's reported pose on, thinned to :data:`AHEAD_POINTS`."""
        if self._plan is not None:
            start = max(self._acked + 1, 0)
            stop = min(len(self._plan), start + 64 * AHEAD_POINTS)
            if isinstance(self._plan, PlanWindow):  # join only the columns drawn
                kind, x, y = self._plan.columns(start, stop, "kind", "x", "y")
            else:
                rows = self._plan.slice(start, stop)
                kind, x, y = rows.kind, rows.x, rows.y
            keep = kind != KIND_ROTATE
            x, y = x[keep], y[keep]
        elif self._ahead:
            ahead = np.concatenate(self._ahead) if len(self._ahead) > 1 else self._ahead[0]
            # One row per seq, in order (a planner going back resends what is ahead).
            _, first = np.unique(ahead[:, 0].astype(np.int64), return_index=True)
            ahead = ahead[first]
            self._ahead, self._ahead_rows = [ahead], len(ahead)
            ahead = ahead[ahead[:, 1] != KIND_ROTATE]
            x, y = ahead[:, 6], ahead[:, 7]
        else:
            x = y = np.empty(0)
        if len(x) and self._last_pose is not None:
            x = np.concatenate([[self._last_pose[0]], x])
            y = np.concatenate([[self._last_pose[1]], y])
        pick = scene.thin(len(x), AHEAD_POINTS)
        strips = [np.column_stack([x[pick], y[pick]])] if len(pick) > 1 else [np.empty((0, 2))]
        self.stream.send_columns(
            self.path(scene.PLAN_AHEAD),
            seq_time([max(self._acked, 0)], [self._last_time]),
            rr.LineStrips2D.columns(strips=strips),
        )

    def _log_voltages(self, rows: list[Telemetry]) -> None:
        """The amplitudes the board drives on each sector (V)."""
        n, c = len(rows), self.actuators
        volts = np.zeros((n, c))
        for i, r in enumerate(rows):
            k = min(len(r.voltages), c)
            volts[i, :k] = r.voltages[:k]
        index = seq_time([r.seq for r in rows], [r.time_s for r in rows])
        for j in range(c):
            self.stream.send_columns(
                self.path(f"{scene.VOLTAGE}/{j + 1}"),
                index,
                rr.Scalars.columns(scalars=volts[:, j]),
            )

    def _log_reports(self, acks: list[Ack], telemetry: list[Telemetry]) -> None:
        """The board's own poses (acks and telemetry): measured path, pose, tracking error.

        At most :data:`MAX_REPORTS` acks of a batch are drawn (evenly spaced,
        the last always): a board acknowledging every step at 20,000 steps/s
        would otherwise cost more than the steps themselves; telemetry is
        always drawn.
        """
        send, p = self.stream.send_columns, self.path
        if len(acks) > MAX_REPORTS:
            stride = -(-len(acks) // MAX_REPORTS)
            acks = [*acks[-1 - stride * (MAX_REPORTS - 1) :: stride]]
        reports = [(a.seq, self._last_time, a.x, a.y, a.alpha_deg, 0.0) for a in acks]
        reports += [(r.seq, r.time_s, r.x, r.y, r.alpha_deg, 1.0) for r in telemetry]
        cols = np.array(reports, dtype=np.float64)
        cols = cols[np.argsort(cols[:, 0], kind="stable")]
        seq = cols[:, 0].astype(np.int64)
        t, x, y, alpha = cols[:, 1], cols[:, 2], cols[:, 3], cols[:, 4]
        n = len(seq)
        index = seq_time(seq, t)
        send(
            p(scene.BOARD_RECORD),
            index,
            any_columns(
                run=np.full(n, self.run_id or 0, dtype=np.int64),
                seq=seq,
                time_s=t,
                x=x,
                y=y,
                alpha_deg=alpha,
                telemetry=cols[:, 5].astype(np.int64),
            ),
        )
        xy = np.column_stack([x, y])
        # The robot where the board says it is, when it says so.
        self._log_pose(index, x, y, alpha)
        send(p(scene.BOARD_POSE), index, rr.Points2D.columns(positions=xy))
        # The measured path: one point per report; the layout shows them up to the cursor.
        send(p(scene.BOARD_PATH), index, rr.Points2D.columns(positions=xy))
        if self._distance is not None:
            send(p(scene.TRACKING), index, rr.Scalars.columns(scalars=self._distance(x, y)))
        self._last_pose = (float(x[-1]), float(y[-1]), float(alpha[-1]))

    def _log_count(self, rel: str, seq: npt.ArrayLike, values: npt.ArrayLike) -> None:
        """A counter series (acks, resends) with the run it counts (review adds runs up)."""
        n = len(np.atleast_1d(np.asarray(seq)))
        self.stream.send_columns(
            self.path(rel),
            seq_time(seq, np.full(n, self._last_time)),
            [
                *rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
                *any_columns(run=np.full(n, self.run_id or 0, dtype=np.int64)),
            ],
        )

    def _log_acks(self, acks: list[Ack]) -> None:
        seq = np.array([a.seq for a in acks], dtype=np.int64)
        top = int(seq.max())
        self._log_count(scene.ACKS, seq, seq + 1.0)
        if top > self._acked:
            lo = self.counts.advance_acked(top)
            self._log_executed(lo, top)

    # -- the counts (see Counters) ----------------------------------------------------
    @property
    def _acked(self) -> int:
        return self.counts.acked_top

    @property
    def steps_logged(self) -> int:
        """Steps logged so far (each once: resends are not counted again)."""
        return self.counts.steps_logged

    @property
    def missed(self) -> int:
        """Steps the board executed that were never heard on the wire (a monitor's gaps)."""
        return self.counts.missed

    @property
    def spilled(self) -> int:
        """Steps recorded without their scene (heard too far ahead of their acks)."""
        return self.counts.spilled

    @property
    def let_go(self) -> int:
        """Wire steps let go unread (the recorder behind by more than MAX_BACKLOG_BYTES)."""
        return self.counts.let_go

    @property
    def behind(self) -> int:
        """Executed steps recorded without their scene (the recorder behind by MAX_LAG)."""
        return self.counts.behind

    @property
    def acked(self) -> int:
        """Steps acknowledged so far (the highest cumulative ack + 1)."""
        return max(self._acked + 1, 0)

    @property
    def resent(self) -> int:
        """Steps sent again so far (seen twice on the wire, or counted by the planner)."""
        return self.counts.resent

    # -- life cycle --------------------------------------------------------------
    def close(self) -> None:
        """Send what is buffered, stop the live thread and flush the stream."""
        if self._closed:
            return
        self._closed = True
        self._ticker.stop()
        with self._ticker.exclusive():
            self._flush_live()
            window = self._plan
            if isinstance(window, PlanWindow) and not window.finished and not self._series_logged:
                self.log_planned_path(window.path())  # as far as it was pulled
            self._warn_behind(final=True)
            self._report_let_go([], final=True)
            self._check_gaps(final=True)
            self._record_unexecuted()
            if self.spilled:
                self._warn(
                    f"{self.spilled:,} step(s) recorded without their scene (heard more than "
                    f"{MAX_AHEAD:,} steps before their acks)"
                )
            self._flush_live()  # the warnings of the last gaps
        self.stream.flush(timeout_sec=10.0)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
