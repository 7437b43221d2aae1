"""The road friction mu and each vehicle's mass as searched quantities (genes): declared
once, read from [search.bounds], and used by the forward model for each candidate (the
impact and the motion), in the one-candidate and in the batched path alike; a case that
does not search them is computed exactly as before."""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

import pymrecon.forward as forward
from pymrecon.errors import InputError
from pymrecon.forward import Inputs, run_forward, run_many, vehicle_with_mass
from pymrecon.inference.genes import GeneSpace
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.scenario_file import scenario_from_dict, scenario_to_toml
from pymrecon.model.quantities import BY_NAME
from pymrecon.model.scenario import FRICTION_MAX, Scene, gene_names
from pymrecon.model.vehicle import MASS_RANGE_KG
from pymrecon.motion.pymunk.engine import BodyStart
from pymrecon.motion.pymunk.motion_model import MotionModel
from pymrecon.units import kmh_to_mps

from .conftest import SCENARIOS, make_car

PAPER_CASES = ("oblique_lateral", "oblique_rear", "intersection_side", "pushed_into_parked")


def data_of(name: str) -> dict:
    return tomllib.loads((SCENARIOS / f"{name}.toml").read_text())


def with_inputs(
    name: str = "oblique_lateral",
    mu: object = (0.5, 0.9),
    masses: dict | None = None,
    evidence: bool = True,
):
    """A paper case that also searches mu and the masses given ({vehicle: bound})."""
    data = data_of(name)
    if not evidence:
        data.pop("evidence", None)
    bounds = data["search"]["bounds"]
    if mu is not None:
        bounds["mu"] = list(mu) if isinstance(mu, tuple) else mu
    for key, bound in (masses or {}).items():
        bounds.setdefault(key, {})["mass_kg"] = list(bound)
    return scenario_from_dict(data, f"{name}.toml")


def truth_with(space: GeneSpace, scenario, **genes: float) -> np.ndarray:
    """The scenario's known pre-impact state as a gene vector, with these genes set
    (keyword ``A__mass_kg`` for the gene "A.mass_kg")."""
    vector = space.encode(scenario.pre_impact, scenario.impact)
    for name, value in genes.items():
        vector[space.names.index(name.replace("__", "."))] = value
    return vector


def random_vectors(space: GeneSpace, truth: np.ndarray, n: int, seed: int, spread: float):
    """Candidates about the truth (spread: a fraction of each range), within the bounds."""
    rng = np.random.default_rng(seed)
    low, high = space.low, space.high
    return [
        np.clip(truth + rng.normal(0.0, spread, len(low)) * (high - low), low, high)
        for _ in range(n)
    ]


# -- the declaration and the scenario file --------------------------------------------


def test_mu_and_mass_are_declared_with_the_ranges_scene_and_vehicle_check():
    mu, mass = BY_NAME["mu"], BY_NAME["mass_kg"]
    assert (mu.low, mu.high, mu.open_low, mu.unit) == (0.0, FRICTION_MAX, True, "")
    assert mu.roles == ("case",) and mu.required == () and mu.default == "scene"
    assert (mass.low, mass.high, mass.unit) == (*MASS_RANGE_KG, "kg")
    assert mass.roles == ("pair", "other") and mass.required == () and mass.default == "vehicle"
    # the same limits Scene and Vehicle check
    Scene(mu=mu.high)
    with pytest.raises(InputError):
        Scene(mu=mu.high * 1.001)
    for m in MASS_RANGE_KG:
        make_car(mass_kg=m, radius_of_gyration_m=1.25)
    with pytest.raises(InputError):
        make_car(mass_kg=MASS_RANGE_KG[1] * 1.001)
    genes = gene_names(("A", "B", "van"), ("A", "B"))
    assert {"mu", "A.mass_kg", "B.mass_kg", "van.mass_kg"} <= set(genes)


def test_the_scenario_file_reads_mu_and_mass_bounds_and_writes_them_back():
    spec = {"low": 0.6, "high": 0.8, "likely": 0.7, "spread": 0.05}
    scenario = with_inputs(mu=spec, masses={"A": (1350, 1450)})
    bounds = scenario.search.bounds
    assert (bounds["mu"].low, bounds["mu"].high) == (0.6, 0.8)
    assert (bounds["mu"].likely, bounds["mu"].spread) == (0.7, 0.05)
    assert (bounds["A.mass_kg"].low, bounds["A.mass_kg"].high) == (1350.0, 1450.0)
    space = GeneSpace.from_scenario(scenario)
    gene = space.genes[space.names.index("mu")]
    assert (gene.low, gene.high, gene.likely, gene.spread) == (0.6, 0.8, 0.7, 0.05)
    assert "A.mass_kg" in space.names and space.fixed["B.mass_kg"] == 1150.0
    back = scenario_from_dict(tomllib.loads(scenario_to_toml(scenario)), "again.toml")
    assert back.search.bounds["mu"] == bounds["mu"]
    assert back.search.bounds["A.mass_kg"] == bounds["A.mass_kg"]


@pytest.mark.parametrize(
    ("mu", "masses", "field"),
    [
        ((0.0, 0.8), None, "search.bounds.mu"),
        ((0.5, 2.5), None, "search.bounds.mu"),
        ({"low": -0.1, "high": 0.8}, None, "search.bounds.mu"),
        (None, {"A": (5.0, 1450.0)}, "search.bounds.A.mass_kg"),
        (None, {"A": (1000.0, 3.0e5)}, "search.bounds.A.mass_kg"),
        (None, {"B": (0.0, 1000.0)}, "search.bounds.B.mass_kg"),
    ],
)
def test_bounds_beyond_the_physical_range_are_refused_in_one_line(mu, masses, field):
    with pytest.raises(InputError) as info:
        with_inputs(mu=mu, masses=masses)
    text = str(info.value)
    assert f"{field}:" in text and "\n" not in text
    assert ("(0, 2]" if "mu" in field else "[10, 200000] kg") in text


def test_a_vehicle_outside_the_pair_takes_a_mass_bound():
    scenario = with_inputs("pushed_into_parked", mu=None, masses={"van": (2000, 2600)})
    space = GeneSpace.from_scenario(scenario)
    assert "van.mass_kg" in space.names
    with pytest.raises(InputError, match=r"search\.bounds\.van\.mass_kg"):
        with_inputs("pushed_into_parked", mu=None, masses={"van": (2000, 1e6)})


# -- not searched: the scenario's own values, the usual path ----------------------------


@pytest.mark.parametrize("name", PAPER_CASES)
def test_unsearched_mu_and_masses_are_the_scenarios_own_and_give_no_inputs(name):
    scenario = with_inputs(name, mu=None)
    space = GeneSpace.from_scenario(scenario)
    assert "mu" not in space.names and not any(n.endswith(".mass_kg") for n in space.names)
    assert space.fixed["mu"] == scenario.scene.mu
    for key, vehicle in zip(scenario.names, scenario.vehicles, strict=True):
        assert space.fixed[f"{key}.mass_kg"] == vehicle.mass_kg
    assert space.inputs(space.low) is None and space.inputs(space.high) is None
    # bounds with low == high at the scenario's own values: not searched either
    fixed = with_inputs(
        name, mu=(scenario.scene.mu,) * 2, masses={"A": (scenario.vehicles[0].mass_kg,) * 2}
    )
    fixed_space = GeneSpace.from_scenario(fixed)
    assert fixed_space.names == space.names and fixed_space.inputs(space.low) is None


def test_mu_and_masses_fixed_at_other_values_are_used():
    scenario = with_inputs(mu=(0.6, 0.6), masses={"B": (1200.0, 1200.0)})
    space = GeneSpace.from_scenario(scenario)
    assert "mu" not in space.names and "B.mass_kg" not in space.names
    assert space.inputs(space.low) == Inputs(0.6, (1400.0, 1200.0))


@pytest.mark.parametrize("name", PAPER_CASES)
def test_an_unsearched_case_evaluates_exactly_as_with_its_own_inputs(name):
    scenario = with_inputs(name, mu=None)
    problem = ReconstructionProblem.from_scenario(scenario)
    space = problem.space
    truth = space.encode(scenario.pre_impact, scenario.impact)
    vectors = [truth, *random_vectors(space, truth, 11, seed=5, spread=0.05)]
    evaluations = problem.evaluate_many(vectors)
    # the evidence was simulated from the truth when the case was written: the model is
    # the same (the evidence is rounded to a micrometre)
    assert max(evaluations[0].residuals) < 0.01
    # the inputs path with the scenario's own mu and masses: identical, bit for bit
    own = Inputs.of(scenario)
    decoded = [space.decode(v) for v in vectors]
    rests = run_many(
        scenario, [p for p, _ in decoded], [i for _, i in decoded], [own] * len(vectors)
    )
    for evaluation, rest in zip(evaluations, rests, strict=True):
        if rest.markers_m is None:
            assert evaluation.violation > 0
            continue
        distances = problem.marker_distances_mm(rest.markers_m).ravel().tolist()
        assert list(evaluation.residuals[: len(distances)]) == distances
    one = run_forward(scenario, *decoded[0], inputs=own)
    np.testing.assert_array_equal(one.markers_rest_m, problem.forward(truth).markers_rest_m)


# -- the candidate's mu and masses in the forward model ----------------------------------


def test_a_mu_gene_gives_the_rest_positions_of_the_scenario_with_that_mu():
    scenario = with_inputs(mu=(0.5, 0.9))
    problem = ReconstructionProblem.from_scenario(scenario)
    space = problem.space
    for mu in (0.55, 0.7, 0.85):
        vector = truth_with(space, scenario, mu=mu)
        assert space.inputs(vector).mu == mu
        pre, impact = space.decode(vector)
        road = replace(scenario, scene=Scene(mu=mu, g_mps2=scenario.scene.g_mps2))
        expected = run_forward(road, pre, impact)
        got = problem.forward(vector)
        np.testing.assert_array_equal(got.markers_rest_m, expected.markers_rest_m)
        batched = problem.evaluate_many([vector])[0]
        np.testing.assert_allclose(
            batched.residuals, problem.evaluate(vector).residuals, rtol=0, atol=1e-5
        )
    # and mu matters: another friction, other rest positions (by metres, not rounding)
    low = problem.forward(truth_with(space, scenario, mu=0.55)).markers_rest_m
    high = problem.forward(truth_with(space, scenario, mu=0.85)).markers_rest_m
    assert np.max(np.abs(low - high)) > 0.5


def test_a_vehicle_of_another_mass_keeps_its_radius_of_gyration():
    car = make_car(mass_kg=1300.0, radius_of_gyration_m=1.25)
    assert vehicle_with_mass(car, 1300.0) is car
    heavy = vehicle_with_mass(car, 1625.0)
    assert heavy.mass_kg == 1625.0
    assert heavy.radius_of_gyration_m == pytest.approx(1.25, rel=1e-12)
    assert heavy.yaw_inertia_kgm2 == pytest.approx(1625.0 * 1.25**2, rel=1e-12)
    assert heavy.outline_local().tolist() == car.outline_local().tolist()
    assert heavy.wheels_local().tolist() == car.wheels_local().tolist()


def test_a_mass_gene_gives_the_rest_positions_of_the_scenario_with_that_mass():
    scenario = with_inputs(mu=None, masses={"A": (1300.0, 1500.0), "B": (1050.0, 1250.0)})
    problem = ReconstructionProblem.from_scenario(scenario)
    space = problem.space
    vector = truth_with(space, scenario, A__mass_kg=1480.0, B__mass_kg=1080.0)
    assert space.inputs(vector) == Inputs(0.7, (1480.0, 1080.0))
    pre, impact = space.decode(vector)
    a, b = scenario.vehicles
    heavier = replace(
        scenario, vehicles=(vehicle_with_mass(a, 1480.0), vehicle_with_mass(b, 1080.0))
    )
    expected = run_forward(heavier, pre, impact)
    got = problem.forward(vector)
    np.testing.assert_array_equal(got.markers_rest_m, expected.markers_rest_m)
    # the same as the scenario file with those masses (radius of gyration as given there)
    data = data_of("oblique_lateral")
    data["vehicles"]["A"]["mass_kg"], data["vehicles"]["B"]["mass_kg"] = 1480.0, 1080.0
    written = scenario_from_dict(data, "heavier.toml")
    np.testing.assert_allclose(
        got.markers_rest_m, run_forward(written, pre, impact).markers_rest_m, rtol=0, atol=1e-8
    )
    # and the masses matter: the scenario's own give rest positions metres away
    own = run_forward(scenario, pre, impact).markers_rest_m
    assert np.max(np.abs(own - got.markers_rest_m)) > 0.2


def test_the_impact_conserves_momentum_with_the_candidates_masses():
    scenario = with_inputs(mu=None, masses={"A": (900.0, 2500.0), "B": (700.0, 2000.0)})
    problem = ReconstructionProblem.from_scenario(scenario)
    space = problem.space
    truth = space.encode(scenario.pre_impact, scenario.impact)
    vectors = random_vectors(space, truth, 30, seed=2, spread=0.2)
    decoded = [space.decode(v) for v in vectors]
    inputs = [space.inputs(v) for v in vectors]
    # the one-candidate path, and the batched one (each candidate its own masses)
    one = [problem.forward(v).crash for v in vectors]
    batched = [r.crash for r in run_many(scenario, *zip(*decoded, strict=True), inputs)]
    checked, imbalance = 0, []
    for vector, crash in zip(vectors * 2, one + batched, strict=True):
        if not crash.feasible:
            continue
        masses = space.inputs(vector).mass_kg
        pair = [vehicle_with_mass(v, m) for v, m in zip(scenario.vehicles, masses, strict=True)]
        sides = list(zip(pair, crash.vehicles(), strict=True))
        momentum = np.linalg.norm(sum(v.mass_kg * c.velocity_before_mps for v, c in sides))
        change = sum(v.mass_kg * c.delta_v_mps for v, c in sides)
        assert np.linalg.norm(change) < 1e-9 * momentum
        # the impulse acts at the collision place: each vehicle's angular momentum about
        # it is kept (which holds only with the yaw inertia that goes with the mass)
        for v, c in sides:
            r = c.position_m - crash.collision_place_m
            dv, dw = c.delta_v_mps, c.yaw_rate_after_radps - c.yaw_rate_before_radps
            spin = v.yaw_inertia_kgm2 * dw + v.mass_kg * (r[0] * dv[1] - r[1] * dv[0])
            assert abs(spin) < 1e-9 * v.mass_kg * momentum
        # with the scenario's masses it would not balance
        wrong = sum(
            v.mass_kg * c.delta_v_mps for v, (_, c) in zip(scenario.vehicles, sides, strict=True)
        )
        imbalance.append(np.linalg.norm(wrong) / momentum)
        checked += 1
    assert checked >= 10 and max(imbalance) > 0.05


def counting_simulations(monkeypatch) -> list[int]:
    """How many candidates each call of simulate_many (the batched motion) gets."""
    calls: list[int] = []
    simulate_many = forward.simulate_many

    def counting(*args, **kwargs):
        calls.append(len(args[0]))
        return simulate_many(*args, **kwargs)

    monkeypatch.setattr(forward, "simulate_many", counting)
    return calls


@pytest.mark.parametrize(
    ("name", "masses", "atol_m"),
    [
        # two vehicles: the batched path's rounding only (its cells near 2^20 m)
        ("oblique_lateral", {"A": (1300.0, 1800.0), "B": (900.0, 1300.0)}, 1e-8),
        ("oblique_rear", {"A": (1000.0, 2000.0), "B": (1000.0, 2000.0)}, 1e-8),
        # B is pushed into the van: Chipmunk's solver may take those contacts in another
        # order among the other candidates of its space (as without these genes: see
        # tests/test_batch.py)
        (
            "pushed_into_parked",
            {"A": (1300.0, 1800.0), "B": (900.0, 1300.0), "van": (1800.0, 2800.0)},
            1e-6,
        ),
    ],
)
def test_batched_equals_one_candidate_for_different_mu_and_masses_per_candidate(
    monkeypatch, name, masses, atol_m
):
    scenario = with_inputs(name, mu=(0.5, 0.9), masses=masses)
    problem = ReconstructionProblem.from_scenario(scenario)
    space = problem.space
    truth = space.encode(scenario.pre_impact, scenario.impact)
    vectors = random_vectors(space, truth, 24, seed=9, spread=0.15)
    inputs = [space.inputs(v) for v in vectors]
    assert len({i.mu for i in inputs}) == len(vectors)
    assert len({i.mass_kg for i in inputs}) == len(vectors)
    decoded = [space.decode(v) for v in vectors]

    calls = counting_simulations(monkeypatch)
    rests = run_many(scenario, [p for p, _ in decoded], [i for _, i in decoded], inputs)
    many = problem.evaluate_many(vectors)
    monkeypatch.undo()
    physical = [i for i, r in enumerate(rests) if r.markers_m is not None]
    assert len(physical) >= 10
    assert calls == [len(physical)] * 2  # all the physical candidates in one space
    each = problem.evaluate_each(vectors)
    assert problem.feasible_many(vectors) == [problem.forward(v).feasible for v in vectors]
    for i, (rest, batched, one) in enumerate(zip(rests, many, each, strict=True)):
        alone = run_forward(scenario, *decoded[i], inputs=inputs[i])
        assert batched.violation == one.violation and rest.crash.status == alone.crash.status
        if i not in physical:
            assert alone.markers_rest_m is None and one.violation > 0
            continue
        np.testing.assert_allclose(rest.markers_m, alone.markers_rest_m, rtol=0, atol=atol_m)
        assert rest.time_limit_reached == alone.motion.time_limit_reached
        np.testing.assert_allclose(batched.residuals, one.residuals, rtol=0, atol=1e3 * atol_m)


def test_motion_model_records_follow_each_starts_vehicle_and_scene():
    car = make_car()
    heavy = vehicle_with_mass(car, 1900.0)
    roads = [Scene(mu=0.4), Scene(mu=0.9, air_density_kgpm3=0.0), Scene(mu=0.4)]

    def start(vehicle, speed):
        return BodyStart(vehicle, np.zeros(2), 0.3, np.array([speed, 1.0]), 0.5)

    starts = [start(v, s) for v in (car, heavy, make_car()) for s in (10.0, 20.0)]
    scenes = [roads[i % 3] for i in range(len(starts))]
    model = MotionModel.of(starts, scenes, 0.002)
    for i, (s, road) in enumerate(zip(starts, scenes, strict=True)):
        alone = MotionModel.of([s], road, 0.002).constants[0]
        assert model.constants[i].tobytes() == alone.tobytes()
    # one scene for all is the scene of each
    assert MotionModel.of(starts, roads[0], 0.002).constants.tobytes() == (
        MotionModel.of(starts, [roads[0]] * len(starts), 0.002).constants.tobytes()
    )
    with pytest.raises(ValueError, match="scenes"):
        MotionModel.of(starts, roads, 0.002)


def test_a_higher_mu_gives_a_shorter_slide_as_the_closed_form_says():
    # the van moves off straight, far from the crash: a locked-wheel slide of speed v
    # stops in v^2 / (2 mu g) (plus half a step's travel, v dt / 2), whatever its mass
    data = data_of("pushed_into_parked")
    data.pop("evidence")
    data["scene"]["air_density_kgpm3"] = 0.0
    data["pre_impact"]["van"] = {"position_m": [500.0, 0.6], "heading_deg": 0.0, "speed_kmh": 72.0}
    bounds = data["search"]["bounds"]
    bounds["mu"] = [0.3, 1.2]
    bounds["van"] = {
        "x_m": [500.0, 500.0],
        "y_m": [0.6, 0.6],
        "heading_deg": [0.0, 0.0],
        "speed_kmh": [72.0, 72.0],
        "mass_kg": [1000.0, 4000.0],
    }
    scenario = scenario_from_dict(data, "slide.toml")
    space = GeneSpace.from_scenario(scenario)
    cases = [(mu, m) for mu in (0.4, 0.7, 1.0) for m in (1000.0, 4000.0)]
    vectors = [truth_with(space, scenario, mu=mu, van__mass_kg=m) for mu, m in cases]
    decoded = [space.decode(v) for v in vectors]
    inputs = [space.inputs(v) for v in vectors]
    rests = run_many(scenario, [p for p, _ in decoded], [i for _, i in decoded], inputs)
    van = scenario.names.index("van")
    v, g, dt = kmh_to_mps(72.0), scenario.scene.g_mps2, scenario.simulation.dt_s
    slides = {}
    for (mu, mass), rest, vector in zip(cases, rests, vectors, strict=True):
        front, rear = rest.markers_m[van]
        centre_x = 0.5 * (front[0] + rear[0])  # the markers' middle: the outline's
        offset = 0.5 * (
            scenario.vehicle("van").cm_to_front_m - scenario.vehicle("van").cm_to_rear_m
        )
        distance = centre_x - offset - 500.0
        assert abs(front[1] - 0.6) < 1e-9 and abs(rear[1] - 0.6) < 1e-9  # straight
        expected = v**2 / (2.0 * mu * g)
        assert distance == pytest.approx(expected + 0.5 * v * dt, abs=1e-3)
        one = run_forward(scenario, *space.decode(vector), inputs=space.inputs(vector))
        np.testing.assert_allclose(one.markers_rest_m, rest.markers_m, rtol=0, atol=1e-8)
        slides[mu, mass] = distance
    for mu in (0.4, 0.7, 1.0):
        assert slides[mu, 1000.0] == pytest.approx(slides[mu, 4000.0], abs=1e-6)
    assert slides[0.4, 1000.0] > slides[0.7, 1000.0] > slides[1.0, 1000.0]
    assert math.isclose(slides[0.4, 1000.0] / slides[1.0, 1000.0], 2.5, rel_tol=2e-3)


def test_inputs_refuse_values_no_road_or_vehicle_has():
    with pytest.raises(InputError, match="mu"):
        Inputs(0.0, (1400.0, 1150.0))
    with pytest.raises(InputError, match="mu"):
        Inputs(FRICTION_MAX * 1.5, (1400.0, 1150.0))
    with pytest.raises(InputError, match="mass_kg"):
        Inputs(0.7, (1400.0, 5.0))
    scenario = with_inputs(mu=None)
    with pytest.raises(InputError, match="masses for 2 vehicles"):
        Inputs(0.7, (1400.0,)).vehicles(scenario)
    own = Inputs.of(scenario)
    assert own.scene(scenario) is scenario.scene
    assert all(a is b for a, b in zip(own.vehicles(scenario), scenario.vehicles, strict=True))


def test_encode_takes_mu_and_masses_from_others_else_the_scenarios_own():
    scenario = with_inputs(mu=(0.5, 0.9), masses={"A": (1300.0, 1500.0)})
    space = GeneSpace.from_scenario(scenario)
    own = space.encode(scenario.pre_impact, scenario.impact)
    assert own[space.names.index("mu")] == 0.7
    assert own[space.names.index("A.mass_kg")] == 1400.0
    given = space.encode(scenario.pre_impact, scenario.impact, {"mu": 0.6, "A.mass_kg": 1350.0})
    assert space.inputs(given) == Inputs(0.6, (1350.0, 1150.0))
    pre, impact = space.decode(given)
    assert pre == scenario.pre_impact and impact == scenario.impact
