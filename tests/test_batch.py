"""The batched path (a generation in one Pymunk space) agrees with the one-candidate path."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pymrecon.algorithms.ga import SearchSettings
from pymrecon.forward import body_starts
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.scenario_file import load_scenario
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.motion.pymunk.engine import simulate_motion
from pymrecon.physics.crash import collide
from pymrecon.reconstruction import reconstruct

from .conftest import SCENARIOS


def objectives(evaluations):
    """The objective (the paper's fitness, mm; +inf for a candidate that is not physical)
    of each evaluation."""
    return [e.objective for e in evaluations]


def random_candidates(name, n, seed, spread=None):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    problem = ReconstructionProblem.from_scenario(scenario)
    rng = np.random.default_rng(seed)
    low, high = problem.space.low, problem.space.high
    truth = problem.space.encode(scenario.pre_impact, scenario.impact)
    vectors = []
    for _ in range(n):
        if spread is None:
            v = low + rng.random(len(low)) * (high - low)
        else:
            v = np.clip(truth + rng.normal(0, spread, len(low)) * (high - low), low, high)
        vectors.append(v.tolist())
    return scenario, problem, vectors


@pytest.mark.parametrize(
    ("name", "spread"),
    [("oblique_lateral", None), ("oblique_rear", 0.05), ("intersection_side", None)],
)
def test_batched_rest_positions_agree_with_the_one_candidate_path(name, spread):
    scenario, problem, vectors = random_candidates(name, 40, seed=11, spread=spread)
    pairs, singles, restitution, friction = [], [], [], []
    for v in vectors:
        pre, impact = problem.space.decode(v)
        crash = collide(scenario.vehicles, pre, impact)
        if not crash.feasible:
            continue
        starts = body_starts(scenario.vehicles, crash)
        pairs.append(tuple(starts))
        restitution.append(impact.restitution)
        friction.append(impact.secondary_friction)
        singles.append(
            simulate_motion(
                starts,
                scenario.scene,
                scenario.simulation,
                contact_restitution=impact.restitution,
                contact_friction=impact.secondary_friction,
            )
        )
    assert len(pairs) >= 10
    many = simulate_many(
        pairs,
        scenario.scene,
        scenario.simulation,
        contact_restitution=restitution,
        contact_friction=friction,
    )
    secondary = 0
    for one, batch in zip(singles, many, strict=True):
        np.testing.assert_allclose(batch.rest_position_m, one.rest_position_m, rtol=0, atol=1e-6)
        np.testing.assert_allclose(batch.rest_heading_rad, one.rest_heading_rad, rtol=0, atol=1e-6)
        assert batch.time_limit_reached == one.time_limit_reached
        # each candidate left the work when both its vehicles rested, not at the end of all
        assert batch.end_time_s == pytest.approx(one.end_time_s)
        secondary += bool(one.secondary_contact_times_s)
    assert len({round(b.end_time_s, 3) for b in many}) > 1
    assert secondary > 0  # later contacts, which the shapes must join Pymunk in time for


def test_batched_fitness_equals_one_by_one_and_ranks_infeasible_candidates():
    _, problem, vectors = random_candidates("oblique_lateral", 60, seed=5)
    each = problem.evaluate_each(vectors)
    many = problem.evaluate_many(vectors)
    np.testing.assert_allclose(objectives(many), objectives(each), rtol=1e-9, atol=1e-3)
    assert [e.physical for e in many] == [e.physical for e in each]
    assert any(not e.physical for e in many) and any(e.physical for e in many)


def test_candidates_do_not_interact():
    """The same candidate alone or among others, on any cell of the grid, rests alike."""
    _, problem, vectors = random_candidates("oblique_rear", 12, seed=2, spread=0.05)
    alone = objectives(problem.evaluate_many([v])[0] for v in vectors)
    together = objectives(problem.evaluate_many(vectors))
    reversed_ = objectives(problem.evaluate_many(vectors[::-1])[::-1])
    np.testing.assert_allclose(together, alone, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(reversed_, alone, rtol=1e-9, atol=1e-6)


def test_refinement_drives_the_fitness_below_a_millimetre_on_a_paper_case():
    scenario = load_scenario(SCENARIOS / "oblique_lateral.toml")
    settings = SearchSettings(
        population=40,
        generations=8,
        seed=1,
        refine_evaluations=2500,
        refine_target_mm=0.5,
        posterior=False,
    )
    result = reconstruct(scenario, settings)
    ga_best = min(e["best"] for e in result.logbook if e["phase"] == "ga")
    assert result.best.fitness_mm < 1.0 < ga_best
    assert result.evaluations <= 40 + 8 * 35 + 2500
    refine_rows = [e for e in result.logbook if e["phase"] == "refine"]
    # the batched search and the one-candidate re-simulation of the best agree to a micrometre
    assert refine_rows
    assert refine_rows[-1]["best"] == pytest.approx(result.best.fitness_mm, abs=1e-3)
    # the reported best is what the forward model gives for the reported genes
    assert result.best.forward.fitness_mm(scenario.evidence) == pytest.approx(
        result.best.fitness_mm
    )


@pytest.mark.parametrize("crushed", [False, True])
def test_grouping_changes_results_by_rounding_only(crushed):
    """A candidate's result is the same in any space to rounding; the search keeps its
    grouping fixed by its settings, so the worker count changes nothing. With rigid
    outlines (the pair's contact held) nearly always bit for bit: the cells' coordinates
    add exactly; with crushed ones Chipmunk's collision of the pair, from the first step,
    multiplies absolute coordinates, whose rounding differs from cell to cell."""
    scenario, _, vectors = random_candidates("oblique_lateral", 30, seed=9, spread=0.05)
    scenario = replace(scenario, simulation=replace(scenario.simulation, crushed_outlines=crushed))
    problem = ReconstructionProblem.from_scenario(scenario)
    whole = objectives(problem.evaluate_many(vectors))
    halves = objectives(problem.evaluate_many(vectors[:13]) + problem.evaluate_many(vectors[13:]))
    np.testing.assert_allclose(halves, whole, rtol=0, atol=1e-5 if crushed else 1e-6)  # mm
    if not crushed:
        assert sum(a == b for a, b in zip(whole, halves, strict=True)) >= len(whole) - 2


def test_bodies_joining_only_when_near_lose_no_contact(monkeypatch):
    """Bodies enter Pymunk's space only from the step that would bring a pair within 1 mm;
    with them in it all the time (after the crash contact is released) every contact is
    the same."""
    import pymrecon.motion.pymunk.pairs as pairs

    scenario, problem, vectors = random_candidates("oblique_rear", 30, seed=11, spread=0.05)
    runs = {}
    for near_m in (pairs.ENTER_GAP_M, 1e9):
        monkeypatch.setattr(pairs, "ENTER_GAP_M", near_m)
        monkeypatch.setattr(pairs, "LEAVE_GAP_M", 2 * near_m)
        runs[near_m] = []
        for v in vectors:
            pre, impact = problem.space.decode(v)
            crash = collide(scenario.vehicles, pre, impact)
            if crash.feasible:
                runs[near_m].append(
                    simulate_motion(
                        body_starts(scenario.vehicles, crash),
                        scenario.scene,
                        scenario.simulation,
                        contact_restitution=impact.restitution,
                        contact_friction=impact.secondary_friction,
                    )
                )
    gated, always = runs.values()
    assert sum(bool(m.secondary_contact_times_s) for m in always) >= 5
    for g, a in zip(gated, always, strict=True):
        assert g.secondary_contact_times_s == a.secondary_contact_times_s
        np.testing.assert_allclose(g.rest_position_m, a.rest_position_m, rtol=0, atol=1e-9)


def test_direct_chipmunk_calls_and_the_compiled_loop_step_exactly_like_pymunk(monkeypatch):
    """The steppers' direct Chipmunk calls (pymrecon.motion.pymunk.chipmunk.DirectChipmunk), in
    Python or in the compiled loop (chipmunk.run_steps), give bit for bit the motions of
    pymunk.batch and Space.step, later contacts included."""
    from pymrecon.motion.pymunk import chipmunk

    # this Pymunk passed the probes: the fast paths are the ones under test
    assert chipmunk.direct_ok() and chipmunk.compiled_loop_ok()
    # the candidates of the test above: at least 5 of them have later contacts
    scenario, problem, vectors = random_candidates("oblique_rear", 30, seed=11, spread=0.05)
    pre, impact = problem.space.decode(vectors[0])
    starts = body_starts(scenario.vehicles, collide(scenario.vehicles, pre, impact))
    runs = []
    for direct, compiled in ((True, True), (True, False), (False, False)):
        monkeypatch.setattr(chipmunk, "direct_ok", lambda direct=direct: direct)
        monkeypatch.setattr(chipmunk, "compiled_loop_ok", lambda compiled=compiled: compiled)
        motion = simulate_motion(starts, scenario.scene, scenario.simulation)
        runs.append(
            (
                problem.evaluate_many(vectors),
                problem.evaluate_each(vectors),
                motion.trajectory.position_m.tolist(),
                motion.secondary_contact_times_s,
            )
        )
    assert runs[0] == runs[1] == runs[2]
