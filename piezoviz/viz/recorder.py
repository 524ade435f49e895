"""Log a bench's live run to rerun: the board's messages, sent as columns in micro-batches.

A :class:`Recorder` writes one bench (one run, or one bench of a monitor)
under an entity prefix of a rerun recording stream::

    world/curve              the target curve (static line strip)
    world/plan/path          the plan's straight moves, chords of the curve (static)
    world/plan/points        the planned centres, one per start/move
    world/board/path         the poses the board reports (acks, telemetry), one point each
    world/robot              the robot (2D transform: (x, y), rotation α): planned, or measured
    world/robot/{ring,cylinders}   its body, static in its own frame
    world/robot/axes         each actuator's axis, the driven one lit, the others dimmed; then
                             the driven axis on a move, on a turn the turn direction
    metrics/theta_deg        θ of each turn (°, + ccw / − cw)
    metrics/alpha_deg        α, actuator 1's heading (°)
    metrics/error            planned deflection ε of each move (curve units)
    metrics/tracking_error   distance of the board's pose from the curve (curve units)
    metrics/voltage          amplitude driven on each sector (V), one series per sector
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

A plan is already columnar, so :meth:`Recorder.log_plan` sends it with ``send_columns`` in
blocks (a recorder is a :class:`~piezoviz.viz.planlog.PlanLog`).  Live messages
(:meth:`Recorder.observe`, the bench's observer) are buffered and sent as columns by a
background thread every ``interval`` seconds (:data:`LIVE_INTERVAL` when a viewer watches: a
chunk budget, so that the viewer keeps up whatever the step rate).  Nothing is kept per step
once it is executed and sent (a monitor keeps the wire's steps until the board executes them,
at most :data:`~piezoviz.viz.wiretracker.MAX_AHEAD`); but rerun's file sink keeps an index entry per
chunk until it writes the footer, so a recording that only goes to a file batches every
:data:`FILE_INTERVAL` instead (:func:`live_interval`; a monitor every
:data:`MONITOR_FILE_INTERVAL`, or as soon as :data:`BATCH_ROWS` steps wait), which keeps the
memory of a long run flat.  A recorder that falls behind drops rather than holds: see
:data:`MAX_BACKLOG_BYTES` and :data:`MAX_LAG`.  A viewer that no file records is sent only
what its views draw: the robot (its pose and arrows) at a display's rate, :data:`SCENE_RATE`
(:func:`live_scene_rate`), the series at every step, the event log's notes and warnings;
not the records (``data/...``, which review reads from a file) nor a line per step.  A file
gets every step of all.

The recorder logs; its helpers each do one job: :mod:`piezoviz.viz.planlog` (a plan's steps,
columnar), :mod:`piezoviz.viz.wiretracker` (a monitor's rebuilding of a run from the wire:
the steps heard, resends, gaps, the plan planned again),
:mod:`piezoviz.viz.static` (the static scene), :mod:`piezoviz.viz.columns` (conversions to
columns), :mod:`piezoviz.viz.batcher` (what waits for the next batch, and the batching
thread), :mod:`piezoviz.viz.counters` (its counts under one lock, and the resend rule) and
:mod:`piezoviz.viz.planwindow` (a plan held a few blocks at a time).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Final, TypedDict, Unpack

import numpy as np
import numpy.typing as npt
import rerun as rr

from piezoviz.viz import scene
from piezoviz.viz import static as static_scene
from piezoviz.viz.batcher import LiveBuffer, Pacer, Ticker
from piezoviz.viz.columns import (
    STEP_FIELDS,
    any_columns,
    seq_time,
    step_rows,
)
from piezoviz.viz.counters import CountOf
from piezoviz.viz.planlog import BLOCK_ROWS, PlanLog, SceneOptions, StepArrows
from piezoviz.viz.planwindow import PlanWindow
from piezoviz.viz.scene import FloatArray
from piezoviz.viz.wiretracker import WireTracker
from planner.curves import Curve
from planner.events import Plan, StepKind
from transports.messages import Ack, Heartbeat, Message, Reject, Steps, Telemetry
from transports.protocol import Role, Status

#: Seconds between two live batches when a viewer watches.  A viewer pays per chunk, in
#: ingestion and in what its frames redraw, and every batch is one chunk per entity: a
#: chunk budget, not a latency budget, so that the chunks a second stay few whatever the
#: step rate.  rerun's viewer ingests messages for a few milliseconds a frame only, and a
#: frame in software rendering takes about a second: chunks sent faster than it takes them
#: pile up, and the view falls further behind the longer a run goes.
LIVE_INTERVAL: Final = 1.0
#: Chunks a second a viewer that no file records is sent at most: its batch period is
#: :data:`ALONE_ENTITIES` / this (:func:`live_interval`), not shorter than
#: :data:`LIVE_INTERVAL`.  The viewer takes messages off its queue for 10 ms of a frame, a
#: few chunks of a batch's size, and a frame in software rendering takes over a second: a
#: budget of chunks a second it keeps up with at such frames, with room for the frames a
#: busy machine slows down (more chunks than it takes, and the view falls further behind
#: the longer a run goes; a longer period, and what it shows is older by that much).
VIEWER_CHUNKS_PER_S: Final = 8.0
#: Entities a live batch sends a viewer that no file records: θ, α, the planned points
#: with ε, the robot with its arrows, the measured path with the tracking error, the
#: voltages, the acks and the path ahead (the event log only with a note).
ALONE_ENTITIES: Final = 8
#: Seconds between two live batches when only a file records.  rerun's file sink keeps
#: an index entry for every chunk it writes until the footer, and every batch is one
#: chunk per entity: the batch period, not the step rate, sets how fast a recording's
#: memory grows.  (A kill loses at most one period more.)
FILE_INTERVAL: Final = 0.25
#: Rows of each chunk of the plan's own series (``plan/``) a run's file alone gets: a
#: planner's block whole (``planner.plan.BLOCK``), not cut in blocks of
#: :data:`~piezoviz.viz.planlog.BLOCK_ROWS`.  rerun's file sink keeps an index entry for every
#: chunk, and its buffers grow with their count: a long run's memory grows with its chunks,
#: not its rows.  A series is 16 bytes a row (its value and its step): such a chunk is 1 MiB,
#: cut from the plan's block, which is held anyway.  (An executed step's block is many
#: entities' arrays, the robot's arrows among them: larger, it costs every run's memory.)
FILE_SERIES_ROWS: Final = 65_536
#: A monitor's batch period when only a file records.  It hears another process's run at
#: the board's rate, so its batches are also cut by size (:data:`BATCH_ROWS`): a fast run
#: is logged in batches of :data:`BATCH_ROWS` steps (what a batch holds stays small, and a
#: run's first batch is not late), a slow one every period (few chunks: rerun keeps a
#: little for each).  A shorter period grows the monitor's memory faster, and lets steps
#: go on a fast run (``benchmarks/soak.py`` measures both).
MONITOR_FILE_INTERVAL: Final = 0.5
#: Steps heard (on the wire, or acknowledged) that start a monitor's batch before it is
#: due (a recorder's ``batch_rows``; a run's recorder batches by its period only).
BATCH_ROWS: Final = 16_384
#: Poses of the robot a second a live view draws at most when no file records (a display's
#: rate: a viewer draws the pose at its cursor, and the rows between two frames are never
#: seen live).  Every step stays in the series and the records.
SCENE_RATE: Final = 30.0
#: Acks of one live batch drawn at most (the measured path, tracking error).
MAX_REPORTS: Final = 256
#: Points of the polyline that stands for the curve (tracking error within its sag).
CURVE_SAMPLES: Final = 10_000
#: Points of the path ahead drawn at most (thinned evenly beyond that).
AHEAD_POINTS: Final = 512
#: Rows of each of the plan's own series (``plan/``: θ, α, ε ahead) a viewer alone is sent
#: at most in one chunk (evenly picked): a preview at a display's resolution, of a whole
#: plan at once, or of each block of :data:`~piezoviz.viz.planlog.BLOCK_ROWS` planned steps
#: of a plan pulled block by block (a monitor's).  A plan's whole series is thousands of
#: rows per block, sent as a bench appears, in chunks a viewer takes in slowly (each a
#: frame or more in software): with several benches they held back the live batches for
#: tens of seconds.  Every executed step's θ, α and ε is in the series under ``metrics/``.
PLAN_PREVIEW_ROWS: Final = 512
#: Bytes of wire steps heard and not yet taken by the live thread (72 a step) a recorder
#: holds at most: a recorder that falls further behind lets the oldest go, a recorded gap
#: (a warning, and the executed steps never heard are counted as missed).
MAX_BACKLOG_BYTES: Final = 4 * 2**20
#: Executed steps a recorder with the plan draws at most in one batch: a recorder further
#: behind puts the oldest in the step record only, without their scene (a warning).
MAX_LAG: Final = 65_536


def _of_run(msg: Message) -> bool:
    """Whether ``msg`` names the run it is of: a step, an ack, telemetry, or the heartbeat
    of a board at work (an idle board's names its last run, perhaps not this one)."""
    if isinstance(msg, Heartbeat):
        return msg.role == Role.BOARD and msg.status in (Status.MOVING, Status.ROTATING)
    return isinstance(msg, (Steps, Ack, Telemetry))


def live_interval(viewer: bool, *, monitor: bool = False, file: bool = True) -> float:
    """Seconds between live batches: for a ``viewer``, a chunk budget it keeps up with
    (:data:`LIVE_INTERVAL`; without a ``file``, from :data:`VIEWER_CHUNKS_PER_S`); for a file
    only, :data:`FILE_INTERVAL` (rerun's file sink keeps an index entry per chunk: few, large
    chunks keep memory flat, and a kill loses at most one period), longer for a ``monitor``,
    whose batches are also cut by size (:data:`MONITOR_FILE_INTERVAL`)."""
    if viewer:
        alone = ALONE_ENTITIES / VIEWER_CHUNKS_PER_S
        return LIVE_INTERVAL if file else max(LIVE_INTERVAL, alone)
    return MONITOR_FILE_INTERVAL if monitor else FILE_INTERVAL


def viewer_pacer(name: str) -> Pacer:
    """The pacer the recorders one viewer shows share (a monitor's benches, a demo's
    scenarios): :data:`VIEWER_CHUNKS_PER_S` between them all, a lone one's batch every
    :func:`live_interval` at most (the viewer takes in so many chunks a second however many
    benches send them: sent more, it falls further behind the longer they run)."""
    return Pacer(VIEWER_CHUNKS_PER_S, live_interval(True, file=False), name=name)


def live_scene_rate(viewer: bool, *, file: bool) -> float | None:
    """Poses of the robot a second a live batch draws at most: :data:`SCENE_RATE` for a
    ``viewer`` that no ``file`` records, else None (every step: a file keeps everything)."""
    return SCENE_RATE if viewer and not file else None


class RecorderOptions(TypedDict, total=False):
    """How a recorder of a plan logs (:meth:`Recorder.for_plan`, :meth:`Recorder.for_run`):
    its entity prefix, the nominal speeds of a plan without the board's times, its batch
    period, its warnings' callback, the rate of its live scene, the pacer its batches
    share and the rows of a chunk of the plan's series (see :class:`Recorder`)."""

    prefix: str
    speed: float
    turn_rate: float
    interval: float
    on_warning: Callable[[str], None] | None
    scene_rate: float | None
    pacer: Pacer | None
    series_rows: int


class Recorder(PlanLog):
    """Logs the live messages of one bench to a rerun stream, on top of its plan.

    ``prefix`` puts every entity under ``<prefix>/`` (``""``: at the root),
    so that several runs or benches share one recording.  ``curve_xy`` is a
    dense polyline of the target curve (``Curve.sample()``): it is drawn, and
    it gives the tracking error.  Use as a context manager, or call
    :meth:`close`, which sends what is still buffered and stops the thread.
    ``on_warning`` is called with every warning of data lost on the way (a
    gap in the wire's steps, steps let go), which also goes to the event log.
    ``scene_rate``: a viewer alone watches (:func:`live_scene_rate`): the robot drawn at most
    that many times a second of batches (its last pose of each batch always), and neither the
    records nor a line per step sent (:attr:`records`); None: everything, at every step and
    report (a file records).
    ``pacer``: the batches go out through it, in turn with those of the other recorders a
    viewer shows (one budget of chunks a second for them all, :func:`viewer_pacer`), not
    every ``interval`` by a thread of this recorder's own.
    ``series_rows``: rows of a chunk of the plan's own series that a recorder that records
    (:attr:`records`) sends at most (:data:`FILE_SERIES_ROWS` for a run's file alone).
    """

    def __init__(
        self,
        stream: rr.RecordingStream,
        *,
        interval: float = LIVE_INTERVAL,
        on_warning: Callable[[str], None] | None = None,
        batch_rows: int | None = None,
        scene_rate: float | None = None,
        pacer: Pacer | None = None,
        series_rows: int = BLOCK_ROWS,
        **scene_options: Unpack[SceneOptions],
    ) -> None:
        super().__init__(stream, **scene_options)
        self._pacer = pacer
        #: Rows of a chunk of the plan's own series, when recording (see the class).
        self.series_rows = series_rows
        #: Called with each warning about lost data (gaps) besides the event log.
        self.on_warning = on_warning
        #: Steps waiting that start a batch before it is due (None: none do).
        self.batch_rows = batch_rows
        self.interval = interval
        #: Poses of the robot drawn at most in a batch (None: every one).
        self.poses_per_batch = (
            None if scene_rate is None else max(2, int(np.ceil(scene_rate * interval)))
        )
        # A viewer alone (a scene rate) is sent what its views draw only: no file records.
        self.records = scene_rate is None
        #: A viewer alone: the steps of this batch whose arrows are drawn at the reports
        #: (seq, kind, sector, direction), the last of the batch before kept.
        self._step_arrows: list[StepArrows] = []
        if not self.records:
            static_scene.log_merged_styles(self.stream, self.path, self._shape, self.actuators)
        self._plan: Plan | PlanWindow | None = None
        #: What is heard and not yet sent; its lock also guards the run id and the notes.
        self._live = LiveBuffer(MAX_BACKLOG_BYTES)
        self._lock = self._live.lock
        #: The batching thread (started by :meth:`start_live`).
        self._ticker = Ticker(
            self._flush_live, interval, name=f"piezoviz-recorder-{self.prefix or 'root'}"
        )
        #: The wire's steps: those ahead of execution, gaps, the losses to warn of.
        self.wire = WireTracker(self)
        self._ahead_dirty = False  # the path ahead is to be drawn again
        self._board_time = False  # a telemetry gave the board's own time
        self._catch_up = -1  # executed before this recorder took over: to log (take_over)
        self._blocks_pulled = 0  # of a PlanWindow
        self._series_logged = False  # the plan's series and path are logged (log_plan_series)
        self._last_pose: tuple[float, float, float] | None = None
        self._closed = False
        #: Whether a paced batch has logged steps yet (:meth:`_paced_batch`).
        self._steps_paced = False

    @classmethod
    def for_plan(
        cls,
        stream: rr.RecordingStream,
        plan: Plan,
        *,
        curve: Curve | None = None,
        transport: str = "none",
        **options: Unpack[RecorderOptions],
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
            transport=transport,
            **options,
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
        transport: str = "none",
        batch_rows: int | None = None,
        **options: Unpack[RecorderOptions],
    ) -> Recorder:
        """:meth:`for_plan` from what a plan says of itself (its ``meta``, its length, c,
        the robot's centres ``points``), for a plan not held whole (a :class:`PlanWindow`)."""
        meta = dict(meta)
        curve_xy = curve.sample(CURVE_SAMPLES) if curve is not None else points
        recorder = cls(
            stream,
            actuators=actuators,
            curve_xy=curve_xy,
            ds=float(meta.get("ds", 1.0)),
            batch_rows=batch_rows,
            **options,
        )
        if len(points[0]):  # else it is drawn as the plan is pulled
            recorder.log_planned_path(points)
        recorder.log_plan_properties(
            meta, events=events, first_alpha_deg=first_alpha_deg, transport=transport
        )
        return recorder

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
        for start in range(0, len(block), self.series_rows):
            part = block.slice(start, start + self.series_rows)
            self._log_plan_series(part.seq, part, self._plan_rows)

    @property
    def _plan_rows(self) -> int | None:
        """Rows of each plan series a block sends: a viewer alone's preview, or all."""
        return None if self.records else PLAN_PREVIEW_ROWS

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
        elif plan is not None and len(plan) and not self.records:  # one preview chunk each
            self._log_plan_series(np.arange(len(plan), dtype=np.int64), plan, PLAN_PREVIEW_ROWS)
            self._ahead_dirty = True
        elif plan is not None and len(plan):
            for start in range(0, len(plan), self.series_rows):
                stop = min(start + self.series_rows, len(plan))
                seq = np.arange(start, stop, dtype=np.int64)
                self._log_plan_series(seq, plan.slice(start, stop))
            self._ahead_dirty = True
        if self._pacer is not None:
            self._pacer.add(self._paced_batch)
        else:
            self._ticker.start()

    def _paced_batch(self) -> int:
        """A batch sent by the pacer: the chunks it is charged (none once closed).

        A viewer alone's first batch with steps also carries, once, what starts a run (its
        notes, the plan's first blocks): it is charged as a batch of the live entities
        (:data:`ALONE_ENTITIES`), so that the next one comes a period later, not the extra
        chunks' time later, while the run's first steps are all the view has."""
        with self._ticker.exclusive():
            if self._closed:
                return 0
            before, logged = self.chunks_sent, self.steps_logged
            self._flush_live()
            sent = self.chunks_sent - before
            if self.records or self._steps_paced or self.steps_logged == logged:
                return sent
            self._steps_paced = True
            return min(sent, ALONE_ENTITIES)

    def _on_block(self, block: Plan) -> None:
        """A block of a :class:`PlanWindow` pulled: its series, the planned path (after the
        first block, and whole after the last: a static strip is sent whole each time, and
        each costs the recording its size), and, at the end, whether it is the plan
        announced (:meth:`~piezoviz.viz.wiretracker.WireTracker.check_plan`)."""
        window = self._plan
        assert isinstance(window, PlanWindow)
        if not self._series_logged:
            self._log_block_series(block)
            self._blocks_pulled += 1
            if window.finished or self._blocks_pulled == 1:
                self.log_planned_path(window.path())
        self.wire.check_plan(window)

    def observe(self, msg: Message) -> None:
        """Take one bench message (the bench's observer callback); cheap, thread-safe."""
        rows = self.batch_rows
        with self._lock:
            if self.run_id is None and msg.run and _of_run(msg):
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
            elif isinstance(msg, Heartbeat):
                if msg.status == Status.FAULT:
                    self._live.add_text(
                        (self._now_step(), self._last_time, "ERROR", f"{msg.role} reports a fault")
                    )
                # The board's last executed step: what its acks say, when they were let go.
                if msg.role == Role.BOARD and msg.run == self.run_id and msg.seq >= 0:
                    self._live.add_executed(msg.seq)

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
            self.wire.forget()

    def take_over(self, previous: Recorder) -> None:
        """Continue the run ``previous`` (closed) was recording: the run id, the steps it saw
        on the wire, the resends it counted, the board's time and pose.  The events it saw
        executed are logged again, from this recorder's plan, in the next batch (the last
        logged row wins); so the executed steps it counted as not recorded are recorded,
        and ``metrics/missed`` says this recorder's count at its last executed step."""
        with self._lock:
            self.run_id = previous.run_id
            self.counts.continue_from(previous.counts)
            self._last_time, self._board_time = previous._last_time, previous._board_time
            self._last_pose = previous._last_pose
            self._catch_up = previous._acked
        if previous.missed:  # counted before the plan came: the plan records them now
            self._log_count(scene.MISSED, [previous._acked], [float(self.missed)])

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
            self.wire.report_let_go(let_go)
        if steps:
            self.wire.take(steps)
        if telemetry:
            self._last_time = max(self._last_time, *(r.time_s for r in telemetry))
            self._board_time = True
            self._log_voltages(telemetry)
        if acks:
            self._log_acks(acks)
        if batch.executed > self._acked:  # a heartbeat: executed beyond the acks heard
            self._log_count(scene.ACKS, [batch.executed], [batch.executed + 1.0])
            lo = self.counts.advance_acked(batch.executed)
            self._log_executed(lo, batch.executed)
        self._log_reports(acks, telemetry)
        if self.wire.pending:
            self.wire.check_gaps()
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
            self.send_columns(
                self.path(scene.EVENTS),
                seq_time(seq_t, t_t),
                rr.TextLog.columns(text=list(lines), level=list(levels)),
            )

    def _log_resent_steps(self, again: npt.NDArray[np.int64]) -> None:
        """A record per step sent again, at the step being executed (a resend is of steps
        ahead: the timeline a viewer follows stays at now); its seq is the step's."""
        if not self.records:
            return
        self.send_columns(
            self.path(scene.RESENDS_RECORD),
            seq_time(np.full(len(again), self._now_step()), np.full(len(again), self._last_time)),
            any_columns(run=np.full(len(again), self.run_id or 0, dtype=np.int64), seq=again),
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
            # A recorder cut by size logs its batch in one block, and so does a viewer's alone
            # (its budget is in chunks); a run's file, in plan blocks (bounded temporaries).
            block = self.batch_rows or (BLOCK_ROWS if self.records else MAX_LAG)
            for start in range(lo, hi, block):
                stop = min(start + block, hi)
                cut = min(max(scened, start), stop)
                rows = self._plan.slice(start, stop)
                if cut > start:
                    self.wire.log_behind(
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
        self.wire.executed(lo, top)
        self._ahead_dirty = True

    def _steps_drawn(self, steps: StepArrows) -> None:
        self._step_arrows.append(steps)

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
            keep = kind != StepKind.ROTATE
            x, y = x[keep], y[keep]
        else:
            x, y = self.wire.ahead_path()
        if len(x) and self._last_pose is not None:
            x = np.concatenate([[self._last_pose[0]], x])
            y = np.concatenate([[self._last_pose[1]], y])
        pick = scene.thin(len(x), AHEAD_POINTS)
        strips = [np.column_stack([x[pick], y[pick]])] if len(pick) > 1 else [np.empty((0, 2))]
        self.send_columns(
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
        # One entity of c series: one chunk a batch rather than one per sector.
        self.send_columns(
            self.path(scene.VOLTAGE),
            seq_time([r.seq for r in rows], [r.time_s for r in rows]),
            rr.Scalars.columns(scalars=volts),
        )

    def _log_reports(self, acks: list[Ack], telemetry: list[Telemetry]) -> None:
        """The board's own poses (acks and telemetry): measured path, pose, tracking error.

        At most :data:`MAX_REPORTS` acks of a batch are drawn (evenly spaced,
        the last always): a board acknowledging every step at 20,000 steps/s
        would otherwise cost more than the steps themselves; telemetry is
        always drawn.  (No report: the robot is drawn at the next.)
        """
        if not acks and not telemetry:
            self._keep_last_arrows()
            return
        send, p = self.send_columns, self.path
        if len(acks) > MAX_REPORTS:
            stride = -(-len(acks) // MAX_REPORTS)
            acks = acks[::-1][::stride][::-1]  # evenly spaced back from the last
        reports = [(a.seq, self._last_time, a.x, a.y, a.alpha_deg, 0.0) for a in acks]
        reports += [(r.seq, r.time_s, r.x, r.y, r.alpha_deg, 1.0) for r in telemetry]
        cols = np.array(reports, dtype=np.float64)
        cols = cols[np.argsort(cols[:, 0], kind="stable")]
        seq = cols[:, 0].astype(np.int64)
        t, x, y, alpha = cols[:, 1], cols[:, 2], cols[:, 3], cols[:, 4]
        n = len(seq)
        index = seq_time(seq, t)
        if self.records:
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
        # The robot where the board says it is, when it says so (a live view's at most
        # poses_per_batch of the batch's reports, the last always: the robot is where the
        # board last said).
        limit = self.poses_per_batch
        if limit is None:
            self._log_pose(index, x, y, alpha)
        else:
            drawn = scene.thin(n, limit)
            self._log_robot_at(seq[drawn], t[drawn], x[drawn], y[drawn], alpha[drawn])
        # The measured path: one point per report; the layout shows them up to the cursor.
        path = rr.Points2D.columns(positions=np.column_stack([x, y]))
        tracking = (
            rr.Scalars.columns(scalars=self._distance(x, y)) if self._distance is not None else []
        )
        if self.records:
            send(p(scene.BOARD_PATH), index, path)
            if tracking:
                send(p(scene.TRACKING), index, tracking)
        else:  # the rows coincide: one chunk (the layout finds the series on the path too)
            send(p(scene.BOARD_PATH), index, [*path, *tracking])
        self._last_pose = (float(x[-1]), float(y[-1]), float(alpha[-1]))

    def _keep_last_arrows(self) -> None:
        """Of the steps waiting to be drawn at a report, the latest only: what the next
        report shows (the others were drawn, or are older than it)."""
        if self._step_arrows:
            at, kind, sector, direction = self._step_arrows[-1]
            self._step_arrows = [(at[-1:], kind[-1:], sector[-1:], direction[-1:])]

    def _log_robot_at(
        self,
        seq: npt.NDArray[np.int64],
        t: FloatArray,
        x: FloatArray,
        y: FloatArray,
        alpha: FloatArray,
    ) -> None:
        """A viewer alone: the robot at reported poses, with the arrows of the step each report
        is of (the latest step logged at or before it), as one chunk: its pose and its arrows
        have the same rows."""
        steps = (
            self._step_arrows
            or [  # no step logged yet: the robot at rest
                (seq[:1], np.zeros(1, np.int8), np.zeros(1, np.int64), np.zeros(1, np.int8))
            ]
        )
        at, kind, sector, direction = (np.concatenate(c) for c in zip(*steps, strict=True))
        # In seq order, the last logged of a seq last (a step heard late is logged late).
        order = np.argsort(at, kind="stable")
        at, kind, sector, direction = at[order], kind[order], sector[order], direction[order]
        i = np.maximum(np.searchsorted(at, seq, side="right") - 1, 0)  # a report before any
        self._step_arrows = [(at, kind, sector, direction)]
        self._keep_last_arrows()
        origins, vectors, colors = self._shape.arrows(kind[i], sector[i], direction[i])
        self.send_columns(
            self.path(scene.ROBOT),
            seq_time(seq, t),
            [
                *rr.Transform3D.columns(
                    translation=np.column_stack([x, y, np.zeros(len(x))]).astype(np.float32),
                    quaternion=scene.z_quaternions(alpha),
                ),
                *rr.Arrows2D.columns(origins=origins, vectors=vectors, colors=colors).partition(
                    np.full(len(seq), self.actuators + 1)
                ),
            ],
        )

    def _log_count(self, rel: str, seq: npt.ArrayLike, values: npt.ArrayLike) -> None:
        """A counter series (acks, resends) with the run it counts (review adds runs up)."""
        n = len(np.atleast_1d(np.asarray(seq)))
        self.send_columns(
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

    #: The counts of :class:`~piezoviz.viz.counters.Counters`, by name.
    steps_logged = CountOf()
    missed = CountOf()
    spilled = CountOf()
    let_go = CountOf()
    behind = CountOf()
    resent = CountOf()

    @property
    def acked(self) -> int:
        """Steps acknowledged so far (the highest cumulative ack + 1)."""
        return max(self._acked + 1, 0)

    # -- life cycle --------------------------------------------------------------
    def close(self) -> None:
        """Send what is buffered, stop the live thread and flush the stream."""
        if self._closed:
            return
        self._closed = True
        if self._pacer is not None:
            self._pacer.remove(self._paced_batch)
        self._ticker.stop()
        with self._ticker.exclusive():
            self._flush_live()
            window = self._plan
            if isinstance(window, PlanWindow) and not window.finished and not self._series_logged:
                self.log_planned_path(window.path())  # as far as it was pulled
            self.wire.finish()
            self._flush_live()  # the warnings of the last gaps
        self.stream.flush(timeout_sec=10.0)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
