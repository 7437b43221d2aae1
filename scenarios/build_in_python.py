"""A scenario script: build a case in Python, make its evidence, reconstruct it.

    python scenarios/build_in_python.py [--population 40] [--generations 10] [--workers 2]
        [--out DIR]

A van (A) runs into the right side of a small car (B) turning left in front of it. The
pre-impact state is the truth; its simulated rest positions become the evidence, and the
search must find the speeds again within the analyst's bounds.
"""

from __future__ import annotations

import argparse
import os

from pymrecon import (
    Bound,
    ImpactModel,
    PreImpact,
    Scenario,
    Scene,
    SearchSettings,
    SearchSpace,
    Vehicle,
    VehicleState,
    reconstruct,
    simulate,
)
from pymrecon.io.rundir import RunDirectory


def build() -> Scenario:
    van = Vehicle.from_radius_of_gyration(
        1.55,
        name="A (van)",
        mass_kg=2400.0,
        length_m=5.30,
        width_m=2.00,
        cm_to_front_axle_m=1.45,
        cm_to_rear_axle_m=1.85,
        front_track_m=1.70,
        rear_track_m=1.70,
        frontal_area_m2=3.4,
    )
    car = Vehicle.from_radius_of_gyration(
        1.12,
        name="B (small car)",
        mass_kg=1000.0,
        length_m=3.80,
        width_m=1.65,
        cm_to_front_axle_m=0.95,
        cm_to_rear_axle_m=1.45,
        front_track_m=1.42,
        rear_track_m=1.40,
    )
    truth = PreImpact(
        collision_place_m=(25.0, 3.5),
        a=VehicleState(speed_kmh=60.0, heading_deg=180.0, part_m=van.part_from_face("front", -0.2)),
        b=VehicleState(speed_kmh=20.0, heading_deg=110.0, part_m=car.part_from_face("right", 0.3)),
    )
    scenario = Scenario(
        vehicles=(van, car),
        scene=Scene(mu=0.75),
        impact=ImpactModel(restitution=0.1, impulse_ratio=0.0),
        pre_impact=truth,
        name="Van into turning car (built in Python)",
    )
    evidence = simulate(scenario).evidence()
    parts = (van.part_from_face("front", -0.6), van.part_from_face("front", 0.4))
    bounds = {
        "collision_x_m": Bound(24.0, 26.0),
        "collision_y_m": Bound(3.0, 4.0),
        "A.speed_kmh": Bound(30.0, 90.0, likely=55.0, spread=10.0),
        "A.heading_deg": Bound(170.0, 190.0),
        "A.part_m": Bound(parts[0] - van.perimeter_m, parts[1]),
        "B.speed_kmh": Bound(5.0, 40.0),
        "B.heading_deg": Bound(95.0, 125.0),
        "B.part_m": Bound(car.part_from_face("right", -0.5), car.part_from_face("right", 1.0)),
    }
    return Scenario(
        vehicles=scenario.vehicles,
        scene=scenario.scene,
        impact=scenario.impact,
        pre_impact=truth,
        evidence=evidence,
        search=SearchSpace(bounds=bounds),
        name=scenario.name,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--population", type=int, default=40)
    parser.add_argument("--generations", type=int, default=10)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", help="write the result files here")
    args = parser.parse_args()
    scenario = build()
    # the posterior of this ill-posed case mixes slowly (B's speed and heading trade against
    # the collision place): an effective sample size of 500, not the default 1000, keeps the
    # example to a few minutes (raise it, or posterior_evaluations, for a report)
    settings = SearchSettings(
        population=args.population,
        generations=args.generations,
        seed=args.seed,
        posterior_ess=500,
    )
    result = reconstruct(scenario, settings, workers=args.workers)
    error = result.truth_error()
    print(
        f"{scenario.name}: best fitness {result.best.fitness_mm:.1f} mm after "
        f"{result.evaluations} evaluations ({result.wall_time_s:.1f} s)"
    )
    u = result.uncertainty  # the posterior: quote its intervals, not the best's values
    for key in ("A", "B"):
        speed = result.best.values[f"{key}.speed_kmh"]
        print(
            f"  {key}: speed {speed:.1f} km/h (error {error[key]['speed_kmh']:+.2f} km/h), "
            f"heading error {error[key]['heading_deg']:+.2f} deg"
        )
        interval = u.intervals.get(f"{key}.speed_kmh") if u is not None else None
        if interval:
            print(
                f"     posterior speed {interval['p50']:.1f} [{interval['p05']:.1f}, "
                f"{interval['p95']:.1f}] km/h (median [5 %, 95 %])"
            )
    for text in result.warnings():
        print(f"  warning: {text}")
    if args.out:
        # one run at a time in a folder, and nothing stale left beside the new results
        with RunDirectory(args.out, force=True):
            for path in result.write(args.out):
                print(f"wrote {path}")
        print(f"render it with: pymrecon render {args.out}")


if __name__ == "__main__":
    main()
