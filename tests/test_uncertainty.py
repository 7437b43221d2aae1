"""The uncertainty of a reconstruction, end to end: the likelihood of the evidence, the
posterior of the lateral paper case (its intervals contain the truth, its derived
quantities obey momentum conservation, its identifiability says which directions the rest
positions cannot fix), its exports, its checkpoint and resume, and bad input."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from pymrecon.core.crush import crush_energy_j, crush_force_n, crush_sigmas
from pymrecon.errors import InputError
from pymrecon.inference.posterior import Prior
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.inference.uncertainty import circular_about, fit_p_value, interval
from pymrecon.io.results import POSTERIOR_CSV
from pymrecon.io.scenario_file import load_scenario
from pymrecon.reconstruction import reconstruct, settings_from_scenario
from pymrecon.units import wrap_deg

from .conftest import SCENARIOS

LATERAL = SCENARIOS / "oblique_lateral.toml"
#: A small search and posterior: enough for the lateral case's intervals.
SMALL = dict(
    population=40,
    generations=10,
    refine_evaluations=1200,
    posterior_walkers=36,  # two ensembles of 18 (twice the 8 genes plus two)
    posterior_evaluations=40_000,
    posterior_ess=400,
)


@pytest.fixture(scope="module")
def lateral():
    scenario = load_scenario(LATERAL)
    return scenario, reconstruct(
        scenario, settings_from_scenario(scenario, **SMALL), speed_limits={"A": 50, "B": 35}
    )


# -- the likelihood --------------------------------------------------------------------


def test_chi2_is_the_whitened_residuals_and_scales_with_the_stated_sigma():
    scenario = load_scenario(LATERAL)
    problem = ReconstructionProblem.from_scenario(scenario)
    v = ((problem.space.low + problem.space.high) / 2).tolist()
    e = problem.evaluate_many([v])[0]
    w = problem.whitened_many([v])[0]
    assert e.chi2 == pytest.approx(float(np.sum(w**2)), rel=1e-12)
    assert e.sigmas == (50.0,) * 4  # the default 0.05 m, in mm
    doubled = replace(
        scenario,
        evidence=tuple(replace(x, front_sigma_m=0.1, rear_sigma_m=0.1) for x in scenario.evidence),
    )
    e2 = ReconstructionProblem.from_scenario(doubled).evaluate_many([v])[0]
    assert e2.residuals == e.residuals
    assert e2.chi2 == pytest.approx(e.chi2 / 4, rel=1e-12)


def test_crush_sigma_is_the_propagated_depth_error():
    depths, width, a, b, alpha = [0.1, 0.3, 0.35, 0.2], 1.5, 3.0e4, 1.0e6, 0.2
    h = 1e-6

    def grad(f):
        return [
            (
                f([*depths[:i], depths[i] + h, *depths[i + 1 :]])
                - f([*depths[:i], depths[i] - h, *depths[i + 1 :]])
            )
            / (2 * h)
            for i in range(len(depths))
        ]

    ge = grad(lambda c: crush_energy_j(c, width, a, b, alpha))
    gf = grad(lambda c: crush_force_n(c, width, a, b))
    se, sf = crush_sigmas(depths, width, a, b, 0.02, alpha)
    assert se == pytest.approx(0.02 * math.sqrt(sum(g * g for g in ge)), rel=1e-6)
    assert sf == pytest.approx(0.02 * math.sqrt(sum(g * g for g in gf)), rel=1e-6)


def test_prior_is_uniform_or_a_truncated_normal():
    scenario = load_scenario(LATERAL)
    bounds = dict(scenario.search.bounds)
    b = bounds["A.speed_kmh"]
    bounds["A.speed_kmh"] = replace(b, likely=50.0, spread=5.0)
    space = ReconstructionProblem.from_scenario(
        replace(scenario, search=replace(scenario.search, bounds=bounds))
    ).space
    prior = Prior.of(space)
    x = (space.low + space.high) / 2
    i = space.names.index("A.speed_kmh")
    y = x.copy()
    y[i] = 60.0
    x[i] = 50.0
    assert prior.log_density(y) - prior.log_density(x) == pytest.approx(-0.5 * 2.0**2)
    y[i] = space.high[i] + 1.0
    assert prior.log_density(y) == -np.inf
    j = space.names.index("B.speed_kmh")  # uniform: flat inside
    z = x.copy()
    z[j] = space.low[j] + 0.01
    assert prior.log_density(z) == prior.log_density(x)


def test_chi_square_p_value_and_wrapped_intervals():
    # closed forms: P(chi2_2 >= x) = exp(-x/2); P(chi2_1 >= 3.841) = 0.05
    assert fit_p_value(6.0, 2) == pytest.approx(math.exp(-3.0))
    assert fit_p_value(3.841459, 1) == pytest.approx(0.05, rel=1e-5)
    x = np.array([170.0, 175.0, 180.0, -175.0, -170.0])
    assert np.ptp(circular_about(x, 360.0)) == pytest.approx(20.0)
    iv = interval(x, "deg", 360.0)
    assert iv["p50"] == 180.0 and iv["p05"] == pytest.approx(171.0)
    assert iv["p95"] == pytest.approx(-171.0)
    assert wrap_deg(-180.0) == 180.0 and wrap_deg(190.0) == -170.0


# -- the posterior of the lateral paper case -------------------------------------------


def test_lateral_intervals_contain_the_truth_and_are_reported(lateral):
    scenario, result = lateral
    u = result.uncertainty
    assert u is not None and u.converged
    d = u.diagnostics
    assert d["ess"]["A.speed_kmh"] >= 400 and d["ess"]["B.speed_kmh"] >= 400
    truth = {"A.speed_kmh": 55.0, "B.speed_kmh": 35.0, "A.heading_deg": 0.0, "B.heading_deg": 60.0}
    for name, value in truth.items():
        iv = u.intervals[name]
        assert iv["p05"] <= value <= iv["p95"], (name, iv)
        assert iv["p05"] < iv["p50"] < iv["p95"]
    # the rest positions fix A's speed far better than B's (paper case: B is struck)
    width = {
        n: u.intervals[n]["p95"] - u.intervals[n]["p05"] for n in ("A.speed_kmh", "B.speed_kmh")
    }
    assert 0.2 < width["A.speed_kmh"] < width["B.speed_kmh"] < 10.0
    # every sample fits the evidence within a few sigma (4 points: chi2 of 8 numbers)
    problem = ReconstructionProblem.from_scenario(scenario)
    rows = np.linspace(0, len(u.gene_samples) - 1, 24).astype(int)
    chi2 = [e.chi2 for e in problem.evaluate_many(u.gene_samples[rows].tolist())]
    assert max(chi2) < 40.0
    # P(A faster than 50 km/h) is the fraction of samples: all of them here
    assert u.probabilities["A.speed_kmh>50"] == pytest.approx(np.mean(u.column("A.speed_kmh") > 50))
    assert 0.0 < u.probabilities["B.speed_kmh>35"] < 1.0


def test_derived_quantities_conserve_momentum(lateral):
    """m_A |dv_A| = m_B |dv_B| for every sample (the impulse is shared), and the closing
    speed and dissipated energy are positive."""
    scenario, result = lateral
    u = result.uncertainty
    ma, mb = (v.mass_kg for v in scenario.pair_vehicles)
    np.testing.assert_allclose(
        ma * u.column("A.delta_v_kmh"), mb * u.column("B.delta_v_kmh"), rtol=1e-9
    )
    assert np.all(u.column("closing_speed_kmh") > 0) and np.all(
        u.column("energy_dissipated_kj") > 0
    )
    assert u.intervals["A.delta_v_kmh"]["unit"] == "km/h"
    assert u.intervals["restitution"]["fixed"] is True


def test_identifiability_of_the_lateral_case(lateral):
    """Four rest points fix two poses: six numbers of eight genes; the two weak directions
    involve the collision place, whose interval the bounds decide (and a warning says so)."""
    _, result = lateral
    ident = result.uncertainty.identifiability
    assert ident["rank"] == 6 and len(ident["weak"]) == 2
    assert any("collision place" in w["trade"] for w in ident["weak"])
    assert any(t.startswith("The evidence determines 6 of 8") for t in ident["text"])
    warnings = result.warnings()
    assert any(w.startswith("collision_x_m: the posterior is cut off") for w in warnings)
    assert not any("did not converge" in w for w in warnings)


def test_result_json_posterior_csv_and_figures(lateral, tmp_path):
    _, result = lateral
    paths = result.write(tmp_path)
    assert {p.name for p in paths} >= {
        "result.json",
        POSTERIOR_CSV,
        "posterior.png",
        "rest_overlay.png",
    }
    data = json.loads((tmp_path / "result.json").read_text())
    u = data["uncertainty"]
    assert set(u["intervals"]["A.speed_kmh"]) == {"p05", "p50", "p95", "unit"}
    assert u["intervals"]["A.speed_kmh"]["unit"] == "km/h"
    for key in ("acceptance", "autocorrelation", "ess", "converged", "modes"):
        assert key in u["diagnostics"]
    assert u["identifiability"]["singular_values"] and isinstance(u["warnings"], list)
    assert "A.speed_kmh>50" in u["probabilities"]
    with open(tmp_path / POSTERIOR_CSV) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(result.uncertainty.samples)
    assert list(rows[0]) == [*result.uncertainty.names, "mode"]
    speeds = np.array([float(r["A.speed_kmh"]) for r in rows])
    assert np.percentile(speeds, 50) == pytest.approx(
        u["intervals"]["A.speed_kmh"]["p50"], abs=1e-5
    )
    headings = np.array([float(r["B.heading_deg"]) for r in rows])
    assert np.all((headings > -180) & (headings <= 180))


def test_the_posterior_is_the_same_with_one_worker_or_two_and_its_ensembles_agree():
    """Each basin's two ensembles advance a round at a time on workers of their own: the
    samples do not depend on the worker count, and the two sample one mode."""
    scenario = load_scenario(LATERAL)
    settings = settings_from_scenario(scenario, **{**SMALL, "posterior_evaluations": 8000})
    assert settings.ensembles_for(8) == 2 and settings.walkers_for(8) == 18
    one = reconstruct(scenario, settings, workers=1)
    two = reconstruct(scenario, settings, workers=2)
    np.testing.assert_array_equal(two.uncertainty.samples, one.uncertainty.samples)
    assert two.uncertainty.diagnostics == one.uncertainty.diagnostics
    modes = one.uncertainty.diagnostics["modes"]
    assert len(modes) == 1 and modes[0]["ensembles"] == [0, 1]


def test_posterior_resumes_to_the_same_result(tmp_path):
    """Stopped in the posterior phase and resumed from its checkpoint: the same samples as
    an uninterrupted run (same seed)."""
    scenario = load_scenario(LATERAL)
    settings = settings_from_scenario(
        scenario, **{**SMALL, "posterior_evaluations": 6000, "posterior_ess": 100000}
    )
    whole = reconstruct(scenario, settings)
    saved = []

    def should_stop():  # once the posterior has checkpointed twice
        return sum(s["phase"] == "posterior" for s in saved) >= 2

    part = reconstruct(
        scenario,
        settings,
        on_checkpoint=lambda s: saved.append(json.loads(json.dumps(s))),
        should_stop=should_stop,
    )
    assert part.uncertainty is None and "posterior: interrupted" in part.stop_reason
    assert any("posterior sampling was interrupted" in w for w in part.warnings())
    from pymrecon.io.checkpoint import fingerprint, read_checkpoint, write_checkpoint

    path = tmp_path / "checkpoint.json"
    write_checkpoint(path, fingerprint(scenario, settings), saved[-1])
    state = read_checkpoint(path, fingerprint(scenario, settings))  # validated
    again = reconstruct(scenario, settings, resume=state)
    np.testing.assert_array_equal(again.uncertainty.samples, whole.uncertainty.samples)
    assert again.uncertainty.diagnostics == whole.uncertainty.diagnostics
    assert not whole.uncertainty.converged  # the budget, not the target, ended it
    assert any("did not converge" in w for w in whole.uncertainty.warnings)
    assert whole.uncertainty.intervals == {}


def test_a_corrupt_posterior_checkpoint_is_refused(tmp_path):
    scenario = load_scenario(LATERAL)
    settings = settings_from_scenario(scenario, **{**SMALL, "posterior_evaluations": 3000})
    saved = []
    reconstruct(scenario, settings, on_checkpoint=lambda s: saved.append(json.loads(json.dumps(s))))
    state = next(s for s in reversed(saved) if s["phase"] == "posterior")
    from pymrecon.io.checkpoint import fingerprint, read_checkpoint, write_checkpoint

    key = fingerprint(scenario, settings)
    assert len(state["posterior"]["members"]) == settings.ensembles_for(8) == 2
    for field, value in (
        ("coords", "not base64!"),
        ("evaluations", 10**9),
        ("evaluations", state["posterior"]["evaluations"] + 1),  # not its ensembles' sum
        ("members", state["posterior"]["members"][:1]),
        ("members[1].random", [1, 2]),
        ("members[0].start_round", -1),
    ):
        bad = json.loads(json.dumps(state))
        name, _, member = field.partition("[")
        if member:  # an ensemble's own field
            index, _, key_of = member.partition("].")
            bad["posterior"][name][int(index)][key_of] = value
        else:
            bad["posterior"][field] = value
        write_checkpoint(tmp_path / "c.json", key, bad)
        with pytest.raises(InputError) as exc:
            read_checkpoint(tmp_path / "c.json", key)
        assert f"posterior.{field}" in str(exc.value)


# -- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "field"),
    [
        ("sigma_m = 0.0", "evidence.sigma_m"),
        ("sigma_m = -0.05", "evidence.sigma_m"),
        ("sigma_m = nan", "evidence.sigma_m"),
        ('sigma_m = "5 cm"', "evidence.sigma_m"),
    ],
)
def test_bad_sigma_is_one_line_naming_the_field(tmp_path, line, field):
    text = LATERAL.read_text().replace(
        'source = "simulated by pymrecon', f'{line}\nsource = "simulated by pymrecon', 1
    )
    (tmp_path / "case.toml").write_text(text)
    with pytest.raises(InputError) as exc:
        load_scenario(tmp_path / "case.toml")
    message = str(exc.value)
    assert field in message and "case.toml" in message and "\n" not in message


def test_sigma_per_point_is_read_and_kept(tmp_path):
    text = LATERAL.read_text().replace(
        "[evidence.A]\n", "[evidence.A]\nfront_sigma_m = 0.2\nsigma_m = 0.1\n", 1
    )
    (tmp_path / "case.toml").write_text(text)
    a, b = load_scenario(tmp_path / "case.toml").evidence
    assert (a.front_sigma_m, a.rear_sigma_m) == (0.2, 0.1)
    assert (b.front_sigma_m, b.rear_sigma_m) == (0.05, 0.05)


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "pymrecon.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.parametrize(
    ("limit", "says"),
    [
        ("C=50", "not a vehicle"),
        ("A=fast", "must be a number"),
        ("A50", "NAME=KMH"),
        ("A=900", "within"),
    ],
)
def test_bad_speed_limit_is_refused_in_one_line(tmp_path, limit, says):
    proc = cli("reconstruct", LATERAL, "--out", tmp_path / "r", "--speed-limit", limit, "--quiet")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--speed-limit" in lines[0] and says in lines[0]
    assert "Traceback" not in proc.stderr and not (tmp_path / "r" / "result.json").exists()


def test_cli_prints_the_intervals_table(tmp_path):
    small = ["--quiet", "--no-figures", "--workers", "1", "--population", "40"]
    small += ["--generations", "10"]
    proc = cli(
        "reconstruct", LATERAL, "--out", tmp_path / "r", *small,
        "--posterior-evaluations", "4000", "--speed-limit", "A=50",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    # a short budget: the sampler says it did not converge, and no interval is printed
    assert "NOT CONVERGED: no interval is reported" in out
    assert "WARNING: the posterior did not converge" in out
    assert "Raise posterior_evaluations to about" in out
    data = json.loads((tmp_path / "r" / "result.json").read_text())
    assert data["uncertainty"]["intervals"] == {} and data["uncertainty"]["converged"] is False
    proc = cli("reconstruct", LATERAL, "--out", tmp_path / "s", *small, "--no-uncertainty")
    assert proc.returncode == 0, proc.stderr
    assert "Posterior" not in proc.stdout
    assert "uncertainty" not in json.loads((tmp_path / "s" / "result.json").read_text())


def test_modes_are_told_apart_and_merged():
    from pymrecon.inference.uncertainty import modes_of

    rng = np.random.default_rng(0)
    scale = np.array([1.0, 1.0])
    one = rng.normal(0.0, 1.0, (200, 2, 10, 2))  # two ensembles of one normal
    lp = -0.5 * np.sum(one**2, axis=-1)
    assert modes_of(one, lp, scale) == [[0, 1]]
    two = one.copy()
    two[:, 1] += np.array([8.0, 0.0])  # the second ensemble 8 sd away
    lp2 = lp.copy()
    lp2[:, 1] -= 3.0  # and less probable: listed second
    assert modes_of(two, lp2, scale) == [[0], [1]]
    lp2[:, 1] += 6.0
    assert modes_of(two, lp2, scale) == [[1], [0]]


def test_a_fit_worse_than_the_noise_is_warned(tmp_path):
    """A's front marker moved 0.15 m along the car (a survey error no rigid car can fit)
    with a stated sigma of 1 cm: the chi-square test says the evidence and the model
    disagree."""
    text = LATERAL.read_text()
    text = text.replace("front_m = [5.670623, 1.949853]", "front_m = [5.52, 1.979]", 1)
    text = text.replace('source = "simulated', 'sigma_m = 0.01\nsource = "measured, moved', 1)
    (tmp_path / "case.toml").write_text(text)
    scenario = load_scenario(tmp_path / "case.toml")
    settings = settings_from_scenario(scenario, **{**SMALL, "posterior_evaluations": 2000})
    result = reconstruct(scenario, settings)
    u = result.uncertainty
    assert u.diagnostics["best_chi2"] > 50 and u.diagnostics["fit_p_value"] < 1e-3
    assert any(w.startswith("the best fit is worse than the stated noise") for w in u.warnings)


def test_a_normal_prior_on_a_gene_that_wraps_goes_the_nearer_way_round():
    from pymrecon.inference.posterior import Support

    support = Support(np.array([-180.0]), np.array([180.0]), np.array([360.0]))
    prior = Prior(support, np.array([170.0]), np.array([20.0]))
    # -175 deg is 15 deg from 170 the short way round (not 345)
    assert prior.log_density(np.array([-175.0])) == pytest.approx(-0.5 * (15 / 20) ** 2)


def test_a_part_round_the_whole_outline_has_a_circular_interval():
    rng = np.random.default_rng(0)
    x = rng.normal(0.0, 0.1, 20000) % 10.0  # about s = 0, the wrap point of the outline
    iv = interval(x, "m", 10.0, 0.0)
    assert iv["p50"] == pytest.approx(10.0, abs=0.01) or iv["p50"] == pytest.approx(0.0, abs=0.01)
    assert iv["p05"] == pytest.approx(10.0 - 0.1645, abs=0.01)
    assert iv["p95"] == pytest.approx(0.1645, abs=0.01)


def test_a_speed_limit_needs_a_searched_speed():
    from pymrecon.reconstruction import check_speed_limits

    scenario = load_scenario(LATERAL)
    with pytest.raises(InputError) as exc:
        check_speed_limits(scenario, {"B": 30.0}, genes=("A.speed_kmh",))
    assert "B's speed is not searched" in str(exc.value)
    assert check_speed_limits(scenario, {"B": 30}, genes=("B.speed_kmh",)) == {"B": 30.0}


def test_walkers_that_never_moved_add_no_effective_samples():
    from pymrecon.algorithms.sampler import EnsembleSampler
    from pymrecon.inference.posterior import Support

    rng = np.random.default_rng(2)
    support = Support(np.array([-50.0]), np.array([50.0]), np.array([np.inf]))
    s = EnsembleSampler(
        rng.normal(size=(1, 48, 1)), np.zeros((1, 1)), support, lambda v, e: np.zeros(len(v)),
        seed=1, max_evaluations=10**6, ess_target=10, watched=[0],
    )  # fmt: skip
    chain = np.zeros((400, 1, 48, 1))
    chain[:, 0, :4, 0] = np.cumsum(rng.normal(size=(400, 4)), axis=0) * 0.1 + rng.normal(
        size=(400, 4)
    )  # 4 walkers move, 44 never do
    s.chain = list(chain)
    moving_only = EnsembleSampler(
        rng.normal(size=(1, 4, 1)), np.zeros((1, 1)), support, lambda v, e: np.zeros(len(v)),
        seed=1, max_evaluations=10**6, ess_target=10, watched=[0],
    )  # fmt: skip
    moving_only.chain = list(chain[:, :, :4])
    assert s.effective_samples()[0] == pytest.approx(moving_only.effective_samples()[0])


def test_modes_are_weighted_by_their_probability():
    """Two normal modes of the same peak density, one twice as wide in both genes: it holds
    four times the probability (2 x 2), so 80 % against 20 %."""
    from pymrecon.inference.uncertainty import Chain, mode_weights

    rng = np.random.default_rng(1)
    kept = rng.normal(size=(400, 2, 30, 2))
    kept[:, 1] = 2.0 * kept[:, 1] + 20.0
    lp = np.zeros(kept.shape[:3])  # the same highest density
    chain = Chain(
        kept, lp, np.ones((2, 2)), np.ones((2, 30)), True, "converged", 400, 1, 20, 10, 0, 1
    )
    w = mode_weights(chain, [[0], [1]], np.array([1.0, 1.0]))
    np.testing.assert_allclose(w, [0.2, 0.8], atol=0.02)
