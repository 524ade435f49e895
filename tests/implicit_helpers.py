"""The implicit planner's oracle: its step points taken one by one, as the method reads."""

from __future__ import annotations

import math

import numpy as np

from planner.curves import ImplicitCurve
from planner.errors import PlanError, too_many_steps
from planner.trace import FloatArray, Trace, check_on_curve, polish, trace


def steps_reference(
    curve: ImplicitCurve, ds: float, *, direction: int, max_steps: int
) -> tuple[FloatArray, FloatArray, Trace]:
    """Step points on an implicit curve, one by one in Python: the oracle of
    :func:`planner.implicit.step_blocks`.

    Start included, with the dense trace (nodes Δs/8 apart) they came from.

    The start and the end must lie on the curve to within one step Δs
    (:func:`~planner.trace.check_on_curve`).
    """
    check_on_curve(curve, ds)
    tr = trace(curve, spacing=ds / 8, direction=direction, max_length=(max_steps + 2) * ds * 4)
    nx, ny = tr.x, tr.y
    out_x, out_y = [float(nx[0])], [float(ny[0])]
    k = 0  # trace node at or behind the robot
    n = len(nx)
    while len(out_x) <= max_steps + 1:
        xi, yi = out_x[-1], out_y[-1]
        d2 = (nx[k + 1 :] - xi) ** 2 + (ny[k + 1 :] - yi) ** 2
        hit = np.nonzero(d2 >= ds * ds)[0]
        if len(hit) == 0:
            break  # the next intersection would pass the end
        j = k + 1 + int(hit[0])
        # Linear guess between nodes j−1 and j, then Newton onto both equations.
        da = math.sqrt(float((nx[j - 1] - xi) ** 2 + (ny[j - 1] - yi) ** 2))
        db = math.sqrt(float(d2[hit[0]]))
        u = 0.0 if db == da else (ds - da) / (db - da)
        gx = float(nx[j - 1] + u * (nx[j] - nx[j - 1]))
        gy = float(ny[j - 1] + u * (ny[j] - ny[j - 1]))
        x, y = polish(curve, xi, yi, gx, gy, ds)
        if (
            math.dist((x, y), (gx, gy)) > ds / 4
            or abs(math.dist((x, y), (xi, yi)) - ds) > 1e-9 * ds
        ):
            x, y = gx, gy  # Newton left the neighbourhood: keep the traced point
        out_x.append(x)
        out_y.append(y)
        k = j - 1
    else:
        raise too_many_steps(max_steps)
    if n < 2:
        raise PlanError(f"the curve {curve.label} is too short to trace")
    return np.array(out_x), np.array(out_y), tr
