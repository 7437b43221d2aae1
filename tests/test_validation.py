"""Physically impossible input is refused in one line naming file, field and reason;
`simulate` runs every bundled scenario, says what it assumes, prints strict JSON and
wrapped angles, and does not overwrite measured evidence (issue 12)."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import re
import tomllib

import pytest

from pymrecon.cli import main
from pymrecon.errors import InputError
from pymrecon.io.export import dumps_strict
from pymrecon.io.scenario_file import load_scenario, scenario_from_dict
from pymrecon.model.scenario import (
    Bound,
    CrushEvidence,
    RestEvidence,
    SearchSpace,
    VehicleState,
)
from pymrecon.model.vehicle import Vehicle

from .conftest import SCENARIOS
from .test_scenario_file import set_path

BUNDLED = sorted(SCENARIOS.glob("*.toml"))
STIFFNESS = SCENARIOS / "oblique_lateral_stiffness.toml"


def strict_json(text):
    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def simulate_cli(capsys, *args):
    code = main(["simulate", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def data_of(name):
    return tomllib.loads((SCENARIOS / f"{name}.toml").read_text())


def refused(data, source="case.toml"):
    with pytest.raises(InputError) as info:
        scenario_from_dict(data, source)
    text = str(info.value)
    assert text.startswith(f"{source}: ") and "\n" not in text
    return info.value


# Item 1: a stiffness that is a gene ----------------------------------------------------


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
def test_every_bundled_scenario_simulates_with_strict_json(capsys, path):
    code, out, err = simulate_cli(capsys, path)
    assert code == 0, err
    code, out, err = simulate_cli(capsys, path, "--json")
    assert code == 0, err
    assert strict_json(out)["fitness_mm"] < 0.01


def test_simulate_of_a_searched_stiffness_takes_the_middle_of_its_bounds_and_says_so(capsys):
    code, out, err = simulate_cli(capsys, STIFFNESS)
    assert code == 0, err
    assert (
        "B.stiffness_b_npm2 = 775000 N/m^2: the middle of its search bounds [50000, 1500000] "
        "(not given; --set B.stiffness_b_npm2=V to choose)"
    ) in out
    assert "B.stiffness_a_npm = 31000 N/m: the middle of its search bounds" in out
    code, out, err = simulate_cli(capsys, STIFFNESS, "--json")
    data = strict_json(out)
    assert data["assumed"]["B.stiffness_b_npm2"]["value"] == 775000.0
    assert data["assumed"]["B.stiffness_b_npm2"]["unit"] == "N/m^2"
    assert data["crush"]["B"]["stiffness_b_npm2"] == 775000.0


def test_set_chooses_a_stiffness_the_scenario_leaves_to_the_search(capsys, tmp_path):
    code, out, err = simulate_cli(
        capsys, STIFFNESS, "--json", "--set", "B.stiffness_b_npm2=800000", "--out", tmp_path
    )
    assert code == 0, err
    data = strict_json(out)
    assert data["set"]["B.stiffness_b_npm2"]["value"] == 800000.0
    assert "B.stiffness_b_npm2" not in data["assumed"]
    assert data["crush"]["B"]["stiffness_b_npm2"] == 800000.0
    assert strict_json((tmp_path / "simulation.json").read_text()) == data
    for args, message in [
        (["--set", "A.stiffness_a_npm=1"], "--set: A.stiffness_a_npm: [crush.A] gives it"),
        (["--set", "B.stiffness_b_npm2=-5"], "--set: B.stiffness_b_npm2: must be > 0"),
        (["--set", "B.speed_kmh=5"], "--set: B.speed_kmh: only a crush stiffness"),
        (["--set", "B.stiffness_b_npm2=x"], "--set: 'B.stiffness_b_npm2=x': give NAME=VALUE"),
    ]:
        code, out, err = simulate_cli(capsys, STIFFNESS, *args)
        assert code == 2 and message in err and len(err.splitlines()) == 1, err


def test_a_stiffness_neither_given_nor_searched_is_refused_in_one_line(capsys, tmp_path):
    path = tmp_path / "unknown.toml"
    text = STIFFNESS.read_text()
    path.write_text(text.replace("stiffness_a_npm = [2000.0, 60000.0]\n", ""))
    code, out, err = simulate_cli(capsys, path)
    assert code == 2 and out == ""
    assert err == (
        f"pymrecon: error: {path}: crush.B.stiffness_a_npm: is neither given nor searched: "
        "give it in [crush.B], or --set B.stiffness_a_npm=VALUE to simulate with a value\n"
    )
    code, out, err = simulate_cli(capsys, path, "--set", "B.stiffness_a_npm=30000")
    assert code == 0 and "B.stiffness_a_npm = 30000 N/m: given on the command line" in out


# Item 3: physically impossible input ---------------------------------------------------


def test_an_impossible_speed_is_refused_and_json_never_holds_nan(capsys, tmp_path):
    path = tmp_path / "fast.toml"
    text = (SCENARIOS / "oblique_lateral.toml").read_text()
    path.write_text(text.replace("speed_kmh = 55.0", "speed_kmh = 1e300"))
    code, out, err = simulate_cli(capsys, path, "--json")
    assert code == 2 and out == ""
    assert f"{path}: pre_impact.A.speed_kmh: must be within [0, 500] km/h" in err
    with pytest.raises(InputError, match="speed_kmh: must be within"):
        VehicleState(speed_kmh=501.0, heading_deg=0.0, part_m=0.0)
    with pytest.raises(InputError, match=re.escape("non-finite vehicles.A.speed_kmh")):
        dumps_strict({"vehicles": {"A": {"speed_kmh": float("nan")}}})


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("pre_impact.A.yaw_rate_degps", 5000.0, "pre_impact.A.yaw_rate_degps: must be within"),
        ("pre_impact.B.sideslip_deg", 200.0, "pre_impact.B.sideslip_deg: must be within"),
        ("pre_impact.collision_place_m", [1e6, 0.0], "pre_impact.collision_place_m: 1e+06 m"),
        ("vehicles.A.mass_kg", 1e9, "vehicles.A.mass_kg: must be within [10, 200000] kg"),
        ("vehicles.B.length_m", 300.0, "vehicles.B.length_m: must be within [0.5, 60] m"),
        ("vehicles.A.radius_of_gyration_m", 40.0, "vehicles.A.radius_of_gyration_m: "),
        ("scene.mu", 7.0, "scene.mu: must be within [0, 2]"),
        ("impact.secondary_friction", 5.0, "impact.secondary_friction: must be within [0, 2]"),
        ("simulation.time_limit_s", 1e9, "simulation.time_limit_s: must be at most 600 s"),
        ("simulation.dt_s", 1e-300, "simulation.dt_s: 1e-300 s is finer than"),
    ],
)
def test_values_beyond_physical_limits_are_refused(field, value, message):
    error = refused(set_path(data_of("oblique_lateral"), field, value))
    assert message in str(error)


def test_rest_markers_must_fit_the_vehicles_marker_spacing():
    data = data_of("oblique_lateral")
    rx, ry = data["evidence"]["A"]["rear_m"]
    data = set_path(data, "evidence.A.front_m", [rx - 1.0, ry])  # 1 m from its rear
    error = refused(data)
    assert error.field == "evidence.A"
    assert str(error) == (
        "case.toml: evidence.A: front_m and rear_m are measured 1.00 m apart, vehicle A's "
        "markers are 4.60 m apart (tolerance 5 %): give the positions of the centres of its "
        "front and rear faces"
    )


def test_rest_outlines_inside_each_other_are_refused():
    data = data_of("oblique_lateral")
    (fx, fy), (rx, ry) = data["evidence"]["A"]["front_m"], data["evidence"]["A"]["rear_m"]
    mx, my, d = 0.5 * (fx + rx), 0.5 * (fy + ry), math.hypot(fx - rx, fy - ry)
    ux, uy = (fx - rx) / d, (fy - ry) / d  # B (4.0 m long) parked over A's rest position
    data["evidence"]["B"] = {
        "front_m": [mx + 2.0 * ux, my + 2.0 * uy],
        "rear_m": [mx - 2.0 * ux, my - 2.0 * uy],
    }
    error = refused(data)
    assert error.field == "evidence"
    assert "the rest outlines of A and B placed on the markers overlap by" in error.problem
    with pytest.raises(InputError, match="evidence: the rest outlines"):
        scenario = load_scenario(SCENARIOS / "oblique_lateral.toml")
        ev = scenario.evidence[0]
        twin = RestEvidence(ev.front_m, (ev.rear_m[0] - 0.4, ev.rear_m[1] + 0.3))
        dataclasses.replace(scenario, evidence=(ev, twin))


def test_a_crush_width_wider_than_the_damaged_face_is_refused():
    data = set_path(data_of("oblique_lateral_stiffness"), "crush.A.width_m", 1.9)
    assert str(refused(data)) == (
        "case.toml: crush.A.width_m: 1.9 m is wider than vehicle A's front face "
        "(1.8 m, tolerance 1 %)"
    )
    data = set_path(data_of("oblique_lateral_stiffness"), "crush.B.width_m", 4.5)
    assert "crush.B.width_m: 4.5 m is wider than vehicle B's left face (4 m" in str(refused(data))
    scenario = load_scenario(STIFFNESS)
    wide = dataclasses.replace(scenario.crush[0], width_m=2.5)
    with pytest.raises(InputError, match=r"crush\.A\.width_m"):
        dataclasses.replace(scenario, crush=(wide, scenario.crush[1]))


# Item 4: bounds checked when the file is read ------------------------------------------


@pytest.mark.parametrize(
    ("name", "field", "value", "message"),
    [
        (
            "oblique_lateral",
            "search.bounds.A.speed_kmh",
            [-100, 100],
            "low -100 km/h is below 0 km/h: a speed is within [0, 500] km/h",
        ),
        (
            "oblique_lateral",
            "search.bounds.B.speed_kmh",
            [10, 900],
            "high 900 km/h is above 500 km/h",
        ),
        (
            "oblique_rear_crush",
            "search.bounds.restitution",
            [0, 3],
            "high 3 is above 1: the restitution is within [0, 1]",
        ),
        (
            "oblique_lateral",
            "search.bounds.impulse_ratio",
            [-15, 0.5],
            "low -15 is below -10: the impulse ratio is within [-10, 10]",
        ),
        (
            "oblique_lateral",
            "search.bounds.A.yaw_rate_degps",
            {"low": -10.0, "high": 1000.0},
            "high 1000 deg/s is above 720 deg/s",
        ),
        (
            "oblique_lateral_stiffness",
            "search.bounds.B.stiffness_a_npm",
            [-2000.0, 60000.0],
            "low -2000 N/m is below 0 N/m",
        ),
        (
            "oblique_lateral_stiffness",
            "search.bounds.B.stiffness_b_npm2",
            [0.0, 60000.0],
            "low 0 N/m^2 is not above 0 N/m^2",
        ),
        (
            "oblique_lateral",
            "search.bounds.B.stiffness_a_npm",
            [2000.0, 60000.0],
            "there is no [crush] evidence to identify it from",
        ),
        (
            "oblique_lateral",
            "search.bounds.A.stiffness_b_npm2",
            [-1.0, -0.5],
            "low -1 N/m^2 is not above 0 N/m^2",
        ),
    ],
)
def test_bounds_are_checked_against_physical_ranges_when_the_file_is_read(
    name, field, value, message
):
    error = refused(set_path(data_of(name), field, value))
    assert error.field == field and error.source == "case.toml"
    assert message in error.problem


def test_bounds_built_in_python_are_checked_too():
    with pytest.raises(InputError, match=r"bounds\.A\.speed_kmh: low -100 km/h is below 0"):
        SearchSpace(bounds={"A.speed_kmh": Bound(-100.0, 100.0)})
    with pytest.raises(InputError, match=re.escape("unknown gene 'A.speed'")):
        SearchSpace(bounds={"A.speed": Bound(0.0, 100.0)})
    with pytest.raises(InputError, match="stiffness_b_npm2: must be > 0"):
        CrushEvidence((0.1, 0.1), 1.0, "front", 1000.0, 0.0)


# Item 5: angles wrapped to (-180, 180] -------------------------------------------------


def test_printed_and_exported_angles_lie_in_minus_180_to_180(capsys, tmp_path):
    path = tmp_path / "turned.toml"
    text = (SCENARIOS / "oblique_lateral.toml").read_text()
    text = text.replace("heading_deg = 0.0\n", "heading_deg = -720.0\n", 1)
    path.write_text(text.replace("heading_deg = 60.0\n", "heading_deg = 420.0\n", 1))
    code, out, err = simulate_cli(capsys, path, "--out", tmp_path / "out")
    assert code == 0, err
    rows = {line.split("  ")[0]: line.split()[-2:] for line in out.splitlines()}
    assert rows["pre-impact heading deg"] == ["0.0", "60.0"]
    code, plain, err = simulate_cli(capsys, SCENARIOS / "oblique_lateral.toml")
    assert code == 0, err
    as_given = {line.split("  ")[0]: line.split()[-2:] for line in plain.splitlines()}
    assert rows["rest heading deg"] == as_given["rest heading deg"]  # as with 0 and 60
    assert all(-180.0 < float(a) <= 180.0 for a in rows["rest heading deg"])
    assert "Fitness (paper's evaluation function): 0.0 mm" in out
    data = strict_json((tmp_path / "out" / "simulation.json").read_text())
    angles = [data["impact"]["normal_deg"]]
    for v in data["vehicles"].values():
        angles += [
            v["pre_impact"]["heading_deg"],
            v["post_impact"]["direction_deg"],
            v["delta_v_direction_deg"],
            v["pdof_deg"],
            v["rest_pose"]["heading_deg"],
        ]
    rows = list(csv.DictReader(io.StringIO((tmp_path / "out" / "trajectory.csv").read_text())))
    angles += [float(r["heading_deg"]) for r in rows]
    assert all(-180.0 < a <= 180.0 for a in angles)
    printed = float(as_given["rest heading deg"][0])
    assert data["vehicles"]["A"]["rest_pose"]["heading_deg"] == pytest.approx(printed, abs=0.05)


# Item 12: --write-evidence in place ----------------------------------------------------


def measured_copy(tmp_path):
    path = tmp_path / "measured.toml"
    text = (SCENARIOS / "oblique_lateral.toml").read_text()
    path.write_text(
        text.replace(
            'source = "simulated by pymrecon 0.1.0 from [pre_impact], dt = 0.002 s"',
            'source = "total station survey, 2 May 2024"',
        )
    )
    return path


def test_write_evidence_in_place_over_measured_evidence_needs_force(capsys, tmp_path):
    path = measured_copy(tmp_path)
    before = path.read_text()
    code, out, err = simulate_cli(capsys, path, "--write-evidence")
    assert code == 2 and out == "" and path.read_text() == before
    assert (
        f"pymrecon: error: {path}: --write-evidence: the file holds [evidence] that pymrecon "
        "did not simulate ('total station survey, 2 May 2024'); writing in place would "
        "overwrite it: give a FILE for a copy, or --force"
    ) in err
    code, out, err = simulate_cli(capsys, path, "--write-evidence", path)  # the same file
    assert code == 2 and path.read_text() == before
    link = tmp_path / "link.toml"  # a hard link is the same file under another name
    os.link(path, link)
    code, out, err = simulate_cli(capsys, link, "--write-evidence", path)
    assert code == 2 and path.read_text() == before
    other = tmp_path / "other.toml"  # an existing FILE is not replaced without --force
    other.write_text(before)
    code, out, err = simulate_cli(capsys, path, "--write-evidence", other)
    assert code == 2 and f"{other} exists" in err and other.read_text() == before
    code, out, err = simulate_cli(capsys, path, "--write-evidence", "--force")
    assert code == 0, err
    assert "simulated by pymrecon" in path.read_text()


def test_write_evidence_writes_the_time_step_that_produced_it(capsys, tmp_path):
    path = measured_copy(tmp_path)
    copy = tmp_path / "copy.toml"
    code, out, err = simulate_cli(capsys, path, "--dt", "0.001", "--write-evidence", copy)
    assert code == 0, err
    text = copy.read_text()
    assert "dt_s = 0.001\n" in text and "dt_s = 0.002" not in text
    assert "# The pre-impact state: here the known truth of the synthetic case." in text
    written = load_scenario(copy)
    assert written.simulation.dt_s == 0.001
    code, out, err = simulate_cli(capsys, copy, "--json")
    assert strict_json(out)["fitness_mm"] < 0.01  # the evidence is that dt's rest positions
    assert "total station" in path.read_text()  # the measured file is untouched


# Item 17 (part), now issue 13: any number of vehicles, by name -------------------------


@pytest.mark.parametrize("table", ["pre_impact", "evidence", "search.bounds"])
def test_a_table_of_a_vehicle_that_is_not_in_vehicles_is_refused_naming_it(table):
    data = data_of("oblique_lateral")
    node = data
    for key in table.split("."):
        node = node[key]
    node["C"] = dict(node["B"])
    error = refused(data)
    assert str(error) == f"case.toml: {table}.C: 'C' is not a vehicle of [vehicles] (A, B)"


def test_a_third_vehicle_is_accepted_and_its_missing_tables_are_named():
    data = data_of("oblique_lateral")
    data["vehicles"]["C"] = dict(data["vehicles"]["B"])
    # a vehicle left out of [evidence] is one whose rest was not measured: accepted
    assert str(refused(data)).startswith("case.toml: pre_impact.C: is missing")
    data["evidence"]["C"] = {"front_m": [30.0, 0.0], "rear_m": [26.0, 0.0]}
    error = str(refused(data))
    assert error.startswith("case.toml: pre_impact.C: is missing")
    data["pre_impact"]["C"] = {"position_m": [28.0, 0.0], "heading_deg": 0.0}
    from pymrecon.inference.genes import GeneSpace

    with pytest.raises(InputError, match=r"search\.bounds\.C\.x_m: is required"):
        GeneSpace.from_scenario(scenario_from_dict(data, "case.toml"))
    data["search"]["bounds"]["C"] = {"x_m": [28.0, 28.0], "y_m": [0.0, 0.0], "heading_deg": 0.0}
    scenario = scenario_from_dict(data, "case.toml")
    assert scenario.names == ("A", "B", "C") and scenario.others == ("C",)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda d: d["search"]["bounds"]["A"].update(x_m=[0.0, 1.0]),
            "search.bounds.A.x_m: unknown key",
        ),
        (
            lambda d: d["impact"].update(pair=["A", "Z"]),
            "impact.pair: 'Z' is not a vehicle (vehicles: A, B)",
        ),
        (
            lambda d: d["vehicles"].update({"2van": dict(d["vehicles"]["B"])}),
            "vehicles.2van: '2van' is not a vehicle name",
        ),
        (lambda d: d["vehicles"].pop("B"), "case.toml: vehicles: needs two or more vehicles"),
        (
            lambda d: d["impact"].update(pair=["A", "A"]),
            "impact.pair: names one vehicle twice ('A')",
        ),
    ],
)
def test_vehicle_names_genes_and_the_pair_are_checked(change, message):
    data = data_of("oblique_lateral")
    change(data)
    assert message in str(refused(data))


def test_vehicles_resting_engaged_and_crushed_faces_are_accepted():
    """Real evidence that the rigid model must take: vehicles at rest in contact overlap by
    their crush, a crushed front face brings the front marker back, a road train is long."""
    data = data_of("oblique_lateral")
    (fx, fy), (rx, ry) = data["evidence"]["A"]["front_m"], data["evidence"]["A"]["rear_m"]
    d = math.hypot(fx - rx, fy - ry)
    ux, uy = (fx - rx) / d, (fy - ry) / d
    # B right behind A, 0.5 m into it along A's axis (the two rigid outlines overlap)
    b_front = [rx + 0.5 * ux, ry + 0.5 * uy]
    length_b = data["vehicles"]["B"]["length_m"]
    data["evidence"]["B"] = {
        "front_m": b_front,
        "rear_m": [b_front[0] - length_b * ux, b_front[1] - length_b * uy],
    }
    scenario_from_dict(data, "case.toml")  # accepted: unmeasured crush explains 0.5 m
    data["evidence"]["B"]["front_m"] = [rx + 3.0 * ux, ry + 3.0 * uy]  # 3 m: impossible
    data["evidence"]["B"]["rear_m"] = [rx + (3.0 - length_b) * ux, ry + (3.0 - length_b) * uy]
    assert "more than unmeasured crush can explain" in refused(data).problem
    crushed = data_of("oblique_rear_crush")
    face = crushed["crush"]["A"]["face"]
    depth = max(crushed["crush"]["A"]["depths_m"])
    assert face in ("front", "rear")
    (fx, fy), (rx, ry) = crushed["evidence"]["A"]["front_m"], crushed["evidence"]["A"]["rear_m"]
    d = math.hypot(fx - rx, fy - ry)
    short = d * 0.95 - 0.9 * depth  # beyond survey error, within survey error plus crush
    scale = short / d
    crushed["evidence"]["A"]["front_m"] = [rx + (fx - rx) * scale, ry + (fy - ry) * scale]
    scenario_from_dict(crushed, "case.toml")
    # a 25.25 m, 72 t road train (one rigid body: articulation is not modelled)
    train = Vehicle.from_radius_of_gyration(
        6.5,
        mass_kg=72000.0,
        length_m=25.25,
        width_m=2.55,
        cm_to_front_axle_m=10.0,
        cm_to_rear_axle_m=11.0,
        front_track_m=2.05,
        rear_track_m=1.85,
    )
    assert train.length_m == 25.25
