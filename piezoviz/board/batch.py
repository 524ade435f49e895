"""Executing a batch of steps of the current run, at once or step by step.

As fast as possible, a board executes a batch at once and advances a simulated bench time by
θ/ω or Δs/v per step; otherwise (or when it acknowledges every few steps) it paces the steps
in wall time, one at a time: between two steps it heartbeats, sends telemetry, takes what
arrives (:meth:`BatchExecution._look_ahead`: a Stop, a take-over or a lapsed lease ends the
batch at the next step boundary) and acknowledges when due.  A batch's progress is the
board's state (:class:`~piezoviz.board.reports.BoardReports`) as it goes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Final

from piezoviz.board.lease import Verdict
from piezoviz.board.physics import Pose, step_problem
from piezoviz.board.reports import BoardFaultError, BoardReports
from transports.messages import Message, Step, Steps, Stop, Sync
from transports.protocol import NO_RUN, RejectCode, StepKind

__all__ = ["PENDING_MAX", "BatchExecution"]

#: The most messages a paced batch's look-ahead holds for after the batch (beyond that they
#: wait in the transport's queue; a planner's window keeps far fewer in flight).
PENDING_MAX: Final = 65536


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


class BatchExecution(BoardReports):
    """A board's execution of one batch (see the module doc)."""

    def _next(self, timeout: float) -> Message | None:
        """The next message: one the look-ahead held (its planner was heard when it came:
        it does not renew the lease again, so a dead planner's queue cannot keep the
        board going), else one from the wire within ``timeout`` s."""
        self._replayed = bool(self._pending)
        return self._pending.popleft() if self._pending else self.transport.recv(timeout)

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
