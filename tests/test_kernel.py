"""The compiled step kernel against the readable numpy reference and against geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pymrecon.core import kernel, tyres
from pymrecon.model.scenario import Scene
from pymrecon.motion.pymunk.engine import BodyStart, MotionConstants

from .conftest import make_car

SCENE = Scene(mu=0.7, g_mps2=9.81)
DT = 0.002
READ = np.arange(6, dtype=np.intp)  # x, y, angle, vx, vy, omega
WRITE = np.arange(3, dtype=np.intp)  # fx, fy, torque


def bodies(n: int, seed: int, scale: float = 1.0):
    """n random body states, some nearly at rest (within the friction cap), and constants."""
    rng = np.random.default_rng(seed)
    cars = [make_car(), make_car(mass_kg=1700.0, length_m=4.9, width_m=1.9)]
    starts = [
        BodyStart(cars[i % 2], np.zeros(2), 0.0, rng.normal(0, 8, 2), rng.normal(0, 2))
        for i in range(n)
    ]
    constants = MotionConstants.of(starts, SCENE, DT)
    raw = np.column_stack(
        [
            rng.uniform(-50, 50, (n, 2)),
            rng.uniform(-7, 7, n),
            rng.normal(0, 8, (n, 2)) * scale,
            rng.normal(0, 2, n) * scale,
        ]
    )
    raw[: n // 4, 3:6] *= 1e-3  # slow enough for the cap near standstill
    return constants, raw


def run_kernel(constants, raw, partner=None, held=None, near=None):
    n = len(raw)
    out = np.zeros((n, 3))
    rest = np.zeros(n, dtype=bool)
    moving = np.zeros(1, dtype=np.intp)
    partner = np.full(n, -1, dtype=np.intp) if partner is None else partner
    held = np.zeros(n, dtype=bool) if held is None else held
    near = np.zeros(n, dtype=bool) if near is None else near
    rows = np.empty(2 * n, dtype=np.intp)
    counts = np.zeros(3, dtype=np.intp)
    kernel.step(
        raw, READ, out, WRITE, constants.packed(DT), np.zeros(n, dtype=np.intp), moving, rest,
        partner, held, near, np.array([1e-6, 0.5, 1.0]), rows, counts, np.empty((n, 2)),
    )  # fmt: skip
    return out, rest, counts, rows


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_forces_equal_the_numpy_reference(seed):
    constants, raw = bodies(64, seed)
    out, rest, _, _ = run_kernel(constants, raw)
    force, torque = tyres.chassis_forces(
        raw[:, 2],
        raw[:, 3:5],
        raw[:, 5],
        constants.wheels,
        constants.wheel_friction,
        constants.cap_mass,
        constants.aero,
        DT,
    )
    expected_rest = tyres.at_rest(
        raw[:, 3:5], raw[:, 5], constants.speed_threshold, constants.yaw_threshold
    )
    np.testing.assert_array_equal(rest, expected_rest)
    moving = ~rest
    assert moving.sum() > 40 and rest.sum() > 0
    np.testing.assert_allclose(out[moving, 0:2], force[moving], rtol=1e-12, atol=1e-8)
    np.testing.assert_allclose(out[moving, 2], torque[moving], rtol=1e-12, atol=1e-8)
    assert np.all(out[rest] == 0.0)


def test_near_standstill_each_wheel_is_capped_at_what_stops_it_in_one_step():
    constants, raw = bodies(2, 4)
    raw[:, 2:6] = [[0.0, 0.015, 0.0, 0.0], [0.0, 0.0, 0.02, 0.0]]  # above the rest threshold
    out, rest, _, _ = run_kernel(constants, raw)
    assert not rest.any()
    for i in range(2):
        cap = constants.cap_mass[i] / DT  # kg/s, each wheel
        v = raw[i, 3:5]
        assert np.all(cap * np.linalg.norm(v) < constants.wheel_friction[i])  # not Coulomb
        expected = -(cap.sum() + constants.aero[i, 0:2]) * v  # body axes = global here
        np.testing.assert_allclose(out[i, 0:2], expected, rtol=1e-12, atol=1e-9)


def test_a_sliding_body_is_braked_by_mu_m_g_against_its_velocity():
    constants, raw = bodies(2, 5)
    raw[:, 3:6] = [[12.0, -5.0, 0.0], [0.0, 20.0, 0.0]]
    out, _, _, _ = run_kernel(constants, raw)
    mass = 4 * constants.wheel_friction / (SCENE.mu * SCENE.g_mps2)
    for i in range(2):
        v = raw[i, 3:5]
        drag = constants.aero[i]  # linear aero damping in body axes, small beside friction
        expected = -SCENE.mu * mass[i] * SCENE.g_mps2 * v / np.linalg.norm(v)
        assert np.linalg.norm(out[i, 0:2] - expected) <= 2 * (drag[0] + drag[1]) * 20.0
        assert np.dot(out[i, 0:2], v) < 0


def outline(constants, i, x, y, angle):
    """Corners (counter-clockwise) of body i's outline at (x, y, angle), global frame."""
    cx, cy, half_l, half_w = constants.outline_box[i]
    local = np.array(
        [(cx + sx * half_l, cy + sy * half_w) for sx, sy in ((1, -1), (1, 1), (-1, 1), (-1, -1))]
    )
    c, s = math.cos(angle), math.sin(angle)
    return local @ np.array([[c, s], [-s, c]]) + (x, y)


def cross(o, p, q) -> float:
    return float((p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0]))


def edges(corners):
    return [(corners[k], corners[(k + 1) % len(corners)]) for k in range(len(corners))]


def intersect(a, b) -> bool:
    """Convex polygons share a point: a corner inside the other, or two edges crossing."""

    def inside(p, poly):
        return all(cross(q0, q1, p) >= 0 for q0, q1 in edges(poly))

    def crossing(p0, p1, q0, q1):
        d1, d2 = cross(q0, q1, p0), cross(q0, q1, p1)
        d3, d4 = cross(p0, p1, q0), cross(p0, p1, q1)
        return d1 * d2 <= 0 and d3 * d4 <= 0

    return (
        any(inside(p, b) for p in a)
        or any(inside(p, a) for p in b)
        or any(crossing(*ea, *eb) for ea in edges(a) for eb in edges(b))
    )


def polygon_distance(a, b) -> float:
    """Distance between two disjoint convex polygons: the least corner-to-edge distance,
    both ways."""

    def corner_edge(p, q0, q1):
        d = q1 - q0
        t = np.clip(np.dot(p - q0, d) / np.dot(d, d), 0.0, 1.0)
        return float(np.linalg.norm(p - (q0 + t * d)))

    return min(
        corner_edge(p, q0, q1) for one, other in ((a, b), (b, a)) for p in one
        for q0, q1 in edges(other)
    )  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-8, 8),
    st.floats(-8, 8),
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi, math.pi),
)
def test_outline_gap_is_positive_exactly_when_apart_and_never_exceeds_the_distance(x, y, a, b):
    constants, _ = bodies(2, 0)
    k = constants.packed(DT)
    gap = kernel.outline_gap(
        0.0, 0.0, math.cos(a), math.sin(a), k[0], x, y, math.cos(b), math.sin(b), k[1]
    )
    oa, ob = outline(constants, 0, 0.0, 0.0, a), outline(constants, 1, x, y, b)
    touching = intersect(oa, ob)
    if abs(gap) > 1e-9:  # away from grazing contact, where either answer is fair
        assert (gap <= 0) == touching
    if gap > 0:
        assert 0 < gap <= polygon_distance(oa, ob) + 1e-9


def test_crash_pair_is_released_once_apart_and_shapes_follow_the_gap():
    constants, raw = bodies(2, 3)
    half_a, half_b = constants.outline_box[0, 2], constants.outline_box[1, 2]
    cx_a, cx_b = constants.outline_box[0, 0], constants.outline_box[1, 0]
    raw[:, 1:3] = 0.0  # both on the x axis, headings 0
    partner = np.array([1, 0], dtype=np.intp)
    held = np.array([True, True])
    near = np.array([False, False])

    def place(gap):  # B's outline `gap` metres ahead of A's
        raw[0, 0] = 0.0
        raw[1, 0] = (cx_a + half_a) + gap + half_b - cx_b
        return run_kernel(constants, raw, partner, held, near)

    _, _, counts, _ = place(-0.3)  # overlapping: still the crash contact
    assert held.all() and not near.any() and counts[kernel.CHANGED] == 0
    _, _, counts, rows = place(0.01)  # apart: released, and near, so shapes join
    assert not held.any() and near.all() and counts[kernel.CHANGED] == 2
    stopped = counts[kernel.STOPPED]
    assert sorted(rows[stopped : stopped + 2]) == [0, 1]
    place(0.8)  # between near (0.5) and far (1.0): stays in
    assert near.all()
    place(1.2)  # beyond far: leaves
    assert not near.any()
    place(0.8)  # back inside far but not near: stays out
    assert not near.any()
    place(-0.1)  # a later contact is never held again
    assert near.all() and not held.any()
