"""Crush energy and peak crush force of both vehicles of a crash (CRASH3, pymrecon.core.crush).

One place for what the fitness, the exports and the figures report, so they agree: the
energy of each crush profile with its (1 + tan^2 alpha) correction for the angle between
the crash's principal direction of force and the damaged face, and the peak force.
No pymunk, deap or matplotlib here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from pymrecon.core.crush import (
    crush_energy_j,
    crush_force_n,
    crush_sigmas,
    pdof_offset_rad,
    principal_direction_of_force,
)
from pymrecon.errors import InputError
from pymrecon.model.scenario import CrushEvidence
from pymrecon.physics.crash import Crash


@dataclass(frozen=True)
class VehicleCrush:
    """What one vehicle's measured crush says, with the stiffness used."""

    stiffness_a_npm: float
    stiffness_b_npm2: float
    pdof_offset_rad: float  #: angle of the force to the damaged face's normal (capped)
    energy_j: float
    peak_force_n: float
    #: Standard deviations of the energy (J) and force (N) from the depths' uncertainty.
    energy_sigma_j: float = 0.0
    peak_force_sigma_n: float = 0.0


def crush_of(
    crush: tuple[CrushEvidence, CrushEvidence],
    crash: Crash | None,
    stiffness: Mapping[str, float],
    names: tuple[str, str] = ("A", "B"),
) -> tuple[VehicleCrush, VehicleCrush]:
    """Both vehicles' crush energy and force: the two vehicles of the primary impact, named
    ``names``. ``stiffness`` holds searched coefficients by gene name ("B.stiffness_a_npm",
    ...), else the evidence's own values are used; without ``crash`` no direction
    correction is made."""
    out = []
    for key, c, vc in zip(names, crush, crash.vehicles() if crash else (None, None), strict=True):
        a = stiffness.get(f"{key}.stiffness_a_npm", c.stiffness_a_npm)
        b = stiffness.get(f"{key}.stiffness_b_npm2", c.stiffness_b_npm2)
        if a is None or b is None:
            gene = "stiffness_a_npm" if a is None else "stiffness_b_npm2"
            raise InputError(
                f"crush.{key}.{gene}",
                f"is not given: give it in [crush.{key}] or search it (search.bounds.{key}.{gene})",
            )
        alpha = 0.0
        if vc is not None:
            pdof_deg = principal_direction_of_force(vc.delta_v_mps, vc.heading_rad)[0]
            alpha = pdof_offset_rad(pdof_deg, c.face)
        out.append(
            VehicleCrush(
                stiffness_a_npm=a,
                stiffness_b_npm2=b,
                pdof_offset_rad=alpha,
                energy_j=crush_energy_j(c.depths_m, c.width_m, a, b, alpha),
                peak_force_n=crush_force_n(c.depths_m, c.width_m, a, b),
                **dict(
                    zip(
                        ("energy_sigma_j", "peak_force_sigma_n"),
                        crush_sigmas(c.depths_m, c.width_m, a, b, c.depth_sigma_m, alpha),
                        strict=True,
                    )
                ),
            )
        )
    return out[0], out[1]
