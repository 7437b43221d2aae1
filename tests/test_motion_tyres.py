"""The tyre-model protocol (pymrecon.core.tyre_models): one declaration of the constants
layout, and a second model that needs nothing but its own module."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit, typeof

from pymrecon.core import kernel, tyres
from pymrecon.core.tyre_models import TyreModel, register, tyre_forces
from pymrecon.core.tyre_models.locked import LOCKED
from pymrecon.model.scenario import Scene, SimulationSettings
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.motion.pymunk.engine import BodyStart, MotionModel, simulate_motion

from .conftest import make_car
from .test_kernel import bodies, run_kernel

SCENE = Scene(mu=0.7, g_mps2=9.81)
NO_AERO = dict(drag_cx=0.0, drag_cy=0.0, yaw_moment_cmz=0.0)

# A second model, as its own module would define it: each wheel pushes back on its
# contact point's velocity, -c v (viscous), with c such that it equals the locked wheel's
# Coulomb force at 1 m/s. It stops nothing in one step, so its rest thresholds are fixed.
VISCOUS_FIELDS = (("damping", ()),)


def viscous_constants(vehicles, mu, g_mps2, dt):
    mass = np.array([v.mass_kg for v in vehicles])
    return {
        "damping": mu * mass * g_mps2 / 4.0,  # N s/m a wheel
        "speed_threshold": np.full(len(vehicles), 0.01),
        "yaw_threshold": np.full(len(vehicles), 0.01),
    }


def viscous_reference(k, t, grip, angle, velocity, yaw_rate):
    turn = np.exp(1j * angle)
    arm = (k["wheels"][..., 0] + 1j * k["wheels"][..., 1]) * turn[:, None]
    contact = (velocity[:, 0] + 1j * velocity[:, 1])[:, None] + 1j * yaw_rate[:, None] * arm
    wheel_force = -k["damping"][:, None] * contact
    total = wheel_force.sum(axis=1)
    return np.column_stack([total.real, total.imag]), (arm.conj() * wheel_force).imag.sum(axis=1)


@njit(cache=True, nogil=True)
def viscous_forces(k, t, grip, u, v, omega, fu, fv, torque):
    for w in range(4):
        x, y = k.wheels[w, 0], k.wheels[w, 1]
        cu, cv = u - omega * y, v + omega * x
        fu -= k.damping * cu
        fv -= k.damping * cv
        torque -= k.damping * (x * cv - y * cu)
    return fu, fv, torque


VISCOUS = register(
    TyreModel(
        "viscous", VISCOUS_FIELDS, viscous_constants, viscous_reference, viscous_forces, __file__
    )
)


def test_the_constants_record_is_the_chassis_then_the_model():
    for model in (LOCKED, VISCOUS):
        dtype = kernel.constants_dtype(model)
        declared = [*kernel.CHASSIS_FIELDS, *model.fields]
        assert list(dtype.names) == [name for name, _ in declared]
        assert all(dtype[name].shape == shape for name, shape in declared)
        assert dtype.itemsize == 8 * sum(math.prod(shape) for _, shape in declared)
    constants, _ = bodies(8, 0)
    assert all(np.all(np.isfinite(constants[name])) for name in constants.dtype.names)
    assert not constants.flags.writeable  # the motion model is frozen


def test_an_edited_model_is_a_new_record_type(tmp_path):
    """The digest of the model's source is in the record type, so Numba's cache (which
    watches only the file of each function it caches) compiles the kernel anew."""
    source = tmp_path / "model.py"
    source.write_text("# one version\n")

    def model():
        return TyreModel("draft", VISCOUS_FIELDS, viscous_constants, None, viscous_forces, source)

    first = kernel.constants_dtype(model())
    source.write_text("# another version\n")
    second = kernel.constants_dtype(model())
    assert first.names == second.names and first != second
    assert typeof(np.zeros(1, first)) != typeof(np.zeros(1, second))


def test_registering_checks_the_model():
    with pytest.raises(ValueError, match="already registered"):
        register(TyreModel("viscous", VISCOUS_FIELDS, None, None, viscous_forces, __file__))
    with pytest.raises(ValueError, match="no constants"):
        register(TyreModel("empty", (), None, None, viscous_forces, __file__))
    assert register(VISCOUS) is VISCOUS


@pytest.mark.parametrize("model", [LOCKED, VISCOUS], ids=lambda m: m.name)
def test_the_kernel_runs_each_model_as_its_reference_says(model):
    rng = np.random.default_rng(3)
    cars = [make_car(), make_car(mass_kg=1700.0, length_m=4.9, width_m=1.9)]
    starts = [
        BodyStart(cars[i % 2], np.zeros(2), 0.0, rng.normal(0, 8, 2), rng.normal(0, 2))
        for i in range(40)
    ]
    constants = MotionModel.of(starts, SCENE, 0.002, model).constants
    raw = np.column_stack(
        [rng.uniform(-50, 50, (40, 2)), rng.uniform(-7, 7, 40), rng.normal(0, 8, (40, 2)),
         rng.normal(0, 2, 40)]
    )  # fmt: skip
    out, rest, _, _ = run_kernel(constants, raw)
    force, torque = tyres.chassis_forces(model, constants, raw[:, 2], raw[:, 3:5], raw[:, 5])
    assert not rest.any()
    np.testing.assert_allclose(out[:, 0:2], force, rtol=1e-12, atol=1e-8)
    np.testing.assert_allclose(out[:, 2], torque, rtol=1e-12, atol=1e-8)
    # tyre_forces outside compiled code dispatches by the record too
    k = constants[0]
    grip = np.ones(4)
    assert tyre_forces(k, 0.0, grip, 1.0, 0.5, 0.2, 0.0, 0.0, 0.0) == model.body_forces(
        k, 0.0, grip, 1.0, 0.5, 0.2, 0.0, 0.0, 0.0
    )


def test_a_second_model_slides_as_its_closed_form_says():
    """Viscous wheels: m dv/dt = -4 c v, so a straight slide from v0 stops (at the rest
    speed v_r) after tau (v0 - v_r) metres and tau ln(v0 / v_r) seconds, tau = m / 4c.
    Single and batched paths run it; the locked wheels' result is another."""
    car = make_car(**NO_AERO)
    v0 = 12.0
    start = BodyStart(car, np.zeros(2), 0.0, np.array([v0, 0.0]), 0.0)
    settings = SimulationSettings(dt_s=0.0005)
    m = simulate_motion([start], SCENE, settings, tyre_model=VISCOUS)
    tau = car.mass_kg / (4 * SCENE.mu * car.mass_kg * SCENE.g_mps2 / 4.0)
    assert m.rest_position_m[0, 0] == pytest.approx(tau * (v0 - 0.01), rel=0.01)
    assert m.stop_time_s[0] == pytest.approx(tau * math.log(v0 / 0.01), rel=0.01)
    locked = simulate_motion([start], SCENE, settings)
    assert locked.rest_position_m[0, 0] == pytest.approx(v0**2 / (2 * SCENE.mu * 9.81), rel=0.01)
    many = simulate_many(
        [[start], [start]],
        SCENE,
        settings,
        contact_restitution=[0.1, 0.1],
        contact_friction=[0.3, 0.3],
        tyre_model=VISCOUS,
    )
    for r in many:
        np.testing.assert_allclose(r.rest_position_m, m.rest_position_m, rtol=0, atol=1e-8)


def test_records_made_once_a_process_are_the_same_to_the_bit():
    """The motion model makes each (vehicle, wheels, road) record once a process: made
    again from the cache, alone or among others, it equals a record made afresh bit for
    bit; another step, road or mass is another record."""
    from pymrecon.motion.pymunk import motion_model

    car, heavy = make_car(mass_kg=1234.5), make_car(mass_kg=1800.0)
    start = BodyStart(car, np.zeros(2), 0.3, np.array([4.0, 1.0]), 0.2)
    other = BodyStart(heavy, np.ones(2), -0.1, np.array([-3.0, 2.0]), -0.5)
    motion_model._RECORDS.clear()
    fresh = MotionModel.of([start], SCENE, 0.002).constants
    cached = len(motion_model._RECORDS)
    again = MotionModel.of([other, start, other], SCENE, 0.002).constants
    assert len(motion_model._RECORDS) == cached + 1  # only the heavy car's is new
    assert fresh.tobytes() == again[1:2].tobytes()
    motion_model._RECORDS.clear()
    together = MotionModel.of([other, start, other], SCENE, 0.002).constants
    assert together.tobytes() == again.tobytes()  # made afresh, in one group: the same
    for changed in (
        MotionModel.of([start], SCENE, 0.001).constants,
        MotionModel.of([start], Scene(mu=0.5, g_mps2=9.81), 0.002).constants,
    ):
        assert changed.tobytes() != fresh.tobytes()
