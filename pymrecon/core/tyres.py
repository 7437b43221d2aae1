"""Locked-wheel tyre friction and aerodynamic drag of sliding vehicles (paper section 2.4).

Plain numpy on arrays of N bodies, so the same kernel serves one crash or a population.
Each of the four wheels carries Coulomb friction mu*m*g/4 opposite to the velocity of its
contact point. Near standstill the force is capped at what would stop the wheel's contact
point within one step (a quarter of the effective mass there, 1 / (1/m + |r|^2/J)), so a
vehicle comes to a clean rest instead of jittering.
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
    """
    c = np.cos(angle)
    s = np.sin(angle)
    lx = wheels_local[..., 0]
    ly = wheels_local[..., 1]
    rx = c[:, None] * lx - s[:, None] * ly  # wheel arms, global frame (N, 4)
    ry = s[:, None] * lx + c[:, None] * ly
    vx = velocity[:, 0:1] - yaw_rate[:, None] * ry  # contact-point velocities (N, 4)
    vy = velocity[:, 1:2] + yaw_rate[:, None] * rx
    speed = np.hypot(vx, vy)
    cap = wheel_cap_mass * speed / dt
    magnitude = np.minimum(wheel_friction[:, None], cap)
    scale = np.divide(magnitude, speed, out=np.zeros_like(speed), where=speed > 0)
    fx = -scale * vx
    fy = -scale * vy
    torque = np.sum(rx * fy - ry * fx, axis=1)

    u = c * velocity[:, 0] + s * velocity[:, 1]  # body-frame speeds
    v = -s * velocity[:, 0] + c * velocity[:, 1]
    fu = -aero[:, 0] * u
    fv = -aero[:, 1] * v
    force = np.stack((fx.sum(axis=1) + c * fu - s * fv, fy.sum(axis=1) + s * fu + c * fv), axis=-1)
    torque = torque - aero[:, 2] * yaw_rate
    return force, torque


def at_rest(
    velocity: Array, yaw_rate: Array, speed_threshold: Array, yaw_rate_threshold: Array
) -> NDArray[np.bool_]:
    """Bodies whose speeds are below what friction removes in one step."""
    return (np.hypot(velocity[:, 0], velocity[:, 1]) <= speed_threshold) & (
        np.abs(yaw_rate) <= yaw_rate_threshold
    )
