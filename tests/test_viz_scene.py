"""The robot and the bench as arrays: colours, arrows, distances."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples

from piezoviz.viz import scene
from piezoviz.viz.scene import PolylineDistance, RobotShape
from planner.events import Direction, StepKind


def test_the_driven_sector_is_lit_and_the_others_dimmed() -> None:
    kind = np.array([StepKind.START, StepKind.ROTATE, StepKind.MOVE], dtype=np.int8)
    sector = np.array([0, -1, 2])
    colors = scene.axis_colors(kind, sector, 3).reshape(3, 3, 4)
    assert colors[0, :, 3].tolist() == [scene.DIM_ALPHA] * 3  # nothing driven
    assert colors[1, :, 3].tolist() == [255] * 3  # a turn: all lit
    assert colors[2, :, 3].tolist() == [scene.DIM_ALPHA, 255, scene.DIM_ALPHA]
    assert tuple(colors[2, 1]) == scene.actuator_color(2)


def test_a_turn_arrow_points_the_way_of_the_turn_and_a_move_along_its_axis() -> None:
    shape = RobotShape(actuators=3, radius=1.0)
    kind = np.array([StepKind.ROTATE, StepKind.ROTATE, StepKind.MOVE, StepKind.MOVE], dtype=np.int8)
    sector = np.array([-1, -1, 1, 3])
    direction = np.array(
        [Direction.CCW, Direction.CW, Direction.NONE, Direction.NONE], dtype=np.int8
    )
    origins, vectors, colors = scene.active_arrows(kind, sector, direction, shape)
    assert vectors[0, 1] > 0 > vectors[1, 1]  # ccw: +y at actuator 1's tip; cw: −y
    assert tuple(colors[0]) == scene.CCW_COLOR
    assert tuple(colors[1]) == scene.CW_COLOR
    assert np.allclose(vectors[2] / np.linalg.norm(vectors[2]), [1, 0])
    angle = np.degrees(np.arctan2(vectors[3, 1], vectors[3, 0])) % 360
    assert angle == pytest.approx(240.0)  # actuator 3 is β·2 from actuator 1
    assert np.allclose(origins[2:], 0)


def test_the_robots_arrows_are_its_axes_then_the_driven_one_in_one_row_a_step() -> None:
    """One entity draws the robot's arrows: per step the c axes (from the centre, lit or
    dimmed), then the driven axis or the turn's direction, as the two entities drew them."""
    shape = RobotShape(actuators=4, radius=1.0)
    kind = np.array([StepKind.START, StepKind.ROTATE, StepKind.MOVE], dtype=np.int8)
    sector = np.array([0, -1, 3])
    direction = np.array([Direction.NONE, Direction.CW, Direction.NONE], dtype=np.int8)
    origins, vectors, colors = shape.arrows(kind, sector, direction)
    assert origins.shape == vectors.shape == (3 * 5, 2)
    assert colors.shape == (3 * 5, 4)
    active_origins, active_vectors, active_colors = scene.active_arrows(
        kind, sector, direction, shape
    )
    axes = scene.axis_colors(kind, sector, 4).reshape(3, 4, 4)
    for i in range(3):
        row = slice(5 * i, 5 * i + 4)
        assert np.array_equal(vectors[row], shape.axis_vectors())
        assert np.array_equal(origins[row], np.zeros((4, 2)))
        assert np.array_equal(colors[row], axes[i])
        assert np.array_equal(origins[5 * i + 4], active_origins[i])
        assert np.array_equal(vectors[5 * i + 4], active_vectors[i])
        assert np.array_equal(colors[5 * i + 4], active_colors[i])


def test_theta_carries_its_direction_as_sign() -> None:
    theta = np.array([10.0, 20.0, 0.0])
    direction = np.array([Direction.CCW, Direction.CW, Direction.NONE], dtype=np.int8)
    assert scene.signed_theta(theta, direction).tolist() == [10.0, -20.0, 0.0]


@given(st.floats(-720, 720, allow_nan=False))
def test_the_heading_quaternion_turns_x_by_alpha(alpha: float) -> None:
    x, y, z, w = scene.z_quaternions(np.array([alpha]))[0].astype(float)
    # Rotate (1, 0, 0) by the quaternion about z: (cos 2θ, sin 2θ) with θ = α/2.
    angle = np.degrees(np.arctan2(2 * w * z + 2 * x * y, 1 - 2 * (y * y + z * z)))
    assert (angle - alpha + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-3)


points = st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10)), min_size=2, max_size=12)


@settings(max_examples=examples(60), deadline=None)
@given(points, st.tuples(st.floats(-20, 20), st.floats(-20, 20)))
def test_polyline_distance_is_the_smallest_distance_to_any_segment(
    vertices: list[tuple[float, float]], query: tuple[float, float]
) -> None:
    xy = np.array(vertices)
    distance = PolylineDistance(xy[:, 0], xy[:, 1])
    # Reference: dense samples along every segment (an upper bound converging to the truth).
    t = np.linspace(0, 1, 2001)[:, None]
    samples = np.concatenate([a + t * (b - a) for a, b in itertools.pairwise(xy)])
    reference = np.min(np.hypot(samples[:, 0] - query[0], samples[:, 1] - query[1]))
    got = distance(np.array([query[0]]), np.array([query[1]]))[0]
    seg = np.max(np.hypot(*(xy[1:] - xy[:-1]).T))
    assert got <= reference + 1e-9
    assert got >= reference - seg / 2000 - 1e-9


def test_polyline_distance_is_zero_on_the_vertices() -> None:
    xs = np.linspace(-2, 2, 50)
    distance = PolylineDistance(xs, xs**2, block=7)
    assert np.allclose(distance(xs, xs**2), 0.0)
    # Below the vertex at x = 0: 1 + the chord's sag there ((h/2)², h = 4/49).
    assert distance(np.array([0.0]), np.array([-1.0]))[0] == pytest.approx(1 + (2 / 49) ** 2)
