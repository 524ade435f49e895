"""How a virtual board behaves: its speeds, its imperfection, its timing (:class:`BoardConfig`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from piezoviz.board.physics import NoiseModel
from piezoviz.pace import ANGULAR_SPEED_DPS, LINEAR_SPEED_MM_S

__all__ = ["DEFAULT_LEASE_S", "BoardConfig"]

#: How long a run holds the board after its planner was last heard from (s).
DEFAULT_LEASE_S: Final = 2.0


@dataclass(frozen=True, slots=True)
class BoardConfig:
    """How the virtual board behaves; every default is the ideal, fast board.

    ``angular_speed_dps`` (°/s) and ``linear_speed_mm_s`` (mm/s) give each
    step's bench duration; they pace the board in wall time unless
    ``as_fast_as_possible``.  ``slip`` (a fraction, 0 ≤ slip < 1) is the share of
    every commanded θ and Δs that the robot loses; ``noise`` its error per step
    in ``noise_model``, drawn from ``random.Random(seed)``: bounded (the
    default), each move's length off by at most ``noise`` relative and its
    direction by at most ``noise`` rad, uniform (0 ≤ noise < 1); gaussian, the
    σ of a relative error on θ and Δs and of the direction in rad (see
    :mod:`~piezoviz.board.physics`).
    """

    actuators: int = 3
    amplitude_v: float = 100.0
    frequency_hz: float = 40_000.0
    angular_speed_dps: float = ANGULAR_SPEED_DPS
    linear_speed_mm_s: float = LINEAR_SPEED_MM_S
    as_fast_as_possible: bool = True
    slip: float = 0.0
    noise: float = 0.0
    noise_model: NoiseModel = NoiseModel.BOUNDED
    seed: int | None = None
    #: Also acknowledge every ``ack_every`` executed steps inside a batch (0: per batch only).
    ack_every: int = 0
    #: When paced, acknowledge at least this often inside a batch (s).
    ack_interval_s: float = 0.02
    #: Telemetry at most this often while busy (s of wall time); the idle state always follows.
    telemetry_interval_s: float = 0.02
    #: A heartbeat this often (s of wall time).
    heartbeat_interval_s: float = 0.2
    #: The current run holds the board this long after its last message (s; 0: no lease).
    lease_s: float = DEFAULT_LEASE_S

    def __post_init__(self) -> None:
        if self.actuators < 1:
            raise ValueError(f"actuators must be at least 1, not {self.actuators}")
        if not 0.0 <= self.slip < 1.0:
            raise ValueError(f"slip is a fraction in [0, 1), not {self.slip}")
        if self.noise_model not in tuple(NoiseModel):
            raise ValueError(
                f"noise_model must be one of {', '.join(NoiseModel)}, not {self.noise_model!r}"
            )
        if self.noise_model == NoiseModel.GAUSSIAN and not 0.0 <= self.noise < math.inf:
            raise ValueError(f"noise must be a standard deviation (>= 0), not {self.noise}")
        if self.noise_model == NoiseModel.BOUNDED and not 0.0 <= self.noise < 1.0:
            raise ValueError(
                f"noise must be a bound in [0, 1) (a move's length off by at most that share), "
                f"not {self.noise}"
            )
        if self.angular_speed_dps <= 0.0 or self.linear_speed_mm_s <= 0.0:
            raise ValueError("angular and linear speeds must be positive")
        if self.ack_every < 0:
            raise ValueError(f"ack_every must be >= 0, not {self.ack_every}")
        if min(self.ack_interval_s, self.telemetry_interval_s, self.heartbeat_interval_s) <= 0.0:
            raise ValueError("ack, telemetry and heartbeat intervals must be positive")
        if not 0.0 <= self.lease_s < math.inf:
            raise ValueError(f"lease must be a finite number of seconds >= 0, not {self.lease_s}")

    @property
    def imperfect(self) -> bool:
        return self.slip > 0.0 or self.noise > 0.0
