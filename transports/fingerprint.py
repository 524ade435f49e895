"""A plan's fingerprint: the 64-bit name of exactly these steps for exactly this robot.

A run carries it (``Sync.plan``); a board keeps it in its state and announces
it in its heartbeats; a resume with another plan is refused.  It hashes
(BLAKE2b, 8 bytes) the robot's parameters (the number of actuators) and, row
by row, every column the board executes or places the robot by — kind,
actuator, direction, θ, Δs and the planned x, y, α — as little-endian
float64/int64, so it is the same whether a plan is fed whole or in blocks of
any size (:class:`PlanFingerprint` is incremental: ``update`` per block, as a
streaming planner yields them).  Never 0 (0 means "not known").
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from typing import Final

import numpy as np

from planner.events import Plan

__all__ = ["PlanFingerprint", "plan_fingerprint"]

#: One row as hashed: the columns, in this order.
ROW: Final = np.dtype(
    [
        ("kind", "<i8"),
        ("actuator", "<i8"),
        ("direction", "<i8"),
        ("theta_deg", "<f8"),
        ("ds", "<f8"),
        ("x", "<f8"),
        ("y", "<f8"),
        ("alpha_deg", "<f8"),
    ]
)


class PlanFingerprint:
    """The fingerprint of a plan fed in blocks (see the module doc)."""

    def __init__(self, actuators: int) -> None:
        self._hash = hashlib.blake2b(digest_size=8, person=b"piezoviz-plan1")
        self._hash.update(int(actuators).to_bytes(8, "little"))
        self.events = 0

    def update(self, block: Plan) -> PlanFingerprint:
        """Add the next block of the plan (its events follow the previous block's)."""
        rows = np.empty(len(block), dtype=ROW)
        for name in ROW.names or ():
            rows[name] = getattr(block, name)
        self._hash.update(rows.tobytes())
        self.events += len(block)
        return self

    def digest(self) -> int:
        """The fingerprint of what was fed so far (a 64-bit integer, never 0)."""
        h = self._hash.copy()
        h.update(self.events.to_bytes(8, "little"))
        return int.from_bytes(h.digest(), "little") or 1


def plan_fingerprint(plan: Plan | Iterable[Plan], actuators: int | None = None) -> int:
    """The fingerprint of ``plan`` (a whole plan, or its blocks in order)."""
    blocks = [plan] if isinstance(plan, Plan) else plan
    fingerprint: PlanFingerprint | None = None
    for block in blocks:
        if fingerprint is None:
            fingerprint = PlanFingerprint(actuators if actuators is not None else block.actuators)
        fingerprint.update(block)
    if fingerprint is None:
        raise ValueError("a plan fingerprint needs at least one block")
    return fingerprint.digest()
