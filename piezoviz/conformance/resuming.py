"""The conformance checks of a run's end and its resumption: the Stop, a resume of
another plan, ``held``, and the resume's handshake.

The last two read the board's answers as a planner does, through the one driver
of a board (:class:`~piezoviz.driver.BoardLink`): what passes here is what
``piezoviz run --resume`` takes.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from piezoviz.conformance.probe import (
    MAX_RUN_STEPS,
    STOP_BATCH_LAST,
    Outcome,
    Probe,
    Run,
    no_ack,
    probe_poses,
)
from piezoviz.driver import BoardLink
from transports.messages import Ack, Heartbeat, Message, Reject, Stop, Sync, Telemetry
from transports.protocol import RejectCode, Status

__all__ = [
    "check_held",
    "check_resume_handshake",
    "check_resume_other_plan_refused",
    "check_stop_within_one_step",
]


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


def _stopped_heartbeat(run: int) -> Callable[[Message], bool]:
    """A heartbeat of ``run`` that says ``stopped``."""
    return lambda m: isinstance(m, Heartbeat) and m.run == run and m.status == Status.STOPPED


def check_stop_within_one_step(probe: Probe) -> Outcome:
    """A Stop sent while a batch runs halts the board at the next step boundary: it says
    ``stopped`` with its last step, executes nothing more, refuses the run's steps as
    ``stopped`` until an explicit resume, which continues the run."""
    name = "stop-within-one-step"
    s = probe.settings
    with probe.new_run() as run:
        if (why := run.first_batch(2)) is not None:
            return Outcome(name, False, why)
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
        if (why := run.goes_on(halted + 1, MAX_RUN_STEPS, after=halted)) is not None:
            return Outcome(name, False, f"after a resume at step {halted}: {why}")
    return Outcome(
        name,
        True,
        f"Stop sent when step {k} was reported: stopped after step {halted} in "
        f"{took * 1e3:.0f} ms, nothing executed after; its steps refused as stopped until a "
        "resume, which went on",
    )


def _two_plans() -> tuple[int, int]:
    """Two fingerprints of plans, never 0 and never equal."""
    return secrets.randbits(64) | 1, secrets.randbits(64) & ~1 | 2


def _other_plan_refused(run: Run, seq: int, other: int) -> str | None:
    """Resume ``run`` at ``seq`` with the plan ``other``: why it was not refused as
    ``other-plan`` (None when it was)."""
    pose = probe_poses(run.probe.settings, seq)[seq]
    run.probe.send(Sync(run.run, seq, *pose, plan=other, resume=True))
    return run.refused(RejectCode.OTHER_PLAN)


def check_resume_other_plan_refused(probe: Probe) -> Outcome:
    """A resume of a run with another plan's fingerprint is refused as ``other-plan`` and
    stops the run (nothing sent behind it moves the robot); a resume with the same plan
    continues it from where it was."""
    name = "resume-other-plan-refused"
    s = probe.settings
    plan, other = _two_plans()
    with probe.new_run() as run:
        if run.begin(plan, 4) is None:
            return Outcome(name, False, no_ack(run, "a run with a plan: its", 4))
        pose = probe_poses(s, 4)[4]
        if (why := _other_plan_refused(run, 4, other)) is not None:
            return Outcome(
                name, False, f"a resume with plan {other:016x} of a run of plan {plan:016x}: {why}"
            )
        run.send(5, 6)  # behind the refused resume: must not move the robot
        if (why := run.refused(RejectCode.STOPPED)) is not None:
            executed = [a.seq for a in run.acks_heard() if a.seq > 4]
            moved = f"; steps up to {max(executed)} executed" if executed else ""
            return Outcome(name, False, f"steps after the refused resume: {why}{moved}")
        probe.send(Sync(run.run, 4, *pose, plan=plan, resume=True))
        if (why := run.goes_on(5, 6, "its", after=4)) is not None:
            return Outcome(name, False, f"a resume with the same plan: {why}")
    return Outcome(
        name,
        True,
        "a resume with another plan refused as other-plan, the steps behind it as stopped "
        "(nothing moved); with the same plan the run went on",
    )


@dataclass(slots=True)
class _Answer:
    """A board's answer to a resume, as the planner's driver reads it: a refusal, or the
    ack it takes for the resume's (after the handshake's ``stopped`` heartbeat); the acks
    it would not take (heard before that heartbeat) are ``early``."""

    refusal: Reject | None = None
    handshake: bool = False
    ack: Ack | None = None
    early: list[Ack] = field(default_factory=list)


def _resume(run: Run, seq: int, plan: int = 0, *, take_over: bool = False) -> _Answer:
    """Resume ``run`` at ``seq`` (its planned pose there; ``plan``: its fingerprint, 0: not
    said) and read the board's answer with :class:`~piezoviz.driver.BoardLink`, as
    ``piezoviz run --resume`` does."""
    probe = run.probe
    link = BoardLink(probe.transport, run.run, bind=False)  # one board id: its own check
    link.expect_handshake()
    answer = _Answer()
    pose = probe_poses(probe.settings, seq)[seq]
    probe.send(Sync(run.run, seq, *pose, plan=plan, resume=True, take_over=take_over))

    def answered(msg: Message) -> bool:
        link.admit(msg, time.monotonic())
        if isinstance(msg, Heartbeat):
            link.run_status(msg)  # a stopped before any ack of ours: the handshake
            answer.handshake = link.handshake_heard
        elif isinstance(msg, Reject) and msg.run == run.run and link.refused_here(msg):
            answer.refusal = msg
            return True
        elif isinstance(msg, Ack) and msg.run == run.run:
            if link.takes_ack(msg):
                answer.ack = msg
                return True
            answer.early.append(msg)
        return False

    probe.wait(answered)
    return answer


def _handshake_error(answer: _Answer, what: str, seq: int, run: Run) -> str | None:
    """Why ``answer`` is not a handshake and the ack of step ``seq`` (None when it is).
    Acks before the handshake are the planner's before us, ignored as a resuming planner
    ignores them, but the resume's own ack must follow the heartbeat."""
    s = run.probe.settings
    if answer.refusal is not None:
        got = answer.refusal
        return f"{what}: refused as {got.code} of step {got.seq}" + (
            f" ({got.detail})" if got.detail else ""
        )
    if answer.ack is not None:
        if answer.ack.seq != seq or (why := run.pose_error(answer.ack)) is not None:
            return f"{what}: said stopped, then " + (why or f"an ack of step {answer.ack.seq}")
        return None
    if answer.early:
        return (
            f"{what}: acknowledged (step {answer.early[0].seq}) before a heartbeat said "
            "stopped, and not after: a resuming planner takes no ack before that heartbeat "
            "for its own, and waits"
        )
    if answer.handshake:
        return f"{what}: said stopped, then {no_ack(run, 'the resumed', seq)}"
    return f"{what}: no heartbeat of status stopped, and no ack, within {s.reply_s:g} s"


def check_held(probe: Probe) -> Outcome:
    """A resume of a run whose planner the board heard within its lease is refused as
    ``held`` and changes nothing: the run goes on for its planner."""
    name = "held"
    with probe.new_run() as run:
        if (why := run.first_batch(2)) is not None:
            return Outcome(name, False, why)
        answer = _resume(run, 2)
        what = "a resume while the run's planner drives it"
        if answer.refusal is None or answer.refusal.code != RejectCode.HELD:
            if answer.ack is not None or answer.early:
                took = "said stopped and acknowledged it" if answer.handshake else "took it"
                return Outcome(
                    name, False, f"{what}: the board {took}: two planners would drive one run"
                )
            got = answer.refusal
            return Outcome(
                name,
                False,
                f"{what}: expected held, got "
                + ("nothing" if got is None else f"{got.code} of step {got.seq}"),
            )
        if (why := run.goes_on(3, 4)) is not None:
            return Outcome(name, False, f"the run after the held refusal: {why}")
    return Outcome(
        name,
        True,
        f"{what} refused as held; the run went on for its planner (3..4 acknowledged at the "
        "right pose)",
    )


def check_resume_handshake(probe: Probe) -> Outcome:
    """A resume the board takes is a handshake: it stops the run if it runs, says
    ``stopped`` in a heartbeat (no ack before it), then acknowledges the resume; so for a
    take-over of the running run, and for a resume of a run the board stopped (here by
    refusing a resume of another plan: no Stop needed)."""
    name = "resume-handshake"
    plan, other = _two_plans()
    with probe.new_run() as run:
        if run.begin(plan, 4) is None:
            return Outcome(name, False, no_ack(run, "a run with a plan: its", 4))
        what = "a take-over of the running run at step 4"
        answer = _resume(run, 4, plan, take_over=True)
        if (why := _handshake_error(answer, what, 4, run)) is not None:
            return Outcome(name, False, why)
        if (why := run.goes_on(5, 6)) is not None:
            return Outcome(name, False, f"after the take-over: {why}")
        if (why := _other_plan_refused(run, 6, other)) is not None:
            return Outcome(name, False, f"a resume of another plan, to stop the run: {why}")
        if probe.wait(_stopped_heartbeat(run.run)) is None:  # what stopping it says goes first
            return Outcome(
                name, False, "stopped by a resume of another plan: no heartbeat said stopped"
            )
        what = "a resume at step 6 of the run the board stopped"
        if (why := _handshake_error(_resume(run, 6, plan), what, 6, run)) is not None:
            return Outcome(name, False, why)
        if (why := run.goes_on(7, MAX_RUN_STEPS)) is not None:
            return Outcome(name, False, f"after the resume: {why}")
    return Outcome(
        name,
        True,
        "a take-over of the running run, and a resume of the run stopped: each said stopped "
        "in a heartbeat before it acknowledged the resume; the run went on",
    )
