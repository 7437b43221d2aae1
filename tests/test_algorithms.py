"""The search algorithms as ask/tell objects: the protocol, the ranking of evaluation
records, and states that continue exactly where they were saved."""

from __future__ import annotations

import json

import numpy as np
import pytest
from deap import tools

from pymrecon.algorithms.algorithm import AskTellError
from pymrecon.algorithms.cmaes import CMAESRefinement
from pymrecon.algorithms.ga import GeneticAlgorithm, Individual, NoPhysicalCandidate
from pymrecon.inference.evaluation import Evaluation
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.scenario_file import load_scenario
from pymrecon.model.settings import SearchSettings
from pymrecon.reconstruction import drive

from .conftest import SCENARIOS


@pytest.fixture(scope="module")
def problem():
    return ReconstructionProblem.from_scenario(load_scenario(SCENARIOS / "oblique_lateral.toml"))


def at_rest(objective: float) -> Evaluation:
    return Evaluation((), (), 0.0, "", False, objective)


def moving(objective: float) -> Evaluation:
    return Evaluation((), (), 0.0, "time limit", True, objective)


def fake(vectors):
    """Deterministic stand-ins for simulations: a bowl, never below the threshold; every
    fifth candidate (by its first gene) not physical, every seventh still moving."""
    out = []
    for v in vectors:
        f = 1000.0 + float(np.sum(np.square(v)))
        key = int(abs(v[0]) * 1e6)
        if key % 5 == 0:
            out.append(Evaluation.not_physical(1e-3 * (key % 7), "made up"))
        elif key % 7 == 0:
            out.append(moving(f - 900.0))  # better objective, but still moving
        else:
            out.append(at_rest(f))
    return out


SETTINGS = SearchSettings(population=16, generations=4, elite=2, seed=9, refine_evaluations=0)


def test_the_ga_keeps_to_ask_then_tell(problem):
    ga = GeneticAlgorithm(problem.space, SETTINGS, problem.feasible_many)
    with pytest.raises(AskTellError, match="without ask"):
        ga.tell([])
    asked = ga.ask()
    assert len(asked) == SETTINGS.population and ga.best is None
    with pytest.raises(AskTellError, match="again before tell"):
        ga.ask()
    with pytest.raises(AskTellError, match="after a tell"):
        ga.state_dict()
    with pytest.raises(ValueError, match="3 evaluations for 16 asked"):
        ga.tell(fake(asked[:3]))
    row = ga.tell(fake(asked))
    assert row["gen"] == 0 and row["nevals"] == 16 and row["phase"] == "ga"
    assert row["feasible"] + row["time_limit"] + row["infeasible"] == 16
    assert ga.best is not None and not ga.done
    drive(ga, fake)
    assert ga.done and ga.stop_reason == "generation limit" and ga.gen == SETTINGS.generations
    with pytest.raises(AskTellError, match="stopped"):
        ga.ask()


def test_the_ga_ranks_rest_then_time_limit_then_not_physical(problem):
    """A candidate still moving at the time limit is never preferred to one at rest, even
    with a far better objective, and always to one whose impact is not physical."""
    ga = GeneticAlgorithm(problem.space, SETTINGS, problem.feasible_many)
    drive(ga, fake)
    ranked = tools.selBest(ga.population, len(ga.population))
    tiers = [ind.fitness.values[0] for ind in ranked]
    assert tiers == sorted(tiers) and {0.0, 2.0} <= set(tiers)
    population = []
    for evaluation in (Evaluation.not_physical(1e-9, "x"), moving(1.0), at_rest(1e6)):
        ind = Individual([0.0])
        ind.fitness.values = evaluation.rank
        population.append(ind)
    assert [ind.fitness.values[0] for ind in tools.selBest(population, 3)] == [0, 1, 2]
    # the logbook's objective columns are over the candidates at rest only
    row = ga.logbook[-1]
    objectives = [ind.fitness.values[2] for ind in ga.population if ind.fitness.values[0] == 0]
    assert row["best"] == min(objectives) and row["worst"] == max(objectives)
    assert row["mean"] == pytest.approx(np.mean(objectives))


def test_a_ga_state_continues_exactly(problem):
    saved = []
    whole = GeneticAlgorithm(problem.space, SETTINGS, problem.feasible_many)
    asked = []

    def record(vectors):
        asked.append(vectors)
        return fake(vectors)

    drive(whole, record, checkpoint=lambda: saved.append(json.dumps(whole.state_dict())))
    assert len(saved) == SETTINGS.generations + 1
    for k in (0, 2):
        resumed = GeneticAlgorithm(problem.space, SETTINGS, problem.feasible_many)
        resumed.load_state_dict(json.loads(saved[k]))
        state, then = json.loads(json.dumps(resumed.state_dict())), json.loads(saved[k])
        assert state.pop("elapsed_s") >= then.pop("elapsed_s")  # the clock goes on from there
        assert state == then
        again = []
        drive(resumed, lambda v, again=again: (again.append(v), fake(v))[1])
        assert again == asked[k + 1 :]
        assert [list(i) for i in resumed.population] == [list(i) for i in whole.population]
        assert resumed.cache == whole.cache
        strip = [{c: v for c, v in row.items() if c != "elapsed_s"} for row in resumed.logbook]
        assert strip == [{c: v for c, v in r.items() if c != "elapsed_s"} for r in whole.logbook]


def test_bounds_without_a_physical_impact_stop_at_the_first_ask(problem):
    ga = GeneticAlgorithm(problem.space, SETTINGS, lambda vectors: [False] * len(vectors))
    with pytest.raises(NoPhysicalCandidate, match="none of the 16 initial candidates"):
        ga.ask()


def refinement(problem, start, rank, **overrides):
    settings = SearchSettings(
        seed=4, refine_evaluations=400, refine_population=8, refine_target_mm=0.0, **overrides
    )
    return CMAESRefinement(problem.space, start, rank, settings, first_generation=7)


def test_the_refinement_keeps_the_global_numpy_generator_and_continues_exactly(problem):
    start = ((problem.space.low + problem.space.high) / 2).tolist()
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    whole = refinement(problem, start, at_rest(5000.0).rank)
    saved, asked = [], []

    def record(vectors):
        asked.append(vectors)
        return fake(vectors)

    drive(whole, record, checkpoint=lambda: saved.append(json.dumps(whole.state_dict())))
    assert np.array_equal(np.random.get_state()[1], before)  # nothing else moved it
    assert whole.stop_reason == "evaluation budget" and whole.evaluations == 400
    assert [row["gen"] for row in whole.logbook] == list(range(7, 7 + 50))
    resumed = refinement(problem, start, at_rest(5000.0).rank)
    resumed.load_state_dict(json.loads(saved[20]))
    again = []
    drive(resumed, lambda v: (again.append(v), fake(v))[1])
    assert again == asked[21:]
    assert resumed.best == whole.best and resumed.strategy.sigma == whole.strategy.sigma
    # the same seed, the same samples, whatever numpy's global generator was doing
    np.random.seed(999)
    other = refinement(problem, start, at_rest(5000.0).rank)
    assert other.ask() == asked[0]


def test_the_refinement_prefers_rest_to_a_better_objective_still_moving(problem):
    start = ((problem.space.low + problem.space.high) / 2).tolist()
    cma = refinement(problem, start, at_rest(5000.0).rank)
    asked = cma.ask()
    cma.tell([moving(1.0)] * len(asked))  # far better objectives, none at rest
    assert cma.best == (start, at_rest(5000.0).rank)
    row = cma.logbook[-1]
    assert row["time_limit"] == 8 and row["feasible"] == 0 and row["mean"] is None
    assert row["best"] == 5000.0  # the best so far
    asked = cma.ask()
    cma.tell([at_rest(4000.0 + i) for i in range(len(asked))])
    assert cma.best == (asked[0], at_rest(4000.0).rank)
    with pytest.raises(AskTellError):
        cma.tell([])


def test_drive_stops_on_request_once_there_is_a_best(problem):
    ga = GeneticAlgorithm(problem.space, SETTINGS, problem.feasible_many)
    assert drive(ga, fake, should_stop=lambda: True) is True
    assert ga.gen == 0 and len(ga.logbook) == 1  # the initial population, then no more
