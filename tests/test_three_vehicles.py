"""Three vehicles: a car pushed into a parked van (scenarios/pushed_into_parked.toml).

The primary impact is A into B; B's contact with the van is a secondary impact. The case
is reconstructed from the rest positions of all three."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pymrecon import SearchSettings, load_scenario, reconstruct, simulate
from pymrecon.inference.genes import physical_values
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.model.scenario import Bound

from .conftest import SCENARIOS

CASE = SCENARIOS / "pushed_into_parked.toml"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(CASE)


def test_the_van_is_struck_and_pushed_and_reported(scenario):
    result = simulate(scenario)
    motion = result.motion
    van = scenario.names.index("van")
    start = np.array(scenario.pre_impact.others["van"].position_m)
    moved = np.linalg.norm(motion.rest_position_m[van] - start)
    assert moved > 0.5  # pushed more than half a metre
    hits = [h for h in motion.secondary_impacts if van in h.bodies]
    assert hits and hits[0].bodies == (scenario.names.index("B"), van)
    # the van's momentum gain is what B's contact gave it, less the friction on the van
    assert hits[0].impulse_ns > 1000.0
    assert motion.never_parted == ()


def test_the_truth_reproduces_the_evidence_of_all_three_through_the_batched_path(scenario):
    problem = ReconstructionProblem.from_scenario(scenario)
    truth = physical_values(scenario.pre_impact, scenario.impact, scenario.pair)
    vector = [truth[name] for name in problem.space.names]
    one = problem.evaluate(vector)
    assert one.residual_names[:6] == (
        "A.front_mm",
        "A.rear_mm",
        "B.front_mm",
        "B.rear_mm",
        "van.front_mm",
        "van.rear_mm",
    )
    assert one.physical and one.objective < 0.01  # the evidence is written to 1 micrometre
    rng = np.random.default_rng(3)
    low, high = problem.space.low, problem.space.high
    near = np.clip(vector + rng.normal(0, 0.01, (7, len(vector))) * (high - low), low, high)
    batch = problem.evaluate_many([vector, *near.tolist()])
    each = problem.evaluate_each([vector, *near.tolist()])
    for b, e in zip(batch, each, strict=True):
        assert b.physical == e.physical
        if b.physical:  # to rounding (cells near 2^20 m; see motion/pymunk/batched.py)
            assert b.objective == pytest.approx(e.objective, abs=1e-4)


def test_placement_does_not_apply_and_the_result_says_so(scenario):
    problem = ReconstructionProblem.from_scenario(scenario)
    assert not problem.placement.applies and "van" in problem.placement.why_not


def test_a_search_recovers_the_pre_impact_state_from_the_three_rest_positions(scenario):
    """Bounds about the truth (as an analyst narrows them from the scene), a short GA and
    refinement: the rest positions of all three are fitted and the speeds recovered."""
    truth = physical_values(scenario.pre_impact, scenario.impact, scenario.pair)
    half = {
        "A.speed_kmh": 4.0,
        "B.speed_kmh": 4.0,
        "A.heading_deg": 1.0,
        "B.heading_deg": 1.0,
        "collision_x_m": 0.1,
        "collision_y_m": 0.1,
    }
    bounds = dict(scenario.search.bounds)
    for name, h in half.items():
        bounds[name] = Bound(truth[name] - h, truth[name] + h)
    narrowed = dataclasses.replace(
        scenario, search=dataclasses.replace(scenario.search, bounds=bounds)
    )
    settings = SearchSettings(
        seed=1, population=40, generations=10, refine_evaluations=800, posterior=False
    )
    result = reconstruct(narrowed, settings)
    assert result.best.physical
    assert result.converged and result.best.fitness_mm < 100.0  # 6 markers: mm each
    error = result.truth_error()
    for key in ("A", "B"):
        # of 60 and 10 km/h: the rest positions leave a family open along which A is slower
        # and B faster (full searches of the bundled case: A -0.6 to -2.3, B +0.5 to +2.4)
        assert abs(error[key]["speed_kmh"]) < 2.5
    assert any("placement" in w for w in result.warnings())


def renamed(data: dict, names: dict[str, str]) -> dict:
    """The scenario data with its vehicles renamed (every per-vehicle table and the pair)."""
    out = dict(data)
    for table in ("vehicles", "pre_impact", "evidence"):
        out[table] = {names.get(k, k): v for k, v in data[table].items()}
    search = dict(data["search"])
    search["bounds"] = {names.get(k, k): v for k, v in data["search"]["bounds"].items()}
    out["search"] = search
    impact = dict(data["impact"])
    impact["pair"] = [names.get(k, k) for k in impact["pair"]]
    impact["contact_normal"] = names.get(impact["contact_normal"], impact["contact_normal"])
    out["impact"] = impact
    return out


def test_names_and_the_order_of_the_pair_do_not_change_the_physics():
    """The contact plane is the named vehicle's face whatever the vehicles are called and
    whichever of the pair is written first (the face of B, the struck rear, here)."""
    import tomllib

    from pymrecon.io.scenario_file import scenario_from_dict

    data = tomllib.loads(CASE.read_text())
    base = simulate(load_scenario(CASE))
    cars = renamed(data, {"A": "car", "B": "truck"})
    assert cars["impact"]["contact_normal"] == "truck"
    for variant in (cars, {**cars, "impact": {**cars["impact"], "pair": ["truck", "car"]}}):
        scenario = scenario_from_dict(variant, "case.toml")
        result = simulate(scenario)
        # the same rest positions, vehicle by vehicle, as the case with A and B
        order = [{"car": "A", "truck": "B"}.get(n, n) for n in scenario.names]
        assert order == ["A", "B", "van"]
        assert np.allclose(result.markers_rest_m, base.markers_rest_m, atol=1e-9)
        assert result.fitness_mm(scenario.evidence) < 0.01
    # "B" names the second of the pair only where no vehicle is called so
    from pymrecon import ImpactModel, Scenario
    from pymrecon.errors import InputError

    case = load_scenario(CASE)
    vehicles = dict(zip(case.names, case.vehicles, strict=True))
    with pytest.raises(
        InputError, match=r"impact\.contact_normal: must be \"A\" or \"van\" .* got 'B'"
    ):
        Scenario(vehicles=vehicles, impact=ImpactModel(pair=("A", "van"), contact_normal="B"))
    with pytest.raises(InputError, match=r"must be \"van\" or \"A\" .* got 'B'"):
        Scenario(vehicles=vehicles, impact=ImpactModel(pair=("van", "A")))  # the default "B"
    named = Scenario(vehicles=vehicles, impact=ImpactModel(pair=("van", "A"), contact_normal="A"))
    assert named.impact.normal_vehicle() == 1  # A, the second of the pair
    cars = {"car": case.vehicles[0], "truck": case.vehicles[1]}
    assert Scenario(vehicles=cars).impact.contact_normal == "truck"  # "B": the second


def test_a_crash_pair_that_never_parts_is_warned_about(scenario):
    """A spinning into B keeps their outlines overlapping: the held crash contact is never
    released, so A turns through B (1.6 m deep at rest). Said, never silent."""
    from pymrecon import VehicleState
    from pymrecon.cli import _format_simulation
    from pymrecon.io.export import forward_to_dict

    a, b = scenario.pair_vehicles
    pre = dataclasses.replace(
        scenario.pre_impact,
        a=VehicleState(62.0, 10.0, a.part_from_face("front", 0.35)),
        b=VehicleState(8.0, 0.0, b.part_from_face("rear", -0.20)),
    )
    rigid = dataclasses.replace(scenario.simulation, crushed_outlines=False)  # the pair held
    scenario = dataclasses.replace(scenario, simulation=rigid)
    spun = dataclasses.replace(
        scenario,
        pre_impact=pre,
        impact=dataclasses.replace(scenario.impact, restitution=0.15),
        evidence=None,
    )
    result = simulate(spun)
    assert result.motion.never_parted == (scenario.pair_index,)
    assert simulate(scenario).motion.never_parted == ()  # the bundled case parts
    text = _format_simulation(forward_to_dict(spun, result))
    assert "WARNING: A and B never parted after the primary impact" in text
