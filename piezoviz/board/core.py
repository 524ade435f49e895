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

A board's state and answers are :class:`~piezoviz.board.reports.BoardReports`; how it
executes a batch, at once or paced step by step, :mod:`piezoviz.board.batch`.
"""

from __future__ import annotations

import math
from collections import deque

from piezoviz.board.batch import BatchExecution
from piezoviz.board.lease import Verdict
from piezoviz.board.physics import Pose, wrap_deg
from transports.messages import Message, Steps, Stop, Sync
from transports.protocol import NO_RUN, RejectCode, Status, StepKind

__all__ = ["BoardCore"]


class BoardCore(BatchExecution):
    """The board's side of the protocol on one transport endpoint (see the module doc);
    its arguments are :class:`~piezoviz.board.reports.BoardReports`'."""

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
