"""Flow control of a run: its settings, its go-back-N window over the plan's blocks, its clock.

* :class:`FlowControl`: the one declaration of a run's flow settings (window,
  batch, ack timeout, resend limit, board timeout), frozen and checked.
* :class:`Window`: the steps between the last acknowledged one and what has
  been pulled of the plan, converted to wire steps a block at a time
  (:func:`plan_steps`); it sends forward, takes cumulative acks and rewinds to
  the first unacknowledged step, and holds a bounded part of the plan however
  long the plan is.
* :class:`AckClock`: when no ack has advanced for the ack timeout, and when
  the resends in a row reach the limit.
* :class:`LatencySample`: step → ack latencies in bounded memory.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from planner.events import Plan
from transports.messages import Step

__all__ = ["AckClock", "FlowControl", "LatencySample", "Window", "plan_steps"]

FloatArray = npt.NDArray[np.float64]

#: Latency samples kept (one per step up to this many, then a uniform sample of them all).
LATENCY_SAMPLES: Final = 1 << 17


@dataclass(frozen=True, slots=True)
class FlowControl:
    """How a planner paces a run: most ``window`` steps unacknowledged, ``batch`` steps a
    message, a resend after ``ack_timeout`` s without progress, a failure after
    ``resend_limit`` resends in a row without progress or ``board_timeout`` s without a word
    from the board."""

    window: int = 4096
    batch: int = 64
    ack_timeout: float = 0.5
    resend_limit: int = 10
    board_timeout: float = 5.0

    def __post_init__(self) -> None:
        if self.window < 1 or self.batch < 1:
            raise ValueError(f"window and batch must be >= 1 (got {self.window}, {self.batch})")
        if not (self.ack_timeout > 0 and self.board_timeout > 0) or self.resend_limit < 0:
            raise ValueError("ack_timeout and board_timeout must be > 0, resend_limit >= 0")

    def for_events(self, events: int) -> FlowControl:
        """These settings for a plan of ``events`` events: no window wider than the plan,
        no batch wider than the window."""
        window = max(1, min(self.window, events))
        return FlowControl(
            window, min(self.batch, window), self.ack_timeout, self.resend_limit, self.board_timeout
        )


def plan_steps(plan: Plan, lo: int = 0, hi: int | None = None) -> list[Step]:
    """The wire steps of rows ``lo`` .. ``hi`` − 1 of ``plan`` (a whole plan or a block: a
    step's seq is ``plan.first`` + its row), built from the columns at once (no Python
    object per field)."""
    part = slice(lo, len(plan) if hi is None else hi)
    first = plan.first + lo
    return list(
        map(
            Step,
            range(first, first + len(plan.kind[part])),
            plan.kind[part].tolist(),
            plan.actuator[part].tolist(),
            plan.direction[part].tolist(),
            plan.theta_deg[part].tolist(),
            plan.ds[part].tolist(),
            plan.x[part].tolist(),
            plan.y[part].tolist(),
            plan.alpha_deg[part].tolist(),
        )
    )


class Window:
    """A rewindable go-back-N window over a plan's steps, pulled block by block.

    ``blocks`` yields the plan's blocks in order (their ``first`` numbers the
    steps); ``events`` is how many the plan has; ``acked`` is the last step
    acknowledged before (−1: none).  The window sends from :attr:`next`, takes
    cumulative acks (:meth:`ack`) and goes back to the first unacknowledged
    step (:meth:`rewind`).  It holds the steps from the last acknowledged one
    to the end of the last block pulled, so at most ``window`` + a block.
    """

    def __init__(self, blocks: Iterator[Plan], events: int, *, acked: int = -1) -> None:
        if not -1 <= acked < events:
            raise ValueError(f"resume seq {acked} is outside the plan (0..{events - 1})")
        self.events = events
        self.acked = acked  # highest acknowledged seq
        self.next = acked + 1  # next seq to send
        self.high = acked + 1  # every seq below was sent at least once
        self._blocks = blocks
        self._base = 0  # seq of the first step held
        self._steps: list[Step] = []
        self._sent_at: FloatArray = np.zeros(0)
        self._pulled = 0  # seq after the last step pulled from the blocks
        self.rewound_at = -math.inf  # when the window last went back
        self.srtt = 0.0  # smoothed step → ack latency (s)
        self._hold(max(acked, 0) + 1)

    # -- what is held -------------------------------------------------------------------
    def _hold(self, end: int) -> None:
        """Pull blocks until the steps before ``end`` are held; drop what lies before the
        last acknowledged step."""
        while self._pulled < end:
            try:
                block = next(self._blocks)
            except StopIteration:
                raise ValueError(
                    f"the plan's blocks end at event {self._pulled}, not {self.events}"
                ) from None
            if block.first != self._pulled:
                raise ValueError(f"a block at seq {block.first} does not follow {self._pulled}")
            self._trim()
            skip = max(0, max(self.acked, 0) - block.first)  # rows before the window
            self._pulled += len(block)
            if skip >= len(block):
                self._steps.clear()
                self._sent_at = np.zeros(0)
                self._base = self._pulled
                continue
            if not self._steps:
                self._base = block.first + skip
            self._steps.extend(plan_steps(block, skip))
            self._sent_at = np.concatenate((self._sent_at, np.full(len(block) - skip, math.nan)))
        if self._pulled > self.events:
            raise ValueError(f"the plan's blocks run past its {self.events} events")

    def _trim(self) -> None:
        drop = max(self.acked, 0) - self._base
        if drop > 0:
            del self._steps[:drop]
            self._sent_at = self._sent_at[drop:].copy()
            self._base += drop

    @property
    def held(self) -> int:
        """How many steps are held (the memory the window takes)."""
        return len(self._steps)

    def step(self, seq: int) -> Step | None:
        """Step ``seq`` if it is held (from the last acknowledged one on)."""
        i = seq - self._base
        return self._steps[i] if 0 <= i < len(self._steps) else None

    def sent_at(self, seq: int) -> float:
        """When step ``seq`` was last sent (NaN: not since it is held, or never)."""
        i = seq - self._base
        return float(self._sent_at[i]) if 0 <= i < len(self._sent_at) else math.nan

    @property
    def unacked(self) -> int:
        """Steps sent and not acknowledged."""
        return self.next - self.acked - 1

    # -- sending, acks, going back ----------------------------------------------------------
    def take(self, limit: int, size: int, now: float) -> tuple[list[Step], int]:
        """The next steps to send: from :attr:`next`, at most ``size``, none from ``limit``
        on (a seq), marked sent at ``now``; and how many of them were sent before."""
        hi = min(self.next + size, limit, self.events)
        if hi <= self.next:
            return [], 0
        self._hold(hi)
        lo = self.next - self._base
        steps = self._steps[lo : lo + hi - self.next]
        self._sent_at[lo : lo + len(steps)] = now
        again = max(0, min(hi, self.high) - self.next)
        self.high = max(self.high, hi)
        self.next = hi
        return steps, again

    def ack(self, seq: int, now: float) -> FloatArray | None:
        """Take a cumulative ack of ``seq``: the latencies (s) of the steps it newly covers
        (NaN for a step not sent since it is held), None for an ack that advances nothing."""
        seq = min(seq, self.events - 1)
        if seq <= self.acked:
            return None
        lo, hi = self.acked + 1 - self._base, seq + 1 - self._base
        latencies = np.full(seq - self.acked, math.nan)
        held = self._sent_at[max(lo, 0) : max(hi, 0)]
        latencies[: len(held)] = now - held  # (the steps beyond are not pulled yet)
        if math.isfinite(latencies[-1]):
            self.srtt += 0.125 * (float(latencies[-1]) - self.srtt)
        self.acked = seq
        self.next = max(self.next, seq + 1)
        self.high = max(self.high, self.next)
        if self.acked - self._base > len(self._steps) // 2:
            self._trim()  # what is acknowledged is not needed again
        return latencies

    def rewind(self, now: float) -> int:
        """Go back to the first unacknowledged step; how many sent steps are given up."""
        dropped = self.unacked
        self.next = self.acked + 1
        self.rewound_at = now
        return dropped

    def stale_gap(self, seq: int, now: float) -> bool:
        """Whether a board's refusal of step ``seq`` as a gap is stale: about a step sent
        before the last rewind, or heard within a round trip of it (the resend answers it)."""
        return (
            not 0 <= seq < self.events
            or seq <= self.acked
            or not self.sent_at(seq) >= self.rewound_at
            or now - self.rewound_at < 2.0 * self.srtt
        )

    @property
    def done(self) -> bool:
        return self.acked >= self.events - 1


class AckClock:
    """Go-back-N's timer: no ack advancing for ``ack_timeout`` s is a timeout, and
    ``resend_limit`` timeouts in a row without progress are a failure."""

    def __init__(self, flow: FlowControl, now: float) -> None:
        self.ack_timeout, self.resend_limit = flow.ack_timeout, flow.resend_limit
        self.progress_at = now  # the last progress (or its announced end)
        self.failures = 0  # timeouts in a row without progress

    def progress(self, at: float) -> None:
        """Something advanced (an ack), or will have by ``at`` (a long step's announced end)."""
        self.progress_at = max(self.progress_at, at)

    def acked(self, now: float) -> None:
        self.failures = 0
        self.progress(now)

    def restart(self, now: float) -> None:
        """Count the ack timeout from ``now`` (after a pause for a lost board)."""
        self.progress_at = now

    def wait_s(self, now: float) -> float:
        """How long until a timeout (0: due)."""
        return max(0.0, self.progress_at + self.ack_timeout - now)

    def due(self, now: float) -> bool:
        return now - self.progress_at >= self.ack_timeout

    @property
    def exhausted(self) -> bool:
        """The resends in a row reached the limit: give up."""
        return self.failures >= self.resend_limit

    def timed_out(self, now: float) -> None:
        """A timeout that resends: one more failure in a row, the next timeout from ``now``."""
        self.failures += 1
        self.progress_at = now


class LatencySample:
    """Step → ack latencies in bounded memory: every one up to ``size``, then a uniform
    random sample (reservoir) of all of them, so percentiles stay true for any run length."""

    def __init__(self, size: int = LATENCY_SAMPLES, seed: int = 0) -> None:
        self._kept: FloatArray = np.empty(size)
        self._size = size
        self.count = 0
        self._rng = np.random.default_rng(seed)

    def add(self, latencies: FloatArray) -> None:
        k = len(latencies)
        if not k:
            return
        room = min(k, max(0, self._size - self.count))
        self._kept[self.count : self.count + room] = latencies[:room]
        rest = latencies[room:]
        if len(rest):
            seen = self.count + room + np.arange(1, len(rest) + 1)
            slots = self._rng.integers(0, seen)
            hit = slots < self._size
            self._kept[slots[hit]] = rest[hit]
        self.count += k

    @property
    def values(self) -> FloatArray:
        """The samples kept (all of them while there are at most ``size``)."""
        return self._kept[: min(self.count, self._size)].copy()
