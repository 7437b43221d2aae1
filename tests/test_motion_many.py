"""Any number of bodies, any pair may touch: parked cars struck, held crash pairs beside a
third body, secondary impacts reported, and the batched path against the single one."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pymrecon.motion.pymunk.pairs as pairs
from pymrecon.model.scenario import Scene, SimulationSettings
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.motion.pymunk.engine import BodyStart, simulate_motion

from .conftest import make_car

NO_AERO = dict(drag_cx=0.0, drag_cy=0.0, yaw_moment_cmz=0.0)
SCENE = Scene(mu=0.7, g_mps2=9.81)
DT = 0.001
#: every step recorded, so velocities follow from the poses
EVERY_STEP = SimulationSettings(dt_s=DT, frame_rate_hz=1.0 / DT)

CAR = make_car(**NO_AERO)
VAN = make_car(mass_kg=2300.0, length_m=5.4, width_m=2.0, radius_of_gyration_m=1.75, **NO_AERO)
COMPACT = make_car(mass_kg=1100.0, length_m=3.95, width_m=1.7, **NO_AERO)


def start(vehicle, x, y, heading=0.0, vx=0.0, vy=0.0, yaw=0.0) -> BodyStart:
    return BodyStart(vehicle, np.array([x, y]), heading, np.array([vx, vy]), yaw)


def momentum_window(m, starts, contact):
    """Linear momentum (sum of m v, N s) and kinetic energy (J) of all bodies just before
    a contact and just after it ends, and the steps between.

    Pymunk moves a body by its velocity after each step's solve (symplectic Euler): the
    pose difference over the step that detects the contact (s to s + 1) is the velocity
    before any contact impulse, and that over the step after the one that finds the shapes
    apart (e + 1 to e + 2) the velocity after the last (no contact, so no position
    correction either). Only tyre friction acts on the bodies between, for e - s + 1 steps.
    """
    s, e = round(contact.time_s / DT), round(contact.end_time_s / DT)
    pos, heading = m.trajectory.position_m, m.trajectory.heading_rad
    mass = np.array([b.vehicle.mass_kg for b in starts])
    inertia = np.array([b.vehicle.yaw_inertia_kgm2 for b in starts])

    def at(k):
        v = (pos[k + 1] - pos[k]) / DT
        w = (heading[k + 1] - heading[k]) / DT
        energy = 0.5 * float(np.sum(mass * np.sum(v**2, axis=1)) + np.sum(inertia * w**2))
        return (mass[:, None] * v).sum(axis=0), energy, v

    (p0, e0, v0), (p1, e1, v1) = at(s), at(e + 1)
    return p0, p1, e0, e1, v0, v1, e - s + 1


def friction_bound(starts, steps) -> float:
    """The most momentum (N s) the tyres can take from the bodies in ``steps`` steps: each
    body's four wheels together never push with more than mu m g (the cap near rest only
    lowers it)."""
    return SCENE.mu * SCENE.g_mps2 * sum(b.vehicle.mass_kg for b in starts) * steps * DT


def test_a_parked_car_stays_still_until_struck_then_slides_to_rest():
    """A car slides into a parked one (no crash pair held): the parked car does not move
    before the contact, Pymunk's contact conserves momentum (to the tyre friction acting
    meanwhile) and takes energy, and the parked car then slides to rest on its own tyres."""
    starts = [start(CAR, 0.0, 0.0, vx=14.0, vy=0.3), start(VAN, 8.0, 0.6, heading=0.3)]
    # a lively contact (restitution 0.7 x 0.7), over in a few steps: little friction meanwhile
    m = simulate_motion(starts, SCENE, EVERY_STEP, held_pairs=(), contact_restitution=0.7)
    assert not m.time_limit_reached
    first = m.secondary_impacts[0]
    assert first.bodies == (0, 1) and math.isfinite(first.end_time_s)
    assert m.secondary_contact_times_s == tuple(c.time_s for c in m.secondary_impacts)
    s = round(first.time_s / DT)
    # still, bit for bit, at every step up to the one in which the contact is found
    assert np.all(m.trajectory.position_m[: s + 1, 1] == starts[1].position_m)
    assert np.all(m.trajectory.heading_rad[: s + 1, 1] == starts[1].heading_rad)
    p0, p1, e0, e1, v0, v1, steps = momentum_window(m, starts, first)
    assert np.all(v0[1] == 0.0) and np.linalg.norm(v1[1]) > 3.0  # struck and pushed
    bound = friction_bound(starts, steps)  # under 1 % of the momentum exchanged
    assert np.linalg.norm(p1 - p0) <= bound
    gained = VAN.mass_kg * np.linalg.norm(v1[1])
    assert gained > 100 * bound
    # the reported impulse is the van's momentum gain, to the friction on the van meanwhile
    van_friction = SCENE.mu * SCENE.g_mps2 * VAN.mass_kg * steps * DT
    assert abs(first.impulse_ns - gained) <= van_friction
    assert e1 < e0  # the contact (restitution 0.49) dissipates energy
    moved = np.linalg.norm(m.rest_position_m[1] - starts[1].position_m)
    assert moved > 1.0  # slid on after the contact
    # and came to rest by friction: no further than its post-contact energy carries it
    reach = 0.5 * float(v1[1] @ v1[1]) / (SCENE.mu * SCENE.g_mps2)
    assert moved <= reach + 2 * float(np.hypot(*VAN.wheels_local().T).max()) + 0.1


def pushed_into_parked(a_speed=4.0, b_speed=10.0, gap=3.0, offset=0.3, heading=0.0):
    """A (0) has just run into the rear of B (1): their outlines overlap by 0.2 m (the crash,
    held), B leaves faster than A and slides into a van (2) parked ``gap`` m ahead."""
    b_x = CAR.cm_to_rear_m + COMPACT.cm_to_rear_m - 0.2
    van_x = b_x + COMPACT.cm_to_front_m + gap + VAN.cm_to_rear_m
    return [
        start(CAR, 0.0, 0.0, vx=a_speed),
        start(COMPACT, b_x, 0.05, vx=b_speed),
        start(VAN, van_x, offset, heading=heading),
    ]


def test_a_car_pushed_into_a_parked_van():
    """Three bodies: the held crash pair parts, B strikes the parked van, whose motion
    follows from Pymunk's contact; A and B never resolve their crash contact again."""
    starts = pushed_into_parked()
    m = simulate_motion(starts, SCENE, EVERY_STEP, held_pairs=((0, 1),), contact_restitution=0.7)
    assert not m.time_limit_reached
    struck = [c for c in m.secondary_impacts if c.bodies == (1, 2)]
    assert struck and all(
        c.bodies != (0, 1) or c.time_s > struck[0].time_s for c in m.secondary_impacts
    )
    s = round(struck[0].time_s / DT)
    assert np.all(m.trajectory.position_m[: s + 1, 2] == starts[2].position_m)
    p0, p1, e0, e1, _, v1, steps = momentum_window(m, starts, struck[0])
    assert np.linalg.norm(p1 - p0) <= friction_bound(starts, steps)
    assert e1 < e0
    assert VAN.mass_kg * np.linalg.norm(v1[2]) > 50 * friction_bound(starts, steps)
    assert np.linalg.norm(m.rest_position_m[2] - starts[2].position_m) > 0.5


def test_a_held_pair_beside_a_third_body_is_not_pushed_apart(monkeypatch):
    """A crash pair at rest, overlapping, with a third car sliding past close by: every
    shape is in the collision detection (each is near the third: here within 0.5 m), but
    the held pair's shared filter group keeps Pymunk from resolving its overlap. Without
    the group, Pymunk pushes the pair apart (the control)."""
    monkeypatch.setattr(pairs, "ENTER_GAP_M", 0.5)
    monkeypatch.setattr(pairs, "LEAVE_GAP_M", 1.0)
    starts = [
        start(CAR, 0.0, 0.0),
        start(CAR, 4.0, 0.3),  # 0.4 m overlap with the first
        start(COMPACT, -6.0, 2.175, vx=13.0),  # passes 0.45 m and 0.15 m beside them
    ]
    m = simulate_motion(starts, SCENE, SimulationSettings(), held_pairs=((0, 1),))
    np.testing.assert_array_equal(m.rest_position_m[:2], [[0.0, 0.0], [4.0, 0.3]])
    assert m.secondary_impacts == ()
    assert m.rest_position_m[2, 0] > 4.0  # it did pass them

    original = pairs.VehiclePairs._group_held
    try:
        pairs.VehiclePairs._group_held = lambda self: None  # type: ignore[method-assign]
        control = simulate_motion(starts, SCENE, SimulationSettings(), held_pairs=((0, 1),))
    finally:
        pairs.VehiclePairs._group_held = original  # type: ignore[method-assign]
    assert any(c.bodies == (0, 1) for c in control.secondary_impacts)
    assert np.abs(control.rest_position_m[:2] - m.rest_position_m[:2]).max() > 0.01


def test_a_released_crash_pair_collides_again():
    """The filter group of a held pair goes at its release: A, just parted from B, is
    struck by B when a third car drives B into it, and Pymunk resolves that contact."""
    starts = [
        start(CAR, 0.0, 0.0, vx=1.0),  # slides 7 cm: parts from B
        start(CAR, -4.38, 0.0),  # 2 cm overlap behind A: the crash, held
        start(VAN, -12.0, 0.0, vx=16.0),  # strikes B from behind
    ]
    m = simulate_motion(starts, SCENE, SimulationSettings(dt_s=DT), held_pairs=((0, 1),))
    hits = {c.bodies: c for c in m.secondary_impacts}
    assert (1, 2) in hits and (0, 1) in hits
    assert hits[(0, 1)].time_s > hits[(1, 2)].time_s and hits[(0, 1)].impulse_ns > 1000.0
    assert m.rest_position_m[0, 0] > 1.0  # pushed well beyond its own 7 cm of slide
    assert m.rest_position_m[1, 0] < m.rest_position_m[0, 0] - 4.0  # not through it


def test_more_bodies_than_three_and_one_body_alone():
    starts = [start(CAR, 6.0 * i, 0.0, vx=12.0 - 3.0 * i) for i in range(4)]  # a pile-up
    m = simulate_motion(starts, SCENE, SimulationSettings(), held_pairs=())
    assert not m.time_limit_reached and m.rest_position_m.shape == (4, 2)
    assert {c.bodies for c in m.secondary_impacts} >= {(0, 1), (1, 2)}
    gaps = np.diff(m.rest_position_m[:, 0])
    assert np.all(gaps >= 2 * CAR.cm_to_front_m - 0.05)  # in order, never through another
    alone = simulate_motion(starts[:1], SCENE, SimulationSettings())
    assert alone.secondary_impacts == () and alone.rest_position_m.shape == (1, 2)


def test_held_pairs_are_checked():
    starts = pushed_into_parked()
    with pytest.raises(ValueError, match="share a body"):
        simulate_motion(starts, SCENE, SimulationSettings(), held_pairs=((0, 1), (1, 2)))
    with pytest.raises(ValueError, match="not pairs"):
        simulate_motion(starts, SCENE, SimulationSettings(), held_pairs=((0, 3),))
    with pytest.raises(ValueError, match="same number"):
        simulate_many(
            [starts, starts[:2]],
            SCENE,
            SimulationSettings(),
            contact_restitution=[0.1, 0.1],
            contact_friction=[0.3, 0.3],
        )


def three_body_candidates(n, seed):
    """n variations of :func:`pushed_into_parked`, most with the van struck."""
    rng = np.random.default_rng(seed)
    return [
        pushed_into_parked(
            a_speed=rng.uniform(2.0, 8.0),
            b_speed=rng.uniform(8.0, 16.0),
            gap=rng.uniform(0.5, 6.0),
            offset=rng.uniform(-1.5, 1.5),
            heading=rng.uniform(-0.6, 0.6),
        )
        for _ in range(n)
    ]


def run_many(candidates, settings):
    k = len(candidates)
    return simulate_many(
        candidates,
        SCENE,
        settings,
        held_pairs=((0, 1),),
        contact_restitution=[0.1] * k,
        contact_friction=[0.3] * k,
    )


def test_three_body_batched_rest_agrees_with_the_one_candidate_path():
    """Three bodies, as two: batched rest positions differ from one by one by rounding
    only (positions about the cell's origin near 2^20 m resolve 2^-32 m, and the error
    grows through the contacts: measured up to 4.4e-9 m over 60 candidates, two bodies
    7.5e-9 m), and a candidate's rest is the same, bit for bit or to within 1e-9 m,
    whatever the grouping (the contact solver may take a candidate's contacts in another
    order: with a contact, which nearly every candidate here has, bit for bit is rare;
    measured up to 4.7e-10 m, two ulps at 2^20 m)."""
    settings = SimulationSettings(dt_s=0.002)
    candidates = three_body_candidates(16, seed=4)
    singles = [simulate_motion(c, SCENE, settings, held_pairs=((0, 1),)) for c in candidates]
    struck = sum(any(i.bodies[1] == 2 for i in s.secondary_impacts) for s in singles)
    assert struck >= 10
    whole = run_many(candidates, settings)
    for one, many in zip(singles, whole, strict=True):
        assert many.rest_position_m.shape == (3, 2) and many.rest_heading_rad.shape == (3,)
        np.testing.assert_allclose(many.rest_position_m, one.rest_position_m, rtol=0, atol=1e-8)
        np.testing.assert_allclose(many.rest_heading_rad, one.rest_heading_rad, rtol=0, atol=1e-8)
        assert many.end_time_s == pytest.approx(one.end_time_s)
        assert many.time_limit_reached == one.time_limit_reached
    halves = run_many(candidates[:7], settings) + run_many(candidates[7:], settings)
    reverse = run_many(candidates[::-1], settings)[::-1]
    for grouped in (halves, reverse):
        for a, b in zip(grouped, whole, strict=True):
            np.testing.assert_allclose(a.rest_position_m, b.rest_position_m, rtol=0, atol=1e-9)


def test_one_body_candidates_batched():
    settings = SimulationSettings()
    candidates = [
        [start(CAR, 0.0, 0.0, heading=0.1 * i, vx=5.0 + i, yaw=0.2 * i)] for i in range(5)
    ]
    many = simulate_many(
        candidates, SCENE, settings, contact_restitution=[0.1] * 5, contact_friction=[0.3] * 5
    )
    for c, r in zip(candidates, many, strict=True):
        one = simulate_motion(c, SCENE, settings)
        np.testing.assert_allclose(r.rest_position_m, one.rest_position_m, rtol=0, atol=1e-8)
        assert r.end_time_s == pytest.approx(one.end_time_s)
