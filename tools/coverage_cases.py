"""Varied synthetic reconstruction cases with a known truth and noisy evidence.

    python tools/coverage_cases.py [--cases 8] [--seed 1] [--sigma 0.05]

``make_cases(n, seed, sigma_m)`` draws ``n`` two-vehicle cases, cycling through
:data:`KINDS` (T-bone, oblique, offset head-on, rear-end, sideswipe, SUV vs city car,
parking-lot, fast into near-stationary), each with realistic vehicles of their own, a scene
friction, a fixed known restitution and impulse ratio, the true pre-impact state, the
analyst's search bounds (the truth inside them, but not at their centre) and the truth's
simulated rest positions with Gaussian noise of ``sigma_m`` on every coordinate of every
marker point. Case ``i`` of a seed depends only on (seed, i): ``make_cases(10, s)`` is the
first ten of ``make_cases(40, s)``.

A draw is kept only when it is physical: the impact is feasible, both vehicles come to rest
well before the time limit, their crash outlines part and their rest outlines do not
overlap, and each vehicle travels at least :data:`MIN_TRAVEL_M` after the impact (so its
rest position says something about the speeds). Otherwise it is drawn again.

Run as a script it prints the cases drawn (kind, truth speeds, speed bounds).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from pymrecon.errors import InputError
from pymrecon.forward import run_forward
from pymrecon.inference.genes import GeneSpace
from pymrecon.model.scenario import (
    Bound,
    ImpactModel,
    PreImpact,
    RestEvidence,
    Scenario,
    Scene,
    SearchSpace,
    SimulationSettings,
    VehicleState,
    rest_overlap_m,
)
from pymrecon.model.vehicle import Vehicle
from pymrecon.physics.crash import collide

#: The case kinds, in the order they are cycled through (case i is KINDS[i % len(KINDS)]).
KINDS = (
    "T-bone",
    "oblique",
    "offset head-on",
    "rear-end",
    "sideswipe",
    "SUV vs city car",
    "parking-lot",
    "fast into near-stationary",
)
#: Each vehicle's centre of mass travels at least this far from the impact to rest (m).
MIN_TRAVEL_M = 1.0
#: Both vehicles are at rest before this fraction of the time limit.
REST_BEFORE_FRACTION = 0.5
#: |impulse ratio| at most this (vehicle-to-vehicle friction), and at most LAMBDA_FRACTION
#: of the critical ratio lambda0 at the truth, so the truth is not on the edge of what is
#: physical.
LAMBDA_MAX = 0.5
LAMBDA_FRACTION = (0.05, 0.6)
#: Draws of one case before giving up (a kind that never yields a valid case is a bug).
MAX_DRAWS = 500
#: Scene friction (locked tyres on a dry to a wet road).
MU_RANGE = (0.4, 0.9)
#: The mass ratio of an "SUV vs city car" case.
SUV_MASS_RATIO = (1.7, 2.4)
SIMULATION = SimulationSettings(dt_s=0.002, time_limit_s=30.0, frame_rate_hz=30.0)

#: Vehicle classes: mass (kg), length (m), width (m), frontal area (m^2), each a range; a
#: vehicle's size within its class is one draw, so mass, length and width go together.
CLASSES: dict[str, dict[str, tuple[float, float]]] = {
    "city car": {"mass": (800, 1100), "length": (3.5, 3.9), "width": (1.60, 1.70),
                 "area": (1.9, 2.1)},
    "compact": {"mass": (1100, 1350), "length": (3.9, 4.35), "width": (1.70, 1.80),
                "area": (2.0, 2.2)},
    "mid-size": {"mass": (1300, 1650), "length": (4.4, 4.8), "width": (1.75, 1.85),
                 "area": (2.1, 2.3)},
    "large saloon": {"mass": (1550, 1900), "length": (4.75, 5.05), "width": (1.80, 1.90),
                     "area": (2.2, 2.4)},
    "SUV": {"mass": (1850, 2500), "length": (4.5, 5.2), "width": (1.85, 2.0),
            "area": (2.6, 3.0)},
}  # fmt: skip
CARS = tuple(CLASSES)


@dataclass(frozen=True)
class Case:
    """One synthetic reconstruction case.

    ``scenario``: vehicles A and B, scene, impact (e and lambda fixed), ``pre_impact`` (the
    truth), ``search`` (the bounds) and ``evidence`` (the noisy rest positions).
    ``truth``: gene name ("A.speed_kmh", "B.part_m", "collision_x_m", ...) to its true
    value, for every searched gene, in the gene space's order.
    ``noise_free_evidence``: the truth's simulated rest positions (A, B).
    ``draws``: how many draws it took (1: the first was valid).
    ``evidence`` (the scenario's) and :meth:`noise_m` give the noisy evidence and its noise.
    """

    index: int
    kind: str
    scenario: Scenario
    truth: dict[str, float]
    noise_free_evidence: tuple[RestEvidence, RestEvidence]
    sigma_m: float
    seed: int
    draws: int = 1
    #: The draw's variant (``"variant"``: "rear-end", "corner to side", ...), each
    #: vehicle's post-impact travel (m) and stop time (s), secondary impacts, lambda0.
    info: dict[str, object] = field(default_factory=dict)

    @property
    def evidence(self) -> tuple[RestEvidence, ...]:
        assert self.scenario.evidence is not None
        return self.scenario.evidence

    def noise_m(self) -> np.ndarray:
        """The noise added, (2 vehicles, 2 markers, 2 coordinates), m."""
        noisy = np.array([e.points() for e in self.evidence])
        clean = np.array([e.points() for e in self.noise_free_evidence])
        return noisy - clean


@dataclass(frozen=True)
class Draw:
    """One kind's draw of the geometry and motion (headings relative to A's, degrees)."""

    classes: tuple[str, str]
    relative_heading_deg: float  #: B's heading minus A's
    faces: tuple[str, str]
    offsets: tuple[float, float]  #: as fractions of each face's half length
    speeds_kmh: tuple[float, float]
    restitution: float
    b_speed_from_zero: bool = False  #: B's speed bounds start at 0 (a near-stationary B)
    variant: str = ""


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _sign(rng: np.random.Generator) -> float:
    return 1.0 if rng.uniform() < 0.5 else -1.0


def _car(rng: np.random.Generator) -> str:
    return str(rng.choice(CARS))


def _side_of_b(relative_heading_deg: float) -> str:
    """The side of B that A's front meets when B is turned by this from A's heading: the
    left side when B heads to A's left (0 to 180 degrees), else the right."""
    return "left" if math.sin(math.radians(relative_heading_deg)) > 0 else "right"


def _into_side(
    rng: np.random.Generator, classes: tuple[str, str], angle: tuple[float, float],
    speeds: tuple[tuple[float, float], tuple[float, float]], e: tuple[float, float],
    **extra: object,
) -> Draw:  # fmt: skip
    """A's front into B's side, B turned by ``angle`` (deg, either way) from A's heading."""
    delta = _sign(rng) * _u(rng, *angle)
    return Draw(
        classes=classes,
        relative_heading_deg=delta,
        faces=("front", _side_of_b(delta)),
        offsets=(_u(rng, -0.7, 0.7), _u(rng, -0.6, 0.6)),
        speeds_kmh=(_u(rng, *speeds[0]), _u(rng, *speeds[1])),
        restitution=_u(rng, *e),
        **extra,  # type: ignore[arg-type]
    )


def _rear_end(
    rng: np.random.Generator, classes: tuple[str, str], speed_a: tuple[float, float],
    speed_b: Callable[[float], float], e: tuple[float, float], **extra: object,
) -> Draw:  # fmt: skip
    """A's front into B's rear, nearly the same heading, B slower."""
    va = _u(rng, *speed_a)
    return Draw(
        classes=classes,
        relative_heading_deg=_u(rng, -8.0, 8.0),
        faces=("front", "rear"),
        offsets=(_u(rng, -0.6, 0.6), _u(rng, -0.6, 0.6)),
        speeds_kmh=(va, speed_b(va)),
        restitution=_u(rng, *e),
        **extra,  # type: ignore[arg-type]
    )


def draw_t_bone(rng: np.random.Generator) -> Draw:
    """Front of A into the side of B at 80 to 100 degrees."""
    return _into_side(rng, (_car(rng), _car(rng)), (80, 100), ((30, 70), (15, 50)), (0.05, 0.2))


def draw_oblique(rng: np.random.Generator) -> Draw:
    """Front of A into the side of B at 30 to 70 degrees."""
    return _into_side(rng, (_car(rng), _car(rng)), (30, 70), ((35, 80), (20, 60)), (0.05, 0.2))


def draw_offset_head_on(rng: np.random.Generator) -> Draw:
    """Front to front, headings 170 to 190 degrees apart, both struck on the same side (the
    drivers' sides) 20 to 80 % of the half width off the middle."""
    side = _sign(rng)
    return Draw(
        classes=(_car(rng), _car(rng)),
        relative_heading_deg=180.0 + _u(rng, -10.0, 10.0),
        faces=("front", "front"),
        offsets=(side * _u(rng, 0.2, 0.8), side * _u(rng, 0.2, 0.8)),
        speeds_kmh=(_u(rng, 30, 70), _u(rng, 25, 65)),
        restitution=_u(rng, 0.05, 0.15),
    )


def draw_rear_end(rng: np.random.Generator) -> Draw:
    """Front of A into the rear of B, headings within 8 degrees, B at 10 to 60 % of A's
    speed."""
    return _rear_end(
        rng, (_car(rng), _car(rng)), (40, 90), lambda va: va * _u(rng, 0.1, 0.6), (0.1, 0.3)
    )


def draw_sideswipe(rng: np.random.Generator) -> Draw:
    """Small angle, same direction: side to side (5 to 15 degrees, B steering into A), or
    A's front corner into B's side (10 to 25 degrees)."""
    side = _sign(rng)  # +1: B on A's right, B's left side struck
    classes = (_car(rng), _car(rng))
    speeds = (_u(rng, 45, 90), _u(rng, 30, 80))
    e = _u(rng, 0.05, 0.15)
    if rng.uniform() < 0.5:
        delta = side * _u(rng, 5.0, 15.0)
        faces = ("right", "left") if side > 0 else ("left", "right")
        return Draw(
            classes, delta, faces, (_u(rng, -0.6, 0.6), _u(rng, -0.6, 0.6)), speeds, e,
            variant="side to side",
        )  # fmt: skip
    delta = side * _u(rng, 10.0, 25.0)
    return Draw(
        classes, delta, ("front", _side_of_b(delta)),
        (-side * _u(rng, 0.6, 0.95), _u(rng, -0.6, 0.6)), speeds, e, variant="corner to side",
    )  # fmt: skip


def draw_suv_vs_city_car(rng: np.random.Generator) -> Draw:
    """An SUV and a city car (mass ratio about 2), either striking the other's side at 45 to
    95 degrees."""
    classes = ("SUV", "city car") if rng.uniform() < 0.5 else ("city car", "SUV")
    return _into_side(
        rng, classes, (45, 95), ((30, 70), (15, 50)), (0.05, 0.2), variant=f"{classes[0]} strikes"
    )


def draw_parking_lot(rng: np.random.Generator) -> Draw:
    """Low speeds (5 to 20 km/h): into the side at 45 to 135 degrees (A 12 to 20, B 5 to
    15 km/h), or a rear-end (A 14 to 20, B 5 km/h to half A's speed)."""
    classes = (_car(rng), _car(rng))
    if rng.uniform() < 0.6:
        return _into_side(
            rng, classes, (45, 135), ((12, 20), (5, 15)), (0.15, 0.3), variant="into side"
        )
    return _rear_end(
        rng, classes, (14, 20), lambda va: _u(rng, 5.0, 0.5 * va), (0.15, 0.3),
        variant="rear-end",
    )  # fmt: skip


def draw_fast_into_near_stationary(rng: np.random.Generator) -> Draw:
    """A at 80 to 110 km/h into a B at 0 to 10 km/h (its speed bounds from 0): into the side
    at 60 to 120 degrees, or into the rear."""
    classes = (_car(rng), _car(rng))
    if rng.uniform() < 0.6:
        return _into_side(
            rng, classes, (60, 120), ((80, 110), (0, 10)), (0.05, 0.15),
            b_speed_from_zero=True, variant="into side",
        )  # fmt: skip
    return _rear_end(
        rng, classes, (80, 110), lambda va: _u(rng, 0.0, 10.0), (0.05, 0.15),
        b_speed_from_zero=True, variant="rear-end",
    )  # fmt: skip


DRAWS: dict[str, Callable[[np.random.Generator], Draw]] = {
    "T-bone": draw_t_bone,
    "oblique": draw_oblique,
    "offset head-on": draw_offset_head_on,
    "rear-end": draw_rear_end,
    "sideswipe": draw_sideswipe,
    "SUV vs city car": draw_suv_vs_city_car,
    "parking-lot": draw_parking_lot,
    "fast into near-stationary": draw_fast_into_near_stationary,
}
assert tuple(DRAWS) == KINDS


def make_vehicle(rng: np.random.Generator, cls: str, name: str) -> Vehicle:
    """A vehicle of a class: its size one draw within the class, the rest in proportion."""
    c = CLASSES[cls]
    size = _u(rng, 0.0, 1.0)

    def within(key: str, jitter: float) -> float:
        lo, hi = c[key]
        t = min(max(size + float(rng.normal(0.0, jitter)), 0.0), 1.0)
        return lo + t * (hi - lo)

    length = within("length", 0.0)
    width = within("width", 0.2)
    wheelbase = length * _u(rng, 0.59, 0.65)
    front_overhang = (length - wheelbase) * _u(rng, 0.52, 0.62)
    to_front_axle = wheelbase * _u(rng, 0.38, 0.46)  # front-heavy
    front_track = width - _u(rng, 0.22, 0.32)
    return Vehicle.from_radius_of_gyration(
        length * _u(rng, 0.27, 0.30),
        name=f"{name} ({cls})",
        mass_kg=round(within("mass", 0.15), 0),
        length_m=round(length, 3),
        width_m=round(width, 3),
        cm_to_front_axle_m=round(to_front_axle, 3),
        cm_to_rear_axle_m=round(wheelbase - to_front_axle, 3),
        front_track_m=round(front_track, 3),
        rear_track_m=round(front_track - _u(rng, 0.0, 0.03), 3),
        front_overhang_m=round(front_overhang, 3),
        frontal_area_m2=round(within("area", 0.1), 2),
    )


def _interval(
    rng: np.random.Generator, truth: float, width: float, floor: float | None = None
) -> Bound:
    """An interval of ``width`` holding ``truth`` at a random place (15 to 85 % of the way
    up), moved up to start at ``floor`` where it would reach below it."""
    low = truth - _u(rng, 0.15, 0.85) * width
    if floor is not None and low < floor:
        low = floor
    return Bound(low, low + width)


def speed_bound(rng: np.random.Generator, truth: float, from_zero: bool = False) -> Bound:
    """An analyst's speed bounds: the width of truth +-40 % (at least 8 km/h), not below 0;
    from 0 for a near-stationary vehicle (to the truth plus 8 to 15 km/h, at least 1.4 times
    the truth)."""
    if from_zero:
        return Bound(0.0, max(1.4 * truth, truth + _u(rng, 8.0, 15.0)))
    return _interval(rng, truth, max(0.8 * truth, 8.0), floor=0.0)


def part_bound(rng: np.random.Generator, vehicle: Vehicle, face: str, offset: float) -> Bound:
    """The collided part's bounds: its face, an offset range around the truth (0.5 to 0.9 m
    on the front and rear, 0.8 to 1.6 m on a side) within the face, as perimeter
    coordinates."""
    half = vehicle.face_half_length_m(face)
    width = _u(rng, 0.5, 0.9) if face in ("front", "rear") else _u(rng, 0.8, 1.6)
    b = _interval(rng, offset, width)
    low, high = max(b.low, -half), min(b.high, half)
    lo, hi, _ = vehicle.part_range(face, low, high, None)
    return Bound(lo, hi)


def _wrap_deg(angle: float) -> float:
    """An angle in (-180, 180]."""
    a = math.fmod(angle, 360.0)
    if a <= -180.0:
        a += 360.0
    elif a > 180.0:
        a -= 360.0
    return a


def with_sigma(evidence: RestEvidence, sigma_m: float) -> RestEvidence:
    """The evidence with its measurement uncertainty set to ``sigma_m``, where RestEvidence
    has one (and sigma_m > 0)."""
    names = {f.name for f in dataclasses.fields(RestEvidence)}
    if sigma_m <= 0 or not {"front_sigma_m", "rear_sigma_m"} <= names:
        return evidence
    return replace(evidence, front_sigma_m=sigma_m, rear_sigma_m=sigma_m)


def noisy_evidence(evidence: RestEvidence, noise_m: np.ndarray, sigma_m: float) -> RestEvidence:
    """The evidence moved by ``noise_m`` (2 markers, 2 coordinates), its uncertainty
    ``sigma_m``."""
    front = np.add(evidence.front_m, noise_m[0])
    rear = np.add(evidence.rear_m, noise_m[1])
    moved = RestEvidence(front_m=(float(front[0]), float(front[1])),
                         rear_m=(float(rear[0]), float(rear[1])))  # fmt: skip
    return with_sigma(moved, sigma_m)


class Rejected(Exception):
    """A draw that does not make a valid case (the reason is the message)."""


def build_case(
    rng: np.random.Generator, kind: str, index: int, seed: int
) -> tuple[Scenario, tuple[RestEvidence, RestEvidence], dict[str, object]]:
    """One draw of a case of ``kind``: the scenario without evidence noise (its evidence is
    the truth's simulated rest positions) and those rest positions. Raises Rejected."""
    d = DRAWS[kind](rng)
    try:
        a = make_vehicle(rng, d.classes[0], "A")
        b = make_vehicle(rng, d.classes[1], "B")
    except InputError as exc:  # a class draw out of Vehicle's limits: a bug of CLASSES
        raise Rejected(f"vehicle: {exc}") from exc
    ratio = max(a.mass_kg, b.mass_kg) / min(a.mass_kg, b.mass_kg)
    if kind == "SUV vs city car" and not SUV_MASS_RATIO[0] <= ratio <= SUV_MASS_RATIO[1]:
        raise Rejected(f"mass ratio {ratio:.2f} outside {SUV_MASS_RATIO}")
    heading_a = _u(rng, -180.0, 180.0)
    heading_b = _wrap_deg(heading_a + d.relative_heading_deg)
    offsets = [
        f * v.face_half_length_m(face)
        for f, v, face in zip(d.offsets, (a, b), d.faces, strict=True)
    ]
    place = (_u(rng, -20.0, 20.0), _u(rng, -20.0, 20.0))
    pre = PreImpact(
        collision_place_m=place,
        a=VehicleState(d.speeds_kmh[0], heading_a, a.part_from_face(d.faces[0], offsets[0])),
        b=VehicleState(d.speeds_kmh[1], heading_b, b.part_from_face(d.faces[1], offsets[1])),
    )
    # lambda: a fraction of the critical ratio at the truth, with its sign, at most LAMBDA_MAX
    impact = ImpactModel(restitution=round(d.restitution, 3), impulse_ratio=0.0, contact_normal="B")
    crash = collide((a, b), pre, impact)
    if not crash.feasible:
        raise Rejected(f"impact: {crash.reason}")
    lam0 = float(crash.solution.critical_ratio)
    lam = 0.0
    if math.isfinite(lam0) and lam0 != 0.0:
        lam = math.copysign(min(_u(rng, *LAMBDA_FRACTION) * abs(lam0), LAMBDA_MAX), lam0)
    impact = replace(impact, impulse_ratio=round(lam, 4))
    mu = round(_u(rng, *MU_RANGE), 3)
    try:
        scenario = Scenario(
            vehicles=(a, b),
            scene=Scene(mu=mu),
            impact=impact,
            pre_impact=pre,
            simulation=SIMULATION,
            name=f"coverage case {index} ({kind}), seed {seed}",
            description=f"synthetic {kind} case{f' ({d.variant})' if d.variant else ''}",
        )
    except InputError as exc:
        raise Rejected(f"scenario: {exc}") from exc
    result = run_forward(scenario, scenario.pre_impact)  # type: ignore[arg-type]
    if not result.feasible or result.motion is None:
        raise Rejected(f"impact with lambda {lam:.3g}: {result.crash.reason}")
    motion = result.motion
    limit = scenario.simulation.time_limit_s
    if motion.time_limit_reached or not np.all(np.isfinite(motion.stop_time_s)):
        raise Rejected("still moving at the time limit")
    if float(np.max(motion.stop_time_s)) > REST_BEFORE_FRACTION * limit:
        raise Rejected(f"at rest only after {float(np.max(motion.stop_time_s)):.1f} s")
    if motion.never_parted:
        raise Rejected("the crash outlines never parted")
    travel = [
        float(np.linalg.norm(motion.rest_position_m[i] - c.position_m))
        for i, c in enumerate(result.crash.vehicles())
    ]
    if min(travel) < MIN_TRAVEL_M:
        raise Rejected(f"post-impact travel {min(travel):.2f} m < {MIN_TRAVEL_M} m")
    evidence = result.evidence()
    if rest_overlap_m((a, b), (evidence[0], evidence[1])) > 0.0:
        raise Rejected("the rest outlines overlap")
    info = {
        "variant": d.variant,
        "b_speed_from_zero": d.b_speed_from_zero,
        "travel_m": travel,
        "stop_time_s": [float(t) for t in motion.stop_time_s],
        "secondary_impacts": len(motion.secondary_impacts),
        "lambda0": lam0,
    }
    return scenario, (evidence[0], evidence[1]), info


def search_bounds(
    rng: np.random.Generator, scenario: Scenario, b_speed_from_zero: bool
) -> dict[str, Bound]:
    """The analyst's bounds around the truth: speeds (truth +-40 %), headings (+-10 to 15
    degrees), collided parts (the face, an offset range), collision place (+-0.5 m)."""
    pre = scenario.pre_impact
    assert pre is not None
    bounds = {
        "collision_x_m": _interval(rng, pre.collision_place_m[0], 1.0),
        "collision_y_m": _interval(rng, pre.collision_place_m[1], 1.0),
    }
    for key, state, vehicle in zip("AB", pre.states(), scenario.vehicles, strict=True):
        from_zero = b_speed_from_zero and key == "B"
        bounds[f"{key}.speed_kmh"] = speed_bound(rng, state.speed_kmh, from_zero)
        bounds[f"{key}.heading_deg"] = _interval(rng, state.heading_deg, 2.0 * _u(rng, 10, 15))
        face, offset = vehicle.face_of_part(state.part_m)
        bounds[f"{key}.part_m"] = part_bound(rng, vehicle, face, offset)
    return bounds


def make_case(index: int, seed: int, sigma_m: float = 0.05) -> Case:
    """Case ``index`` of ``seed`` (its kind KINDS[index % len(KINDS)]), drawn until valid."""
    kind = KINDS[index % len(KINDS)]
    rng = np.random.default_rng([seed, index])
    reasons: list[str] = []
    for draws in range(1, MAX_DRAWS + 1):
        try:
            scenario, clean, info = build_case(rng, kind, index, seed)
            bounds = search_bounds(rng, scenario, bool(info["b_speed_from_zero"]))
            noise = np.random.default_rng([seed, index, 1]).normal(0.0, sigma_m, (2, 2, 2))
            noisy = tuple(noisy_evidence(e, noise[i], sigma_m) for i, e in enumerate(clean))
            scenario = replace(
                scenario,
                evidence=noisy,
                search=SearchSpace(bounds=bounds),
                source=f"tools/coverage_cases.py: case {index}, seed {seed}, sigma {sigma_m} m",
            )
        except Rejected as exc:
            reasons.append(str(exc))
            continue
        except InputError as exc:  # the Scenario refuses the evidence or the bounds
            reasons.append(f"scenario: {exc}")
            continue
        space = GeneSpace.from_scenario(scenario)
        assert scenario.pre_impact is not None
        vector = space.encode(scenario.pre_impact, scenario.impact)
        truth = dict(zip(space.names, (float(v) for v in vector), strict=True))
        outside = [g.name for g, v in zip(space.genes, vector, strict=True)
                   if not g.low <= v <= g.high]  # fmt: skip
        if outside:  # cannot happen: the bounds are drawn around the truth
            raise AssertionError(f"case {index}: truth outside the bounds of {outside}")
        return Case(index, kind, scenario, truth, clean, sigma_m, seed, draws, info)
    summary = "; ".join(sorted(set(reasons))[:5])
    raise RuntimeError(f"case {index} ({kind}): no valid draw in {MAX_DRAWS} ({summary})")


def make_cases(n: int, seed: int, sigma_m: float = 0.05) -> list[Case]:
    """``n`` valid cases, the kinds cycled (n >= 8 k holds every kind k times), deterministic
    in ``seed``; each marker coordinate of the evidence carries Gaussian noise of standard
    deviation ``sigma_m`` (m) drawn from the seed."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not sigma_m >= 0:
        raise ValueError(f"sigma_m must be >= 0, got {sigma_m}")
    return [make_case(i, seed, sigma_m) for i in range(n)]


def describe(case: Case) -> str:
    """One line: kind, truth speeds and their bounds, heading difference, e, lambda, mu."""
    s = case.scenario
    assert s.search is not None and s.pre_impact is not None
    bounds = s.search.bounds
    parts = [f"{case.index:>3} {case.kind:<26}"]
    for key in "AB":
        b = bounds[f"{key}.speed_kmh"]
        parts.append(
            f"{key} {case.truth[f'{key}.speed_kmh']:6.1f} in [{b.low:5.1f}, {b.high:5.1f}]"
        )
    rel = _wrap_deg(s.pre_impact.b.heading_deg - s.pre_impact.a.heading_deg)
    states = zip(s.vehicles, s.pre_impact.states(), strict=True)
    faces = "/".join(v.face_of_part(st.part_m)[0] for v, st in states)
    masses = "/".join(f"{v.mass_kg:.0f}" for v in s.vehicles)
    parts.append(
        f"dpsi {rel:+6.1f} {faces:<11} m {masses:<9} e {s.impact.restitution:.2f} "
        f"lam {s.impact.impulse_ratio:+.3f} mu {s.scene.mu:.2f} draws {case.draws}"
    )
    return "  ".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=8)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--sigma", type=float, default=0.05, help="evidence noise, m")
    args = parser.parse_args()
    start = time.perf_counter()
    cases = make_cases(args.cases, args.seed, args.sigma)
    elapsed = time.perf_counter() - start
    for case in cases:
        print(describe(case))
    print(f"{len(cases)} cases in {elapsed:.1f} s ({sum(c.draws for c in cases)} draws)")


if __name__ == "__main__":
    main()
