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

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.events import Direction

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
CodeArray = npt.NDArray[np.int8]

TIE_EPS = 1e-9  # degrees: closer than this to a tie, the paper's matrix order decides


@dataclass(frozen=True, slots=True)
class Turn:
    """The turn before one move and the actuator that drives it (a :class:`Schedule` row)."""

    theta_deg: float
    direction: Direction
    actuator: int
    alpha_deg: float
    turned: bool


@dataclass(frozen=True, slots=True)
class Schedule:
    """Per move: the turn before it and the actuator that drives it.

    ``theta_deg`` is θ_min (0 where no turn is made: at or below the tolerance),
    ``direction`` :class:`~planner.events.Direction` CW or CCW, ``actuator`` 1..c,
    ``alpha_deg`` actuator 1's axis after the turn, in [0, 360).
    """

    theta_deg: FloatArray
    direction: CodeArray
    actuator: IntArray
    alpha_deg: FloatArray
    turned: npt.NDArray[np.bool_]
    carry: Carry | None = None  # the state after the last move (for the next block)

    def row(self, i: int) -> Turn:
        """Move ``i``'s turn and actuator, as plain values."""
        return Turn(
            float(self.theta_deg[i]),
            Direction(self.direction[i]),
            int(self.actuator[i]),
            float(self.alpha_deg[i]),
            bool(self.turned[i]),
        )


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
        direction[i] = Direction.CW if col == 0 else Direction.CCW
        if theta_min > tol_deg:
            alpha = alpha - theta_min if col == 0 else alpha + theta_min  # (12)
            theta[i] = theta_min
            turned[i] = True
        alpha_out[i] = alpha % 360.0
    return Schedule(theta, direction, actuator, alpha_out, turned)


@dataclass(frozen=True, slots=True)
class Carry:
    """Where the schedule stands between blocks of moves.

    ``alpha_deg``: actuator 1's axis now, in [0, 360); ``ref_deg``: the heading
    of the last move that turned (α itself before any turn), whose residue
    modulo β the next turn starts from; ``m``: the 0-based actuator of the last
    turn (None before any turn).
    """

    alpha_deg: float
    ref_deg: float
    m: int | None = None

    @classmethod
    def start(cls, alpha0_deg: float) -> Carry:
        alpha = reduce_deg(alpha0_deg)
        return cls(alpha, alpha, None)


def reduce_deg(angle: float) -> float:
    """``angle`` modulo 360° in [0, 360), exactly (``math.fmod`` does not round)."""
    r = math.fmod(float(angle), 360.0)
    if r < 0:
        r += 360.0  # rounds only for |r| below 360° · 2⁻⁵³
    return 0.0 if r >= 360.0 else r


def _mod360(a: FloatArray) -> FloatArray:
    r: FloatArray = np.mod(a, 360.0)
    return np.where(r >= 360.0, 0.0, r)


def schedule(
    phi_deg: FloatArray,
    alpha0_deg: float,
    c: int,
    tol_deg: float = 0.0,
    carry: Carry | None = None,
) -> Schedule:
    """The rotation schedule of moves with headings ``phi_deg`` (degrees), vectorised.

    Equal to :func:`schedule_reference` (the tests hold it so); a turn at or
    below ``tol_deg`` is not made, and the next turn starts from where the
    robot really points.  ``carry`` continues the schedule of earlier moves
    (``Schedule.carry``): a plan scheduled block by block is the same, bit for
    bit, as one scheduled at once, because no value accumulates along the
    plan.  After a turn the chosen actuator j points along φ, so α is
    φ − β(j − 1) modulo 360° (eq. 12 without the running sum's rounding); j
    itself is kept as an integer, advanced by the whole number of sectors each
    turn moves it.
    """
    phi = np.asarray(phi_deg, dtype=np.float64)
    state = carry if carry is not None else Carry.start(alpha0_deg)
    n = len(phi)
    beta = 360.0 / c
    if n == 0:
        empty = np.zeros(0)
        return Schedule(
            empty,
            np.zeros(0, dtype=np.int8),
            np.zeros(0, dtype=np.int64),
            empty,
            np.zeros(0, dtype=np.bool_),
            state,
        )
    # The reference before move i, modulo β: the heading of the last move that turned
    # (the carried reference at first).  Which moves turn depends on that, so iterate
    # on the set of turns: it settles in one or two passes, since a skipped turn
    # changes the next θ by ≤ tol.
    turned = np.ones(n, dtype=np.bool_)
    for _ in range(8):
        idx = np.where(turned, np.arange(n), -1)
        last = np.maximum.accumulate(idx)
        prev_last = np.concatenate(([-1], last[:-1]))
        ref = np.where(prev_last >= 0, phi[np.maximum(prev_last, 0)], state.ref_deg)
        r_cw = (ref - phi) % beta  # the smallest clockwise entry of Θ
        r_ccw = (phi - ref) % beta  # the smallest counterclockwise entry
        cw = r_cw <= r_ccw
        theta = np.where(cw, r_cw, r_ccw)
        new_turned = theta > tol_deg
        if np.array_equal(new_turned, turned):
            break
        turned = new_turned
    else:  # pragma: no cover - the set of turns did not settle: take the paper's loop
        return _reference_with_carry(phi, state, c, tol_deg)
    ties = np.abs(r_cw - r_ccw) < TIE_EPS
    ties &= theta > tol_deg
    if np.any(ties):
        # Equal cw and ccw turns (θ = β/2): the paper's matrix order decides.
        return _reference_with_carry(phi, state, c, tol_deg)
    signed = np.where(cw, -theta, theta)
    turns = np.nonzero(turned)[0]
    m_turn = np.zeros(len(turns), dtype=np.int64)
    if len(turns):
        phi_t = phi[turns]
        if state.m is None:
            # The first turn of the plan: α0 + θ, and the actuator that lands on φ.
            a1 = state.alpha_deg + float(signed[turns[0]])
            m_first = int(np.rint(((phi_t[0] - a1) % 360.0) / beta)) % c
            phi_p = np.concatenate(([phi_t[0]], phi_t[:-1]))
            q = np.rint((phi_t - phi_p - signed[turns]) / beta).astype(np.int64)
            q[0] = m_first
            m_turn = np.cumsum(q) % c
        else:
            phi_p = np.concatenate(([state.ref_deg], phi_t[:-1]))
            q = np.rint((phi_t - phi_p - signed[turns]) / beta).astype(np.int64)
            m_turn = (state.m + np.cumsum(q)) % c
    alpha_turn = _mod360(phi[turns] - beta * m_turn) if len(turns) else np.zeros(0)
    # α after each move: that of the last turn so far (the carried α before any).
    after = np.maximum.accumulate(np.where(turned, np.arange(n), -1))
    slot = np.cumsum(turned) - 1  # index into `turns` of the last turn so far
    alpha = np.where(
        after >= 0, alpha_turn[np.maximum(slot, 0)] if len(turns) else 0.0, state.alpha_deg
    )
    # The actuator: the turned one, else the one whose axis is nearest φ.
    j0 = np.rint(((phi - alpha) % 360.0) / beta).astype(np.int64) % c
    if len(turns):
        j0[turns] = m_turn
    new_carry = (
        Carry(float(alpha_turn[-1]), float(phi[turns[-1]]), int(m_turn[-1]))
        if len(turns)
        else state
    )
    return Schedule(
        np.where(turned, theta, 0.0),
        np.where(cw, Direction.CW, Direction.CCW).astype(np.int8),
        j0 + 1,
        alpha,
        turned,
        new_carry,
    )


def turn(phi_deg: float, alpha0_deg: float, c: int, tol_deg: float = 0.0) -> Turn:
    """:func:`schedule` of the one move ``phi_deg`` from α0, in plain floats.

    Equal to ``schedule(np.array([phi_deg]), alpha0_deg, c, tol_deg)``'s row bit
    for bit (the tests hold it so): the closed loop turns one move at a time, and
    numpy on arrays of one costs most of its step.  Python's float ``%`` and
    ``round`` are numpy's ``%`` and ``rint``; a tie or a heading that is not
    finite is left to :func:`schedule`.
    """
    alpha = reduce_deg(alpha0_deg)
    beta = 360.0 / c
    r_cw = (alpha - phi_deg) % beta if math.isfinite(phi_deg) else math.nan
    r_ccw = (phi_deg - alpha) % beta if math.isfinite(phi_deg) else math.nan
    cw = r_cw <= r_ccw
    theta = r_cw if cw else r_ccw
    turned = theta > tol_deg
    if not math.isfinite(theta) or (turned and abs(r_cw - r_ccw) < TIE_EPS):
        return schedule(np.array([phi_deg]), alpha0_deg, c, tol_deg).row(0)
    if turned:
        a1 = alpha + (-theta if cw else theta)
        m = round(((phi_deg - a1) % 360.0) / beta) % c
        r = (phi_deg - beta * m) % 360.0
        alpha = 0.0 if r >= 360.0 else r
    else:
        m = round(((phi_deg - alpha) % 360.0) / beta) % c
    direction = Direction.CW if cw else Direction.CCW
    return Turn(theta if turned else 0.0, direction, m + 1, alpha, turned)


def _reference_with_carry(phi: FloatArray, state: Carry, c: int, tol_deg: float) -> Schedule:
    """The paper's loop from a carried state (ties), with the carry it leaves."""
    s = schedule_reference(phi, state.alpha_deg, c, tol_deg)
    turns = np.nonzero(s.turned)[0]
    if len(turns) == 0:
        return s
    k = int(turns[-1])
    return Schedule(
        s.theta_deg,
        s.direction,
        s.actuator,
        s.alpha_deg,
        s.turned,
        Carry(float(s.alpha_deg[k]), float(phi[k]), int(s.actuator[k]) - 1),
    )
