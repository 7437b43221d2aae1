"""Post-impact motion on Pymunk against closed forms, symmetry, contacts and time limits."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pymrecon.core.frames import rotate
from pymrecon.forward import simulate
from pymrecon.io.scenario_file import load_scenario
from pymrecon.model.scenario import PreImpact, Scene, SimulationSettings, VehicleState
from pymrecon.motion.pymunk.engine import BodyStart, simulate_motion

from .conftest import SCENARIOS, make_car

NO_AERO = dict(drag_cx=0.0, drag_cy=0.0, yaw_moment_cmz=0.0)
SCENE = Scene(mu=0.7, g_mps2=9.81)


def slide(dt: float, speed: float = 20.0, heading: float = 0.5):
    car = make_car(**NO_AERO)
    start = BodyStart(
        car,
        np.array([3.0, -2.0]),
        heading,
        speed * np.array([math.cos(heading), math.sin(heading)]),
        0.0,
    )
    return simulate_motion([start], SCENE, SimulationSettings(dt_s=dt))


def test_straight_locked_wheel_slide_stops_at_v2_over_2_mu_g():
    expected = 20.0**2 / (2 * SCENE.mu * SCENE.g_mps2)
    errors = []
    for dt in (0.004, 0.002, 0.0005):
        m = slide(dt)
        distance = float(np.linalg.norm(m.rest_position_m[0] - [3.0, -2.0]))
        assert abs(distance - expected) < 0.01 * expected
        assert m.rest_heading_rad[0] == pytest.approx(0.5, abs=1e-9)  # no yaw from a straight slide
        assert m.stop_time_s[0] == pytest.approx(20.0 / (SCENE.mu * SCENE.g_mps2), rel=0.01)
        errors.append(abs(distance - expected))
    assert errors[0] > errors[1] > errors[2]


def test_spin_in_place_decelerates_at_the_rate_friction_and_geometry_fix():
    # symmetric wheel layout, so a pure spin stays a pure spin
    car = make_car(
        cm_to_front_axle_m=1.3, cm_to_rear_axle_m=1.3, radius_of_gyration_m=1.4, **NO_AERO
    )
    omega0 = 4.0
    start = BodyStart(car, np.zeros(2), 0.0, np.zeros(2), omega0)
    m = simulate_motion([start], SCENE, SimulationSettings(dt_s=0.0005))
    # paper equation (5), third line, for pure spin: each wheel slides perpendicular to its arm
    arms = np.hypot(car.wheels_local()[:, 0], car.wheels_local()[:, 1])
    alpha = SCENE.mu * SCENE.g_mps2 * arms.sum() / (4 * car.radius_of_gyration_m**2)
    assert m.stop_time_s[0] == pytest.approx(omega0 / alpha, rel=0.01)
    assert m.rest_heading_rad[0] == pytest.approx(omega0**2 / (2 * alpha), rel=0.01)
    np.testing.assert_allclose(m.rest_position_m[0], [0.0, 0.0], atol=1e-9)
    # constant deceleration: the recorded yaw angle follows omega0 t - alpha t^2 / 2
    t = m.trajectory.time_s
    inside = t < 0.9 * omega0 / alpha
    np.testing.assert_allclose(
        m.trajectory.heading_rad[inside, 0],
        omega0 * t[inside] - 0.5 * alpha * t[inside] ** 2,
        atol=2e-3,
    )


def mirror(scenario):
    """The scenario reflected in the X axis (y -> -y)."""

    def state(s, vehicle):
        return replace(
            s,
            heading_deg=-s.heading_deg,
            sideslip_deg=-s.sideslip_deg,
            yaw_rate_degps=-s.yaw_rate_degps,
            part_m=(vehicle.perimeter_m - s.part_m) % vehicle.perimeter_m,
        )

    pre = scenario.pre_impact
    x, y = pre.collision_place_m
    mirrored = PreImpact(
        (x, -y), state(pre.a, scenario.vehicles[0]), state(pre.b, scenario.vehicles[1])
    )
    impact = replace(scenario.impact, impulse_ratio=-scenario.impact.impulse_ratio)
    return replace(scenario, pre_impact=mirrored, impact=impact)


@pytest.mark.parametrize("name", ["oblique_lateral", "oblique_rear", "intersection_side"])
def test_mirrored_scenario_gives_mirrored_rest_positions(name):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    r = simulate(scenario)
    rm = simulate(mirror(scenario))
    assert r.feasible and rm.feasible
    flip = np.array([1.0, -1.0])
    np.testing.assert_allclose(
        rm.motion.rest_position_m, r.motion.rest_position_m * flip, atol=1e-6
    )
    np.testing.assert_allclose(rm.motion.rest_heading_rad, -r.motion.rest_heading_rad, atol=1e-6)


def test_crash_contact_is_not_resolved_twice_but_a_free_overlap_is():
    """Overlapping bodies at rest: ignored as the crash contact, pushed apart otherwise."""
    car = make_car()
    starts = [
        BodyStart(car, np.array([0.0, 0.0]), 0.0, np.zeros(2), 0.0),
        BodyStart(car, np.array([4.0, 0.3]), 0.2, np.zeros(2), 0.0),
    ]  # 0.4 m overlap
    ignored = simulate_motion(starts, SCENE, SimulationSettings(), hold_crash_contact=True)
    np.testing.assert_allclose(ignored.rest_position_m, [[0, 0], [4.0, 0.3]], atol=1e-12)
    moving = [
        replace(s, velocity_mps=np.array([0.5, 0.0]) * (1 - 2 * i)) for i, s in enumerate(starts)
    ]
    resolved = simulate_motion(moving, SCENE, SimulationSettings(), hold_crash_contact=False)
    assert resolved.secondary_contact_times_s  # Pymunk's solver took the contact
    assert resolved.rest_position_m[1, 0] - resolved.rest_position_m[0, 0] > 4.0


def test_secondary_impact_is_resolved_by_the_contact_solver():
    """Two cars sliding into each other head-on (no crash pair): they collide, not pass."""
    car = make_car(**NO_AERO)
    starts = [
        BodyStart(car, np.array([-5.0, 0.0]), 0.0, np.array([12.0, 0.0]), 0.0),
        BodyStart(car, np.array([5.0, 0.0]), math.pi, np.array([-12.0, 0.0]), 0.0),
    ]
    m = simulate_motion(
        starts,
        SCENE,
        SimulationSettings(dt_s=0.001),
        hold_crash_contact=False,
        contact_restitution=0.0,
    )
    assert len(m.secondary_contact_times_s) >= 1
    gap = m.rest_position_m[1, 0] - m.rest_position_m[0, 0]
    assert gap >= 2 * car.cm_to_front_m - 0.01  # front to front, not through each other
    # the contact is symmetric: equal and opposite, so the pair stays centred
    assert abs(m.rest_position_m[0, 0] + m.rest_position_m[1, 0]) < 1e-6
    # without the contact they would have slid past each other's start positions
    free = 12.0**2 / (2 * SCENE.mu * SCENE.g_mps2)
    assert m.rest_position_m[0, 0] < -5.0 + free - 1.0


@pytest.mark.parametrize("name", ["oblique_lateral", "oblique_rear", "intersection_side"])
def test_rest_positions_converge_as_the_step_shrinks(name):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    rest = {}
    for dt in (0.004, 0.002, 0.001, 0.0005):
        r = simulate(replace(scenario, simulation=replace(scenario.simulation, dt_s=dt)))
        rest[dt] = r.markers_rest_m
    d1 = np.abs(rest[0.004] - rest[0.0005]).max()
    d2 = np.abs(rest[0.001] - rest[0.0005]).max()
    assert d2 < d1
    # first order: with the crushed outlines' contact from the first step, about 6 cm at
    # the default 2 ms on the lateral case (1 cm with the paper's rigid outlines)
    at_2ms = np.abs(rest[0.002] - rest[0.0005]).max()
    assert at_2ms < 0.1  # m
    assert d2 < 0.6 * at_2ms or at_2ms < 1e-3


def test_time_limit_is_reported_honestly():
    m = slide(0.002)
    cut = simulate_motion(
        [BodyStart(make_car(**NO_AERO), np.zeros(2), 0.0, np.array([20.0, 0.0]), 0.0)],
        SCENE,
        SimulationSettings(time_limit_s=1.0),
    )
    assert not m.time_limit_reached
    assert cut.time_limit_reached
    assert cut.end_time_s == pytest.approx(1.0)
    assert math.isnan(cut.stop_time_s[0])


def test_trajectory_is_recorded_at_the_frame_rate_and_ends_at_rest():
    m = slide(0.002)
    t = m.trajectory.time_s
    np.testing.assert_allclose(np.diff(t)[:-1], 1 / 30, atol=0.002)
    assert t[-1] == pytest.approx(m.end_time_s)
    np.testing.assert_allclose(m.trajectory.position_m[-1], m.rest_position_m)


@settings(max_examples=25, deadline=None)
@given(
    speed_a=st.floats(5, 150),
    speed_b=st.floats(0, 120),
    heading_b=st.floats(30, 150),
    part_a=st.floats(-0.8, 0.8),
    part_b=st.floats(-2.0, 2.0),
    e=st.floats(0, 0.6),
    lam_fraction=st.floats(0, 1),
    yaw_a=st.floats(-60, 60),
)
def test_simulation_ends_within_its_time_limit_for_random_inputs(
    speed_a, speed_b, heading_b, part_a, part_b, e, lam_fraction, yaw_a
):
    base = load_scenario(SCENARIOS / "intersection_side.toml")
    va, vb = base.vehicles
    pre = PreImpact(
        (0.0, 0.0),
        VehicleState(speed_a, 0.0, va.part_from_face("front", part_a), yaw_rate_degps=yaw_a),
        VehicleState(speed_b, heading_b, vb.part_from_face("left", part_b)),
    )
    scenario = replace(
        base,
        pre_impact=pre,
        simulation=SimulationSettings(time_limit_s=20.0),
        impact=replace(base.impact, restitution=e, impulse_ratio=0.0),
    )
    lam0 = float(simulate(scenario).crash.solution.critical_ratio)
    if math.isfinite(lam0):
        scenario = replace(
            scenario, impact=replace(scenario.impact, impulse_ratio=lam_fraction * lam0)
        )
    r = simulate(scenario)
    if not r.feasible:
        return
    assert not r.motion.time_limit_reached
    assert r.motion.end_time_s <= 20.0
    assert np.all(np.isfinite(r.markers_rest_m))
    # friction only dissipates: each wheel slides at least |CM travel| - 2|arm|, and the
    # friction work mu m g / 4 per metre of wheel path cannot exceed the post-impact energy
    if not r.motion.secondary_contact_times_s:
        for i, (v, vc) in enumerate(zip(base.vehicles, r.crash.vehicles(), strict=True)):
            energy = (
                0.5 * v.mass_kg * float(vc.velocity_after_mps @ vc.velocity_after_mps)
                + 0.5 * v.yaw_inertia_kgm2 * vc.yaw_rate_after_radps**2
            )
            arms = np.hypot(*v.wheels_local().T)
            travelled = float(np.linalg.norm(r.motion.rest_position_m[i] - vc.position_m))
            reach = energy / (base.scene.mu * v.mass_kg * base.scene.g_mps2) + 2 * arms.mean()
            assert travelled <= reach * 1.01


def test_rotate_helper_consistency_with_pymunk_angle_convention():
    """A body heading 90 degrees moves along +Y: Pymunk and our frames agree."""
    car = make_car(**NO_AERO)
    start = BodyStart(
        car, np.zeros(2), math.pi / 2, rotate(np.array([10.0, 0.0]), math.pi / 2), 0.0
    )
    m = simulate_motion([start], SCENE, SimulationSettings())
    assert abs(m.rest_position_m[0, 0]) < 1e-6 and m.rest_position_m[0, 1] > 5
