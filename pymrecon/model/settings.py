"""Settings of the search (genetic algorithm, then CMA-ES refinement): one declaration,
which is also what a scenario's [search] table may give (pymrecon.model.scenario reads
the names and types of these fields)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

from pymrecon.errors import InputError


@dataclass(frozen=True)
class SearchSettings:
    """Settings of the search; the defaults are the paper's where it gives them."""

    population: int = 100
    generations: int = 20
    elite: int = 5
    crossover_fraction: float = 0.95
    threshold_mm: float = 100.0
    seed: int = 1
    mutation_sigma: float = 0.1  #: standard deviation as a fraction of each gene's range
    mutation_shrink: float = 0.9  #: sigma falls linearly to (1 - shrink) x by the last generation
    mutation_probability: float = 0.3  #: chance that a gene of a mutant changes
    blend_alpha: float = 0.25  #: BLX-alpha extension; 0 is intermediate crossover
    child_mutation: float = 0.5  #: chance that a crossover child is also mutated
    tournament_size: int = 3  #: 0 selects by stochastic universal sampling on rank instead
    #: Redraws of a candidate whose impact is not physical (initial draw or child), before
    #: it is evaluated; 0 evaluates every candidate as drawn.
    repair_tries: int = 20
    #: Move each simulated candidate to the collision place and common heading turn, inside
    #: the bounds, that fit its rest positions best (exact on a uniform road: no extra
    #: simulation; see pymrecon.inference.placement). False searches them like other genes.
    placement: bool = True
    hall_of_fame_size: int = 10
    #: Pymunk spaces each batch of candidates is split into, one per worker at a time. Fixed
    #: by the settings, not by the worker count, so the worker count cannot change a result.
    evaluation_spaces: int = 2
    refine_evaluations: int = 3000  #: CMA-ES budget after the GA; 0 switches refinement off
    refine_target_mm: float = 0.1  #: refinement stops below this fitness
    refine_sigma: float = 0.02  #: initial CMA-ES step, as a fraction of each gene's range
    refine_population: int = 40  #: CMA-ES samples per iteration (0: 2 x (4 + 3 ln n))
    #: Sample the posterior after the search (pymrecon.algorithms.sampler): the intervals.
    posterior: bool = True
    #: Walkers of each basin, shared among its ensembles (each raised to twice the genes
    #: plus two where that is more).
    posterior_walkers: int = 48
    #: Independent ensembles of each basin (fewer where each would have fewer than twice
    #: the genes plus two walkers): each advances a round (50 steps) on a worker of its
    #: own between convergence checks.
    posterior_ensembles: int = 2
    #: The sampler's budget of simulated candidates; it stops sooner once converged.
    posterior_evaluations: int = 200_000
    #: The effective sample size every speed must reach before intervals are reported.
    posterior_ess: int = 1000
    #: The most basins of the search (distinct good candidates) sampled, each by its own
    #: ensembles (posterior_ensembles).
    posterior_modes: int = 3

    def __post_init__(self) -> None:
        checks = [
            ("population", self.population >= 2, "must be at least 2"),
            ("generations", self.generations >= 0, "must be >= 0"),
            ("elite", 0 <= self.elite < self.population, "must be >= 0 and below the population"),
            ("crossover_fraction", 0 <= self.crossover_fraction <= 1, "must be between 0 and 1"),
            ("threshold_mm", self.threshold_mm >= 0, "must be >= 0"),
            ("mutation_sigma", self.mutation_sigma > 0, "must be > 0"),
            ("mutation_shrink", 0 <= self.mutation_shrink < 1, "must be in [0, 1)"),
            ("mutation_probability", 0 < self.mutation_probability <= 1, "must be in (0, 1]"),
            ("blend_alpha", self.blend_alpha >= 0, "must be >= 0"),
            ("tournament_size", self.tournament_size >= 0, "must be >= 0"),
            ("repair_tries", self.repair_tries >= 0, "must be >= 0"),
            ("child_mutation", 0 <= self.child_mutation <= 1, "must be between 0 and 1"),
            ("hall_of_fame_size", self.hall_of_fame_size >= 1, "must be >= 1"),
            ("evaluation_spaces", self.evaluation_spaces >= 1, "must be >= 1"),
            ("refine_evaluations", self.refine_evaluations >= 0, "must be >= 0"),
            ("refine_target_mm", self.refine_target_mm >= 0, "must be >= 0"),
            ("refine_sigma", 0 < self.refine_sigma <= 1, "must be in (0, 1]"),
            (
                "refine_population",
                self.refine_population in (0,) or self.refine_population >= 4,
                "must be 0 (automatic) or at least 4",
            ),
            ("posterior_walkers", 8 <= self.posterior_walkers <= 10_000, "must be 8 to 10000"),
            ("posterior_evaluations", self.posterior_evaluations >= 1000, "must be >= 1000"),
            ("posterior_ess", 10 <= self.posterior_ess <= 1_000_000, "must be 10 to 1e6"),
            ("posterior_modes", 1 <= self.posterior_modes <= 10, "must be 1 to 10"),
            ("posterior_ensembles", 1 <= self.posterior_ensembles <= 16, "must be 1 to 16"),
            (
                "refine_evaluations",
                self.refine_evaluations == 0
                or self.refine_evaluations >= (self.refine_population or 8),
                "must be 0 (no refinement) or enough for one iteration (refine_population)",
            ),
        ]
        for name, ok, problem in checks:
            value = getattr(self, name)
            if isinstance(value, float) and not math.isfinite(value):
                raise InputError(name, f"must be finite, got {value}")
            if not ok:
                raise InputError(name, f"{problem}, got {value!r}")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def ensembles_for(self, genes: int) -> int:
        """The independent posterior ensembles of each basin for ``genes`` genes:
        posterior_ensembles, but only as many as give each at least 2 x genes + 2 of the
        basin's walkers (an ensemble move needs more walkers than dimensions)."""
        least = 2 * genes + 2
        return max(1, min(self.posterior_ensembles, max(self.posterior_walkers, least) // least))

    def walkers_for(self, genes: int) -> int:
        """The walkers of each posterior ensemble for ``genes`` genes: posterior_walkers
        (at least 2 x genes + 2) shared among :meth:`ensembles_for`, even."""
        total = max(self.posterior_walkers, 2 * genes + 2)
        walkers = -(-total // self.ensembles_for(genes))
        return walkers + walkers % 2

    def updated(self, **overrides: Any) -> SearchSettings:
        return replace(self, **{k: v for k, v in overrides.items() if v is not None})
