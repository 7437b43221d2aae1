"""The evidence beyond the rest positions in the rest overlay: each kind drawn beside what
the solution makes of it (pymrecon.model.evidence; the figure: pymrecon.plot.figures)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.colors import to_hex, to_rgb
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, FancyArrowPatch, Polygon, Wedge

from pymrecon.forward import ForwardResult
from pymrecon.inference.extra import edr_delta_v_kmh
from pymrecon.model.evidence import (
    Direction,
    ExtraEvidence,
    ImpactPoint,
    PassedPose,
    PathPoint,
    TyreMark,
)
from pymrecon.model.scenario import Scenario
from pymrecon.plot.drawing import (
    IMPACT_EVIDENCE_COLOUR,
    VehicleColour,
    body_polygon,
    closest_pass,
    impact_region_patch,
    point_local,
    point_path,
    pose_outline,
    state_before_impact,
    tyre_mark_line,
)
from pymrecon.plot.legend import Legend

DIRECTION_ARROW_M = 5.0
SIMULATED_MARK_WIDTH = 1.0


def _dark(colour: str) -> str:
    """A darker shade of ``colour``, for what the solution simulates over what was
    measured in the vehicle's own colour."""
    r, g, b = to_rgb(colour)
    return to_hex((0.65 * r, 0.65 * g, 0.65 * b))


def add_extra_evidence(
    ax: Any,
    scenario: Scenario,
    forward: ForwardResult,
    extra: ExtraEvidence,
    colours: Sequence[VehicleColour],
    legend: Legend,
) -> list[_FarPoint]:
    """The evidence beyond the rest positions (pymrecon.model.evidence) and, beside it,
    what the solution makes of it: the point of impact (or region), each vehicle's
    direction of travel, its tyre marks with the simulated path of that wheel, the poses
    it passed with its closest pass, the points on its approach, and its EDR in a box
    below the scene. Returns the points on the approach too far from the scene to widen
    the axes for (vehicle name, index, point number, point): :func:`_mark_far_points`
    marks them at the edge once the axes' limits are final."""
    if extra.impact_point is not None:
        _add_impact_point(ax, extra.impact_point, legend)
    motion = forward.motion
    for i, (key, vehicle) in enumerate(zip(scenario.names, scenario.vehicles, strict=True)):
        ev = extra.vehicles.get(key)
        if ev is None:
            continue
        colour = colours[i]
        if ev.direction is not None:
            _add_direction(ax, scenario, forward, key, i, ev.direction, colour, legend)
        if ev.tyre_marks:
            _add_tyre_marks(ax, key, i, vehicle, ev.tyre_marks, motion, colour, legend)
        if ev.poses:
            _add_poses(ax, key, i, vehicle, ev.poses, motion, colour, legend)
    # the scene so far: a point on the approach far beyond it would shrink it unreadably
    scene = ax.dataLim.frozen()
    far: list[_FarPoint] = []
    for i, key in enumerate(scenario.names):
        ev = extra.vehicles.get(key)
        if ev is not None and ev.path_points:
            far += _add_path_points(
                ax, scenario, forward, key, i, ev.path_points, colours[i], legend, scene
            )
    lines = edr_lines(scenario, forward)
    if lines:  # below the scene at the right (the intervals go at the left), hiding none of it
        box = ax.annotate(
            "\n".join(lines),
            xy=(1.0, 0.0),
            xycoords="axes fraction",
            xytext=(0.0, -34.0),
            textcoords="offset points",
            ha="right",
            va="top",
            multialignment="left",
            fontsize=7.5,
            bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.9, "edgecolor": "0.7"},
            annotation_clip=False,
            zorder=8,
        )
        box.set_gid("edr_text")
    return far


def _add_impact_point(ax: Any, ip: ImpactPoint, legend: Legend) -> None:
    """The measured point of impact: a marker (gid ``impact_point``) with circles of 1 and
    2 sigma (``impact_point_1sigma``, dashed ``impact_point_2sigma``); or the region
    the collision place lies in, hatched (``impact_region``)."""
    c = IMPACT_EVIDENCE_COLOUR
    if ip.region_m is not None:
        region = impact_region_patch(ip.region_m)
        ax.add_patch(region)
        legend.add(None, region)
        return
    assert ip.position_m is not None
    x, y = ip.position_m
    for k, ls, lw in ((1, "-", 1.2), (2, "--", 0.9)):
        circle = Circle((x, y), k * ip.sigma, fill=False, edgecolor=c, lw=lw, ls=ls, zorder=5.5)
        circle.set_gid(f"impact_point_{k}sigma")
        ax.add_patch(circle)
    (marker,) = ax.plot(
        x, y, marker="P", ms=9, color=c, mec="white", mew=0.8, ls="none", zorder=6.2
    )
    marker.set_gid("impact_point")
    ring = Line2D([], [], marker="o", ms=14, mfc="none", mec=c, ls="none")
    legend.add(None, (ring, marker), f"point of impact (measured, {ip.sigma:g} m 1σ; 2σ dashed)")


def _where_at_impact(
    scenario: Scenario, forward: ForwardResult, key: str
) -> tuple[np.ndarray, np.ndarray]:
    """Where vehicle ``key`` was at the impact (the collision place for the two of the
    primary impact, else its own pre-impact position) and its CM there."""
    if key in scenario.pair:
        vc = forward.crash.vehicles()[scenario.pair.index(key)]
        place = np.asarray(forward.crash.collision_place_m, dtype=float)
        return place, np.asarray(vc.position_m, dtype=float)
    cm = np.asarray(forward.pre_impact.others[key].position_m, dtype=float)
    return cm, cm


def _add_direction(
    ax: Any,
    scenario: Scenario,
    forward: ForwardResult,
    key: str,
    i: int,
    direction: Direction,
    colour: VehicleColour,
    legend: Legend,
) -> None:
    """The measured direction of travel: an arrow DIRECTION_ARROW_M long ending at the
    collision place (gid ``direction_A``) in a fan of +-1 sigma (``direction_fan_A``)."""
    end, _ = _where_at_impact(scenario, forward, key)
    angle = math.radians(direction.heading_deg)
    u = np.array([math.cos(angle), math.sin(angle)])
    start = end - DIRECTION_ARROW_M * u
    back = direction.heading_deg + 180.0
    fan = Wedge(
        tuple(end),
        DIRECTION_ARROW_M,
        back - direction.sigma,
        back + direction.sigma,
        facecolor=colour.light,
        edgecolor=colour.light_edge,
        lw=0.6,
        alpha=0.45,
        zorder=0.9,
    )
    fan.set_gid(f"direction_fan_{key}")
    ax.add_patch(fan)
    arrow = FancyArrowPatch(
        posA=tuple(start),
        posB=tuple(end),
        arrowstyle="-|>,head_length=0.5,head_width=0.25",
        mutation_scale=16,
        shrinkA=0,
        shrinkB=0,
        color=colour.line,
        lw=1.4,
        ls=(0, (5, 2)),
        zorder=6.3,
    )
    arrow.set_gid(f"direction_{key}")
    ax.add_patch(arrow)
    ax.update_datalim([start, end])
    line = Line2D([], [], color=colour.line, lw=1.4, ls=(0, (5, 2)))
    legend.add(
        i,
        (fan, line),
        f"{key} direction of travel (measured {direction.heading_deg:g} ± {direction.sigma:g} deg)",
    )


@dataclass(frozen=True)
class _FarPoint:
    """A point on the approach too far from the scene to widen the axes for: vehicle
    ``key`` (index ``i``), its point number ``k``, and the vehicle's CM at the impact."""

    key: str
    i: int
    k: int
    point: PathPoint
    origin: np.ndarray

    def __iter__(self) -> Any:
        return iter((self.key, self.i, self.k, self.point, self.origin))


#: A point on the approach widens the axes to show it if it lies within this fraction of
#: the scene's larger side beyond the scene (the vehicles, their paths, the marks, the
#: point of impact); one farther is marked at the edge of the axes instead.
NEAR_SCENE_FRACTION = 0.3


def _near(scene: Any, point: np.ndarray) -> bool:
    """Whether ``point`` lies within NEAR_SCENE_FRACTION of the scene (a Bbox) around it."""
    if not np.all(np.isfinite(scene.get_points())):
        return True
    grow = NEAR_SCENE_FRACTION * max(scene.width, scene.height, 1.0)
    return bool(
        scene.x0 - grow <= point[0] <= scene.x1 + grow
        and scene.y0 - grow <= point[1] <= scene.y1 + grow
    )


def _add_path_points(
    ax: Any,
    scenario: Scenario,
    forward: ForwardResult,
    key: str,
    i: int,
    points: Sequence[PathPoint],
    colour: VehicleColour,
    legend: Legend,
    scene: Any,
) -> list[_FarPoint]:
    """Each measured point on the approach: a diamond (gid ``path_point_A_K``) in a circle
    of 1 sigma (``path_point_A_K_1sigma``); and the simulated approach, dotted from the
    CM at the impact back past the points (``approach_A``), with a hollow diamond where a
    point given ``distance_m`` back falls on it (``path_point_A_K_simulated``). The axes
    widen for the points near the ``scene`` (:func:`_near`); the others are returned."""
    _, cm = _where_at_impact(scenario, forward, key)
    state = state_before_impact(scenario.pair, forward.pre_impact, key)
    angle = math.radians(state.heading_deg + state.sideslip_deg)
    u = np.array([math.cos(angle), math.sin(angle)])
    back = 0.0
    shown = [cm]
    far = []
    for k, q in enumerate(points):
        p = np.asarray(q.position_m, dtype=float)
        near = _near(scene, p)
        if not near:
            far.append(_FarPoint(key, i, k, q, cm))
        circle = Circle(
            tuple(p),
            q.sigma,
            facecolor=(*to_rgb(colour.light), 0.35),
            edgecolor=colour.line,
            lw=0.9,
            zorder=1.1,
        )
        circle.set_gid(f"path_point_{key}_{k}_1sigma")
        if near:
            ax.add_patch(circle)
        else:  # drawn, but the axes do not widen for it
            ax.add_artist(circle)
        marker = Line2D(
            [p[0]], [p[1]], marker="D", ms=6, color=colour.line, mec="white", mew=0.6, ls="none"
        )
        _add_line(ax, marker, f"path_point_{key}_{k}", 6.1, near)
        if k == 0:
            ring = Line2D([], [], marker="o", ms=12, mfc=colour.light, mec=colour.line, ls="none")
            legend.add(i, (ring, marker), f"{key} point on the approach (measured, 1σ)")
        if q.distance_m is not None:
            fitted = cm - q.distance_m * u
            hollow = Line2D(
                [fitted[0]], [fitted[1]], marker="D", ms=6, mfc="white", mec=colour.line, ls="none"
            )
            _add_line(ax, hollow, f"path_point_{key}_{k}_simulated", 6.0, near)
            distance = q.distance_m
        else:
            distance = float(-(p - cm) @ u)
        back = max(back, distance)
        if near:
            shown.append(cm - max(distance, 0.0) * u)
    if back > 0:
        tail = cm - back * u
        line = Line2D(
            [cm[0], tail[0]],
            [cm[1], tail[1]],
            ls=":",
            lw=1.4,
            color=colour.line,
            label=f"{key} approach (simulated)",
        )
        _add_line(ax, line, f"approach_{key}", 4.1, False)  # the axes widen for `shown`
        legend.add(i, line)
        ax.update_datalim(shown)
    return far


def _add_line(ax: Any, line: Line2D, gid: str, zorder: float, widen: bool) -> None:
    """Add ``line`` to the axes: their data limits grow to hold it only if ``widen``."""
    line.set_gid(gid)
    line.set_zorder(zorder)
    if widen:
        ax.add_line(line)
    else:
        ax.add_artist(line)


def mark_far_points(ax: Any, far: Sequence[_FarPoint], colours: Sequence[VehicleColour]) -> None:
    """Each point on the approach beyond the final axes: an arrow at the edge of the axes
    where the line from the vehicle at the impact to the point leaves them, pointing to it
    (gid ``path_point_A_K_beyond_arrow``), and beside it where the point is
    (``path_point_A_K_beyond``)."""
    ax.apply_aspect()
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    centre = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
    inset = 0.03 * np.array([x1 - x0, y1 - y0])
    low, high = np.array([x0, y0]) + inset, np.array([x1, y1]) - inset
    for key, i, k, q, origin in far:
        p = np.asarray(q.position_m, dtype=float)
        if np.all(p >= low) and np.all(p <= high):
            continue  # the layout brought it in view after all
        # where the line from the vehicle at the impact to the point leaves the axes
        start = origin if np.all(origin >= low) and np.all(origin <= high) else centre
        d = p - start
        scale = min(
            ((high[j] if d[j] > 0 else low[j]) - start[j]) / d[j] for j in (0, 1) if d[j] != 0
        )
        edge = start + scale * d
        unit = d / float(np.hypot(*d))
        colour = colours[i].line
        # an arrow along the line out of the axes, and beside it how far and where
        arrow = ax.annotate(
            "",
            xy=tuple(edge),
            xytext=tuple(-24.0 * unit),
            textcoords="offset points",
            arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.4, "shrinkA": 0},
            zorder=8,
        )
        arrow.set_gid(f"path_point_{key}_{k}_beyond_arrow")
        side = np.array([-unit[1], unit[0]])
        side = side if side[1] > 0 or (side[1] == 0 and side[0] > 0) else -side
        back = f" {q.distance_m:g} m back" if q.distance_m is not None else ""
        note = ax.annotate(
            f"{key} path point{back} at ({p[0]:.1f}, {p[1]:.1f}) m",
            xy=tuple(edge),
            xytext=tuple(-14.0 * unit + 5.0 * side),
            textcoords="offset points",
            ha="left" if unit[0] < -0.3 else "right" if unit[0] > 0.3 else "center",
            va="bottom" if side[1] > 0.3 else "center",
            fontsize=7,
            color=colour,
            bbox={"boxstyle": "round,pad=0.1", "facecolor": "white", "alpha": 0.75, "lw": 0},
            zorder=8,
        )
        note.set_gid(f"path_point_{key}_{k}_beyond")


def _add_tyre_marks(
    ax: Any,
    key: str,
    i: int,
    vehicle: Any,
    marks: Sequence[TyreMark],
    motion: Any,
    colour: VehicleColour,
    legend: Legend,
) -> None:
    """Each measured tyre mark: its polyline thick and translucent (dashed if partial; gid
    ``tyre_mark_A_K``), and the simulated path of its wheel thin and solid over it
    (``tyre_mark_A_K_simulated``), so that the fit shows."""
    wheels = ", ".join(dict.fromkeys(m.wheel for m in marks))
    partial = any(m.partial for m in marks)
    drawn = []
    simulated = []
    for k, mark in enumerate(marks):
        points = np.array(mark.points_m, dtype=float)
        line = tyre_mark_line(ax, points, colour.face, mark.partial)
        line.set_gid(f"tyre_mark_{key}_{k}")
        drawn.append(line)
        if motion is not None:
            path = point_path(motion.trajectory, i, point_local(vehicle, mark.wheel))
            (sim,) = ax.plot(
                path[:, 0],
                path[:, 1],
                color=_dark(colour.line),
                lw=SIMULATED_MARK_WIDTH,
                zorder=4.2,
            )
            sim.set_gid(f"tyre_mark_{key}_{k}_simulated")
            simulated.append(sim)
    s = "s" if len(marks) > 1 else ""
    how = "measured, dashed: partial" if partial else "measured"
    legend.add(i, drawn[0], f"{key} tyre mark{s} {wheels} ({how})")
    if simulated:
        legend.add(i, simulated[0], f"{key} {wheels} path{s} (simulated)")


def _add_poses(
    ax: Any,
    key: str,
    i: int,
    vehicle: Any,
    poses: Sequence[PassedPose],
    motion: Any,
    colour: VehicleColour,
    legend: Legend,
) -> None:
    """Each pose passed: the vehicle's outline there, dotted, with a cross at its CM (gid
    ``pose_A_K``), and the solution's outline at the record of its closest pass, thin
    (``pose_A_K_simulated``)."""
    for k, pose in enumerate(poses):
        at = np.asarray(pose.position_m, dtype=float)
        outline = pose_outline(
            vehicle, pose, colour.line, 1.4, 3.6, f"{key} pose passed (measured)"
        )
        outline.set_gid(f"pose_{key}_{k}")
        ax.add_patch(outline)
        ax.plot(*at, marker="+", color=colour.line, ms=8, mew=1.2, zorder=5)
        if k == 0:
            legend.add(i, outline)
        if motion is None:
            continue
        trajectory = motion.trajectory
        f = closest_pass(trajectory, i, pose)
        passed = Polygon(
            body_polygon(vehicle, trajectory.position_m[f, i], float(trajectory.heading_rad[f, i])),
            closed=True,
            facecolor=(*to_rgb(colour.face), 0.08),
            edgecolor=_dark(colour.line),
            lw=0.8,
            zorder=3.7,
            label=f"{key} closest pass (simulated, {float(trajectory.time_s[f]):.2f} s)",
        )
        passed.set_gid(f"pose_{key}_{k}_simulated")
        ax.add_patch(passed)
        if k == 0:
            legend.add(i, passed)


def edr_lines(scenario: Scenario, forward: ForwardResult) -> list[str]:
    """The EDR readings beside the solution's values, a line each: "A EDR speed 55.0 ±
    2.0 km/h, fitted 54.8" and the delta-V likewise (longitudinal forward, lateral to the
    right, in the vehicle's axes)."""
    extra = scenario.extra_evidence
    if extra is None:
        return []
    lines = []
    crash = forward.crash
    for key in scenario.names:
        ev = extra.vehicles.get(key)
        if ev is None or ev.edr is None:
            continue
        edr = ev.edr
        if edr.speed_kmh is not None:
            state = state_before_impact(scenario.pair, forward.pre_impact, key)
            lines.append(
                f"{key} EDR speed {edr.speed_kmh:.1f} ± {edr.speed_sigma_kmh:.1f} km/h, "
                f"fitted {float(state.speed_kmh):.1f}"
            )
        if edr.delta_v_long_kmh is None and edr.delta_v_lat_kmh is None:
            continue
        fitted: tuple[float | None, float | None] = (None, None)
        if key in scenario.pair and crash.feasible:
            vc = crash.vehicles()[scenario.pair.index(key)]
            fitted = edr_delta_v_kmh(np.asarray(vc.delta_v_mps), float(vc.heading_rad))
        for axis, value, fit in (
            ("long", edr.delta_v_long_kmh, fitted[0]),
            ("lat", edr.delta_v_lat_kmh, fitted[1]),
        ):
            if value is None:
                continue
            text = (
                f"{key} EDR delta-V {axis} {value:+.1f} ± {edr.delta_v_sigma_kmh(value):.1f} km/h"
            )
            lines.append(text + (f", fitted {fit:+.1f}" if fit is not None else ", fitted -"))
    return lines


#: Columns the legend beside the scene may take, at most (one, unless it would run off the
#: figure: many vehicles with evidence of every kind).
