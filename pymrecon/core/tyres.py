"""Locked-wheel tyre friction and aerodynamic drag of sliding vehicles (paper section 2.4).

Plain numpy on arrays of N bodies. Each of the four wheels carries Coulomb friction
mu*m*g/4 opposite to the velocity of its contact point. Near standstill the force is capped
at what would stop the wheel's contact point within one step (a quarter of the effective
mass there, 1 / (1/m + |r|^2/J)), so a vehicle comes to a clean rest instead of jittering.

:func:`chassis_forces` and :func:`at_rest` are the readable statement of the physics; the
simulation runs the compiled per-step kernel (pymrecon.core.kernel), which the tests hold
to them. The constants (wheel positions, cap masses, aero coefficients, the yaw
deceleration of a spin) are computed here for both.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Air density used by the paper's aerodynamic terms, kg/m^3.
AIR_DENSITY_KGPM3 = 1.20


def wheel_positions(
    cm_to_front_axle: float, cm_to_rear_axle: float, front_track: float, rear_track: float
) -> Array:
    """Wheel contact points in the local frame: front-left, front-right, rear-left, rear-right."""
    return np.array(
        [
            [cm_to_front_axle, 0.5 * front_track],
            [cm_to_front_axle, -0.5 * front_track],
            [-cm_to_rear_axle, 0.5 * rear_track],
            [-cm_to_rear_axle, -0.5 * rear_track],
        ]
    )


def spin_deceleration(
    mu: float, g: float, wheels_local: ArrayLike, radius_of_gyration: float
) -> float:
    """Yaw deceleration (rad/s^2) of a vehicle spinning in place on locked wheels.

    Every wheel slides perpendicular to its arm r, so each brakes the yaw with a torque
    (mu m g / 4)|r|: the deceleration is mu g sum|r| / (4 r_zz^2), independent of the mass.
    """
    arms = np.linalg.norm(np.asarray(wheels_local, dtype=float), axis=-1)
    return float(mu * g * arms.sum() / (4.0 * radius_of_gyration**2))


def aero_coefficients(
    air_density: float,
    drag_cx: float,
    drag_cy: float,
    yaw_moment_cmz: float,
    frontal_area: float,
    wheelbase: float,
    u0: float,
    v0: float,
    w0: float,
) -> tuple[float, float, float]:
    """Linearised aerodynamic damping (b_Ax, b_Ay, b_Az) about the post-impact speeds."""
    half_rho_s = 0.5 * air_density * frontal_area
    return (
        half_rho_s * drag_cx * abs(u0),
        half_rho_s * drag_cy * abs(v0),
        half_rho_s * yaw_moment_cmz * wheelbase * abs(w0),
    )


def wheel_cap_mass(mass: ArrayLike, inertia: ArrayLike, wheels_local: ArrayLike) -> Array:
    """A quarter of the effective mass at each wheel, (N, 4): the friction cap near rest."""
    m = np.asarray(mass, dtype=float)[..., None]
    j = np.asarray(inertia, dtype=float)[..., None]
    arm2 = np.sum(np.asarray(wheels_local, dtype=float) ** 2, axis=-1)
    return 0.25 / (1.0 / m + arm2 / j)


def chassis_forces(
    angle: Array,
    velocity: Array,
    yaw_rate: Array,
    wheels_local: Array,
    wheel_friction: Array,
    wheel_cap_mass: Array,
    aero: Array,
    dt: float,
) -> tuple[Array, Array]:
    """Net force (global frame, N) and yaw torque (N m) on each body.

    ``angle`` (N,) rad, ``velocity`` (N, 2) m/s global, ``yaw_rate`` (N,) rad/s,
    ``wheels_local`` (N, 4, 2) m, ``wheel_friction`` (N,) the sliding force of one wheel
    mu*m*g/4 (N), ``wheel_cap_mass`` (N, 4) from :func:`wheel_cap_mass` (kg), ``aero``
    (N, 3) b_Ax, b_Ay (N s/m), b_Az (N m s), ``dt`` the step (s).

    Planar vectors are handled as complex numbers x + iy (a rotation by theta is a product
    with e^(i theta), omega x r is i omega r): the same arithmetic in fewer numpy calls.
    """
    turn = np.exp(1j * angle)  # (N,)
    arm = (wheels_local[..., 0] + 1j * wheels_local[..., 1]) * turn[:, None]  # global (N, 4)
    v = velocity[:, 0] + 1j * velocity[:, 1]
    contact = v[:, None] + 1j * yaw_rate[:, None] * arm  # contact-point velocities (N, 4)
    speed = np.abs(contact)
    # Coulomb friction per unit contact speed, capped near rest at what stops the point
    # within one step: min(F / |v|, m_cap / dt). (1e-300 keeps a resting wheel at 0 / 0.)
    scale = np.minimum(wheel_friction[:, None] / (speed + 1e-300), wheel_cap_mass / dt)
    wheel_force = -scale * contact
    # the four wheels added in one fixed order, whatever the shape of the batch
    wheel_torque = (arm.conj() * wheel_force).imag
    torque = ((wheel_torque[:, 0] + wheel_torque[:, 1]) + wheel_torque[:, 2]) + wheel_torque[:, 3]
    body_v = v * turn.conj()  # u + i v in the body frame
    aero_force = -(aero[:, 0] * body_v.real + 1j * (aero[:, 1] * body_v.imag)) * turn
    total = (
        ((wheel_force[:, 0] + wheel_force[:, 1]) + wheel_force[:, 2]) + wheel_force[:, 3]
    ) + aero_force
    force = np.empty((len(angle), 2))
    force[:, 0] = total.real
    force[:, 1] = total.imag
    return force, torque - aero[:, 2] * yaw_rate


def at_rest(
    velocity: Array, yaw_rate: Array, speed_threshold: Array, yaw_rate_threshold: Array
) -> NDArray[np.bool_]:
    """Bodies whose speeds are below what friction removes in one step."""
    return (np.hypot(velocity[:, 0], velocity[:, 1]) <= speed_threshold) & (
        np.abs(yaw_rate) <= yaw_rate_threshold
    )
