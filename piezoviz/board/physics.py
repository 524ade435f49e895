"""The simulated robot: what a step drives and how the pose follows.

The robot (Bansevicius, Drukteiniene and Kulvietis, 2009): a ring of
``c`` sectors, actuator ``j``'s axis at γ_j = α + β·(j − 1), β = 360°/c.

* **rotate** drives every sector with the same harmonic voltage, phases β
  apart (a travelling wave); ``ccw`` orders the phases 0, β, 2β, …, ``cw`` the
  reverse.  The robot turns on the spot: α ← α + θ (ccw) or α − θ (cw)
  (the paper's step 7).
* **move** drives actuator ``j``'s sector alone: the robot slides Δs along γ_j.
* **start** places the robot at the step's planned (x, y, α).

An imperfect robot (:func:`motion` with an ``rng``) loses the share ``slip`` of
every commanded θ and Δs, and errs by ``noise`` per step, in one of two models
(:class:`NoiseModel`): **bounded** (the default) — each move's length is off by
at most ``noise`` relative and its direction by at most ``noise`` rad (uniform),
a turn only slips — so that one move never lands more than about
(slip + noise)·Δs from where it was sent; **gaussian** — θ, Δs (relative) and
the move's direction (rad) each off by a Gaussian error of σ = ``noise``, which
has no largest value.

:func:`step_problem` is the one validator of a step; the board executes only
steps it passes.  How long a step takes is the bench's time model (:mod:`piezoviz.pace`).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterable
from enum import StrEnum
from typing import Final, NamedTuple

from transports.messages import Step
from transports.protocol import Direction, RejectCode, StepKind

__all__ = [
    "MAX_DS_MM",
    "Drive",
    "Integrate",
    "NoiseModel",
    "Pose",
    "motion",
    "sector_drive",
    "sector_voltages",
    "step_problem",
    "wrap_deg",
]

#: The longest move a board takes (mm): a step, not a journey (and never an infinite pose).
MAX_DS_MM: Final = 1e6

_START: Final = StepKind.START.value
_ROTATE: Final = StepKind.ROTATE.value
_MOVE: Final = StepKind.MOVE.value
_CCW: Final = Direction.CCW.value
_TURNS: Final = (Direction.CW.value, _CCW)


class NoiseModel(StrEnum):
    """How a step's ``noise`` is drawn (see the module doc)."""

    #: Each move's length off by at most noise (relative), its direction by at most noise
    #: rad, uniform; a turn only slips.
    BOUNDED = "bounded"
    #: θ, Δs (relative) and a move's direction (rad), each off by a Gaussian of σ = noise.
    GAUSSIAN = "gaussian"


class Pose(NamedTuple):
    """The robot's centre (mm) and actuator 1's axis α (°, in [0, 360))."""

    x: float
    y: float
    alpha_deg: float


class Drive(NamedTuple):
    """What the board drives on its sectors: one amplitude (V) and phase (°) each."""

    amplitudes: tuple[float, ...]
    phases_deg: tuple[float, ...]
    frequency_hz: float


def wrap_deg(angle: float) -> float:
    """``angle`` in [0, 360) (plain ``%`` gives 360.0 for tiny negative angles)."""
    wrapped = angle % 360.0
    return 0.0 if wrapped >= 360.0 else wrapped


def step_problem(step: Step, actuators: int) -> tuple[RejectCode, str] | None:
    """Why a board of ``actuators`` sectors cannot execute ``step``, or None.

    A move needs an actuator in 1..c and 0 ≤ Δs ≤ :data:`MAX_DS_MM`; a rotate an
    actuator in 1..c, cw or ccw and 0 ≤ θ ≤ 360°; a start a finite pose.  The
    common case (a valid move or rotate) is decided by one comparison chain.
    """
    kind = step.kind
    seq = step.seq
    if kind == _MOVE:
        if 0 < step.actuator <= actuators and 0.0 <= step.ds <= MAX_DS_MM:
            return None
    elif kind == _ROTATE:
        if (
            0 < step.actuator <= actuators
            and 0.0 <= step.theta_deg <= 360.0
            and step.direction in _TURNS
        ):
            return None
    elif kind == _START:
        if math.isfinite(step.x) and math.isfinite(step.y) and math.isfinite(step.alpha_deg):
            return None
        return RejectCode.BAD_VALUE, f"step {seq}: a start's pose must be finite"
    else:
        return RejectCode.UNKNOWN_KIND, f"step {seq}: unknown kind {kind}"
    if not 1 <= step.actuator <= actuators:
        return (
            RejectCode.BAD_ACTUATOR,
            f"step {seq}: actuator {step.actuator} not in 1..{actuators}",
        )
    if kind == _MOVE:
        return RejectCode.BAD_VALUE, f"step {seq}: Δs {step.ds} not in 0..{MAX_DS_MM:g} mm"
    if step.direction not in _TURNS:
        return (
            RejectCode.BAD_DIRECTION,
            f"step {seq}: a rotate needs cw or ccw, got {step.direction}",
        )
    return RejectCode.BAD_VALUE, f"step {seq}: θ {step.theta_deg} not in 0..360°"


def sector_drive(
    kind: int,
    actuator: int,
    direction: int,
    *,
    actuators: int,
    amplitude_v: float,
    frequency_hz: float,
) -> Drive:
    """The harmonic drive of one step.

    A rotate excites all ``actuators`` sectors with phases β = 360°/c apart,
    increasing with the sector number for ``ccw`` and decreasing for ``cw``;
    a move excites sector ``actuator`` alone (phase 0); anything else drives
    nothing.
    """
    c = actuators
    if kind == _ROTATE:
        beta = 360.0 / c
        sign = 1.0 if direction == Direction.CCW else -1.0
        phases = tuple((sign * beta * k) % 360.0 for k in range(c))
        return Drive((amplitude_v,) * c, phases, frequency_hz)
    if kind == _MOVE and 1 <= actuator <= c:
        amplitudes = tuple(amplitude_v if k == actuator - 1 else 0.0 for k in range(c))
        return Drive(amplitudes, (0.0,) * c, frequency_hz)
    return Drive((0.0,) * c, (0.0,) * c, frequency_hz)


def sector_voltages(drive: Drive, time_s: float) -> list[float]:
    """The instantaneous sector voltages (V) of ``drive`` at bench time ``time_s``."""
    omega_t = 2.0 * math.pi * drive.frequency_hz * time_s
    return [
        a * math.sin(omega_t + math.radians(p))
        for a, p in zip(drive.amplitudes, drive.phases_deg, strict=True)
    ]


Integrate = Callable[
    [Iterable[Step], float, float, float, float], tuple[float, float, float, float]
]


def motion(
    actuators: int,
    angular_speed_dps: float,
    linear_speed_mm_s: float,
    *,
    slip: float = 0.0,
    noise: float = 0.0,
    noise_model: NoiseModel = NoiseModel.BOUNDED,
    rng: random.Random | None = None,
) -> Integrate:
    """How steps move the robot: ``integrate(steps, x, y, α, t)`` is the pose (x, y, α)
    and bench time after valid ``steps`` (see :func:`step_problem`) from (x, y, α) at
    ``t``, on ``actuators`` sectors at speeds ω (°/s) and v (mm/s), with the ``slip``
    and ``noise`` (in ``noise_model``, see the module doc) of an imperfect robot when
    ``rng`` is given.

    A move slides Δs along γ_j = α + β·(j − 1) in Δs/v; a rotate turns by θ (ccw: +,
    cw: −) in θ/ω; a start places the robot at its planned pose in no time.  One loop
    over many steps: this is the board's hot path.
    """
    beta = 360.0 / actuators
    inv_w, inv_v = 1.0 / angular_speed_dps, 1.0 / linear_speed_mm_s
    cos, sin, radians, degrees = math.cos, math.sin, math.radians, math.degrees
    keep = 1.0 - slip
    gaussian = noise_model == NoiseModel.GAUSSIAN
    if rng is None:
        draw: Callable[[], float] | None = None
    elif gaussian:
        draw = rng.gauss  # σ 1
    else:
        uniform = rng.random

        def draw() -> float:  # in [-1, 1)
            return 2.0 * uniform() - 1.0

    turn_noise = noise if gaussian else 0.0

    def integrate(
        steps: Iterable[Step], x: float, y: float, a: float, t: float
    ) -> tuple[float, float, float, float]:
        for step in steps:
            kind = step.kind
            if kind == _MOVE:
                ds = step.ds
                axis = a + beta * (step.actuator - 1)
                if draw is not None:
                    ds = ds * keep * (1.0 + noise * draw())
                    axis += degrees(noise * draw())
                axis = radians(axis)
                x += ds * cos(axis)
                y += ds * sin(axis)
                t += ds * inv_v
            elif kind == _ROTATE:
                theta = step.theta_deg
                t += theta * inv_w
                if draw is not None:
                    theta = theta * keep * (1.0 + turn_noise * draw() if turn_noise else 1.0)
                a = (a + theta if step.direction == _CCW else a - theta) % 360.0
                if a >= 360.0:  # -1e-20 % 360 is 360.0
                    a = 0.0
            else:  # a start places the robot
                x, y, a = step.x, step.y, wrap_deg(step.alpha_deg)
        return x, y, a, t

    return integrate
