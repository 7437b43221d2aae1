"""The figures and video of a finished reconstruction or of a forward run."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pymrecon.forward import ForwardResult, run_forward
from pymrecon.inference.result import scenario_with_solution
from pymrecon.model.scenario import FRAME_RATE_RANGE_HZ, ImpactModel, PreImpact, Scenario
from pymrecon.plot.figures import convergence_figure, rest_overlay_figure, save_figure
from pymrecon.plot.posterior import posterior_figure
from pymrecon.plot.video import MotionRenderer, render_video

if TYPE_CHECKING:
    from pymrecon.inference.genes import GeneSpace
    from pymrecon.inference.result import ReconstructionResult
    from pymrecon.inference.uncertainty import Uncertainty

#: Posterior samples whose rest positions the overlay draws, at most.
POSTERIOR_OUTLINES = 50
#: The overlay's intervals line when the posterior gives none.
NO_INTERVALS = "speed intervals not reported: the posterior did not converge"


def write_reconstruction_figures(result: ReconstructionResult, directory: str | Path) -> list[Path]:
    """DIR/convergence.png and DIR/rest_overlay.png; with a posterior (``result.uncertainty``
    not None) also DIR/posterior.png, and the overlay draws the rest positions of
    POSTERIOR_OUTLINES posterior samples and prints the speed intervals."""
    d = Path(directory)
    name = result.scenario.name or "reconstruction"
    uncertainty = getattr(result, "uncertainty", None)
    conv = convergence_figure(
        result.logbook,
        result.settings.threshold_mm,
        title=f"{name}: best and mean fitness per generation",
    )
    scenario = scenario_with_solution(result.scenario, result.best)
    title = f"{name}: fitness {result.best.fitness_mm:.1f} mm (measured rest light, simulated solid"
    posterior, text = None, ""
    if uncertainty is not None:
        posterior = posterior_forwards(result.scenario, result.space, uncertainty)
        text = speed_intervals_text(result.scenario.names, uncertainty)
        title += f", faint: {len(posterior)} posterior samples"
    overlay = rest_overlay_figure(
        scenario,
        result.best.forward,
        title=title + ")",
        stiffness=result.best.values,
        posterior=posterior,
        intervals_text=text,
    )
    paths = [save_figure(conv, d / "convergence.png"), save_figure(overlay, d / "rest_overlay.png")]
    if uncertainty is not None:
        figure = posterior_figure(uncertainty, title=name)
        paths.append(save_figure(figure, d / "posterior.png"))
    return paths


def posterior_rows(n: int, count: int = POSTERIOR_OUTLINES) -> list[int]:
    """``count`` evenly spaced rows of ``n`` samples (all of them if fewer), first and last
    included: the same rows every time."""
    if n <= 0:
        return []
    return np.unique(np.rint(np.linspace(0, n - 1, min(count, n))).astype(int)).tolist()


def posterior_forwards(
    scenario: Scenario,
    space: GeneSpace,
    uncertainty: Uncertainty,
    count: int = POSTERIOR_OUTLINES,
) -> list[ForwardResult]:
    """The forward runs of ``count`` evenly spaced posterior samples (:func:`posterior_rows`)
    whose impact is physical (an infeasible one has no rest position and is skipped)."""
    genes = np.asarray(uncertainty.gene_samples, dtype=float)
    out = []
    for row in posterior_rows(len(genes), count):
        vector = genes[row]
        if not np.all(np.isfinite(vector)):
            continue
        forward = run_forward(scenario, *space.decode(vector), inputs=space.inputs(vector))
        if forward.motion is not None:
            out.append(forward)
    return out


def speed_intervals_text(names: Sequence[str], uncertainty: Uncertainty) -> str:
    """One line a vehicle whose speed has an interval, "A speed 55.2 [53.1, 57.4] km/h"
    (median and 5 to 95 %), in the order of ``names``; :data:`NO_INTERVALS` when the
    posterior reports none."""
    intervals = uncertainty.intervals or {}
    if not intervals:
        return NO_INTERVALS
    lines = []
    for key in names:
        interval = intervals.get(f"{key}.speed_kmh")
        if interval is None:
            continue
        unit = interval.get("unit") or "km/h"
        lines.append(
            f"{key} speed {interval['p50']:.1f} [{interval['p05']:.1f}, "
            f"{interval['p95']:.1f}] {unit}"
        )
    return "\n".join(lines)


def forward_for_video(
    scenario: Scenario, pre: PreImpact, impact: ImpactModel, fps: float, speed: float
) -> ForwardResult:
    """The forward run with its trajectory recorded at least as often as the frames need
    (and at most once a step: the frames between are interpolated)."""
    settings = scenario.simulation
    most = min(FRAME_RATE_RANGE_HZ[1], 1.0 / settings.dt_s)
    rate = max(settings.frame_rate_hz, min(fps / speed, most))
    settings = dataclasses.replace(settings, frame_rate_hz=rate)
    return run_forward(scenario, pre, impact, settings)


def render_motion(
    scenario: Scenario,
    pre: PreImpact,
    impact: ImpactModel,
    path: str | Path,
    *,
    fps: float = 30.0,
    speed: float = 1.0,
    size: tuple[int, int] = (1280, 720),
    dpi: int = 100,
    gif: bool | None = None,
    title: str = "",
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Simulate and encode the post-impact motion; returns the number of frames. The
    format follows the suffix of ``path`` (see :func:`~pymrecon.plot.video.render_video`)."""
    forward = forward_for_video(scenario, pre, impact, fps, speed)
    renderer = MotionRenderer(
        dataclasses.replace(scenario, impact=impact), forward, size=size, dpi=dpi, title=title
    )
    return render_video(renderer, path, fps=fps, speed=speed, gif=gif, progress=progress)
