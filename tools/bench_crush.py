"""Crush evidence against the speed ambiguity, and stiffness identification (issue 7).

    python tools/bench_crush.py [--seeds 1,2,3,4,5] [--workers 2]

1. scenarios/oblique_rear_crush.toml has the coefficient of restitution among the genes.
   Each seed is reconstructed twice: from the rest positions alone (the scenario without
   its [crush]) and with the crush evidence. The spread of the recovered speeds across
   seeds, all with near-zero rest error, shows the ambiguity and how much crush narrows it.
2. scenarios/oblique_lateral_stiffness.toml identifies vehicle B's CRASH3 side stiffness
   A and B from the crush energy and the force balance; the errors against the values the
   case was built with (tools/make_crush_case.py) are printed.
"""

from __future__ import annotations

import argparse
import os
import statistics
from dataclasses import replace
from pathlib import Path

from make_crush_case import SIDE  # tools/, the directory of this script

from pymrecon.io.scenario_file import load_scenario
from pymrecon.physics.severity import crush_of
from pymrecon.reconstruction import reconstruct, settings_from_scenario

ROOT = Path(__file__).resolve().parent.parent
TRUE_STIFFNESS_B = dict(zip(("B.stiffness_a_npm", "B.stiffness_b_npm2"), SIDE, strict=True))


def run(scenario, seed: int, workers: int):
    settings = settings_from_scenario(scenario, seed=seed, posterior=False)  # the search's
    return reconstruct(scenario, settings, workers=workers)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1,2,3,4,5")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]

    crush_case = load_scenario(ROOT / "scenarios" / "oblique_rear_crush.toml")
    print(f"{'evidence':<22} {'seed':>4} {'fitness mm':>10} {'e':>6} {'A err km/h':>10} "
          f"{'B err km/h':>10} {'energy mismatch kJ':>18}")  # fmt: skip
    for label, scenario in (("rest positions only", replace(crush_case, crush=None)),
                            ("rest + crush energy", crush_case)):  # fmt: skip
        errors: dict[str, list[float]] = {"A": [], "B": []}
        for seed in seeds:
            result = run(scenario, seed, args.workers)
            err = result.truth_error()
            forward = result.best.forward
            # the crush energy that the truth's stiffness gives, against this impact's
            crush_j = sum(c.energy_j for c in crush_of(crush_case.crush, forward.crash, {}))
            mismatch = forward.crash.energy_dissipated_j - crush_j
            for key in errors:
                errors[key].append(err[key]["speed_kmh"])
            print(
                f"{label:<22} {seed:>4} {result.best.fitness_mm:>10.2f} "
                f"{forward.crash.restitution:>6.3f} {err['A']['speed_kmh']:>+10.2f} "
                f"{err['B']['speed_kmh']:>+10.2f} {mismatch / 1000:>+18.3f}",
                flush=True,
            )
        spread = {k: max(v) - min(v) for k, v in errors.items()}
        worst = {k: max(abs(x) for x in v) for k, v in errors.items()}
        print(
            f"{label}: speed error spread A {spread['A']:.2f}, B {spread['B']:.2f} km/h; "
            f"largest |error| A {worst['A']:.2f}, B {worst['B']:.2f} km/h; median |error| "
            f"A {statistics.median(abs(x) for x in errors['A']):.2f}, "
            f"B {statistics.median(abs(x) for x in errors['B']):.2f} km/h"
        )

    stiffness_case = load_scenario(ROOT / "scenarios" / "oblique_lateral_stiffness.toml")
    print(
        f"\nidentification of B's side stiffness (true A {SIDE[0]:.0f} N/m, B {SIDE[1]:.0f} N/m^2)"
    )
    for seed in seeds:
        result = run(stiffness_case, seed, args.workers)
        values = result.best.values
        rel = {k: values[k] / v - 1.0 for k, v in TRUE_STIFFNESS_B.items()}
        err = result.truth_error()
        a, b = values["B.stiffness_a_npm"], values["B.stiffness_b_npm2"]
        print(
            f"seed {seed}: fitness {result.best.fitness_mm:.2f} mm, A {a:.0f} "
            f"({100 * rel['B.stiffness_a_npm']:+.1f} %), B {b:.0f} "
            f"({100 * rel['B.stiffness_b_npm2']:+.1f} %), speed errors A "
            f"{err['A']['speed_kmh']:+.2f}, B {err['B']['speed_kmh']:+.2f} km/h",
            flush=True,
        )


if __name__ == "__main__":
    main()
