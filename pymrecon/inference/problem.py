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
from functools import cached_property

import numpy as np

from pymrecon.core.impact import ImpactStatus
from pymrecon.errors import InputError
from pymrecon.forward import (
    ForwardResult,
    body_starts,
    marker_errors_mm,
    rest_markers,
    run_forward,
)
from pymrecon.inference.genes import GeneSpace
from pymrecon.inference.placement import Placement
from pymrecon.model.scenario import RestEvidence, Scenario
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.physics.crash import Crash, collide_many
from pymrecon.physics.severity import VehicleCrush, crush_of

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

    @cached_property
    def placement(self) -> Placement:
        return Placement.of(self.space, self.evidence)

    def forward(self, vector: Sequence[float]) -> ForwardResult:
        pre, impact = self.space.decode(vector)
        s = self.scenario
        return run_forward(s.vehicles, pre, impact, s.scene, s.simulation)

    def score(self, result: ForwardResult, vector: Sequence[float]) -> float:
        """The fitness (mm) of a candidate's forward result."""
        if not result.feasible or result.motion is None or result.markers_rest_m is None:
            return PENALTY_MM * (1.0 + infeasibility(result.crash))
        return self.score_rest(
            result.markers_rest_m, result.motion.time_limit_reached, result.crash, vector
        )

    def score_rest(
        self,
        markers: np.ndarray,
        time_limit_reached: bool,
        crash: Crash,
        vector: Sequence[float],
    ) -> float:
        """The paper's fitness of simulated rest markers (mm), with the crush-energy term
        when the scenario has crush evidence; a run still moving at the time limit is
        penalised, its positions are not rest positions."""
        rest = float(np.sqrt(np.sum(marker_errors_mm(markers, self.evidence) ** 2)))
        energy = self.energy_term_mm(crash, vector)
        fitness = math.hypot(rest, energy) if energy else rest
        return PENALTY_MM + fitness if time_limit_reached else fitness

    def crush(
        self, vector: Sequence[float], crash: Crash | None = None
    ) -> tuple[VehicleCrush, VehicleCrush] | None:
        """Both vehicles' crush energy and force with the candidate's stiffness (and the
        direction correction of ``crash``), or None without crush evidence."""
        if self.scenario.crush is None:
            return None
        return crush_of(self.scenario.crush, crash, self.space.values(vector))

    def energy_term_mm(self, crash: Crash, vector: Sequence[float]) -> float:
        """The crush evidence in mm: the hypotenuse of weight (mm/kJ) x |impact energy -
        crush energy of both vehicles| (kJ) and force weight (mm/kN) x |difference of the
        two peak crush forces| (kN); 0 without crush evidence."""
        both = self.crush(vector, crash)
        if both is None:
            return 0.0
        s = self.scenario
        mismatch_j = crash.energy_dissipated_j - sum(v.energy_j for v in both)
        energy_mm = s.crush_weight_mm_per_kj * abs(mismatch_j) / 1000.0
        if not s.crush_force_weight_mm_per_kn:
            return energy_mm
        force_kn = abs(both[0].peak_force_n - both[1].peak_force_n) / 1000.0
        return math.hypot(energy_mm, s.crush_force_weight_mm_per_kn * force_kn)

    def feasible_many(self, vectors: Sequence[Sequence[float]]) -> list[bool]:
        """Whether each candidate's impact is physical (analytic, all at once: nothing is
        simulated)."""
        decoded = [self.space.decode(v) for v in vectors]
        crashes = collide_many(
            self.scenario.vehicles, [pre for pre, _ in decoded], [imp for _, imp in decoded]
        )
        return [c.feasible for c in crashes]

    def feasible(self, vector: Sequence[float]) -> bool:
        """Whether one candidate's impact is physical."""
        return self.feasible_many([vector])[0]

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
        return [fitness for fitness, _ in self._scored_many(vectors, placed=False)]

    def evaluate_placed_many(
        self, vectors: Sequence[Sequence[float]]
    ) -> list[tuple[float, list[float]]]:
        """Like :meth:`evaluate_many`, each candidate first moved to the collision place
        and common heading turn, within the bounds, whose rest positions fit the evidence
        best (see :mod:`pymrecon.inference.placement`; no further simulation). Returns the
        fitness and the moved gene vector of each candidate."""
        return self._scored_many(vectors, placed=True)

    def _scored_many(
        self, vectors: Sequence[Sequence[float]], placed: bool
    ) -> list[tuple[float, list[float]]]:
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
        out = [
            (PENALTY_MM * (1.0 + infeasibility(c)), list(v))
            for c, v in zip(crashes, vectors, strict=True)
        ]
        if not rests:
            return out
        all_markers = rest_markers(
            s.vehicles,
            np.stack([r.rest_position_m for r in rests]),
            np.stack([r.rest_heading_rad for r in rests]),
        )
        moved = [list(vectors[i]) for i in physical]
        if placed:
            all_markers, moved = self.placement.place(all_markers, moved)
        for i, rest, markers, vector in zip(physical, rests, all_markers, moved, strict=True):
            fitness = self.score_rest(markers, rest.time_limit_reached, crashes[i], vector)
            out[i] = (fitness, vector)
        return out
