"""The forward model: pre-impact state -> impact -> motion to rest -> rest positions."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pymrecon.core.frames import local_to_global
from pymrecon.errors import InputError
from pymrecon.model.scenario import (
    GENE_LIMITS,
    STIFFNESS_GENES,
    VEHICLE_KEYS,
    ImpactModel,
    PreImpact,
    RestEvidence,
    Scenario,
    Scene,
    SimulationSettings,
)
from pymrecon.model.vehicle import Vehicle
from pymrecon.motion.pymunk.engine import BodyStart, MotionResult, simulate_motion
from pymrecon.physics.crash import Crash, collide

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class ForwardResult:
    """Outcome of one pre-impact state. ``motion`` is None when the impact is not physical."""

    pre_impact: PreImpact
    crash: Crash
    motion: MotionResult | None
    markers_rest_m: Vec | None  #: (2 vehicles, 2 markers, 2) simulated rest marker positions

    @property
    def feasible(self) -> bool:
        return self.crash.feasible

    def rest_error_mm(self, evidence: tuple[RestEvidence, RestEvidence]) -> Vec:
        """Per vehicle: root of the summed squared marker distances to the evidence, mm."""
        if self.markers_rest_m is None:
            raise ValueError("an infeasible impact has no rest positions")
        return marker_errors_mm(self.markers_rest_m, evidence)

    def fitness_mm(self, evidence: tuple[RestEvidence, RestEvidence]) -> float:
        """The paper's evaluation function: sqrt of the sum of squared distances of the
        four marker points (two per vehicle) to their measured rest positions, mm."""
        return float(np.sqrt(np.sum(self.rest_error_mm(evidence) ** 2)))

    def evidence(self) -> tuple[RestEvidence, RestEvidence]:
        """The simulated rest positions written as evidence (how synthetic cases are built)."""
        if self.markers_rest_m is None:
            raise ValueError("an infeasible impact has no rest positions")
        m = self.markers_rest_m
        return tuple(  # type: ignore[return-value]
            RestEvidence(
                front_m=(float(m[i, 0, 0]), float(m[i, 0, 1])),
                rear_m=(float(m[i, 1, 0]), float(m[i, 1, 1])),
            )
            for i in range(2)
        )


def rest_markers(vehicles: tuple[Vehicle, Vehicle], positions: Vec, headings: Vec) -> Vec:
    """Global positions of both vehicles' marker points (..., 2 vehicles, 2 markers, 2)
    from CM ``positions`` (..., 2, 2) and ``headings`` (..., 2)."""
    positions = np.asarray(positions, dtype=float)
    headings = np.asarray(headings, dtype=float)
    return np.stack(
        [
            local_to_global(v.markers_local(), positions[..., i, None, :], headings[..., i, None])
            for i, v in enumerate(vehicles)
        ],
        axis=-3,
    )


def marker_errors_mm(markers: Vec, evidence: tuple[RestEvidence, RestEvidence]) -> Vec:
    """Per vehicle: root of the summed squared marker distances to the evidence, mm."""
    measured = np.array([e.points() for e in evidence], dtype=float)
    return 1000.0 * np.sqrt(np.sum((markers - measured) ** 2, axis=(1, 2)))


def body_starts(vehicles: tuple[Vehicle, Vehicle], crash: Crash) -> list[BodyStart]:
    """Each vehicle's post-impact state, where its motion to rest begins."""
    return [
        BodyStart(v, c.position_m, c.heading_rad, c.velocity_after_mps, c.yaw_rate_after_radps)
        for v, c in zip(vehicles, crash.vehicles(), strict=True)
    ]


def run_forward(
    vehicles: tuple[Vehicle, Vehicle],
    pre: PreImpact,
    impact: ImpactModel,
    scene: Scene,
    settings: SimulationSettings,
) -> ForwardResult:
    """Impact then motion to rest of one pre-impact state."""
    crash = collide(vehicles, pre, impact)
    if not crash.feasible:
        return ForwardResult(pre, crash, None, None)
    motion = simulate_motion(
        body_starts(vehicles, crash),
        scene,
        settings,
        contact_restitution=impact.restitution,
        contact_friction=impact.secondary_friction,
    )
    markers = rest_markers(vehicles, motion.rest_position_m, motion.rest_heading_rad)
    return ForwardResult(pre, crash, motion, markers)


def simulate(scenario: Scenario, pre_impact: PreImpact | None = None) -> ForwardResult:
    """Run the forward model of a scenario from its pre-impact state (or the one given)."""
    pre = pre_impact or scenario.pre_impact
    if pre is None:
        raise InputError(
            "pre_impact", "the scenario has no pre-impact state to simulate", scenario.source
        )
    return run_forward(scenario.vehicles, pre, scenario.impact, scenario.scene, scenario.simulation)


def fill_crush_stiffness(
    scenario: Scenario, chosen: Mapping[str, float] | None = None, option: str = "--set"
) -> tuple[Scenario, dict[str, dict[str, Any]]]:
    """For one forward run: each crush stiffness the scenario does not give takes the value
    ``chosen`` by gene name ("B.stiffness_b_npm2"), else the most likely value of its search
    bounds, else their middle. Returns the scenario with those values in [crush] and, by
    gene name, each value so chosen, its unit and where it came from ("set" or "assumed",
    and a sentence). A stiffness neither given, chosen nor searched is an InputError."""
    chosen = dict(chosen or {})
    names = [f"{k}.{g}" for k in VEHICLE_KEYS for g in STIFFNESS_GENES]
    for name in chosen:
        if name not in names:
            raise InputError(
                option,
                f"{name}: only a crush stiffness the scenario leaves open can be set "
                f"({', '.join(names)})",
            )
        if scenario.crush is None:
            raise InputError(option, f"{name}: the scenario has no [crush] evidence")
    if scenario.crush is None:
        return scenario, {}
    bounds = scenario.search.bounds if scenario.search else {}
    notes: dict[str, dict[str, Any]] = {}
    crush = list(scenario.crush)
    for i, (key, c) in enumerate(zip(VEHICLE_KEYS, scenario.crush, strict=True)):
        for gene in STIFFNESS_GENES:
            name = f"{key}.{gene}"
            unit = GENE_LIMITS[gene][2]
            given = getattr(c, gene)
            if given is not None:
                if name in chosen:
                    raise InputError(
                        option,
                        f"{name}: [crush.{key}] gives it ({given:.12g} {unit}); --set is for "
                        "values the scenario leaves to the search",
                        scenario.source,
                    )
                continue
            if name in chosen:
                value = chosen[name]
                note = {"value": value, "unit": unit, "source": "set", "how": f"{option} {name}"}
            elif name in bounds:
                b = bounds[name]
                how = (
                    f"the most likely value of its search bounds [{b.low:.12g}, {b.high:.12g}]"
                    if b.likely is not None
                    else f"the middle of its search bounds [{b.low:.12g}, {b.high:.12g}]"
                )
                value = b.likely if b.likely is not None else 0.5 * (b.low + b.high)
                note = {"value": value, "unit": unit, "source": "assumed", "how": how}
            else:
                raise InputError(
                    f"crush.{key}.{gene}",
                    f"is neither given nor searched: give it in [crush.{key}], or "
                    f"{option} {name}=VALUE to simulate with a value",
                    scenario.source,
                )
            try:
                crush[i] = replace(crush[i], **{gene: value})
            except InputError as exc:
                raise InputError(
                    option if name in chosen else f"search.bounds.{name}",
                    f"{name}: {exc.problem}",
                    scenario.source,
                ) from None
            notes[name] = note
    return replace(scenario, crush=(crush[0], crush[1])), notes
