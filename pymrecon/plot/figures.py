"""Report figures: convergence of the search and the rest-position overlay (paper figures
11 to 13, 15 and 16). Each function returns a matplotlib Figure and saves it if asked."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_hex, to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, FancyArrowPatch, Polygon, Wedge
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from pymrecon.core.crush import energy_equivalent_speed_mps, principal_direction_of_force
from pymrecon.forward import ForwardResult
from pymrecon.inference.extra import edr_delta_v_kmh
from pymrecon.io.atomic import write_bytes_atomic
from pymrecon.model.evidence import (
    Direction,
    ExtraEvidence,
    ImpactPoint,
    PassedPose,
    PathPoint,
    TyreMark,
)
from pymrecon.model.scenario import RestEvidence, Scenario
from pymrecon.physics.crash import Crash
from pymrecon.physics.severity import crush_of
from pymrecon.plot.drawing import (
    COLOURS,
    IMPACT_EVIDENCE_COLOUR,
    MARK_ALPHA,
    MARK_LINE_WIDTH,
    PARTIAL_MARK_DASHES,
    WHEEL_COLOUR,
    VehicleColour,
    body_polygon,
    closest_pass,
    contact_point,
    impact_poses,
    impact_region_patch,
    measured_marker_names,
    point_local,
    point_path,
    poses_at,
    quiet_missing_glyphs,
    rest_pose_of,
    scale_bar_length,
    secondary_impact_label,
    secondary_impacts,
    state_before_impact,
    vehicle_colours,
    vehicle_label,
    wheel_polygons,
)
from pymrecon.units import mps_to_kmh


def save_figure(fig: Figure, path: str | Path, dpi: int = 150) -> Path:
    """PNG written atomically."""
    import io

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    with quiet_missing_glyphs():
        fig.savefig(buf, format="png", dpi=dpi)
    write_bytes_atomic(path, buf.getvalue())
    return Path(path)


def convergence_figure(
    logbook: Sequence[dict[str, Any]], threshold_mm: float | None = None, title: str = ""
) -> Figure:
    """Best and mean fitness per generation on a log scale, with the stop threshold."""
    fig = Figure(figsize=(7.0, 4.2))
    ax = fig.add_subplot()
    gens = [e["gen"] for e in logbook]
    refine = [e["gen"] for e in logbook if e.get("phase") == "refine"]
    if refine:
        ax.axvspan(
            refine[0] - 0.5, refine[-1] + 0.5, color="0.9", zorder=0, label="CMA-ES refinement"
        )
    ax.semilogy(gens, [e["best"] for e in logbook], "o-", color=COLOURS[0], label="best")
    ax.semilogy(
        gens,
        [e["mean"] for e in logbook],
        "s--",
        color=COLOURS[1],
        ms=4,
        label="mean of physical candidates",
    )
    if threshold_mm:
        ax.axhline(
            threshold_mm, color="0.3", lw=1, ls=":", label=f"stop threshold {threshold_mm:g} mm"
        )
    ax.set_xlabel("generation (GA, then refinement iterations)" if refine else "generation")
    ax.set_ylabel("fitness (mm)")
    ax.set_title(
        textwrap.fill(title or "Evaluation of the best and mean individual per generation", 80),
        fontsize=10,
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    with quiet_missing_glyphs():
        fig.tight_layout()
    return fig


def _add_vehicle(
    ax: Any,
    vertices: np.ndarray,
    wheels: np.ndarray | None,
    *,
    face: str,
    edge: str,
    alpha: float,
    ls: str = "-",
    hatch: str | None = None,
    label: str | None = None,
    gid: str | None = None,
    zorder: float = 2,
) -> Polygon:
    patch = Polygon(
        vertices,
        closed=True,
        facecolor=face,
        edgecolor=edge,
        alpha=alpha,
        lw=1.5,
        ls=ls,
        hatch=hatch,
        label=label,
        zorder=zorder,
    )
    if gid:
        patch.set_gid(gid)
    ax.add_patch(patch)
    if wheels is not None:
        for w in wheels:
            ax.add_patch(
                Polygon(
                    w,
                    closed=True,
                    facecolor=WHEEL_COLOUR,
                    edgecolor="none",
                    alpha=min(1.0, alpha + 0.2),
                    zorder=zorder + 0.1,
                )
            )
    return patch


#: Length of the velocity arrows in the scene (pre-impact velocity and delta-V), m per km/h.
VELOCITY_ARROW_M_PER_KMH = 0.1
DELTA_V_ARROW_M_PER_KMH = VELOCITY_ARROW_M_PER_KMH
#: Secondary impacts named in the overlay's legend, at most (the later ones are marked
#: and counted in one line).
SECONDARY_IMPACTS_LISTED = 4
SECONDARY_IMPACT_COLOUR = "#111111"


def severity_lines(
    scenario: Scenario, crash: Crash, stiffness: Mapping[str, float] | None = None
) -> list[str]:
    """The severity of the primary impact in words: energy dissipated, and for each of its
    two vehicles (by name) delta-V, PDOF and (with crush evidence) crush energy and EES."""
    lines = [f"impact dissipates {crash.energy_dissipated_j / 1000:.1f} kJ"]
    crush = (
        crush_of(scenario.crush, crash, stiffness or {}, scenario.pair) if scenario.crush else None
    )
    for i, (key, vehicle, vc) in enumerate(
        zip(scenario.pair, scenario.pair_vehicles, crash.vehicles(), strict=True)
    ):
        pdof, clock = principal_direction_of_force(vc.delta_v_mps, vc.heading_rad)
        line = (
            f"{key}: delta-V {mps_to_kmh(float(np.hypot(*vc.delta_v_mps))):.1f} km/h, "
            f"PDOF {pdof:.0f} deg ({clock} o'clock)"
        )
        if crush is not None:
            ees = mps_to_kmh(energy_equivalent_speed_mps(crush[i].energy_j, vehicle.mass_kg))
            line += f", crush {crush[i].energy_j / 1000:.1f} kJ, EES {ees:.1f} km/h"
        lines.append(line)
    return lines


class _Legend:
    """The overlay's legend entries, each under a vehicle (by index) or shared (None): two
    vehicles keep the order they are drawn in; more are listed vehicle by vehicle."""

    def __init__(self) -> None:
        self.entries: list[tuple[int | None, Any, str]] = []

    def add(self, group: int | None, artist: Any, label: str | None = None) -> Any:
        """Add ``artist`` (or a tuple of artists drawn one over the other) with ``label``
        (default: the artist's own)."""
        self.entries.append((group, artist, artist.get_label() if label is None else label))
        return artist

    def _ordered(self, by_vehicle: bool) -> list[tuple[int | None, Any, str]]:
        if not by_vehicle:
            return list(self.entries)
        last = 1 + max((g for g, _, _ in self.entries if g is not None), default=0)
        ordered = sorted(
            enumerate(self.entries), key=lambda e: (last if e[1][0] is None else e[1][0], e[0])
        )
        return [e for _, e in ordered]

    def handles(self, by_vehicle: bool) -> list[Any]:
        return [a for _, a, _ in self._ordered(by_vehicle)]

    def labels(self, by_vehicle: bool) -> list[str]:
        return [label for _, _, label in self._ordered(by_vehicle)]


def _add_severity(
    ax: Any,
    scenario: Scenario,
    crash: Crash,
    stiffness: Mapping[str, float] | None,
    colours: Sequence[VehicleColour],
    legend: _Legend,
) -> None:
    """Delta-V arrows from the CM at impact of each vehicle of the primary impact, and the
    severity in a corner box."""
    for key, i, vc in zip(scenario.pair, scenario.pair_index, crash.vehicles(), strict=True):
        dv = DELTA_V_ARROW_M_PER_KMH * mps_to_kmh(1.0) * np.asarray(vc.delta_v_mps)
        ax.annotate(
            "",
            xy=vc.position_m + dv,
            xytext=vc.position_m,
            arrowprops={"arrowstyle": "-|>", "color": colours[i].line, "lw": 2.0},
            zorder=7,
        )
        ax.update_datalim([vc.position_m + dv])
        (line,) = ax.plot([], [], color=colours[i].line, lw=2.0, label=f"{key} delta-V")
        legend.add(i, line)
    ax.text(
        0.99,
        0.01,
        "\n".join(severity_lines(scenario, crash, stiffness)),
        transform=ax.transAxes,
        ha="right",
        va="bottom",
        fontsize=7.5,
        bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.85, "edgecolor": "0.7"},
        zorder=8,
    )


def _pre_impact_velocities(
    scenario: Scenario, forward: ForwardResult
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(vehicle index, CM, velocity in km/h) just before the primary impact: its two
    vehicles', then every other moving vehicle's (a standing one has no arrow)."""
    out = [
        (i, np.asarray(vc.position_m, dtype=float), mps_to_kmh(1.0) * vc.velocity_before_mps)
        for i, vc in zip(scenario.pair_index, forward.crash.vehicles(), strict=True)
    ]
    for name, state in forward.pre_impact.others.items():
        if state.speed_kmh > 0 and name in scenario.names:
            direction = math.radians(state.heading_deg + state.sideslip_deg)
            velocity = state.speed_kmh * np.array([math.cos(direction), math.sin(direction)])
            out.append((scenario.names.index(name), np.array(state.position_m), velocity))
    return out


def _add_pre_impact_velocity(
    ax: Any,
    scenario: Scenario,
    forward: ForwardResult,
    colours: Sequence[VehicleColour],
    legend: _Legend,
) -> None:
    """Each moving vehicle's velocity just before the impact: a broad arrow from its CM (gid
    ``pre_impact_velocity_A``, ``_B``, ... by name, VELOCITY_ARROW_M_PER_KMH long per km/h)
    with the speed at its tip."""
    for i, position, velocity in _pre_impact_velocities(scenario, forward):
        key = scenario.names[i]
        velocity_kmh = np.asarray(velocity, dtype=float)
        speed_kmh = float(np.hypot(*velocity_kmh))
        tip = position + VELOCITY_ARROW_M_PER_KMH * velocity_kmh
        arrow = FancyArrowPatch(
            posA=tuple(position),
            posB=tuple(tip),
            arrowstyle="simple,head_length=0.9,head_width=0.9,tail_width=0.3",
            mutation_scale=12,
            shrinkA=0,
            shrinkB=0,
            facecolor=colours[i].light,
            edgecolor=colours[i].line,
            lw=1.0,
            zorder=6.5,
            label=f"{key} pre-impact velocity",
        )
        arrow.set_gid(f"pre_impact_velocity_{key}")
        ax.add_patch(arrow)
        legend.add(i, arrow)
        ax.update_datalim([position, tip])
        direction = velocity_kmh / speed_kmh if speed_kmh > 0 else np.array([1.0, 0.0])
        ax.annotate(
            f"{speed_kmh:.1f} km/h",
            xy=tuple(tip),
            xytext=tuple(8.0 * direction),
            textcoords="offset points",
            ha="left" if direction[0] >= -0.3 else "right",
            va="bottom" if direction[1] >= -0.3 else "top",
            fontsize=8,
            color=colours[i].line,
            bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.8, "lw": 0},
            zorder=8,
        )


def _add_secondary_impacts(
    ax: Any,
    scenario: Scenario,
    forward: ForwardResult,
    colours: Sequence[VehicleColour],
    legend: _Legend,
) -> None:
    """Each secondary impact the motion reports, numbered in time order: a marker where the
    two vehicles touch (gid ``secondary_impact_K``, K from 0) with its number beside it,
    named in the legend ("1: secondary impact B-van at 0.42 s (7.63 kN s)"), and, for the
    first SECONDARY_IMPACTS_LISTED, both vehicles' outlines at its time (thin, dotted, gid
    ``secondary_impact_K_NAME``)."""
    motion = forward.motion
    impacts = secondary_impacts(motion)
    if motion is None or not impacts:
        return
    names = scenario.names
    for k, impact in enumerate(impacts):
        listed = k < SECONDARY_IMPACTS_LISTED
        pos, heading = poses_at(motion.trajectory, float(impact.time_s))
        outlines = []
        for i in (int(b) for b in impact.bodies):
            outline = body_polygon(scenario.vehicles[i], pos[i], float(heading[i]))
            outlines.append(outline)
            if not listed:
                continue
            patch = Polygon(
                outline,
                closed=True,
                facecolor="none",
                edgecolor=colours[i].line,
                lw=0.9,
                ls=":",
                zorder=3.5,
            )
            patch.set_gid(f"secondary_impact_{k}_{names[i]}")
            ax.add_patch(patch)
        point = contact_point(*outlines)
        (marker,) = ax.plot(
            point[0],
            point[1],
            marker="X",
            ms=11,
            color=SECONDARY_IMPACT_COLOUR,
            mec="white",
            mew=1.0,
            ls="none",
            zorder=7.5,
            label=f"{k + 1}: {secondary_impact_label(impact, names)}" if listed else "_nolegend_",
        )
        marker.set_gid(f"secondary_impact_{k}")
        number = ax.annotate(
            f"{k + 1}",
            xy=tuple(point),
            xytext=(6.0, 5.0),
            textcoords="offset points",
            fontsize=7.5,
            fontweight="bold",
            color=SECONDARY_IMPACT_COLOUR,
            bbox={"boxstyle": "round,pad=0.1", "facecolor": "white", "alpha": 0.75, "lw": 0},
            zorder=8,
        )
        number.set_gid(f"secondary_impact_{k}_number")
        ax.update_datalim([point])
        if listed:
            legend.add(None, marker)
    more = len(impacts) - SECONDARY_IMPACTS_LISTED
    if more > 0:
        first = SECONDARY_IMPACTS_LISTED + 1
        numbers = f"{first}" if more == 1 else f"{first} to {len(impacts)}"
        (line,) = ax.plot(
            [],
            [],
            marker="X",
            ms=8,
            color=SECONDARY_IMPACT_COLOUR,
            ls="none",
            label=f"{numbers}: {more} later secondary impact{'s' if more > 1 else ''}",
        )
        legend.add(None, line)


def _add_scale_bar(ax: Any) -> None:
    """A round length (1-2-5 x 10^n m) of 10 to 25 % of the axes' final width, top right."""
    ax.apply_aspect()
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    length = scale_bar_length(abs(x1 - x0))
    bar = AnchoredSizeBar(
        ax.transData,
        length,
        f"{length:g} m",
        loc="upper right",
        frameon=False,
        size_vertical=0.006 * abs(y1 - y0),
        pad=0.6,
    )
    bar.set_gid("scale_bar")
    ax.add_artist(bar)


def rest_overlay_figure(
    scenario: Scenario,
    forward: ForwardResult,
    evidence: Sequence[RestEvidence] | None = None,
    title: str = "",
    stiffness: Mapping[str, float] | None = None,
    posterior: Sequence[ForwardResult] | None = None,
    intervals_text: str = "",
) -> Figure:
    """The scene: impact configuration with each vehicle's velocity before and change of
    velocity (delta-V) in the primary impact, where every other vehicle stood (or moved) at
    that instant, CM paths, measured (light) and simulated rest outlines, the secondary
    impacts the motion reports, and the severity of the primary impact (``stiffness``:
    searched crush coefficients by gene name). Each vehicle is drawn in the colour its
    name gives (see :func:`~pymrecon.plot.drawing.vehicle_colours`); ``evidence`` is per
    vehicle in the order of ``scenario.names`` (default: the scenario's).

    Outlines carry gids by vehicle name: ``at_impact_A`` (the pair at the impact, dashed),
    ``pre_impact_van`` (any other vehicle at its pre-impact state, dotted and hatched),
    ``measured_rest_A`` and ``simulated_rest_A``.

    ``posterior``: forward runs of posterior samples, whose rest outlines are drawn faint
    and thin in each vehicle's colour below the simulated ones (gid ``posterior_rest_A``,
    one outline a sample; an infeasible run, which has no rest, is left out).
    ``intervals_text`` (say the speed intervals, one a line) is printed in a box in the
    figure's lower left corner, below the scene so that it hides none of it (gid
    ``posterior_intervals``).

    A vehicle's rest evidence may be partial: its outline is drawn only where both markers
    were measured, and a cross on each measured marker (gid ``measured_markers_A``). The
    evidence beyond the rest positions (``scenario.extra_evidence``) is drawn beside what
    the solution makes of it (see :func:`_add_extra_evidence` for the gids): the point of
    impact with 1 and 2 sigma circles (or the region), each direction of travel as an arrow
    to the collision place in a fan of +-1 sigma, each tyre mark thick and translucent
    with the simulated path of its wheel thin over it, each pose passed dotted with the
    solution's closest pass, each point on the approach with its 1 sigma circle and the
    simulated approach (one far beyond the scene is pointed to from the edge instead of
    shrinking it), and the EDR readings beside the fitted values in a box below the
    scene. With such evidence the legend goes beside the scene.
    """
    with quiet_missing_glyphs():
        return _rest_overlay_figure(
            scenario, forward, evidence, title, stiffness, posterior, intervals_text
        )


def _check_names(scenario: Scenario, forward: ForwardResult) -> None:
    if tuple(forward.names) != tuple(scenario.names):
        raise ValueError(
            f"the forward result is of vehicles {', '.join(forward.names)}, the scenario's are "
            f"{', '.join(scenario.names)}"
        )


def _rest_overlay_figure(
    scenario: Scenario,
    forward: ForwardResult,
    evidence: Sequence[RestEvidence] | None,
    title: str,
    stiffness: Mapping[str, float] | None,
    posterior: Sequence[ForwardResult] | None = None,
    intervals_text: str = "",
) -> Figure:
    _check_names(scenario, forward)
    for sample in posterior or ():
        _check_names(scenario, sample)
    many = len(scenario.names) > 2
    # evidence on the road adds legend entries: the legend goes beside the scene
    extra = scenario.extra_evidence
    beside = many or (extra is not None and extra.moves_with_placement)
    fig = Figure(figsize=(11.0, 6.5) if beside else (8.0, 6.5))
    ax = fig.add_subplot()
    evidence = evidence if evidence is not None else scenario.evidence
    if evidence is not None and len(evidence) != len(scenario.names):
        raise ValueError(
            f"evidence gives {len(evidence)} rest positions for {len(scenario.names)} vehicles"
        )
    crash = forward.crash
    place = crash.collision_place_m
    colours = vehicle_colours(scenario.vehicles)
    legend = _Legend()
    poses = impact_poses(scenario.names, scenario.pair, crash, forward.pre_impact)
    for i, (key, vehicle, (at, heading_at)) in enumerate(
        zip(scenario.names, scenario.vehicles, poses, strict=True)
    ):
        colour = colours[i]
        label = vehicle_label(key, vehicle)
        if key in scenario.pair:  # dashed at the impact; another vehicle hatched where it was
            style = {"ls": "--", "label": f"{label} at impact", "gid": f"at_impact_{key}"}
        else:
            standing = forward.pre_impact.others[key].speed_kmh == 0
            style = {
                "ls": ":",
                "hatch": "///",
                "label": f"{label} {'standing' if standing else 'moving'} at impact",
                "gid": f"pre_impact_{key}",
            }
        start = _add_vehicle(
            ax,
            body_polygon(vehicle, at, heading_at),
            None,
            face="none",
            edge=colour.line,
            alpha=0.9,
            zorder=3,
            **style,
        )
        if key not in scenario.pair:
            ax.plot(*at, marker="+", color=colour.line, ms=9, mew=1.5, zorder=5)
        legend.add(i, start)
        if evidence is not None:
            _add_measured_rest(ax, key, i, vehicle, evidence[i], colour, legend)
        if forward.motion is not None:
            m = forward.motion
            path = m.trajectory.position_m[:, i]
            (line,) = ax.plot(
                path[:, 0],
                path[:, 1],
                "-",
                color=colour.line,
                lw=1.2,
                alpha=0.8,
                zorder=4,
                label=f"{key} CM path",
            )
            legend.add(i, line)
            pos, heading = m.rest_position_m[i], float(m.rest_heading_rad[i])
            simulated = _add_vehicle(
                ax,
                body_polygon(vehicle, pos, heading),
                wheel_polygons(vehicle, pos, heading),
                face=colour.face,
                edge=colour.line,
                alpha=0.35,
                label=f"{key} simulated rest",
                gid=f"simulated_rest_{key}",
                zorder=2,
            )
            legend.add(i, simulated)
    if posterior:
        _add_posterior_rest(ax, scenario, posterior, colours, legend)
    (place_marker,) = ax.plot(
        place[0],
        place[1],
        marker="*",
        color="k",
        ms=12,
        ls="none",
        label="collision place",
        zorder=6,
    )
    legend.add(None, place_marker)
    normal = np.array([math.cos(crash.normal_angle_rad), math.sin(crash.normal_angle_rad)])
    ax.annotate(
        "",
        xy=place + 1.2 * normal,
        xytext=place,
        arrowprops={"arrowstyle": "->", "color": "k", "lw": 1.2},
        zorder=6,
    )
    _add_pre_impact_velocity(ax, scenario, forward, colours, legend)
    if crash.feasible:
        _add_severity(ax, scenario, crash, stiffness, colours, legend)
    _add_secondary_impacts(ax, scenario, forward, colours, legend)
    far = []
    if extra is not None:
        far = _add_extra_evidence(ax, scenario, forward, extra, colours, legend)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.margins(0.08)
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.grid(True, alpha=0.3)
    ax.set_title(
        textwrap.fill(
            title or "Impact configuration and rest positions: measured (light) and simulated", 80
        ),
        fontsize=10,
    )
    legend_title = f"velocity and delta-V arrows: 1 m per {1 / VELOCITY_ARROW_M_PER_KMH:g} km/h"
    if beside:  # beside the scene, vehicle by vehicle, so that it hides none of it
        _add_side_legend(fig, ax, legend, legend_title)
    else:
        ax.legend(
            handles=legend.handles(by_vehicle=False),
            labels=legend.labels(by_vehicle=False),
            loc="upper left",
            fontsize=8,
            ncol=2,
            title=legend_title,
            title_fontsize=8,
        )
    if intervals_text:
        _add_intervals_text(ax, intervals_text)
    fig.tight_layout()
    if far:
        _mark_far_points(ax, far, colours)
    _add_scale_bar(ax)
    return fig


def _add_measured_rest(
    ax: Any,
    key: str,
    i: int,
    vehicle: Any,
    evidence: RestEvidence,
    colour: VehicleColour,
    legend: _Legend,
) -> None:
    """A vehicle's measured rest: its outline (light, gid ``measured_rest_A``) where both
    markers were measured, and a cross on each measured marker (gid
    ``measured_markers_A``; named in the legend where there is no outline). Nothing for
    a vehicle whose rest was not measured."""
    pose = rest_pose_of(vehicle, evidence)
    if pose is not None:
        cm, heading = pose
        measured = _add_vehicle(
            ax,
            body_polygon(vehicle, cm, heading),
            wheel_polygons(vehicle, cm, heading),
            face=colour.light,
            edge=colour.light_edge,
            alpha=0.55,
            label=f"{key} measured rest",
            gid=f"measured_rest_{key}",
            zorder=1,
        )
        legend.add(i, measured)
    points = evidence.points()
    if not points:
        return
    which = " and ".join(measured_marker_names(evidence))
    (markers,) = ax.plot(
        *np.array(points, dtype=float).T,
        "x",
        color=colour.line,
        ms=7,
        mew=1.5 if pose is None else 1.0,
        zorder=5,
        label=f"{key} measured rest: {which} marker only" if pose is None else "_nolegend_",
    )
    markers.set_gid(f"measured_markers_{key}")
    if pose is None:
        legend.add(i, markers)


#: How the evidence beyond the rest positions is drawn (see also drawing.py): the
#: measured direction of travel as an arrow this long (m) ending where the vehicle was at
#: the impact, with a fan of +-1 sigma; the simulated path of a marked wheel this thin.
DIRECTION_ARROW_M = 5.0
SIMULATED_MARK_WIDTH = 1.0


def _dark(colour: str) -> str:
    """A darker shade of ``colour``, for what the solution simulates over what was
    measured in the vehicle's own colour."""
    r, g, b = to_rgb(colour)
    return to_hex((0.65 * r, 0.65 * g, 0.65 * b))


def _add_extra_evidence(
    ax: Any,
    scenario: Scenario,
    forward: ForwardResult,
    extra: ExtraEvidence,
    colours: Sequence[VehicleColour],
    legend: _Legend,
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


def _add_impact_point(ax: Any, ip: ImpactPoint, legend: _Legend) -> None:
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
    legend: _Legend,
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
    legend: _Legend,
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


def _mark_far_points(ax: Any, far: Sequence[_FarPoint], colours: Sequence[VehicleColour]) -> None:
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
    legend: _Legend,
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
        (line,) = ax.plot(
            points[:, 0],
            points[:, 1],
            color=colour.face,
            lw=MARK_LINE_WIDTH,
            alpha=MARK_ALPHA,
            ls=PARTIAL_MARK_DASHES if mark.partial else "-",
            solid_capstyle="round",
            dash_capstyle="butt",
            zorder=1.2,
        )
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
    legend: _Legend,
) -> None:
    """Each pose passed: the vehicle's outline there, dotted, with a cross at its CM (gid
    ``pose_A_K``), and the solution's outline at the record of its closest pass, thin
    (``pose_A_K_simulated``)."""
    for k, pose in enumerate(poses):
        at = np.asarray(pose.position_m, dtype=float)
        outline = Polygon(
            body_polygon(vehicle, at, math.radians(pose.heading_deg)),
            closed=True,
            facecolor="none",
            edgecolor=colour.line,
            lw=1.4,
            ls=":",
            zorder=3.6,
            label=f"{key} pose passed (measured)",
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
SIDE_LEGEND_COLUMNS_MAX = 4


def _add_side_legend(fig: Figure, ax: Any, legend: _Legend, title: str) -> None:
    """The legend beside the scene, vehicle by vehicle: in one column, or in as many as
    it needs to fit the figure's height (the figure is widened for each further one)."""

    def place(ncol: int) -> Any:
        return ax.legend(
            handles=legend.handles(by_vehicle=True),
            labels=legend.labels(by_vehicle=True),
            loc="upper left",
            bbox_to_anchor=(1.02, 1.0),
            borderaxespad=0.0,
            fontsize=8,
            ncol=ncol,
            title=title,
            title_fontsize=8,
        )

    box = place(1)
    renderer = FigureCanvasAgg(fig).get_renderer()
    extent = box.get_window_extent(renderer)
    room = 0.96 * fig.bbox.height
    if extent.height <= room:
        return
    ncol = min(SIDE_LEGEND_COLUMNS_MAX, math.ceil(extent.height / room))
    while True:
        box.remove()
        width, height = fig.get_size_inches()
        fig.set_size_inches(width + (ncol - 1) * extent.width / fig.dpi, height)
        box = place(ncol)
        if ncol == SIDE_LEGEND_COLUMNS_MAX or box.get_window_extent(renderer).height <= room:
            return
        fig.set_size_inches(width, height)
        ncol += 1


#: How the rest outlines of posterior samples are drawn: faint, thin, below the best
#: solution's simulated outlines (zorder 2) and above the measured ones (zorder 1).
POSTERIOR_ALPHA = 0.15
POSTERIOR_LINE_WIDTH = 0.6
POSTERIOR_ZORDER = 1.5


def _add_posterior_rest(
    ax: Any,
    scenario: Scenario,
    posterior: Sequence[ForwardResult],
    colours: Sequence[VehicleColour],
    legend: _Legend,
) -> None:
    """Each posterior sample's simulated rest outline of each vehicle (gid
    ``posterior_rest_A``), with one legend entry a vehicle."""
    samples = [f for f in posterior if f.motion is not None]
    if not samples:
        return
    for i, (key, vehicle) in enumerate(zip(scenario.names, scenario.vehicles, strict=True)):
        colour = colours[i].line
        for sample in samples:
            motion = sample.motion
            assert motion is not None
            patch = Polygon(
                body_polygon(vehicle, motion.rest_position_m[i], float(motion.rest_heading_rad[i])),
                closed=True,
                facecolor="none",
                edgecolor=colour,
                alpha=POSTERIOR_ALPHA,
                lw=POSTERIOR_LINE_WIDTH,
                zorder=POSTERIOR_ZORDER,
            )
            patch.set_gid(f"posterior_rest_{key}")
            ax.add_patch(patch)
        (line,) = ax.plot(
            [],
            [],
            color=colour,
            lw=POSTERIOR_LINE_WIDTH,
            alpha=0.5,
            label=f"{key} rest of {len(samples)} posterior samples",
        )
        legend.add(i, line)


def _add_intervals_text(ax: Any, text: str) -> None:
    """``text`` in a box at the lower left, below the axes (the layout makes room)."""
    box = ax.annotate(
        text,
        xy=(0.0, 0.0),
        xycoords="axes fraction",
        xytext=(0.0, -34.0),
        textcoords="offset points",
        ha="left",
        va="top",
        fontsize=8,
        family="monospace",
        bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.9, "edgecolor": "0.6"},
        annotation_clip=False,
        zorder=8,
    )
    box.set_gid("posterior_intervals")
