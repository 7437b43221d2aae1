"""The evaluation record: residuals by name, the objective computed from them (the paper's
fitness, as the forward model computes it), the violation and reason of a non-physical
impact, the time limit, the rank that orders them, and a plain picklable form."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from pymrecon.forward import marker_errors_mm, run_many
from pymrecon.inference.evaluation import (
    AT_REST,
    NOT_PHYSICAL,
    STILL_MOVING,
    TIME_LIMIT,
    Evaluation,
    PaperFitness,
    rank_of_row,
    rank_row,
    residual_names,
)
from pymrecon.inference.problem import ReconstructionProblem, infeasibility
from pymrecon.io.scenario_file import load_scenario

from .conftest import SCENARIOS


def problem_of(name: str) -> ReconstructionProblem:
    return ReconstructionProblem.from_scenario(load_scenario(SCENARIOS / f"{name}.toml"))


def uniform(problem: ReconstructionProblem, n: int, seed: int) -> list[list[float]]:
    rng = np.random.default_rng(seed)
    low, high = problem.space.low, problem.space.high
    return (low + rng.random((n, len(low))) * (high - low)).tolist()


@pytest.mark.parametrize("name", ["oblique_lateral", "oblique_rear", "oblique_rear_crush"])
def test_the_objective_from_the_residuals_is_the_papers_fitness(name):
    """The residuals are each marker's distance (mm) and, with crush evidence, the energy
    (kJ) and force (kN) mismatches; the objective computed from them is today's fitness
    (the forward model's formula on the same rest markers) to a few units in the last place:
    a square root of each marker's distance, then its square, cannot be exact."""
    problem = problem_of(name)
    s = problem.scenario
    vectors = uniform(problem, 60, seed=3)
    evaluations = problem.evaluate_many(vectors)
    decoded = [problem.space.decode(v) for v in vectors]
    rests = run_many(s, [pre for pre, _ in decoded], [imp for _, imp in decoded])
    checked = 0
    for v, e, rest in zip(vectors, evaluations, rests, strict=True):
        if rest.markers_m is None:
            assert not e.physical and e.residuals == () and e.objective == math.inf
            assert e.violation == pytest.approx(infeasibility(rest.crash)) and e.violation > 0
            assert e.reason == rest.crash.reason
            continue
        assert e.residual_names == problem.residual_names
        distances = np.array(e.residuals[:4]).reshape(2, 2)
        measured = np.array([ev.points() for ev in problem.evidence])
        expected = 1000.0 * np.linalg.norm(rest.markers_m - measured, axis=-1)
        np.testing.assert_allclose(distances, expected, rtol=1e-15)
        today = float(np.sqrt(np.sum(marker_errors_mm(rest.markers_m, problem.evidence) ** 2)))
        energy = problem.energy_term_mm(rest.crash, v)
        if s.crush is not None:
            energy_kj, force_kn = e.residual("crush_energy_kj"), e.residual("crush_force_kn")
            both = problem.crush(v, rest.crash)
            assert energy_kj * 1000.0 == pytest.approx(
                rest.crash.energy_dissipated_j - sum(c.energy_j for c in both), rel=1e-12
            )
            assert force_kn * 1000.0 == pytest.approx(
                both[0].peak_force_n - both[1].peak_force_n, rel=1e-12
            )
            today = math.hypot(today, energy) if energy else today
        assert e.objective == pytest.approx(today, rel=1e-15, abs=0)
        checked += 1
    assert checked >= 20


def test_names_follow_the_vehicles_and_the_crush_evidence():
    assert problem_of("oblique_lateral").residual_names == (
        "A.front_mm",
        "A.rear_mm",
        "B.front_mm",
        "B.rear_mm",
    )
    assert problem_of("oblique_rear_crush").residual_names[4:] == (
        "crush_energy_kj",
        "crush_force_kn",
    )
    # any number of vehicles, in the scenario's order
    assert residual_names(("A", "B", "van"), False)[4:] == ("van.front_mm", "van.rear_mm")


def test_a_vehicle_still_moving_at_the_time_limit_ranks_between_rest_and_not_physical():
    problem = problem_of("oblique_lateral")
    s = problem.scenario
    truth = problem.space.encode(s.pre_impact, s.impact)
    short = dataclasses.replace(s, simulation=dataclasses.replace(s.simulation, time_limit_s=0.3))
    moving = ReconstructionProblem.from_scenario(short)
    [still] = moving.evaluate_many([truth.tolist()])
    assert still.physical and not still.at_rest and still.time_limit_reached
    assert still.reason == TIME_LIMIT and still.tier == STILL_MOVING
    assert math.isfinite(still.objective) and still.objective > 100.0
    rest = problem.evaluate(truth)
    assert rest.tier == AT_REST
    worse = Evaluation.physical_rest(("x",), (1e9,), lambda r: r[0], False)  # far, at rest
    barely = Evaluation.not_physical(0.0, "not closing")  # a violation of 0 is still > 0
    assert barely.violation > 0 and barely.tier == NOT_PHYSICAL and not barely.physical
    order = sorted([barely, still, worse, rest], key=lambda e: e.rank)
    assert order == [rest, worse, still, barely]


def test_the_record_is_plain_data_that_pickles_and_round_trips_through_json():
    problem = problem_of("oblique_rear_crush")
    vectors = uniform(problem, 30, seed=5)
    evaluations = problem.evaluate_many(vectors, placed=True)
    assert {e.physical for e in evaluations} == {True, False}
    assert pickle.loads(pickle.dumps(evaluations)) == evaluations
    import json

    for e in evaluations:
        text = json.dumps(e.to_json(), allow_nan=False)
        assert Evaluation.from_json(json.loads(text), problem.residual_names) == e
        assert rank_of_row(json.loads(json.dumps(rank_row(e.rank)))) == e.rank
        with pytest.raises(dataclasses.FrozenInstanceError):
            e.objective = 0.0  # type: ignore[misc]


def test_the_paper_fitness_combines_the_crush_terms_as_documented():
    f = PaperFitness(markers=4, crush=True, energy_weight_mm_per_kj=100.0)
    assert f((3.0, 4.0, 0.0, 0.0, 0.0, 55.0)) == 5.0  # the force term has no weight
    assert f((3.0, 4.0, 0.0, 0.0, -0.12, 0.0)) == pytest.approx(13.0)  # hypot(5, 12)
    g = PaperFitness(markers=4, crush=True, energy_weight_mm_per_kj=100.0, force_weight_mm_per_kn=2)
    assert g((0.0, 0.0, 0.0, 0.0, 0.03, 2.0)) == pytest.approx(5.0)  # hypot(3, 4)
    assert PaperFitness(markers=2)((6.0, 8.0)) == 10.0
