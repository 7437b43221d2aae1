"""Placement: the best rigid fit of rest points, and the invariance of the motion that makes
it exact (a shifted and turned collision comes to rest shifted and turned)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pymrecon.algorithms.ga import SearchSettings
from pymrecon.core.rigid_fit import best_rigid_fit, fitted_squared_error, rotate
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.scenario_file import load_scenario
from pymrecon.reconstruction import reconstruct

from .conftest import SCENARIOS


def _wide(k):
    return np.full(k, -1.0), np.full(k, 1.0), np.full((k, 2), -2.0), np.full((k, 2), 2.0)


def test_rigid_fit_recovers_a_known_turn_and_shift():
    rng = np.random.default_rng(4)
    k = 20
    target = rng.normal(scale=3.0, size=(4, 2))
    pivot = rng.normal(size=(k, 2))
    turn = rng.uniform(-0.8, 0.8, k)
    shift = rng.uniform(-1.5, 1.5, (k, 2))
    # points that the turn about the pivot and then the shift bring onto the target
    points = rotate(target - pivot[:, None] - shift[:, None], -turn) + pivot[:, None]
    found_turn, found_shift, error = best_rigid_fit(points, target, pivot, *_wide(k))
    np.testing.assert_allclose(found_turn, turn, atol=1e-12)
    np.testing.assert_allclose(found_shift, shift, atol=1e-12)
    assert np.all(error < 1e-20)


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.3), st.floats(0.0, 0.5))
def test_bounded_rigid_fit_stays_inside_and_is_the_best_there(seed, turn_limit, shift_limit):
    rng = np.random.default_rng(seed)
    k = 8
    target = rng.normal(scale=3.0, size=(4, 2))
    points = target + rng.normal(scale=0.5, size=(k, 4, 2))
    pivot = rng.normal(size=(k, 2))
    turn_low, turn_high = -rng.uniform(0, turn_limit, k), rng.uniform(0, turn_limit, k)
    shift_low = -rng.uniform(0, shift_limit, (k, 2))
    shift_high = rng.uniform(0, shift_limit, (k, 2))
    turn, shift, error = best_rigid_fit(
        points, target, pivot, turn_low, turn_high, shift_low, shift_high
    )
    assert np.all((turn_low <= turn) & (turn <= turn_high))
    assert np.all((shift_low <= shift) & (shift <= shift_high))
    before = np.sum((points - target) ** 2, axis=(1, 2))
    assert np.all(error <= before + 1e-12)
    # no turn on a fine grid of the interval does better (each with its best shift)
    a, b = points - pivot[:, None], target - pivot[:, None]
    for t in np.linspace(0.0, 1.0, 201):
        grid = turn_low + t * (turn_high - turn_low)
        at_grid = fitted_squared_error(a, b, grid, shift_low, shift_high)[1]
        assert np.all(error <= at_grid + 1e-9 * (1.0 + at_grid))  # the search's tolerance


def _problem(name):
    return ReconstructionProblem.from_scenario(load_scenario(SCENARIOS / f"{name}.toml"))


@pytest.mark.parametrize("name", ["oblique_lateral", "oblique_rear"])
def test_placed_candidates_simulated_again_give_their_placed_fitness(name):
    problem = _problem(name)
    space = problem.space
    rng = np.random.default_rng(11)
    vectors = (space.low + rng.random((40, len(space))) * (space.high - space.low)).tolist()
    placed = problem.evaluate_many(vectors, placed=True)
    plain = problem.evaluate_many(vectors)
    again = problem.evaluate_many([e.moved or v for e, v in zip(placed, vectors, strict=True)])
    physical = [i for i, e in enumerate(plain) if e.at_rest]
    assert len(physical) >= 20
    names = space.names
    moved_some = 0
    for i in physical:
        fitness, moved = placed[i].objective, placed[i].moved
        assert np.all(space.low <= moved) and np.all(np.asarray(moved) <= space.high)
        assert fitness <= plain[i].objective + 1e-9
        # the motion of the moved candidate is the moved motion (to rounding of the physics)
        assert again[i].objective == pytest.approx(fitness, abs=0.01)
        changed = {n for n, a, b in zip(names, vectors[i], moved, strict=True) if a != b}
        assert changed <= {"collision_x_m", "collision_y_m", "A.heading_deg", "B.heading_deg"}
        moved_some += bool(changed)
        if {"A.heading_deg", "B.heading_deg"} & changed:  # turned together
            ia, ib = names.index("A.heading_deg"), names.index("B.heading_deg")
            turn_a, turn_b = moved[ia] - vectors[i][ia], moved[ib] - vectors[i][ib]
            assert turn_a == pytest.approx(turn_b, abs=1e-9)
        assert plain[i].objective - fitness > 1.0 or not changed
    assert moved_some >= len(physical) // 2
    for i in set(range(len(vectors))) - set(physical):  # not physical: evaluated, not moved
        assert placed[i] == plain[i] and placed[i].moved is None


def test_a_shifted_and_turned_truth_is_placed_back_onto_the_truth():
    problem = _problem("oblique_lateral")
    s = problem.scenario
    truth = problem.space.encode(s.pre_impact, s.impact)
    names = problem.space.names
    off = truth.copy()
    off[names.index("collision_x_m")] += 0.20
    off[names.index("collision_y_m")] -= 0.15
    off[names.index("A.heading_deg")] += 2.5
    off[names.index("B.heading_deg")] += 2.5
    assert problem.evaluate(off).objective > 400.0
    [placed] = problem.evaluate_many([off.tolist()], placed=True)
    assert placed.objective < 0.01
    np.testing.assert_allclose(placed.moved, truth, atol=1e-5)


def test_a_contact_normal_fixed_in_the_ground_only_shifts():
    problem = _problem("oblique_lateral")
    s = problem.scenario
    # the true normal (B's left face, -30 degrees), fixed in the ground: 150 degrees, the
    # opposite, made every candidate of this test non-physical and the test vacuous
    fixed_normal = replace(s, impact=replace(s.impact, contact_normal=-30.0))
    problem = ReconstructionProblem.from_scenario(fixed_normal)
    space = problem.space
    rng = np.random.default_rng(2)
    vectors = (space.low + rng.random((30, len(space))) * (space.high - space.low)).tolist()
    plain = problem.evaluate_many(vectors)
    headings = [space.names.index(n) for n in ("A.heading_deg", "B.heading_deg")]
    placed = problem.evaluate_many(vectors, placed=True)
    shifted = [
        e.moved is not None and list(e.moved) != v for e, v in zip(placed, vectors, strict=True)
    ]
    assert sum(shifted) >= 10  # the collision place moved: placement works here
    for e, v, f in zip(placed, vectors, plain, strict=True):
        moved = e.moved or v
        assert [moved[i] for i in headings] == [v[i] for i in headings]
        assert e.objective <= f.objective + 1e-9


def test_placement_speeds_up_the_search_and_can_be_switched_off():
    scenario = load_scenario(SCENARIOS / "oblique_lateral.toml")
    settings = SearchSettings(
        population=30, generations=6, seed=5, refine_evaluations=0, posterior=False
    )
    placed = reconstruct(scenario, settings)
    plain = reconstruct(scenario, replace(settings, placement=False))
    assert placed.best.fitness_mm < plain.best.fitness_mm
    # the reported fitness is that of a fresh simulation of the reported genes
    assert placed.best.fitness_mm == pytest.approx(placed.logbook[-1]["best"], abs=0.01)
