"""Why no candidate within the bounds is a physical impact, in terms of the bounds.

Used when a search finds no physical candidate in its initial population (after the
repair's redraws): rather than ranking non-physical candidates only, the run stops and
names the bounds to change. Candidates are drawn within the bounds (a generator of its
own: the search's is untouched) and their impacts tallied by reason; then each quantity in
turn is given its whole physical range, the others kept within their bounds, and those
that let physical impacts appear are named.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np

from pymrecon.core.impact import IMPACT_STATUS_TEXT, ImpactStatus
from pymrecon.inference.genes import Gene, GeneSpace
from pymrecon.model.quantities import gene_field
from pymrecon.model.scenario import Scenario
from pymrecon.physics.crash import collide_many

#: The whole physical range of each quantity that decides whether an impact is physical
#: (the collision place does not: moving it moves the whole crash; nor does stiffness).
PHYSICAL_RANGES = {
    "speed_kmh": (0.0, 250.0),
    "heading_deg": (-180.0, 180.0),
    "sideslip_deg": (-90.0, 90.0),
    "yaw_rate_degps": (-360.0, 360.0),
    "restitution": (0.0, 1.0),
    "impulse_ratio": (-1.0, 1.0),
}
SAMPLES = 2000


def _statuses(scenario: Scenario, space: GeneSpace, vectors: np.ndarray) -> list[ImpactStatus]:
    decoded = [space.decode(v) for v in vectors]
    crashes = collide_many(scenario.pair_vehicles, [p for p, _ in decoded], [i for _, i in decoded])
    return [c.status for c in crashes]


def _widened(space: GeneSpace, name: str, low: float, high: float) -> GeneSpace:
    genes = [g for g in space.genes if g.name != name] + [Gene(name, low, high)]
    fixed = {k: v for k, v in space.fixed.items() if k != name}
    return replace(space, genes=tuple(genes), fixed=fixed)


def _draw(space: GeneSpace, rng: np.random.Generator, n: int) -> np.ndarray:
    return space.low + rng.random((n, len(space))) * (space.high - space.low)


def explain_no_physical_impact(scenario: Scenario, space: GeneSpace, seed: int = 0) -> str:
    """One sentence: what is wrong with the impacts the bounds allow, and which bounds to
    widen ('' if physical impacts are not rare after all)."""
    rng = np.random.default_rng(seed % 2**32)
    statuses = _statuses(scenario, space, _draw(space, rng, SAMPLES))
    physical = sum(s == ImpactStatus.OK for s in statuses)
    counts = Counter(s for s in statuses if s != ImpactStatus.OK)
    reasons = "; ".join(
        f"{100 * c / SAMPLES:.0f} %: {IMPACT_STATUS_TEXT[s]}" for s, c in counts.most_common(3)
    )
    bounds = scenario.search.bounds if scenario.search else {}
    fixed = [n for n in sorted(space.fixed) if n in bounds or n in ("restitution", "impulse_ratio")]
    helps = []
    for name in (*space.names, *fixed):
        if name.partition(".")[0] in space.others:
            continue  # a vehicle outside the primary impact: it does not change the impact
        quantity = name.rpartition(".")[2]
        if quantity == "part_m":
            key = name.partition(".")[0]
            low, high = 0.0, space.perimeters_m[key]
        elif quantity in PHYSICAL_RANGES:
            low, high = PHYSICAL_RANGES[quantity]
        else:
            continue
        wide = _widened(space, name, low, high)
        if any(s == ImpactStatus.OK for s in _statuses(scenario, wide, _draw(wide, rng, 500))):
            if name in space.names:
                helps.append(f"search.bounds.{gene_field(name)}")
            else:
                helps.append(f"{gene_field(name)} (fixed at {space.fixed[name]:g})")
    text = (
        f"{physical} of {SAMPLES} impacts drawn within the bounds are physical ({reasons})"
        if physical
        else f"no impact within the bounds is physical ({reasons})"
    )
    if helps:
        text += "; widening one of these would allow physical impacts: " + ", ".join(helps)
    else:
        text += "; no single bound is to blame: check the headings, collided parts and speeds"
    return text
