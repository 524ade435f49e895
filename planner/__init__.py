"""The rotating mobile piezorobot's trajectory planner (Bansevicius et al., 2009).

Pure algorithm: curves and numbers in, a columnar :class:`Plan` of step events
out.  No logging, no transport, no printing.

>>> from planner import ExplicitCurve, plan
>>> p = plan(ExplicitCurve("x**2", x0=-2, x_end=2), alpha_deg=120, ds=1, actuators=3)
>>> len(p), p.rotations, p.moves
(19, 9, 9)
"""

from __future__ import annotations

from planner.curves import Curve, ExplicitCurve, ImplicitCurve, ParametricCurve
from planner.errors import PlanError
from planner.events import FIELDS, Direction, Plan, StepEvent, StepKind
from planner.expr import Expression
from planner.plan import PlanOptions, assemble, plan, plan_blocks

__all__ = [
    "FIELDS",
    "Curve",
    "Direction",
    "ExplicitCurve",
    "Expression",
    "ImplicitCurve",
    "ParametricCurve",
    "Plan",
    "PlanError",
    "PlanOptions",
    "StepEvent",
    "StepKind",
    "assemble",
    "plan",
    "plan_blocks",
]
