"""Evidence of a known truth: what a simulated crash would leave on the scene and in its
EDRs, written with the default uncertainty of each kind stated (for an EDR's delta-V, one
tolerance for both axes: 10 % of the larger, at least 1 km/h) (how synthetic cases are built:
``pymrecon simulate --write-evidence FILE --with impact_point,A.mark=FL,...``).

Items (``--with``, comma-separated):

- ``impact_point``: the collision place;
- ``NAME.direction``: the vehicle's direction of travel before the impact;
- ``NAME.path_point``: its centre of mass :data:`PATH_POINT_BACK_M` back along its approach;
- ``NAME.edr``: its speed before the impact and (in the primary impact) its delta-V;
- ``NAME.mark=WHEEL``: the path of that wheel (FL, FR, RL, RR) or of the CM after the
  impact, to rest, as a polyline;
- ``NAME.pose``: its pose half way through its motion to rest;
- ``all``: all of them, the marks of every vehicle's front-left wheel (for a vehicle
  outside the primary impact only its mark and pose: it may have stood still before).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from pymrecon.errors import InputError
from pymrecon.forward import ForwardResult
from pymrecon.inference.extra import edr_delta_v_kmh
from pymrecon.model.evidence import (
    EDR,
    EDR_DELTA_V_SIGMA_MIN_KMH,
    EDR_DELTA_V_SIGMA_PERCENT,
    EDR_SPEED_SIGMA_KMH,
    MARK_POINTS,
    MAX_POINTS,
    WHEELS,
    Direction,
    ExtraEvidence,
    ImpactPoint,
    PassedPose,
    PathPoint,
    TyreMark,
    VehicleEvidence,
)
from pymrecon.model.scenario import Scenario
from pymrecon.units import rad_to_deg, wrap_deg

#: How far back along the approach a written path point lies, m.
PATH_POINT_BACK_M = 15.0
#: A written mark follows the simulated path within this (m; Douglas-Peucker).
MARK_TOLERANCE_M = 0.005
KINDS = ("direction", "path_point", "edr", "mark", "pose")


def simplify(
    points: NDArray[np.float64], tolerance: float, most: int = MAX_POINTS
) -> NDArray[np.float64]:
    """A polyline through some of ``points`` (the first and the last kept) within
    ``tolerance`` of all of them (Douglas-Peucker), at most ``most`` points (the tolerance
    doubled until it fits)."""
    pts = np.asarray(points, dtype=float)
    keep_dup = np.ones(len(pts), dtype=bool)
    keep_dup[1:] = np.any(np.diff(pts, axis=0) != 0.0, axis=1)
    pts = pts[keep_dup]
    if len(pts) <= 2:
        return pts
    while True:
        keep = np.zeros(len(pts), dtype=bool)
        keep[0] = keep[-1] = True
        stack = [(0, len(pts) - 1)]
        while stack:
            i, j = stack.pop()
            if j <= i + 1:
                continue
            a, b = pts[i], pts[j]
            ab = b - a
            length = math.hypot(*ab)
            rel = pts[i + 1 : j] - a
            if length == 0:
                d = np.hypot(rel[:, 0], rel[:, 1])
            else:
                d = np.abs(ab[0] * rel[:, 1] - ab[1] * rel[:, 0]) / length
            k = int(np.argmax(d))
            if d[k] > tolerance:
                m = i + 1 + k
                keep[m] = True
                stack += [(i, m), (m, j)]
        if keep.sum() <= most:
            return pts[keep]
        tolerance *= 2.0


def parse_items(
    text: str, scenario: Scenario, option: str = "--with"
) -> list[tuple[str, str, str]]:
    """``--with`` as (vehicle or "", kind, argument) items, each checked."""
    out: list[tuple[str, str, str]] = []
    for raw in (p.strip() for p in text.split(",")):
        if not raw:
            raise InputError(option, f"{text!r} has an empty item")
        if raw == "all":
            out.append(("", "impact_point", ""))
            for key in scenario.names:  # a vehicle outside the crash: what it left after
                kinds = KINDS if key in scenario.pair else ("mark", "pose")
                out += [(key, kind, "FL" if kind == "mark" else "") for kind in kinds]
            continue
        if raw == "impact_point":
            out.append(("", "impact_point", ""))
            continue
        head, _, argument = raw.partition("=")
        key, dot, kind = head.partition(".")
        if not dot or key not in scenario.names:
            raise InputError(
                option,
                f"{raw!r}: give impact_point, all, or NAME.KIND with NAME a vehicle "
                f"({', '.join(scenario.names)}) and KIND one of {', '.join(KINDS)}",
            )
        if kind not in KINDS:
            raise InputError(option, f"{raw!r}: {kind!r} is not one of {', '.join(KINDS)}")
        if kind == "mark":
            argument = argument or "FL"
            if argument not in MARK_POINTS:
                raise InputError(
                    option, f"{raw!r}: {argument!r} is not one of {', '.join(MARK_POINTS)}"
                )
        elif argument:
            raise InputError(option, f"{raw!r}: only NAME.mark takes =WHEEL")
        out.append((key, kind, argument))
    return out


def extra_evidence_of(
    scenario: Scenario, result: ForwardResult, items: Sequence[tuple[str, str, str]]
) -> ExtraEvidence:
    """The evidence ``items`` (:func:`parse_items`) of a simulated truth: exact values,
    each with its kind's default uncertainty. The marks and poses come from the result's
    trajectory (recorded at the scenario's frame rate: record it finely)."""
    if result.motion is None:
        raise InputError("pre_impact", "the impact is not physical: it leaves no evidence")
    pre, crash, motion = result.pre_impact, result.crash, result.motion
    traj = motion.trajectory
    impact = None
    per: dict[str, dict[str, list]] = {k: {kind: [] for kind in KINDS} for k in scenario.names}
    for key, kind, argument in items:
        if kind == "impact_point":
            impact = ImpactPoint(position_m=tuple(float(v) for v in crash.collision_place_m))  # type: ignore[arg-type]
            continue
        i = scenario.names.index(key)
        in_pair = key in scenario.pair
        state = pre.states()[scenario.pair.index(key)] if in_pair else pre.others[key]
        direction = wrap_deg(state.heading_deg + state.sideslip_deg)
        vehicle_crash = crash.vehicles()[scenario.pair.index(key)] if in_pair else None
        if kind == "direction":
            per[key][kind].append(Direction(direction))
        elif kind == "path_point":
            if vehicle_crash is not None:
                cm = vehicle_crash.position_m
            else:
                cm = np.array(pre.others[key].position_m)
            u = np.array([math.cos(math.radians(direction)), math.sin(math.radians(direction))])
            point = cm - PATH_POINT_BACK_M * u
            per[key][kind].append(PathPoint((float(point[0]), float(point[1])), PATH_POINT_BACK_M))
        elif kind == "edr":
            dv = (None, None)
            if vehicle_crash is not None:
                dv = edr_delta_v_kmh(vehicle_crash.delta_v_mps, vehicle_crash.heading_rad)
            long, lat = (None if v is None else round(v, 2) for v in dv)  # as EDRs record
            pulse = max((abs(v) for v in (long, lat) if v is not None), default=0.0)
            tolerance = max(EDR_DELTA_V_SIGMA_PERCENT / 100.0 * pulse, EDR_DELTA_V_SIGMA_MIN_KMH)
            per[key][kind].append(
                EDR(
                    speed_kmh=round(state.speed_kmh, 2),
                    speed_tolerance_kmh=EDR_SPEED_SIGMA_KMH,
                    delta_v_long_kmh=long,
                    delta_v_lat_kmh=lat,
                    delta_v_tolerance_kmh=None if long is None else round(tolerance, 2),
                )
            )
        elif kind == "mark":
            vehicle = scenario.vehicles[i]
            local = (
                np.zeros(2) if argument == "CM" else vehicle.wheels_local()[WHEELS.index(argument)]
            )
            c, s = np.cos(traj.heading_rad[:, i]), np.sin(traj.heading_rad[:, i])
            path = traj.position_m[:, i] + np.stack(
                [c * local[0] - s * local[1], s * local[0] + c * local[1]], axis=-1
            )
            line = simplify(path, MARK_TOLERANCE_M)
            if len(line) < 2:
                raise InputError(
                    "--with", f"{key}.mark={argument}: {key} does not move after the impact"
                )
            per[key][kind].append(TyreMark(argument, tuple(map(tuple, line.tolist()))))
        elif kind == "pose":
            stop = motion.stop_time_s[i]
            end = stop if math.isfinite(stop) else motion.end_time_s
            f = int(np.argmin(np.abs(traj.time_s - 0.5 * end)))
            p = traj.position_m[f, i]
            per[key][kind].append(
                PassedPose(
                    (float(p[0]), float(p[1])),
                    round(wrap_deg(rad_to_deg(traj.heading_rad[f, i])), 4),
                )
            )
    vehicles = {
        key: VehicleEvidence(
            direction=v["direction"][-1] if v["direction"] else None,
            path_points=tuple(v["path_point"]),
            tyre_marks=tuple(v["mark"]),
            poses=tuple(v["pose"]),
            edr=v["edr"][-1] if v["edr"] else None,
        )
        for key, v in per.items()
    }
    return ExtraEvidence(impact, vehicles)


__all__ = ["KINDS", "extra_evidence_of", "parse_items", "simplify"]
