"""A plan to stream without holding it whole: its blocks, planned anew at every pass."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from planner.events import Plan, StepKind
from transports.fingerprint import PlanFingerprint, plan_fingerprint

__all__ = ["PlanSource"]


@dataclass(frozen=True, slots=True)
class PlanSource:
    """A plan to stream without holding it whole.

    ``blocks()`` yields the plan's blocks anew from its first event at every
    call (e.g. :func:`planner.plan_blocks` again: the planner is deterministic);
    the other fields are what a run must know before its first step goes out
    (the first ``Sync`` names the plan by its fingerprint and places the robot
    at its start).  :meth:`of` wraps a whole plan; :meth:`scan` plans once to
    learn them, holding one block at a time.
    """

    blocks: Callable[[], Iterator[Plan]]
    events: int
    fingerprint: int
    start: tuple[float, float, float]  # the pose of event 0 (x, y, α)
    final_pose: tuple[float, float, float]
    begins_with_start: bool
    actuators: int
    meta: Mapping[str, Any]

    @classmethod
    def of(cls, plan: Plan, fingerprint: int | None = None) -> PlanSource:
        """A whole plan (its steps numbered from 0)."""
        whole = dataclasses.replace(plan, first=0) if plan.first else plan
        if not len(plan):
            return cls(lambda: iter(()), 0, 0, (math.nan,) * 3, (math.nan,) * 3, False, 0, {})
        return cls(
            lambda: iter((whole,)),
            len(plan),
            plan_fingerprint(plan) if fingerprint is None else fingerprint,
            (float(plan.x[0]), float(plan.y[0]), float(plan.alpha_deg[0])),
            plan.final_pose(),
            bool(plan.kind[0] == StepKind.START),
            plan.actuators,
            dict(plan.meta or {}),
        )

    @classmethod
    def scan(cls, blocks: Callable[[], Iterable[Plan]]) -> PlanSource:
        """Plan once through ``blocks()`` (a block at a time) to learn the plan's length,
        fingerprint, start and end; streaming plans it again, unless the plan is one block
        (then that block is kept: it is no more than the window's own block)."""
        fingerprint: PlanFingerprint | None = None
        first: Plan | None = None
        last: Plan | None = None
        for block in blocks():
            if fingerprint is None:
                fingerprint = PlanFingerprint(block.actuators)
                first = block
            fingerprint.update(block)
            last = block
        if fingerprint is None or first is None or last is None:
            raise ValueError("the plan has no events")
        single = first if first is last else None
        return cls(
            (lambda: iter((single,))) if single is not None else (lambda: iter(blocks())),
            fingerprint.events,
            fingerprint.digest(),
            (float(first.x[0]), float(first.y[0]), float(first.alpha_deg[0])),
            last.final_pose(),
            bool(first.kind[0] == StepKind.START),
            first.actuators,
            dict(first.meta or {}),
        )

    def pose(self, seq: int) -> tuple[float, float, float]:
        """The planned pose after event ``seq`` (planning up to it)."""
        for block in self.blocks():
            i = seq - block.first
            if 0 <= i < len(block):
                return float(block.x[i]), float(block.y[i]), float(block.alpha_deg[i])
        raise ValueError(f"event {seq} is not in the plan's {self.events} events")
