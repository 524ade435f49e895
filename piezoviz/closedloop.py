"""The closed loop on the bench: each step planned from the board's measured pose.

:func:`run_closed_loop` places the robot at the path's start, then repeats: take
the pose the board reports in its :class:`~transports.messages.Ack` of the last
step, plan the next step from it (:class:`planner.closedloop.ClosedLoop`: the
circle of radius Δs around the measured centre meets the path ahead, the turn
is the smallest from the measured α), send that step (a rotate if it turns,
then the move) as one ``Steps`` batch, and wait for its ack.  Slip and noise no
longer add up: each step's error is that step's own.

**Look-ahead** (``look_ahead`` = N ≥ 0): N further steps may be in flight while
the board executes; each is planned from the last measured pose carried
forward through the steps in flight as commanded (dead reckoning).  N = 0 (the
default) plans every step from a measurement; with N > 0 the correction of an
error comes N steps later, so the errors of N + 1 steps add up before it
(``benchmarks/bench_closedloop.py`` measures the effect) while N round trips
overlap.

Over any :class:`~transports.base.Transport`, with the exactly-once machinery
of the open loop in small: steps carry the run's sequence numbers, the board
acknowledges cumulatively and ignores duplicates, so a lost batch or ack is
sent again after ``ack_timeout`` (at most ``resend_limit`` times in a row).
The run is bound to the first board that answers it (:class:`~piezoviz.driver.BoardLink`,
as the open loop's): what another board on the bench says is counted (``foreign``)
and ignored, never taken for the robot's pose, until the bound board has been silent
for :data:`~piezoviz.driver.BOARD_SILENT_S` (a board restarted without its state file).

**What stops a run** (a :class:`~piezoviz.runresult.BenchError` with one line, a
:class:`~transports.messages.Stop` of the run sent to the board, nothing further): a measured centre
farther than Δs from the path (nothing to aim at: no wild move), a board that
is lost (its liveliness or heartbeats gone, or it no longer knows the run), a
board that refuses a step or is busy with another run, no ack after the
resends.  An interrupt (``KeyboardInterrupt``, SIGTERM in ``piezoviz run``)
stops the board the same way before it propagates.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final, NoReturn

import numpy as np
import numpy.typing as npt

from piezoviz.driver import LIVENESS_CHECK_S, START_QUIET_S, BoardLink
from piezoviz.flow import AckClock, FlowControl
from piezoviz.runresult import BenchError, RunResult, TooLongError, angle_diff_deg
from piezoviz.streaming import DEFAULT_FLOW, KEEPALIVE_S, new_run_id, too_long
from planner.closedloop import ClosedLoop, OffPathError
from planner.closedloop import Step as PlannedStep
from planner.errors import PlanError
from planner.events import (
    DIR_CCW,
    DIR_NONE,
    DIRECTIONS,
    KIND_MOVE,
    KIND_ROTATE,
    KIND_START,
    KINDS,
    Plan,
    StepEvent,
)
from transports.base import Transport, TransportError
from transports.messages import (
    Ack,
    Heartbeat,
    Message,
    Reject,
    Step,
    Steps,
    Sync,
    Telemetry,
)
from transports.protocol import RejectCode, Status

__all__ = ["DEFAULT_LOOK_AHEAD", "ClosedLoopResult", "run_closed_loop"]

DEFAULT_LOOK_AHEAD: Final = 0

FloatArray = npt.NDArray[np.float64]


@dataclass(slots=True)
class ClosedLoopResult(RunResult):
    """What a closed-loop run achieved, step by step.

    Per move ``i`` (arrays of one row per move): ``targets`` the re-planned
    centre (x, y) it aimed at; ``measured`` the pose (x, y, α) the board
    reported after it (NaN where no ack named that move); ``tracking_error``
    the distance of that measured centre from the path (mm); ``correction``
    the measured pose the step was planned from minus the pose the step before
    it targeted (dx, dy mm, dα °): what the loop corrected; ``epsilon`` the
    planned ε of its chord, from the measured centre it started from to its
    target (mm: the chord's largest distance from the path; ε does not travel on
    the wire, so a recording takes it from here).  ``planned`` is the
    open-loop plan of the same path, ``executed`` the events as sent.
    """

    look_ahead: int = 0
    planned: Plan | None = None
    executed: Plan | None = None
    targets: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    measured: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    tracking_error: FloatArray = field(default_factory=lambda: np.zeros(0))
    correction: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    epsilon: FloatArray = field(default_factory=lambda: np.zeros(0))
    planned_max_error: float = 0.0  # the open-loop plan's largest ε

    @property
    def max_tracking_error(self) -> float:
        err = self.tracking_error[np.isfinite(self.tracking_error)]
        return float(err.max()) if len(err) else math.nan

    @property
    def rms_tracking_error(self) -> float:
        err = self.tracking_error[np.isfinite(self.tracking_error)]
        top = float(np.abs(err).max()) if len(err) else math.nan
        if not top > 0:
            return top
        return top * float(np.sqrt(np.mean((err / top) ** 2)))  # scaled: 1e300² overflows

    def summary(self) -> str:
        replanned = float(self.epsilon.max()) if len(self.epsilon) else 0.0
        return "\n".join(
            [
                RunResult.summary(self),
                f"closed loop (look-ahead {self.look_ahead}): {len(self.targets)} steps re-planned,"
                f" tracking error largest {self.max_tracking_error:.3g} mm, "
                f"RMS {self.rms_tracking_error:.3g} mm "
                f"(planned ε largest {self.planned_max_error:.3g} mm, "
                f"re-planned chords' {replanned:.3g} mm)",
            ]
        )


@dataclass(slots=True)
class _InFlight:
    """A step sent and not yet acknowledged: its move's seq and what it commands."""

    seq: int
    index: int  # which move of the run
    rotate_seq: int  # its rotate's seq (-1: no turn)
    turn_deg: float  # signed: + ccw, − cw
    actuator: int
    ds: float


def _wire(seq: int, s: PlannedStep) -> list[Step]:
    """The wire steps of one planned step: a rotate (if it turns), then the move."""
    out = []
    if s.turned:
        out.append(
            Step(seq, KIND_ROTATE, s.actuator, s.direction, s.theta_deg, 0.0, s.start[0],
                 s.start[1], s.alpha_deg)
        )  # fmt: skip
        seq += 1
    out.append(Step(seq, KIND_MOVE, s.actuator, DIR_NONE, 0.0, s.ds, s.x, s.y, s.alpha_deg))
    return out


def run_closed_loop(
    loop: ClosedLoop,
    transport: Transport,
    flow: FlowControl = DEFAULT_FLOW,
    *,
    look_ahead: int = DEFAULT_LOOK_AHEAD,
    run_id: int | None = None,
    observer: Callable[[Message], None] | None = None,
    on_note: Callable[[str], None] | None = None,
) -> ClosedLoopResult:
    """Follow ``loop``'s path on the board of ``transport`` (role planner), closed loop.

    ``flow``: the ack timeout, resend limit and board timeout of the open loop's
    :class:`~piezoviz.flow.FlowControl` (its window and batch are the open loop's
    only: here ``look_ahead`` says what is in flight); ``look_ahead``: steps in
    flight beyond the one measured (see the module doc); ``observer`` is called
    with every message the board sends and every ``Steps`` batch sent to it (a
    recorder logs the re-planned steps so); the rest as
    :func:`~piezoviz.streaming.stream_plan`.  Raises
    :class:`~piezoviz.runresult.BenchError` with the partial result when the run
    cannot go on (after stopping and releasing the board).
    """
    if look_ahead < 0:
        raise ValueError(f"look_ahead must be >= 0, not {look_ahead}")
    last = len(loop.planned) - 1  # the closed loop's path takes about the open loop's events
    if transport.max_seq is not None and last > transport.max_seq:
        raise TooLongError(too_long(last, transport))
    return _Loop(
        loop,
        transport,
        look_ahead=look_ahead,
        flow=flow,
        run_id=run_id or new_run_id(),
        observer=observer,
        on_note=on_note,
    ).run()


class _Loop:
    """The state of one :func:`run_closed_loop` call."""

    def __init__(
        self,
        loop: ClosedLoop,
        transport: Transport,
        *,
        look_ahead: int,
        flow: FlowControl,
        run_id: int,
        observer: Callable[[Message], None] | None,
        on_note: Callable[[str], None] | None,
    ) -> None:
        self.t0 = time.monotonic()
        self.loop, self.transport = loop, transport
        self.look_ahead = look_ahead
        self.ack_timeout, self.board_timeout = flow.ack_timeout, flow.board_timeout
        self.run_id = run_id
        self.observer, self.on_note = observer, on_note
        self.beta = 360.0 / loop.actuators
        x0, y0, a0 = loop.start_pose
        self.wire: list[Step] = [Step(0, KIND_START, 0, DIR_NONE, 0.0, 0.0, x0, y0, a0)]
        self.sent_at: list[float] = [math.nan]
        self.latency: list[float] = [math.nan]
        self.planned_steps: list[PlannedStep] = []
        self.measured: list[tuple[float, float, float]] = []  # after each move (NaN: unknown)
        self.move_of_seq: dict[int, int] = {}
        self.inflight: deque[_InFlight] = deque()
        self.acked = -1
        self.pose = (x0, y0, a0)  # the latest measured pose (after seq `acked`)
        self.done = False
        self.clock = AckClock(flow, self.t0)  # the open loop's timeout and resend count
        self.sent_last = self.t0
        self.board = BoardLink(transport, run_id, board_timeout=flow.board_timeout, note=self.note)
        self.result = ClosedLoopResult(run_id, 0, look_ahead=look_ahead)
        self.result.planned = loop.planned
        self.result.planned_max_error = loop.planned.max_error
        self.released = False

    # -- helpers -------------------------------------------------------------------
    def note(self, text: str) -> None:
        if self.on_note is not None:
            self.on_note(text)

    def send(self, msg: Steps | Sync) -> None:
        self.transport.send(msg)
        if self.observer is not None and isinstance(msg, Steps):
            self.observer(msg)  # a recorder logs the steps as they were re-planned
        self.result.messages += 1
        self.sent_last = time.monotonic()

    def halt(self) -> None:
        """The run is over: done, the board is released; failed or interrupted, it is
        stopped (a ``Stop`` of this run: it halts at its next step boundary and drops
        what is queued, whatever is still in flight).  Best effort: either may be lost,
        and the board's lease then runs out instead."""
        if self.released:
            return
        self.released = True
        if self.done and self.acked == len(self.wire) - 1:
            with contextlib.suppress(TransportError):
                self.transport.send(Steps(self.run_id, []))  # end of run: frees the bench
        else:
            self.result.stopped = True
            self.board.stop_run()  # and says where the board stopped

    def fail(self, message: str) -> NoReturn:
        """Raise the run's failure (:meth:`run` then stops and releases the board and settles
        the result; nothing is sent here)."""
        raise BenchError(message, self.result)

    def finish(self) -> None:
        r = self.result
        r.elapsed_s = time.monotonic() - self.t0
        r.steps = len(self.wire)
        r.acknowledged = self.acked + 1
        r.last_acked_seq = self.acked
        r.measured_pose = self.pose
        r.board_id, r.foreign, r.pauses = self.board.board_id, self.board.foreign, self.board.pauses
        r.latencies_s = np.array(self.latency[1:])
        steps = self.planned_steps
        n = len(steps)
        r.targets = np.array([(s.x, s.y) for s in steps]).reshape(n, 2)
        measured = self.measured + [(math.nan,) * 3] * (n - len(self.measured))
        r.measured = np.array(measured[:n], dtype=np.float64).reshape(n, 3)
        ok = np.isfinite(r.measured[:, 0])
        err = np.full(n, math.nan)
        if ok.any():
            near = np.array([s.t for s in steps])[ok]
            err[ok] = self.loop.distance(r.measured[ok, 0], r.measured[ok, 1], near)
        r.tracking_error = err
        aims = ([self.loop.start_pose] + [(s.x, s.y, s.alpha_deg) for s in steps])[:n]
        corr = np.array([s.start for s in steps]).reshape(n, 3) - np.array(aims).reshape(n, 3)
        if n:
            corr[:, 2] = (corr[:, 2] + 180.0) % 360.0 - 180.0
        r.correction = corr
        if steps:
            last = steps[-1]
            r.planned_pose = (last.x, last.y, last.alpha_deg)
        else:
            r.planned_pose = self.loop.start_pose
        r.epsilon = self.loop.deflection(steps)
        if r.acknowledged:
            eps = {seq: float(r.epsilon[i]) for seq, i in self.move_of_seq.items()}
            r.executed = Plan.from_events(
                [_event(s, eps.get(s.seq, 0.0)) for s in self.wire[: self.acked + 1]],
                actuators=self.loop.actuators,
            )
        pairs = [(m, s) for m, s in zip(self.measured, steps, strict=False) if math.isfinite(m[0])]
        r.max_position_error = max(
            (math.hypot(m[0] - s.x, m[1] - s.y) for m, s in pairs), default=0.0
        )
        r.max_heading_error_deg = max(
            (angle_diff_deg(m[2], s.alpha_deg) for m, s in pairs), default=0.0
        )

    def predicted(self) -> tuple[float, float, float]:
        """The measured pose carried through the steps in flight, as commanded."""
        x, y, a = self.pose
        for f in self.inflight:
            if f.rotate_seq > self.acked:  # (an ack inside a paced batch may follow the turn)
                a = (a + f.turn_deg) % 360.0
            axis = math.radians(a + self.beta * (f.actuator - 1))
            x += f.ds * math.cos(axis)
            y += f.ds * math.sin(axis)
        return x, y, a

    # -- the loop --------------------------------------------------------------------
    def run(self) -> ClosedLoopResult:
        try:
            self.wait_for_board()
            self.send_from(0)
            while True:
                self.plan_ahead()
                if self.done and self.acked == len(self.wire) - 1:
                    break
                self.wait()
        except BaseException:
            self.halt()
            self.finish()
            raise
        self.halt()
        self.finish()
        return self.result

    def wait_for_board(self) -> None:
        """Wait for a board before anything is sent (at most the board timeout)."""
        if not self.board.wait_for_board(
            "at the start", quiet_s=START_QUIET_S, on_message=self.on_message
        ):
            self.fail(self.board.no_board(self.board_timeout))

    def on_message(self, msg: Message) -> None:
        self.dispatch(msg, time.monotonic())

    def plan_ahead(self) -> None:
        """Plan and send steps until ``look_ahead`` + 1 are in flight (none before the start)."""
        while not self.done and self.acked >= 0 and len(self.inflight) <= self.look_ahead:
            x, y, a = self.predicted()
            try:
                step = self.loop.next_step(x, y, a)
            except OffPathError as exc:
                raise BenchError(
                    f"closed loop stopped after step {self.acked}: {exc} (the robot is lost; "
                    "nothing more was sent)",
                    self.result,
                ) from None
            except PlanError as exc:
                raise BenchError(
                    f"closed loop stopped after step {self.acked}: {exc}", self.result
                ) from None
            if step is None:
                self.done = True
                return
            first = len(self.wire)
            wire = _wire(first, step)
            top = self.transport.max_seq
            if top is not None and wire[-1].seq > top:  # longer than planned (slip): stop here
                raise TooLongError(
                    f"closed loop stopped after step {self.acked}: "
                    f"{too_long(wire[-1].seq, self.transport)}",
                    self.result,
                )
            self.wire.extend(wire)
            self.sent_at.extend([math.nan] * len(wire))
            self.latency.extend([math.nan] * len(wire))
            index = len(self.planned_steps)
            self.planned_steps.append(step)
            seq = wire[-1].seq
            self.move_of_seq[seq] = index
            turn = step.theta_deg if step.direction == DIR_CCW else -step.theta_deg
            rotate = first if step.turned else -1
            self.inflight.append(_InFlight(seq, index, rotate, turn, step.actuator, step.ds))
            self.send_from(first)

    def send_from(self, first: int) -> None:
        """Send the steps from ``first`` to the last planned one as one batch."""
        now = time.monotonic()
        batch = self.wire[first:]
        if not batch:
            return
        self.send(Steps(self.run_id, batch))
        for s in batch:
            self.sent_at[s.seq] = now
        self.result.sent += len(batch)

    def wait(self) -> None:
        """Wait for the board's next word; resend, keep the lease, or give up as due."""
        now = time.monotonic()
        timeout = min(LIVENESS_CHECK_S, self.clock.wait_s(now))
        msg = self.transport.recv(timeout)
        while msg is not None:
            self.dispatch(msg, time.monotonic())
            if len(self.inflight) <= self.look_ahead and self.acked >= 0:
                return  # room to plan: the newest measurement is in
            msg = self.transport.recv(0.0)
        now = time.monotonic()
        if now - self.sent_last >= KEEPALIVE_S and self.acked >= 0:
            self.send(Sync(self.run_id, self.acked, *self.pose))  # renews the lease
            self.result.keepalives += 1
        if self.board.lost(now):
            self.fail(
                f"closed loop stopped after step {self.acked}: the board on bench "
                f"{self.transport.bench!r} is lost (nothing more was sent)"
            )
        if not self.clock.due(now):
            return
        if self.board.silent(now):
            self.fail(
                f"closed loop stopped after step {self.acked}: the board on bench "
                f"{self.transport.bench!r} said nothing for {self.board_timeout:g} s"
            )
        if self.clock.exhausted:
            self.fail(
                f"closed loop stopped: step {self.acked + 1} not acknowledged after "
                f"{self.clock.failures} resends ({self.ack_timeout:g} s apart)"
            )
        self.clock.timed_out(now)
        self.resend()

    def resend(self) -> None:
        first = self.acked + 1
        if first < len(self.wire):
            self.result.resends += 1
            self.result.resent += len(self.wire) - first
            self.note(f"no ack for {self.ack_timeout:g} s: resending from step {first}")
            self.send_from(first)

    def dispatch(self, msg: Message, now: float) -> None:
        r = self.result
        if not self.board.admit(msg, now):
            return  # another board on the bench: its poses are not this robot's
        if self.observer is not None:
            self.observer(msg)
        if isinstance(msg, Ack):
            if msg.run == self.run_id and self.board.takes_ack(msg):
                self.on_ack(msg, now)
        elif isinstance(msg, Reject):
            if msg.run == self.run_id:
                self.on_reject(msg)
        elif isinstance(msg, Telemetry):
            r.telemetry += 1
            if msg.run == self.run_id and msg.eta_s > 0.0:  # a long step: no ack before its end
                self.clock.progress(now + msg.eta_s)
        elif isinstance(msg, Heartbeat):
            r.heartbeats += 1
            status = self.board.run_status(msg)
            if status == Status.STOPPED and not self.released:
                self.fail(
                    f"closed loop stopped after step {self.acked}: the board of bench "
                    f"{self.transport.bench} was stopped"
                )
            if status == Status.FAULT:
                self.fail(
                    f"closed loop stopped after step {self.acked}: the board of bench "
                    f"{self.transport.bench} reports a fault (its own output says why)"
                )

    def on_ack(self, msg: Ack, now: float) -> None:
        self.result.acks += 1
        seq = min(msg.seq, len(self.wire) - 1)
        if seq <= self.acked:
            return
        for k in range(self.acked + 1, seq + 1):
            self.latency[k] = now - self.sent_at[k]
        self.acked = seq
        self.pose = (msg.x, msg.y, msg.alpha_deg)
        self.clock.acked(now)  # (not before a long step's announced end)
        while self.inflight and self.inflight[0].seq <= seq:
            done = self.inflight.popleft()
            while len(self.measured) < done.index:
                self.measured.append((math.nan,) * 3)
            self.measured.append(self.pose if done.seq == seq else (math.nan,) * 3)

    def on_reject(self, msg: Reject) -> None:
        self.result.rejects[msg.code] += 1
        if msg.code == RejectCode.GAP:
            self.resend()
            return
        if msg.code == RejectCode.UNKNOWN_RUN and self.acked < 0:
            return  # the start was lost: the resend after ack_timeout carries it again
        if msg.code == RejectCode.UNKNOWN_RUN:
            self.fail(
                f"closed loop stopped after step {self.acked}: the board no longer knows run "
                f"{self.run_id:#010x} (it restarted?); the robot's pose is unknown"
            )
        if msg.code == RejectCode.BUSY:
            self.fail(self.board.busy())
        self.fail(f"board refused step {msg.seq}: {msg.code}: {msg.detail}")


def _event(step: Step, error: float) -> StepEvent:
    """A wire step as a plan event (with its chord's ε)."""
    return StepEvent(
        step.seq,
        KINDS[step.kind],
        step.actuator,
        DIRECTIONS[step.direction],
        step.theta_deg,
        step.ds,
        step.x,
        step.y,
        step.alpha_deg,
        error,
    )
