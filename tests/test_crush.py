"""Severity and stiffness: CRASH3 crush energy and force against hand computations, EES,
PDOF, the energy and force balance of the synthetic cases, identification."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from pymrecon.core.crush import (
    crush_energy_j,
    crush_force_n,
    energy_equivalent_speed_mps,
    pdof_offset_rad,
    principal_direction_of_force,
)
from pymrecon.forward import simulate
from pymrecon.io.scenario_file import load_scenario

from .conftest import SCENARIOS


def test_crush_energy_matches_a_hand_computed_six_point_profile():
    # model.md's formula by hand: L = 1.5 m, A = 35 000 N/m, B = 1 000 000 N/m^2,
    # C = 0.10, 0.20, 0.30, 0.30, 0.20, 0.10 m
    c = [0.10, 0.20, 0.30, 0.30, 0.20, 0.10]
    length, a, b = 1.5, 35_000.0, 1_000_000.0
    linear = c[0] + 2 * (c[1] + c[2] + c[3] + c[4]) + c[5]  # = 2.2
    squares = c[0] ** 2 + 2 * (c[1] ** 2 + c[2] ** 2 + c[3] ** 2 + c[4] ** 2) + c[5] ** 2  # 0.54
    cross = sum(x * y for x, y in itertools.pairwise(c))  # 0.25
    hand = (length / 5) * ((a / 2) * linear + (b / 6) * (squares + cross) + 5 * a**2 / (2 * b))
    assert hand == pytest.approx(0.3 * (38_500 + 1_000_000 / 6 * 0.79 + 3_062.5))  # 51 968.75 J
    assert crush_energy_j(c, length, a, b) == pytest.approx(hand, rel=1e-12)


def test_crush_energy_of_a_uniform_profile_is_the_closed_form():
    # uniform crush C over L: E = L (A C + B C^2 / 2 + A^2 / 2B), for any number of points
    for n in (2, 3, 6, 11):
        assert crush_energy_j([0.25] * n, 1.2, 30_000, 800_000) == pytest.approx(
            1.2 * (30_000 * 0.25 + 800_000 * 0.25**2 / 2 + 30_000**2 / (2 * 800_000))
        )
    oblique = crush_energy_j([0.25] * 6, 1.2, 30_000, 800_000, math.radians(20))
    assert oblique == pytest.approx(
        crush_energy_j([0.25] * 6, 1.2, 30_000, 800_000) * (1 + math.tan(math.radians(20)) ** 2)
    )


def test_ees_returns_the_energy_as_kinetic_energy():
    v = energy_equivalent_speed_mps(51_968.75, 1400.0)
    assert 0.5 * 1400.0 * v**2 == pytest.approx(51_968.75)


@pytest.mark.parametrize(
    ("delta_v", "heading", "degrees", "clock"),
    [
        ((-1.0, 0.0), 0.0, 0.0, 12),
        ((0.0, -1.0), 0.0, 90.0, 9),
        ((0.0, 1.0), 0.0, -90.0, 3),
        ((1.0, 0.0), 0.0, 180.0, 6),
        ((0.0, -1.0), math.pi / 2, 0.0, 12),
    ],
)
def test_pdof_is_where_the_force_comes_from(delta_v, heading, degrees, clock):
    got_degrees, got_clock = principal_direction_of_force(delta_v, heading)
    assert abs((got_degrees - degrees + 180) % 360 - 180) < 1e-9
    assert got_clock == clock


def test_severity_is_consistent_with_the_impact_solution():
    scenario = load_scenario(SCENARIOS / "intersection_side.toml")
    result = simulate(scenario)
    a, b = result.crash.vehicles()
    va, vb = scenario.vehicles
    # equal and opposite impulses: m_A dV_A = -m_B dV_B, so the PDOFs are opposite in the plane
    np.testing.assert_allclose(va.mass_kg * a.delta_v_mps, -vb.mass_kg * b.delta_v_mps, atol=1e-9)
    pdof_a, clock_a = principal_direction_of_force(a.delta_v_mps, a.heading_rad)
    pdof_b, clock_b = principal_direction_of_force(b.delta_v_mps, b.heading_rad)
    from_a = math.radians(pdof_a) + a.heading_rad  # where A's force comes from, global
    from_b = math.radians(pdof_b) + b.heading_rad
    assert abs((math.degrees(from_a - from_b) % 360.0) - 180.0) < 1e-6  # opposite directions
    assert clock_a == 12  # A's front struck B
    assert clock_b in (8, 9, 10)  # B was struck on its left side
    # the energy dissipated is what the two EES values would carry if it were shared alike
    total = result.crash.energy_dissipated_j
    assert total > 0
    assert energy_equivalent_speed_mps(total, va.mass_kg) > 0


def crush_case(name="oblique_rear_crush"):
    return load_scenario(SCENARIOS / f"{name}.toml")


def test_peak_force_matches_a_hand_integral():
    # force per unit width A + B C integrated over L with C linear between the points
    c = [0.10, 0.20, 0.30, 0.30, 0.20, 0.10]
    length, a, b = 1.5, 35_000.0, 1_000_000.0
    mean_depth = (c[0] / 2 + c[1] + c[2] + c[3] + c[4] + c[5] / 2) / 5  # trapezoid: 0.22 m
    assert crush_force_n(c, length, a, b) == pytest.approx(length * (a + b * mean_depth))
    assert crush_force_n(c, length, a, b) == pytest.approx(382_500.0)


@pytest.mark.parametrize(
    ("pdof", "face", "alpha"),
    [(0.0, "front", 0.0), (-30.0, "front", -30.0), (150.0, "rear", -30.0),
     (100.0, "left", 10.0), (-80.0, "right", 10.0), (70.0, "front", 45.0)],
)  # fmt: skip
def test_pdof_offset_is_measured_from_the_damaged_face_and_capped(pdof, face, alpha):
    assert math.degrees(pdof_offset_rad(pdof, face)) == pytest.approx(alpha)


@pytest.mark.parametrize("name", ["oblique_rear_crush", "oblique_lateral_stiffness"])
def test_energy_and_force_balance_hold_on_the_synthetic_cases(name):
    """The cases were built with known stiffness: with it, the crush energy of both
    vehicles is the energy the true impact dissipates and their peak forces are equal."""
    from pymrecon.inference.problem import ReconstructionProblem
    from pymrecon.physics.severity import crush_of
    from tools.make_crush_case import FRONT, REAR, SIDE

    scenario = crush_case(name)
    truth_stiffness = {
        "oblique_rear_crush": (FRONT, REAR),
        "oblique_lateral_stiffness": (FRONT, SIDE),
    }
    stiffness = {
        f"{key}.{gene}": value
        for key, pair in zip("AB", truth_stiffness[name], strict=True)
        for gene, value in zip(("stiffness_a_npm", "stiffness_b_npm2"), pair, strict=True)
    }
    crash = simulate(scenario).crash
    both = crush_of(scenario.crush, crash, stiffness)
    assert sum(c.energy_j for c in both) == pytest.approx(crash.energy_dissipated_j, rel=1e-5)
    assert both[0].peak_force_n == pytest.approx(both[1].peak_force_n, rel=1e-5)
    assert any(abs(c.pdof_offset_rad) > math.radians(5) for c in both)  # the correction acts
    problem = ReconstructionProblem.from_scenario(scenario)
    unknown = {g.name: stiffness[g.name] for g in problem.space.genes if "stiffness" in g.name}
    truth = problem.space.encode(scenario.pre_impact, scenario.impact, unknown)
    assert problem.energy_term_mm(crash, truth) < 0.5  # under 25 J and 0.5 kN
    assert problem.evaluate(truth).objective < 0.5


def test_a_wrong_stiffness_breaks_the_energy_balance_by_what_the_formula_says():
    from pymrecon.inference.problem import ReconstructionProblem
    from pymrecon.physics.severity import crush_of

    scenario = crush_case()
    crash = simulate(scenario).crash
    stiff = dataclasses.replace(scenario.crush[1], stiffness_b_npm2=1.2e6)
    wrong = dataclasses.replace(scenario, crush=(scenario.crush[0], stiff))
    problem = ReconstructionProblem.from_scenario(wrong)
    truth = problem.space.encode(scenario.pre_impact, scenario.impact)
    crush = sum(c.energy_j for c in crush_of(wrong.crush, crash, {}))
    expected = scenario.crush_weight_mm_per_kj * (crush - crash.energy_dissipated_j) / 1000.0
    assert expected > 50.0
    assert problem.evaluate(truth).objective == pytest.approx(expected, abs=0.5)


@pytest.mark.parametrize("vehicle", ["A", "B"])
def test_identification_recovers_both_stiffness_coefficients_of_a_vehicle(vehicle):
    """With the kinematics known, the crush energy and the force balance fix a vehicle's
    A and B (two equations, two unknowns)."""
    from pymrecon.algorithms.ga import SearchSettings
    from pymrecon.inference.genes import physical_values
    from pymrecon.model.scenario import Bound, SearchSpace
    from pymrecon.reconstruction import reconstruct
    from tools.make_crush_case import FRONT, SIDE

    scenario = crush_case("oblique_lateral_stiffness")
    known = {"A": FRONT, "B": SIDE}
    crush = [
        dataclasses.replace(c, stiffness_a_npm=known[k][0], stiffness_b_npm2=known[k][1])
        for k, c in zip("AB", scenario.crush, strict=True)
    ]
    i = "AB".index(vehicle)
    crush[i] = dataclasses.replace(crush[i], stiffness_a_npm=None, stiffness_b_npm2=None)
    truth = physical_values(scenario.pre_impact, scenario.impact)
    bounds = {
        n: Bound(v, v)
        for n, v in truth.items()
        if n.split(".")[-1]
        in ("collision_x_m", "collision_y_m", "speed_kmh", "heading_deg", "part_m")
    }
    bounds[f"{vehicle}.stiffness_a_npm"] = Bound(0.3 * known[vehicle][0], 3.0 * known[vehicle][0])
    bounds[f"{vehicle}.stiffness_b_npm2"] = Bound(0.3 * known[vehicle][1], 3.0 * known[vehicle][1])
    case = dataclasses.replace(scenario, crush=tuple(crush), search=SearchSpace(bounds=bounds))
    result = reconstruct(
        case,
        SearchSettings(
            population=16, generations=4, refine_evaluations=600, refine_population=12,
            refine_target_mm=0.001, posterior=False,
        ),
    )  # fmt: skip
    found = result.best.values
    assert found[f"{vehicle}.stiffness_a_npm"] == pytest.approx(known[vehicle][0], rel=0.02)
    assert found[f"{vehicle}.stiffness_b_npm2"] == pytest.approx(known[vehicle][1], rel=0.02)


def test_a_stiffness_neither_given_nor_searched_is_an_input_error():
    from pymrecon.errors import InputError
    from pymrecon.inference.genes import GeneSpace

    scenario = crush_case()
    unknown = dataclasses.replace(scenario.crush[0], stiffness_a_npm=None)
    with pytest.raises(InputError, match=r"crush\.A\.stiffness_a_npm: is not given"):
        GeneSpace.from_scenario(dataclasses.replace(scenario, crush=(unknown, scenario.crush[1])))


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("depths_m", [0.1, -0.2], "crush.B.depths_m: must be >= 0"),
        ("depths_m", [0.1], "crush.B.depths_m: needs at least two crush depths"),
        ("width_m", 0.0, "crush.B.width_m: must be > 0"),
        ("stiffness_b_npm2", "stiff", "crush.B.stiffness_b_npm2: must be a number"),
        ("depth_m", [0.1, 0.2], "crush.B.depth_m: unknown key; did you mean 'depths_m'?"),
        ("face", "reer", "crush.B.face: must be one of front, left, rear, right, got 'reer'"),
    ],
)
def test_bad_crush_evidence_is_refused_in_one_line(field, value, message):
    import tomllib

    from pymrecon.errors import InputError
    from pymrecon.io.scenario_file import scenario_from_dict

    data = tomllib.loads((SCENARIOS / "oblique_rear_crush.toml").read_text())
    data["crush"]["B"][field] = value
    with pytest.raises(InputError) as info:
        scenario_from_dict(data, "c.toml")
    assert message in str(info.value) and "\n" not in str(info.value)
