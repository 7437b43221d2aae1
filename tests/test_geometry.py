"""Frame transforms and the outline's perimeter coordinate."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pymrecon.core.frames import global_to_local, local_to_global, point_velocity, rotate
from pymrecon.core.outline import FACES

from .conftest import make_car

coord = st.floats(-100, 100, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)


@given(coord, coord, coord, coord, angle)
def test_local_global_round_trip(px, py, ox, oy, a):
    p = np.array([px, py])
    back = global_to_local(local_to_global(p, [ox, oy], a), [ox, oy], a)
    np.testing.assert_allclose(back, p, atol=1e-9)


@given(coord, coord, angle, angle)
def test_rotation_preserves_length_and_composes(x, y, a, b):
    v = np.array([x, y])
    np.testing.assert_allclose(
        np.linalg.norm(rotate(v, a)), np.linalg.norm(v), rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(rotate(rotate(v, a), b), rotate(v, a + b), atol=1e-9)


def test_rotation_direction_is_counter_clockwise():
    np.testing.assert_allclose(rotate([1.0, 0.0], np.pi / 2), [0.0, 1.0], atol=1e-15)


@given(coord, coord, st.floats(-5, 5), coord, coord, angle)
def test_point_velocity_is_frame_independent(vx, vy, w, rx, ry, a):
    """Rotating the body state rotates the point velocity: the transforms agree."""
    v, r = np.array([vx, vy]), np.array([rx, ry])
    np.testing.assert_allclose(
        rotate(point_velocity(v, w, r), a), point_velocity(rotate(v, a), w, rotate(r, a)), atol=1e-9
    )


@given(st.sampled_from(FACES), st.floats(-0.8, 0.8))
def test_face_offset_round_trip_and_point_on_outline(face, offset):
    car = make_car(front_overhang_m=0.7)
    s = car.part_from_face(face, offset)
    assert 0 <= s < car.perimeter_m
    assert car.face_of_part(s) == (face, pytest.approx(offset, abs=1e-9))
    point, normal = car.part_point(s)
    # on the outline: on the boundary of the rectangle, and the normal points outward
    front, rear, w = car.cm_to_front_m, car.cm_to_rear_m, car.half_width_m
    on_x = np.isclose(point[0], front) or np.isclose(point[0], -rear)
    on_y = np.isclose(abs(point[1]), w)
    assert on_x or on_y
    assert -rear - 1e-9 <= point[0] <= front + 1e-9 and abs(point[1]) <= w + 1e-9
    np.testing.assert_allclose(np.linalg.norm(normal), 1.0)
    assert np.dot(point + 0.01 * normal - [0.5 * (front - rear), 0], normal) > 0


def test_perimeter_coordinate_runs_counter_clockwise_from_the_front_centre(car):
    p0, n0 = car.part_point(0.0)
    np.testing.assert_allclose(p0, [car.cm_to_front_m, 0.0])
    np.testing.assert_allclose(n0, [1.0, 0.0])
    quarter, _ = car.part_point(car.half_width_m + 0.5 * car.length_m)  # middle of the left side
    np.testing.assert_allclose(
        quarter, [0.5 * (car.cm_to_front_m - car.cm_to_rear_m), car.half_width_m]
    )
    wrapped, _ = car.part_point(car.perimeter_m + 0.2)
    np.testing.assert_allclose(wrapped, car.part_point(0.2)[0])
