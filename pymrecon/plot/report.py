"""The figures and video of a finished reconstruction or of a forward run."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from pymrecon.forward import ForwardResult, run_forward
from pymrecon.model.scenario import FRAME_RATE_RANGE_HZ, ImpactModel, PreImpact, Scenario
from pymrecon.plot.figures import convergence_figure, rest_overlay_figure, save_figure
from pymrecon.plot.video import MotionRenderer, render_video

if TYPE_CHECKING:
    from pymrecon.inference.result import ReconstructionResult


def write_reconstruction_figures(result: ReconstructionResult, directory: str | Path) -> list[Path]:
    """DIR/convergence.png and DIR/rest_overlay.png."""
    d = Path(directory)
    name = result.scenario.name or "reconstruction"
    conv = convergence_figure(
        result.logbook,
        result.settings.threshold_mm,
        title=f"{name}: best and mean fitness per generation",
    )
    scenario = dataclasses.replace(result.scenario, impact=result.best.impact)
    overlay = rest_overlay_figure(
        scenario,
        result.best.forward,
        title=f"{name}: fitness {result.best.fitness_mm:.1f} mm "
        "(measured rest light, simulated solid)",
        stiffness=result.best.values,
    )
    return [save_figure(conv, d / "convergence.png"), save_figure(overlay, d / "rest_overlay.png")]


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
