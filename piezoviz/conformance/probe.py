"""The planner's side of a conformance check: what it moves, and what it heard.

The motion of every check (:func:`probe_steps`, :func:`probe_poses`): a start
step at :attr:`Settings.origin`, then turns of :attr:`Settings.turn_deg` (ccw,
then back cw) and moves of :attr:`Settings.move_mm` on one actuator after
another, whose poses come from the paper's kinematics, computed here
independently of the virtual board.  A :class:`Probe` is a planner endpoint
that remembers everything the board said (with its time); a :class:`Run` one
short run of a check, which stops the board if it ends with an exception and
always releases it.
"""

from __future__ import annotations

import math
import secrets
import time
from collections.abc import Callable, Iterable, Iterator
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
    Message,
    Reject,
    Step,
    Steps,
    Stop,
    Sync,
)
from transports.protocol import RejectCode

__all__ = [
    "GARBAGE_RUN",
    "HEARTBEAT_LOST_S",
    "HEARTBEAT_PERIOD_S",
    "MAX_RUN_STEPS",
    "STOP_BATCH_LAST",
    "Garbage",
    "Outcome",
    "Probe",
    "Run",
    "Settings",
    "angle_diff",
    "fmt_acks",
    "no_ack",
    "probe_poses",
    "probe_steps",
]

#: The heartbeat period a board keeps (s), and the silence after which a planner
#: takes it for dead (s): three periods (see transports.can).
HEARTBEAT_PERIOD_S: Final = 0.2
HEARTBEAT_LOST_S: Final = 0.6
#: The most steps any check sends in one run.
MAX_RUN_STEPS: Final = 9
#: The Stop check sends steps 3..this in one batch and stops it on the way.
STOP_BATCH_LAST: Final = 8

#: The run of the steps in the garbage (damaged or cut short: never to be executed).
GARBAGE_RUN: Final = 0xBAD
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


def angle_diff(a: float, b: float) -> float:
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

    def record(self, msg: Message) -> None:
        """Remember ``msg``, heard now."""
        self.heard.append((time.monotonic(), msg))

    def _receive(self, seconds: float) -> Iterator[Message]:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            msg = self.transport.recv(left)
            if msg is None:
                return
            self.record(msg)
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

    def first_batch(self, last: int) -> str | None:
        """Send steps 0..``last``, the run's first batch: why ``last`` was not acknowledged
        (None when it was)."""
        return None if self.step(0, last) is not None else no_ack(self, "the first batch's", last)

    def begin(self, plan: int, last: int) -> Ack | None:
        """Begin the run with a Sync that names its ``plan`` (a fingerprint), then send
        steps 0..``last``; the ack of ``last``."""
        self.probe.send(Sync(self.run, -1, *self.probe.settings.origin, plan=plan))
        return None if self.ack_of(-1) is None else self.step(0, last)

    def goes_on(
        self, first: int, last: int, what: str = "the", *, after: int | None = None
    ) -> str | None:
        """Send steps ``first..last`` (once step ``after`` is acknowledged, when given: a
        resume's ack): why ``last`` was not acknowledged at the pose after it (None when it
        was); ``what`` step ``last`` is, in the answer."""
        if after is not None and self.ack_of(after) is None:
            return no_ack(self, what, last)
        done = self.step(first, last)
        if done is None:
            return no_ack(self, what, last)
        return self.pose_error(done)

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
            return math.hypot(ack.x - pose[0], ack.y - pose[1]), angle_diff(ack.alpha_deg, pose[2])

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


def no_ack(run: Run, what: str, seq: int) -> str:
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


def fmt_acks(acks: Iterable[Ack]) -> str:
    return ", ".join(str(a.seq) for a in acks) or "none"
