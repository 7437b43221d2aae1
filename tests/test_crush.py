"""Severity: the CRASH3 crush energy against a hand computation, EES, PDOF."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from pymrecon.core.crush import (
    crush_energy_j,
    energy_equivalent_speed_mps,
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


def crush_case():
    return load_scenario(SCENARIOS / "oblique_rear_crush.toml")


def test_energy_balance_holds_on_the_synthetic_case_built_with_known_stiffness():
    from pymrecon.search.problem import ReconstructionProblem

    scenario = crush_case()
    problem = ReconstructionProblem.from_scenario(scenario)
    truth = problem.space.encode(scenario.pre_impact, scenario.impact)
    dissipated = simulate(scenario).crash.energy_dissipated_j
    energies = problem.crush_energies_j(truth)
    assert sum(energies) == pytest.approx(dissipated, rel=1e-5)
    assert problem.energy_term_mm(dissipated, truth) < 1.0  # under 10 J at 100 mm/kJ
    assert problem.evaluate(truth) < 1.0
    # a wrong stiffness breaks the balance and the fitness says so
    stiff = dataclasses.replace(scenario.crush[1], stiffness_b_npm2=1.2e6)
    wrong = ReconstructionProblem.from_scenario(
        dataclasses.replace(scenario, crush=(scenario.crush[0], stiff))
    )
    c_a, c_b = scenario.crush
    expected = (
        100.0
        * abs(
            crush_energy_j(c_a.depths_m, c_a.width_m, c_a.stiffness_a_npm, c_a.stiffness_b_npm2)
            + crush_energy_j(c_b.depths_m, c_b.width_m, c_b.stiffness_a_npm, 1.2e6)
            - dissipated
        )
        / 1000.0
    )
    assert expected > 100.0
    assert wrong.evaluate(truth) == pytest.approx(expected, abs=1.0)


def test_identification_recovers_an_unknown_stiffness():
    from pymrecon.scenario import Bound, SearchSpace
    from pymrecon.search.ga import SearchSettings
    from pymrecon.search.genes import physical_values
    from pymrecon.search.reconstruct import reconstruct

    scenario = crush_case()
    truth_b = scenario.crush[1].stiffness_b_npm2
    unknown = dataclasses.replace(scenario.crush[1], stiffness_b_npm2=None)
    truth = physical_values(scenario.pre_impact, scenario.impact)
    bounds = {
        n: Bound(v, v)
        for n, v in truth.items()
        if n.split(".")[-1]
        in ("collision_x_m", "collision_y_m", "speed_kmh", "heading_deg", "part_m")
    }
    bounds["B.stiffness_b_npm2"] = Bound(4.0e5, 1.6e6)
    case = dataclasses.replace(
        scenario, crush=(scenario.crush[0], unknown), search=SearchSpace(bounds=bounds)
    )
    result = reconstruct(
        case,
        SearchSettings(population=12, generations=4, refine_evaluations=200, refine_population=10),
    )
    found = result.best.values["B.stiffness_b_npm2"]
    assert found == pytest.approx(truth_b, rel=0.01)


def test_a_stiffness_neither_given_nor_searched_is_an_input_error():
    from pymrecon.errors import InputError
    from pymrecon.search.genes import GeneSpace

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
