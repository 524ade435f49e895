"""The planner's side of the bench: stream a plan to a board with flow control.

:func:`stream_plan` sends a plan's events as :class:`~transports.messages.Steps`
batches, keeps a bounded window of them unacknowledged (the settings:
:class:`~piezoviz.flow.FlowControl`) and waits for the board's cumulative
:class:`~transports.messages.Ack` of the last one.  The plan is a whole
:class:`~planner.Plan` or a :class:`~piezoviz.plansource.PlanSource`, whose
blocks the window (:class:`~piezoviz.flow.Window`) pulls as it needs them, so
that a plan of any length takes a window and a block of memory.  It is go-back-N over an
idempotent board (see :mod:`piezoviz.board`):

* **Lost steps or acks.**  When no ack advances for the ack timeout, every
  unacknowledged step is sent again (the board re-acknowledges what it already
  executed and executes the rest: nothing runs twice).  After the resend limit's
  resends in a row without progress the run fails with
  :class:`~piezoviz.runresult.BenchError`.
* **Gaps.**  A board that refuses a step as a ``gap`` (an earlier batch was
  lost) gets the unacknowledged steps again at once, unless the refused step
  was sent before the last resend (a stale refusal).
* **A board that lost the run** (``unknown-run``: a fresh board after a crash)
  gets a :class:`~transports.messages.Sync` with the last acknowledged state
  (run, seq and the board's measured pose from that ack), then the
  unacknowledged steps.  With nothing acknowledged yet, the resend starts from
  the plan's first event, whose ``start`` places the robot.
* **No board.**  Where the transport can tell (zenoh liveliness, CAN
  heartbeats; asked every 0.1 s), the planner waits for a board before it
  starts and pauses while the board is gone (resends do not count then), then
  re-synchronises as above.  The board timeout bounds every wait: no message
  from a board for that long is an error, never a hang.
* **Resume** (``resume``, e.g. after a planner crash): the first message is
  the given ``Sync``; a board still in that run and further along simply
  re-acknowledges its own, newer state, so no step is repeated.
* **One controller per bench** (the board's lease, see :mod:`piezoviz.board`):
  while the planner has nothing to send for :data:`KEEPALIVE_S` it sends a
  ``Sync`` of its last ack (the board only re-acknowledges it), so its run
  keeps the board however long the board takes; after the last ack, and when
  it gives up, it releases the board with an empty ``Steps`` batch of its run.
  Until the board acknowledges something of the run, only one batch is in
  flight.  A board held by another run refuses this one as ``busy``: the run fails at
  once (:class:`BenchError`, "bench … is busy: run … is in progress"),
  nothing of it executed.

Any other refusal (an unknown kind, a bad actuator, …) is a :class:`BenchError`:
the plan is wrong for this board, and guessing would move the robot wrongly.

Latency: every step's time from its (last) send to the first ack that covers
it (:attr:`~piezoviz.runresult.RunResult.latencies_s`: one sample per step up to
:data:`~piezoviz.flow.LATENCY_SAMPLES`, a uniform sample of them all beyond).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, NoReturn

from piezoviz.driver import LIVENESS_CHECK_S, START_QUIET_S, BoardLink
from piezoviz.flow import AckClock, FlowControl, LatencySample, Window
from piezoviz.plansource import PlanSource
from piezoviz.runinfo import announcement
from piezoviz.runresult import BenchError, OtherPlanError, RunResult, TooLongError, angle_diff_deg
from planner.events import Plan
from transports.base import Transport, TransportError
from transports.messages import Ack, Heartbeat, Message, Reject, RunInfo, Steps, Sync, Telemetry
from transports.protocol import RejectCode, Status

__all__ = [
    "DEFAULT_ACK_TIMEOUT_S",
    "DEFAULT_BATCH",
    "DEFAULT_BOARD_TIMEOUT_S",
    "DEFAULT_FLOW",
    "DEFAULT_RESEND_LIMIT",
    "DEFAULT_WINDOW",
    "KEEPALIVE_S",
    "new_run_id",
    "stream_plan",
    "too_long",
]

#: The flow settings of a run unless told otherwise (their one declaration: :class:`FlowControl`).
DEFAULT_FLOW: Final = FlowControl()
DEFAULT_WINDOW: Final = DEFAULT_FLOW.window  # steps in flight
DEFAULT_BATCH: Final = DEFAULT_FLOW.batch  # steps per message
DEFAULT_ACK_TIMEOUT_S: Final = DEFAULT_FLOW.ack_timeout
DEFAULT_RESEND_LIMIT: Final = DEFAULT_FLOW.resend_limit
DEFAULT_BOARD_TIMEOUT_S: Final = DEFAULT_FLOW.board_timeout
#: A planner that sent nothing for this long renews its lease on the board (s); keep
#: the board's lease (``piezoviz board --lease``, 2 s by default) several times longer.
KEEPALIVE_S: Final = 0.25
#: How long a resume refused ``held`` (the run's planner drives it) is tried again (s): a
#: planner that died has gone silent for the board's lease (2 s by default) by then.
HELD_WAIT_S: Final = 3.0
#: A gap this long between two turns of the planner's loop is the planner's own stall (a
#: SIGSTOP, a swapped-out process), not the board's silence (s).
STALL_S: Final = 1.0
#: A run's announcement (what it is, for monitors) is said again this often (s), and once
#: more at its end: a monitor started after the run began, or whose transport let the
#: first go, still plans it.
ANNOUNCE_EVERY_S: Final = 2.0


def new_run_id() -> int:
    """A random, non-zero 32-bit run id (0 means "no run")."""
    return secrets.randbelow(0xFFFF_FFFF) + 1


@dataclass(frozen=True, slots=True)
class _Hooks:
    """Who hears what a run does (see :func:`stream_plan`)."""

    observer: Callable[[Message], None] | None = None
    on_note: Callable[[str], None] | None = None
    on_resend: Callable[[int, int], None] | None = None


def stream_plan(
    plan: Plan | PlanSource,
    transport: Transport,
    flow: FlowControl = DEFAULT_FLOW,
    *,
    run_id: int | None = None,
    resume: Sync | None = None,
    observer: Callable[[Message], None] | None = None,
    on_note: Callable[[str], None] | None = None,
    linger: float = 0.0,
    fingerprint: int | None = None,
    on_resend: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Stream ``plan`` to the board on ``transport`` (role planner) and wait for every ack.

    ``plan``: a whole :class:`~planner.Plan`, or a :class:`PlanSource` whose
    blocks are pulled as the window needs them (so a plan of any length takes
    the memory of a window and a block); ``flow``: the window, batch, timeouts
    and resend limit; ``run_id``: the run's id (random by default);
    ``resume``: continue a run from this last acknowledged state instead of
    starting it (its ``run`` is the run id); ``observer``: called with every
    message from the board (acks, telemetry, rejects, heartbeats), e.g. to log
    them; ``on_note``: called with a line when the run pauses, resumes or
    resends; ``linger`` (s): after the last ack, keep listening this long at
    most for the board's final (idle) telemetry, so that an observer sees it;
    ``fingerprint``: the plan's (:func:`~transports.fingerprint.plan_fingerprint`,
    computed when not given); ``on_resend``: called with ``(first, end)`` when the
    steps of sequence numbers ``first`` .. ``end − 1`` are sent again (a go-back),
    e.g. to record which.  Raises :class:`BenchError` (with the partial
    result) when the run cannot finish.  Interrupted (``KeyboardInterrupt``,
    ``SystemExit``), it stops the board (a ``Stop`` of its run) before it
    re-raises.
    """
    t0 = time.monotonic()  # elapsed counts the plan's conversion too
    if isinstance(plan, Plan):
        last = plan.first + len(plan) - 1
        source = PlanSource.of(plan, fingerprint)
    else:
        source = plan if fingerprint is None else dataclasses.replace(plan, fingerprint=fingerprint)
        last = source.events - 1
    if source.events == 0:
        raise ValueError("the plan has no events")
    if resume is None and not source.begins_with_start:
        raise ValueError(
            "a plan begins with its start event (which places the robot); "
            "to continue one from a later step, pass resume=Sync(...)"
        )
    if transport.max_seq is not None and last > transport.max_seq:
        raise TooLongError(too_long(last, transport))
    return _Streamer(
        source,
        transport,
        flow.for_events(source.events),
        run_id=resume.run if resume is not None else (run_id or new_run_id()),
        resume=resume,
        hooks=_Hooks(observer, on_note, on_resend),
        t0=t0,
    ).run(linger)


def too_long(last: int, transport: Transport) -> str:
    """Why a run whose last event is ``last`` cannot go on ``transport`` (its ``max_seq``)."""
    return (
        f"the plan's events run to #{last:,}, but a run on {transport.name} numbers its "
        f"steps up to #{transport.max_seq:,} (its board messages carry 24-bit sequence "
        "numbers): plan a shorter path (fewer, longer steps) or run it over zenoh"
    )


class _Streamer:
    """The state of one :func:`stream_plan` call: the window, its clock and the board's word."""

    def __init__(
        self,
        source: PlanSource,
        transport: Transport,
        flow: FlowControl,
        *,
        run_id: int,
        resume: Sync | None,
        hooks: _Hooks,
        t0: float,
    ) -> None:
        self.t0 = t0
        self.source, self.transport, self.flow, self.hooks = source, transport, flow, hooks
        self.run_id = run_id
        self.first = -1 if resume is None else resume.seq  # acknowledged before this call
        self.window = Window(source.blocks(), source.events, acked=self.first)
        self.latency = LatencySample()
        now = time.monotonic()
        self.clock = AckClock(flow, now)
        self.last_pose: tuple[float, float, float] | None = (
            None if resume is None else (resume.x, resume.y, resume.alpha_deg)
        )
        # Sent before the next steps: a new run begins with a Sync that names its plan.
        self.pending_sync: Sync | None = resume if resume is not None else self.first_sync()
        self.resuming = resume is not None
        self.result = RunResult(run_id, source.events - 1 - self.first)
        self.result.planned_pose = source.final_pose
        if resume is not None:
            self.result.measured_pose = (resume.x, resume.y, resume.alpha_deg)
            self.result.last_acked_seq = resume.seq
        self.last_resync = -math.inf  # the last rewind that re-synchronised the board
        self.sent_last = now
        self.board = BoardLink(transport, run_id, board_timeout=flow.board_timeout, note=self.note)
        self.released = False
        self.resume = resume
        if resume is not None and resume.resume:
            self.board.expect_handshake()  # no ack is ours before the board says stopped
        self.held_since: float | None = None  # the first `held` refusal of our resume
        self.resume_again_at = math.inf  # when a held resume is tried again
        self.loop_at = now  # the last turn of the loop
        self.stalled_s = 0.0  # the longest stall of this planner itself (s)

    # -- helpers -------------------------------------------------------------------
    def first_sync(self) -> Sync:
        """What begins the run on a board: before step 0, at the plan's start, its plan."""
        return Sync(self.run_id, -1, *self.source.start, plan=self.source.fingerprint)

    def keepalive(self) -> Sync:
        """A Sync of the last ack (before any, the run's first): changes nothing on the
        board, renews the lease."""
        if self.last_pose is None:
            return self.first_sync()
        return Sync(self.run_id, self.window.acked, *self.last_pose, plan=self.source.fingerprint)

    def send(self, msg: Steps | Sync | RunInfo) -> None:
        self.transport.send(msg)
        self.result.messages += 1
        self.sent_last = time.monotonic()

    def stop_board(self) -> None:
        """Interrupted: stop the board (our run only) and say where it stopped (best effort,
        within :data:`~piezoviz.driver.STOP_ANSWER_S`); what the board says of the run
        meanwhile (the last acks, and where it stopped) goes to the observer, to be recorded."""
        self.result.stopped = True
        self.board.stop_run(self.observe_own)

    def observe_own(self, msg: Message) -> None:
        if self.hooks.observer is not None and msg.run == self.run_id:
            self.hooks.observer(msg)

    def note(self, text: str) -> None:
        if self.hooks.on_note is not None:
            self.hooks.on_note(text)

    def fail(self, message: str) -> NoReturn:
        """Raise the run's failure (:meth:`run` then settles the result and frees the board;
        nothing is sent here)."""
        raise BenchError(message, self.result)

    def release(self) -> None:
        """Tell the board this run is over (an empty batch): it frees the bench at once.

        Best effort: a lost release only means the board's lease runs out instead.
        """
        if self.released:
            return
        self.released = True
        with contextlib.suppress(TransportError):
            self.transport.send(Steps(self.run_id, []))

    def fail_busy(self) -> NoReturn:
        """Fail a run refused because another run holds the board (naming the holder)."""
        self.fail(self.board.busy())

    def finish(self) -> None:
        r, acked = self.result, self.window.acked
        r.latencies_s = self.latency.values
        r.acknowledged = acked - self.first
        r.last_acked_seq = acked
        r.board_id, r.foreign, r.pauses = self.board.board_id, self.board.foreign, self.board.pauses
        if not r.elapsed_s:  # a failed run too: its rate is over the time it ran
            r.elapsed_s = time.monotonic() - self.t0
        if not self.window.done:  # stopped short: planned is where the plan was at the last ack
            step = self.window.step(acked) if acked >= 0 else None
            r.planned_pose = (
                (step.x, step.y, step.alpha_deg) if step is not None else (math.nan,) * 3
            )

    def progress(self) -> str:
        return f"{self.window.acked + 1}/{self.source.events} events acknowledged"

    def wait_for_board(self, why: str, *, quiet_s: float = 0.0) -> None:
        """Block until the transport sees a board (if it can tell), at most board_timeout,
        taking what the board side says meanwhile."""
        if not self.board.wait_for_board(why, quiet_s=quiet_s, on_message=self.on_message):
            self.fail(self.board.no_board(self.flow.board_timeout, self.progress()))

    def on_message(self, msg: Message) -> None:
        self.dispatch(msg, time.monotonic())

    def rewind(self, now: float, *, sync: bool) -> None:
        """Go back to the first unacknowledged step (and re-sync the board first if asked)."""
        if sync and self.window.acked >= 0 and self.last_pose is not None:
            self.pending_sync = self.keepalive()
        elif sync:
            self.pending_sync = self.first_sync()  # nothing acknowledged: begin anew
        if self.window.rewind(now) or self.pending_sync is not None:
            self.result.resends += 1
        if sync:
            self.last_resync = now

    # -- receiving -------------------------------------------------------------------
    def dispatch(self, msg: Message, now: float) -> None:
        """Take one message from the board."""
        self.check_stall(now)
        r = self.result
        if isinstance(msg, RunInfo):  # a planner's announcement (for monitors): not the board
            return
        if not self.board.admit(msg, now):
            return
        if self.hooks.observer is not None:
            self.hooks.observer(msg)
        if isinstance(msg, Ack):
            if msg.run == self.run_id:
                self.on_ack(msg, now)
        elif isinstance(msg, Reject):
            if msg.run == self.run_id:
                self.on_reject(msg, now)
        elif isinstance(msg, Telemetry):
            r.telemetry += 1
            if msg.run == self.run_id and msg.seq > self.window.acked:
                # The board reports a step beyond the last ack in progress: it is working
                # (a slow disk under its state file, a long step: its announced end).
                self.clock.progress(now + max(msg.eta_s, 0.0))
        elif isinstance(msg, Heartbeat):
            r.heartbeats += 1
            self.on_heartbeat(msg)

    def on_heartbeat(self, msg: Heartbeat) -> None:
        """The board's state: our run stopped (by a Stop, its lease, a take-over: we end; or
        the handshake of our resume), or in fault."""
        status = self.board.run_status(msg)
        # (before the board acknowledged this planner, a resumed run is still stopped)
        if status == Status.STOPPED and self.board.accepted:
            self.fail_stopped(msg.seq)
        if status == Status.FAULT:
            self.board.send_stop()  # nothing of this run moves on any board, whoever else hears
            self.fail(
                f"the board of bench {self.transport.bench} reports a fault after step "
                f"{msg.seq}: it executes nothing more (its own output says why)"
            )

    def fail_stopped(self, seq: int) -> NoReturn:
        """Fail a run whose board was stopped (by `piezoviz stop`, a take-over, or its lease:
        named when this planner stalled for longer than a lease would take)."""
        self.result.stopped = True
        self.released = True  # a stopped run holds nothing: no release (it may be another's now)
        why = ""
        if self.stalled_s >= STALL_S:
            why = (
                f" (this planner stalled for {self.stalled_s:.1f} s: the board's lease of the "
                "run lapsed and the board stopped it)"
            )
        self.fail(
            f"the board of bench {self.transport.bench} was stopped at step {seq} of run "
            f"{self.run_id:#010x}{why}; `piezoviz run --resume` continues it"
        )

    def check_stall(self, now: float) -> None:
        """A long gap since the loop's last turn is this planner's own stall (stopped, swapped
        out): what the board said meanwhile is still on its way, so its silence counts from
        now, and the stall is remembered to say why the board stopped the run."""
        gap, self.loop_at = now - self.loop_at, now
        if gap < STALL_S:
            return
        self.stalled_s = max(self.stalled_s, gap)
        self.note(f"this planner stalled for {gap:.1f} s: hearing what the board said meanwhile")
        self.board.heard(now)
        self.clock.restart(now)

    def on_held(self, now: float) -> None:
        """Our resume was refused ``held``: the run's planner drives it.  Tried again every
        :data:`KEEPALIVE_S` for :data:`HELD_WAIT_S` (a dead planner falls silent for the
        board's lease by then), then refused naming the holder."""
        if self.held_since is None:
            self.held_since = now
            self.note(
                f"run {self.run_id:#010x} is driven by another planner right now: waiting up to "
                f"{HELD_WAIT_S:g} s for it to stop or fall silent"
            )
        if now - self.held_since >= HELD_WAIT_S:
            self.released = True  # not ours to release
            self.fail(
                f"run {self.run_id:#010x} on bench {self.transport.bench} is driven by another "
                f"planner: the board heard it within its lease for {HELD_WAIT_S:g} s; stop that "
                "planner (Ctrl-C it, or `piezoviz stop`) and resume then, or take the run over "
                "with --take-over"
            )
        self.resume_again_at = now + KEEPALIVE_S
        self.clock.progress(self.resume_again_at)  # no ack is late meanwhile

    def on_ack(self, msg: Ack, now: float) -> None:
        r, window = self.result, self.window
        r.acks += 1
        if not self.board.takes_ack(msg):
            return  # an ack of the planner before us: our resume is not taken yet
        latencies = window.ack(msg.seq, now)
        if latencies is not None:
            self.latency.add(latencies)
            # (a long step's announced end may be later: telemetry and acks travel apart)
            self.clock.acked(now)
        seq = min(msg.seq, window.events - 1)
        if seq < 0:
            return
        if seq == window.acked:  # the newest state (a stale ack says nothing new)
            self.last_pose = (msg.x, msg.y, msg.alpha_deg)
            r.measured_pose = self.last_pose
        planned = window.step(seq)
        if planned is None:  # an old ack of a step the window no longer holds
            return
        r.max_position_error = max(
            r.max_position_error, math.hypot(msg.x - planned.x, msg.y - planned.y)
        )
        r.max_heading_error_deg = max(
            r.max_heading_error_deg, angle_diff_deg(msg.alpha_deg, planned.alpha_deg)
        )

    def on_reject(self, msg: Reject, now: float) -> None:
        if not self.board.refused_here(msg):
            return  # another planner's resume of this run, refused: not ours to answer
        self.result.rejects[msg.code] += 1
        acked = self.window.acked
        if msg.code == RejectCode.GAP:
            if not self.window.stale_gap(msg.seq, now):
                self.note(f"board missed steps before {msg.seq}: resending from {acked + 1}")
                self.rewind(now, sync=False)
        elif msg.code == RejectCode.UNKNOWN_RUN:
            if now - self.last_resync > self.flow.ack_timeout / 4:  # once per burst of refusals
                self.note(f"board does not know run {self.run_id:#x}: re-syncing at {acked}")
                self.rewind(now, sync=True)
        elif msg.code == RejectCode.BUSY:
            self.fail_busy()
        elif msg.code == RejectCode.STOPPED:
            self.fail_stopped(acked)
        elif msg.code == RejectCode.OTHER_PLAN:
            raise OtherPlanError(
                f"the board refused to resume run {self.run_id:#010x} with plan "
                f"{self.source.fingerprint:016x}: its run is of another plan "
                f"({msg.detail or 'refused'})",
                self.result,
            )
        elif msg.code == RejectCode.HELD:
            self.on_held(now)
        elif msg.code == RejectCode.STALE_RUN:
            self.fail(
                f"the board on bench {self.transport.bench} has left run {self.run_id:#010x} "
                "for another run (this planner was silent for longer than the board's lease?)"
            )
        else:
            self.fail(f"board refused step {msg.seq}: {msg.code}: {msg.detail}")

    # -- the loop -------------------------------------------------------------------------
    def run(self, linger: float = 0.0) -> RunResult:
        r = self.result
        try:
            self.loop()
        except (KeyboardInterrupt, SystemExit):
            self.stop_board()  # Ctrl-C or SIGTERM: nothing more of this run moves
            self.finish()
            raise
        except BaseException:
            self.finish()
            self.release()  # a run that stops for any reason frees the bench
            raise
        r.elapsed_s = time.monotonic() - self.t0
        self.finish()
        self.release()
        self.linger(linger)
        return r

    def fill(self, now: float) -> None:
        """Send what the window allows: until the board has taken the run, one batch only (a
        busy board refuses one batch, not a window of them); a resume's Sync is acknowledged
        before any step goes."""
        window, r, batch = self.window, self.result, self.flow.batch
        if self.resuming and not self.board.accepted:
            return
        limit = window.acked + 1 + (self.flow.window if self.board.accepted else batch)
        while True:
            try:
                steps, again = window.take(limit, batch, now)
            except ValueError as exc:  # a planner that planned another plan the second time
                raise BenchError(
                    f"the plan's blocks are not the plan announced: {exc}", self.result
                ) from None
            if not steps:
                return
            self.send(Steps(self.run_id, steps))
            r.sent += len(steps)
            if again:  # a go-back: these were sent before
                r.resent += again
                if self.hooks.on_resend is not None:
                    self.hooks.on_resend(steps[0].seq, steps[again - 1].seq + 1)

    def receive(self, now: float) -> None:
        """Wait for what the board says (checking on the board every LIVENESS_CHECK_S);
        drain what is queued."""
        recv, window = self.transport.recv, self.window
        msg = recv(max(0.0, min(LIVENESS_CHECK_S, self.clock.wait_s(now))))
        while msg is not None:
            self.dispatch(msg, time.monotonic())
            if window.done or self.pending_sync is not None:
                return
            msg = recv(0.0)

    def loop(self) -> None:
        """Stream until every step is acknowledged (or raise :class:`BenchError`)."""
        transport, r, window, clock = self.transport, self.result, self.window, self.clock
        clock.restart(time.monotonic())
        self.board.heard(time.monotonic())
        self.wait_for_board("at the start", quiet_s=START_QUIET_S)
        # What this run is, for whoever records it (a monitor plans it again from this).
        info = announcement(
            self.source.meta, self.source.events, self.run_id, self.source.fingerprint
        )
        self.send(info)
        announced = time.monotonic()
        while not window.done:
            now = time.monotonic()
            self.check_stall(now)
            if now >= self.resume_again_at and self.resume is not None:
                self.resume_again_at = math.inf
                self.pending_sync = self.resume
            if now - announced >= ANNOUNCE_EVERY_S:
                self.send(info)
                announced = now
            if self.pending_sync is not None:
                self.send(self.pending_sync)
                r.syncs += 1
                self.pending_sync = None
            self.fill(now)
            self.receive(now)
            if window.done:
                break
            now = time.monotonic()
            self.check_stall(now)
            if now - self.sent_last >= KEEPALIVE_S and not (
                self.resuming and not self.board.accepted  # a resume not taken holds no lease
            ):
                # Renew the lease: a Sync of the last ack changes nothing on the board.
                self.send(self.keepalive())
                r.keepalives += 1
            if self.board.lost(now):  # a board crash: pause, then re-sync
                self.board.unbind()  # bound to whichever board answers next
                self.wait_for_board("board lost")
                now = time.monotonic()
                clock.restart(now)
                self.rewind(now, sync=True)
                continue
            if not clock.due(now):
                continue
            # No progress for ack_timeout.
            if self.board.silent(now):
                self.fail(
                    f"the board on bench {transport.bench!r} said nothing for "
                    f"{self.flow.board_timeout:g} s ({self.progress()})"
                )
            if clock.exhausted:
                self.fail(
                    f"step {window.acked + 1} not acknowledged after {clock.failures} resends "
                    f"({self.flow.ack_timeout:g} s apart) on bench {transport.bench!r}"
                )
            clock.timed_out(now)
            self.note(
                f"no ack for {self.flow.ack_timeout:g} s: resending from step {window.acked + 1}"
            )
            self.rewind(now, sync=False)
        # Once more at the end: a monitor that joined (or that zenoh linked to this planner)
        # after the run began hears what it recorded; it may also ask (ask_announcement).
        self.send(info)

    def linger(self, seconds: float) -> None:
        """Dispatch what the board still says, until its idle telemetry of the last step."""
        end = time.monotonic() + seconds
        last = self.source.events - 1
        while (remaining := end - time.monotonic()) > 0:
            msg = self.transport.recv(remaining)
            if msg is None:
                return
            self.dispatch(msg, time.monotonic())
            if (
                isinstance(msg, Telemetry)
                and msg.run == self.run_id
                and msg.seq == last
                and msg.status == Status.IDLE
            ):
                return
