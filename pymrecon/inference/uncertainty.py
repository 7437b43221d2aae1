"""The uncertainty of a reconstruction as plain data: posterior samples, the intervals and
probabilities drawn from them, the sampler's diagnostics, the identifiability diagnosis
and the warnings that apply. Built by pymrecon.reconstruction; written by
pymrecon.io.results; drawn by pymrecon.plot.posterior."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pymrecon.core.crush import energy_equivalent_speed_mps, principal_direction_of_force
from pymrecon.forward import candidate_pairs
from pymrecon.inference.genes import period_of
from pymrecon.inference.posterior import Support
from pymrecon.model.quantities import unit_of
from pymrecon.physics.crash import collide_many
from pymrecon.units import mps_to_kmh, wrap_deg

if TYPE_CHECKING:
    from pymrecon.inference.problem import ReconstructionProblem


@dataclass(frozen=True)
class Uncertainty:
    """The posterior of a reconstruction.

    ``samples`` (n, len(names)) holds one posterior sample a row, in physical units: its
    first ``genes`` columns are a gene vector in the order of the gene space (what
    ``GeneSpace.decode`` takes), the others derived quantities (delta-V, closing speed, ...).
    ``mode`` (n,) numbers the mode each sample belongs to (0: the best fit's).
    ``intervals`` maps every quantity a user may quote ("A.speed_kmh", "A.delta_v_kmh",
    "closing_speed_kmh", ...) to ``{"p05", "p50", "p95", "unit"}``, and is empty when the
    sampler did not converge (``converged`` False: no interval is reported then, see
    ``warnings``). ``probabilities`` maps "A.speed_kmh>50" to the posterior probability.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    genes: int  #: the first ``genes`` names are the searched genes
    samples: NDArray[np.float64]
    mode: NDArray[np.int64]
    intervals: dict[str, dict[str, Any]]
    probabilities: dict[str, float]
    diagnostics: dict[str, Any]
    identifiability: dict[str, Any]
    warnings: tuple[str, ...] = ()
    converged: bool = False
    #: Seconds the sampling took (not part of the result proper: it varies run to run).
    wall_time_s: float = 0.0
    #: The noise the likelihood assumed, by residual name, in the residual's unit.
    noise: dict[str, float] = field(default_factory=dict)

    @property
    def gene_names(self) -> tuple[str, ...]:
        return self.names[: self.genes]

    @property
    def gene_samples(self) -> NDArray[np.float64]:
        """(n, genes): one gene vector a sample."""
        return self.samples[:, : self.genes]

    def column(self, name: str) -> NDArray[np.float64]:
        """The samples of one quantity by name."""
        return self.samples[:, self.names.index(name)]


# -- from posterior samples to what a user quotes -----------------------------------------

#: The credible interval reported: its lower and upper percentiles (90 %), and the median.
PERCENTILES = (5.0, 50.0, 95.0)
#: An interval reaches a bound when the posterior density within EDGE_FRACTION of the range
#: from it is at least EDGE_DENSITY of the interval's mean density (a flat posterior cut by
#: the bound: 1; a normal whose 5 % point sits on the bound: ~0.4; 3 sigma away: ~0.02).
EDGE_FRACTION = 0.02
EDGE_DENSITY = 0.1
#: A mode whose best log-posterior is this much below the best mode's holds a negligible
#: share of the posterior (e^-10 at equal volume): it is set aside, and said so.
NEGLIGIBLE_MODE = 10.0
#: A hall-of-fame candidate disagrees with the posterior when a gene lies further outside
#: the samples' 0.5-99.5 % range than this fraction of the range.
DISAGREE_MARGIN = 0.1
#: The chi-square test of the best fit: warn when its p-value is below this.
FIT_P_VALUE = 1e-3


def circular_about(values: NDArray[np.float64], period: float) -> NDArray[np.float64]:
    """Values of a quantity that wraps (degrees: period 360), unwrapped to within half a
    period of their circular mean, so that percentiles of a spread across the wrap point
    are those of one interval."""
    if not np.isfinite(period) or len(values) == 0:
        return values
    angle = 2.0 * np.pi * values / period
    mean = np.arctan2(np.mean(np.sin(angle)), np.mean(np.cos(angle))) * period / (2.0 * np.pi)
    return mean + (values - mean + 0.5 * period) % period - 0.5 * period


def interval(
    values: NDArray[np.float64], unit: str, period: float = np.inf, low: float | None = None
) -> dict[str, Any]:
    """Median and 90 % credible interval of samples: {"p05", "p50", "p95", "unit"}. Of a
    quantity that wraps (``period``), the percentiles are taken about the circular mean,
    and the ends wrapped back: an angle to (-180, 180], any other into [low, low + period)
    (a collided part round the whole outline)."""
    x = circular_about(np.asarray(values, dtype=float), period)
    p05, p50, p95 = (float(v) for v in np.percentile(x, PERCENTILES))
    if period == 360.0 and low is None:
        p05, p50, p95 = (wrap_deg(v) for v in (p05, p50, p95))
    elif np.isfinite(period):
        start = 0.0 if low is None else low
        p05, p50, p95 = (start + (v - start) % period for v in (p05, p50, p95))
    return {"p05": p05, "p50": p50, "p95": p95, "unit": unit}


def same_mode(a: NDArray[np.float64], b: NDArray[np.float64], scale: NDArray[np.float64]) -> bool:
    """Whether two sets of samples (n, d) sample one mode: each set's median lies within
    the other's 1-99 % range in every gene (``scale``: widths, to ignore fixed genes)."""
    live = scale > 0
    lo_a, med_a, hi_a = np.percentile(a[:, live], (1, 50, 99), axis=0)
    lo_b, med_b, hi_b = np.percentile(b[:, live], (1, 50, 99), axis=0)
    return bool(
        np.all((med_a >= lo_b) & (med_a <= hi_b)) and np.all((med_b >= lo_a) & (med_b <= hi_a))
    )


def modes_of(
    kept: NDArray[np.float64], log_probs: NDArray[np.float64], scale: NDArray[np.float64]
) -> list[list[int]]:
    """Which ensembles sample the same mode: groups of ensemble indices (the group of the
    best log-posterior first). ``kept`` (steps, E, W, d), ``log_probs`` (steps, E, W)."""
    e = kept.shape[1]
    flat = [kept[:, i].reshape(-1, kept.shape[-1]) for i in range(e)]
    parent = list(range(e))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(e):
        for j in range(i + 1, e):
            if root(i) != root(j) and same_mode(flat[i], flat[j], scale):
                parent[root(j)] = root(i)
    groups: dict[int, list[int]] = {}
    for i in range(e):
        groups.setdefault(root(i), []).append(i)
    best = [float(np.max(log_probs[:, g])) for g in groups.values()]
    order = np.argsort(best)[::-1]
    values = list(groups.values())
    return [values[k] for k in order]


def mode_weights(
    chain: Chain, modes: list[list[int]], widths: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Each mode's share of the posterior (summing to 1), from a normal approximation of
    it: its highest density times the square root of the determinant of its samples'
    covariance (genes scaled by their ranges). Rough, but it tells a mode that holds a
    trace of the posterior from one that holds half of it."""
    scale = np.where(widths > 0, widths, 1.0)
    logs = []
    for group in modes:
        x = chain.kept[:, group].reshape(-1, chain.kept.shape[-1]) / scale
        lp = float(np.max(chain.log_probs[:, group]))
        sign, logdet = np.linalg.slogdet(np.atleast_2d(np.cov(x.T)))
        logs.append(lp + 0.5 * logdet if sign > 0 else -np.inf)
    logs_a = np.array(logs)
    if not np.any(np.isfinite(logs_a)):
        return np.full(len(modes), 1.0 / len(modes))
    w = np.exp(logs_a - np.max(logs_a))
    return w / w.sum()


def derived_quantities(
    problem: ReconstructionProblem, vectors: NDArray[np.float64]
) -> tuple[list[str], list[str], NDArray[np.float64]]:
    """What follows from each gene vector's impact (no motion is simulated): for each
    vehicle of the primary impact its delta-V (km/h) and principal direction of force
    (deg, vehicle frame), with crush evidence its crush energy (kJ) and energy equivalent
    speed (km/h); the closing speed of the contact point (km/h) and the energy the impact
    dissipates (kJ). Returns names, units and the values (n, quantities); NaN where a
    vector's impact is not physical."""
    scenario, space = problem.scenario, problem.space
    pair = scenario.pair
    names, units = [], []
    for key in pair:
        names += [f"{key}.delta_v_kmh", f"{key}.pdof_deg"]
        units += ["km/h", "deg"]
        if scenario.crush is not None:
            names += [f"{key}.crush_energy_kj", f"{key}.ees_kmh"]
            units += ["kJ", "km/h"]
    names += ["closing_speed_kmh", "energy_dissipated_kj"]
    units += ["km/h", "kJ"]
    out = np.full((len(vectors), len(names)), np.nan)
    if len(vectors) == 0:
        return names, units, out
    decoded = [space.decode(v) for v in vectors]
    inputs = [space.inputs(v) for v in vectors]
    pairs = candidate_pairs(scenario, inputs)
    crashes = collide_many(
        scenario.pair_vehicles, [d[0] for d in decoded], [d[1] for d in decoded], pairs
    )
    for i, (crash, vector) in enumerate(zip(crashes, vectors, strict=True)):
        if not crash.feasible:
            continue
        row: list[float] = []
        both = problem.crush(list(vector), crash)
        vehicles = pairs[i] if pairs is not None else scenario.pair_vehicles
        for k, (vc, vehicle) in enumerate(zip(crash.vehicles(), vehicles, strict=True)):
            row += [
                mps_to_kmh(float(np.hypot(*vc.delta_v_mps))),
                principal_direction_of_force(vc.delta_v_mps, vc.heading_rad)[0],
            ]
            if both is not None:
                energy = both[k].energy_j
                ees = energy_equivalent_speed_mps(energy, vehicle.mass_kg)
                row += [energy / 1000.0, mps_to_kmh(ees)]
        row += [
            mps_to_kmh(abs(float(crash.solution.closing_speed))),
            crash.energy_dissipated_j / 1000.0,
        ]
        out[i] = row
    return names, units, out


#: :func:`derived_quantities`, or anything that computes the same.
Derive = Callable[
    ["ReconstructionProblem", NDArray[np.float64]],
    tuple[list[str], list[str], NDArray[np.float64]],
]

#: At most this many posterior samples are kept (evenly thinned), written and summarised.
MAX_SAMPLES = 10_000


@dataclass(frozen=True)
class Chain:
    """What the sampler hands over: the kept chain (steps, E ensembles, W walkers, d) and
    its log-posteriors (steps, E, W), the autocorrelation time of each gene per ensemble
    (E, d), in steps, the acceptance fraction of each walker (E, W), and how it ended."""

    kept: NDArray[np.float64]
    log_probs: NDArray[np.float64]
    tau: NDArray[np.float64]
    acceptance: NDArray[np.float64]
    converged: bool
    stop_reason: str
    steps: int  #: every step, burn-in included
    evaluations: int
    tau_multiple: float
    ess_target: float
    wall_time_s: float
    budget: int


def fit_p_value(chi2: float, dof: int) -> float:
    """P(chi-square with ``dof`` degrees of freedom >= chi2): the regularised upper
    incomplete gamma function Q(dof/2, chi2/2) in closed form (a finite sum for an even
    ``dof``; erfc plus one for an odd one)."""
    if not math.isfinite(chi2):
        return 0.0
    if chi2 <= 0:
        return 1.0
    x = 0.5 * chi2
    if dof % 2 == 0:
        term, total = 1.0, 1.0
        for k in range(1, dof // 2):
            term *= x / k
            total += term
        return min(1.0, math.exp(-x) * total)
    total = math.erfc(math.sqrt(x))
    term = math.sqrt(x) / math.gamma(1.5)
    for k in range(1, (dof - 1) // 2 + 1):
        if k > 1:
            term *= x / (k - 0.5)
        total += math.exp(-x) * term
    return min(1.0, total)


def summarise(
    problem: ReconstructionProblem,
    chain: Chain,
    hall_of_fame: list[tuple[NDArray[np.float64], float, float]],
    identifiability: dict[str, Any],
    speed_limits: dict[str, float] | None = None,
    derive: Derive | None = None,
) -> Uncertainty:
    """The :class:`Uncertainty` of a sampled posterior. ``hall_of_fame``: the search's best
    candidates as (gene vector, log-posterior, chi2), the best first. ``derive``: how the
    :func:`derived_quantities` of the samples are computed (default: here; a runner's
    workers may share them out, each vector's values being its own)."""
    space = problem.space
    names = list(space.names)
    widths = space.high - space.low
    periods = np.array([period_of(space, n) for n in names])
    round_all = Support.of(space).periodic  # genes searched all the way round: no bound
    e = chain.kept.shape[1]
    modes = modes_of(chain.kept, chain.log_probs, widths)
    best_lp = [float(np.max(chain.log_probs[:, g])) for g in modes]
    weights = mode_weights(chain, modes, widths)
    kept_modes = [
        g for g, lp in zip(modes, best_lp, strict=True) if lp >= best_lp[0] - NEGLIGIBLE_MODE
    ]
    # each mode kept gets the same share of the samples: its weight is only estimated
    # (mode_weights), so the intervals span every mode in full (conservative)
    per_mode = min(len(g) for g in kept_modes) * chain.kept.shape[0] * chain.kept.shape[2]
    pooled, labels = [], []
    for m, group in enumerate(kept_modes):
        x = chain.kept[:, group].reshape(-1, len(names))
        pooled.append(x[np.linspace(0, len(x) - 1, per_mode).round().astype(int)])
        labels.append(np.full(per_mode, m))
    samples = np.concatenate(pooled)
    mode = np.concatenate(labels)
    if len(samples) > MAX_SAMPLES:
        rows = np.linspace(0, len(samples) - 1, MAX_SAMPLES).round().astype(int)
        samples, mode = samples[rows], mode[rows]
    d_names, d_units, derived = (derived_quantities if derive is None else derive)(problem, samples)
    all_names = tuple(names + d_names)
    units = tuple([unit_of(n) for n in names] + d_units)
    table = np.concatenate([samples, derived], axis=1)

    tau = np.max(chain.tau, axis=0)
    kept_steps = chain.kept.shape[0]
    ess = np.sum(chain.kept.shape[2] * kept_steps / chain.tau, axis=0)
    speeds = [i for i, n in enumerate(names) if n.endswith(".speed_kmh")]
    watched = speeds or list(range(len(names)))
    warnings: list[str] = []
    converged = chain.converged
    intervals: dict[str, dict[str, Any]] = {}
    probabilities: dict[str, float] = {}
    if converged:
        for i, name in enumerate(all_names):
            column = table[:, i]
            column = column[np.isfinite(column)]
            if len(column) == 0:
                continue
            low = None
            if i >= len(names):  # a derived angle
                period = 360.0 if name.endswith("_deg") else np.inf
            elif round_all[i]:  # round the whole turn or outline
                period, low = float(periods[i]), float(space.low[i])
            else:  # within its bounds: a heading's ends wrapped, a part's as they are
                period = 360.0 if periods[i] == 360.0 else np.inf
            intervals[name] = interval(column, units[i], period, low)
        for key in ("restitution", "impulse_ratio"):
            if key not in intervals and key in space.fixed:
                v = float(space.fixed[key])
                intervals[key] = {"p05": v, "p50": v, "p95": v, "unit": "", "fixed": True}
        for vehicle, limit in (speed_limits or {}).items():
            name = f"{vehicle}.speed_kmh"
            column = table[:, all_names.index(name)]
            probabilities[f"{name}>{limit:g}"] = float(np.mean(column > limit))
        for i, name in enumerate(names):
            if round_all[i]:
                continue
            x = samples[:, i]
            lo, hi = np.percentile(x, (5, 95))
            edge = EDGE_FRACTION * widths[i]
            core = 0.9 / max(hi - lo, 1e-12 * widths[i])  # the mean density of the interval
            cut = []
            for value, bound, side in ((lo, space.low[i], "low"), (hi, space.high[i], "high")):
                near = np.mean(np.abs(x - bound) <= edge) / edge
                if near >= EDGE_DENSITY * core:
                    cut.append((value, bound, side))
            if cut:
                unit = f" {unit_of(name)}".rstrip()
                sides = " and ".join(f"{side} ({bound:g}{unit})" for _, bound, side in cut)
                ends = ", ".join(f"{value:.4g}{unit}" for value, _, _ in cut)
                warnings.append(
                    f"{name}: the posterior is cut off by its {sides} search bound"
                    f"{'s' if len(cut) > 1 else ''} (interval end {ends}): the bounds, not the "
                    "evidence, decide it; widen them if the case allows"
                )
    else:
        worst = int(np.argmax(tau))
        least = float(np.min(ess[watched]))
        if np.isfinite(tau[worst]) and least > 0:
            ratio = kept_steps / tau[worst]
            factor = max(chain.tau_multiple / ratio, chain.ess_target / least, 1.0)
            more = int(math.ceil(factor * chain.evaluations / 1000.0) * 1000)
            length = (
                f"its kept chain of {kept_steps} steps is {ratio:.0f} autocorrelation times "
                f"of {names[worst]} long ({chain.tau_multiple:g} needed), and the smallest "
                f"effective sample size of a speed is {least:.0f} (target "
                f"{chain.ess_target:g})"
            )
            advice = f"Raise posterior_evaluations to about {more} (--posterior-evaluations)"
        else:
            length = (
                f"its kept chain of {kept_steps} steps is too short, or a gene's walkers too "
                f"stuck ({names[worst]}), to estimate an autocorrelation time"
            )
            advice = "Raise posterior_evaluations several times (--posterior-evaluations)"
        warnings.append(
            f"the posterior did not converge ({chain.stop_reason}, {chain.evaluations} "
            f"evaluations): {length}; no interval is reported. {advice}, or narrow the bounds"
        )
    if float(np.mean(chain.acceptance)) < 0.05:
        warnings.append(
            f"the sampler accepted only {100 * float(np.mean(chain.acceptance)):.1f} % of its "
            "moves: the posterior is very narrow or curved; its samples may not explore it"
        )

    # the fit against the stated noise
    best_chi2 = min(c for _, _, c in hall_of_fame)
    rank = int(identifiability.get("rank", len(names)))
    dof = max(problem.observations - rank, 1)
    p_fit = fit_p_value(best_chi2, dof)
    if p_fit < FIT_P_VALUE:
        warnings.append(
            f"the best fit is worse than the stated noise allows: chi-square {best_chi2:.1f} "
            f"for {dof} degree(s) of freedom (p = {p_fit:.1e}); the evidence and the model "
            "disagree, or the stated uncertainties are too small, and the intervals are too "
            "narrow"
        )
    mode_rows = []
    for group in modes:
        x = chain.kept[:, group].reshape(-1, len(names))
        row = {
            "ensembles": [int(g) for g in group],
            "best_log_posterior": float(np.max(chain.log_probs[:, group])),
            "kept": group in kept_modes,
            "weight": float(weights[modes.index(group)]),
            "medians": {n: float(v) for n, v in zip(names, np.median(x, axis=0), strict=True)},
        }
        mode_rows.append(row)
    if len(kept_modes) > 1:
        what = "; ".join(
            f"{100 * r['weight']:.0f} %: "
            + ", ".join(f"{names[i]} {r['medians'][names[i]]:.1f}" for i in watched)
            for r in mode_rows
            if r["kept"]
        )
        warnings.append(
            f"the posterior has {len(kept_modes)} modes (their shares of the posterior, "
            f"roughly estimated from a normal approximation of each: {what}): the intervals "
            "span all of them, each given an equal share of the samples, so they are wider "
            "than the posterior's where a mode holds little of it"
        )
    for r in mode_rows:
        if not r["kept"]:
            warnings.append(
                "a second basin of the search was sampled and set aside: its best posterior "
                f"density is e^{r['best_log_posterior'] - best_lp[0]:.0f} of the best mode's, "
                f"its share of the posterior about {100 * r['weight']:.2g} %"
            )
    lo, hi = np.percentile(samples, (0.5, 99.5), axis=0)
    margin = DISAGREE_MARGIN * (hi - lo) + 1e-9 * widths
    # as probable as a typical posterior sample (above the samples' 5th percentile)
    typical = float(np.percentile(chain.log_probs[:, [e for g in kept_modes for e in g]], 5))
    for vector, lp, _chi2 in hall_of_fame[1:]:
        if lp < typical:
            continue
        outside = [
            n
            for i, n in enumerate(names)
            if not round_all[i] and not lo[i] - margin[i] <= vector[i] <= hi[i] + margin[i]
        ]
        if outside:
            values = ", ".join(f"{n} = {vector[names.index(n)]:.4g}" for n in outside[:3])
            warnings.append(
                f"the hall of fame and the posterior disagree: a candidate of the search as "
                f"probable as the posterior's samples ({values}) lies outside them; a mode "
                "may be missing"
            )
            break
    diagnostics = {
        "converged": converged,
        "stop_reason": chain.stop_reason,
        "acceptance": float(np.mean(chain.acceptance)),
        "acceptance_min": float(np.min(chain.acceptance)),
        "autocorrelation": {n: _finite(t) for n, t in zip(names, tau, strict=True)},
        "ess": {n: _finite(v) for n, v in zip(names, ess, strict=True)},
        "ess_target": chain.ess_target,
        "tau_multiple": chain.tau_multiple,
        "steps": chain.steps,
        "burn_in_steps": chain.steps - kept_steps,
        "ensembles": e,
        "walkers": int(chain.kept.shape[2]),
        "evaluations": chain.evaluations,
        "evaluation_budget": chain.budget,
        "samples": len(samples),
        "modes": mode_rows,
        "best_chi2": best_chi2,
        "degrees_of_freedom": dof,
        "fit_p_value": p_fit,
    }
    return Uncertainty(
        names=all_names,
        units=units,
        genes=len(names),
        samples=table,
        mode=mode.astype(np.int64),
        intervals=intervals,
        probabilities=probabilities,
        diagnostics=diagnostics,
        identifiability=identifiability,
        warnings=tuple(warnings),
        converged=converged,
        wall_time_s=chain.wall_time_s,
        noise=dict(zip(problem.residual_names, _noise(problem), strict=False)),
    )


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _noise(problem: ReconstructionProblem) -> list[float]:
    """The standard deviation of each coordinate of each marker point, mm, in the order of
    the marker residuals (the crush mismatches' follow from the stiffness: per candidate)."""
    return list(problem.marker_sigmas_mm)
