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
* ``held``: a resume of a run whose planner the board heard within its lease
  is refused as ``held`` and changes nothing (the run goes on for its planner);
* ``resume-handshake``: a resume the board takes — a take-over of the running
  run, and a resume after a Stop — is answered with a heartbeat ``stopped``, no
  ack before it, then the ack of the resume (what ``piezoviz run --resume``
  waits for: :class:`~piezoviz.driver.BoardLink` reads it here too);
* ``garbage-survived``: after a burst of frames or payloads that are not
  messages (wrong lengths, unknown ids, extended and remote frames, random
  bytes, messages on the wrong key, a start batch cut short or, on CAN, with a
  STEP of another batch in it), the board has executed none of them and still
  executes a run correctly;
* ``one-board-id``: everything the board said carries one board id, never 0.

A run that ends with an exception (Ctrl-C) sends a Stop before it releases the
board.  The kit's parts: the motion, the probe and its runs
(:mod:`~piezoviz.conformance.probe`), the checks of the wire
(:mod:`~piezoviz.conformance.checks`) and of a run's end and resumption
(:mod:`~piezoviz.conformance.resuming`).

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
from collections.abc import Callable, Sequence
from typing import Final

from piezoviz.conformance.checks import (
    check_busy_while_leased,
    check_gap_refused,
    check_garbage_survived,
    check_heartbeat,
    check_idempotent_resend,
    check_in_order_acks,
    check_one_board_id,
    check_unknown_run_refused,
)
from piezoviz.conformance.probe import (
    GARBAGE_RUN,
    HEARTBEAT_LOST_S,
    HEARTBEAT_PERIOD_S,
    MAX_RUN_STEPS,
    Garbage,
    Outcome,
    Probe,
    Settings,
    angle_diff,
    probe_poses,
    probe_steps,
)
from piezoviz.conformance.resuming import (
    check_held,
    check_resume_handshake,
    check_resume_other_plan_refused,
    check_stop_within_one_step,
)
from piezoviz.driver import BoardLink
from transports.base import Transport

#: What running the kit takes; what writing a check takes is in its modules.
__all__ = [
    "CHECKS",
    "GARBAGE_RUN",
    "HEARTBEAT_LOST_S",
    "HEARTBEAT_PERIOD_S",
    "MAX_RUN_STEPS",
    "Garbage",
    "Outcome",
    "Settings",
    "describe_motion",
    "probe_poses",
    "probe_steps",
    "run_checks",
]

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
    ("held", check_held),
    ("resume-handshake", check_resume_handshake),
    ("garbage-survived", check_garbage_survived),
    ("one-board-id", check_one_board_id),
)


def describe_motion(settings: Settings, bench: str, checks: int = 0) -> str:
    """What the checks will move, in numbers (printed before anything is sent)."""
    poses = probe_poses(settings, MAX_RUN_STEPS)
    x0, y0, a0 = settings.origin
    reach = max(math.hypot(x - x0, y - y0) for x, y, _ in poses)
    swing = max(angle_diff(a, a0 % 360.0) for _, _, a in poses)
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
    board = BoardLink(transport, bind=False)
    board.wait_for_board("conformance", timeout=settings.reply_s, on_message=probe.record)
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
