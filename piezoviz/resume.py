"""Where a run resumes: the ``Sync`` that continues a plan at the board's last step."""

from __future__ import annotations

import time

from piezoviz.plansource import PlanSource
from piezoviz.runresult import BenchError, OtherPlanError
from piezoviz.unheard import no_board_hint
from planner.events import Plan
from transports.base import Transport
from transports.messages import Heartbeat, Sync
from transports.protocol import Role, Status

__all__ = ["board_state", "resume_point"]


def _other_plan(run: int, board_plan: int, plan: int) -> str:
    return (
        f"the board's run {run:#010x} is of plan {board_plan:016x}, this plan is "
        f"{plan:016x}: not the same plan, nothing resumed (start it anew, without --resume)"
    )


def board_state(transport: Transport, timeout: float) -> Heartbeat:
    """The board's next heartbeat (its run and last executed step), waiting ``timeout`` s
    (a board still claiming its bench, ``starting``, is not the bench's board yet)."""
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        msg = transport.recv(remaining)
        if isinstance(msg, Heartbeat) and msg.role == Role.BOARD and msg.status != Status.STARTING:
            return msg
    raise BenchError(
        f"no board heartbeat on bench {transport.bench!r} within {timeout:g} s; "
        f"{no_board_hint(transport)}"
    )


def resume_point(
    plan: Plan | PlanSource,
    heartbeat: Heartbeat,
    fingerprint: int | None = None,
    *,
    take_over: bool = False,
) -> Sync:
    """Where to resume ``plan`` on the board that sent ``heartbeat``.

    The board keeps its run (a planner that crashed leaves it as it was; a Stop
    leaves it stopped), so the resume point is its own last step; the pose sent is
    the plan's there, and a board at that step keeps its own (a ``Sync`` never
    moves a board back).  The Sync is an explicit resume carrying the plan's
    fingerprint (``fingerprint``, computed when not given): a board whose run is
    of another plan is refused here (:class:`OtherPlanError`) before anything is
    sent, and refuses it itself too.  A board refuses a resume of a run whose planner
    drives it (``held``) unless ``take_over``: then it stops the run for that planner
    first.
    """
    if heartbeat.run == 0 or heartbeat.seq < 0:
        raise BenchError("the board has no run to resume (it is fresh): run the plan anew")
    source = plan if isinstance(plan, PlanSource) else PlanSource.of(plan, fingerprint)
    fp = source.fingerprint if fingerprint is None else fingerprint
    if heartbeat.plan and heartbeat.plan != fp:
        raise OtherPlanError(_other_plan(heartbeat.run, heartbeat.plan, fp))
    if heartbeat.seq >= source.events:
        raise OtherPlanError(
            f"the board is at step {heartbeat.seq} of run {heartbeat.run:#x}, beyond this "
            f"plan's {source.events} events: not the same plan?"
        )
    pose = source.pose(heartbeat.seq)
    return Sync(heartbeat.run, heartbeat.seq, *pose, plan=fp, resume=True, take_over=take_over)
