"""A conformance kit for driver boards: does the board on a bench keep the bench protocol?

Each check is a small function over a planner-role :class:`~transports.base.Transport`
that drives the board with a few short runs of its own and returns a
:class:`Outcome`: its name, pass or fail, and what it saw.  :func:`run_checks`
runs them in order (:data:`CHECKS`); ``piezoviz conformance`` prints one line
per check.  What is checked is what ``docs/protocol.md`` promises a planner:

* ``heartbeat``: board heartbeats come at the period (0.2 s), never a gap a
  planner would take for a dead board (:data:`~transports.can.HEARTBEAT_TIMEOUT_S`);
* ``in-order-acks``: acks are cumulative and in order, and an ack of step k
  carries the pose *after* step k (a board that acks before it executes fails);
* ``idempotent-resend``: steps sent again are acknowledged again, never
  executed again, and only the new steps of an overlapping batch run;
* ``gap-refused``: a step beyond the next expected one is refused as ``gap``
  and changes nothing; the missing step then completes the run;
* ``busy-while-leased``: a second run is refused as ``busy`` while the first
  holds the board, and accepted once the first released it;
* ``unknown-run-refused``: steps of a run that never began (no start step), and
  of run id 0, are refused as ``unknown-run`` and acknowledged never;
* ``stop-within-one-step``: a Stop sent while a batch runs halts the board
  within the step in progress; it says ``stopped`` with its last step, executes
  nothing more and refuses the run's steps as ``stopped`` until an explicit
  resume, which continues the run;
* ``resume-other-plan-refused``: a resume with another plan's fingerprint is
  refused as ``other-plan`` and stops the run (the steps behind it are refused
  as ``stopped``); the same plan resumes;
* ``garbage-survived``: after a burst of frames or payloads that are not
  messages (wrong lengths, unknown ids, extended and remote frames, random
  bytes, messages on the wrong key), the board still executes a run correctly;
* ``one-board-id``: everything the board said carries one board id, never 0.

A run that ends with an exception (Ctrl-C) sends a Stop before it releases the
board.

Safe for hardware: every run places the robot with a ``start`` step at
:attr:`Settings.origin` (no motion) and then only turns of
:attr:`Settings.turn_deg` (ccw then back cw) and moves of
:attr:`Settings.move_mm`, one actuator after another, so the robot stays
within a fraction of a millimetre and a few degrees of the origin;
:func:`describe_motion` says so in numbers before anything is sent.  The
expected poses come from the paper's kinematics (a turn changes α, a move of
actuator j slides Δs along α + β·(j − 1)), computed here independently of the
virtual board.
"""

from __future__ import annotations

import math
import secrets
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Final

from transports.base import Transport
from transports.messages import (
    DIR_CCW,
    DIR_CW,
    DIR_NONE,
    KIND_MOVE,
    KIND_ROTATE,
    KIND_START,
    Ack,
    Heartbeat,
    Message,
    Reject,
    Step,
    Steps,
    Stop,
    Sync,
    Telemetry,
)
from transports.protocol import NO_RUN, RejectCode, Role, Status

__all__ = [
    "CHECKS",
    "Garbage",
    "Outcome",
    "Probe",
    "Settings",
    "describe_motion",
    "probe_poses",
    "probe_steps",
    "run_checks",
]

#: The heartbeat period a board keeps (s), and the silence after which a planner
#: takes it for dead (s): three periods (see transports.can).
HEARTBEAT_PERIOD_S: Final = 0.2
HEARTBEAT_LOST_S: Final = 0.6
#: The most steps any check sends in one run.
MAX_RUN_STEPS: Final = 9
#: The Stop check sends steps 3..this in one batch and stops it on the way.
STOP_BATCH_LAST: Final = 8

#: Puts garbage on the wire; returns what it put, in a few words.
Garbage = Callable[[], str]
Pose = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Settings:
    """What the checks move and how long they wait.

    ``actuators``: the board's c; ``origin``: the pose every run's start step
    places the robot at (x mm, y mm, α °); ``turn_deg``, ``move_mm``: each
    turn and move; ``reply_s``: the longest wait for an answer; ``settle_s``:
    how long "nothing happens" is watched (no ack of a refused run);
    ``listen_s``: how long heartbeats are timed; ``tolerance_mm``,
    ``tolerance_deg``: how far an acknowledged pose may be from the expected
    one (a real board's own model may round); ``heartbeat_lost_s``: the longest
    silence allowed between heartbeats (a planner's limit).
    """

    actuators: int = 3
    origin: Pose = (0.0, 0.0, 0.0)
    turn_deg: float = 5.0
    move_mm: float = 0.1
    reply_s: float = 2.0
    settle_s: float = 0.3
    listen_s: float = 1.2
    tolerance_mm: float = 0.01
    tolerance_deg: float = 0.1
    heartbeat_lost_s: float = HEARTBEAT_LOST_S

    def __post_init__(self) -> None:
        if not 1 <= self.actuators <= 15:
            raise ValueError(f"actuators must be 1..15, not {self.actuators}")
        if not (0 < self.turn_deg <= 90 and 0 < self.move_mm <= 10):
            raise ValueError("turns must be in (0, 90] °, moves in (0, 10] mm")
        if min(self.reply_s, self.settle_s, self.listen_s) <= 0:
            raise ValueError("reply, settle and listen times must be > 0 s")


@dataclass(frozen=True, slots=True)
class Outcome:
    """One check's result: ``seen`` says what the board did, in one line."""

    name: str
    passed: bool
    seen: str

    def line(self) -> str:
        return f"{'pass' if self.passed else 'FAIL'}  {self.name:<20} {self.seen}"


# -- the motion: a zig-zag that stays near the origin ----------------------------------------
def probe_steps(settings: Settings, first: int, last: int) -> list[Step]:
    """Steps ``first..last`` of a conformance run: 0 is the start at the origin; odd
    steps turn by ``turn_deg`` (ccw, then back cw), even ones move ``move_mm`` on
    actuator 1, 2, 3, … in turn.  Each carries its planned pose after it."""
    poses = probe_poses(settings, last)
    steps = []
    for seq in range(first, last + 1):
        x, y, a = poses[seq]
        if seq == 0:
            steps.append(Step(0, KIND_START, 0, DIR_NONE, 0.0, 0.0, x, y, a))
        elif seq % 2:
            direction = DIR_CCW if seq % 4 == 1 else DIR_CW
            steps.append(Step(seq, KIND_ROTATE, 1, direction, settings.turn_deg, 0.0, x, y, a))
        else:
            actuator = seq // 2 % settings.actuators + 1
            steps.append(Step(seq, KIND_MOVE, actuator, DIR_NONE, 0.0, settings.move_mm, x, y, a))
    return steps


def probe_poses(settings: Settings, last: int) -> list[Pose]:
    """The pose after each step 0..``last`` of :func:`probe_steps` (the paper's kinematics)."""
    x, y, a = settings.origin
    a %= 360.0
    beta = 360.0 / settings.actuators
    poses = [(x, y, a)]
    for seq in range(1, last + 1):
        if seq % 2:
            a = (a + (settings.turn_deg if seq % 4 == 1 else -settings.turn_deg)) % 360.0
        else:
            axis = math.radians(a + beta * (seq // 2 % settings.actuators))
            x, y = x + settings.move_mm * math.cos(axis), y + settings.move_mm * math.sin(axis)
        poses.append((x, y, a))
    return poses


def describe_motion(settings: Settings, bench: str, checks: int = 0) -> str:
    """What the checks will move, in numbers (printed before anything is sent)."""
    poses = probe_poses(settings, MAX_RUN_STEPS)
    x0, y0, a0 = settings.origin
    reach = max(math.hypot(x - x0, y - y0) for x, y, _ in poses)
    swing = max(_angle_diff(a, a0 % 360.0) for _, _, a in poses)
    return (
        f"conformance on bench {bench}: {_count(checks or len(CHECKS), 'check')}, each in runs "
        f"of at most {MAX_RUN_STEPS} steps that place the robot at x={x0:g} mm, y={y0:g} mm, "
        f"α={a0:g}° (a start step: no motion), then turn {settings.turn_deg:g}° "
        f"(ccw, then back cw) and move {settings.move_mm:g} mm on actuators "
        f"1..{settings.actuators} in turn: at most {_up(reach):g} mm from there and "
        f"{_up(swing):g}° off its heading"
    )


def _up(value: float) -> float:
    """``value`` rounded *up* to three significant digits (a bound never understated)."""
    if value <= 0:
        return 0.0
    unit = 10.0 ** (math.floor(math.log10(value)) - 2)
    return float(f"{math.ceil(value / unit - 1e-9) * unit:.3g}")


def _count(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def _angle_diff(a: float, b: float) -> float:
    d = (a - b) % 360.0
    return min(d, 360.0 - d)


# -- the planner's side of a check ----------------------------------------------------------
@dataclass(slots=True)
class Probe:
    """A planner endpoint that remembers everything the board said (with its time)."""

    transport: Transport
    settings: Settings
    garbage: Garbage | None = None
    heard: list[tuple[float, Message]] = field(default_factory=list)

    def send(self, msg: Message) -> None:
        self.transport.send(msg)

    def listen(self, seconds: float) -> list[Message]:
        """Everything heard for ``seconds``."""
        return list(self._receive(seconds))

    def wait(
        self, match: Callable[[Message], bool], seconds: float | None = None
    ) -> Message | None:
        """The first message that ``match``es within ``seconds`` (default: reply_s)."""
        for msg in self._receive(self.settings.reply_s if seconds is None else seconds):
            if match(msg):
                return msg
        return None

    def _receive(self, seconds: float) -> Iterator[Message]:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            msg = self.transport.recv(left)
            if msg is None:
                return
            self.heard.append((time.monotonic(), msg))
            yield msg

    def new_run(self) -> Run:
        return Run(self, secrets.randbelow(0xFFFF_FFFE) + 1)


@dataclass(slots=True)
class Run:
    """One run of a check: sends probe steps, waits for their acks, releases the board."""

    probe: Probe
    run: int
    acks: list[Ack] = field(default_factory=list)

    def send(self, first: int, last: int) -> None:
        self.probe.send(Steps(self.run, probe_steps(self.probe.settings, first, last)))

    def ack_of(self, seq: int, seconds: float | None = None) -> Ack | None:
        """The first ack of this run that covers ``seq`` (acks on the way are kept)."""

        def covers(msg: Message) -> bool:
            if isinstance(msg, Ack) and msg.run == self.run:
                self.acks.append(msg)
                return msg.seq >= seq
            return False

        msg = self.probe.wait(covers, seconds)
        return msg if isinstance(msg, Ack) else None

    def step(self, first: int, last: int) -> Ack | None:
        """Send steps ``first..last`` and wait for the ack of ``last``."""
        self.send(first, last)
        return self.ack_of(last)

    def reject(self, seconds: float | None = None) -> Reject | None:
        msg = self.probe.wait(lambda m: isinstance(m, Reject) and m.run == self.run, seconds)
        return msg if isinstance(msg, Reject) else None

    def refused(self, code: RejectCode, seq: int | None = None) -> str | None:
        """Wait for this run's next refusal: None if it is ``code`` (of step ``seq``),
        else what came instead."""
        got = self.reject()
        if got is not None and got.code == code and seq in (None, got.seq):
            return None
        want = f"{code}" + ("" if seq is None else f" of step {seq}")
        return f"expected {want}, got " + (
            "nothing" if got is None else f"{got.code} of step {got.seq}"
        )

    def acks_heard(self) -> list[Ack]:
        """Every ack of this run heard so far."""
        return [m for _, m in self.probe.heard if isinstance(m, Ack) and m.run == self.run]

    def release(self) -> None:
        """End of run: the empty batch that releases the board's lease."""
        self.probe.send(Steps(self.run, []))

    def pose_error(self, ack: Ack) -> str | None:
        """Why ``ack``'s pose is not the pose after its step (None when it is), and
        which earlier step's pose it is, if any (an ack before the execution)."""
        s = self.probe.settings
        if not 0 <= ack.seq <= MAX_RUN_STEPS:
            return f"an ack of step {ack.seq}, which was never sent"
        poses = probe_poses(s, ack.seq)

        def off(pose: Pose) -> tuple[float, float]:
            return math.hypot(ack.x - pose[0], ack.y - pose[1]), _angle_diff(ack.alpha_deg, pose[2])

        def close(pose: Pose) -> bool:
            off_mm, off_deg = off(pose)
            return off_mm <= s.tolerance_mm and off_deg <= s.tolerance_deg

        x, y, a = poses[ack.seq]
        if close((x, y, a)):
            return None
        off_mm, off_deg = off((x, y, a))
        earlier = [k for k in range(ack.seq) if close(poses[k])]
        why = (
            f"the pose after step {earlier[-1]}: acknowledged before it was executed"
            if earlier
            else "no step's pose: slip (--tolerance), other actuators (--actuators), or twice?"
        )
        return (
            f"the ack of step {ack.seq} says x={ack.x:.6g} y={ack.y:.6g} α={ack.alpha_deg:.6g}°, "
            f"but step {ack.seq} ends at x={x:.6g} y={y:.6g} α={a:.6g}° "
            f"({off_mm:.3g} mm, {off_deg:.3g}° off; {why})"
        )

    def __enter__(self) -> Run:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if exc_type is not None:  # interrupted (Ctrl-C) or failed: halt the robot first
            self.probe.send(Stop(self.run))
        self.release()


def _no_ack(run: Run, what: str, seq: int) -> str:
    """No ack of ``seq``: say so, and what the board refused of the run meanwhile."""
    text = f"no ack of {what} step {seq} within {run.probe.settings.reply_s:g} s"
    if run.probe.transport.peer_alive() is False:
        text += ", and no board is heard on the bench"
    refusals = [m for _, m in run.probe.heard if isinstance(m, Reject) and m.run == run.run]
    if refusals:
        first = refusals[0]
        detail = first.detail or (
            "another run holds the board: is a planner running on this bench?"
            if first.code == RejectCode.BUSY
            else ""
        )
        text += f" (refused as {first.code} at step {first.seq}" + (
            f": {detail})" if detail else ")"
        )
    return text


def _fmt_acks(acks: Iterable[Ack]) -> str:
    return ", ".join(str(a.seq) for a in acks) or "none"


# -- the checks -----------------------------------------------------------------------------
def check_heartbeat(probe: Probe) -> Outcome:
    """Board heartbeats at the period, no gap a planner would take for a dead board."""
    name = "heartbeat"
    start = time.monotonic()
    probe.listen(probe.settings.listen_s)
    end = time.monotonic()
    times = [
        t
        for t, m in probe.heard
        if t >= start and isinstance(m, Heartbeat) and m.role == Role.BOARD
    ]
    if len(times) < 2:
        return Outcome(
            name,
            False,
            f"{len(times)} board heartbeat(s) in {end - start:.2f} s "
            f"(one every {HEARTBEAT_PERIOD_S:g} s expected)",
        )
    longest = max(b - a for a, b in zip([start, *times], [*times, end], strict=True))
    period = (times[-1] - times[0]) / (len(times) - 1)
    lost = probe.settings.heartbeat_lost_s
    passed = longest < lost and period <= 1.5 * HEARTBEAT_PERIOD_S
    return Outcome(
        name,
        passed,
        f"{len(times)} board heartbeats in {end - start:.2f} s: every {period:.3f} s, longest "
        f"silence {longest:.3f} s (expected: every {HEARTBEAT_PERIOD_S:g} s, "
        f"never {lost:g} s without)",
    )


def check_in_order_acks(probe: Probe) -> Outcome:
    """Cumulative, in-order acks of two batches sent back to back; each ack's pose is
    the pose after its step; no later heartbeat is behind an ack, telemetry never goes back."""
    name = "in-order-acks"
    since = time.monotonic()
    with probe.new_run() as run:
        run.send(0, 2)
        run.send(3, 6)
        last = run.ack_of(6)
        if last is None:
            return Outcome(
                name,
                False,
                f"{_no_ack(run, 'the last', 6)}; acks seen: {_fmt_acks(run.acks)}",
            )
        probe.listen(probe.settings.settle_s)  # what the board says after its ack
    seqs = [a.seq for a in run.acks]
    if seqs != sorted(seqs):
        return Outcome(name, False, f"acks out of order: {_fmt_acks(run.acks)}")
    for ack in run.acks:
        if (why := run.pose_error(ack)) is not None:
            return Outcome(name, False, why)
    # Heartbeats travel in order with acks (zenoh: one key), telemetry among itself.
    acked = reported = -1
    for msg in [m for t, m in probe.heard if t >= since and getattr(m, "run", None) == run.run]:
        if isinstance(msg, Ack):
            acked = max(acked, msg.seq)
        elif isinstance(msg, Heartbeat) and msg.seq < acked:
            return Outcome(
                name,
                False,
                f"step {acked} was acknowledged, then a heartbeat said the last executed is "
                f"{msg.seq}",
            )
        elif isinstance(msg, Telemetry):
            if msg.seq < reported:
                return Outcome(
                    name, False, f"telemetry went back from step {reported} to {msg.seq}"
                )
            reported = msg.seq
    return Outcome(
        name,
        True,
        f"2 batches (0..2, 3..6) acknowledged {_fmt_acks(run.acks)}, "
        "each at the pose after its step",
    )


def check_idempotent_resend(probe: Probe) -> Outcome:
    """Steps sent again are re-acknowledged, not executed; an overlap runs only its new steps."""
    name = "idempotent-resend"
    with probe.new_run() as run:
        if run.step(0, 4) is None:
            return Outcome(name, False, _no_ack(run, "the first batch's", 4))
        run.acks.clear()
        run.send(3, 4)  # a turn and a move, both executed already
        again = run.ack_of(4)
        if again is None:
            return Outcome(name, False, f"steps 3..4 sent again: {_no_ack(run, 're-sent', 4)}")
        if again.seq != 4 or (why := run.pose_error(again)) is not None:
            return Outcome(
                name,
                False,
                f"steps 3..4 sent again: {why or f'ack of {again.seq}'}",
            )
        overlap = run.step(2, 6)
        if overlap is None:
            return Outcome(name, False, f"steps 2..6 (2..4 done): {_no_ack(run, 'new', 6)}")
        if (why := run.pose_error(overlap)) is not None:
            return Outcome(name, False, f"steps 2..6 (2..4 done): {why}")
    return Outcome(
        name,
        True,
        "steps 3..4 sent again: acknowledged at the same pose; "
        "2..6 (2..4 done): 5..6 executed once",
    )


def check_gap_refused(probe: Probe) -> Outcome:
    """A step beyond the next expected one is refused as ``gap`` and changes nothing."""
    name = "gap-refused"
    with probe.new_run() as run:
        if run.step(0, 2) is None:
            return Outcome(name, False, _no_ack(run, "the first batch's", 2))
        run.acks.clear()
        run.send(4, 5)  # step 3 missing
        if (why := run.refused(RejectCode.GAP, 4)) is not None:
            beyond = [a.seq for a in run.acks if a.seq > 2]
            acked = f", acks of {beyond}" if beyond else ""
            return Outcome(name, False, f"steps 4..5 after 2: {why}{acked}")
        done = run.step(3, 5)
        if done is None:
            return Outcome(name, False, f"steps 3..5 after the gap: {_no_ack(run, 'the', 5)}")
        if (why := run.pose_error(done)) is not None:
            return Outcome(name, False, f"steps 3..5 after the gap: {why}")
    return Outcome(
        name,
        True,
        "steps 4..5 after 2: refused as gap of step 4; 3..5 then acknowledged at the right pose",
    )


def check_busy_while_leased(probe: Probe) -> Outcome:
    """A second run is refused as ``busy`` while the first holds the board."""
    name = "busy-while-leased"
    first = probe.new_run()
    with first:
        if first.step(0, 2) is None:
            return Outcome(name, False, _no_ack(first, "the holder's", 2))
        with probe.new_run() as second:
            second.send(0, 2)
            if (why := second.refused(RejectCode.BUSY)) is not None:
                return Outcome(name, False, f"a second run while the first holds the board: {why}")
            probe.listen(probe.settings.settle_s)
            if acks := second.acks_heard():
                return Outcome(name, False, f"the refused run was acknowledged: {_fmt_acks(acks)}")
            held = first.step(3, 4)
            if held is None or (why := first.pose_error(held)) is not None:
                return Outcome(
                    name, False, f"the holder after the refusal: {why or _no_ack(first, 'its', 4)}"
                )
            first.release()
            taken = second.step(0, 2)
            if taken is None:
                return Outcome(
                    name,
                    False,
                    "busy while held, but after the holder released the "
                    f"board: {_no_ack(second, 'the next run', 2)}",
                )
    return Outcome(
        name,
        True,
        "a second run refused as busy (nothing executed) while the first "
        "held the board; accepted once it was released",
    )


def check_unknown_run_refused(probe: Probe) -> Outcome:
    """Steps of a run that never began, and of run 0, are refused as ``unknown-run``."""
    name = "unknown-run-refused"
    settle = probe.settings.settle_s
    seen = []
    for label, run, first in (("no start step", probe.new_run(), 3), ("run id 0", None, 0)):
        target = run if run is not None else Run(probe, NO_RUN)
        target.send(first, first + 1)
        if (why := target.refused(RejectCode.UNKNOWN_RUN)) is not None:
            return Outcome(name, False, f"{label}: {why}")
        probe.listen(settle)
        if acks := target.acks_heard():
            return Outcome(name, False, f"{label}: refused, yet acknowledged: {_fmt_acks(acks)}")
        seen.append(f"{label}: refused as unknown-run")
    return Outcome(name, True, ", ".join(seen) + ", nothing acknowledged")


def check_garbage_survived(probe: Probe) -> Outcome:
    """After a burst of garbage on the wire the board still executes a run correctly."""
    name = "garbage-survived"
    if probe.garbage is None:
        return Outcome(name, False, "this transport cannot put garbage on the wire")
    what = probe.garbage()
    with probe.new_run() as run:
        done = run.step(0, 6)
        if done is None:
            return Outcome(name, False, f"after {what}: {_no_ack(run, 'a new run', 6)}")
        if (why := run.pose_error(done)) is not None:
            return Outcome(name, False, f"after {what}: {why}")
    return Outcome(name, True, f"after {what}: a run of 7 steps acknowledged at the right pose")


def _reported(msg: Message | None, run: int) -> int:
    """The last executed step a board message of ``run`` reports (-2: none)."""
    if isinstance(msg, Ack | Telemetry | Heartbeat) and msg.run == run:
        return msg.seq
    return -2


def _stopped(run: int) -> Callable[[Message], bool]:
    """A heartbeat or telemetry of ``run`` that says ``stopped`` (the answer to a Stop)."""
    return lambda m: (
        isinstance(m, Heartbeat | Telemetry) and m.run == run and m.status == Status.STOPPED
    )


def check_stop_within_one_step(probe: Probe) -> Outcome:
    """A Stop sent while a batch runs halts the board at the next step boundary: it says
    ``stopped`` with its last step, executes nothing more, refuses the run's steps as
    ``stopped`` until an explicit resume, which continues the run."""
    name = "stop-within-one-step"
    s = probe.settings
    with probe.new_run() as run:
        if run.step(0, 2) is None:
            return Outcome(name, False, _no_ack(run, "the first batch's", 2))
        run.send(3, STOP_BATCH_LAST)
        progress = probe.wait(lambda m: _reported(m, run.run) >= 3)
        k = max(2, _reported(progress, run.run))
        probe.send(Stop(run.run))
        sent = time.monotonic()
        answer = probe.wait(_stopped(run.run))
        if not isinstance(answer, Heartbeat | Telemetry):
            return Outcome(
                name,
                False,
                f"Stop sent when step {k} was reported: no word of status stopped within "
                f"{s.reply_s:g} s",
            )
        took, halted = time.monotonic() - sent, answer.seq
        if halted > STOP_BATCH_LAST:
            return Outcome(name, False, f"said stopped after step {halted}, which was never sent")
        if halted > k + 2:
            return Outcome(
                name, False, f"Stop sent when step {k} was reported: it went on to step {halted}"
            )
        answered = probe.heard[-1][0]
        probe.listen(s.settle_s)
        later = [_reported(m, run.run) for t, m in probe.heard if t > answered]
        if max(later, default=-2) > halted:
            return Outcome(
                name, False, f"said stopped at step {halted}, then executed {max(later)}"
            )
        run.send(halted + 1, halted + 1)
        if (why := run.refused(RejectCode.STOPPED)) is not None:
            return Outcome(name, False, f"step {halted + 1} after the Stop: {why}")
        probe.send(Sync(run.run, halted, *probe_poses(s, halted)[halted], resume=True))
        if run.ack_of(halted) is None or (done := run.step(halted + 1, MAX_RUN_STEPS)) is None:
            return Outcome(
                name,
                False,
                f"after a resume at step {halted}: {_no_ack(run, 'the', MAX_RUN_STEPS)}",
            )
        if (why := run.pose_error(done)) is not None:
            return Outcome(name, False, f"after a resume at step {halted}: {why}")
    return Outcome(
        name,
        True,
        f"Stop sent when step {k} was reported: stopped after step {halted} in "
        f"{took * 1e3:.0f} ms, nothing executed after; its steps refused as stopped until a "
        "resume, which went on",
    )


def check_resume_other_plan_refused(probe: Probe) -> Outcome:
    """A resume of a run with another plan's fingerprint is refused as ``other-plan`` and
    stops the run (nothing sent behind it moves the robot); a resume with the same plan
    continues it from where it was."""
    name = "resume-other-plan-refused"
    s = probe.settings
    plan, other = secrets.randbits(64) | 1, secrets.randbits(64) | 2
    with probe.new_run() as run:
        probe.send(Sync(run.run, -1, *s.origin, plan=plan))
        if run.ack_of(-1) is None or run.step(0, 4) is None:
            return Outcome(name, False, _no_ack(run, "a run with a plan: its", 4))
        pose = probe_poses(s, 4)[4]
        probe.send(Sync(run.run, 4, *pose, plan=other, resume=True))
        if (why := run.refused(RejectCode.OTHER_PLAN)) is not None:
            return Outcome(
                name, False, f"a resume with plan {other:016x} of a run of plan {plan:016x}: {why}"
            )
        run.send(5, 6)  # behind the refused resume: must not move the robot
        if (why := run.refused(RejectCode.STOPPED)) is not None:
            executed = [a.seq for a in run.acks_heard() if a.seq > 4]
            moved = f"; steps up to {max(executed)} executed" if executed else ""
            return Outcome(name, False, f"steps after the refused resume: {why}{moved}")
        probe.send(Sync(run.run, 4, *pose, plan=plan, resume=True))
        if run.ack_of(4) is None or (done := run.step(5, 6)) is None:
            return Outcome(name, False, f"a resume with the same plan: {_no_ack(run, 'its', 6)}")
        if (why := run.pose_error(done)) is not None:
            return Outcome(name, False, f"a resume with the same plan: {why}")
    return Outcome(
        name,
        True,
        "a resume with another plan refused as other-plan, the steps behind it as stopped "
        "(nothing moved); with the same plan the run went on",
    )


def check_one_board_id(probe: Probe) -> Outcome:
    """Everything the board said in the session carries one board id (never 0)."""
    name = "one-board-id"
    probe.listen(probe.settings.settle_s)
    ids = Counter(
        m.board for _, m in probe.heard if isinstance(m, Ack | Telemetry | Reject | Heartbeat)
    )
    if not ids:
        return Outcome(name, False, "the board said nothing")
    if 0 in ids:
        return Outcome(name, False, f"{ids[0]} of {ids.total()} board messages carry no id (0)")
    if len(ids) > 1:
        listed = ", ".join(f"{i:#010x} ({n})" for i, n in ids.most_common(5))
        return Outcome(name, False, f"{len(ids)} board ids on one bench: {listed}")
    ((board, count),) = ids.items()
    return Outcome(name, True, f"all {count} board messages from board {board:#010x}")


#: The checks, in the order they run (each leaves the board released).
CHECKS: Final[tuple[tuple[str, Callable[[Probe], Outcome]], ...]] = (
    ("heartbeat", check_heartbeat),
    ("in-order-acks", check_in_order_acks),
    ("idempotent-resend", check_idempotent_resend),
    ("gap-refused", check_gap_refused),
    ("busy-while-leased", check_busy_while_leased),
    ("unknown-run-refused", check_unknown_run_refused),
    ("stop-within-one-step", check_stop_within_one_step),
    ("resume-other-plan-refused", check_resume_other_plan_refused),
    ("garbage-survived", check_garbage_survived),
    ("one-board-id", check_one_board_id),
)


def run_checks(
    transport: Transport,
    settings: Settings | None = None,
    *,
    garbage: Garbage | None = None,
    only: Sequence[str] | None = None,
    on_outcome: Callable[[Outcome], None] | None = None,
) -> list[Outcome]:
    """Run :data:`CHECKS` (or those named in ``only``) against the board on ``transport``.

    Waits up to ``reply_s`` for a board first where the transport can tell
    (zenoh liveliness, CAN frames).  ``on_outcome`` is called after each check.
    """
    settings = settings or Settings()
    probe = Probe(transport, settings, garbage)
    deadline = time.monotonic() + settings.reply_s
    while transport.peer_alive() is False and time.monotonic() < deadline:
        probe.listen(0.05)
    outcomes = []
    for name, check in CHECKS:
        if only is not None and name not in only:
            continue
        try:
            outcome = check(probe)
        except Exception as exc:  # a check that cannot finish is a failed check
            outcome = Outcome(name, False, f"{type(exc).__name__}: {exc}")
        outcomes.append(outcome)
        if on_outcome is not None:
            on_outcome(outcome)
        probe.listen(0.05)  # the board takes the release before the next check
    return outcomes
