"""The forward model: pre-impact state -> impact -> motion to rest -> rest positions.

A candidate may also bring its own uncertain inputs (:class:`Inputs`: the road's friction
and the vehicles' masses); without them (None) the scenario's scene and vehicles are used
as they are.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pymrecon.core.frames import local_to_global
from pymrecon.core.impact import ImpactStatus
from pymrecon.core.outline import cut_by_plane
from pymrecon.core.tracks import Mark, Pose, TrackResult, TrackSpec
from pymrecon.errors import InputError
from pymrecon.model.evidence import WHEELS
from pymrecon.model.scenario import (
    GENE_LIMITS,
    STIFFNESS_GENES,
    FreeState,
    ImpactModel,
    PreImpact,
    RestEvidence,
    Scenario,
    Scene,
    SimulationSettings,
    check_limits,
    vehicle_in_obstacle,
)
from pymrecon.model.vehicle import Vehicle
from pymrecon.model.wheels import Wheels
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.motion.pymunk.engine import BodyStart, MotionResult, simulate_motion
from pymrecon.physics.crash import Crash, collide, collide_many
from pymrecon.units import deg_to_rad, kmh_to_mps

Vec = NDArray[np.float64]


#: The wheels' inputs of a candidate (pymrecon.model.wheels), each a gene of a vehicle.
WHEEL_INPUTS = ("braking", "steer_deg", "wheels_change_s")


def vehicle_with_mass(vehicle: Vehicle, mass_kg: float) -> Vehicle:
    """``vehicle`` with another mass and the same radius of gyration (its yaw inertia
    scales with the mass; the outline, axles and aerodynamics stay): ``vehicle`` itself
    when the mass is its own."""
    if mass_kg == vehicle.mass_kg:
        return vehicle
    inertia = vehicle.yaw_inertia_kgm2 * (mass_kg / vehicle.mass_kg)
    return replace(vehicle, mass_kg=float(mass_kg), yaw_inertia_kgm2=inertia)


@dataclass(frozen=True)
class Inputs:
    """A candidate's uncertain inputs of the forward model: the tyre-road friction ``mu``
    (the whole road's) and the mass of every vehicle, ``mass_kg`` (kg) in the order of the
    scenario's ``names``. A vehicle of another mass keeps its radius of gyration
    (:func:`vehicle_with_mass`). ``pymrecon.inference.genes.GeneSpace.inputs`` gives them
    for a gene vector; where a function takes ``inputs=None``, the scenario's own are used
    (its scene and vehicles as they are: the usual path)."""

    mu: float
    mass_kg: tuple[float, ...]
    #: each vehicle's braking fraction and steer (deg) of its wheels (pymrecon.model.wheels;
    #: None for a vehicle without wheel states), in the order of ``names``; empty: the
    #: scenario's own.
    braking: tuple[float | None, ...] = ()
    steer_deg: tuple[float | None, ...] = ()
    wheels_change_s: tuple[float | None, ...] = ()  #: when the wheels change (None: never)

    def __post_init__(self) -> None:
        check_limits("mu", self.mu)
        object.__setattr__(self, "mu", float(self.mu))
        if not isinstance(self.mass_kg, (tuple, list)):
            raise InputError("mass_kg", f"must be one mass a vehicle, got {self.mass_kg!r}")
        for m in self.mass_kg:
            check_limits("mass_kg", m)
        object.__setattr__(self, "mass_kg", tuple(float(m) for m in self.mass_kg))
        for name in WHEEL_INPUTS:
            values = getattr(self, name)
            if not isinstance(values, (tuple, list)):
                raise InputError(name, f"must be one value a vehicle, got {values!r}")
            for v in values:
                if v is not None:
                    check_limits(name, v)
            values = tuple(None if v is None else float(v) for v in values)
            # no vehicle with wheel states: none (the scenario's own, which are locked)
            object.__setattr__(self, name, () if all(v is None for v in values) else values)

    @classmethod
    def of(cls, scenario: Scenario) -> Inputs:
        """The scenario's own inputs: its scene's mu, its vehicles' masses and their
        wheels' braking fractions and steer."""
        wheels = [scenario.wheels.get(k) for k in scenario.names]
        return cls(
            scenario.scene.mu,
            tuple(v.mass_kg for v in scenario.vehicles),
            tuple(None if w is None else w.braking for w in wheels),
            tuple(None if w is None else w.steer_deg for w in wheels),
            tuple(None if w is None or w.change_s is None else w.change_s for w in wheels),
        )

    def wheels(self, scenario: Scenario) -> tuple[Wheels | None, ...]:
        """Each vehicle's wheels (None: locked) with these braking fractions and steer, in
        the order of the scenario's ``names``."""
        own = tuple(scenario.wheels.get(k) for k in scenario.names)
        if not (self.braking or self.steer_deg or self.wheels_change_s):
            return own
        none = (None,) * len(own)
        values = zip(
            own,
            self.braking or none,
            self.steer_deg or none,
            self.wheels_change_s or none,
            strict=True,
        )
        return tuple(None if w is None else w.with_genes(b, d, c) for w, b, d, c in values)

    def scene(self, scenario: Scenario) -> Scene:
        """The scenario's scene with this friction (the scene itself when it is its own)."""
        if self.mu == scenario.scene.mu:
            return scenario.scene
        return replace(scenario.scene, mu=self.mu)

    def vehicles(self, scenario: Scenario) -> tuple[Vehicle, ...]:
        """The scenario's vehicles with these masses, in the order of its ``names``."""
        if len(self.mass_kg) != len(scenario.vehicles):
            raise InputError(
                "mass_kg",
                f"gives {len(self.mass_kg)} masses for {len(scenario.vehicles)} vehicles",
            )
        return tuple(
            vehicle_with_mass(v, m) for v, m in zip(scenario.vehicles, self.mass_kg, strict=True)
        )


def candidate_model(
    scenario: Scenario, inputs: Inputs | None
) -> tuple[Scene, tuple[Vehicle, ...], tuple[Vehicle, Vehicle]]:
    """The road, every vehicle (the scenario's order) and the pair of the primary impact
    of a candidate with these inputs (None: the scenario's own)."""
    if inputs is None:
        return scenario.scene, scenario.vehicles, scenario.pair_vehicles
    vehicles = inputs.vehicles(scenario)
    ia, ib = scenario.pair_index
    return inputs.scene(scenario), vehicles, (vehicles[ia], vehicles[ib])


def candidate_wheels(scenario: Scenario, inputs: Inputs | None) -> tuple[Wheels | None, ...]:
    """Each vehicle's wheels of a candidate with these inputs (None: the scenario's own),
    in the scenario's order; None for a vehicle on locked wheels."""
    if inputs is None:
        return tuple(scenario.wheels.get(k) for k in scenario.names)
    return inputs.wheels(scenario)


def candidate_pairs(
    scenario: Scenario, inputs: Sequence[Inputs | None] | None
) -> list[tuple[Vehicle, Vehicle]] | None:
    """Each candidate's pair of the primary impact with its inputs (the
    ``candidate_vehicles`` of :func:`pymrecon.physics.crash.collide_many`), or None when
    every candidate's inputs are the scenario's own (``inputs`` None, or all None)."""
    if inputs is None or all(i is None for i in inputs):
        return None
    return [candidate_model(scenario, i)[2] for i in inputs]


def track_spec(scenario: Scenario, dt_s: float | None = None) -> TrackSpec | None:
    """What the motion must track for the scenario's tyre marks and poses passed
    (pymrecon.core.tracks), in the order of its vehicles, then of each vehicle's marks and
    poses; None when it has none (the motion then tracks nothing: the rest-only path)."""
    extra = scenario.extra_evidence
    if extra is None or not extra.tracked:
        return None
    marks, poses = [], []
    for i, (key, vehicle) in enumerate(zip(scenario.names, scenario.vehicles, strict=True)):
        ev = extra.vehicles.get(key)
        if ev is None:
            continue
        for m in ev.tyre_marks:
            local = (0.0, 0.0) if m.wheel == "CM" else vehicle.wheels_local()[WHEELS.index(m.wheel)]
            marks.append(
                Mark(i, (float(local[0]), float(local[1])), np.array(m.points_m), m.partial)
            )
        for q in ev.poses:
            sigma_m, sigma_deg = q.sigmas
            target = (*q.position_m, deg_to_rad(q.heading_deg))
            poses.append(Pose(i, target, sigma_m, deg_to_rad(sigma_deg)))  # type: ignore[arg-type]
    dt = scenario.simulation.dt_s if dt_s is None else dt_s
    return TrackSpec.of(len(scenario.names), dt, marks, poses)


@dataclass(frozen=True)
class ForwardResult:
    """Outcome of one pre-impact state. ``motion`` is None when the impact is not physical.
    Per-vehicle arrays are in the order of ``names`` (the scenario's vehicles)."""

    pre_impact: PreImpact
    crash: Crash
    motion: MotionResult | None
    markers_rest_m: Vec | None  #: (N vehicles, 2 markers, 2) simulated rest marker positions
    names: tuple[str, ...] = ("A", "B")

    @property
    def tracks(self) -> TrackResult | None:
        """The path against the tyre marks and poses passed (None: none tracked)."""
        return None if self.motion is None else self.motion.tracks

    @property
    def feasible(self) -> bool:
        return self.crash.feasible

    def rest_error_mm(self, evidence: Sequence[RestEvidence]) -> Vec:
        """Per vehicle: root of the summed squared marker distances to the evidence, mm."""
        if self.markers_rest_m is None:
            raise ValueError("an infeasible impact has no rest positions")
        return marker_errors_mm(self.markers_rest_m, evidence)

    def fitness_mm(self, evidence: Sequence[RestEvidence]) -> float:
        """The paper's evaluation function: sqrt of the sum of squared distances of the
        marker points (two per vehicle) to their measured rest positions, mm."""
        return float(np.sqrt(np.sum(self.rest_error_mm(evidence) ** 2)))

    def evidence(self) -> tuple[RestEvidence, ...]:
        """The simulated rest positions written as evidence (how synthetic cases are built),
        in the order of ``names``."""
        if self.markers_rest_m is None:
            raise ValueError("an infeasible impact has no rest positions")
        m = self.markers_rest_m
        return tuple(
            RestEvidence(
                front_m=(float(m[i, 0, 0]), float(m[i, 0, 1])),
                rear_m=(float(m[i, 1, 0]), float(m[i, 1, 1])),
            )
            for i in range(len(m))
        )


def never_parted_warning(a: str, b: str) -> str:
    """The warning of a crash pair whose outlines never parted after the impact
    (MotionResult.never_parted)."""
    return (
        f"{a} and {b} never parted after the primary impact: their crash contact was ignored "
        "to the end, so they came to rest engaged or passed through each other"
    )


def rest_markers(vehicles: Sequence[Vehicle], positions: Vec, headings: Vec) -> Vec:
    """Global positions of the vehicles' marker points (..., N vehicles, 2 markers, 2)
    from CM ``positions`` (..., N, 2) and ``headings`` (..., N)."""
    positions = np.asarray(positions, dtype=float)
    headings = np.asarray(headings, dtype=float)
    return np.stack(
        [
            local_to_global(v.markers_local(), positions[..., i, None, :], headings[..., i, None])
            for i, v in enumerate(vehicles)
        ],
        axis=-3,
    )


def measured_markers(evidence: Sequence[RestEvidence]) -> tuple[Vec, NDArray[np.bool_]]:
    """The measured rest markers (N, 2, 2; NaN where not measured) and which were (N, 2)."""
    nan = (math.nan, math.nan)
    points = np.array([[e.front_m or nan, e.rear_m or nan] for e in evidence], dtype=float).reshape(
        -1, 2, 2
    )
    return points, np.array([e.measured for e in evidence], dtype=bool).reshape(-1, 2)


def marker_errors_mm(markers: Vec, evidence: Sequence[RestEvidence]) -> Vec:
    """Per vehicle: root of the summed squared distances of its measured markers to the
    evidence, mm (0 for a vehicle of no measured marker)."""
    measured, mask = measured_markers(evidence)
    d2 = np.where(mask, np.sum((markers - measured) ** 2, axis=-1), 0.0)
    return 1000.0 * np.sqrt(np.sum(d2, axis=-1))


#: How far (m) beyond the contact plane each crushed outline reaches: the two overlap by 1
#: mm (one of them a face on the plane) or 2 mm, 10 to 20 times Pymunk's collision slop, so
#: their contact is certain from the first step. Exactly touching, whether Chipmunk found
#: it would turn on the rounding of a zero distance, and one way or the other a rest
#: position would move by up to metres for a change of 1e-9 in the genes.
CRUSHED_OVERLAP_M = 0.001


def crushed_outlines(
    vehicles: tuple[Vehicle, Vehicle], crash: Crash
) -> tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]]:
    """Each vehicle's outline after the crush (local vertices): its rectangle cut by the
    contact plane through the collision place, A keeping what lies behind the plane and B
    what lies before it (the normal points from A into B), each and
    :data:`CRUSHED_OVERLAP_M` beyond it, so the two just overlap. With the contact plane a
    vehicle's face (the default), that vehicle keeps its outline and the other loses all
    of its own beyond the plane: the overlap at impact, and in an oblique impact a corner
    beside the other vehicle too (the plane is unbounded)."""
    n = np.array([math.cos(crash.normal_angle_rad), math.sin(crash.normal_angle_rad)])
    place = np.asarray(crash.collision_place_m, dtype=float)
    out = []
    for v, c, sign in zip(vehicles, crash.vehicles(), (1.0, -1.0), strict=True):
        local = cut_by_plane(
            v.outline_local(),
            c.position_m,
            c.heading_rad,
            place + sign * CRUSHED_OVERLAP_M * n,
            sign * n,
        )
        out.append(tuple((float(x), float(y)) for x, y in local))
    return out[0], out[1]


def body_starts(
    vehicles: tuple[Vehicle, Vehicle],
    crash: Crash,
    wheels: tuple[Wheels | None, Wheels | None] = (None, None),
    crushed: bool = False,
) -> list[BodyStart]:
    """The two vehicles of the primary impact just after it, where their motion begins
    (on these wheels, None: locked; with ``crushed``, their :func:`crushed_outlines`)."""
    outlines = crushed_outlines(vehicles, crash) if crushed else (None, None)
    return [
        BodyStart(
            v, c.position_m, c.heading_rad, c.velocity_after_mps, c.yaw_rate_after_radps, w, o
        )
        for v, c, w, o in zip(vehicles, crash.vehicles(), wheels, outlines, strict=True)
    ]


def free_start(vehicle: Vehicle, state: FreeState, wheels: Wheels | None = None) -> BodyStart:
    """A vehicle outside the primary impact at its pre-impact state (on these wheels)."""
    heading = deg_to_rad(state.heading_deg)
    direction = deg_to_rad(state.heading_deg + state.sideslip_deg)
    speed = kmh_to_mps(state.speed_kmh)
    return BodyStart(
        vehicle,
        np.array(state.position_m, dtype=float),
        heading,
        np.array([speed * math.cos(direction), speed * math.sin(direction)]),
        deg_to_rad(state.yaw_rate_degps),
        wheels,
    )


def all_starts(
    scenario: Scenario,
    crash: Crash,
    pre: PreImpact,
    vehicles: Sequence[Vehicle] | None = None,
    wheels: Sequence[Wheels | None] | None = None,
) -> list[BodyStart]:
    """Every vehicle's start of the motion, in the scenario's order: the pair just after
    the primary impact, the others at their own pre-impact states. ``vehicles`` and
    ``wheels`` (in the scenario's order; default the scenario's) are the candidate's
    (masses, braking and steer: :class:`Inputs`)."""
    vehicles = scenario.vehicles if vehicles is None else tuple(vehicles)
    wheels = candidate_wheels(scenario, None) if wheels is None else tuple(wheels)
    starts: list[BodyStart | None] = [None] * len(scenario.names)
    ia, ib = scenario.pair_index
    starts[ia], starts[ib] = body_starts(
        (vehicles[ia], vehicles[ib]),
        crash,
        (wheels[ia], wheels[ib]),
        scenario.simulation.crushed_outlines,
    )
    for name, state in pre.others.items():
        i = scenario.names.index(name)
        starts[i] = free_start(vehicles[i], state, wheels[i])
    if any(s is None for s in starts):
        missing = [n for n, s in zip(scenario.names, starts, strict=True) if s is None]
        raise InputError(f"pre_impact.{missing[0]}", "has no state: every vehicle needs one")
    return starts  # type: ignore[return-value]


def clear_of_obstacles(scenario: Scenario, crash: Crash, pre: PreImpact) -> Crash:
    """The crash, or, when a vehicle's outline overlaps a fixed obstacle of the scene at the
    impact (the pair where the impact places them, the others at their own states), the
    same crash marked not physical (ImpactStatus.OBSTACLE): no vehicle starts inside a
    wall."""
    obstacles = scenario.scene.obstacles
    if not obstacles or not crash.feasible:
        return crash
    at_impact = ((c.position_m, c.heading_rad) for c in crash.vehicles())
    poses = dict(zip(scenario.pair, at_impact, strict=True))
    for key, free in pre.others.items():
        poses[key] = (free.position_m, deg_to_rad(free.heading_deg))
    if vehicle_in_obstacle(scenario, poses) is not None:
        return replace(crash, status=ImpactStatus.OBSTACLE)
    return crash


def held_pairs(scenario: Scenario) -> tuple[tuple[int, int], ...]:
    """The crash pair whose contact the motion ignores until it parts: the primary impact's
    (none with crushed outlines, which touch without overlap)."""
    return () if scenario.simulation.crushed_outlines else (scenario.pair_index,)


def run_forward(
    scenario: Scenario,
    pre: PreImpact,
    impact: ImpactModel | None = None,
    settings: SimulationSettings | None = None,
    inputs: Inputs | None = None,
    tracks: TrackSpec | bool | None = True,
) -> ForwardResult:
    """Impact then motion to rest of one pre-impact state of the scenario's vehicles (with
    these impact coefficients, simulation settings and inputs, friction and masses, default
    the scenario's). ``tracks``: what to track of the path (True: the scenario's marks and
    poses, :func:`track_spec`; None or False: nothing)."""
    impact = impact or scenario.impact
    settings = settings or scenario.simulation
    if tracks is True:
        tracks = track_spec(scenario, settings.dt_s)
    scene, vehicles, pair = candidate_model(scenario, inputs)
    crash = clear_of_obstacles(scenario, collide(pair, pre, impact), pre)
    if not crash.feasible:
        return ForwardResult(pre, crash, None, None, scenario.names)
    motion = simulate_motion(
        all_starts(scenario, crash, pre, vehicles, candidate_wheels(scenario, inputs)),
        scene,
        settings,
        held_pairs=held_pairs(scenario),
        contact_restitution=impact.restitution,
        contact_friction=impact.secondary_friction,
        tracks=tracks if isinstance(tracks, TrackSpec) else None,
        exact_contacts=scenario.simulation.crushed_outlines,
    )
    markers = rest_markers(scenario.vehicles, motion.rest_position_m, motion.rest_heading_rad)
    return ForwardResult(pre, crash, motion, markers, scenario.names)


@dataclass(frozen=True)
class CandidateRest:
    """Where a candidate's vehicles came to rest (batched path): ``markers_m`` (N, 2, 2) in
    the scenario's order, None (and ``time_limit_reached`` False) when its impact is not
    physical."""

    crash: Crash
    markers_m: Vec | None
    time_limit_reached: bool
    tracks: TrackResult | None = None  #: the path against the marks and poses passed


def run_many(
    scenario: Scenario,
    pres: Sequence[PreImpact],
    impacts: Sequence[ImpactModel],
    inputs: Sequence[Inputs | None] | None = None,
    tracks: TrackSpec | bool | None = True,
) -> list[CandidateRest]:
    """:func:`run_forward` of many candidates, their motions simulated together in one
    Pymunk space: rest markers equal to run_forward's, and each candidate's the same
    whatever else is in the call. ``inputs``: one :class:`Inputs` (or None: the
    scenario's own) a candidate; None: the scenario's own for all. ``tracks`` as in
    :func:`run_forward`."""
    if tracks is True:
        tracks = track_spec(scenario)
    if inputs is not None and len(inputs) != len(pres):
        raise ValueError(f"{len(inputs)} inputs for {len(pres)} candidates")
    if inputs is None or all(i is None for i in inputs):  # the usual path
        crashes = collide_many(scenario.pair_vehicles, pres, impacts)
        crashes = [clear_of_obstacles(scenario, c, p) for c, p in zip(crashes, pres, strict=True)]
        physical = [i for i, c in enumerate(crashes) if c.feasible]
        scenes: Scene | list[Scene] = scenario.scene
        starts = [all_starts(scenario, crashes[i], pres[i]) for i in physical]
    else:
        models = [candidate_model(scenario, i) for i in inputs]
        pairs = [m[2] for m in models]
        crashes = collide_many(scenario.pair_vehicles, pres, impacts, candidate_vehicles=pairs)
        crashes = [clear_of_obstacles(scenario, c, p) for c, p in zip(crashes, pres, strict=True)]
        physical = [i for i, c in enumerate(crashes) if c.feasible]
        scenes = [models[i][0] for i in physical]  # still one space: see simulate_many
        starts = [
            all_starts(
                scenario, crashes[i], pres[i], models[i][1], candidate_wheels(scenario, inputs[i])
            )
            for i in physical
        ]
    rests = simulate_many(
        starts,
        scenes,
        scenario.simulation,
        held_pairs=held_pairs(scenario),
        contact_restitution=[impacts[i].restitution for i in physical],
        contact_friction=[impacts[i].secondary_friction for i in physical],
        tracks=tracks if isinstance(tracks, TrackSpec) else None,
        exact_contacts=scenario.simulation.crushed_outlines,
    )
    out = [CandidateRest(c, None, False) for c in crashes]
    if not rests:
        return out
    markers = rest_markers(
        scenario.vehicles,
        np.stack([r.rest_position_m for r in rests]),
        np.stack([r.rest_heading_rad for r in rests]),
    )
    for i, rest, m in zip(physical, rests, markers, strict=True):
        out[i] = CandidateRest(crashes[i], m, rest.time_limit_reached, rest.tracks)
    return out


def simulate(scenario: Scenario, pre_impact: PreImpact | None = None) -> ForwardResult:
    """Run the forward model of a scenario from its pre-impact state (or the one given)."""
    pre = pre_impact or scenario.pre_impact
    if pre is None:
        raise InputError(
            "pre_impact", "the scenario has no pre-impact state to simulate", scenario.source
        )
    return run_forward(scenario, pre)


def fill_crush_stiffness(
    scenario: Scenario, chosen: Mapping[str, float] | None = None, option: str = "--set"
) -> tuple[Scenario, dict[str, dict[str, Any]]]:
    """For one forward run: each crush stiffness the scenario does not give takes the value
    ``chosen`` by gene name ("B.stiffness_b_npm2"), else the most likely value of its search
    bounds, else their middle. Returns the scenario with those values in [crush] and, by
    gene name, each value so chosen, its unit and where it came from ("set" or "assumed",
    and a sentence). A stiffness neither given, chosen nor searched is an InputError."""
    chosen = dict(chosen or {})
    names = [f"{k}.{g}" for k in scenario.pair for g in STIFFNESS_GENES]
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
    for i, (key, c) in enumerate(zip(scenario.pair, scenario.crush, strict=True)):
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
