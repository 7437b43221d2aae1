"""Scenario files: the bundled ones load, bad ones fail with one line naming file and field."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from pymrecon.errors import InputError
from pymrecon.forward import simulate
from pymrecon.inference.genes import physical_values
from pymrecon.io.scenario_file import (
    load_scenario,
    scenario_from_dict,
    scenario_to_toml,
    write_evidence,
)
from pymrecon.model.scenario import Bound, SearchSpace

from .conftest import SCENARIOS

BUNDLED = sorted(SCENARIOS.glob("*.toml"))


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
def test_bundled_scenarios_reproduce_their_own_evidence(path):
    """Each bundled case's evidence is its simulated truth (the paper's synthetic cases)."""
    scenario = load_scenario(path)
    assert scenario.pre_impact is not None and scenario.evidence is not None
    result = simulate(scenario)
    assert result.feasible
    assert result.fitness_mm(scenario.evidence) < 0.01  # written to 1 micrometre
    truth = physical_values(scenario.pre_impact, scenario.impact, scenario.pair)
    for name, bound in scenario.search.bounds.items():  # the truth lies inside the bounds
        key, _, gene = name.partition(".")
        if gene.startswith("stiffness"):  # not part of the pre-impact truth
            continue
        value = truth[name]
        if gene == "part_m":
            vehicle = scenario.vehicle(key)
            value = (
                value
                if bound.low >= 0
                else (value if value <= bound.high else value - vehicle.perimeter_m)
            )
        assert bound.contains(value), name


def base_data():
    return tomllib.loads((SCENARIOS / "oblique_lateral.toml").read_text())


def set_path(data, dotted, value):
    *parents, leaf = dotted.split(".")
    node = data
    for p in parents:
        node = node[p]
    if value is KeyError:
        del node[leaf]
    else:
        node[leaf] = value
    return data


BAD = [
    ("vehicles.A.mass_kg", -1200.0, "vehicles.A.mass_kg: must be > 0"),
    ("vehicles.A.mass_kg", "heavy", "vehicles.A.mass_kg: must be a number"),
    ("vehicles.A.mass_kg", float("nan"), "vehicles.A.mass_kg: must be finite"),
    ("vehicles.B.width_m", float("inf"), "vehicles.B.width_m: must be finite"),
    ("vehicles.A.mass_kgg", 1.0, "vehicles.A.mass_kgg: unknown key; did you mean 'mass_kg'?"),
    ("vehicles.A.cm_to_rear_axle_m", 4.0, "vehicles.A.cm_to_front_axle_m: the wheelbase"),
    ("vehicles.A.front_track_m", 2.5, "vehicles.A.front_track_m: 2.5 m is wider than the vehicle"),
    ("vehicles.B.length_m", KeyError, "vehicles.B.length_m: is required"),
    ("impact.restitution", 1.5, "impact.restitution: must be between 0 and 1"),
    ("impact.contact_normal", "C", "impact.contact_normal: must be"),
    ("scene.mu", 0, "scene.mu: must be > 0"),
    ("simulation.dt_s", 0.5, "simulation.dt_s: 0.5 s is too coarse"),
    (
        "pre_impact.A.collided_part",
        {"face": "frnt", "offset_m": 0.0},
        "pre_impact.A.collided_part.face: must be one of front, left, rear, right, "
        "got 'frnt'; did you mean 'front'?",
    ),
    (
        "pre_impact.A.collided_part",
        {"face": "front", "offset_m": 2.0},
        "pre_impact.A.collided_part.offset_m: 2 m is off the front face",
    ),
    ("pre_impact.B.speed_kmh", -3.0, "pre_impact.B.speed_kmh: must be >= 0"),
    ("pre_impact.collision_place_m", [1.0], "pre_impact.collision_place_m: must be [x, y]"),
    (
        "search.bounds.A.speed_kmh",
        [90.0, 30.0],
        "search.bounds.A.speed_kmh: low (90) is greater than high (30)",
    ),
    ("search.population", 10.5, "search.population: must be a whole number"),
    ("search.placement", "yes", "search.placement: must be true or false, got 'yes'"),
    ("evidence.A.front_m", [1.0, "x"], "evidence.A.front_m: must be a number"),
    ("evidnce", {}, "evidnce: unknown key; did you mean 'evidence'?"),
]


@pytest.mark.parametrize(
    ("field", "value", "message"), BAD, ids=[b[0] + "=" + repr(b[1])[:12] for b in BAD]
)
def test_bad_input_names_the_file_the_field_and_the_problem(field, value, message):
    data = set_path(base_data(), field, value)
    with pytest.raises(InputError) as info:
        scenario_from_dict(data, "case.toml")
    text = str(info.value)
    assert text.startswith("case.toml: ")
    assert message in text
    assert "\n" not in text


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "pymrecon.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
    )


def test_cli_bad_file_exits_2_with_one_line_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        (SCENARIOS / "oblique_lateral.toml").read_text().replace("mass_kg = 1400.0", "mass_kg = -1")
    )
    proc = run_cli("simulate", bad)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert lines == [f"pymrecon: error: {bad}: vehicles.A.mass_kg: must be > 0, got -1.0"]
    for content, expected in [("x = [", "not valid TOML"), (None, "no such file")]:
        path = tmp_path / "other.toml"
        if content is not None:
            path.write_text(content)
        else:
            path.unlink(missing_ok=True)
        proc = run_cli("simulate", path)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr
        assert expected in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_cli_unphysical_pre_impact_state_is_an_input_error(tmp_path):
    path = tmp_path / "opening.toml"
    path.write_text(
        (SCENARIOS / "oblique_lateral.toml")
        .read_text()
        .replace("impulse_ratio = 0.05 ", "impulse_ratio = -0.05 ")
    )
    proc = run_cli("simulate", path)
    assert proc.returncode == 2
    assert (
        "pre_impact: the impact is not physical: the impulse ratio has the opposite sign"
        in proc.stderr
    )


def test_cli_simulate_json_and_outputs_agree_with_the_python_api(tmp_path):
    path = SCENARIOS / "oblique_rear.toml"
    proc = run_cli("simulate", path, "--json", "--out", tmp_path / "out")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    result = simulate(load_scenario(path))
    for i, key in enumerate("AB"):
        v = data["vehicles"][key]
        np.testing.assert_allclose(
            v["rest_markers_m"]["front"], result.markers_rest_m[i, 0], atol=1e-6
        )
        assert v["delta_v_kmh"] == pytest.approx(
            3.6 * np.linalg.norm(result.crash.vehicles()[i].delta_v_mps), abs=1e-5
        )
    assert data["fitness_mm"] < 0.01
    assert json.loads((tmp_path / "out" / "simulation.json").read_text()) == data
    rows = (tmp_path / "out" / "trajectory.csv").read_text().splitlines()
    assert rows[0] == "time_s,vehicle,x_m,y_m,heading_deg"
    assert len(rows) - 1 == 2 * len(result.motion.trajectory.time_s)
    last_a = rows[-2].split(",")
    assert float(last_a[2]) == pytest.approx(result.motion.rest_position_m[0, 0], abs=1e-5)


def test_cli_text_output_names_every_reported_quantity():
    proc = run_cli("simulate", SCENARIOS / "oblique_lateral.toml")
    assert proc.returncode == 0, proc.stderr
    for label in (
        "PDOF deg (clock)",
        "post-impact speed km/h",
        "delta-V km/h",
        "rest x m",
        "rest front marker m",
        "rest rear marker m",
        "energy dissipated",
        "Fitness",
    ):
        assert label in proc.stdout


def test_write_evidence_builds_a_synthetic_case_that_round_trips(tmp_path):
    src = SCENARIOS / "intersection_side.toml"
    target = tmp_path / "case.toml"
    text = src.read_text().replace("speed_kmh = 50.0", "speed_kmh = 62.0")
    target.write_text(text)
    proc = run_cli("simulate", target, "--write-evidence")
    assert proc.returncode == 0, proc.stderr
    scenario = load_scenario(target)
    result = simulate(scenario)
    assert result.fitness_mm(scenario.evidence) < 0.01
    assert "# Intersection side impact" in target.read_text()  # comments kept
    before = load_scenario(src)
    assert not np.allclose(
        np.array([e.points() for e in before.evidence]),
        np.array([e.points() for e in scenario.evidence]),
    )
    # writing twice changes nothing
    once = target.read_text()
    evidence = dict(zip(scenario.names, scenario.evidence, strict=True))
    write_evidence(target, evidence, note=" from [pre_impact], dt = 0.002 s")
    assert target.read_text() == once


def test_write_evidence_refuses_positions_that_are_not_rest_positions(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(
        (SCENARIOS / "oblique_rear.toml")
        .read_text()
        .replace("time_limit_s = 30.0", "time_limit_s = 0.5")
    )
    before = path.read_text()
    proc = run_cli("simulate", path, "--write-evidence")
    assert proc.returncode == 2
    assert "--write-evidence: the vehicles were still moving at the time limit" in proc.stderr
    assert path.read_text() == before


def assert_same_scenario(a, b, path="scenario"):
    """Equal dataclass trees apart from ``source``; floats to 1e-12 (collided parts are
    written as a face and an offset, so their perimeter coordinate may round)."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            if f.name != "source":
                assert_same_scenario(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for key in a:
            assert_same_scenario(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_scenario(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12), (path, a, b)
    else:
        assert a == b and type(a) is type(b), (path, a, b)


def built_in_python():
    """The scenario scenarios/build_in_python.py builds (its build() function)."""
    spec = importlib.util.spec_from_file_location(
        "build_in_python", SCENARIOS / "build_in_python.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.build()


def round_trip(scenario):
    return scenario_from_dict(tomllib.loads(scenario_to_toml(scenario)), "written.toml")


@pytest.mark.parametrize("path", [*BUNDLED, "build_in_python.py"], ids=lambda p: str(p)[-30:])
def test_scenario_to_toml_round_trips(path):
    scenario = built_in_python() if path == "build_in_python.py" else load_scenario(path)
    back = round_trip(scenario)
    assert_same_scenario(scenario, back)
    assert back.source == "written.toml"
    assert round_trip(back) == back  # and once written, exactly
    text = scenario_to_toml(scenario)
    assert "collided_part = {" in text and "inf" not in text and "nan" not in text


def test_scenario_to_toml_keeps_part_bounds_across_s_0_with_likely_and_spread():
    scenario = built_in_python()
    perim = scenario.vehicles[0].perimeter_m
    bounds = dict(scenario.search.bounds)
    bounds["A.part_m"] = Bound(-0.6, 0.4, likely=-0.1, spread=0.2)  # across s = 0
    bounds["B.part_m"] = Bound(7.0, 8.0, likely=7.25, spread=0.5)  # along the car's right side
    case = dataclasses.replace(scenario, search=SearchSpace(bounds=bounds, settings={"seed": 4}))
    back = round_trip(case)
    assert_same_scenario(case, back)
    assert back.search.bounds["A.part_m"].likely == pytest.approx(-0.1, abs=1e-12)
    assert back.search.settings == {"seed": 4}
    # the same range one perimeter on holds the same parts: kept as the canonical range
    bounds["A.part_m"] = Bound(perim - 0.6, perim + 0.4)
    shifted = dataclasses.replace(scenario, search=SearchSpace(bounds=bounds))
    assert shifted.search.bounds["A.part_m"].low == pytest.approx(-0.6, abs=1e-12)
    assert shifted.search.bounds["A.part_m"].high == pytest.approx(0.4, abs=1e-12)
    assert_same_scenario(shifted, round_trip(shifted))
    # a range over a corner cannot be written as one face: refused where it is made
    bounds["A.part_m"] = Bound(0.5, 1.5)
    with pytest.raises(InputError, match=r"search\.bounds\.A\.collided_part: .* one face"):
        dataclasses.replace(scenario, search=SearchSpace(bounds=bounds))
