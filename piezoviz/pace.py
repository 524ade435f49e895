"""The bench's time model: how long a step takes at a robot's pace.

A rotate takes θ/ω, a move Δs/v (°/s, mm/s), a start nothing.  The virtual
board executes at the pace it is given (:class:`~piezoviz.board.BoardConfig`),
and a recording dates a plan's steps at the pace of the run it records; where
nothing says the pace, both take the nominal one (:data:`ANGULAR_SPEED_DPS`,
:data:`LINEAR_SPEED_MM_S`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Final

from transports.protocol import StepKind

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

    from transports.messages import Step

__all__ = ["ANGULAR_SPEED_DPS", "LINEAR_SPEED_MM_S", "step_duration_s", "step_durations_s"]

#: The nominal pace: a turn at 90 °/s, a move at 10 mm/s.
ANGULAR_SPEED_DPS: Final = 90.0
LINEAR_SPEED_MM_S: Final = 10.0


def step_duration_s(step: Step, angular_speed_dps: float, linear_speed_mm_s: float) -> float:
    """How long ``step`` takes on the bench (s): θ/ω for a rotate, Δs/v for a move, 0 else."""
    if step.kind == StepKind.ROTATE:
        return step.theta_deg / angular_speed_dps
    if step.kind == StepKind.MOVE:
        return step.ds / linear_speed_mm_s
    return 0.0


def step_durations_s(
    kind: npt.NDArray[np.int8],
    theta_deg: npt.NDArray[np.float64],
    ds: npt.NDArray[np.float64],
    angular_speed_dps: float = ANGULAR_SPEED_DPS,
    linear_speed_mm_s: float = LINEAR_SPEED_MM_S,
) -> npt.NDArray[np.float64]:
    """:func:`step_duration_s` of many steps at once (a plan's columns)."""
    import numpy as np

    return np.where(kind == StepKind.MOVE, ds / linear_speed_mm_s, 0.0) + np.where(
        kind == StepKind.ROTATE, theta_deg / angular_speed_dps, 0.0
    )
