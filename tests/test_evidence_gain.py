"""Evidence beyond the rest positions, end to end and by hand.

By hand, on a constructed T-bone (A heading north into B's left side, B heading west with
a sideslip): each extra residual as ``ReconstructionProblem.evaluate`` names it against
its hand computation (the point of impact, a direction wrapped across +-180 degrees,
points on the approach with and without a distance, behind and ahead of the impact, the
EDR speed and the delta-V in the vehicle's axes, SAE: lateral positive to the right), and
``Evaluation.chi2`` as the sum of (residual / sigma)^2 with each kind's default sigma.

End to end, a small version of tools/bench_evidence.py: a synthetic parking-lot rear-end
whose rest positions alone leave the speeds loose (case 6 of seed 1 of
tools/coverage_cases.py), reconstructed with the posterior from the rest positions alone
and with A's EDR speed (the truth plus noise of its default sigma, the bench's draw): A's
90 % interval must narrow and hold the truth in both. (A tyre mark is left to the bench:
in this case it narrows A's interval by a few per cent only, and it would double the
test's time.)
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pymrecon.forward import run_forward
from pymrecon.inference.genes import GeneSpace
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.model.evidence import (
    EDR,
    EDR_SPEED_SIGMA_KMH,
    IMPACT_POINT_SIGMA_M,
    MARK_SIGMA_M,
    Direction,
    ExtraEvidence,
    ImpactPoint,
    PathPoint,
    TyreMark,
    VehicleEvidence,
)
from pymrecon.model.scenario import (
    Bound,
    ImpactModel,
    PreImpact,
    Scenario,
    Scene,
    SearchSpace,
    SimulationSettings,
    VehicleState,
)

from .conftest import make_car

TOOLS = Path(__file__).resolve().parent.parent / "tools"
if str(TOOLS) not in sys.path:  # tools/ is not a package
    sys.path.insert(0, str(TOOLS))

import bench_evidence as bench  # noqa: E402
import coverage_cases as cc  # noqa: E402

KMH_PER_MPS = 3.6

# -- a constructed case: every residual by hand ------------------------------------------

#: The collision place, A's heading (north: forward +y, right +x), B's heading (west:
#: forward -x, right +y) and sideslip (its velocity 176 degrees: just short of west).
PLACE = (2.0, 3.0)
HEADING_A, HEADING_B, SIDESLIP_B = 90.0, 180.0, -4.0


@pytest.fixture(scope="module")
def constructed():
    """A T-bone whose rest evidence is its own simulated rest (those residuals 0), its
    search space and the truth's gene vector and forward result."""
    a, b = make_car(name="A"), make_car(name="B", mass_kg=1100.0)
    part_a, part_b = a.part_from_face("front", 0.2), b.part_from_face("left", 0.3)
    pre = PreImpact(
        collision_place_m=PLACE,
        a=VehicleState(40.0, HEADING_A, part_a),
        b=VehicleState(20.0, HEADING_B, part_b, sideslip_deg=SIDESLIP_B),
    )
    impact = ImpactModel(restitution=0.1, impulse_ratio=-0.15, contact_normal="B")
    scenario = Scenario(
        vehicles=(a, b),
        scene=Scene(mu=0.7),
        impact=impact,
        pre_impact=pre,
        simulation=SimulationSettings(dt_s=0.002, time_limit_s=20.0, frame_rate_hz=30.0),
    )
    truth = run_forward(scenario, pre)
    assert truth.feasible and truth.motion is not None
    bounds = {
        "collision_x_m": Bound(1.5, 2.5),
        "collision_y_m": Bound(2.5, 3.5),
        "A.speed_kmh": Bound(30.0, 50.0),
        "A.heading_deg": Bound(80.0, 100.0),
        "A.part_m": Bound(part_a - 0.2, part_a + 0.2),
        "B.speed_kmh": Bound(10.0, 30.0),
        "B.heading_deg": Bound(170.0, 190.0),
        "B.part_m": Bound(part_b - 0.2, part_b + 0.2),
        "B.sideslip_deg": Bound(SIDESLIP_B, SIDESLIP_B),
    }
    scenario = replace(scenario, evidence=truth.evidence(), search=SearchSpace(bounds=bounds))
    space = GeneSpace.from_scenario(scenario)
    vector = [float(v) for v in space.encode(pre, impact)]
    return scenario, vector, ReconstructionProblem.from_scenario(scenario).forward(vector)


def with_extra(scenario, extra):
    """The problem of the scenario with this extra evidence."""
    return ReconstructionProblem.from_scenario(replace(scenario, extra_evidence=extra))


def test_each_extra_residual_is_its_hand_computation(constructed):
    scenario, vector, forward = constructed
    crash_a, crash_b = forward.crash.vehicles()
    # the forward model's impact geometry, the residuals' inputs
    assert tuple(forward.crash.collision_place_m) == pytest.approx(PLACE, abs=1e-12)
    assert crash_a.heading_rad == pytest.approx(math.radians(HEADING_A))
    assert crash_b.heading_rad == pytest.approx(math.radians(HEADING_B))
    cm = (float(crash_a.position_m[0]), float(crash_a.position_m[1]))
    dv_a, dv_b = np.asarray(crash_a.delta_v_mps), np.asarray(crash_b.delta_v_mps)
    assert abs(dv_a[0]) > 0.3 and abs(dv_a[1]) > 0.3  # both axes matter (impulse ratio)
    # hand-rotated delta-V (km/h), SAE: A faces north (right is +x), B west (right is +y)
    long_a, lat_a = KMH_PER_MPS * dv_a[1], KMH_PER_MPS * dv_a[0]
    long_b, lat_b = -KMH_PER_MPS * dv_b[0], KMH_PER_MPS * dv_b[1]

    extra = ExtraEvidence(
        impact_point=ImpactPoint(position_m=(PLACE[0] + 0.3, PLACE[1] + 0.4)),  # 0.5 m off
        vehicles={
            "A": VehicleEvidence(
                direction=Direction(93.0),  # A travels at 90: -3
                path_points=(
                    # 10 m back along the approach is (cm_x, cm_y - 10): this is 0.5 m off
                    PathPoint((cm[0] + 0.3, cm[1] - 10.0 - 0.4), distance_m=10.0),
                    # no distance, behind the impact: 0.7 m beside the approach's line
                    PathPoint((cm[0] + 0.7, cm[1] - 8.0)),
                    # no distance, ahead of the impact: its distance from the CM, 5 m
                    PathPoint((cm[0] + 3.0, cm[1] + 4.0)),
                ),
                edr=EDR(
                    speed_kmh=37.0,  # A at 40: +3
                    delta_v_long_kmh=round(long_a + 1.5, 3),
                    delta_v_lat_kmh=round(lat_a - 2.5, 3),
                ),
            ),
            "B": VehicleEvidence(
                direction=Direction(-178.0),  # B travels at 176 = -184: wrapped, -6
                edr=EDR(
                    speed_kmh=21.25,
                    delta_v_long_kmh=round(long_b + 2.0, 3),
                    delta_v_lat_kmh=round(lat_b + 1.0, 3),
                ),
            ),
        },
    )
    e = with_extra(scenario, extra).evaluate(vector)
    assert e.at_rest
    expected = {
        "A.front_mm": 0.0,
        "A.rear_mm": 0.0,
        "B.front_mm": 0.0,
        "B.rear_mm": 0.0,
        "impact_point_mm": 500.0,
        "A.direction_deg": -3.0,
        "A.path_point1_mm": 500.0,
        "A.path_point2_mm": 700.0,
        "A.path_point3_mm": 5000.0,
        "A.edr_speed_kmh": 3.0,
        "A.edr_dv_long_kmh": long_a - round(long_a + 1.5, 3),
        "A.edr_dv_lat_kmh": lat_a - round(lat_a - 2.5, 3),
        "B.direction_deg": -6.0,
        "B.edr_speed_kmh": -1.25,
        "B.edr_dv_long_kmh": long_b - round(long_b + 2.0, 3),
        "B.edr_dv_lat_kmh": lat_b - round(lat_b + 1.0, 3),
    }
    assert set(e.residual_names) == set(expected)
    for name, value in expected.items():
        assert e.residual(name) == pytest.approx(value, abs=1e-6), name
    # the hand values above, rounded: a mistaken sign or axis would be off by km/h
    assert e.residual("A.edr_dv_long_kmh") == pytest.approx(-1.5, abs=1e-3)
    assert e.residual("A.edr_dv_lat_kmh") == pytest.approx(2.5, abs=1e-3)
    assert e.residual("B.edr_dv_long_kmh") == pytest.approx(-2.0, abs=1e-3)
    assert e.residual("B.edr_dv_lat_kmh") == pytest.approx(-1.0, abs=1e-3)
    # momentum: the delta-Vs are opposite in proportion to the masses
    ma, mb = (v.mass_kg for v in scenario.vehicles)
    np.testing.assert_allclose(ma * dv_a, -mb * dv_b, atol=1e-9 * ma * np.abs(dv_a).max())

    # each kind's default sigma (in the residual's unit) and chi2 = sum (r / sigma)^2
    sigma = dict(zip(e.residual_names, e.sigmas, strict=True))
    dv_sigma = {
        f"{k}.edr_dv_{axis}_kmh": max(0.1 * abs(v), 1.0)
        for k, ev in extra.vehicles.items()
        for axis, v in (("long", ev.edr.delta_v_long_kmh), ("lat", ev.edr.delta_v_lat_kmh))
    }
    hand_sigma = {
        **{f"{k}.{m}_mm": 50.0 for k in "AB" for m in ("front", "rear")},
        "impact_point_mm": 1000.0 * IMPACT_POINT_SIGMA_M,
        "A.direction_deg": 5.0,
        "B.direction_deg": 5.0,
        **{f"A.path_point{i}_mm": 500.0 for i in (1, 2, 3)},
        "A.edr_speed_kmh": EDR_SPEED_SIGMA_KMH,
        "B.edr_speed_kmh": EDR_SPEED_SIGMA_KMH,
        **dv_sigma,
    }
    assert sigma == pytest.approx(hand_sigma)
    hand_chi2 = math.fsum((expected[n] / hand_sigma[n]) ** 2 for n in expected)
    assert e.chi2 == pytest.approx(hand_chi2, rel=1e-9)
    assert e.chi2 == pytest.approx(
        math.fsum((r / s) ** 2 for r, s in zip(e.residuals, e.sigmas, strict=True)), rel=1e-12
    )
    # the batched path (a chunk of candidates in one space) says the same
    (batched,) = with_extra(scenario, extra).evaluate_many([vector])
    assert batched.residual_names == e.residual_names
    np.testing.assert_allclose(batched.residuals, e.residuals, rtol=1e-9, atol=1e-3)


def test_an_impact_region_counts_only_outside_it(constructed):
    scenario, vector, _ = constructed
    x, y = PLACE
    around = ((x - 1, y - 1), (x + 1, y - 1), (x + 1, y + 1), (x - 1, y + 1))
    beside = ((x + 0.4, y - 1), (x + 2, y - 1), (x + 2, y + 1), (x + 0.4, y + 1))
    for region, distance_mm in ((around, 0.0), (beside, 400.0)):
        e = with_extra(scenario, ExtraEvidence(ImpactPoint(region_m=region))).evaluate(vector)
        assert e.residual("impact_region_mm") == pytest.approx(distance_mm, abs=1e-6)
        assert dict(zip(e.residual_names, e.sigmas, strict=True))["impact_region_mm"] == 100.0


def test_a_tyre_mark_on_the_path_has_no_residual_and_one_beside_it_its_offset(constructed):
    """The FL wheel's simulated path as a mark: about 0 mm; a nearly straight stretch of
    it (its first 0.08 s, as a partial mark) moved 0.2 m square to it: about 200 mm."""
    scenario, vector, _ = constructed
    fine = replace(scenario.simulation, frame_rate_hz=500.0)
    traj = run_forward(replace(scenario, simulation=fine), scenario.pre_impact).motion.trajectory
    local = scenario.vehicles[0].wheels_local()[0]
    c, s = np.cos(traj.heading_rad[:, 0]), np.sin(traj.heading_rad[:, 0])
    path = traj.position_m[:, 0] + np.stack(
        [c * local[0] - s * local[1], s * local[0] + c * local[1]], axis=-1
    )
    keep = np.r_[True, np.any(np.diff(path, axis=0) != 0, axis=1)]
    path = path[keep]
    step = max(1, math.ceil(len(path) / 150))  # at most 150 points and the last
    whole = tuple(map(tuple, np.vstack([path[::step], path[-1:]]).tolist()))
    whole = tuple(p for i, p in enumerate(whole) if i == 0 or p != whole[i - 1])
    e = with_extra(
        scenario,
        ExtraEvidence(vehicles={"A": VehicleEvidence(tyre_marks=(TyreMark("FL", whole),))}),
    ).evaluate(vector)
    assert e.residual("A.mark1.FL_mm") < 10.0
    assert dict(zip(e.residual_names, e.sigmas, strict=True))["A.mark1.FL_mm"] == pytest.approx(
        1000.0 * MARK_SIGMA_M
    )
    # the first 40 frames (0.08 s at 500 Hz): nearly straight; moved 0.2 m square to it
    start, end = path[0], path[min(len(path) - 1, 40)]
    u = (end - start) / np.linalg.norm(end - start)
    n = np.array([-u[1], u[0]])
    segment = tuple(map(tuple, (np.array([start, end]) + 0.2 * n).tolist()))
    e = with_extra(
        scenario,
        ExtraEvidence(
            vehicles={"A": VehicleEvidence(tyre_marks=(TyreMark("FL", segment, partial=True),))}
        ),
    ).evaluate(vector)
    assert e.residual("A.mark1.FL_mm") == pytest.approx(200.0, abs=15.0)


# -- end to end: the evidence narrows the interval ---------------------------------------

#: The loose configuration: tools/bench_evidence.py's parking-lot impact (its rest-only
#: interval of A's speed about 25 % of the truth wide; of B's, its whole bounds), the
#: cheapest of its four to sample; a small search and posterior (the GA, CMA-ES and
#: posterior budgets about a third of the bench's), the bench's search seed.
CASE_INDEX, CASE_SEED = 6, 1
SMALL = {
    "population": 40,
    "generations": 8,
    "refine_evaluations": 800,
    "posterior_walkers": 24,
    "posterior_ess": 100,
    "posterior_evaluations": 40_000,
    "seed": 1000 * CASE_SEED + CASE_INDEX,
}


def test_an_edr_speed_narrows_a_loose_interval_and_keeps_the_truth():
    """The bench's own path (tools/bench_evidence.py: its evidence draw and its run)."""
    case = cc.make_case(CASE_INDEX, CASE_SEED, bench.REST_SIGMA_M)
    assert case.kind == "parking-lot"
    sets, noise = bench.noisy_sets(case, CASE_SEED)
    edr = sets["c"].vehicles["A"].edr
    truth = case.truth["A.speed_kmh"]
    assert edr.speed_kmh == pytest.approx(truth + noise["edr_speed_kmh"], abs=0.006)
    assert edr.delta_v_long_kmh is None and edr.speed_sigma_kmh == EDR_SPEED_SIGMA_KMH
    records = {key: bench.run(case, key, sets[key], SMALL, workers=2) for key in ("a", "c")}
    for key, r in records.items():
        assert r["converged"], (key, r.get("error"), r["warnings"])
        i = r["intervals"]["A.speed_kmh"]
        assert i["p05"] <= truth <= i["p95"], (key, truth, i)
    width = {key: r["width_kmh"]["A.speed_kmh"] for key, r in records.items()}
    assert width["a"] > bench.LOOSE * truth, width  # loose from the rest positions alone
    assert width["c"] < 0.9 * width["a"], width
