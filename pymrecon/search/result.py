"""The outcome of a reconstruction: data only; export lives in pymrecon.io.results."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymrecon.forward import ForwardResult
from pymrecon.scenario import ImpactModel, Scenario
from pymrecon.search.ga import SearchSettings
from pymrecon.search.genes import GeneSpace, genes_at_bounds, truth_outside_bounds, unit_of
from pymrecon.search.problem import PENALTY_MM


@dataclass(frozen=True)
class Solution:
    """One candidate in physical terms."""

    vector: tuple[float, ...]
    values: dict[str, float]  #: every gene quantity, searched or fixed, by name
    impact: ImpactModel
    forward: ForwardResult
    fitness_mm: float

    @property
    def physical(self) -> bool:
        return self.fitness_mm < PENALTY_MM


@dataclass(frozen=True)
class ReconstructionResult:
    """Logbook, best solution and hall of fame of a search, with the run's metadata."""

    scenario: Scenario
    space: GeneSpace
    settings: SearchSettings
    logbook: tuple[dict[str, Any], ...]
    best: Solution
    hall_of_fame: tuple[Solution, ...]
    evaluations: int
    generations: int
    stop_reason: str
    wall_time_s: float
    workers: int
    feasibility_checks: int = 0  #: analytic impact checks of the GA's repair (not evaluations)

    @property
    def converged(self) -> bool:
        """Whether the best solution is physical and at or below the stop threshold."""
        return self.best.physical and self.best.fitness_mm <= self.settings.threshold_mm

    @property
    def genes_at_bounds(self) -> dict[str, str]:
        """The best solution's genes that lie on a bound ("low" or "high")."""
        return genes_at_bounds(self.space, list(self.best.vector))

    def warnings(self) -> list[str]:
        """Every warning that applies to this result, one sentence each."""
        out = []
        best = self.best
        if "interrupted" in self.stop_reason:
            out.append(
                "the search was interrupted before it ended: this is a partial result; "
                "resume the run to finish it"
            )
        if not best.physical:
            out.append("no physical candidate was found: the best fitness is a penalty")
        elif not self.converged:
            out.append(
                f"the search did not converge: the best fitness, {best.fitness_mm:.1f} mm, is "
                f"above the stop threshold of {self.settings.threshold_mm:g} mm, so this "
                "solution does not reproduce the evidence"
            )
        motion = best.forward.motion
        if motion is not None and motion.time_limit_reached:
            out.append(
                "the best solution's vehicles were still moving at the time limit: its rest "
                "positions are not final"
            )
        genes = {g.name: g for g in self.space.genes}
        for name, side in self.genes_at_bounds.items():
            gene, unit = genes[name], unit_of(name)
            bound = gene.low if side == "low" else gene.high
            out.append(
                f"{name} = {best.values[name]:.4g} {unit} is on its {side} bound "
                f"({bound:g} {unit}): the bounds, not the evidence, decided it; widen them".replace(
                    "  ", " "
                )
            )
        out += truth_outside_bounds(self.scenario, self.space)
        return out

    def to_dict(self) -> dict[str, Any]:
        from pymrecon.io.results import result_to_dict

        return result_to_dict(self)

    def truth_error(self) -> dict[str, Any] | None:
        from pymrecon.io.results import truth_error

        return truth_error(self)

    def write(self, directory: str | Path, figures: bool = True) -> list[Path]:
        """result.json, logbook.csv, logbook.json, hall_of_fame.json, a copy of the scenario
        file and (``figures``) convergence.png and rest_overlay.png in ``directory``."""
        from pymrecon.io.results import write_results

        paths = write_results(self, directory)
        if figures:
            paths += self.save_figures(directory)
        return paths

    # Figures: drawn by pymrecon.plot (matplotlib is imported only when asked for).
    def plot_convergence(self) -> Any:
        """Best and mean fitness per generation (a matplotlib Figure)."""
        from pymrecon.plot.figures import convergence_figure

        return convergence_figure(self.logbook, self.settings.threshold_mm)

    def plot_rest_overlay(self) -> Any:
        """Impact configuration, paths and measured vs simulated rest outlines (a Figure)."""
        from dataclasses import replace

        from pymrecon.plot.figures import rest_overlay_figure

        return rest_overlay_figure(
            replace(self.scenario, impact=self.best.impact),
            self.best.forward,
            stiffness=self.best.values,
        )

    def save_figures(self, directory: str | Path) -> list[Path]:
        from pymrecon.plot.report import write_reconstruction_figures

        return write_reconstruction_figures(self, directory)

    def render_video(self, path: str | Path, **options: Any) -> int:
        """MP4 (or GIF, ``gif=True``) of the best solution's motion; see plot.report."""
        from pymrecon.plot.report import render_motion

        return render_motion(
            self.scenario, self.best.forward.pre_impact, self.best.impact, path, **options
        )
