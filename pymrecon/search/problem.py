"""The reconstruction problem: a gene vector in, the paper's fitness (mm) out.

A candidate whose impact is not physical gets a finite penalty that grows with how far it
is from physical, so the search still ranks it (never NaN, never an exception). The
problem is a small picklable object: any ``concurrent.futures`` executor can evaluate
chunks of candidates with :meth:`ReconstructionProblem.evaluate_many`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pymrecon.batch import simulate_many
from pymrecon.core.crush import crush_energy_j
from pymrecon.core.impact import ImpactStatus
from pymrecon.crash import Crash, collide_many
from pymrecon.errors import InputError
from pymrecon.forward import (
    ForwardResult,
    body_starts,
    marker_errors_mm,
    rest_markers,
    run_forward,
)
from pymrecon.scenario import VEHICLE_KEYS, RestEvidence, Scenario
from pymrecon.search.genes import GeneSpace

#: Fitness of a non-physical candidate, mm (10 km: worse than any rest error in a scene),
#: times (1 + its violation).
PENALTY_MM = 1.0e7


def infeasibility(crash: Crash) -> float:
    """How far a non-physical impact is from physical (dimensionless, >= 0)."""
    sol = crash.solution
    lam = crash.impulse_ratio
    lam0 = float(sol.critical_ratio)
    if crash.status == ImpactStatus.NOT_CLOSING:
        return -float(sol.closing_speed)
    if crash.status == ImpactStatus.BEYOND_CRITICAL_RATIO:
        return abs(lam) / abs(lam0) - 1.0
    if crash.status == ImpactStatus.WRONG_SIGN:
        return abs(lam / lam0) if lam0 != 0 else abs(lam)
    if crash.status == ImpactStatus.GEOMETRY:
        # how far the CMs are on the wrong side of the contact plane, m
        n = (math.cos(crash.normal_angle_rad), math.sin(crash.normal_angle_rad))
        xa = (crash.a.position_m - crash.collision_place_m) @ n
        xb = (crash.b.position_m - crash.collision_place_m) @ n
        return max(float(xa), 0.0) + max(-float(xb), 0.0)
    return 1.0


@dataclass(frozen=True)
class ReconstructionProblem:
    """Scenario, gene space and evidence: everything a worker needs to score candidates."""

    scenario: Scenario
    space: GeneSpace
    evidence: tuple[RestEvidence, RestEvidence]

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> ReconstructionProblem:
        if scenario.evidence is None:
            raise InputError(
                "evidence", "a reconstruction needs the measured rest positions", scenario.source
            )
        return cls(scenario, GeneSpace.from_scenario(scenario), scenario.evidence)

    def forward(self, vector: Sequence[float]) -> ForwardResult:
        pre, impact = self.space.decode(vector)
        s = self.scenario
        return run_forward(s.vehicles, pre, impact, s.scene, s.simulation)

    def score(self, result: ForwardResult, vector: Sequence[float]) -> float:
        """The fitness (mm) of a candidate's forward result."""
        if not result.feasible or result.motion is None or result.markers_rest_m is None:
            return PENALTY_MM * (1.0 + infeasibility(result.crash))
        return self.score_rest(
            result.markers_rest_m,
            result.motion.time_limit_reached,
            result.crash.energy_dissipated_j,
            vector,
        )

    def score_rest(
        self,
        markers: np.ndarray,
        time_limit_reached: bool,
        dissipated_j: float,
        vector: Sequence[float],
    ) -> float:
        """The paper's fitness of simulated rest markers (mm), with the crush-energy term
        when the scenario has crush evidence; a run still moving at the time limit is
        penalised, its positions are not rest positions."""
        rest = float(np.sqrt(np.sum(marker_errors_mm(markers, self.evidence) ** 2)))
        energy = self.energy_term_mm(dissipated_j, vector)
        fitness = math.hypot(rest, energy) if energy else rest
        return PENALTY_MM + fitness if time_limit_reached else fitness

    def crush_energies_j(self, vector: Sequence[float]) -> tuple[float, float] | None:
        """Each vehicle's CRASH3 crush energy (J) with the candidate's stiffness, or None."""
        crush = self.scenario.crush
        if crush is None:
            return None
        values = self.space.values(vector)
        return tuple(  # type: ignore[return-value]
            crush_energy_j(
                c.depths_m,
                c.width_m,
                values[f"{key}.stiffness_a_npm"],
                values[f"{key}.stiffness_b_npm2"],
            )
            for key, c in zip(VEHICLE_KEYS, crush, strict=True)
        )

    def energy_term_mm(self, dissipated_j: float, vector: Sequence[float]) -> float:
        """weight (mm/kJ) x |impact energy - crush energy of both vehicles| (kJ); 0 without
        crush evidence."""
        energies = self.crush_energies_j(vector)
        if energies is None:
            return 0.0
        mismatch_kj = abs(dissipated_j - sum(energies)) / 1000.0
        return self.scenario.crush_weight_mm_per_kj * mismatch_kj

    def evaluate(self, vector: Sequence[float]) -> float:
        """Fitness of one candidate, mm."""
        return self.score(self.forward(vector), vector)

    def evaluate_each(self, vectors: Sequence[Sequence[float]]) -> list[float]:
        """Fitness of candidates one by one (the one-candidate path)."""
        return [self.evaluate(v) for v in vectors]

    def evaluate_many(self, vectors: Sequence[Sequence[float]]) -> list[float]:
        """Fitness of a chunk of candidates, their motions simulated together in one Pymunk
        space (the unit of work sent to an executor); equal to :meth:`evaluate_each` to
        rounding."""
        s = self.scenario
        decoded = [self.space.decode(v) for v in vectors]
        impacts = [impact for _, impact in decoded]
        crashes = collide_many(s.vehicles, [pre for pre, _ in decoded], impacts)
        physical = [i for i, c in enumerate(crashes) if c.feasible]
        rests = simulate_many(
            [tuple(body_starts(s.vehicles, crashes[i])) for i in physical],  # type: ignore[misc]
            s.scene,
            s.simulation,
            contact_restitution=[impacts[i].restitution for i in physical],
            contact_friction=[impacts[i].secondary_friction for i in physical],
        )
        out = [PENALTY_MM * (1.0 + infeasibility(c)) for c in crashes]
        if not rests:
            return out
        all_markers = rest_markers(
            s.vehicles,
            np.stack([r.rest_position_m for r in rests]),
            np.stack([r.rest_heading_rad for r in rests]),
        )
        for i, rest, markers in zip(physical, rests, all_markers, strict=True):
            out[i] = self.score_rest(
                markers, rest.time_limit_reached, crashes[i].energy_dissipated_j, vectors[i]
            )
        return out
