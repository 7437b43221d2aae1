"""The synthetic case generator of the coverage benchmark (tools/coverage_cases.py)."""

from __future__ import annotations

import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from pymrecon.forward import run_forward, simulate
from pymrecon.inference.genes import GeneSpace

TOOLS = Path(__file__).resolve().parent.parent / "tools"
if str(TOOLS) not in sys.path:  # tools/ is not a package
    sys.path.insert(0, str(TOOLS))

import coverage_cases as cc  # noqa: E402

SEED = 1
SIGMA_M = 0.05


@pytest.fixture(scope="module")
def cases() -> list[cc.Case]:
    return cc.make_cases(40, SEED, SIGMA_M)


def _relative_heading(case: cc.Case) -> float:
    pre = case.scenario.pre_impact
    return cc._wrap_deg(pre.b.heading_deg - pre.a.heading_deg)


def _parts(case: cc.Case) -> list[tuple[str, float]]:
    """Each vehicle's collided face and offset."""
    states = zip(case.scenario.vehicles, case.scenario.pre_impact.states(), strict=True)
    return [v.face_of_part(s.part_m) for v, s in states]


def _faces(case: cc.Case) -> tuple[str, str]:
    a, b = (face for face, _ in _parts(case))
    return a, b


def _offsets(case: cc.Case) -> tuple[float, float]:
    a, b = (offset for _, offset in _parts(case))
    return a, b


def test_deterministic_for_a_seed_and_different_for_another(cases):
    again = cc.make_cases(8, SEED, SIGMA_M)
    for first, second in zip(cases[:8], again, strict=True):  # case i depends on (seed, i) only
        assert first.kind == second.kind
        assert first.truth == second.truth
        assert first.scenario == second.scenario
        assert first.noise_free_evidence == second.noise_free_evidence
    other = cc.make_cases(8, SEED + 1, SIGMA_M)
    assert [c.kind for c in other] == [c.kind for c in again]
    for a, b in zip(again, other, strict=True):
        assert a.truth["A.speed_kmh"] != b.truth["A.speed_kmh"]
        assert not np.allclose(a.noise_m(), b.noise_m())


def test_every_kind_appears_at_least_five_times_in_forty(cases):
    counts = Counter(c.kind for c in cases)
    assert len(cc.KINDS) >= 6
    assert set(counts) == set(cc.KINDS)
    assert min(counts.values()) >= 5


def test_truth_lies_within_the_bounds_of_every_searched_gene(cases):
    places = []
    for case in cases:
        space = GeneSpace.from_scenario(case.scenario)
        assert tuple(case.truth) == space.names
        # e and lambda are fixed, known values of [impact], not searched
        assert "restitution" not in case.truth and "impulse_ratio" not in case.truth
        for gene in space.genes:
            value = case.truth[gene.name]
            assert gene.low <= value <= gene.high, (case.index, gene.name, value)
            places.append((value - gene.low) / gene.width)
        pre = case.scenario.pre_impact
        assert case.truth["A.speed_kmh"] == pytest.approx(pre.a.speed_kmh)
        assert case.truth["B.speed_kmh"] == pytest.approx(pre.b.speed_kmh)
        vector = np.array(list(case.truth.values()))
        decoded, _ = space.decode(vector)
        assert decoded.collision_place_m == pytest.approx(pre.collision_place_m)
    # the truth is drawn within its bounds, not always at their centre
    places = np.array(places)
    assert np.mean(np.abs(places - 0.5) > 0.1) > 0.5
    assert places.min() < 0.3 and places.max() > 0.7


def test_bounds_have_realistic_analyst_widths(cases):
    for case in cases:
        bounds = case.scenario.search.bounds
        for key in "AB":
            speed, b = case.truth[f"{key}.speed_kmh"], bounds[f"{key}.speed_kmh"]
            assert b.low >= 0.0
            assert b.high - b.low >= min(0.8 * speed, 8.0) - 1e-9
            width = bounds[f"{key}.heading_deg"].high - bounds[f"{key}.heading_deg"].low
            assert 20.0 - 1e-9 <= width <= 30.0 + 1e-9
        for name in ("collision_x_m", "collision_y_m"):
            assert bounds[name].high - bounds[name].low == pytest.approx(1.0)
        if case.kind == "fast into near-stationary":
            assert bounds["B.speed_kmh"].low == 0.0


def test_noise_free_evidence_is_the_truths_simulated_rest_positions(cases):
    for case in cases:
        simulated = simulate(case.scenario).evidence()
        for clean, again in zip(case.noise_free_evidence, simulated, strict=True):
            assert np.allclose(clean.points(), again.points(), rtol=0.0, atol=1e-6)


def test_noise_has_the_standard_deviation_asked_for(cases):
    noise = np.concatenate([c.noise_m().ravel() for c in cases])
    assert noise.size == 40 * 8
    assert np.std(noise) == pytest.approx(SIGMA_M, rel=0.2)
    assert abs(np.mean(noise)) < 4.0 * SIGMA_M / math.sqrt(noise.size)
    assert len(set(np.round(noise, 9))) == noise.size  # every coordinate its own draw
    for case in cases:
        for e in case.evidence:
            if hasattr(e, "front_sigma_m"):  # the likelihood is told the noise
                assert e.front_sigma_m == e.rear_sigma_m == SIGMA_M
    exact = cc.make_cases(3, SEED, 0.0)
    for case in exact:
        assert np.all(case.noise_m() == 0.0)


def test_every_case_is_feasible_at_rest_and_informative(cases):
    for case in cases:
        s = case.scenario
        result = run_forward(s, s.pre_impact)
        assert result.feasible, (case.index, result.crash.reason)
        motion = result.motion
        assert not motion.time_limit_reached
        assert np.all(motion.stop_time_s < cc.REST_BEFORE_FRACTION * s.simulation.time_limit_s)
        assert motion.never_parted == ()
        for i, crash in enumerate(result.crash.vehicles()):
            travel = np.linalg.norm(motion.rest_position_m[i] - crash.position_m)
            assert travel >= cc.MIN_TRAVEL_M
        # the impulse ratio is physical: between 0 and lambda0, and at most LAMBDA_MAX
        lam, lam0 = s.impact.impulse_ratio, float(result.crash.solution.critical_ratio)
        assert abs(lam) <= cc.LAMBDA_MAX
        assert lam == 0.0 or 0.0 <= lam / lam0 <= 1.0


def test_vehicles_and_scene_are_realistic(cases):
    for case in cases:
        s = case.scenario
        assert s.names == ("A", "B")
        assert 0.4 <= s.scene.mu <= 0.9
        assert 0.05 <= s.impact.restitution <= 0.3
        for v in s.vehicles:
            assert 800.0 <= v.mass_kg <= 2500.0
            assert 3.5 <= v.length_m <= 5.2
            assert 1.55 <= v.width_m <= 2.05
            assert 0.25 * v.length_m <= v.radius_of_gyration_m <= 0.31 * v.length_m
            assert 0.55 * v.length_m <= v.wheelbase_m <= 0.7 * v.length_m
    masses = [v.mass_kg for c in cases for v in c.scenario.vehicles]
    assert max(masses) - min(masses) > 1000.0  # varied


def test_each_kind_has_its_geometry(cases):
    for case in cases:
        a, b = (case.truth["A.speed_kmh"], case.truth["B.speed_kmh"])
        rel = abs(_relative_heading(case))
        faces = _faces(case)
        kind = case.kind
        if kind == "T-bone":
            assert faces[0] == "front" and faces[1] in ("left", "right")
            assert 80.0 <= rel <= 100.0
        elif kind == "oblique":
            assert faces[0] == "front" and faces[1] in ("left", "right")
            assert 30.0 <= rel <= 70.0
        elif kind == "offset head-on":
            assert faces == ("front", "front") and rel >= 170.0
            offsets = _offsets(case)
            assert offsets[0] * offsets[1] > 0.0  # both struck on the same (drivers') side
        elif kind == "rear-end":
            assert faces == ("front", "rear") and rel <= 8.0 and b < a
        elif kind == "sideswipe":
            assert faces[1] in ("left", "right") and rel <= 25.0
        elif kind == "SUV vs city car":
            m = sorted(v.mass_kg for v in case.scenario.vehicles)
            assert cc.SUV_MASS_RATIO[0] <= m[1] / m[0] <= cc.SUV_MASS_RATIO[1]
        elif kind == "parking-lot":
            assert 5.0 <= a <= 20.0 and 5.0 <= b <= 20.0
        elif kind == "fast into near-stationary":
            assert 80.0 <= a <= 110.0 and 0.0 <= b <= 10.0
        else:
            pytest.fail(f"unknown kind {kind}")


def test_a_small_coverage_benchmark_covers_the_true_speeds():
    """The benchmark's own path (tools/bench_coverage.py) on two synthetic cases with noisy
    evidence (an oblique and a rear-end impact), a short posterior: each run
    converges, its 90 % intervals contain the true speeds (4 intervals: at least 3 must,
    P = 0.95 for calibrated intervals), and the table counts them."""
    import bench_coverage as bench

    cases = [c for c in cc.make_cases(4, SEED, SIGMA_M) if c.kind in ("oblique", "rear-end")]
    small = {"posterior_walkers": 24, "posterior_ess": 300}  # the search's defaults
    records = [bench.run_case(c, {**small, "seed": 7 + c.index}, 1) for c in cases]
    assert all(r["converged"] for r in records), [bench.why_not(r) for r in records]
    covered = [r["covered"][name] for r in records for name in bench.SPEEDS]
    assert sum(covered) >= 3, records
    for r in records:
        for name in bench.SPEEDS:
            assert 0.0 < r["width_kmh"][name] < r["bounds"][name][1] - r["bounds"][name][0]
    summary = bench.summarise(records)
    assert summary["overall"]["covered"] == sum(covered)
    assert summary["overall"]["speeds"] == 4 and not summary["not_converged"]
