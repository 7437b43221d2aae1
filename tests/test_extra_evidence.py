"""Evidence beyond the rest positions: reading it, refusing bad input, partial rest
evidence, the likelihood it enters, and the bundled scenario with every kind."""

from __future__ import annotations

import copy
import json
import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest
import tomlkit

from pymrecon.cli import main
from pymrecon.errors import InputError
from pymrecon.inference.posterior import Support, jacobian
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.results import evidence_residuals
from pymrecon.io.scenario_file import load_scenario, scenario_from_dict, scenario_to_toml
from pymrecon.model.evidence import (
    EDR_SPEED_SIGMA_KMH,
    IMPACT_POINT_SIGMA_M,
    MARK_SIGMA_M,
    ExtraEvidence,
    ImpactPoint,
    VehicleEvidence,
)
from pymrecon.model.scenario import RestEvidence

from .conftest import SCENARIOS

BUNDLED = SCENARIOS / "oblique_lateral_evidence.toml"


@pytest.fixture(scope="module")
def data():
    return tomllib.loads(BUNDLED.read_text())


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(BUNDLED)


def truth_vector(problem):
    s = problem.scenario
    return problem.space.encode(s.pre_impact, s.impact)


def refused(data, source="case.toml"):
    with pytest.raises(InputError) as info:
        scenario_from_dict(data, source)
    text = str(info.value)
    assert text.startswith(f"{source}: ") and "\n" not in text
    return text


# -- the bundled scenario: every kind, read, written back, fitted at the truth ------------


def test_the_bundled_scenario_has_every_kind_and_reads_back(scenario):
    extra = scenario.extra_evidence
    assert extra is not None and extra.impact_point is not None
    for key in scenario.names:
        ev = extra.vehicles[key]
        assert ev.direction and ev.path_points and ev.tyre_marks and ev.poses and ev.edr
    again = scenario_from_dict(tomllib.loads(scenario_to_toml(scenario)), scenario.source)
    assert again.extra_evidence == extra
    assert again.evidence == scenario.evidence


def test_at_the_truth_every_residual_is_far_inside_its_sigma(scenario):
    problem = ReconstructionProblem.from_scenario(scenario)
    names = problem.residual_names
    assert "impact_point_mm" in names and "A.mark1.FL_mm" in names and "B.edr_dv_lat_kmh" in names
    e = problem.evaluate(truth_vector(problem))
    assert e.at_rest
    # the truth written to 1 um, the marks to 5 mm, EDRs to 0.01 km/h: all << 0.1 sigma
    for name, r, s in zip(e.residual_names, e.residuals, e.sigmas, strict=True):
        assert abs(r) / s < 0.05, name
    # the batched path agrees with the one-candidate path
    batched = problem.evaluate_many([truth_vector(problem)])[0]
    # (rest markers: to the batched path's rounding near its cells' 2^20 m origins)
    np.testing.assert_allclose(batched.residuals, e.residuals, rtol=0, atol=1e-4)


def test_chi2_is_the_sum_of_the_whitened_squares_away_from_the_truth(scenario):
    problem = ReconstructionProblem.from_scenario(scenario)
    v = np.array(truth_vector(problem))
    v[problem.space.names.index("A.speed_kmh")] += 3.0
    v[problem.space.names.index("B.heading_deg")] -= 4.0
    v[problem.space.names.index("collision_x_m")] += 0.3
    e = problem.evaluate(v.tolist())
    white = problem.whitened_many([v.tolist()])[0]
    assert white.shape == (problem.components,)
    assert float(np.sum(white**2)) == pytest.approx(e.chi2, rel=1e-9)
    assert e.residual("A.edr_speed_kmh") == pytest.approx(3.0, abs=0.02)
    assert e.residual("B.direction_deg") == pytest.approx(-4.0, abs=1e-9)
    # the paper's fitness weighs the extra evidence at the rest markers' scale (50 mm)
    rest = math.sqrt(sum(r * r for r in e.residuals[:4]))
    extra = 50.0 * math.sqrt(
        sum((r / s) ** 2 for r, s in zip(e.residuals[4:], e.sigmas[4:], strict=True))
    )
    assert e.objective == pytest.approx(math.hypot(rest, extra), rel=1e-12)


def test_result_rows_name_value_sigma_and_default(scenario):
    # the impact point's sigma left out: its default, flagged
    extra = scenario.extra_evidence
    ip = ImpactPoint(position_m=extra.impact_point.position_m)
    s = replace(scenario, extra_evidence=replace(extra, impact_point=ip))
    problem = ReconstructionProblem.from_scenario(s)
    e = problem.evaluate(truth_vector(problem))
    rows = {r["name"]: r for r in evidence_residuals(s, e)}
    assert rows["impact_point_mm"]["sigma"] == pytest.approx(1000.0 * IMPACT_POINT_SIGMA_M)
    assert rows["impact_point_mm"]["default_sigma"] is True
    assert rows["A.mark1.FL_mm"]["default_sigma"] is False  # written explicitly
    assert rows["A.front_mm"]["default_sigma"] is None  # rest: the evidence does not say
    row = rows["A.edr_speed_kmh"]
    assert row["normalised"] == pytest.approx(row["value"] / row["sigma"], abs=1e-4)


def test_placement_applies_only_without_ground_evidence(scenario):
    assert not ReconstructionProblem.from_scenario(scenario).placement.applies
    edr_only = ExtraEvidence(
        vehicles={"A": VehicleEvidence(edr=scenario.extra_evidence.vehicles["A"].edr)}
    )
    assert ReconstructionProblem.from_scenario(
        replace(scenario, extra_evidence=edr_only)
    ).placement.applies


# -- bad input: one line naming the file and the field ---------------------------------


def _mark(data):
    return data["evidence"]["A"]["tyre_marks"][0]


CASES = [
    (
        lambda d: _mark(d).update(points_m=[[0.0, 0.0]]),
        "evidence.A.tyre_marks[0].points_m: needs 2",
    ),
    (lambda d: _mark(d).update(wheel="FX"), "evidence.A.tyre_marks[0].wheel: 'FX' is not a wheel"),
    (
        lambda d: d["evidence"]["A"]["edr"].update(speed_tolerance_kmh=-2.0),
        "evidence.A.edr.speed_tolerance_kmh: must be > 0",
    ),
    (
        lambda d: d["evidence"]["B"].update(
            edr={"speed_kmh": 35.0, "delta_v_lat_kmh": 19.8, "delta_v_tolerance_percent": -3.0}
        ),
        "evidence.B.edr.delta_v_tolerance_percent: must be > 0",
    ),
    (
        lambda d: _mark(d).update(points_m=[[5000.0, 0.0], [5001.0, 0.0]]),
        "evidence.A.tyre_marks[0].points_m: [5000, 0] lies 49",  # 49xx m from the scene
    ),
    (
        lambda d: d["evidence"]["impact_point"].update(sigma_m=0.0),
        "evidence.impact_point.sigma_m: must be > 0",
    ),
    (
        lambda d: d["evidence"].update(
            impact_point={"region_m": [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]}
        ),
        "evidence.impact_point.region_m: encloses no area",
    ),
    (
        lambda d: d["evidence"]["A"]["direction"].update(sigma_deg=-1.0),
        "evidence.A.direction.sigma_deg: must be > 0",
    ),
    (
        lambda d: d["evidence"]["A"]["poses"][0].update(heading_deg=math.nan),
        "evidence.A.poses[0].heading_deg: must be finite",
    ),
    (
        lambda d: d["evidence"]["A"]["edr"].update(speed_tolerance=2.0),
        "evidence.A.edr.speed_tolerance: unknown key; did you mean 'speed_tolerance_kmh'?",
    ),
    (
        lambda d: d["evidence"]["A"]["edr"].update(speed_tolerance_percent=3.0),
        "evidence.A.edr.speed_tolerance_percent: give a tolerance in km/h or %, not both",
    ),
    (
        lambda d: d["evidence"]["A"].update(tyre_marks=[{"wheel": "FL", "points_m": [1.0, 2.0]}]),
        "evidence.A.tyre_marks[0].points_m: must be a list of [x, y] points",
    ),
]


@pytest.mark.parametrize(("change", "message"), CASES)
def test_bad_extra_evidence_is_one_line_naming_the_field(data, change, message):
    d = copy.deepcopy(data)
    change(d)
    assert message in refused(d)


def test_the_cli_refuses_a_one_point_mark_with_exit_2(tmp_path, capsys):
    text = BUNDLED.read_text()
    first = text.index("points_m = [[", text.index("[[evidence.A.tyre_marks]]"))
    end = text.index("\n", first)
    bad = tmp_path / "bad.toml"
    bad.write_text(text[:first] + "points_m = [[1.0, 2.0]]" + text[end:])
    assert main(["reconstruct", str(bad), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "evidence.A.tyre_marks[0].points_m" in lines[0], err
    assert str(bad) in lines[0] and not (tmp_path / "r").exists()


def test_a_delta_v_of_a_vehicle_outside_the_crash_is_refused():
    data = tomllib.loads((SCENARIOS / "pushed_into_parked.toml").read_text())
    other = next(k for k in data["vehicles"] if k not in data["impact"].get("pair", ["A", "B"]))
    data["evidence"][other]["edr"] = {"speed_kmh": 0.0, "delta_v_long_kmh": 5.0}
    assert f"evidence.{other}.edr.delta_v_long_kmh: {other} is not in the primary impact" in (
        refused(data)
    )


# -- partial rest evidence: fewer residuals, wider intervals ---------------------------


def _laplace_sd(problem, genes):
    """The speeds' standard deviations of the posterior's quadratic approximation at the
    truth, with a weak Gaussian prior (sd: each gene's range) so that it is proper with
    fewer observations than genes: sqrt(diag((J^T J + W^-2)^-1)). Fewer residuals can
    only make them larger (J^T J of a subset is smaller in the Loewner order)."""
    v = truth_vector(problem)
    support = Support.of(problem.space)
    j = jacobian(problem.whitened_many, v, support)
    width = support.high - support.low
    cov = np.linalg.inv(j.T @ j + np.diag(1.0 / width**2))
    return [
        math.sqrt(cov[problem.space.names.index(g), problem.space.names.index(g)]) for g in genes
    ]


def test_partial_rest_evidence_is_accepted_with_fewer_residuals_and_wider_intervals():
    full = load_scenario(SCENARIOS / "oblique_lateral.toml")
    a, b = full.evidence
    cases = {
        "full": full,
        "B only front": replace(full, evidence={"A": a, "B": RestEvidence(front_m=b.front_m)}),
        "A only": replace(full, evidence={"A": a}),
    }
    problems = {k: ReconstructionProblem.from_scenario(s) for k, s in cases.items()}
    assert problems["B only front"].residual_names == ("A.front_mm", "A.rear_mm", "B.front_mm")
    assert problems["A only"].residual_names == ("A.front_mm", "A.rear_mm")
    assert problems["A only"].observations == 4
    for p in problems.values():
        e = p.evaluate(truth_vector(p))
        assert e.at_rest and e.objective < 1.0  # the truth still fits
        assert len(e.residuals) == len(p.residual_names) == len(e.sigmas)
    genes = ("A.speed_kmh", "B.speed_kmh")
    sd = {k: _laplace_sd(p, genes) for k, p in problems.items()}
    for g in range(2):
        assert sd["full"][g] <= sd["B only front"][g] * (1 + 1e-6) <= sd["A only"][g] * (1 + 1e-6)
    assert sd["A only"][1] > 1.5 * sd["full"][1]  # B's speed from A's rest alone: looser
    # placement fits the two points it has
    assert problems["A only"].placement.applies


def test_a_scenario_needs_some_evidence():
    full = load_scenario(SCENARIOS / "oblique_lateral.toml")
    none = replace(full, evidence={"A": RestEvidence(), "B": RestEvidence()})
    with pytest.raises(InputError, match="needs evidence"):
        ReconstructionProblem.from_scenario(none)


def test_partial_rest_evidence_simulates_and_reconstructs_from_the_cli(tmp_path, capsys):
    data = tomllib.loads((SCENARIOS / "oblique_lateral.toml").read_text())
    del data["evidence"]["B"]
    case = tmp_path / "case.toml"
    case.write_text(tomlkit.dumps(data))
    assert main(["simulate", str(case)]) == 0
    row = next(r for r in capsys.readouterr().out.splitlines() if r.startswith("rest error"))
    assert row.split()[-1] == "-"  # B: nothing measured
    out = tmp_path / "run"
    assert main(["reconstruct", str(case), "--out", str(out), "--no-uncertainty",
                 "--population", "20", "--generations", "2", "--no-refine"]) == 0  # fmt: skip
    result = json.loads((out / "result.json").read_text())
    assert [r["name"] for r in result["evidence_residuals"]] == ["A.front_mm", "A.rear_mm"]
    assert "rest_error_mm" not in result["solution"]["vehicles"]["B"]


def test_partial_rest_evidence_reads_from_a_file():
    data = tomllib.loads((SCENARIOS / "oblique_lateral.toml").read_text())
    del data["evidence"]["B"]
    del data["evidence"]["A"]["rear_m"]
    s = scenario_from_dict(data, "case.toml")
    assert s.evidence[0].measured == (True, False) and s.evidence[1].measured == (False, False)
    again = scenario_from_dict(tomllib.loads(scenario_to_toml(s)), "case.toml")
    assert again.evidence == s.evidence


# -- unknown sigmas: defaults, shown ---------------------------------------------------


def test_defaults_apply_where_no_sigma_is_given(data):
    d = copy.deepcopy(data)
    del _mark(d)["sigma_m"]
    edr = d["evidence"]["A"]["edr"]
    edr.pop("speed_tolerance_kmh")
    s = scenario_from_dict(d, "case.toml")
    problem = ReconstructionProblem.from_scenario(s)
    terms = {t.name: t for t in problem.extra.terms}
    assert terms["A.mark1.FL_mm"].sigma == 1000.0 * MARK_SIGMA_M
    assert terms["A.mark1.FL_mm"].default_sigma
    assert terms["A.edr_speed_kmh"].sigma == EDR_SPEED_SIGMA_KMH
    assert terms["A.edr_speed_kmh"].default_sigma and not terms["B.edr_speed_kmh"].default_sigma


def test_simulate_with_writes_evidence_that_fits_its_truth(tmp_path, capsys):
    out = tmp_path / "case.toml"
    items = "impact_point,A.edr,B.mark=RR,B.pose"
    base = str(SCENARIOS / "oblique_rear.toml")
    assert main(["simulate", base, "--write-evidence", str(out), "--with", items, "--json"]) == 0
    json.loads(capsys.readouterr().out)
    s = load_scenario(out)
    ev = s.extra_evidence
    assert ev.impact_point is not None and set(ev.vehicles) == {"A", "B"}
    assert ev.vehicles["B"].tyre_marks[0].wheel == "RR" and ev.vehicles["A"].edr.speed_kmh > 0
    problem = ReconstructionProblem.from_scenario(s)
    e = problem.evaluate(truth_vector(problem))
    assert all(abs(r) / sg < 0.05 for r, sg in zip(e.residuals, e.sigmas, strict=True))
    x = str(tmp_path / "x.toml")
    assert main(["simulate", base, "--write-evidence", x, "--with", "A.mark=FX"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--with" in err[0] and "'FX'" in err[0]
    assert main(["simulate", base, "--with", "impact_point"]) == 2  # nothing to write into


# -- a run with extra evidence checkpoints and resumes exactly ---------------------------


def test_a_search_on_every_kind_resumes_to_the_uninterrupted_result(tmp_path, scenario):
    from pymrecon.io.checkpoint import fingerprint, read_checkpoint, write_checkpoint
    from pymrecon.reconstruction import reconstruct, settings_from_scenario

    settings = settings_from_scenario(
        scenario, population=24, generations=4, refine_evaluations=0, posterior=False
    )
    whole = reconstruct(scenario, settings)
    saved = []
    part = reconstruct(
        scenario,
        settings,
        on_checkpoint=lambda s: saved.append(json.loads(json.dumps(s))),
        should_stop=lambda: len(saved) >= 2,
    )
    assert "interrupted" in part.stop_reason
    path = tmp_path / "checkpoint.json"
    write_checkpoint(path, fingerprint(scenario, settings), saved[-1])
    again = reconstruct(
        scenario, settings, resume=read_checkpoint(path, fingerprint(scenario, settings))
    )
    assert list(again.best.vector) == list(whole.best.vector)
    assert again.best.evaluation.residuals == whole.best.evaluation.residuals
    assert "A.mark1.FL_mm" in whole.best.evaluation.residual_names


def test_writing_simulated_evidence_keeps_the_analysts_sigma(tmp_path, capsys):
    text = (SCENARIOS / "oblique_lateral.toml").read_text()
    base = tmp_path / "base.toml"
    base.write_text(text.replace("[evidence]\n", "[evidence]\nsigma_m = 0.2\n", 1))
    assert load_scenario(base).evidence[0].front_sigma_m == 0.2
    out = tmp_path / "out.toml"
    assert main(["simulate", str(base), "--write-evidence", str(out), "--with", "A.edr"]) == 0
    s = load_scenario(out)
    assert all(e.sigmas_m() == (0.2, 0.2) for e in s.evidence)
    assert s.extra_evidence.vehicles["A"].edr is not None


def test_a_bad_with_item_is_refused_before_anything_is_written(tmp_path, capsys):
    out, run = tmp_path / "out.toml", tmp_path / "run"
    base = str(SCENARIOS / "oblique_lateral.toml")
    for items in ("A.mark=FX", "", "C.edr", "A.speed"):
        code = main(
            ["simulate", base, "--write-evidence", str(out), "--with", items, "--out", str(run)]
        )
        assert code == 2, items
        assert not out.exists() and not run.exists(), items
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--with" in err[0], err


def test_a_percent_tolerance_of_a_zero_reading_claims_no_exact_value():
    from pymrecon.model.evidence import EDR, EDR_PERCENT_SIGMA_MIN_KMH

    pulse = EDR(delta_v_long_kmh=-14.0, delta_v_lat_kmh=0.0, delta_v_tolerance_percent=10.0)
    assert pulse.delta_v_sigma_kmh(0.0) == EDR_PERCENT_SIGMA_MIN_KMH
    assert pulse.delta_v_sigma_kmh(-14.0) == pytest.approx(1.4)
    parked = EDR(speed_kmh=0.0, speed_tolerance_percent=10.0)
    assert parked.speed_sigma_kmh == EDR_PERCENT_SIGMA_MIN_KMH
    assert EDR(speed_kmh=50.0, speed_tolerance_percent=3.0).speed_sigma_kmh == pytest.approx(1.5)
