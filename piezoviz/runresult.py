"""The outcome of a run: what streaming a plan achieved, or why it could not finish.

:class:`RunResult` counts what a run sent, what the board acknowledged and how
far the board's poses were from the plan's (:meth:`RunResult.summary` says it
in a few lines); :class:`BenchError` is a run that failed, carrying the result
up to the failure.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from piezoviz.errors import EXIT_USAGE, PiezovizError
from transports.messages import Sync

__all__ = [
    "BenchError",
    "OtherPlanError",
    "RunResult",
    "TooLongError",
    "angle_diff_deg",
]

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
    sent: int = 0  # step sends: every transmission of a step, the first and any again
    acknowledged: int = 0  # distinct events acknowledged
    resent: int = 0  # steps sent again by go-backs (sent = distinct steps sent + resent)
    resends: int = 0  # go-backs (timeouts, gaps, re-syncs), each sending steps again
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
        latency = (
            f"p50 {self.latency_percentile_s(50) * 1e6:,.0f} µs "
            f"p99 {self.latency_percentile_s(99) * 1e6:,.0f} µs"
            if np.any(~np.isnan(self.latencies_s))
            else "none (no step was acknowledged)"
        )
        return "\n".join(
            [
                f"run {self.run_id:#010x}: {self.acknowledged}/{self.steps} events acknowledged, "
                f"{self.sent} step sends ({self.resent} steps sent again in "
                f"{self.resends} go-back{'' if self.resends == 1 else 's'}), "
                f"rejects: {rejects}",
                f"planned pose  x={px:.6f} y={py:.6f} α={pa:.6f}°{at}",
                f"measured pose x={mx:.6f} y={my:.6f} α={ma:.6f}°",
                f"largest difference: {self.max_position_error:.3g} mm, "
                f"{self.max_heading_error_deg:.3g}°",
                f"{self.elapsed_s:.3f} s, {self.steps_per_s:,.0f} events/s, step→ack latency "
                f"{latency}",
            ]
        )


def angle_diff_deg(a: float, b: float) -> float:
    """|a − b| on the circle (°, in [0, 180])."""
    d = (a - b) % 360.0
    return min(d, 360.0 - d)
