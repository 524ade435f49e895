"""The rotation schedule: which actuator drives each move, and how far to turn first.

For every move of heading φ_i the paper builds the c × 2 matrix Θ (eqs. 8–11)

    γ_j  = α + β (j − 1)                           (8)
    θ_j1 = (360° + γ_j − φ_i) mod 360°   clockwise   (9)
    θ_j2 = (360° − γ_j + φ_i) mod 360°   counterclockwise (10)

takes θ_min = min(Θ) — its row is the actuator, its column the turn direction —
and updates α ← α ∓ θ_min (12).  After the turn the chosen actuator's axis points
along φ_i, so α ≡ φ_i (mod β): the next turn depends only on the headings.  The
smallest clockwise entry is (α − φ) mod β and the smallest counterclockwise one
β minus that, so the whole schedule is a vectorised function of the headings
(:func:`schedule`).  :func:`schedule_reference` is the paper's loop, written out
step by step; the tests hold the two equal, and :func:`schedule` falls back to
it where floating point leaves the choice tied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.events import DIR_CCW, DIR_CW

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
CodeArray = npt.NDArray[np.int8]

TIE_EPS = 1e-9  # degrees: closer than this to a tie, the paper's matrix order decides


@dataclass(frozen=True, slots=True)
class Schedule:
    """Per move: the turn before it and the actuator that drives it.

    ``theta_deg`` is θ_min (0 where no turn is made: at or below the tolerance),
    ``direction`` DIR_CW or DIR_CCW, ``actuator`` 1..c, ``alpha_deg`` actuator
    1's axis after the turn, in [0, 360).
    """

    theta_deg: FloatArray
    direction: CodeArray
    actuator: IntArray
    alpha_deg: FloatArray
    turned: npt.NDArray[np.bool_]


def theta_matrix(alpha_deg: float, phi_deg: float, c: int) -> FloatArray:
    """The paper's Θ (eqs. 8–10): c rows (actuators) × 2 columns (cw, ccw), degrees."""
    beta = 360.0 / c
    gamma = alpha_deg + beta * np.arange(c)
    cw = (360.0 + gamma - phi_deg) % 360.0
    ccw = (360.0 - gamma + phi_deg) % 360.0
    return np.stack([cw, ccw], axis=1)


def schedule_reference(
    phi_deg: FloatArray, alpha0_deg: float, c: int, tol_deg: float = 0.0
) -> Schedule:
    """The paper's method step by step (eqs. 8–12): the oracle for :func:`schedule`."""
    n = len(phi_deg)
    theta = np.zeros(n)
    direction = np.zeros(n, dtype=np.int8)
    actuator = np.zeros(n, dtype=np.int64)
    alpha_out = np.zeros(n)
    turned = np.zeros(n, dtype=np.bool_)
    alpha = float(alpha0_deg)
    for i in range(n):
        matrix = theta_matrix(alpha, float(phi_deg[i]), c)
        flat = int(np.argmin(matrix))  # row-major: the first minimum, as one reads Θ
        row, col = divmod(flat, 2)
        theta_min = float(matrix[row, col])
        actuator[i] = row + 1
        direction[i] = DIR_CW if col == 0 else DIR_CCW
        if theta_min > tol_deg:
            alpha = alpha - theta_min if col == 0 else alpha + theta_min  # (12)
            theta[i] = theta_min
            turned[i] = True
        alpha_out[i] = alpha % 360.0
    return Schedule(theta, direction, actuator, alpha_out, turned)


def schedule(phi_deg: FloatArray, alpha0_deg: float, c: int, tol_deg: float = 0.0) -> Schedule:
    """The rotation schedule of moves with headings ``phi_deg`` (degrees), vectorised.

    Equal to :func:`schedule_reference` (the tests hold it so); a turn at or
    below ``tol_deg`` is not made, and the next turn starts from where the
    robot really points.
    """
    phi = np.asarray(phi_deg, dtype=np.float64)
    n = len(phi)
    if n == 0:
        return schedule_reference(phi, alpha0_deg, c, tol_deg)
    beta = 360.0 / c
    # α before move i, modulo β: the heading of the last move that turned (α0 at first).
    # Which moves turn depends on that, so iterate on the set of turns: it settles
    # in one or two passes, since a skipped turn changes the next θ by ≤ tol.
    turned = np.ones(n, dtype=np.bool_)
    for _ in range(8):
        idx = np.where(turned, np.arange(n), -1)
        last = np.maximum.accumulate(idx)
        prev_last = np.concatenate(([-1], last[:-1]))
        ref = np.where(prev_last >= 0, phi[np.maximum(prev_last, 0)], alpha0_deg)
        r_cw = (ref - phi) % beta  # the smallest clockwise entry of Θ
        r_ccw = (phi - ref) % beta  # the smallest counterclockwise entry
        cw = r_cw <= r_ccw
        theta = np.where(cw, r_cw, r_ccw)
        new_turned = theta > tol_deg
        if np.array_equal(new_turned, turned):
            break
        turned = new_turned
    else:  # pragma: no cover - the set of turns did not settle: take the paper's loop
        return schedule_reference(phi, alpha0_deg, c, tol_deg)
    ties = np.abs(r_cw - r_ccw) < TIE_EPS
    ties &= theta > tol_deg
    if np.any(ties):
        # Equal cw and ccw turns (θ = β/2): the paper's matrix order decides.
        return schedule_reference(phi, alpha0_deg, c, tol_deg)
    signed = np.where(turned, np.where(cw, -theta, theta), 0.0)
    alpha = alpha0_deg + np.cumsum(signed)
    # The actuator whose axis points along φ after the turn (or nearest it, if none).
    j0 = np.rint(((phi - alpha) % 360.0) / beta).astype(np.int64) % c
    return Schedule(
        np.where(turned, theta, 0.0),
        np.where(cw, DIR_CW, DIR_CCW).astype(np.int8),
        j0 + 1,
        alpha % 360.0,
        turned,
    )
