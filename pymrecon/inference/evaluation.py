"""The evaluation of one candidate: a record of what its simulation says, not one number.

A candidate (a gene vector) goes through the impact and the motion to rest; its
:class:`Evaluation` holds

- the **residuals**: one entry per evidence component, each in its own unit and named
  (``A.front_mm``: the distance of vehicle A's simulated front marker from its measured
  rest position, mm; with crush evidence ``crush_energy_kj``, the energy the impact
  dissipates minus the crush energy of both vehicles, kJ, and ``crush_force_kn``, the
  difference of the two vehicles' peak crush forces, kN); then those of the evidence
  beyond the rest positions (``impact_point_mm``, ``A.mark1.FL_mm``, ``A.edr_speed_kmh``,
  ...: :mod:`pymrecon.inference.extra`); a marker not measured has none;
- the **constraint violation**: 0 when the impact is physical, > 0 (how far from physical:
  :func:`pymrecon.inference.problem.infeasibility`) when it is not, and its **reason**;
- whether the vehicles were still moving at the time limit (their positions are then no
  rest positions);
- the **objective**: one number computed from the residuals by an :class:`Objective`
  (the paper's fitness in mm, :class:`PaperFitness`; a likelihood can be another);
- the gene vector the evaluation **moved** the candidate to (placement), if it did.

Candidates are ranked by :attr:`Evaluation.rank`, the tuple (tier, violation, objective)
compared lexicographically, smaller first: every physical candidate that came to rest
(tier 0) by its objective, then every physical candidate still moving at the time limit
(tier 1) by its objective, then every candidate whose impact is not physical (tier 2) by
its violation. The record is plain, frozen and picklable: worker processes send it back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

#: The two marker points of every vehicle (the centres of its front and rear faces).
MARKERS = ("front", "rear")
#: Names of the crush residuals, in their place after the markers' (kJ, then kN).
CRUSH_RESIDUALS = ("crush_energy_kj", "crush_force_kn")
#: The reason of a physical candidate still moving at the time limit.
TIME_LIMIT = "time limit"

#: Rank tiers (the first entry of :attr:`Evaluation.rank`).
AT_REST, STILL_MOVING, NOT_PHYSICAL = 0, 1, 2
#: The violation of an impact that is not physical although the measure of how far it is
#: from physical gives 0 (a closing speed of exactly 0, say): the smallest positive float,
#: so that ``violation > 0`` says "not physical" and no other ranking changes.
MIN_VIOLATION = math.ulp(0.0)


def residual_names(
    vehicles: Sequence[str],
    crush: bool,
    measured: Sequence[bool] | None = None,
    extra: Sequence[str] = (),
) -> tuple[str, ...]:
    """The residual components of a scenario with these vehicle names (in order), with
    crush evidence or not: each measured marker (``measured``: which of the 2N were; None:
    all), the crush mismatches, then the ``extra`` evidence's (pymrecon.inference.extra)."""
    names = tuple(f"{key}.{marker}_mm" for key in vehicles for marker in MARKERS)
    if measured is not None:
        names = tuple(n for n, m in zip(names, measured, strict=True) if m)
    return names + (CRUSH_RESIDUALS if crush else ()) + tuple(extra)


Rank = tuple[int, float, float]


@dataclass(frozen=True, slots=True)
class Evaluation:
    """What the forward model says of one candidate (see the module's docstring).

    Invariants: ``residuals`` has one entry per ``residual_names`` entry when the impact
    is physical and both are empty when it is not; ``violation`` is 0 exactly when the
    impact is physical, and then ``objective`` is finite and >= 0, else it is +inf and
    ``time_limit_reached`` is False; ``reason`` is "" for a physical candidate at rest,
    :data:`TIME_LIMIT` for one still moving, else why its impact is not physical.
    """

    residual_names: tuple[str, ...]
    residuals: tuple[float, ...]
    violation: float
    reason: str
    time_limit_reached: bool
    objective: float
    #: The gene vector the evaluation moved the candidate to (placement), else None.
    moved: tuple[float, ...] | None = None
    #: The measurement uncertainty (standard deviation) of each residual, in its unit: of
    #: each coordinate of a marker point, and of each crush mismatch. Empty when the impact
    #: is not physical.
    sigmas: tuple[float, ...] = ()

    @classmethod
    def physical_rest(
        cls,
        names: tuple[str, ...],
        residuals: Sequence[float],
        objective: Objective,
        time_limit_reached: bool,
        moved: Sequence[float] | None = None,
        sigmas: Sequence[float] = (),
    ) -> Evaluation:
        """A physical candidate: its residuals and the objective computed from them."""
        values = tuple(float(r) for r in residuals)
        return cls(
            names,
            values,
            0.0,
            TIME_LIMIT if time_limit_reached else "",
            bool(time_limit_reached),
            objective(values),
            None if moved is None else tuple(float(x) for x in moved),
            tuple(float(x) for x in sigmas),
        )

    @property
    def chi2(self) -> float:
        """The sum of the squared residuals in units of their uncertainty: -2 log of the
        Gaussian likelihood, up to a constant (a marker's residual is its distance, so its
        term covers both coordinates); +inf when the impact is not physical or the record
        has no uncertainties."""
        if not self.physical or len(self.sigmas) != len(self.residuals):
            return math.inf
        return math.fsum((r / s) ** 2 for r, s in zip(self.residuals, self.sigmas, strict=True))

    @classmethod
    def not_physical(cls, violation: float, reason: str) -> Evaluation:
        """A candidate whose impact is not physical: no motion, no residuals."""
        return cls((), (), max(float(violation), MIN_VIOLATION), reason, False, math.inf)

    @property
    def physical(self) -> bool:
        """Whether the candidate's impact is physical (its vehicles may still be moving)."""
        return self.violation == 0.0

    @property
    def at_rest(self) -> bool:
        """Physical and come to rest: its objective is a fitness of rest positions."""
        return self.violation == 0.0 and not self.time_limit_reached

    @property
    def tier(self) -> int:
        if self.violation > 0.0:
            return NOT_PHYSICAL
        return STILL_MOVING if self.time_limit_reached else AT_REST

    @property
    def rank(self) -> Rank:
        """(tier, violation, objective): the smaller, the better (lexicographic)."""
        return (self.tier, self.violation, self.objective)

    def residual(self, name: str) -> float:
        """One residual component by name (KeyError when the record has none of it)."""
        try:
            return self.residuals[self.residual_names.index(name)]
        except ValueError:
            raise KeyError(name) from None

    # -- plain JSON-ready form (checkpoints); the names are stored once, beside ------------

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (no NaN, no infinity): the objective of a candidate that is
        not physical is written as None."""
        return {
            "objective": self.objective if self.physical else None,
            "violation": self.violation,
            "reason": self.reason,
            "time_limit": self.time_limit_reached,
            "residuals": list(self.residuals),
            "moved": None if self.moved is None else list(self.moved),
            "sigmas": list(self.sigmas),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any], names: tuple[str, ...]) -> Evaluation:
        """The record :meth:`to_json` wrote (``names``: the problem's residual names)."""
        physical = data["violation"] == 0
        moved = data["moved"]
        return cls(
            names if physical else (),
            tuple(float(r) for r in data["residuals"]),
            float(data["violation"]),
            str(data["reason"]),
            bool(data["time_limit"]),
            float(data["objective"]) if physical else math.inf,
            None if moved is None else tuple(float(x) for x in moved),
            tuple(float(x) for x in data["sigmas"]),
        )


def rank_row(rank: Rank) -> list[Any]:
    """A rank as JSON: [objective or None (not physical), violation, time limit reached]."""
    tier, violation, objective = rank
    return [objective if tier != NOT_PHYSICAL else None, violation, tier == STILL_MOVING]


def rank_of_row(row: Sequence[Any]) -> Rank:
    """The rank :func:`rank_row` wrote."""
    objective, violation, time_limit = row
    if violation > 0:
        return (NOT_PHYSICAL, float(violation), math.inf)
    return (STILL_MOVING if time_limit else AT_REST, 0.0, float(objective))


def best_objective(rank: Rank) -> float | None:
    """The objective of a rank that came to rest (a fitness of rest positions), else None."""
    return rank[2] if rank[0] == AT_REST else None


class Objective(Protocol):
    """One number from a candidate's residuals (in the order of its residual names); the
    search minimises it among the physical candidates. Must be picklable."""

    #: What the number is ("fitness"), and its unit ("mm").
    name: str
    unit: str

    def __call__(self, residuals: Sequence[float]) -> float: ...


@dataclass(frozen=True)
class PaperFitness:
    """The paper's evaluation function, mm: the root of the sum of the squared marker
    distances (the first ``markers`` residuals, mm); with crush evidence combined with the
    energy term, weight (mm/kJ) x |energy mismatch| (kJ), itself combined with the force
    term, force weight (mm/kN) x |force mismatch| (kN), where that weight is not 0:
    ``hypot(rest, hypot(energy, force))``, the crush terms left out where they are 0.

    Evidence beyond the rest positions (the residuals after the crush's, with their
    ``extra_sigmas``) joins at the scale of the rest markers: ``extra_scale_mm`` (their
    mean uncertainty, mm) x the root of the sum of its squared normalised residuals, so a
    residual of one sigma weighs as one sigma of a rest point. Without it the fitness is
    the paper's."""

    markers: int  #: marker residuals (2 per vehicle), first in the residual vector
    crush: bool = False  #: the crush residuals follow the markers
    energy_weight_mm_per_kj: float = 0.0
    force_weight_mm_per_kn: float = 0.0
    name: str = "fitness"
    unit: str = "mm"
    extra_sigmas: tuple[float, ...] = ()  #: of the residuals after the crush's
    extra_scale_mm: float = 50.0

    def rest_mm(self, residuals: Sequence[float]) -> float:
        """The rest-position part alone, mm."""
        return math.sqrt(sum(d * d for d in residuals[: self.markers]))

    def crush_mm(self, energy_kj: float, force_kn: float) -> float:
        """The crush part alone, mm, from the energy (kJ) and force (kN) mismatches."""
        energy_mm = self.energy_weight_mm_per_kj * abs(energy_kj)
        if not self.force_weight_mm_per_kn:
            return energy_mm
        return math.hypot(energy_mm, self.force_weight_mm_per_kn * abs(force_kn))

    def extra_mm(self, residuals: Sequence[float]) -> float:
        """The part of the evidence beyond rest and crush, mm (0 without it)."""
        if not self.extra_sigmas:
            return 0.0
        first = self.markers + (2 if self.crush else 0)
        values = residuals[first : first + len(self.extra_sigmas)]
        return self.extra_scale_mm * math.sqrt(
            math.fsum((r / s) ** 2 for r, s in zip(values, self.extra_sigmas, strict=True))
        )

    def __call__(self, residuals: Sequence[float]) -> float:
        rest = self.rest_mm(residuals)
        if self.crush:
            crush = self.crush_mm(residuals[self.markers], residuals[self.markers + 1])
            rest = math.hypot(rest, crush) if crush else rest
        extra = self.extra_mm(residuals)
        return math.hypot(rest, extra) if extra else rest
