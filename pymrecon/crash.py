"""From a pre-impact state to the post-impact state: the geometry of the crash and the impact.

Each vehicle is anchored at the collision place through its collided part
(X_CM = p - R(psi) r_part, paper section 3), so every state is a contact. The collision
frame's normal comes from the face of one vehicle at its collided part (or is given), the
impact is solved there (pymrecon.core.impact) and the result turned back to the global
frame. No pymunk, deap or matplotlib here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pymrecon.core.frames import rotate
from pymrecon.core.impact import IMPACT_STATUS_TEXT, ImpactSolution, ImpactStatus, solve_impact
from pymrecon.scenario import ImpactModel, PreImpact, VehicleState
from pymrecon.units import deg_to_rad, kmh_to_mps
from pymrecon.vehicle import Vehicle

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


def velocity_from_state(state: VehicleState) -> tuple[Vec, float]:
    """Global CM velocity (m/s) and yaw rate (rad/s) of a pre-impact state."""
    direction = deg_to_rad(state.heading_deg + state.sideslip_deg)
    speed = kmh_to_mps(state.speed_kmh)
    return np.array([speed * math.cos(direction), speed * math.sin(direction)]), deg_to_rad(
        state.yaw_rate_degps
    )


def collide(vehicles: tuple[Vehicle, Vehicle], pre: PreImpact, impact: ImpactModel) -> Crash:
    """Place both vehicles at the collision place and apply the analytic impulse."""
    place = np.asarray(pre.collision_place_m, dtype=float)
    positions, headings, normals, velocities, yaw_rates = [], [], [], [], []
    for vehicle, state in zip(vehicles, pre.states(), strict=True):
        heading = deg_to_rad(state.heading_deg)
        part, normal = vehicle.part_point(state.part_m)
        positions.append(place - rotate(part, heading))
        headings.append(heading)
        normals.append(rotate(normal, heading))
        v, w = velocity_from_state(state)
        velocities.append(v)
        yaw_rates.append(w)

    if impact.contact_normal == "A":
        normal = normals[0]
    elif impact.contact_normal == "B":
        normal = -normals[1]
    else:
        angle = deg_to_rad(float(impact.contact_normal))
        normal = np.array([math.cos(angle), math.sin(angle)])
    phi = math.atan2(normal[1], normal[0])

    cm = [rotate(p - place, -phi) for p in positions]
    vel = [rotate(v, -phi) for v in velocities]
    ma, mb = vehicles[0].mass_kg, vehicles[1].mass_kg
    ja, jb = vehicles[0].yaw_inertia_kgm2, vehicles[1].yaw_inertia_kgm2
    sol = solve_impact(
        ma,
        ja,
        cm[0],
        vel[0],
        yaw_rates[0],
        mb,
        jb,
        cm[1],
        vel[1],
        yaw_rates[1],
        impact.restitution,
        impact.impulse_ratio,
    )
    status = ImpactStatus(int(sol.status))
    if not (cm[0][0] < 0 < cm[1][0]):  # checked first: the frame itself is then meaningless
        status = ImpactStatus.GEOMETRY
    after = (sol.velocity_a, sol.velocity_b) if status == ImpactStatus.OK else tuple(vel)
    after_w = (
        (float(sol.yaw_rate_a), float(sol.yaw_rate_b))
        if status == ImpactStatus.OK
        else tuple(yaw_rates)
    )

    crashes = [
        VehicleCrash(
            position_m=positions[i],
            heading_rad=headings[i],
            part_point_m=place.copy(),
            velocity_before_mps=velocities[i],
            yaw_rate_before_radps=float(yaw_rates[i]),
            velocity_after_mps=rotate(after[i], phi),
            yaw_rate_after_radps=float(after_w[i]),
        )
        for i in range(2)
    ]
    return Crash(
        a=crashes[0],
        b=crashes[1],
        collision_place_m=place,
        normal_angle_rad=phi,
        solution=sol,
        status=status,
        restitution=impact.restitution,
        impulse_ratio=impact.impulse_ratio,
    )
