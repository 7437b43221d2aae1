"""From a pre-impact state to the post-impact state: the geometry of the crash and the impact.

Each vehicle is anchored at the collision place through its collided part
(X_CM = p - R(psi) r_part, paper section 3), so every state is a contact. The collision
frame's normal comes from the face of one vehicle at its collided part (or is given), the
impact is solved there (pymrecon.core.impact) and the result turned back to the global
frame. No pymunk, deap or matplotlib here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pymrecon.core.frames import rotate
from pymrecon.core.impact import IMPACT_STATUS_TEXT, ImpactSolution, ImpactStatus, solve_impact
from pymrecon.model.scenario import ImpactModel, PreImpact
from pymrecon.model.vehicle import Vehicle
from pymrecon.units import deg_to_rad, kmh_to_mps

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class VehicleCrash:
    """One vehicle at the instant of impact (global frame, SI)."""

    position_m: Vec  #: CM at impact
    heading_rad: float
    part_point_m: Vec  #: the collided point (the collision place)
    velocity_before_mps: Vec
    yaw_rate_before_radps: float
    velocity_after_mps: Vec
    yaw_rate_after_radps: float

    @property
    def delta_v_mps(self) -> Vec:
        return self.velocity_after_mps - self.velocity_before_mps


@dataclass(frozen=True)
class Crash:
    """The impact of a pre-impact state: both vehicles before and after, and its status.

    ``status`` is the authority on feasibility: it adds the geometry check to the
    solution's own status.
    """

    a: VehicleCrash
    b: VehicleCrash
    collision_place_m: Vec
    normal_angle_rad: float  #: global angle of the collision-frame x axis (A into B)
    solution: ImpactSolution
    status: ImpactStatus
    restitution: float
    impulse_ratio: float

    @property
    def feasible(self) -> bool:
        return self.status == ImpactStatus.OK

    @property
    def reason(self) -> str:
        text = IMPACT_STATUS_TEXT[self.status]
        if self.status in (ImpactStatus.BEYOND_CRITICAL_RATIO, ImpactStatus.WRONG_SIGN):
            text += f" (lambda0 = {float(self.solution.critical_ratio):.4g})"
        elif self.status == ImpactStatus.NOT_CLOSING:
            text += f" (closing speed {float(self.solution.closing_speed):.4g} m/s)"
        return text

    @property
    def energy_dissipated_j(self) -> float:
        return float(self.solution.energy_dissipated) if self.feasible else 0.0

    def vehicles(self) -> tuple[VehicleCrash, VehicleCrash]:
        return (self.a, self.b)


def collide(vehicles: tuple[Vehicle, Vehicle], pre: PreImpact, impact: ImpactModel) -> Crash:
    """Place both vehicles at the collision place and apply the analytic impulse."""
    return collide_many(vehicles, [pre], [impact])[0]


def collide_many(
    vehicles: tuple[Vehicle, Vehicle],
    pres: Sequence[PreImpact],
    impacts: Sequence[ImpactModel],
) -> list[Crash]:
    """:func:`collide` for many candidates at once: one numpy pass over all of them, and
    each candidate's crash the same whatever else is in the call."""
    k = len(pres)
    if k == 0:
        return []
    place = np.array([p.collision_place_m for p in pres], dtype=float)  # (K, 2)
    positions, headings, normals, velocities, yaw_rates = [], [], [], [], []
    for index, vehicle in enumerate(vehicles):
        states = [p.states()[index] for p in pres]
        heading_deg = np.array([st.heading_deg for st in states])
        heading = np.radians(heading_deg)
        part, normal = vehicle.part_point(np.array([st.part_m for st in states]))
        positions.append(place - rotate(part, heading))
        headings.append(heading)
        normals.append(rotate(normal, heading))
        direction = np.radians(heading_deg + np.array([st.sideslip_deg for st in states]))
        speed = kmh_to_mps(np.array([st.speed_kmh for st in states]))
        velocities.append(np.stack((speed * np.cos(direction), speed * np.sin(direction)), -1))
        yaw_rates.append(np.radians(np.array([st.yaw_rate_degps for st in states])))

    normal = np.empty((k, 2))
    for i, impact in enumerate(impacts):
        face = impact.normal_vehicle()  # the first vehicle's face points into the second
        if face == 0:
            normal[i] = normals[0][i]
        elif face == 1:
            normal[i] = -normals[1][i]
        else:
            angle = deg_to_rad(float(impact.contact_normal))
            normal[i] = (math.cos(angle), math.sin(angle))
    phi = np.arctan2(normal[:, 1], normal[:, 0])

    cm = [rotate(p - place, -phi) for p in positions]
    vel = [rotate(v, -phi) for v in velocities]
    restitution = np.array([i.restitution for i in impacts])
    impulse_ratio = np.array([i.impulse_ratio for i in impacts])
    sol = solve_impact(
        vehicles[0].mass_kg,
        vehicles[0].yaw_inertia_kgm2,
        cm[0],
        vel[0],
        yaw_rates[0],
        vehicles[1].mass_kg,
        vehicles[1].yaw_inertia_kgm2,
        cm[1],
        vel[1],
        yaw_rates[1],
        restitution,
        impulse_ratio,
    )
    # the geometry is checked first: the collision frame itself is then meaningless
    status = np.where((cm[0][:, 0] < 0) & (0 < cm[1][:, 0]), sol.status, int(ImpactStatus.GEOMETRY))
    ok = status == ImpactStatus.OK
    after = [
        rotate(np.where(ok[:, None], v2, v1), phi)
        for v2, v1 in ((sol.velocity_a, vel[0]), (sol.velocity_b, vel[1]))
    ]
    after_w = [
        np.where(ok, sol.yaw_rate_a, yaw_rates[0]),
        np.where(ok, sol.yaw_rate_b, yaw_rates[1]),
    ]

    def vehicle_crash(v: int, i: int) -> VehicleCrash:
        return VehicleCrash(
            position_m=positions[v][i],
            heading_rad=float(headings[v][i]),
            part_point_m=place[i].copy(),
            velocity_before_mps=velocities[v][i],
            yaw_rate_before_radps=float(yaw_rates[v][i]),
            velocity_after_mps=after[v][i],
            yaw_rate_after_radps=float(after_w[v][i]),
        )

    return [
        Crash(
            a=vehicle_crash(0, i),
            b=vehicle_crash(1, i),
            collision_place_m=place[i],
            normal_angle_rad=float(phi[i]),
            solution=sol.take(i),
            status=ImpactStatus(int(status[i])),
            restitution=float(restitution[i]),
            impulse_ratio=float(impulse_ratio[i]),
        )
        for i in range(k)
    ]
