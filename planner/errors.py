"""The planner's one error type."""

from __future__ import annotations


class PlanError(ValueError):
    """A plan cannot be made: the message says what was wrong and what to do."""
