"""Report figures: convergence of the search and the rest-position overlay (paper figures
11 to 13, 15 and 16). Each function returns a matplotlib Figure and saves it if asked."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, Polygon
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from pymrecon.core.crush import energy_equivalent_speed_mps, principal_direction_of_force
from pymrecon.forward import ForwardResult
from pymrecon.io.atomic import write_bytes_atomic
from pymrecon.model.scenario import VEHICLE_KEYS, RestEvidence, Scenario
from pymrecon.physics.crash import Crash
from pymrecon.physics.severity import crush_of
from pymrecon.plot.drawing import (
    COLOURS,
    WHEEL_COLOUR,
    VehicleColour,
    body_polygon,
    pose_from_evidence,
    quiet_missing_glyphs,
    scale_bar_length,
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


def severity_lines(
    scenario: Scenario, crash: Crash, stiffness: Mapping[str, float] | None = None
) -> list[str]:
    """The severity of the impact in words: energy dissipated, and per vehicle delta-V,
    PDOF and (with crush evidence) crush energy and EES."""
    lines = [f"impact dissipates {crash.energy_dissipated_j / 1000:.1f} kJ"]
    crush = crush_of(scenario.crush, crash, stiffness or {}) if scenario.crush else None
    for i, (key, vehicle, vc) in enumerate(
        zip(VEHICLE_KEYS, scenario.vehicles, crash.vehicles(), strict=True)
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


def _add_severity(
    ax: Any,
    scenario: Scenario,
    crash: Crash,
    stiffness: Mapping[str, float] | None,
    colours: Sequence[VehicleColour],
) -> None:
    """Delta-V arrows from each CM at impact, and the severity in a corner box."""
    for i, vc in enumerate(crash.vehicles()):
        dv = DELTA_V_ARROW_M_PER_KMH * mps_to_kmh(1.0) * np.asarray(vc.delta_v_mps)
        ax.annotate(
            "",
            xy=vc.position_m + dv,
            xytext=vc.position_m,
            arrowprops={"arrowstyle": "-|>", "color": colours[i].line, "lw": 2.0},
            zorder=7,
        )
        ax.update_datalim([vc.position_m + dv])
        ax.plot([], [], color=colours[i].line, lw=2.0, label=f"{VEHICLE_KEYS[i]} delta-V")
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


def _add_pre_impact_velocity(ax: Any, crash: Crash, colours: Sequence[VehicleColour]) -> None:
    """Each vehicle's velocity just before the impact: a broad arrow from its CM (gid
    ``pre_impact_velocity_A`` / ``_B``, VELOCITY_ARROW_M_PER_KMH long per km/h) with the
    speed at its tip."""
    for i, vc in enumerate(crash.vehicles()):
        key = VEHICLE_KEYS[i]
        velocity_kmh = mps_to_kmh(1.0) * np.asarray(vc.velocity_before_mps, dtype=float)
        speed_kmh = float(np.hypot(*velocity_kmh))
        tip = vc.position_m + VELOCITY_ARROW_M_PER_KMH * velocity_kmh
        arrow = FancyArrowPatch(
            posA=tuple(vc.position_m),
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
        ax.update_datalim([vc.position_m, tip])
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
    evidence: tuple[RestEvidence, RestEvidence] | None = None,
    title: str = "",
    stiffness: Mapping[str, float] | None = None,
) -> Figure:
    """The scene: impact configuration with each vehicle's velocity before and change of
    velocity (delta-V) in the impact, CM paths, measured (light) and simulated rest
    outlines, and the severity of the impact (``stiffness``: searched crush coefficients by
    gene name). Each vehicle is drawn in the colour its name gives (see
    :func:`~pymrecon.plot.drawing.vehicle_colours`).

    Simulated rest outlines carry the gid ``simulated_rest_A`` / ``simulated_rest_B``.
    """
    with quiet_missing_glyphs():
        return _rest_overlay_figure(scenario, forward, evidence, title, stiffness)


def _rest_overlay_figure(
    scenario: Scenario,
    forward: ForwardResult,
    evidence: tuple[RestEvidence, RestEvidence] | None,
    title: str,
    stiffness: Mapping[str, float] | None,
) -> Figure:
    fig = Figure(figsize=(8.0, 6.5))
    ax = fig.add_subplot()
    evidence = evidence if evidence is not None else scenario.evidence
    crash = forward.crash
    place = crash.collision_place_m
    colours = vehicle_colours(scenario.vehicles)
    for i, (key, vehicle, vc) in enumerate(
        zip(VEHICLE_KEYS, scenario.vehicles, crash.vehicles(), strict=True)
    ):
        colour = colours[i]
        _add_vehicle(
            ax,
            body_polygon(vehicle, vc.position_m, vc.heading_rad),
            None,
            face="none",
            edge=colour.line,
            alpha=0.9,
            ls="--",
            label=f"{vehicle_label(i, vehicle)} at impact",
            zorder=3,
        )
        if evidence is not None:
            cm, heading = pose_from_evidence(vehicle, evidence[i])
            _add_vehicle(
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
            ax.plot(*np.array(evidence[i].points()).T, "x", color=colour.line, ms=7, zorder=5)
        if forward.motion is not None:
            m = forward.motion
            path = m.trajectory.position_m[:, i]
            ax.plot(
                path[:, 0],
                path[:, 1],
                "-",
                color=colour.line,
                lw=1.2,
                alpha=0.8,
                zorder=4,
                label=f"{key} CM path",
            )
            pos, heading = m.rest_position_m[i], float(m.rest_heading_rad[i])
            _add_vehicle(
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
    ax.plot(
        place[0],
        place[1],
        marker="*",
        color="k",
        ms=12,
        ls="none",
        label="collision place",
        zorder=6,
    )
    normal = np.array([math.cos(crash.normal_angle_rad), math.sin(crash.normal_angle_rad)])
    ax.annotate(
        "",
        xy=place + 1.2 * normal,
        xytext=place,
        arrowprops={"arrowstyle": "->", "color": "k", "lw": 1.2},
        zorder=6,
    )
    _add_pre_impact_velocity(ax, crash, colours)
    if crash.feasible:
        _add_severity(ax, scenario, crash, stiffness, colours)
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
    ax.legend(
        loc="upper left",
        fontsize=8,
        ncol=2,
        title=f"velocity and delta-V arrows: 1 m per {1 / VELOCITY_ARROW_M_PER_KMH:g} km/h",
        title_fontsize=8,
    )
    fig.tight_layout()
    _add_scale_bar(ax)
    return fig
