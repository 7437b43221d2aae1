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
    candidate_vehicles: Sequence[tuple[Vehicle, Vehicle]] | None = None,
) -> list[Crash]:
    """:func:`collide` for many candidates at once: one numpy pass over all of them, and
    each candidate's crash the same whatever else is in the call. ``candidate_vehicles``
    gives each candidate its own pair (a vehicle of another mass, say: its mass and yaw
    inertia enter the impact, its outline the geometry); None: ``vehicles`` for all."""
    k = len(pres)
    if k == 0:
        return []
    if candidate_vehicles is not None and len(candidate_vehicles) != k:
        raise ValueError(f"{len(candidate_vehicles)} vehicle pairs for {k} candidates")
    place = np.array([p.collision_place_m for p in pres], dtype=float)  # (K, 2)
    positions, headings, normals, velocities, yaw_rates = [], [], [], [], []
    masses: list[float | Vec] = [v.mass_kg for v in vehicles]
    inertias: list[float | Vec] = [v.yaw_inertia_kgm2 for v in vehicles]
    for index, vehicle in enumerate(vehicles):
        states = [p.states()[index] for p in pres]
        heading_deg = np.array([st.heading_deg for st in states])
        heading = np.radians(heading_deg)
        parts_s = np.array([st.part_m for st in states])
        if candidate_vehicles is None:
            part, normal = vehicle.part_point(parts_s)
        else:
            each = [pair[index] for pair in candidate_vehicles]
            part, normal = _part_points(each, parts_s)
            masses[index] = np.array([v.mass_kg for v in each])
            inertias[index] = np.array([v.yaw_inertia_kgm2 for v in each])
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
        masses[0],
        inertias[0],
        cm[0],
        vel[0],
        yaw_rates[0],
        masses[1],
        inertias[1],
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


def _part_points(vehicles: Sequence[Vehicle], parts_s: Vec) -> tuple[Vec, Vec]:
    """The collided point and outward normal (local frame, (K, 2) each) of candidate i's
    vehicle ``vehicles[i]`` at ``parts_s[i]``: one call a distinct outline."""
    outlines: dict[tuple[float, float, float], list[int]] = {}
    for i, v in enumerate(vehicles):
        outlines.setdefault((v.cm_to_front_m, v.cm_to_rear_m, v.half_width_m), []).append(i)
    part = np.empty((len(vehicles), 2))
    normal = np.empty((len(vehicles), 2))
    for rows in outlines.values():
        index = np.array(rows, dtype=np.intp)
        part[index], normal[index] = vehicles[rows[0]].part_point(parts_s[index])
    return part, normal
