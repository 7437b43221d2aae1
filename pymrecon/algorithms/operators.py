"""Genetic operators that respect the bounds of every gene.

Out-of-bounds values are reflected back into the interval (bounce-back), not clipped:
clipping piles individuals on the bounds. All randomness comes from the ``rng`` passed in
(the search seeds one ``random.Random``), so runs are reproducible.
"""

from __future__ import annotations

import math
import random
from collections.abc import MutableSequence, Sequence


def reflect(value: float, low: float, high: float) -> float:
    """Fold ``value`` back into [low, high] by reflection at the bounds."""
    if low == high:
        return low
    if low <= value <= high:
        return value
    width = high - low
    t = math.fmod(value - low, 2.0 * width)
    if t < 0:
        t += 2.0 * width
    folded = low + (t if t <= width else 2.0 * width - t)
    return min(max(folded, low), high)  # rounding at the ends


def mutate_gaussian_bounded(
    individual: MutableSequence[float],
    low: Sequence[float],
    high: Sequence[float],
    sigma_fraction: float,
    probability: float,
    rng: random.Random,
) -> MutableSequence[float]:
    """Add N(0, (sigma_fraction * width)^2) to each gene with ``probability`` (at least one
    gene always mutates), reflecting into the bounds. In place; returns the individual."""
    n = len(individual)
    chosen = [rng.random() < probability for _ in range(n)]
    if not any(chosen):
        chosen[rng.randrange(n)] = True
    for i in range(n):
        if chosen[i]:
            width = high[i] - low[i]
            individual[i] = reflect(
                individual[i] + rng.gauss(0.0, sigma_fraction * width), low[i], high[i]
            )
    return individual


def crossover_blend_bounded(
    ind1: MutableSequence[float],
    ind2: MutableSequence[float],
    low: Sequence[float],
    high: Sequence[float],
    alpha: float,
    rng: random.Random,
) -> tuple[MutableSequence[float], MutableSequence[float]]:
    """BLX-alpha: each child gene is drawn on the parents' segment extended by ``alpha`` of
    its length on both sides, reflected into the bounds (alpha = 0 is the paper's
    intermediate crossover, always inside). In place; returns both children."""
    for i, (x1, x2) in enumerate(zip(ind1, ind2, strict=True)):
        b1 = rng.uniform(-alpha, 1.0 + alpha)
        b2 = rng.uniform(-alpha, 1.0 + alpha)
        ind1[i] = reflect(x1 + b1 * (x2 - x1), low[i], high[i])
        ind2[i] = reflect(x2 + b2 * (x1 - x2), low[i], high[i])
    return ind1, ind2


def initial_value(
    low: float, high: float, likely: float | None, spread: float | None, rng: random.Random
) -> float:
    """Uniform in the bounds, or normal about the most likely value, reflected inside."""
    if likely is None:
        return rng.uniform(low, high)
    sd = spread if spread is not None else (high - low) / 6.0
    return reflect(rng.gauss(likely, sd), low, high)
