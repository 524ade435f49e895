"""The planner's side of the bench: stream a plan to a board with flow control.

:func:`stream_plan` sends a plan's events as :class:`~transports.messages.Steps`
batches of ``batch`` steps, keeps at most ``window`` steps unacknowledged, and
waits for the board's cumulative :class:`~transports.messages.Ack` of the last
one.  It is go-back-N over an idempotent board (see :mod:`piezoviz.board`):

* **Lost steps or acks.**  When no ack advances for ``ack_timeout`` s, every
  unacknowledged step is sent again (the board re-acknowledges what it already
  executed and executes the rest: nothing runs twice).  After ``resend_limit``
  resends in a row without progress the run fails with :class:`BenchError`.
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
  re-synchronises as above.  ``board_timeout`` bounds every wait: no message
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
it, one sample per step (:attr:`RunResult.latencies_s`).
"""

from __future__ import annotations

import contextlib
import math
import secrets
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import numpy.typing as npt

from piezoviz.errors import EXIT_USAGE, PiezovizError
from piezoviz.runinfo import run_info
from planner.events import KIND_START, Plan
from transports.base import Transport, TransportError
from transports.fingerprint import plan_fingerprint
from transports.messages import (
    Ack,
    Heartbeat,
    Message,
    Reject,
    RunInfo,
    Step,
    Steps,
    Stop,
    Sync,
    Telemetry,
)
from transports.protocol import RejectCode, Role, Status

__all__ = [
    "DEFAULT_ACK_TIMEOUT_S",
    "DEFAULT_BATCH",
    "DEFAULT_BOARD_TIMEOUT_S",
    "DEFAULT_RESEND_LIMIT",
    "DEFAULT_WINDOW",
    "BenchError",
    "RunResult",
    "TooLongError",
    "angle_diff_deg",
    "board_state",
    "new_run_id",
    "plan_steps",
    "resume_point",
    "stream_plan",
]

DEFAULT_WINDOW: Final = 4096  # steps in flight
DEFAULT_BATCH: Final = 64  # steps per message
DEFAULT_ACK_TIMEOUT_S: Final = 0.5
DEFAULT_RESEND_LIMIT: Final = 10
DEFAULT_BOARD_TIMEOUT_S: Final = 5.0
#: How often a planner waiting for acks asks the transport whether the board is up (s).
LIVENESS_CHECK_S: Final = 0.1
#: The board a run is bound to, silent this long while another board talks, is taken as
#: replaced (a crashed board restarted without its state file has a new id) (s).
BOARD_SILENT_S: Final = 0.5
#: A planner that sent nothing for this long renews its lease on the board (s); keep
#: the board's lease (``piezoviz board --lease``, 2 s by default) several times longer.
KEEPALIVE_S: Final = 0.25

FloatArray = npt.NDArray[np.float64]


class BenchError(PiezovizError):
    """A run that could not finish: no board, no acks, or a step the board refuses.

    ``result`` is what was achieved up to the failure.
    """

    def __init__(self, message: str, result: RunResult | None = None) -> None:
        super().__init__(message)
        self.result = result


class OtherPlanError(BenchError):
    """A resume refused: the board's run is of another plan (an input error: exit 2)."""

    exit_code = EXIT_USAGE


class TooLongError(BenchError):
    """A plan with more events than the wire can number (an input error: exit 2)."""

    exit_code = EXIT_USAGE


def _other_plan(run: int, board_plan: int, plan: int) -> str:
    return (
        f"the board's run {run:#010x} is of plan {board_plan:016x}, this plan is "
        f"{plan:016x}: not the same plan, nothing resumed (start it anew, without --resume)"
    )


@dataclass(slots=True)
class RunResult:
    """What streaming one plan achieved.

    Poses are (x mm, y mm, α °).  ``max_position_error`` (mm) and
    ``max_heading_error_deg`` are the largest differences between the planned
    pose after step ``seq`` and the pose the board reported in its ack of
    ``seq``, over all acks.
    """

    run_id: int
    steps: int  # steps in the plan (or left to send, when resuming)
    sent: int = 0  # step transmissions, resends included
    acknowledged: int = 0  # distinct events acknowledged
    resent: int = 0  # step retransmissions (sent = distinct steps sent + resent)
    resends: int = 0  # go-back events (timeouts, gaps, re-syncs)
    syncs: int = 0
    keepalives: int = 0  # Syncs of the last ack that only renew the lease
    messages: int = 0  # Steps/Sync messages sent
    acks: int = 0
    telemetry: int = 0
    heartbeats: int = 0
    rejects: Counter[str] = field(default_factory=Counter)
    pauses: int = 0  # waits for a board to appear (at the start) or to come back
    board_id: int = 0  # the board this run is bound to (the first that answered)
    foreign: int = 0  # messages of another board on the bench, ignored
    stopped: bool = False  # the run ended by a Stop (ours on an interrupt, or another's)
    planned_pose: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    measured_pose: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    max_position_error: float = 0.0
    max_heading_error_deg: float = 0.0
    elapsed_s: float = 0.0  # from the call to the last ack (plan conversion, board wait included)
    latencies_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    last_acked_seq: int = -1

    @property
    def complete(self) -> bool:
        return self.acknowledged == self.steps

    @property
    def steps_per_s(self) -> float:
        return self.acknowledged / self.elapsed_s if self.elapsed_s > 0 else math.nan

    def latency_percentile_s(self, q: float) -> float:
        """The ``q``-th percentile (0..100) of the step → ack latency (s)."""
        done = self.latencies_s[~np.isnan(self.latencies_s)]
        return float(np.percentile(done, q)) if len(done) else math.nan

    @property
    def last_ack(self) -> Sync:
        """The last acknowledged state, as the ``Sync`` that resumes from it."""
        x, y, a = self.measured_pose
        return Sync(self.run_id, self.last_acked_seq, x, y, a)

    def summary(self) -> str:
        """A few human lines (for the command line)."""
        px, py, pa = self.planned_pose
        mx, my, ma = self.measured_pose
        rejects = ", ".join(f"{code} {n}" for code, n in sorted(self.rejects.items())) or "none"
        at = "" if self.complete else f" after step {self.last_acked_seq} (the last acknowledged)"
        return "\n".join(
            [
                f"run {self.run_id:#010x}: {self.acknowledged}/{self.steps} events acknowledged, "
                f"{self.sent} sent ({self.resent} resent in {self.resends} resends), "
                f"rejects: {rejects}",
                f"planned pose  x={px:.6f} y={py:.6f} α={pa:.6f}°{at}",
                f"measured pose x={mx:.6f} y={my:.6f} α={ma:.6f}°",
                f"largest difference: {self.max_position_error:.3g} mm, "
                f"{self.max_heading_error_deg:.3g}°",
                f"{self.elapsed_s:.3f} s, {self.steps_per_s:,.0f} events/s, step→ack latency "
                f"p50 {self.latency_percentile_s(50) * 1e6:,.0f} µs "
                f"p99 {self.latency_percentile_s(99) * 1e6:,.0f} µs",
            ]
        )


def new_run_id() -> int:
    """A random, non-zero 32-bit run id (0 means "no run")."""
    return secrets.randbelow(0xFFFF_FFFF) + 1


def angle_diff_deg(a: float, b: float) -> float:
    """|a − b| on the circle (°, in [0, 180])."""
    d = (a - b) % 360.0
    return min(d, 360.0 - d)


def plan_steps(plan: Plan) -> list[Step]:
    """The wire steps of ``plan``, built from its columns at once (~0.3 µs a step)."""
    return list(
        map(
            Step,
            range(len(plan)),
            plan.kind.tolist(),
            plan.actuator.tolist(),
            plan.direction.tolist(),
            plan.theta_deg.tolist(),
            plan.ds.tolist(),
            plan.x.tolist(),
            plan.y.tolist(),
            plan.alpha_deg.tolist(),
        )
    )


def board_state(transport: Transport, timeout: float) -> Heartbeat:
    """The board's next heartbeat (its run and last executed step), waiting ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        msg = transport.recv(remaining)
        if isinstance(msg, Heartbeat) and msg.role == Role.BOARD:
            return msg
    raise BenchError(
        f"no board heartbeat on bench {transport.bench!r} within {timeout:g} s; "
        "is `piezoviz board` running?"
    )


def resume_point(plan: Plan, heartbeat: Heartbeat, fingerprint: int | None = None) -> Sync:
    """Where to resume ``plan`` on the board that sent ``heartbeat``.

    The board keeps its run (a planner that crashed leaves it as it was; a Stop
    leaves it stopped), so the resume point is its own last step; the pose sent is
    the plan's there, and a board at that step keeps its own (a ``Sync`` never
    moves a board back).  The Sync is an explicit resume carrying the plan's
    fingerprint (``fingerprint``, computed when not given): a board whose run is
    of another plan is refused here (:class:`OtherPlanError`) before anything is
    sent, and refuses it itself too.
    """
    if heartbeat.run == 0 or heartbeat.seq < 0:
        raise BenchError("the board has no run to resume (it is fresh): run the plan anew")
    fp = plan_fingerprint(plan) if fingerprint is None else fingerprint
    if heartbeat.plan and heartbeat.plan != fp:
        raise OtherPlanError(_other_plan(heartbeat.run, heartbeat.plan, fp))
    if heartbeat.seq >= len(plan):
        raise OtherPlanError(
            f"the board is at step {heartbeat.seq} of run {heartbeat.run:#x}, beyond this "
            f"plan's {len(plan)} events: not the same plan?"
        )
    k = heartbeat.seq
    return Sync(
        heartbeat.run,
        k,
        float(plan.x[k]),
        float(plan.y[k]),
        float(plan.alpha_deg[k]),
        plan=fp,
        resume=True,
    )


def stream_plan(
    plan: Plan,
    transport: Transport,
    *,
    window: int = DEFAULT_WINDOW,
    batch: int = DEFAULT_BATCH,
    ack_timeout: float = DEFAULT_ACK_TIMEOUT_S,
    resend_limit: int = DEFAULT_RESEND_LIMIT,
    board_timeout: float = DEFAULT_BOARD_TIMEOUT_S,
    run_id: int | None = None,
    resume: Sync | None = None,
    observer: Callable[[Message], None] | None = None,
    on_note: Callable[[str], None] | None = None,
    linger: float = 0.0,
    fingerprint: int | None = None,
    on_resend: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Stream ``plan`` to the board on ``transport`` (role planner) and wait for every ack.

    ``window``: most steps unacknowledged at once; ``batch``: steps per message;
    ``ack_timeout`` (s): resend when no ack advances for this long;
    ``resend_limit``: resends in a row without progress before giving up;
    ``board_timeout`` (s): longest wait for a board (to appear, to come back,
    to say anything); ``run_id``: the run's id (random by default);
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
    if window < 1 or batch < 1:
        raise ValueError(f"window and batch must be >= 1 (got {window}, {batch})")
    if ack_timeout <= 0 or board_timeout <= 0 or resend_limit < 0:
        raise ValueError("ack_timeout and board_timeout must be > 0, resend_limit >= 0")
    if len(plan) == 0:
        raise ValueError("the plan has no events")
    if resume is None and plan.kind[0] != KIND_START:
        raise ValueError(
            "a plan begins with its start event (which places the robot); "
            "to continue one from a later step, pass resume=Sync(...)"
        )
    last = plan.first + len(plan) - 1
    if transport.max_seq is not None and last > transport.max_seq:
        raise TooLongError(
            f"the plan's events run to #{last:,}, but a run on {transport.name} numbers its "
            f"steps up to #{transport.max_seq:,} (its board messages carry 24-bit sequence "
            "numbers): plan a shorter path (fewer, longer steps) or run it over zenoh"
        )
    return _Streamer(
        plan,
        transport,
        window=min(window, len(plan)),
        batch=min(batch, window),
        ack_timeout=ack_timeout,
        resend_limit=resend_limit,
        board_timeout=board_timeout,
        run_id=resume.run if resume is not None else (run_id or new_run_id()),
        resume=resume,
        observer=observer,
        on_note=on_note,
        on_resend=on_resend,
        fingerprint=plan_fingerprint(plan) if fingerprint is None else fingerprint,
    ).run(linger)


class _Streamer:
    """The state of one :func:`stream_plan` call."""

    def __init__(
        self,
        plan: Plan,
        transport: Transport,
        *,
        window: int,
        batch: int,
        ack_timeout: float,
        resend_limit: int,
        board_timeout: float,
        run_id: int,
        resume: Sync | None,
        observer: Callable[[Message], None] | None,
        on_note: Callable[[str], None] | None,
        on_resend: Callable[[int, int], None] | None,
        fingerprint: int,
    ) -> None:
        self.t0 = time.monotonic()
        self.fingerprint = fingerprint  # elapsed counts the conversion of the plan too
        self.plan, self.transport = plan, transport
        self.window, self.batch = window, batch
        self.ack_timeout, self.resend_limit, self.board_timeout = (
            ack_timeout,
            resend_limit,
            board_timeout,
        )
        self.run_id = run_id
        self.observer, self.on_note, self.on_resend = observer, on_note, on_resend
        n = len(plan)
        self.n = n
        self.steps = plan_steps(plan)
        self.px, self.py, self.pa = plan.x.tolist(), plan.y.tolist(), plan.alpha_deg.tolist()
        self.sent_at = np.full(n, math.nan)
        self.latency = np.full(n, math.nan)
        first = -1 if resume is None else resume.seq
        if not -1 <= first < n:
            raise ValueError(f"resume seq {first} is outside the plan (0..{n - 1})")
        self.first = first  # acknowledged before this call
        self.acked = first  # highest acknowledged seq
        self.next = first + 1  # next seq to send
        self.high = first + 1  # every seq below was sent at least once
        self.last_pose: tuple[float, float, float] | None = (
            None if resume is None else (resume.x, resume.y, resume.alpha_deg)
        )
        # Sent before the next steps: a new run begins with a Sync that names its plan.
        self.pending_sync: Sync | None = resume if resume is not None else self.first_sync()
        self.resuming = resume is not None
        self.result = RunResult(run_id, n - 1 - first)
        self.result.planned_pose = plan.final_pose()
        if resume is not None:
            self.result.measured_pose = (resume.x, resume.y, resume.alpha_deg)
            self.result.last_acked_seq = resume.seq
        self.last_rewind = -math.inf
        self.last_resync = -math.inf  # the last rewind that re-synchronised the board
        self.failures = 0  # resends in a row without progress
        self.srtt = 0.0  # smoothed step → ack latency (s)
        self.progress_at = self.heard_at = self.alive_checked = time.monotonic()
        self.sent_last = self.progress_at  # when a Steps/Sync last went out
        self.other_run = 0  # the last other run the board was heard in
        self.bound_heard_at = self.progress_at  # when the bound board last said anything
        self.accepted = False  # the board acknowledged something of this run
        self.released = False

    # -- helpers -------------------------------------------------------------------
    def first_sync(self) -> Sync:
        """What begins the run on a board: before step 0, at the plan's start, its plan."""
        return Sync(self.run_id, -1, self.px[0], self.py[0], self.pa[0], plan=self.fingerprint)

    def keepalive(self) -> Sync:
        """A Sync of the last ack (before any, the run's first): changes nothing on the
        board, renews the lease."""
        if self.last_pose is None:
            return self.first_sync()
        return Sync(self.run_id, self.acked, *self.last_pose, plan=self.fingerprint)

    def stop_board(self) -> None:
        """Interrupted: stop the board (our run only) and say where it stopped.

        Best effort, within half a second: the board halts at its next step boundary
        whether or not its answer arrives here.
        """
        with contextlib.suppress(TransportError):
            self.transport.send(Stop(self.run_id))
            self.result.stopped = True
            deadline = time.monotonic() + 0.5
            while (remaining := deadline - time.monotonic()) > 0:
                msg = self.transport.recv(remaining)
                if (
                    isinstance(msg, Heartbeat)
                    and msg.run == self.run_id
                    and msg.status == Status.STOPPED
                ):
                    self.note(
                        f"stopped the board of bench {self.transport.bench} at step {msg.seq}"
                    )
                    return
            self.note(f"sent Stop to bench {self.transport.bench} (no answer within 0.5 s)")

    def note(self, text: str) -> None:
        if self.on_note is not None:
            self.on_note(text)

    def fail(self, message: str) -> BenchError:
        self.finish()
        self.release()
        return BenchError(message, self.result)

    def release(self) -> None:
        """Tell the board this run is over (an empty batch): it frees the bench at once.

        Best effort: a lost release only means the board's lease runs out instead.
        """
        if self.released:
            return
        self.released = True
        with contextlib.suppress(TransportError):
            self.transport.send(Steps(self.run_id, []))

    def busy(self, msg: Reject) -> BenchError:
        """The error of a run refused because another run holds the board."""
        other = self.other_run
        if not other:  # CAN carries no detail: learn the holder from the board's heartbeat
            deadline = time.monotonic() + 0.5
            while not other and (remaining := deadline - time.monotonic()) > 0:
                heard = self.transport.recv(remaining)
                if isinstance(heard, Heartbeat | Ack | Telemetry) and heard.run != self.run_id:
                    other = heard.run
        holder = f"run {other:#010x}" if other else "another run"
        return self.fail(
            f"bench {self.transport.bench} is busy: {holder} is in progress; wait for it or stop it"
        )

    def finish(self) -> None:
        r = self.result
        r.latencies_s = self.latency[self.first + 1 :]
        r.acknowledged = self.acked - self.first
        r.last_acked_seq = self.acked
        if not r.elapsed_s:  # a failed run too: its rate is over the time it ran
            r.elapsed_s = time.monotonic() - self.t0
        if self.acked < self.n - 1:  # stopped short: planned is where the plan was at the last ack
            r.planned_pose = (
                (float(self.px[self.acked]), float(self.py[self.acked]), float(self.pa[self.acked]))
                if self.acked >= 0
                else (math.nan, math.nan, math.nan)
            )

    def wait_for_board(self, why: str, *, quiet_s: float = 0.0) -> None:
        """Block until the transport sees a board (if it can tell), at most board_timeout.

        Says so (``on_note``) once the wait has lasted ``quiet_s`` s: discovery
        at the start takes a few ms and is not news; a lost board is.
        """
        if self.transport.peer_alive() is not False:
            return
        self.result.pauses += 1
        start = time.monotonic()
        deadline = start + self.board_timeout
        said = False
        while self.transport.peer_alive() is False:
            now = time.monotonic()
            if not said and now - start >= quiet_s:
                said = True
                self.note(
                    f"{why}: waiting up to {self.board_timeout:g} s for a board on "
                    f"{self.transport.bench!r}"
                )
            if now >= deadline:
                raise self.fail(
                    f"no board on bench {self.transport.bench!r} within {self.board_timeout:g} s "
                    f"({self.acked + 1}/{self.n} events acknowledged); is `piezoviz board` running?"
                )
            msg = self.transport.recv(0.01)
            if msg is not None:
                self.dispatch(msg, time.monotonic())
        if said:
            self.note(f"board on {self.transport.bench!r} is up")

    def rewind(self, now: float, *, sync: bool) -> None:
        """Go back to the first unacknowledged step (and re-sync the board first if asked)."""
        if sync and self.acked >= 0 and self.last_pose is not None:
            self.pending_sync = self.keepalive()
        elif sync:
            self.pending_sync = self.first_sync()  # nothing acknowledged: begin anew
        if self.next - self.acked - 1 or self.pending_sync is not None:
            self.result.resends += 1
        self.next = self.acked + 1
        self.last_rewind = now
        if sync:
            self.last_resync = now

    # -- receiving -------------------------------------------------------------------
    def dispatch(self, msg: Message, now: float) -> None:  # noqa: PLR0912  one branch per message kind of the bench protocol
        """Take one message from the board."""
        r = self.result
        if isinstance(msg, RunInfo):  # a planner's announcement (for monitors): not the board
            return
        if not isinstance(msg, Steps | Sync | Stop) and msg.board:
            if not r.board_id and isinstance(msg, Ack | Reject) and msg.run == self.run_id:
                r.board_id = msg.board  # bound to the board that answered first
            elif r.board_id and msg.board != r.board_id:
                if now - self.bound_heard_at < BOARD_SILENT_S:
                    r.foreign += 1
                    if r.foreign == 1:
                        self.note(
                            f"another board ({msg.board:#010x}) is on bench "
                            f"{self.transport.bench}: ignoring it, this run is bound to board "
                            f"{r.board_id:#010x}"
                        )
                    return
                self.note(
                    f"board {r.board_id:#010x} silent for {BOARD_SILENT_S:g} s: this run is "
                    f"now bound to board {msg.board:#010x}"
                )
                r.board_id = 0 if not isinstance(msg, Ack | Reject) else msg.board
            if msg.board == r.board_id:
                self.bound_heard_at = now
        if self.observer is not None:
            self.observer(msg)
        if isinstance(msg, Ack | Telemetry | Heartbeat) and msg.run not in (0, self.run_id):
            self.other_run = msg.run
        if isinstance(msg, Ack):
            if msg.run == self.run_id:
                self.on_ack(msg, now)
        elif isinstance(msg, Reject):
            if msg.run == self.run_id:
                self.on_reject(msg, now)
        elif isinstance(msg, Telemetry):
            r.telemetry += 1
            if msg.run == self.run_id and msg.seq > self.acked:
                # The board reports a step beyond the last ack in progress: it is working
                # (a slow disk under its state file, a long step: its announced end).
                self.progress_at = max(self.progress_at, now + max(msg.eta_s, 0.0))
        elif isinstance(msg, Heartbeat):
            r.heartbeats += 1
            # (before the board acknowledged this planner, a resumed run is still stopped)
            if msg.run == self.run_id and msg.status == Status.STOPPED and self.accepted:
                raise self.stopped(msg.seq)
            if msg.run == self.run_id and msg.status == Status.FAULT:
                raise self.fail(
                    f"the board of bench {self.transport.bench} reports a fault after step "
                    f"{msg.seq}: it executes nothing more (its own output says why)"
                )
        self.heard_at = now

    def stopped(self, seq: int) -> BenchError:
        """The error of a run whose board was stopped (by `piezoviz stop`, or its lease)."""
        self.result.stopped = True
        return self.fail(
            f"the board of bench {self.transport.bench} was stopped at step {seq} of run "
            f"{self.run_id:#010x}; `piezoviz run --resume` continues it"
        )

    def on_ack(self, msg: Ack, now: float) -> None:
        r = self.result
        r.acks += 1
        self.accepted = True
        seq = min(msg.seq, self.n - 1)
        if seq > self.acked:
            lo = self.acked + 1
            self.latency[lo : seq + 1] = now - self.sent_at[lo : seq + 1]
            self.srtt += 0.125 * (float(self.latency[seq]) - self.srtt)
            self.acked = seq
            self.next = max(self.next, seq + 1)
            self.failures = 0
            # (a long step's announced end may be later: telemetry and acks travel apart)
            self.progress_at = max(self.progress_at, now)
        if seq < 0:
            return
        if seq == self.acked:  # the newest state (a stale ack says nothing new)
            self.last_pose = (msg.x, msg.y, msg.alpha_deg)
            r.measured_pose = self.last_pose
        r.max_position_error = max(
            r.max_position_error, math.hypot(msg.x - self.px[seq], msg.y - self.py[seq])
        )
        r.max_heading_error_deg = max(
            r.max_heading_error_deg, angle_diff_deg(msg.alpha_deg, self.pa[seq])
        )

    def on_reject(self, msg: Reject, now: float) -> None:
        self.result.rejects[msg.code] += 1
        if msg.code == RejectCode.GAP:
            # Stale: sent before the last rewind, or within a round trip of it.
            stale = (
                not 0 <= msg.seq < self.n
                or not self.sent_at[msg.seq] >= self.last_rewind
                or now - self.last_rewind < 2.0 * self.srtt
            )
            if not stale and msg.seq > self.acked:
                self.note(f"board missed steps before {msg.seq}: resending from {self.acked + 1}")
                self.rewind(now, sync=False)
        elif msg.code == RejectCode.UNKNOWN_RUN:
            if now - self.last_resync > self.ack_timeout / 4:  # once per burst of refusals
                self.note(f"board does not know run {self.run_id:#x}: re-syncing at {self.acked}")
                self.rewind(now, sync=True)
        elif msg.code == RejectCode.BUSY:
            raise self.busy(msg)
        elif msg.code == RejectCode.STOPPED:
            raise self.stopped(self.acked)
        elif msg.code == RejectCode.OTHER_PLAN:
            self.finish()
            self.release()
            raise OtherPlanError(
                f"the board refused to resume run {self.run_id:#010x} with plan "
                f"{self.fingerprint:016x}: its run is of another plan ({msg.detail or 'refused'})",
                self.result,
            )
        elif msg.code == RejectCode.STALE_RUN:
            raise self.fail(
                f"the board on bench {self.transport.bench} has left run {self.run_id:#010x} "
                "for another run (this planner was silent for longer than the board's lease?)"
            )
        else:
            raise self.fail(f"board refused step {msg.seq}: {msg.code}: {msg.detail}")

    # -- the loop -------------------------------------------------------------------------
    def run(self, linger: float = 0.0) -> RunResult:
        r, t0 = self.result, self.t0
        try:
            self.loop()
        except (KeyboardInterrupt, SystemExit):
            self.stop_board()  # Ctrl-C or SIGTERM: nothing more of this run moves
            self.finish()
            raise
        except BaseException:
            self.release()  # a run that stops for any reason frees the bench
            raise
        r.elapsed_s = time.monotonic() - t0
        self.finish()
        self.release()
        self.linger(linger)
        return r

    def loop(self) -> None:  # noqa: PLR0912, PLR0915  send, wait, resend and stop of go-back-N in one loop
        """Stream until every step is acknowledged (or raise :class:`BenchError`)."""
        transport, r = self.transport, self.result
        send, recv, steps = transport.send, transport.recv, self.steps
        self.progress_at = self.heard_at = self.alive_checked = time.monotonic()
        self.wait_for_board("starting", quiet_s=0.5)
        # What this run is, for whoever records it (a monitor plans it again from this).
        send(run_info(self.plan, self.run_id, self.fingerprint))
        r.messages += 1
        last = self.n - 1
        while self.acked < last:
            now = time.monotonic()
            if self.pending_sync is not None:
                send(self.pending_sync)
                r.syncs += 1
                r.messages += 1
                self.pending_sync = None
                self.sent_last = now
            # Fill the window; until the board has taken the run, one batch only (a busy
            # board refuses one batch, not a window of them).
            limit = min(self.acked + 1 + (self.window if self.accepted else self.batch), self.n)
            if self.resuming and not self.accepted:
                limit = self.next  # a resume's Sync is acknowledged before any step goes
            while self.next < limit:
                hi = min(self.next + self.batch, limit)
                send(Steps(self.run_id, steps[self.next : hi]))
                self.sent_at[self.next : hi] = now
                r.sent += hi - self.next
                if self.next < self.high:  # a go-back: these were sent before
                    again = min(hi, self.high)
                    r.resent += again - self.next
                    if self.on_resend is not None:
                        self.on_resend(steps[self.next].seq, steps[again - 1].seq + 1)
                self.high = max(self.high, hi)
                r.messages += 1
                self.next = hi
                self.sent_last = now
            # Wait for what the board says (checking on the board every LIVENESS_CHECK_S);
            # drain what is queued.
            timeout = max(0.0, min(LIVENESS_CHECK_S, self.progress_at + self.ack_timeout - now))
            msg = recv(timeout)
            while msg is not None:
                self.dispatch(msg, time.monotonic())
                if self.acked >= last or self.pending_sync is not None:
                    break
                msg = recv(0.0)
            if self.acked >= last:
                break
            now = time.monotonic()
            if now - self.sent_last >= KEEPALIVE_S:
                # Renew the lease: a Sync of the last ack changes nothing on the board.
                send(self.keepalive())
                r.keepalives += 1
                r.messages += 1
                self.sent_last = now
            if now - self.alive_checked >= LIVENESS_CHECK_S:
                self.alive_checked = now
                if transport.peer_alive() is False:  # a board crash: pause, then re-sync
                    self.result.board_id = 0  # bound to whichever board answers next
                    self.wait_for_board("board lost")
                    self.progress_at = now = time.monotonic()
                    self.rewind(now, sync=True)
                    continue
            if now - self.progress_at < self.ack_timeout:
                continue
            # No progress for ack_timeout.
            if now - self.heard_at >= self.board_timeout:
                raise self.fail(
                    f"the board on bench {transport.bench!r} said nothing for "
                    f"{self.board_timeout:g} s ({self.acked + 1}/{self.n} events acknowledged)"
                )
            if self.failures >= self.resend_limit:
                raise self.fail(
                    f"step {self.acked + 1} not acknowledged after {self.failures} resends "
                    f"({self.ack_timeout:g} s apart) on bench {transport.bench!r}"
                )
            self.failures += 1
            self.note(f"no ack for {self.ack_timeout:g} s: resending from step {self.acked + 1}")
            self.progress_at = now
            self.rewind(now, sync=False)

    def linger(self, seconds: float) -> None:
        """Dispatch what the board still says, until its idle telemetry of the last step."""
        end = time.monotonic() + seconds
        while (remaining := end - time.monotonic()) > 0:
            msg = self.transport.recv(remaining)
            if msg is None:
                return
            self.dispatch(msg, time.monotonic())
            if (
                isinstance(msg, Telemetry)
                and msg.run == self.run_id
                and msg.seq == self.n - 1
                and msg.status == Status.IDLE
            ):
                return
