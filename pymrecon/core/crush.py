"""Impact severity: crush energy (CRASH3 linear stiffness), energy equivalent speed and the
principal direction of force. Plain functions on floats (docs/model.md, "Damage energy")."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence


def crush_energy_j(
    crush_m: Sequence[float],
    width_m: float,
    a_npm: float,
    b_npm2: float,
    pdof_offset_rad: float = 0.0,
) -> float:
    """Deformation energy (J) of a crush profile measured at equal spacing over ``width_m``.

    Force per unit width is A + B C for crush depth C (A in N/m, B in N/m^2); the profile
    is linear between measurements, so each interval w contributes exactly
    A w (Ci + Cj)/2 + (B/2) w (Ci^2 + Ci Cj + Cj^2)/3 + w A^2 / (2B). The sum is multiplied
    by 1 + tan^2(alpha), alpha the angle between the force and the face normal. With six
    measurements this is model.md's C1..C6 formula.
    """
    depths = [float(c) for c in crush_m]
    if len(depths) < 2:
        raise ValueError("a crush profile needs at least two measurements")
    if width_m <= 0 or a_npm < 0 or b_npm2 <= 0 or any(c < 0 for c in depths):
        raise ValueError("width and B must be positive; A and crush depths non-negative")
    w = width_m / (len(depths) - 1)
    energy = 0.0
    for ci, cj in itertools.pairwise(depths):
        energy += a_npm * w * (ci + cj) / 2.0
        energy += 0.5 * b_npm2 * w * (ci * ci + ci * cj + cj * cj) / 3.0
        energy += w * a_npm * a_npm / (2.0 * b_npm2)
    return energy * (1.0 + math.tan(pdof_offset_rad) ** 2)


def crush_force_n(crush_m: Sequence[float], width_m: float, a_npm: float, b_npm2: float) -> float:
    """Peak contact force (N) of a crush profile: the integral of A + B C over the damage
    width, the profile linear between the equally spaced measurements.

    Both structures carry the same force at the end of the crush (Newton's third law), so
    the two vehicles' forces should balance: CRASH3's force-balance check.
    """
    depths = [float(c) for c in crush_m]
    if len(depths) < 2:
        raise ValueError("a crush profile needs at least two measurements")
    w = width_m / (len(depths) - 1)
    return sum(w * (a_npm + b_npm2 * (ci + cj) / 2.0) for ci, cj in itertools.pairwise(depths))


def crush_sigmas(
    crush_m: Sequence[float],
    width_m: float,
    a_npm: float,
    b_npm2: float,
    depth_sigma_m: float,
    pdof_offset_rad: float = 0.0,
) -> tuple[float, float]:
    """The standard deviations of :func:`crush_energy_j` (J) and :func:`crush_force_n` (N)
    when each depth is measured with an independent error of ``depth_sigma_m``: the root of
    the summed squared sensitivities times the sigma (exact to first order; the force is
    linear in the depths). Depth m enters the intervals either side of it, so
    dE/dC_m = (1 + tan^2 alpha) sum over them of w (A/2 + B (2 C_m + C_other)/6) and
    dF/dC_m = sum over them of w B/2."""
    depths = [float(c) for c in crush_m]
    w = width_m / (len(depths) - 1)
    k = 1.0 + math.tan(pdof_offset_rad) ** 2
    d_energy = [0.0] * len(depths)
    d_force = [0.0] * len(depths)
    for i, (ci, cj) in enumerate(itertools.pairwise(depths)):
        d_energy[i] += k * w * (a_npm / 2.0 + b_npm2 * (2.0 * ci + cj) / 6.0)
        d_energy[i + 1] += k * w * (a_npm / 2.0 + b_npm2 * (2.0 * cj + ci) / 6.0)
        d_force[i] += w * b_npm2 / 2.0
        d_force[i + 1] += w * b_npm2 / 2.0
    energy = depth_sigma_m * math.sqrt(sum(d * d for d in d_energy))
    force = depth_sigma_m * math.sqrt(sum(d * d for d in d_force))
    return energy, force


def energy_equivalent_speed_mps(energy_j: float, mass_kg: float) -> float:
    """EES: the speed at which the vehicle's kinetic energy equals ``energy_j``."""
    return math.sqrt(2.0 * max(energy_j, 0.0) / mass_kg)


#: Direction (degrees, vehicle frame, counter-clockwise from straight ahead) that each face
#: looks towards: a force square onto the face comes from there.
FACE_DIRECTION_DEG = {"front": 0.0, "left": 90.0, "rear": 180.0, "right": -90.0}
#: Largest angle between the force and the face normal for which the (1 + tan^2) correction
#: is applied; beyond it the crush was measured on the wrong face for that force.
MAX_PDOF_OFFSET_DEG = 45.0


def pdof_offset_rad(pdof_deg: float, face: str) -> float:
    """Angle between the principal direction of force and the normal of the damaged face,
    limited to +-MAX_PDOF_OFFSET_DEG (rad)."""
    offset = (pdof_deg - FACE_DIRECTION_DEG[face] + 180.0) % 360.0 - 180.0
    return math.radians(max(-MAX_PDOF_OFFSET_DEG, min(MAX_PDOF_OFFSET_DEG, offset)))


def principal_direction_of_force(delta_v: Sequence[float], heading_rad: float) -> tuple[float, int]:
    """PDOF of the impulse on a vehicle: the direction the force comes from, in degrees in
    the vehicle frame (0 = from straight ahead, +90 = from the left, counter-clockwise), and
    as a clock position (12 = frontal, 3 = right side, 6 = rear, 9 = left side).

    The force on the vehicle points along its delta-V, so it comes from the opposite side.
    """
    towards = math.atan2(delta_v[1], delta_v[0]) - heading_rad
    degrees = math.degrees(towards) + 180.0
    degrees = (degrees + 180.0) % 360.0 - 180.0
    clock = round((-degrees % 360.0) / 30.0) % 12
    return degrees, 12 if clock == 0 else clock
