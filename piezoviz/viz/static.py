"""The static part of a bench's scene: what a recording draws once, whatever runs.

The y-up mirror of the bench plane, the target curve, the robot's body (ring, cylinders,
axes, the active arrow's style), the styles of the plan's points, the path ahead and the
board's poses, and every time series' name and colour (:func:`log_scene`); the plan's
chords as one strip (:func:`log_planned_path`); the styles of the entities a viewer alone
gets merged (:func:`log_merged_styles`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Final

import numpy as np
import rerun as rr

from piezoviz.viz import scene
from piezoviz.viz.scene import FloatArray, RobotShape

#: The tracking error's name in the layout, on its own entity or on the measured path.
TRACKING_SERIES: Final = "tracking error (units)"
#: ε's name in the layout, on its own entity or on the planned points.
EPSILON_SERIES: Final = "ε planned (units)"


def log_planned_path(
    stream: rr.RecordingStream,
    path: Callable[[str], str],
    shape: RobotShape,
    x: FloatArray,
    y: FloatArray,
) -> None:
    """The plan's straight moves, the chords of the curve, as one static line strip."""
    stream.log(
        path(scene.PLAN_PATH),
        rr.LineStrips2D(
            [np.column_stack([x, y])],
            colors=[scene.PLAN_COLOR],
            radii=0.015 * shape.radius,
            draw_order=scene.DRAW_CURVE + 1,
        ),
        static=True,
    )


def log_scene(
    stream: rr.RecordingStream,
    path: Callable[[str], str],
    shape: RobotShape,
    actuators: int,
    curve_xy: tuple[FloatArray, FloatArray] | None,
) -> None:
    """Everything static of one bench's scene, under the entity paths ``path`` gives."""
    log, p = stream.log, path
    # rerun's 2D views draw y downwards (image convention, rerun issue #1387);
    # the bench plane has y up.  Mirroring the scene's root keeps the logged
    # values the bench's own (hover shows true x, y) and draws y up.
    log(p(scene.WORLD), rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    if curve_xy is not None:
        strip = np.column_stack([np.asarray(curve_xy[0]), np.asarray(curve_xy[1])])
        strip = strip[np.all(np.isfinite(strip), axis=1)]
        log(
            p(scene.CURVE),
            rr.LineStrips2D(
                [strip],
                colors=[scene.CURVE_COLOR],
                labels=["target curve"],
                draw_order=scene.DRAW_CURVE,
            ),
            static=True,
        )
    r = shape.radius
    log(
        p(scene.RING),
        rr.Ellipses2D(
            centers=[[0.0, 0.0], [0.0, 0.0]],
            half_sizes=[[r, r], [0.55 * r, 0.55 * r]],
            colors=[scene.RING_COLOR, scene.RING_COLOR],
            draw_order=scene.DRAW_ROBOT,
        ),
        static=True,
    )
    log(
        p(scene.CYLINDERS),
        rr.Points2D(
            shape.cylinder_centres(),
            radii=0.12 * r,
            colors=[scene.CYLINDER_COLOR] * 3,
            draw_order=scene.DRAW_ROBOT + 1,
        ),
        static=True,
    )
    log(p(scene.AXES), _arrow_style(shape, actuators), static=True)
    # Styling only, the values come with time.
    styles: dict[str, Any] = {
        scene.PLAN_POINTS: rr.Points2D.from_fields(
            radii=0.14 * r, colors=[scene.PLAN_COLOR], draw_order=scene.DRAW_PLAN
        ),
        scene.PLAN_AHEAD: rr.LineStrips2D.from_fields(
            colors=[scene.AHEAD_COLOR], radii=0.04 * r, draw_order=scene.DRAW_AHEAD
        ),
        scene.BOARD_PATH: rr.Points2D.from_fields(
            colors=[scene.BOARD_COLOR], radii=0.1 * r, draw_order=scene.DRAW_BOARD
        ),
    }
    for rel, style in styles.items():
        log(p(rel), style, static=True)
    series = {
        scene.ALPHA: ("α (°)", (90, 160, 255, 255)),
        scene.ERROR: (EPSILON_SERIES, scene.PLAN_COLOR),
        scene.TRACKING: (TRACKING_SERIES, scene.BOARD_COLOR),
        scene.ACKS: ("steps acknowledged", (160, 220, 160, 255)),
        scene.RESENDS: ("steps resent", (255, 120, 80, 255)),
        scene.MISSED: ("steps not heard (gap)", (255, 60, 60, 255)),
        scene.PLAN_ALPHA: ("planned α (°)", (90, 160, 255, 255)),
        scene.PLAN_ERROR: ("planned ε (units)", (255, 200, 0, 255)),
    }
    for rel, (name, color) in series.items():
        log(p(rel), rr.SeriesLines(names=name, colors=color), static=True)
    for rel, name in ((scene.THETA, "θ (°, + ccw / − cw)"), (scene.PLAN_THETA, "planned θ (°)")):
        log(p(rel), rr.SeriesPoints(names=name, markers="circle", marker_sizes=3.0), static=True)
    sectors = range(1, actuators + 1)
    log(
        p(scene.VOLTAGE),
        rr.SeriesLines(
            names=[f"sector {j} (V)" for j in sectors],
            colors=[scene.actuator_color(j) for j in sectors],
        ),
        static=True,
    )


def _arrow_style(shape: RobotShape, actuators: int) -> rr.Arrows2D:
    """The robot's arrows' styling only (the arrows come with time: a static component would
    shadow the same component's time series): the c axes thin and labelled, then the driven
    one thick."""
    r = shape.radius
    return rr.Arrows2D.from_fields(
        labels=[*(f"A{j + 1}" for j in range(actuators)), ""],
        radii=[0.03 * r] * actuators + [0.06 * r],
        draw_order=scene.DRAW_ROBOT + 2,
    )


def log_merged_styles(
    stream: rr.RecordingStream, path: Callable[[str], str], shape: RobotShape, actuators: int
) -> None:
    """The styling of what a viewer alone gets merged: the robot's arrows on the robot itself
    (with its pose), the tracking error on the measured path (with its points), ε on the
    planned points (with the moves')."""
    stream.log(path(scene.ROBOT), _arrow_style(shape, actuators), static=True)
    for rel, name, color in (
        (scene.BOARD_PATH, TRACKING_SERIES, scene.BOARD_COLOR),
        (scene.PLAN_POINTS, EPSILON_SERIES, scene.PLAN_COLOR),
    ):
        stream.log(path(rel), rr.SeriesLines(names=name, colors=color), static=True)
