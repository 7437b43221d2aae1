"""The posterior of a reconstruction: the prior of the genes, the likelihood of the
evidence, and their product as one log-density a sampler can evaluate in batches.

- **Prior.** Every searched gene is uniform within its search bounds, or, where the bounds
  give a most likely value and a spread, normal about it with that standard deviation,
  truncated to the bounds. A gene whose range goes all the way round (a heading over a
  full turn, a collided part over the whole outline) has no bound: it wraps.
- **Likelihood.** Each evidence item is measured with an independent Gaussian error of its
  stated standard deviation (a rest point's in each coordinate, a crush depth's), so
  -2 log L = chi-square, the sum of the squared residuals in units of their sigma
  (:attr:`pymrecon.inference.evaluation.Evaluation.chi2`), up to a constant. A candidate
  whose impact is not physical, or whose vehicles are still moving at the time limit, has
  no rest positions: its likelihood is zero.

The log-posterior is -chi2 / 2 - sum(log sigma) + log prior, up to a constant (the sum
matters where a sigma depends on the candidate: the crush mismatches').
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pymrecon.inference.evaluation import Evaluation
from pymrecon.inference.genes import GeneSpace, period_of


@dataclass(frozen=True)
class Support:
    """Where the prior is not zero: the bounds of each gene, but for periodic genes (a
    range of a whole period or more: no bound; their values wrap into
    [low, low + period))."""

    low: NDArray[np.float64]
    high: NDArray[np.float64]
    period: NDArray[np.float64]  #: inf for a gene that does not wrap

    @classmethod
    def of(cls, space: GeneSpace) -> Support:
        return cls(space.low, space.high, np.array([period_of(space, n) for n in space.names]))

    @property
    def periodic(self) -> NDArray[np.bool_]:
        return np.isfinite(self.period) & (self.high - self.low >= self.period - 1e-9)

    def wrap(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Periodic genes wrapped into their range (the others unchanged)."""
        out = np.array(x, dtype=float)
        p = self.periodic
        if np.any(p):
            out[..., p] = self.low[p] + np.mod(out[..., p] - self.low[p], self.period[p])
        return out

    def inside(self, x: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether each vector (..., d) lies where the prior is not zero."""
        x = np.asarray(x, dtype=float)
        ok = ((x >= self.low) & (x <= self.high)) | self.periodic
        return np.all(ok, axis=-1) & np.all(np.isfinite(x), axis=-1)


@dataclass(frozen=True)
class Prior:
    """The prior of the searched genes (see the module's docstring)."""

    support: Support
    centre: NDArray[np.float64]  #: the normal's mean (the likely value), nan: uniform
    spread: NDArray[np.float64]  #: its standard deviation, nan: uniform

    @classmethod
    def of(cls, space: GeneSpace) -> Prior:
        centre = np.array(
            [g.likely if g.likely is not None and g.spread else np.nan for g in space.genes]
        )
        spread = np.array(
            [
                g.spread if not np.isnan(c) else np.nan
                for g, c in zip(space.genes, centre, strict=True)
            ],
            dtype=float,
        )
        return cls(Support.of(space), centre, spread)

    @property
    def normal(self) -> NDArray[np.bool_]:
        return ~np.isnan(self.centre)

    def log_density(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """log prior of each vector (..., d), up to a constant; -inf outside the support."""
        x = np.asarray(x, dtype=float)
        n = self.normal
        d = x[..., n] - self.centre[n]
        wraps = self.support.periodic[n]  # the nearer way round for a gene that wraps
        period = np.where(wraps, self.support.period[n], 1.0)  # no inf % inf
        d = np.where(wraps, (d + 0.5 * period) % period - 0.5 * period, d)
        z = d / self.spread[n]
        out = -0.5 * np.sum(z * z, axis=-1)
        return np.where(self.support.inside(x), out, -np.inf)

    def variance(self) -> NDArray[np.float64]:
        """Each gene's prior variance (the uniform's width^2 / 12, or the normal's
        spread^2 where it is narrower): how far the prior alone lets a gene go."""
        uniform = (self.support.high - self.support.low) ** 2 / 12.0
        return np.where(self.normal, np.fmin(self.spread**2, uniform), uniform)


@dataclass(frozen=True)
class LogPosterior:
    """log posterior = -chi2 / 2 + log prior (up to a constant); picklable."""

    prior: Prior

    def __call__(
        self, vectors: NDArray[np.float64], evaluations: Sequence[Evaluation]
    ) -> NDArray[np.float64]:
        chi2 = np.array([e.chi2 if e.at_rest else np.inf for e in evaluations], dtype=float)
        # the Gaussian's normalisation: the crush mismatches' sigmas vary with the candidate
        # (its stiffness and direction of force), the markers' are constant
        norm = np.array([math.fsum(math.log(s) for s in e.sigmas) for e in evaluations])
        return -0.5 * chi2 - norm + self.prior.log_density(np.asarray(vectors, dtype=float))

    def of_one(self, vector: Sequence[float], evaluation: Evaluation) -> float:
        return float(self([list(vector)], [evaluation])[0])  # type: ignore[arg-type]


#: The step of the finite differences of a sensitivity, as a fraction of each gene's range.
JACOBIAN_STEP = 1e-3


def jacobian(
    whitened: Callable[[list[list[float]]], NDArray[np.float64]],
    vector: Sequence[float],
    support: Support,
) -> NDArray[np.float64]:
    """The sensitivity of the whitened residuals (``whitened``: vectors -> (k, observations),
    NaN rows where a candidate has none) to each gene at ``vector``, per unit of the gene:
    central differences of JACOBIAN_STEP of its range, one-sided next to a bound or where a
    side has no rest positions, 0 where neither side has."""
    x0 = np.asarray(vector, dtype=float)
    h = JACOBIAN_STEP * (support.high - support.low)
    rows = [x0]
    for j in range(len(x0)):
        for sign in (1.0, -1.0):
            x = x0.copy()
            x[j] = x0[j] + sign * h[j]
            if not support.periodic[j]:
                x[j] = min(max(x[j], support.low[j]), support.high[j])
            rows.append(x)
    values = whitened([list(r) for r in rows])
    base = values[0]
    out = np.zeros((values.shape[1], len(x0)))
    for j in range(len(x0)):
        (xp, rp), (xm, rm) = (
            (rows[1 + 2 * j][j], values[1 + 2 * j]),
            (rows[2 + 2 * j][j], values[2 + 2 * j]),
        )
        pairs = [((xp, rp), (xm, rm)), ((xp, rp), (x0[j], base)), ((x0[j], base), (xm, rm))]
        for (xa, ra), (xb, rb) in pairs:
            if xa != xb and np.all(np.isfinite(ra)) and np.all(np.isfinite(rb)):
                out[:, j] = (ra - rb) / (xa - xb)
                break
    return out


def laplace_starts(
    vector: Sequence[float],
    jac: NDArray[np.float64],
    prior: Prior,
    walkers: int,
    rng: np.random.Generator,
    scale: float = 1.0,
) -> NDArray[np.float64]:
    """Starting walkers about a basin's best: drawn from the normal of the posterior's
    quadratic approximation there (precision J^T J from the evidence plus the prior's own,
    so that directions the evidence does not determine start as wide as the prior lets
    them), times ``scale``, each redrawn until it lies in the prior's support."""
    x0 = np.asarray(vector, dtype=float)
    precision = jac.T @ jac + np.diag(1.0 / prior.variance())
    cov = np.linalg.inv(precision)
    cov = 0.5 * (cov + cov.T)
    chol = np.linalg.cholesky(cov + 1e-15 * np.diag(np.diag(cov)) + 1e-300 * np.eye(len(x0)))
    out = np.empty((walkers, len(x0)))
    for w in range(walkers):
        for _ in range(100):
            x = x0 + scale * chol @ rng.standard_normal(len(x0))
            if prior.support.inside(x):
                break
        else:
            x = np.clip(x, prior.support.low, prior.support.high)
        out[w] = x
    return out
