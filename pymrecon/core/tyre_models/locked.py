"""Four locked wheels (paper section 2.4): the first tyre model.

Each wheel (front-left, front-right, rear-left, rear-right) carries Coulomb friction
mu m g / 4 opposite to the velocity of its contact point. Near standstill the force is
capped at what would stop the wheel's contact point within one step (a quarter of the
effective mass there, 1 / (1/m + |r|^2/J), over the step), so a vehicle comes to a clean
rest instead of jittering. A body is at rest when its speed is below mu g dt and its yaw
rate below what friction removes of a spin in one step.

:func:`reference` is the readable numpy statement, :func:`body_forces` the compiled one
that the kernel runs (tests hold them together); :data:`LOCKED` registers both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pymrecon.core import tyres
from pymrecon.core.jit import njit
from pymrecon.core.tyre_models import Array, TyreModel, VehicleLike, register

#: The model's fields of a body's constants record.
FIELDS = (
    ("wheel_friction", ()),  #: mu m g / 4, the sliding force of one wheel, N
    ("cap", (4,)),  #: each wheel's quarter effective mass / dt, kg/s: the cap near rest
)


def constants(
    vehicles: Sequence[VehicleLike], mu: float, g_mps2: float, dt: float
) -> dict[str, Array]:
    """The model's fields for each vehicle, and the chassis' rest thresholds
    (``speed_threshold``, m/s, and ``yaw_threshold``, rad/s: what locked wheels remove in
    one step ``dt``, s) on a road of friction ``mu`` under gravity ``g_mps2``."""
    mass = np.array([v.mass_kg for v in vehicles])
    inertia = np.array([v.yaw_inertia_kgm2 for v in vehicles])
    wheels = np.stack([v.wheels_local() for v in vehicles])
    return {
        "wheel_friction": mu * mass * g_mps2 / 4.0,
        "cap": tyres.wheel_cap_mass(mass, inertia, wheels) / dt,
        "speed_threshold": np.full(len(vehicles), mu * g_mps2 * dt),
        "yaw_threshold": np.array(
            [
                tyres.spin_deceleration(
                    mu, g_mps2, v.wheels_local(), math.sqrt(v.yaw_inertia_kgm2 / v.mass_kg)
                )
                * dt
                for v in vehicles
            ]
        ),
    }


def reference(
    k: NDArray[Any], t: float, grip: Array, angle: Array, velocity: Array, yaw_rate: Array
) -> tuple[Array, Array]:
    """The four wheels' net force (global frame, N) and yaw torque (N m) on each body.

    ``k`` (N,) the bodies' constants records, ``t`` the time since the impact (s; locked
    wheels do not change), ``grip`` (N, 4) each wheel's friction over the road's (1 but in
    a friction zone), ``angle`` (N,) rad, ``velocity`` (N, 2) m/s global, ``yaw_rate`` (N,)
    rad/s.

    Planar vectors are handled as complex numbers x + iy (a rotation by theta is a product
    with e^(i theta), omega x r is i omega r): the same arithmetic in fewer numpy calls.
    """
    wheels = k["wheels"]
    turn = np.exp(1j * angle)  # (N,)
    arm = (wheels[..., 0] + 1j * wheels[..., 1]) * turn[:, None]  # global (N, 4)
    v = velocity[:, 0] + 1j * velocity[:, 1]
    contact = v[:, None] + 1j * yaw_rate[:, None] * arm  # contact-point velocities (N, 4)
    speed = np.abs(contact)
    # Coulomb friction per unit contact speed, capped near rest at what stops the point
    # within one step: min(F / |v|, m_cap / dt). (1e-300 keeps a resting wheel at 0 / 0.)
    scale = np.minimum(k["wheel_friction"][:, None] * grip / (speed + 1e-300), k["cap"])
    wheel_force = -scale * contact
    return tyres.wheel_totals(arm, wheel_force)  # added in one fixed order


@njit(cache=True, nogil=True)
def body_forces(
    k: Any,
    t: float,
    grip: NDArray[np.float64],
    u: float,
    v: float,
    omega: float,
    fu: float,
    fv: float,
    torque: float,
) -> tuple[float, float, float]:
    """The four wheels of one body (record ``k``, time ``t`` s since the impact, each
    wheel's ``grip`` (4,), velocity ``u, v`` m/s body axes, yaw rate ``omega`` rad/s)
    added to ``fu, fv`` (N, body axes) and ``torque`` (N m), wheel by wheel in the order
    FL, FR, RL, RR."""
    for w in range(4):
        x, y = k.wheels[w, 0], k.wheels[w, 1]
        cu = u - omega * y  # the wheel's contact-point velocity
        cv = v + omega * x
        # Coulomb friction per unit contact speed, capped near rest at what stops the point
        # within one step (1e-300 keeps a resting wheel at 0 / 0)
        scale = min(k.wheel_friction * grip[w] / (np.sqrt(cu * cu + cv * cv) + 1e-300), k.cap[w])
        fu -= scale * cu
        fv -= scale * cv
        torque -= scale * (x * cv - y * cu)
    return fu, fv, torque


#: Four locked wheels, the paper's model.
LOCKED = register(TyreModel("locked", FIELDS, constants, reference, body_forces, __file__))
