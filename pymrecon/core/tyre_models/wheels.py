"""Rolling, braked, locked and steered wheels: the tyre model of pymrecon.model.wheels.

Each wheel w (FL, FR, RL, RR) carries its static load F_z (the axle load of the CM's
position, halved; a body without wheel states gets the paper's four equal quarters, all
locked) and is, in each of at most two phases (the second from ``change_s`` seconds after
the impact), in one of three states. With its contact point's velocity in the wheel's
axes, v_l along it and v_t across it (the front wheels turned by the steer angle delta),
and mu_w the friction under the wheel (the road's, or a friction zone's):

- rolling (braked at a fraction b, 0 for free-rolling): a longitudinal force
  F_l = min(f_R F_z + b mu_w F_z, mu_w F_z) against v_l, and a lateral force linear in the
  lateral slip tan(alpha) = v_t / |v_l| (Pacejka, *Tire and Vehicle Dynamics*, the
  brush model's slip) with the cornering stiffness C F_z, saturating at what the friction
  circle leaves, sqrt((mu_w F_z)^2 - F_l^2): F_t = min(C F_z |v_t| / |v_l|, that) against
  v_t. The braking force comes first: the driver's pedal asks for it;
- locked: Coulomb sliding, mu_w F_z against the contact point's velocity, as
  pymrecon.core.tyre_models.locked.

Near standstill every component is capped, as the locked wheels are, at what stops the
contact point within one step (a quarter of the effective mass there over the step), so a
vehicle comes to a clean rest. A body is at rest when its speed is below the least
deceleration any of its phases gives over one step, and its yaw rate below that speed
over the farthest wheel's arm (with every wheel locked in every phase: the locked wheels'
own thresholds). Rolling resistance does not change in a friction zone.

:func:`reference` is the readable numpy statement, :func:`body_forces` the compiled one;
:data:`WHEELS` registers both.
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

#: The model's fields of a body's constants record (wheels in the order FL, FR, RL, RR;
#: phases 0, then 1 from ``change_s``).
FIELDS = (
    ("grip_force", (4,)),  #: mu F_z of each wheel on the road, N
    ("roll", (4,)),  #: f_R F_z, the rolling resistance, N
    ("corner", (4,)),  #: C F_z, the cornering stiffness, N per unit tan(slip angle)
    ("cap", (4,)),  #: each wheel's quarter effective mass / dt, kg/s: the cap near rest
    ("locked", (2, 4)),  #: 1 for a locked wheel in the phase, else 0
    ("brake", (2, 4)),  #: the braking fraction of a rolling wheel in the phase (0 free)
    ("steer", (2, 2)),  #: cos and sin of the front wheels' steer angle in the phase
    ("change_s", ()),  #: when phase 1 begins, s after the impact (inf: never)
)

#: The loads of a body without wheel states, and of the paper's model: equal quarters.
EQUAL = np.full(4, 0.25)


def wheel_loads(vehicle: VehicleLike, g_mps2: float, equal: bool) -> Array:
    """Static wheel loads (N), FL, FR, RL, RR: the axle loads of the CM's position (a
    front axle cm_to_front_axle_m ahead of the CM carries m g b / L, b the CM to the rear
    axle), halved; with ``equal``, a quarter of m g each (the paper's)."""
    weight = vehicle.mass_kg * g_mps2
    if equal:
        return weight * EQUAL
    wheels = vehicle.wheels_local()
    a, b = float(wheels[0, 0]), float(-wheels[2, 0])
    front, rear = 0.5 * weight * b / (a + b), 0.5 * weight * a / (a + b)
    return np.array([front, front, rear, rear])


def _plan(body: VehicleLike) -> dict[str, Any]:
    """A body's per-wheel arrays of both phases (a body without ``wheels``: all locked)."""
    w = body.wheels
    if w is None:
        return {
            "locked": np.ones((2, 4)),
            "brake": np.zeros((2, 4)),
            "steer": np.array([[1.0, 0.0], [1.0, 0.0]]),
            "change_s": math.inf,
            "f_r": 0.0,
            "stiffness": (1.0, 1.0),
            "equal": True,
        }
    phases = w.phases if len(w.phases) == 2 else (w.phase, w.phase)
    steer = [w.steer_rad(p) for p in phases]
    return {
        "locked": np.array([[s == "locked" for s in p.states] for p in phases], dtype=float),
        "brake": np.array([w.braking_of(p) for p in phases], dtype=float),
        "steer": np.array([[math.cos(d), math.sin(d)] for d in steer]),
        "change_s": math.inf if w.change_s is None else float(w.change_s),
        "f_r": float(w.rolling_resistance),
        "stiffness": w.cornering_stiffness_per_rad,
        "equal": False,
    }


def constants(
    bodies: Sequence[VehicleLike], mu: float, g_mps2: float, dt: float
) -> dict[str, Array]:
    """The model's fields for each body and the chassis' rest thresholds, on a road of
    friction ``mu`` under gravity ``g_mps2``, steps of ``dt`` s."""
    n = len(bodies)
    out: dict[str, Array] = {
        name: np.empty((n, *shape)) for name, shape in FIELDS if name != "change_s"
    }
    out["change_s"] = np.empty(n)
    out["speed_threshold"] = np.empty(n)
    out["yaw_threshold"] = np.empty(n)
    for i, body in enumerate(bodies):
        plan = _plan(body)
        load = wheel_loads(body, g_mps2, plan["equal"])
        wheels = body.wheels_local()
        front, rear = plan["stiffness"]
        out["grip_force"][i] = mu * load
        out["roll"][i] = plan["f_r"] * load
        out["corner"][i] = np.array([front, front, rear, rear]) * load
        out["cap"][i] = tyres.wheel_cap_mass(body.mass_kg, body.yaw_inertia_kgm2, wheels) / dt
        for name in ("locked", "brake", "steer", "change_s"):
            out[name][i] = plan[name]
        arms = np.linalg.norm(wheels, axis=-1)
        if plan["locked"].all():  # what the locked wheels remove in a step
            out["speed_threshold"][i] = mu * load.sum() / body.mass_kg * dt
            out["yaw_threshold"][i] = mu * float(load @ arms) / body.yaw_inertia_kgm2 * dt
            continue
        # the least deceleration of a phase: each wheel's longitudinal force
        rolling = np.minimum(plan["f_r"] * load + plan["brake"] * mu * load, mu * load)
        force = np.where(plan["locked"] > 0.0, mu * load, rolling).sum(axis=1).min()
        out["speed_threshold"][i] = force / body.mass_kg * dt
        out["yaw_threshold"][i] = out["speed_threshold"][i] / arms.max()
    return out


def reference(
    k: NDArray[Any], t: float, grip: Array, angle: Array, velocity: Array, yaw_rate: Array
) -> tuple[Array, Array]:
    """The four wheels' net force (global frame, N) and yaw torque (N m) on each of N
    bodies (records ``k``) ``t`` s after the impact, each wheel's friction ``grip`` (N, 4)
    times the road's, at heading ``angle`` (N,) rad, ``velocity`` (N, 2) m/s global and
    ``yaw_rate`` (N,) rad/s. Planar vectors as complex numbers x + iy."""
    n = len(angle)
    phase = (t >= k["change_s"]).astype(np.intp)  # (N,)
    rows = np.arange(n)
    locked = k["locked"][rows, phase] != 0.0  # (N, 4)
    brake = k["brake"][rows, phase]
    steer = k["steer"][rows, phase]  # (N, 2)
    wheels = k["wheels"]
    arm_body = wheels[..., 0] + 1j * wheels[..., 1]  # (N, 4) body axes
    turn = np.exp(1j * angle)
    v_body = (velocity[:, 0] + 1j * velocity[:, 1]) * turn.conj()
    contact = v_body[:, None] + 1j * yaw_rate[:, None] * arm_body  # body axes (N, 4)
    direction = np.ones((n, 4), dtype=complex)  # each wheel's axis in body axes
    direction[:, 0:2] = (steer[:, 0] + 1j * steer[:, 1])[:, None]
    along = contact * direction.conj()  # v_l + i v_t
    v_l, v_t = along.real, along.imag
    f_max = k["grip_force"] * grip
    cap = k["cap"]
    speed = np.abs(contact)
    # locked: Coulomb against the contact velocity, capped near rest
    scale = np.minimum(f_max / (speed + 1e-300), cap)
    f_locked = -scale * contact
    # rolling: longitudinal first, then the lateral force inside the friction circle
    f_l = np.minimum(np.minimum(k["roll"] + brake * f_max, f_max), cap * np.abs(v_l))
    f_t_max = np.sqrt(np.maximum(f_max * f_max - f_l * f_l, 0.0))
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        linear = k["corner"] * np.abs(v_t) / np.maximum(np.abs(v_l), 1e-300)
    f_t = np.minimum(np.minimum(linear, f_t_max), cap * np.abs(v_t))
    f_rolling = (-np.copysign(f_l, v_l) - 1j * np.copysign(f_t, v_t)) * direction
    wheel_force = np.where(locked, f_locked, f_rolling)  # body axes
    return tyres.wheel_totals(arm_body, wheel_force, turn)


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
    """The four wheels of one body (record ``k``, ``t`` s after the impact, each wheel's
    ``grip`` (4,), velocity ``u, v`` m/s body axes, yaw rate ``omega`` rad/s) added to
    ``fu, fv`` (N, body axes) and ``torque`` (N m), wheel by wheel, FL, FR, RL, RR."""
    phase = 1 if t >= k.change_s else 0
    for w in range(4):
        x, y = k.wheels[w, 0], k.wheels[w, 1]
        cu = u - omega * y  # the wheel's contact-point velocity, body axes
        cv = v + omega * x
        f_max = k.grip_force[w] * grip[w]
        cap = k.cap[w]
        if k.locked[phase, w] != 0.0:
            scale = min(f_max / (np.sqrt(cu * cu + cv * cv) + 1e-300), cap)
            gu = -scale * cu
            gv = -scale * cv
        else:
            c, s = 1.0, 0.0
            if w < 2:
                c, s = k.steer[phase, 0], k.steer[phase, 1]
            v_l = c * cu + s * cv  # along the wheel
            v_t = c * cv - s * cu  # across it
            a_l, a_t = abs(v_l), abs(v_t)
            f_l = min(min(k.roll[w] + k.brake[phase, w] * f_max, f_max), cap * a_l)
            f_t_max = np.sqrt(max(f_max * f_max - f_l * f_l, 0.0))
            f_t = min(min(k.corner[w] * a_t / max(a_l, 1e-300), f_t_max), cap * a_t)
            g_l = -f_l if v_l >= 0.0 else f_l
            g_t = -f_t if v_t >= 0.0 else f_t
            gu = c * g_l - s * g_t
            gv = s * g_l + c * g_t
        fu += gu
        fv += gv
        torque += x * gv - y * gu
    return fu, fv, torque


#: Rolling, braked, locked and steered wheels.
WHEELS = register(TyreModel("wheels", FIELDS, constants, reference, body_forces, __file__))
