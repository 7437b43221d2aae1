"""The posterior sampler (pymrecon.algorithms.sampler) on targets with a closed form: it
must recover a known normal, stay in the prior's support, wrap periodic genes, stop at its
budget, resume exactly, and give 90 % intervals that cover the truth 90 % of the time."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pymrecon.algorithms.sampler import Ensembles, EnsembleSampler, run_member
from pymrecon.inference.posterior import Support
from pymrecon.inference.uncertainty import interval


def gaussian(mean, cov):
    precision = np.linalg.inv(cov)

    def log_posterior(vectors, evaluations):
        d = np.asarray(vectors) - mean
        return -0.5 * np.einsum("ij,jk,ik->i", d, precision, d)

    return log_posterior


def box(low, high, period=None):
    low, high = np.asarray(low, float), np.asarray(high, float)
    return Support(low, high, np.full(len(low), np.inf) if period is None else np.asarray(period))


def run(sampler):
    """Drive the sampler (the target needs no evaluation records: placeholders)."""
    while not sampler.done:
        asked = sampler.ask()
        sampler.tell([None] * len(asked))
    return sampler


def make(log_posterior, support, start, *, walkers=24, seed=3, budget=200_000, ess=400,
         ensembles=1, kind=EnsembleSampler):  # fmt: skip
    """A sampler (``kind``) of ``ensembles`` x ``walkers`` started about ``start``."""
    rng = np.random.default_rng(seed)
    d = len(start)
    starts = np.asarray(start) + 1e-3 * rng.standard_normal((ensembles, walkers, d))
    return kind(
        starts,
        np.tile(np.asarray(start, float), (ensembles, 1)),
        support,
        log_posterior,
        seed=seed,
        max_evaluations=budget,
        ess_target=ess,
        watched=range(d),
        check_every=25,
    )


MEAN = np.array([10.0, -3.0, 0.5])
COV = np.array([[4.0, 1.8, 0.1], [1.8, 1.0, 0.0], [0.1, 0.0, 0.04]])


def test_recovers_a_correlated_normal():
    s = run(make(gaussian(MEAN, COV), box([-100] * 3, [100] * 3), MEAN, ess=3000))
    assert s.converged and s.stop_reason == "converged"
    x = s.kept().reshape(-1, 3)
    ess = s.effective_samples()
    assert np.all(ess >= 3000)
    # the mean within 4 Monte Carlo standard errors, the covariance within 15 %
    se = np.sqrt(np.diag(COV) / ess)
    assert np.all(np.abs(x.mean(axis=0) - MEAN) < 4 * se)
    np.testing.assert_allclose(np.cov(x.T), COV, rtol=0.15, atol=0.02)
    # the 90 % interval of each marginal: mean -+ 1.645 sigma
    for j in range(3):
        iv = interval(x[:, j], "")
        sd = np.sqrt(COV[j, j])
        assert iv["p05"] == pytest.approx(MEAN[j] - 1.645 * sd, abs=0.12 * sd)
        assert iv["p95"] == pytest.approx(MEAN[j] + 1.645 * sd, abs=0.12 * sd)
    assert 0.15 < s.acceptance().mean() < 0.9


def test_stays_in_the_support_and_samples_a_truncated_uniform():
    """A flat target on [0, 1] x [2, 5]: uniform samples, none outside; proposals outside
    are rejected without being asked for."""
    s = make(lambda v, e: np.zeros(len(v)), box([0, 2], [1, 5]), [0.5, 3.5])
    asked_outside = []
    while not s.done:
        asked = np.array(s.ask()).reshape(-1, 2)
        asked_outside.append(np.any((asked < [0, 2]) | (asked > [1, 5])))
        s.tell([None] * len(asked))
    x = s.kept().reshape(-1, 2)
    assert not any(asked_outside)
    assert x.min(axis=0)[0] >= 0 and x.max(axis=0)[0] <= 1
    assert x.min(axis=0)[1] >= 2 and x.max(axis=0)[1] <= 5
    np.testing.assert_allclose(
        np.percentile(x, [5, 95], axis=0), [[0.05, 2.15], [0.95, 4.85]], atol=0.05
    )


def test_a_periodic_gene_wraps_into_its_range():
    """A heading searched over a whole turn has no bound: a normal about 175 deg of sd 10
    spreads across the wrap point, and the interval is that of one arc."""
    support = box([-180.0], [180.0], [360.0])

    def target(v, e):
        d = (np.asarray(v)[:, 0] - 175.0 + 180.0) % 360.0 - 180.0
        return -0.5 * (d / 10.0) ** 2

    s = run(make(target, support, [175.0], walkers=8))
    x = s.kept().reshape(-1)
    assert x.min() >= -180.0 and x.max() < 180.0
    assert np.mean(x < 0) > 0.2  # the part beyond 180 deg, wrapped round
    iv = interval(x, "deg", 360.0)
    assert iv["p50"] == pytest.approx(175.0, abs=2.0)
    assert iv["p05"] == pytest.approx(175.0 - 16.45, abs=3.0)
    assert iv["p95"] == pytest.approx(-180.0 + (175.0 + 16.45 - 180.0), abs=3.0)


def test_stops_at_its_budget_not_converged():
    s = run(make(gaussian(MEAN, COV), box([-100] * 3, [100] * 3), MEAN, budget=3000))
    assert not s.converged and s.stop_reason == "evaluation budget"
    assert s.evaluations <= 3000


def test_resumes_exactly_from_its_state():
    target, support = gaussian(MEAN, COV), box([-100] * 3, [100] * 3)
    whole = run(make(target, support, MEAN, budget=6000))
    part = make(target, support, MEAN, budget=6000)
    for _ in range(157):  # stop mid-step (after the first half of a step)
        part.tell([None] * len(part.ask()))
    state = json.loads(json.dumps(part.state_dict()))
    again = make(target, support, MEAN, budget=6000)
    again.load_state_dict(state)
    run(again)
    np.testing.assert_array_equal(np.array(again.chain), np.array(whole.chain))
    np.testing.assert_array_equal(again.accepted, whole.accepted)
    assert again.evaluations == whole.evaluations


def test_walkers_without_a_posterior_are_drawn_back_to_the_basin():
    """Starts where the target is -inf (beyond x = 1) are pulled towards the basin's best
    until they have a value; the chain then samples the target."""

    def target(v, e):
        v = np.asarray(v)
        return np.where(v[:, 0] < 1.0, -0.5 * np.sum(v**2, axis=1), -np.inf)

    support = box([-10, -10], [10, 10])
    starts = np.full((1, 12, 2), 5.0) + np.linspace(0, 1, 24).reshape(1, 12, 2)
    s = EnsembleSampler(
        starts,
        np.zeros((1, 2)),
        support,
        target,
        seed=1,
        max_evaluations=50_000,
        ess_target=200,
        watched=[0, 1],
        check_every=25,
    )
    run(s)
    assert s.start_round >= 1
    x = s.kept().reshape(-1, 2)
    assert x[:, 0].max() < 1.0


def test_intervals_of_a_linear_gaussian_model_cover_the_truth_90_percent():
    """Calibration on a closed form: y = A x + noise with a flat prior; 60 noise draws,
    the 90 % interval of each of two parameters should cover the truth ~90 % of the time
    (binomial: 120 intervals, 80-97 %)."""
    rng = np.random.default_rng(11)
    a = np.array([[1.0, 0.5], [0.2, 1.0], [1.0, -1.0], [0.3, 0.3]])
    truth = np.array([2.0, -1.0])
    sigma = 0.3
    covered = []
    for k in range(60):
        y = a @ truth + sigma * rng.standard_normal(4)

        def target(v, e, y=y):
            r = (np.asarray(v) @ a.T - y) / sigma
            return -0.5 * np.sum(r * r, axis=1)

        s = run(make(target, box([-20, -20], [20, 20]), truth + 0.1, walkers=12, seed=k, ess=200))
        x = s.kept().reshape(-1, 2)
        for j in range(2):
            iv = interval(x[:, j], "")
            covered.append(iv["p05"] <= truth[j] <= iv["p95"])
    assert 0.80 <= np.mean(covered) <= 0.97


# -- independent ensembles, a round a task -----------------------------------------------


def make_ensembles(log_posterior, support, start, *, ensembles=2, walkers=16, **options):
    return make(log_posterior, support, start, ensembles=ensembles, walkers=walkers,
                kind=Ensembles, **options)  # fmt: skip


def one_round(ensembles):
    """A round's tasks run here, in order, and absorbed (placeholder evaluations)."""
    return ensembles.absorb([run_member(t, lambda v: [None] * len(v)) for t in ensembles.tasks()])


def run_rounds(ensembles, order=None):
    """Each round's tasks run one by one (in ``order``: a permutation of them), as the
    workers would, then absorbed in the tasks' order."""
    while not ensembles.done:
        tasks = ensembles.tasks()
        results = [None] * len(tasks)
        for i in order or range(len(tasks)):
            results[i] = run_member(tasks[i], lambda v: [None] * len(v))
        ensembles.absorb(results)
    return ensembles


def test_independent_ensembles_recover_a_correlated_normal_and_agree():
    s = run_rounds(make_ensembles(gaussian(MEAN, COV), box([-100] * 3, [100] * 3), MEAN,
                                  ess=3000))  # fmt: skip
    assert s.converged and s.stop_reason == "converged"
    kept = s.kept()
    assert kept.shape[1:] == (2, 16, 3)
    ess = s.effective_samples()
    assert np.all(ess >= 3000)
    x = kept.reshape(-1, 3)
    se = np.sqrt(np.diag(COV) / ess)
    assert np.all(np.abs(x.mean(axis=0) - MEAN) < 4 * se)
    np.testing.assert_allclose(np.cov(x.T), COV, rtol=0.15, atol=0.02)
    # each ensemble alone samples the same normal (its own stream, its own walkers)
    for e in range(2):
        xe = kept[:, e].reshape(-1, 3)
        assert np.all(np.abs(xe.mean(axis=0) - MEAN) < 4 * np.sqrt(2) * se)
    assert not np.array_equal(kept[:, 0], kept[:, 1])


def test_an_ensembles_chain_depends_on_its_own_stream_alone():
    """Ensemble 0 of two gives the chain it gives with a third beside it, and the tasks
    run in any order give the same: a round needs nothing from another ensemble."""
    target, support = gaussian(MEAN, COV), box([-100] * 3, [100] * 3)
    two = run_rounds(make_ensembles(target, support, MEAN, budget=4000, ess=1e9))
    reverse = run_rounds(make_ensembles(target, support, MEAN, budget=4000, ess=1e9), [1, 0])
    np.testing.assert_array_equal(np.array(two.chain), np.array(reverse.chain))
    three = make_ensembles(target, support, MEAN, ensembles=3, budget=10**6, ess=1e9)
    three.coords[:2] = make_ensembles(target, support, MEAN).coords  # the same starts
    while three.steps < two.steps:
        one_round(three)
    np.testing.assert_array_equal(np.array(three.chain)[: two.steps, :2], np.array(two.chain))


def test_independent_ensembles_stop_at_their_budget_and_resume_exactly():
    target, support = gaussian(MEAN, COV), box([-100] * 3, [100] * 3)
    whole = run_rounds(make_ensembles(target, support, MEAN, budget=5000))
    assert not whole.converged and whole.stop_reason == "evaluation budget"
    assert whole.evaluations <= 5000
    part = make_ensembles(target, support, MEAN, budget=5000)
    for _ in range(3):
        one_round(part)
    state = json.loads(json.dumps(part.state_dict()))
    again = make_ensembles(target, support, MEAN, budget=5000)
    again.load_state_dict(state)
    run_rounds(again)
    np.testing.assert_array_equal(np.array(again.chain), np.array(whole.chain))
    np.testing.assert_array_equal(again.accepted, whole.accepted)
    assert again.evaluations == whole.evaluations and again.trace[-1]["step"] == whole.steps


@pytest.mark.parametrize(
    ("walkers", "ensembles", "genes", "expected"),
    [
        (48, 2, 8, (2, 24)),  # the default: two of 24 for the paper cases' 8 genes
        (48, 2, 11, (2, 24)),  # 24 = 2 x 11 + 2 still
        (48, 2, 12, (1, 48)),  # 26 needed: one ensemble of all 48
        (24, 2, 8, (1, 24)),  # a study's 24 walkers: one ensemble
        (36, 2, 8, (2, 18)),
        (48, 1, 8, (1, 48)),
        (10, 2, 8, (1, 18)),  # never fewer than 2 x genes + 2
        (100, 4, 8, (4, 26)),  # 25 each, made even
    ],
)
def test_a_basins_walkers_are_shared_among_ensembles_of_enough_walkers(
    walkers, ensembles, genes, expected
):
    from pymrecon.model.settings import SearchSettings

    s = SearchSettings(posterior_walkers=walkers, posterior_ensembles=ensembles)
    assert (s.ensembles_for(genes), s.walkers_for(genes)) == expected
    assert s.walkers_for(genes) >= 2 * genes + 2 and s.walkers_for(genes) % 2 == 0
