"""The planner's one error type."""

from __future__ import annotations


class PlanError(ValueError):
    """A plan cannot be made: the message says what was wrong and what to do."""


def too_many_steps(max_steps: int) -> PlanError:
    """The error of a plan that needs more steps than its bound."""
    return PlanError(
        f"the plan needs more than {max_steps} steps; raise max_steps or use a larger Δs"
    )


def shorter_step(r: float, eps: float, max_error: float, ds: float, x: float, y: float) -> float:
    """The next trial radius when a step of radius r deviates by ε > max_error (requirement 4)."""
    r *= max(0.1, min(0.99, 0.995 * (max_error / eps) ** 0.5))
    if r < 1e-9 * ds:
        raise PlanError(
            f"no step from ({x:.6g}, {y:.6g}) keeps ε ≤ max_error = {max_error}: "
            f"the curve bends too sharply there"
        )
    return r
