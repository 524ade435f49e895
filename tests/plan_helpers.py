"""The paper's plans that tests share, and comparing poses."""

from __future__ import annotations

import dataclasses
import math

from planner import ExplicitCurve, Plan, plan

#: The paper's Fig. 4 parabola and Fig. 5 quartic.
PARABOLA = ExplicitCurve("x**2", x0=-2, x_end=2)
QUARTIC = ExplicitCurve("1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5", x0=-4, x_end=3)


def table1_plan() -> Plan:
    """The paper's Table 1 path (19 events)."""
    return plan(PARABOLA, alpha_deg=120, ds=1, actuators=3, direction=1)


def fig4_plan() -> Plan:
    """The parabola at Δs = 0.1 (Fig. 4)."""
    return plan(PARABOLA, alpha_deg=120, ds=0.1, actuators=3, direction=1)


def fig5_plan(x_end: float = QUARTIC.x_end) -> Plan:
    """The paper's Fig. 5 quartic (to ``x_end``: ``-1`` is its first two turns of ~50°)."""
    curve = dataclasses.replace(QUARTIC, x_end=x_end)
    return plan(curve, alpha_deg=30, ds=1, actuators=3, direction=1)


def pose_close(a: tuple[float, float, float], b: tuple[float, float, float], tol: float) -> bool:
    """Poses (x, y, α°) within ``tol`` in position (mm) and in heading (°, modulo 360)."""
    da = (a[2] - b[2]) % 360.0
    return math.hypot(a[0] - b[0], a[1] - b[1]) <= tol and min(da, 360.0 - da) <= tol
