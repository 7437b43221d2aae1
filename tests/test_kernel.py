"""The compiled step kernel against the readable numpy reference and against geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pymrecon.core import kernel, tyres, zones
from pymrecon.core.tyre_models.locked import LOCKED
from pymrecon.model.scenario import Scene
from pymrecon.motion.pymunk.engine import BodyStart, MotionModel

from .conftest import make_car

SCENE = Scene(mu=0.7, g_mps2=9.81)
DT = 0.002
# where x, y, angle, vx, vy, omega are read, then where fx, fy, torque are written
COLUMNS = np.array([0, 1, 2, 3, 4, 5, 0, 1, 2], dtype=np.intp)


def bodies(n: int, seed: int, scale: float = 1.0):
    """n random body states, some nearly at rest (within the friction cap), and constants."""
    rng = np.random.default_rng(seed)
    cars = [make_car(), make_car(mass_kg=1700.0, length_m=4.9, width_m=1.9)]
    starts = [
        BodyStart(cars[i % 2], np.zeros(2), 0.0, rng.normal(0, 8, 2), rng.normal(0, 2))
        for i in range(n)
    ]
    constants = MotionModel.of(starts, SCENE, DT).constants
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


def links_of(partner, pair):
    """The kernel's ``links`` (B, K, 2) from partners and pair indices (B, K)."""
    return np.stack([np.asarray(partner), np.asarray(pair)], axis=-1).astype(np.intp)


#: release, enter and leave gaps (m), and how long a pair stays near after a contact (s)
LIMITS = np.array([1e-6, 0.5, 1.0, 4 * DT])


def run_kernel(
    constants, raw, links=None, flags=None, time_s=0.0, zone_arrays=None, parted_s=None,
    in_engine=None, limits=LIMITS,
):  # fmt: skip
    """One kernel step of bodies in rows 0 to n - 1, body i in row i; ``links`` (n, K, 2)
    by body, ``flags`` (P, 2) held and near by pair (default: no pairs), ``parted_s`` when
    each pair last stopped touching (default: never touched), ``in_engine`` the bodies in
    the engine (default none); at ``time_s`` after the impact, with these friction zones
    (pymrecon.core.zones.pack; default none)."""
    n = len(raw)
    out = np.zeros((n, 3))
    rest = np.zeros(n, dtype=bool)
    moving = np.zeros(1, dtype=np.intp)
    links = np.full((n, 1, 2), -1, dtype=np.intp) if links is None else links
    flags = np.zeros((0, 2), dtype=bool) if flags is None else flags
    rows = np.empty(n + len(flags), dtype=np.intp)
    counts = np.zeros(3, dtype=np.intp)
    rows_of_bodies = np.arange(n, dtype=np.intp)
    parted_s = np.full(len(flags), -np.inf) if parted_s is None else parted_s
    in_engine = np.zeros(n, dtype=bool) if in_engine is None else in_engine
    kernel.step(
        raw, constants, time_s, COLUMNS, out, np.zeros(n, dtype=np.intp), moving, rest,
        rows_of_bodies, rows_of_bodies, links, flags, parted_s, in_engine, limits, DT,
        rows, counts, np.empty((n, 2)), *(zone_arrays or zones.pack([], [])),
        np.zeros((1, 2)), np.ones(4),
    )  # fmt: skip
    return out, rest, counts, rows


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_forces_equal_the_numpy_reference(seed):
    constants, raw = bodies(64, seed)
    out, rest, _, _ = run_kernel(constants, raw)
    force, torque = tyres.chassis_forces(LOCKED, constants, raw[:, 2], raw[:, 3:5], raw[:, 5])
    expected_rest = tyres.at_rest(
        raw[:, 3:5], raw[:, 5], constants["speed_threshold"], constants["yaw_threshold"]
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
        cap = constants["cap"][i]  # kg/s, each wheel: its quarter effective mass / dt
        v = raw[i, 3:5]
        assert np.all(cap * np.linalg.norm(v) < constants["wheel_friction"][i])  # not Coulomb
        expected = -(cap.sum() + constants["aero"][i, 0:2]) * v  # body axes = global here
        np.testing.assert_allclose(out[i, 0:2], expected, rtol=1e-12, atol=1e-9)


def test_a_sliding_body_is_braked_by_mu_m_g_against_its_velocity():
    constants, raw = bodies(2, 5)
    raw[:, 3:6] = [[12.0, -5.0, 0.0], [0.0, 20.0, 0.0]]
    out, _, _, _ = run_kernel(constants, raw)
    mass = 4 * constants["wheel_friction"] / (SCENE.mu * SCENE.g_mps2)
    for i in range(2):
        v = raw[i, 3:5]
        drag = constants["aero"][i]  # linear aero damping in body axes, small beside friction
        expected = -SCENE.mu * mass[i] * SCENE.g_mps2 * v / np.linalg.norm(v)
        assert np.linalg.norm(out[i, 0:2] - expected) <= 2 * (drag[0] + drag[1]) * 20.0
        assert np.dot(out[i, 0:2], v) < 0


def outline(constants, i, x, y, angle):
    """Corners (counter-clockwise) of body i's outline at (x, y, angle), global frame."""
    cx, cy, half_l, half_w = constants["box"][i]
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
    k = constants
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
    half_a, half_b = constants["box"][0, 2], constants["box"][1, 2]
    cx_a, cx_b = constants["box"][0, 0], constants["box"][1, 0]
    raw[:, 1:3] = 0.0  # both on the x axis, headings 0
    raw[:, 3:6] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]  # B moves off at 2 mm a step
    links = links_of([[1], [0]], [[0], [0]])  # one pair, index 0
    flags = np.array([[True, False]])  # held, not near
    held, near = flags[:, kernel.HELD], flags[:, kernel.NEAR]

    def place(gap):  # B's outline `gap` metres ahead of A's
        raw[0, 0] = 0.0
        raw[1, 0] = (cx_a + half_a) + gap + half_b - cx_b
        return run_kernel(constants, raw, links, flags)

    _, _, counts, _ = place(-0.3)  # overlapping: still the crash contact
    assert held.all() and not near.any() and counts[kernel.CHANGED] == 0
    _, _, counts, rows = place(0.01)  # apart: released, and near (0.012 m after the step)
    assert not held.any() and near.all() and counts[kernel.CHANGED] == 1
    stopped = counts[kernel.STOPPED]
    assert rows[stopped : stopped + 1].tolist() == [0]  # the pair that changed
    place(0.997)  # 0.999 after the step: within leave (1.0), stays in
    assert near.all()
    place(0.999)  # 1.001 after the step: beyond leave, leaves
    assert not near.any()
    place(0.497)  # 0.499 after the step: within enter (0.5), but not 0.499 now
    assert near.all()
    place(0.8)  # between enter and leave: stays in
    assert near.all()
    place(1.5)
    place(0.499)  # 0.501 after the step: out, though 0.499 now
    assert not near.any()
    place(-0.1)  # a later contact is never held again
    assert near.all() and not held.any()


def test_a_pair_is_near_from_the_step_that_brings_it_within_the_enter_gap():
    """Chipmunk looks for contacts where the step puts the bodies: near is decided on the
    outlines there, as kernel.integrate moves them (closing fast, turning), and a pair
    stays near while it touches and KEEP after."""
    constants, raw = bodies(2, 3)
    half_a, half_b = constants["box"][0, 2], constants["box"][1, 2]
    cx_a, cx_b = constants["box"][0, 0], constants["box"][1, 0]
    links = links_of([[1], [0]], [[0], [0]])
    limits = np.array([1e-6, 0.01, 0.02, 4 * DT])
    for closing, turn, gap in ((100.0, 0.0, 0.21), (100.0, 0.0, 0.19), (0.0, 40.0, 0.05)):
        flags = np.array([[False, False]])
        raw[:, 1:6] = 0.0
        raw[0, 0] = 0.0
        raw[1, 0] = (cx_a + half_a) + gap + half_b - cx_b
        raw[0, 3] = closing
        raw[1, 5] = turn  # a corner of B swings towards A
        moved = raw.copy()
        out = np.zeros((2, 3))
        kernel.integrate(moved, out, constants, COLUMNS, np.arange(2), np.zeros(2, bool), DT)
        after = kernel.outline_gap(
            moved[0, 0], moved[0, 1], math.cos(moved[0, 2]), math.sin(moved[0, 2]), constants[0],
            moved[1, 0], moved[1, 1], math.cos(moved[1, 2]), math.sin(moved[1, 2]), constants[1],
        )  # fmt: skip
        run_kernel(constants, raw, links, flags, limits=limits)
        assert flags[0, kernel.NEAR] == (after <= 0.01), (closing, turn, gap, after)
    assert after <= 0.01 < gap  # the turning pair came near by turning alone
    flags = np.array([[False, True]])
    raw[:, 3:6] = 0.0
    raw[1, 0] += 5.0  # far apart
    for parted, near in ((np.inf, True), (-2 * DT, True), (-5 * DT, False)):
        flags[0, kernel.NEAR] = True
        run_kernel(constants, raw, links, flags, parted_s=np.array([parted]), limits=limits)
        assert flags[0, kernel.NEAR] == near


def test_pairs_of_many_bodies_are_watched_each_and_reported_by_lower_row():
    """Three bodies in a row (rows in another order than the bodies): every pair has its
    own flags; a pair is visited from its lower row, so the changes come in that order."""
    constants, raw = bodies(3, 6)
    raw[:, 1:6] = 0.0
    half = constants["box"][:, 2]
    centre = constants["box"][:, 0]
    # body 0 at x = 0, body 1 just ahead of it (0.01 m gap), body 2 0.3 m ahead of body 1
    x1 = centre[0] + half[0] + 0.01 + half[1] - centre[1]
    x2 = x1 + centre[1] + half[1] + 0.3 + half[2] - centre[2]
    raw[:, 0] = [0.0, x1, x2]
    order = np.array([2, 0, 1], dtype=np.intp)  # row r holds body order[r]
    row_of = np.argsort(order)
    # pairs (0, 1), (0, 2), (1, 2)
    links = links_of([[1, 2], [0, 2], [0, 1]], [[0, 1], [0, 2], [1, 2]])
    flags = np.array([[True, False], [False, False], [False, False]])
    held, near = flags[:, kernel.HELD], flags[:, kernel.NEAR]
    n = 3
    rows = np.empty(n + 3, dtype=np.intp)
    counts = np.zeros(3, dtype=np.intp)
    k = constants[order]
    kernel.step(
        raw[order], k, 0.0, COLUMNS, np.zeros((n, 3)), np.zeros(n, dtype=np.intp),
        np.zeros(1, dtype=np.intp), np.zeros(n, dtype=bool), order, row_of, links, flags,
        np.full(3, -np.inf), np.zeros(n, dtype=bool), LIMITS, DT, rows, counts,
        np.empty((n, 2)), *zones.pack([], []), np.zeros((1, 2)), np.ones(4),
    )  # fmt: skip
    # (0, 1) apart by 0.01 m: released and near; (1, 2) 0.3 m: near; (0, 2) far
    assert held.tolist() == [False, False, False] and near.tolist() == [True, False, True]
    # body 2 is row 0, body 0 row 1, body 1 row 2: (1, 2) is visited from row 0, (0, 1)
    # from row 1
    assert counts[kernel.CHANGED] == 2 and rows[counts[kernel.STOPPED] :][:2].tolist() == [2, 0]


def test_leaving_rows_take_the_last_row_in_their_place():
    """remove_rows is Chipmunk's swap-with-the-last, and the rows it leaves hold their
    bodies' constants and forces: the kernel on them gives the forces it gave before."""
    constants, raw = bodies(12, 7)
    order = np.random.default_rng(1).permutation(12).astype(np.intp)
    first_order = order.copy()
    row_of = np.argsort(order)
    k = constants[order]
    raw = raw[order]  # row r: body order[r]
    before, _, _, _ = run_kernel(k, raw)
    out = before.copy()
    rest = np.zeros(12, dtype=bool)
    candidate = np.zeros(12, dtype=np.intp)
    expected = order.tolist()
    leaving = np.array([order[5], order[11], order[0], order[3]], dtype=np.intp)
    for b in leaving.tolist():  # Chipmunk's cpArrayDeleteObj, one by one
        r = expected.index(b)
        expected[r] = expected[-1]
        expected.pop()
    state = raw.copy()
    live = kernel.remove_rows(leaving, 12, row_of, order, candidate, k, state, out, rest)
    assert live == 8 and order[:live].tolist() == expected
    assert all(row_of[b] == r for r, b in enumerate(expected)) and np.all(row_of[leaving] < 0)
    old_rows = [first_order.tolist().index(b) for b in expected]
    np.testing.assert_array_equal(out[:live], before[old_rows])
    np.testing.assert_array_equal(state[:live], raw[old_rows])
    again, _, _, _ = run_kernel(k[:live], raw[old_rows])
    np.testing.assert_array_equal(again, before[old_rows])
