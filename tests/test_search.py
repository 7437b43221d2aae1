"""The genetic search: bounded operators, genes, ranks of non-physical candidates,
determinism, recovery of a truth."""

from __future__ import annotations

import itertools
import json
import random
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pymrecon.algorithms.ga import SearchSettings
from pymrecon.algorithms.operators import crossover_blend_bounded, mutate_gaussian_bounded, reflect
from pymrecon.errors import InputError
from pymrecon.inference.evaluation import Evaluation
from pymrecon.inference.genes import GeneSpace, physical_values
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.results import EXECUTION_KEY, read_logbook_csv
from pymrecon.io.scenario_file import SEARCH_SETTINGS, load_scenario
from pymrecon.model.scenario import Bound, SearchSpace
from pymrecon.reconstruction import drive, reconstruct

from .conftest import SCENARIOS

real = st.floats(-1e3, 1e3, allow_nan=False)


@st.composite
def boxes(draw):
    n = draw(st.integers(1, 6))
    low = [draw(st.floats(-100, 100)) for _ in range(n)]
    high = [lo + draw(st.floats(0, 50)) for lo in low]
    inside = [draw(st.floats(lo, hi)) for lo, hi in zip(low, high, strict=True)]
    return low, high, inside


@given(real, st.floats(-100, 100), st.floats(0, 50))
def test_reflect_lands_inside_and_keeps_inside_values(value, low, width):
    high = low + width
    out = reflect(value, low, high)
    assert low <= out <= high
    if low <= value <= high:
        assert out == value


@given(boxes(), st.floats(0.01, 3.0), st.floats(0.05, 1.0), st.integers(0, 2**32 - 1))
def test_mutation_keeps_every_gene_inside_its_bounds(box, sigma, prob, seed):
    low, high, ind = box
    out = mutate_gaussian_bounded(list(ind), low, high, sigma, prob, random.Random(seed))
    assert all(lo <= x <= hi for x, lo, hi in zip(out, low, high, strict=True))


@given(boxes(), boxes(), st.floats(0, 2.0), st.integers(0, 2**32 - 1))
def test_crossover_keeps_every_gene_inside_its_bounds(box, other, alpha, seed):
    low, high, a = box
    rng = random.Random(seed)
    b = [rng.uniform(lo, hi) for lo, hi in zip(low, high, strict=True)]
    c1, c2 = crossover_blend_bounded(list(a), list(b), low, high, alpha, rng)
    for child in (c1, c2):
        assert all(lo <= x <= hi for x, lo, hi in zip(child, low, high, strict=True))


def test_intermediate_crossover_stays_between_the_parents():
    rng = random.Random(0)
    for _ in range(200):
        c1, c2 = crossover_blend_bounded([0.0, 5.0], [1.0, 3.0], [-10, -10], [10, 10], 0.0, rng)
        assert 0.0 <= c1[0] <= 1.0 and 3.0 <= c2[1] <= 5.0


def test_bounded_mutation_does_not_pile_individuals_on_the_bounds():
    rng = random.Random(1)
    values = [mutate_gaussian_bounded([0.99], [0.0], [1.0], 0.3, 1.0, rng)[0] for _ in range(5000)]
    assert min(values) >= 0.0 and max(values) <= 1.0
    assert sum(v in (0.0, 1.0) for v in values) == 0  # clipping would put ~half here
    assert np.mean(np.array(values) > 0.9) < 0.5


def lateral():
    return load_scenario(SCENARIOS / "oblique_lateral.toml")


def test_gene_vector_round_trips_through_the_physical_state():
    scenario = lateral()
    space = GeneSpace.from_scenario(scenario)
    truth = space.encode(scenario.pre_impact, scenario.impact)
    assert np.all(space.low <= truth) and np.all(truth <= space.high)
    pre, impact = space.decode(truth)
    assert physical_values(pre, impact) == pytest.approx(
        physical_values(scenario.pre_impact, scenario.impact)
    )
    problem = ReconstructionProblem.from_scenario(scenario)
    assert problem.evaluate(truth).objective < 0.01  # the truth reproduces the evidence


def test_required_genes_and_evidence_are_demanded():
    scenario = lateral()
    bounds = dict(scenario.search.bounds)
    del bounds["B.speed_kmh"]
    with pytest.raises(InputError, match=r"search\.bounds\.B\.speed_kmh: is required"):
        GeneSpace.from_scenario(replace(scenario, search=SearchSpace(bounds=bounds)))
    with pytest.raises(InputError, match="evidence: a reconstruction needs"):
        ReconstructionProblem.from_scenario(replace(scenario, evidence=None))


def test_scenario_search_settings_are_the_search_settings():
    assert set(SEARCH_SETTINGS) == set(SearchSettings.names())


def test_infeasible_candidates_get_a_finite_graded_violation_and_rank_last():
    scenario = lateral()
    bounds = dict(scenario.search.bounds, impulse_ratio=Bound(-0.6, 0.6))
    problem = ReconstructionProblem.from_scenario(
        replace(scenario, search=SearchSpace(bounds=bounds))
    )
    truth = problem.space.encode(scenario.pre_impact, scenario.impact)
    i = problem.space.names.index("impulse_ratio")
    scores = []
    for lam in (0.15, 0.3, 0.45, 0.6, -0.1, -0.4):
        v = truth.copy()
        v[i] = lam
        scores.append(problem.evaluate(v))
    assert all(np.isfinite(e.violation) for e in scores)
    assert scores[0].at_rest and np.isfinite(scores[0].objective)
    assert not any(e.physical for e in scores[1:]) and all(e.violation > 0 for e in scores[1:])
    ranks = [e.rank for e in scores]
    assert ranks[0] < ranks[1] < ranks[2] < ranks[3]  # beyond lambda0, graded
    assert ranks[0] < ranks[4] < ranks[5]  # wrong sign, graded
    assert "critical ratio" in scores[1].reason and "lambda0" in scores[4].reason


def easy_case():
    """Everything known but the two speeds: the search must find them."""
    scenario = lateral()
    truth = physical_values(scenario.pre_impact, scenario.impact)
    bounds = {
        name: Bound(truth[name], truth[name])
        for name in (
            "collision_x_m",
            "collision_y_m",
            "A.heading_deg",
            "B.heading_deg",
            "A.part_m",
            "B.part_m",
        )
    }
    bounds["A.speed_kmh"] = Bound(35.0, 75.0)
    bounds["B.speed_kmh"] = Bound(15.0, 55.0)
    return replace(scenario, search=SearchSpace(bounds=bounds))


def test_small_search_recovers_the_known_speeds_of_an_easy_case():
    scenario = easy_case()
    settings = SearchSettings(
        population=20,
        generations=12,
        elite=2,
        threshold_mm=20.0,
        seed=3,
        refine_evaluations=0,
        posterior=False,
    )
    result = reconstruct(scenario, settings)
    error = result.truth_error()
    assert result.best.fitness_mm < 100.0
    assert abs(error["A"]["speed_kmh"]) < 1.0 and abs(error["B"]["speed_kmh"]) < 1.0
    # the logbook's best never gets worse (elitism) and ends at the reported fitness
    best = [entry["best"] for entry in result.logbook]
    assert all(b2 <= b1 for b1, b2 in itertools.pairwise(best))
    assert best[-1] == pytest.approx(result.best.fitness_mm)


def _comparable(result):
    data = result.to_dict()
    data.pop(EXECUTION_KEY)
    return data


def test_same_seed_same_result_whatever_the_worker_count(tmp_path):
    scenario = lateral()
    settings = SearchSettings(
        population=10, generations=2, elite=2, seed=7, refine_evaluations=60, posterior=False
    )
    one = reconstruct(scenario, settings, workers=1)
    two = reconstruct(scenario, settings, workers=2)
    again = reconstruct(scenario, settings, workers=1)
    assert _comparable(one) == _comparable(two) == _comparable(again)
    other = reconstruct(scenario, replace(settings, seed=8), workers=1)
    assert _comparable(other) != _comparable(one)


def test_logbook_and_results_export_round_trip(tmp_path):
    settings = SearchSettings(
        population=8, generations=2, elite=1, seed=2, refine_evaluations=40, posterior=False
    )
    result = reconstruct(lateral(), settings)
    paths = result.write(tmp_path, figures=False)
    assert sorted(p.name for p in paths) == [
        "hall_of_fame.json",
        "logbook.csv",
        "logbook.json",
        "result.json",
        "scenario.toml",
    ]
    assert (tmp_path / "scenario.toml").read_bytes() == (
        SCENARIOS / "oblique_lateral.toml"
    ).read_bytes()
    from_csv = read_logbook_csv((tmp_path / "logbook.csv").read_text())
    from_json = json.loads((tmp_path / "logbook.json").read_text())
    assert from_csv == from_json == [dict(e) for e in result.logbook]
    assert [e["gen"] for e in from_csv] == list(range(len(from_csv)))
    phases = [e["phase"] for e in from_csv]
    assert phases[: result.generations + 1] == ["ga"] * (result.generations + 1)
    assert set(phases[result.generations + 1 :]) == {"refine"}
    assert sum(e["nevals"] for e in from_csv) == result.evaluations
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["fitness_mm"] == pytest.approx(result.best.fitness_mm, abs=1e-3)
    hall = json.loads((tmp_path / "hall_of_fame.json").read_text())
    fits = [h["fitness_mm"] for h in hall]
    assert fits == sorted(fits) and fits[0] == data["fitness_mm"]
    assert len({json.dumps(h["genes"]) for h in hall}) == len(hall)  # distinct solutions
    for key in ("A", "B"):
        v = data["solution"]["vehicles"][key]
        assert {"speed_kmh", "heading_deg", "collided_part"} <= set(v["pre_impact"])
        assert "delta_v_kmh" in v and "velocity_mps" in v["post_impact"]
        assert data["rest_error_mm"][key] == v["rest_error_mm"]
    assert set(data["truth_error"]["A"]) == {"speed_kmh", "heading_deg", "part_m"}


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "pymrecon.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_cli_reconstruct_writes_results_and_refuses_a_used_directory(tmp_path):
    out = tmp_path / "run"
    args = [
        "reconstruct",
        SCENARIOS / "oblique_rear.toml",
        "--out",
        out,
        "--population",
        "8",
        "--generations",
        "1",
        "--workers",
        "1",
        "--seed",
        "4",
        "--refine-evaluations",
        "40",
        "--no-uncertainty",
    ]
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    assert "refine " in proc.stderr and "evaluations" in proc.stdout
    assert "gen   1/1" in proc.stderr and "Error against the known truth" in proc.stdout
    data = json.loads((out / "result.json").read_text())
    assert data["run"]["seed"] == 4 and data["run"]["settings"]["population"] == 8
    again = run_cli(*args)
    assert again.returncode == 2
    lines = again.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"pymrecon: error: --out: {out}: is not empty")
    assert "--force" in lines[0] and "--resume" in lines[0]
    quiet = run_cli(*args, "--force", "--quiet")
    assert quiet.returncode == 0 and quiet.stderr == ""
    assert json.loads((out / "result.json").read_text())["solution"] == data["solution"]
    bad = run_cli(
        "reconstruct", SCENARIOS / "oblique_rear.toml", "--out", tmp_path / "x", "--elite", "500"
    )
    assert bad.returncode == 2 and "--elite: elite = 500 (--elite" in bad.stderr
    assert "must be >= 0 and below the population, with population = 100" in bad.stderr


def test_scenario_script_builds_a_case_whose_truth_reproduces_its_evidence():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "build_in_python", SCENARIOS / "build_in_python.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    scenario = module.build()
    problem = ReconstructionProblem.from_scenario(scenario)
    truth = problem.space.encode(scenario.pre_impact, scenario.impact)
    assert np.all(problem.space.low <= truth) and np.all(truth <= problem.space.high)
    assert problem.evaluate(truth).objective < 1e-6
    result = reconstruct(
        scenario,
        SearchSettings(population=6, generations=1, elite=1, refine_evaluations=0, posterior=False),
    )
    assert result.evaluations <= 6 + 5 and result.best.at_rest
    assert np.isfinite(result.best.fitness_mm)


def test_rank_sus_selection_gives_each_rank_its_expected_share():
    """Stochastic universal sampling: every rank gets floor or ceil of its expected count."""
    import math as _math

    from pymrecon.algorithms.ga import Individual, select_rank_sus

    population = []
    for i, f in enumerate([5.0, 1.0, 3.0, 2.0, 4.0, 6.0]):
        ind = Individual([float(i)])
        ind.fitness.values = (0, 0.0, f)  # at rest, physical, objective f
        population.append(ind)
    k = 60
    chosen = select_rank_sus(population, k, random.Random(4))
    assert len(chosen) == k
    weights = [1 / _math.sqrt(r + 1) for r in range(6)]
    by_fitness = sorted(population, key=lambda ind: ind.fitness.values)
    for rank, ind in enumerate(by_fitness):
        expected = k * weights[rank] / sum(weights)
        count = sum(c is ind for c in chosen)
        assert _math.floor(expected) <= count <= _math.ceil(expected)


def _fake_evaluations(vectors):
    """A cheap deterministic stand-in for the simulation (never below the threshold):
    every candidate physical and at rest, its objective 1000 + |v|^2."""
    return [
        Evaluation((), (), 0.0, "", False, 1000.0 + float(np.sum(np.square(v)))) for v in vectors
    ]


def test_repair_evaluates_only_physical_candidates_inside_the_bounds():
    from pymrecon.algorithms.ga import GeneticAlgorithm

    problem = ReconstructionProblem.from_scenario(lateral())
    space = problem.space
    settings = SearchSettings(population=30, generations=2, elite=2, refine_evaluations=0)
    evaluated = []

    def evaluate(vectors):
        evaluated.extend(vectors)
        return _fake_evaluations(vectors)

    def run(**overrides):
        evaluated.clear()
        ga = GeneticAlgorithm(space, replace(settings, **overrides), problem.feasible_many)
        drive(ga, evaluate)
        return ga

    plain = run(repair_tries=0)
    assert not all(problem.feasible(v) for v in evaluated)  # the repair has work to do
    assert plain.feasibility_checks == 0
    repaired = run(repair_tries=20)
    assert evaluated and all(problem.feasible(v) for v in evaluated)
    assert all(np.all(space.low <= v) and np.all(v <= space.high) for v in evaluated)
    assert repaired.feasibility_checks >= len(evaluated) == repaired.evaluations


def test_resume_with_repair_continues_as_the_uninterrupted_run():
    from pymrecon.algorithms.ga import GeneticAlgorithm

    problem = ReconstructionProblem.from_scenario(lateral())
    settings = SearchSettings(population=20, generations=3, elite=2, repair_tries=20)
    snapshots = []

    def new():
        return GeneticAlgorithm(problem.space, settings, problem.feasible_many)

    whole = new()
    drive(
        whole,
        _fake_evaluations,
        checkpoint=lambda: snapshots.append(json.loads(json.dumps(whole.state_dict()))),
    )
    resumed = new()
    resumed.load_state_dict(snapshots[1])
    drive(resumed, _fake_evaluations)
    assert [list(ind) for ind in resumed.population] == [list(ind) for ind in whole.population]
    assert resumed.feasibility_checks == whole.feasibility_checks > 0
    assert resumed.evaluations == whole.evaluations
