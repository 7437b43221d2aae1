"""The residuals of the evidence beyond the rest positions (pymrecon.model.evidence).

Each item gives one or two named residuals in its own unit (mm, degrees, km/h), each with
its uncertainty and the number of measured numbers it stands for (``dof``: 2 for a point
measured in both coordinates, else 1). A residual divided by its sigma is normalised; the
sum of their squares joins the rest positions' in the Gaussian log-likelihood.

- **point of impact**: the distance (mm) of the candidate's collision place from the
  measured point; for a region, its distance outside the polygon (0 inside);
- **direction of travel**: the candidate's direction of travel just before the impact (its
  heading plus sideslip) minus the measured one, wrapped (deg);
- **point on the approach**: with a distance, the distance (mm) between the measured point
  and the centre of mass that distance back along the straight approach; without, the
  point's distance from the approach's line behind the impact (or from the centre of mass
  at impact when it lies ahead);
- **tyre mark**: the two-way RMS distance (mm) of the simulated path of the wheel and the
  mark (pymrecon.core.tracks); a partial mark, one way;
- **pose passed**: at the closest pass, the distance (mm) and the heading difference (deg);
- **EDR**: speed (km/h) and delta-V in the vehicle's axes (km/h; SAE J211: longitudinal
  forward, lateral to the right), simulated minus recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pymrecon.core.tracks import TrackResult
from pymrecon.model.evidence import (
    EDR,
    ExtraEvidence,
    ImpactPoint,
    PathPoint,
)
from pymrecon.model.scenario import FreeState, PreImpact, Scenario, VehicleState
from pymrecon.physics.crash import Crash
from pymrecon.units import mps_to_kmh, wrap_deg


@dataclass(frozen=True)
class Term:
    """One residual of the extra evidence: its name, unit, uncertainty (1 sigma, in the
    unit), how many measured numbers it stands for, whether the sigma is the default of its
    kind, and what it is, in words."""

    name: str
    unit: str
    sigma: float
    dof: int
    default_sigma: bool
    what: str
    #: Whether its whitened components are signed, smooth through a perfect fit; a
    #: distance that is not (a tyre mark's, a region's) is flat to first order there, so
    #: linear sensitivities (the identifiability) do not see it. (A pose's distance has
    #: the signed offset of the closest pass as its components.)
    signed: bool = True


def polygon_distance(point: tuple[float, float], polygon: tuple[tuple[float, float], ...]) -> float:
    """The distance (m) of a point outside a polygon to it, 0 inside (even-odd rule)."""
    x, y = point
    inside = False
    best = math.inf
    n = len(polygon)
    for i in range(n):
        (x1, y1), (x2, y2) = polygon[i], polygon[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
        best = min(best, _segment_distance(x, y, x1, y1, x2, y2))
    return 0.0 if inside else best


def _segment_distance(x: float, y: float, x1: float, y1: float, x2: float, y2: float) -> float:
    dx, dy = x2 - x1, y2 - y1
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0 else min(max(((x - x1) * dx + (y - y1) * dy) / length2, 0.0), 1.0)
    return math.hypot(x - (x1 + t * dx), y - (y1 + t * dy))


def path_point_offset(
    cm: tuple[float, float], direction_rad: float, q: PathPoint
) -> tuple[float, list[float]]:
    """The residual (m) of a point on the approach and its signed components (m) for
    the whitened vector: (dx, dy) with a distance, the signed offset from the line
    without (the distance itself when the point lies ahead of the impact)."""
    ux, uy = math.cos(direction_rad), math.sin(direction_rad)
    px, py = q.position_m
    if q.distance_m is not None:
        dx = cm[0] - q.distance_m * ux - px
        dy = cm[1] - q.distance_m * uy - py
        return math.hypot(dx, dy), [dx, dy]
    wx, wy = px - cm[0], py - cm[1]
    along = wx * ux + wy * uy
    if along <= 0.0:  # behind the impact: the distance from the approach's line
        side = ux * wy - uy * wx
        return abs(side), [side]
    r = math.hypot(wx, wy)  # ahead: the vehicle never passed it before the impact
    return r, [r]


def edr_delta_v_kmh(crash_vehicle_dv: np.ndarray, heading_rad: float) -> tuple[float, float]:
    """A delta-V (m/s, global) in a vehicle's axes as EDRs report it, km/h: (longitudinal
    forward, lateral to the right: SAE J211)."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    long = c * crash_vehicle_dv[0] + s * crash_vehicle_dv[1]
    left = -s * crash_vehicle_dv[0] + c * crash_vehicle_dv[1]
    return mps_to_kmh(float(long)), mps_to_kmh(float(-left))


@dataclass(frozen=True)
class ExtraModel:
    """The extra evidence of a scenario as residual terms, in the order computed: the
    point of impact, then vehicle by vehicle (the scenario's order) its direction, points
    on the approach, tyre marks, poses passed and EDR."""

    scenario: Scenario
    evidence: ExtraEvidence
    terms: tuple[Term, ...]

    @classmethod
    def of(cls, scenario: Scenario) -> ExtraModel | None:
        extra = scenario.extra_evidence
        if extra is None or extra.empty:
            return None
        terms: list[Term] = []
        ip = extra.impact_point
        if ip is not None:
            point = ip.position_m is not None
            terms.append(
                Term(
                    "impact_point_mm" if point else "impact_region_mm",
                    "mm",
                    1000.0 * ip.sigma,
                    2 if point else 1,
                    ip.sigma_m is None,
                    "distance of the collision place from the measured point of impact"
                    if point
                    else "distance of the collision place outside the impact region",
                    signed=point,
                )
            )
        for key in scenario.names:
            ev = extra.vehicles.get(key)
            if ev is None:
                continue
            if ev.direction is not None:
                terms.append(
                    Term(
                        f"{key}.direction_deg",
                        "deg",
                        ev.direction.sigma,
                        1,
                        ev.direction.sigma_deg is None,
                        f"{key}'s direction of travel before the impact minus the measured",
                    )
                )
            for i, q in enumerate(ev.path_points, 1):
                terms.append(
                    Term(
                        f"{key}.path_point{i}_mm",
                        "mm",
                        1000.0 * q.sigma,
                        2 if q.distance_m is not None else 1,
                        q.sigma_m is None,
                        f"{key}'s approach: distance from the measured point"
                        + (f" {q.distance_m:g} m back" if q.distance_m is not None else ""),
                    )
                )
            for i, m in enumerate(ev.tyre_marks, 1):
                terms.append(
                    Term(
                        f"{key}.mark{i}.{m.wheel}_mm",
                        "mm",
                        1000.0 * m.sigma,
                        1,
                        m.sigma_m is None,
                        f"RMS distance of {key}'s {m.wheel} path and the mark"
                        + (" (the mark's distance to the path: partial)" if m.partial else ""),
                        signed=False,
                    )
                )
            for i, p in enumerate(ev.poses, 1):
                sm, sd = p.sigmas
                terms.append(
                    Term(
                        f"{key}.pose{i}_mm",
                        "mm",
                        1000.0 * sm,
                        2,
                        p.sigma_m is None,
                        f"distance of {key}'s closest pass from the pose",
                    )
                )
                terms.append(
                    Term(
                        f"{key}.pose{i}_deg",
                        "deg",
                        sd,
                        1,
                        p.sigma_deg is None,
                        f"{key}'s heading at the closest pass minus the pose's",
                    )
                )
            if ev.edr is not None:
                terms += _edr_terms(key, ev.edr)
        return cls(scenario, extra, tuple(terms))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.terms)

    @property
    def sigmas(self) -> tuple[float, ...]:
        return tuple(t.sigma for t in self.terms)

    @property
    def dof(self) -> int:
        return sum(t.dof for t in self.terms)

    @property
    def components(self) -> int:
        """The length of :meth:`residuals`' whitened vector: two entries for a residual
        of two measured numbers, else one."""
        return sum(2 if t.dof == 2 else 1 for t in self.terms)

    def residuals(
        self, pre: PreImpact, crash: Crash, tracks: TrackResult | None
    ) -> tuple[list[float], list[float]]:
        """A physical candidate's residuals (in the terms' order and units) and its
        whitened vector (signed components over their sigma: smooth through a perfect fit
        where the residual allows, for sensitivities)."""
        values: list[float] = []
        white: list[float] = []
        extra = self.evidence
        sigmas = iter(self.terms)

        def add(value: float, parts: list[float]) -> None:
            term = next(sigmas)
            values.append(value)
            white.extend(p / term.sigma for p in parts)
            if term.dof == 2 and len(parts) == 1:
                white.append(0.0)

        ip = extra.impact_point
        if ip is not None:
            place = (float(crash.collision_place_m[0]), float(crash.collision_place_m[1]))
            _impact(add, ip, place)
        mark_i = pose_i = 0
        for key in self.scenario.names:
            ev = extra.vehicles.get(key)
            if ev is None:
                continue
            state = _state(self.scenario, pre, key)
            direction_deg = state.heading_deg + state.sideslip_deg
            if ev.direction is not None:
                d = wrap_deg(direction_deg - ev.direction.heading_deg)
                add(d, [d])
            if ev.path_points:
                cm = _cm_at_impact(self.scenario, crash, pre, key)
                for q in ev.path_points:
                    r, parts = path_point_offset(cm, math.radians(direction_deg), q)
                    add(1000.0 * r, [1000.0 * p for p in parts])
            for _ in ev.tyre_marks:
                assert tracks is not None
                r = 1000.0 * float(tracks.mark_rms_m[mark_i])
                add(r, [r])
                mark_i += 1
            for _ in ev.poses:
                assert tracks is not None
                r = 1000.0 * float(tracks.pose_distance_m[pose_i])
                add(r, [1000.0 * float(d) for d in tracks.pose_offset_m[pose_i]])
                h = math.degrees(float(tracks.pose_heading_rad[pose_i]))
                add(h, [h])
                pose_i += 1
            if ev.edr is not None:
                _edr(add, ev.edr, state, self.scenario, crash, key)
        return values, white


def _impact(add, ip: ImpactPoint, place: tuple[float, float]) -> None:  # type: ignore[no-untyped-def]
    if ip.position_m is not None:
        dx, dy = place[0] - ip.position_m[0], place[1] - ip.position_m[1]
        add(1000.0 * math.hypot(dx, dy), [1000.0 * dx, 1000.0 * dy])
    else:
        assert ip.region_m is not None
        r = 1000.0 * polygon_distance(place, ip.region_m)
        add(r, [r])


def _edr_terms(key: str, edr: EDR) -> list[Term]:
    out = []
    if edr.speed_kmh is not None:
        default_speed = edr.speed_tolerance_kmh is None and edr.speed_tolerance_percent is None
        out.append(
            Term(
                f"{key}.edr_speed_kmh",
                "km/h",
                edr.speed_sigma_kmh,
                1,
                default_speed,
                f"{key}'s speed before the impact minus the EDR's",
            )
        )
    default = edr.delta_v_tolerance_kmh is None and edr.delta_v_tolerance_percent is None
    for axis, value in (("long", edr.delta_v_long_kmh), ("lat", edr.delta_v_lat_kmh)):
        if value is not None:
            out.append(
                Term(
                    f"{key}.edr_dv_{axis}_kmh",
                    "km/h",
                    edr.delta_v_sigma_kmh(value),
                    1,
                    default,
                    f"{key}'s {'longitudinal' if axis == 'long' else 'lateral (right +)'} "
                    "delta-V minus the EDR's",
                )
            )
    return out


def _edr(add, edr: EDR, state, scenario: Scenario, crash: Crash, key: str) -> None:  # type: ignore[no-untyped-def]
    if edr.speed_kmh is not None:
        d = state.speed_kmh - edr.speed_kmh
        add(d, [d])
    if edr.delta_v_long_kmh is None and edr.delta_v_lat_kmh is None:
        return
    vehicle = crash.vehicles()[scenario.pair.index(key)]
    long, lat = edr_delta_v_kmh(vehicle.delta_v_mps, vehicle.heading_rad)
    for measured, simulated in ((edr.delta_v_long_kmh, long), (edr.delta_v_lat_kmh, lat)):
        if measured is not None:
            d = simulated - measured
            add(d, [d])


def _state(scenario: Scenario, pre: PreImpact, key: str) -> VehicleState | FreeState:
    if key in scenario.pair:
        return pre.states()[scenario.pair.index(key)]
    return pre.others[key]


def _cm_at_impact(
    scenario: Scenario, crash: Crash, pre: PreImpact, key: str
) -> tuple[float, float]:
    if key in scenario.pair:
        p = crash.vehicles()[scenario.pair.index(key)].position_m
        return (float(p[0]), float(p[1]))
    return pre.others[key].position_m
