"""What a board does with each message: the bench protocol, board side.

:class:`BoardCore` takes one received message at a time (:meth:`BoardCore.handle`)
and answers on its transport; :class:`~piezoviz.board.serve.VirtualBoard` adds
the loop and thread around it.  Per run (a 32-bit id, 0 meaning "no run"):

* A run begins with a ``Steps`` batch whose first step is a ``start``, or a
  ``Sync`` (which places the robot after step ``seq``), when no other run holds
  the board (:mod:`piezoviz.board.lease`): else ``busy``; a run the board has
  left is ``stale-run``; steps of a run it is not in are ``unknown-run``.
* Steps come in order: the next executed step is ``last + 1``; a step with
  ``seq <= last`` is a duplicate, acknowledged again and not executed (hence
  exactly-once under resends); a step beyond is a ``gap``; a step
  :func:`~piezoviz.board.physics.step_problem` finds wrong is refused.  A
  refusal changes nothing and ends the batch.
* After every batch the board sends ``Ack(run, last, pose)`` (also when nothing
  new was executed); with ``ack_every`` or, when paced, ``ack_interval_s``, it
  also acknowledges inside a batch.
* A ``Sync`` of the current run at or before ``last`` changes nothing and is
  re-acknowledged (the board's state is newer); otherwise it sets the run,
  ``last = seq`` and the pose.
* With a state file (:mod:`piezoviz.board.state`) the state is saved before
  every ack and, when paced, as each step begins.
* A ``Stop`` (of the current run, or of run 0) halts the board at the next step
  boundary: the step in progress completes, the run's queued steps are dropped,
  the board answers with an ack of its last executed step and reports
  ``stopped``; steps and plain syncs of the run are then refused ``stopped``,
  and only a ``Sync`` with ``resume`` continues it.  A paced board whose holder's
  planner has been silent for the lease in the middle of its queue stops alike.
* One run, one planner: a resume of a run whose planner the board has heard
  within the lease is refused ``held`` (the planner has gone silent, or stopped
  the run, by the time a resume may go on), unless it says ``take_over`` (which
  also cuts into a paced batch).  A resume taken stops the run first (whoever
  drove it hears ``stopped``, and its queue is dropped), says ``stopped``, then
  resumes it and acknowledges: the resuming planner's handshake.
* A run's plan fingerprint comes with its syncs and is kept (in the state file
  too, with the board's id); a sync of the run with another plan is refused
  ``other-plan`` and stops the run.
* Everything the board sends carries its id (random at its first start).
* A state file that cannot be saved is a fault (:class:`BoardFaultError`): the board
  acknowledges nothing it could not record, says ``fault`` in a last heartbeat
  and executes nothing more.

Speed: ``as_fast_as_possible`` executes at once and advances a simulated bench
time by θ/ω or Δs/v per step; otherwise the board paces the steps in wall time.
"""

from __future__ import annotations

import math
import random
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, NoReturn

from piezoviz.board.config import BoardConfig
from piezoviz.board.lease import Lease, Verdict
from piezoviz.board.physics import Drive, Pose, motion, sector_drive, step_problem, wrap_deg
from piezoviz.board.state import SavedState, StateFile, StateLock, read_state
from transports.base import Transport
from transports.messages import Ack, Heartbeat, Message, Reject, Step, Steps, Stop, Sync, Telemetry
from transports.protocol import ALL_SECTORS, NO_RUN, RejectCode, Role, Status, StepKind

__all__ = ["BoardCore", "BoardFaultError", "RunCounts"]

#: The most messages a paced batch's look-ahead holds for after the batch (beyond that they
#: wait in the transport's queue; a planner's window keeps far fewer in flight).
PENDING_MAX: Final = 65536


class BoardFaultError(Exception):
    """The board cannot go on (the reason in one line); it has reported ``fault``."""


_STATUS_OF_KIND: Final = {
    StepKind.START: Status.IDLE,
    StepKind.ROTATE: Status.ROTATING,
    StepKind.MOVE: Status.MOVING,
}


@dataclass(slots=True)
class RunCounts:
    """What a board did with one run's steps."""

    executed: int = 0
    duplicates: int = 0
    rejected: int = 0
    syncs: int = 0


@dataclass(slots=True)
class _Robot:
    """Where the robot is: after step ``last`` of the current run."""

    last: int = -1
    pose: Pose = field(default_factory=lambda: Pose(0.0, 0.0, 0.0))  # one tuple: seen whole
    time_s: float = 0.0
    done: tuple[int, int, int] = (StepKind.START, 0, 0)  # kind, actuator, direction of `last`


@dataclass(slots=True)
class _Batch:
    """One batch's execution, as it goes."""

    run: int
    last: int
    x: float
    y: float
    a: float
    t: float
    executed: int = 0
    duplicates: int = 0
    reject: tuple[int, RejectCode, str] | None = None
    halted: bool = False
    since_ack: int = 0
    done: tuple[int, int, int] = (StepKind.START, 0, 0)
    first: int = field(default=0)


class BoardCore:
    """The board's side of the protocol on one transport endpoint (see the module doc).

    ``record`` keeps the executed steps as ``(run, first_seq, last_seq)``
    segments in :attr:`executed_log`; ``clock`` (s, monotonic) times the lease;
    ``state_file`` keeps the state across a crash (``state_reset``: start afresh
    on a file that fails its check), locked for this board alone (``state_lock``: the
    file's :class:`~piezoviz.board.state.StateLock`, taken already by the caller).
    """

    def __init__(
        self,
        transport: Transport,
        config: BoardConfig | None = None,
        *,
        record: bool = False,
        state_file: str | Path | None = None,
        state_reset: bool = False,
        state_lock: StateLock | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.transport = transport
        self.config = config or BoardConfig()
        self._clock = clock
        c = self.config
        self._integrate = motion(
            c.actuators,
            c.angular_speed_dps,
            c.linear_speed_mm_s,
            slip=c.slip,
            noise=c.noise,
            noise_model=c.noise_model,
            rng=random.Random(c.seed) if c.imperfect else None,
        )
        self._lease = Lease(c.lease_s)
        if not c.as_fast_as_possible:
            transport.stops_first = True  # a Stop overtakes the queue of a paced board
        self._robot = _Robot()
        self._counts: dict[int, RunCounts] = {}
        #: Random at a board's first start, kept in its state file (0 is never an id).
        self.board_id = secrets.randbelow(0xFFFF_FFFF) + 1
        #: Random for each board object: tells apart two boards of one id (a state file
        #: copied or shared) on the wire (0 is never an instance).
        self.instance = secrets.randbelow(0xFFFF_FFFF) + 1
        self.plan = 0  # the current run's plan fingerprint (0: not known)
        self.state_file = None if state_file is None else Path(state_file)
        #: Why the board cannot go on (None: it can); see :class:`BoardFaultError`.
        self.fault: str | None = None
        self._state: StateFile | None = None
        if self.state_file is not None:
            self._open_state(self.state_file, reset=state_reset, lock=state_lock)
        self._stop = threading.Event()
        self._record = record
        self.executed_log: list[tuple[int, int, int]] = []
        #: Messages the board does not take (acks, telemetry of others): counted, dropped.
        self.ignored = 0
        self.acks_sent = 0
        self.telemetry_sent = 0
        self.heartbeats_sent = 0
        self.rejects_sent = 0
        #: Messages refused as ``busy``: another run tried to take the board while one held it.
        self.busy_refusals = 0
        #: Resumes refused as ``held``: they came while the run's planner drove it (within the
        #: lease); a resuming planner asks again until that planner has fallen silent.
        self.held_refusals = 0
        #: Messages of a stopped run refused ``stopped``: a planner's batches still on the way
        #: when its Stop arrived, or a planner that goes on without resuming.
        self.stopped_refusals = 0
        self.on_reject: Callable[[Reject], None] | None = None
        self._tel_due = False  # an idle telemetry is owed
        #: Messages taken off the wire while a paced batch ran, handled after it.
        self._pending: deque[Message] = deque()
        self._replayed = False  # the message being handled comes from _pending
        #: While set, a batch's ack is owed instead of sent (see VirtualBoard._serve).
        self._defer_ack = False
        self._ack_owed = False
        #: A Stop seen inside a batch: the batch ends at the next step boundary.
        self._halt: Stop | None = None
        self._halt_take_over = False  # ... for a take-over (and no Stop besides)
        #: When the paced step in progress ends (s, monotonic; 0: none is long).
        self._long_step_end = 0.0
        #: Steps and syncs of a run dropped from the queue by a Stop or a lapsed lease.
        self.dropped_on_stop = 0
        #: Why the board is stopping (a Stop, or the lease lapsing mid-queue).
        self.stop_reason = ""
        #: How often the board stopped, and why (the last ten).
        self.stopped_count = 0
        self.stops: list[str] = []
        self._last_tel = -math.inf
        self._last_hb = -math.inf
        self._last_ack = -math.inf

    # -- state, for readers (any thread) -------------------------------------------
    @property
    def pose(self) -> Pose:
        return self._robot.pose

    @property
    def run(self) -> int:
        return self._lease.run

    @property
    def holder(self) -> int:
        """The run that holds the board now (its lease is live), or :data:`NO_RUN`."""
        lease = self._lease
        return lease.run if lease.live(self._clock()) else NO_RUN

    @property
    def last_seq(self) -> int:
        """The last executed step of the current run (-1: none)."""
        return self._robot.last

    @property
    def bench_time_s(self) -> float:
        """Bench time (s): simulated when as fast as possible."""
        return self._robot.time_s

    @property
    def status(self) -> Status:
        """What the board does now: in fault, stopped, driving (inside a batch) or idle."""
        if self.fault is not None:
            return Status.FAULT
        if self._lease.stopped:
            return Status.STOPPED
        if self._lease.executing:
            return _STATUS_OF_KIND[StepKind(self._robot.done[0])]
        return Status.IDLE

    @property
    def counts(self) -> dict[int, RunCounts]:
        """Per run id: executed, duplicates, rejected, syncs."""
        return {
            run: RunCounts(c.executed, c.duplicates, c.rejected, c.syncs)
            for run, c in list(self._counts.items())
        }

    @property
    def drive(self) -> Drive:
        """The drive of the last executed step."""
        kind, actuator, direction = self._robot.done
        c = self.config
        return sector_drive(
            kind,
            actuator,
            direction,
            actuators=c.actuators,
            amplitude_v=c.amplitude_v,
            frequency_hz=c.frequency_hz,
        )

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def _next(self, timeout: float) -> Message | None:
        """The next message: one the look-ahead held (its planner was heard when it came:
        it does not renew the lease again, so a dead planner's queue cannot keep the
        board going), else one from the wire within ``timeout`` s."""
        self._replayed = bool(self._pending)
        return self._pending.popleft() if self._pending else self.transport.recv(timeout)

    # -- the protocol ----------------------------------------------------------------
    def handle(self, msg: Message) -> None:
        """Handle one received message (``Steps``/``Sync``; anything else is ignored)."""
        if isinstance(msg, Steps):
            self._on_steps(msg)
        elif isinstance(msg, Sync):
            self._on_sync(msg)
        elif isinstance(msg, Stop):
            self._on_stop(msg)
        else:
            self.ignored += 1

    def heartbeat(self, status: Status | None = None) -> None:
        """Announce the board: role, status (:attr:`status` unless given), run, last seq."""
        self._last_hb = time.monotonic()
        self.transport.send(
            Heartbeat(
                Role.BOARD,
                status or self.status,
                self._lease.run,
                self._robot.last,
                self.board_id,
                self.plan,
                self.instance,
            )
        )
        self.heartbeats_sent += 1

    def _on_sync(self, msg: Sync) -> None:
        """Place the robot after step ``seq`` of ``run`` (a fresh board joins a run so),
        or re-acknowledge a board that is further along."""
        if msg.run == NO_RUN:
            self._reject(msg.run, msg.seq, RejectCode.UNKNOWN_RUN, "run id 0 means no run")
            return
        if not all(map(math.isfinite, (msg.x, msg.y, msg.alpha_deg))) or msg.seq < -1:
            self._reject(
                msg.run, msg.seq, RejectCode.BAD_VALUE, "sync pose must be finite, seq >= -1"
            )
            return
        now = self._clock()
        verdict = self._lease.admit(msg.run, now, resume=msg.resume)
        if verdict is Verdict.CONTINUE and msg.plan and self.plan and msg.plan != self.plan:
            # Another plan for this run: refused, and the run stopped, so that no step
            # sent behind this sync moves the robot (only a resume of its plan goes on).
            already = self._lease.stopped
            self._lease.stop()  # before the refusal goes out: whoever hears it sees it stopped
            self._reject(
                msg.run,
                msg.seq,
                RejectCode.OTHER_PLAN,
                f"run {msg.run:#010x} is of plan {self.plan:016x}, not {msg.plan:016x}",
            )
            if not already:
                self.stop_reason = f"a sync of run {msg.run:#010x} with another plan"
                self._on_stop(Stop(msg.run))
            return
        if msg.resume and verdict is Verdict.CONTINUE and not self._resume_taken(msg, now):
            return
        if not self._admitted(verdict, msg.run, msg.seq, now):
            return
        if verdict is Verdict.BEGIN:
            self._begin(msg.run, now, last=msg.seq)
            if msg.resume:
                self.heartbeat(Status.STOPPED)  # the handshake of a resume (see _resume_taken)
        if msg.resume:
            self._lease.resume(now)
        if msg.plan and not self.plan:
            self.plan = msg.plan  # a run begun without a fingerprint takes the first one
        robot = self._robot
        if verdict is Verdict.BEGIN or msg.seq > robot.last:
            robot.last = msg.seq
            robot.pose = Pose(msg.x, msg.y, wrap_deg(msg.alpha_deg))
            robot.done = (StepKind.START, 0, 0)
        self._counts_of(msg.run).syncs += 1
        self._ack()
        self._after_batch()

    def _on_steps(self, msg: Steps) -> None:
        """Execute a batch of the current run (or begin a run with it), then acknowledge."""
        run, steps = msg.run, msg.steps
        lease = self._lease
        if not steps:  # end of run: the planner releases the board
            if run == lease.run and run != NO_RUN:
                lease.release()
            return
        first = steps[0]
        now = self._clock()
        verdict = lease.admit(run, now) if run != NO_RUN else Verdict.BEGIN
        if verdict is Verdict.BEGIN and (run == NO_RUN or first.kind != StepKind.START):
            self._reject(
                run,
                first.seq,
                RejectCode.UNKNOWN_RUN,
                f"not in run {run}: a run begins with a start step or a sync",
            )
            return
        if not self._admitted(verdict, run, first.seq, now):
            return
        if verdict is Verdict.BEGIN:
            self._begin(run, now, last=first.seq - 1)
        self._execute(run, steps)
        if self._halt is not None:
            self._on_stop(self._halt, quiet=self._halt_take_over)  # and says where
            return
        if self._defer_ack:
            self._ack_owed = True  # one (saved) ack for the batches queued behind this one
            return
        self._ack()
        self._after_batch()

    def _resume_taken(self, msg: Sync, now: float) -> bool:
        """A resume of the current run: refused ``held`` while its planner drives it (unless
        ``take_over``).  A resume taken stops the run first (the queue of whichever planner
        had it is dropped, and that planner, if alive, hears ``stopped`` and ends), and says
        ``stopped`` even when it was: the resuming planner takes the first ack after that
        heartbeat for its resume's, never an ack of the planner before it."""
        lease = self._lease
        if lease.driven(now) and not msg.take_over:
            silent = now - lease.heard_at
            self.held_refusals += 1
            self._reject(
                msg.run,
                msg.seq,
                RejectCode.HELD,
                f"run {msg.run:#010x} is driven by its planner right now (heard {silent:.2f} s "
                f"ago, lease {self.config.lease_s:g} s): stop that planner, or take the run over",
            )
            return False
        if lease.stopped:
            self.heartbeat(Status.STOPPED)
        else:
            how = "taken over by another planner" if msg.take_over else "resumed by a planner"
            self.stop_reason = f"run {msg.run:#010x} {how}"
            self._on_stop(Stop(msg.run), quiet=True)
        return True

    def _on_stop(self, msg: Stop, *, quiet: bool = False) -> None:
        """Halt: nothing more of the run's queue is executed; only an explicit resume
        continues it.  The answer: an ack of the last executed step, and the status
        ``stopped`` (a heartbeat and the idle telemetry); ``quiet`` (a resume's stop) without
        the ack: the resume's own ack follows (see :meth:`_resume_taken`)."""
        self._halt, self._halt_take_over = None, False
        lease = self._lease
        if msg.run not in (NO_RUN, lease.run):
            self.ignored += 1  # a Stop of a run this board is not in
            self.heartbeat()
            return
        if not self.stop_reason:
            self.stop_reason = f"a Stop of run {msg.run:#010x}" if msg.run else "a Stop"
        lease.stop()
        kept: deque[Message] = deque()
        for queued in self._pending:
            take_over = isinstance(queued, Sync) and queued.take_over
            if isinstance(queued, Steps | Sync) and queued.run == lease.run and not take_over:
                self.dropped_on_stop += 1
            else:
                kept.append(queued)
        self._pending = kept
        if not quiet:
            self._ack()  # saves the state (stopped) first
        self.heartbeat(Status.STOPPED)
        self._send_telemetry(idle=True)
        self.stopped_count += 1
        self.stops.append(f"at step {self._robot.last}: {self.stop_reason}")
        del self.stops[:-10]
        self.stop_reason = ""

    def _begin(self, run: int, now: float, *, last: int) -> None:
        """``run`` takes the board, its next step ``last + 1``."""
        self._lease.begin(run, now)
        self._robot.last = last
        self.plan = 0
        self._counts_of(run)

    def _admitted(self, verdict: Verdict, run: int, seq: int, now: float) -> bool:
        """Whether a message of ``run`` judged ``verdict`` at ``now`` may act; refuses it if
        not.  A message of the current run renews its lease."""
        lease = self._lease
        if verdict is Verdict.CONTINUE:
            if not self._replayed:  # a message held by the look-ahead was heard on arrival
                lease.heard(now)
            return True
        if verdict is Verdict.BEGIN:
            return True
        if verdict is Verdict.STALE:
            self._reject(run, seq, RejectCode.STALE_RUN, f"run {run} has been left for {lease.run}")
        elif verdict is Verdict.BUSY:
            self.busy_refusals += 1
            self._reject(
                run,
                seq,
                RejectCode.BUSY,
                f"bench {self.transport.bench} is busy: run {lease.run:#010x} is in progress",
            )
        else:
            self.stopped_refusals += 1
            self._reject(
                run, seq, RejectCode.STOPPED, f"run {run:#010x} was stopped: resume it to go on"
            )
        return False

    # -- executing a batch -----------------------------------------------------------
    def _execute(self, run: int, steps: list[Step]) -> None:
        """Execute ``steps`` of the current run in order (see the module doc)."""
        robot, cfg = self._robot, self.config
        x, y, a = robot.pose
        b = _Batch(run, robot.last, x, y, a, robot.time_s, done=robot.done, first=robot.last + 1)
        step_by_step = not cfg.as_fast_as_possible or bool(cfg.ack_every)
        self._lease.executing_batch(True)
        try:
            if step_by_step:
                self._execute_step_by_step(b, steps)
            else:
                self._execute_at_once(b, steps)
        except BoardFaultError:
            b.reject = None
            self._settle(b)  # what was executed before the fault counts, once
            raise
        finally:
            self._lease.executing_batch(False)
        self._settle(b)

    def _execute_at_once(self, b: _Batch, steps: list[Step]) -> None:
        """The hot path: the executable steps are found, then integrated in one go."""
        todo = self._executable(b, steps)
        b.x, b.y, b.a, b.t = self._integrate(todo, b.x, b.y, b.a, b.t)
        if todo:
            b.last, b.executed = todo[-1].seq, len(todo)
            last = todo[-1]
            b.done = (last.kind, last.actuator, last.direction)

    def _executable(self, b: _Batch, steps: list[Step]) -> list[Step]:
        """The steps of the batch the board executes, in order: duplicates (``seq <=
        last``) are skipped and counted; a gap or a step it cannot do ends the batch
        (:attr:`_Batch.reject`)."""
        c = self.config.actuators
        last = b.last
        todo: list[Step] = []
        for step in steps:
            seq = step.seq
            if seq <= last:
                b.duplicates += 1
                continue
            if seq != last + 1:
                b.reject = (seq, RejectCode.GAP, f"step {seq}: expected {last + 1}")
                break
            problem = step_problem(step, c)
            if problem is not None:
                b.reject = (seq, *problem)
                break
            todo.append(step)
            last = seq
        return todo

    def _execute_step_by_step(self, b: _Batch, steps: list[Step]) -> None:
        """Paced or acknowledging inside the batch: each step is published (and saved) as
        it begins, then the board waits for its end."""
        wall0, bench0 = time.monotonic(), b.t
        todo = self._executable(b, steps)
        reject, b.reject = b.reject, None  # sent after the steps before it, if none halts
        paced = not self.config.as_fast_as_possible
        for step in todo:
            began = b.t
            before = (b.x, b.y, b.a, b.t, b.last, b.done)
            b.x, b.y, b.a, b.t = self._integrate((step,), b.x, b.y, b.a, b.t)
            b.last = step.seq
            b.done = (step.kind, step.actuator, step.direction)
            self._publish(b)
            if paced and self._state is not None:
                try:
                    self._save_state()  # a paced step is recorded as it begins
                except OSError as exc:  # ... else it does not begin
                    b.x, b.y, b.a, b.t, b.last, b.done = before
                    self._publish(b)
                    self._fault(exc)
            b.executed += 1
            b.since_ack += 1
            due = wall0 + (b.t - bench0)
            if paced and b.t - began >= self.config.telemetry_interval_s:
                self._long_step_end = due  # a long step: every telemetry until then says its end
                self._send_telemetry(idle=False)
            try:
                if self._between_steps(b, due):
                    return  # halted: the rest of the batch is dropped, and its refusal with it
            finally:
                self._long_step_end = 0.0
        b.reject = reject

    def _between_steps(self, b: _Batch, due: float) -> bool:
        """Inside a batch: pace until wall time ``due`` (the end of the step in progress)
        while heartbeats, telemetry and the look-ahead go on, acknowledge when due.  True
        if the batch must end at this boundary: a Stop came, the holder's planner has
        been silent for the lease, or the board is shutting down."""
        cfg = self.config
        ack = bool(cfg.ack_every) and b.since_ack >= cfg.ack_every
        if not cfg.as_fast_as_possible:
            self._pace_until(due)
            ack = ack or time.monotonic() - self._last_ack >= cfg.ack_interval_s
        if ack:
            self._ack()
            b.since_ack = 0
        if self._halt is None and self._lease.lapsed(self._clock()):
            self._halt = Stop(b.run)
            silent = self._clock() - self._lease.heard_at
            self.stop_reason = (
                f"the lease of run {b.run:#010x} lapsed (no word from its planner for "
                f"{silent:.2f} s)"
            )
        return self._halt is not None or self._stop.is_set()

    def _pace_until(self, due: float) -> None:
        """Wait until wall time ``due``, never longer than a heartbeat interval without a
        heartbeat, telemetry and a look at what arrived."""
        cfg = self.config
        slice_s = min(cfg.heartbeat_interval_s, max(cfg.telemetry_interval_s, 0.05))
        while True:
            left = due - time.monotonic()
            if left > 0.0:
                self._stop.wait(min(left, slice_s))
            self._look_ahead()
            now = time.monotonic()
            if now - self._last_tel >= cfg.telemetry_interval_s:
                self._send_telemetry(idle=False)
            if now - self._last_hb >= cfg.heartbeat_interval_s:
                self.heartbeat()
            if now >= due or self._stop.is_set():
                return

    def _look_ahead(self) -> None:
        """Inside a paced batch: take what has arrived.  The current run's planner is alive
        (its lease is renewed); another run's attempt is refused at once (``busy`` or
        ``stale-run``), not after this run's backlog; the rest waits for the batch's end."""
        lease = self._lease
        while len(self._pending) < PENDING_MAX and (msg := self.transport.recv(0.0)) is not None:
            if isinstance(msg, Stop):
                if msg.run in (NO_RUN, lease.run):
                    self._halt_take_over = False  # a Stop besides: answered as a Stop
                    self._halt_at_boundary(msg)
                    continue
            elif (
                isinstance(msg, Sync)
                and msg.resume
                and not msg.take_over
                and msg.run == lease.run
                and lease.driven(self._clock())
            ):
                self.handle(msg)  # refused `held` at once, not after the queue of its holder
                continue
            elif isinstance(msg, Sync) and msg.take_over and msg.run == lease.run:
                # A take-over cuts in: the queue of the planner it takes the run from is dropped
                # at the next boundary, then the take-over resumes the run (kept by the stop).
                self.stop_reason = f"run {msg.run:#010x} taken over by another planner"
                self._halt_take_over = self._halt is None
                self._halt_at_boundary(Stop(msg.run))
            elif isinstance(msg, Steps | Sync) and msg.run not in (lease.run, NO_RUN):
                verdict = lease.admit(msg.run, self._clock())
                if verdict in (Verdict.BUSY, Verdict.STALE):
                    self.handle(msg)  # a refusal: changes nothing
                    continue
            elif (
                isinstance(msg, Steps | Sync)
                and msg.run == lease.run
                and not (isinstance(msg, Sync) and msg.resume)  # another planner's, perhaps
            ):
                lease.heard(self._clock())
            self._pending.append(msg)

    def _halt_at_boundary(self, stop: Stop) -> None:
        """Inside a paced batch: stop at the next step boundary, saying at once how long the
        step in progress has left (when it is long)."""
        if self._halt is None and self._long_step_end:
            self._send_telemetry(idle=False)
        self._halt = stop

    def _publish(self, b: _Batch) -> None:
        """Make the batch's progress the board's state (what readers and acks see)."""
        robot = self._robot
        robot.last, robot.pose, robot.time_s = b.last, Pose(b.x, b.y, b.a), b.t
        robot.done = b.done

    def _settle(self, b: _Batch) -> None:
        """The batch is over: its state stands, its counts add up, its refusal is sent."""
        self._publish(b)
        counts = self._counts[b.run]
        counts.executed += b.executed
        counts.duplicates += b.duplicates
        if b.executed and self._record:
            self.executed_log.append((b.run, b.first, b.last))
        if b.reject is not None:
            self._reject(b.run, *b.reject)

    # -- answers ------------------------------------------------------------------------
    def _counts_of(self, run: int) -> RunCounts:
        counts = self._counts.get(run)
        if counts is None:
            counts = self._counts[run] = RunCounts()
        return counts

    def _reject(self, run: int, seq: int, code: RejectCode, detail: str) -> None:
        if run in self._counts:
            self._counts[run].rejected += 1
        reject = Reject(run, seq, code, detail, self.board_id)
        self.transport.send(reject)
        self.rejects_sent += 1
        if self.on_reject is not None:
            self.on_reject(reject)

    def _ack(self) -> None:
        self._ack_owed = False
        robot = self._robot
        if self._state is not None:
            self._keep_state()  # before the ack: what is acknowledged survives a crash
        self.transport.send(Ack(self._lease.run, robot.last, *robot.pose, self.board_id))
        self.acks_sent += 1
        self._last_ack = time.monotonic()

    def _after_batch(self) -> None:
        if time.monotonic() - self._last_tel >= self.config.telemetry_interval_s:
            self._send_telemetry(idle=False)
        self._tel_due = True  # the idle state follows once the board is quiet

    def _send_telemetry(self, *, idle: bool) -> None:
        """What the board drives (``idle``: its idle state); inside a long paced step, with
        the seconds until the step ends (``eta_s``), so that whoever waits for it (a planner
        for its ack, ``piezoviz stop`` for the stop) knows how long."""
        robot, c = self._robot, self.config
        eta_s = 0.0 if idle or not self._long_step_end else self._long_step_end - time.monotonic()
        kind, actuator, _ = robot.done
        if idle:
            sector, voltages = 0, [0.0] * c.actuators
            status = Status.STOPPED if self._lease.stopped else Status.IDLE
            self._tel_due = False
        else:
            status = _STATUS_OF_KIND[StepKind(kind)]
            sector = (
                ALL_SECTORS
                if kind == StepKind.ROTATE
                else (actuator if kind == StepKind.MOVE else 0)
            )
            voltages = list(self.drive.amplitudes)
        self._last_tel = time.monotonic()
        self.transport.send(
            Telemetry(
                self._lease.run,
                robot.last,
                robot.time_s,
                *robot.pose,
                sector,
                voltages,
                status,
                max(eta_s, 0.0),
                self.board_id,
            )
        )
        self.telemetry_sent += 1

    # -- the state file -------------------------------------------------------------------
    def _open_state(self, path: Path, *, reset: bool, lock: StateLock | None) -> None:
        """Continue from ``path`` if it holds a state; keep it up to date from now on.
        The file is locked before it is read: no other board reads or writes it meanwhile."""
        self._state = StateFile(path, lock)
        try:
            saved = read_state(path, reset=reset)
        except BaseException:
            self.close_state()
            raise
        if saved is None:
            self._save_state()  # a fresh board's id is kept from its first start
            return
        robot = self._robot
        self.board_id, self.plan = saved.board_id, saved.plan
        robot.last, robot.pose, robot.time_s = (
            saved.last,
            Pose(saved.x, saved.y, saved.alpha),
            saved.time_s,
        )
        if saved.run != NO_RUN:
            self._lease.restore(saved.run, self._clock(), stopped=saved.stopped)
            self._counts[saved.run] = RunCounts()

    def _save_state(self) -> None:
        assert self._state is not None
        robot, lease = self._robot, self._lease
        self._state.save(
            SavedState(
                lease.run, robot.last, *robot.pose, robot.time_s, self.board_id, self.plan,
                lease.stopped,
            )
        )  # fmt: skip

    def _keep_state(self) -> None:
        """Save the state while serving; a save that fails is a fault (:meth:`_fault`)."""
        try:
            self._save_state()
        except OSError as exc:
            self._fault(exc)

    def _fault(self, exc: OSError) -> NoReturn:
        """The state file could not be saved: say ``fault`` and raise :class:`BoardFaultError`."""
        why = exc.strerror or str(exc)
        self.fault = f"cannot save the board state file {self.state_file}: {why}"
        self.heartbeat()  # status fault: the planner stops at once
        raise BoardFaultError(self.fault) from exc

    def close_state(self) -> None:
        """Close the state file (the board keeps working without it)."""
        state, self._state = self._state, None
        if state is not None:
            state.close()
