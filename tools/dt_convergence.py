"""Rest-position change between two time steps on the bundled scenarios.

    python tools/dt_convergence.py [--coarse 0.002] [--fine 0.0002]

For each scenario: the largest displacement of any marker point between the coarse and
the fine step (mm), and each vehicle's CM rest-position change (mm).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from pymrecon.forward import simulate
from pymrecon.io.scenario_file import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--coarse", type=float, default=0.002)
    parser.add_argument("--fine", type=float, default=0.0002)
    args = parser.parse_args()
    print(f"{'scenario':<22} {'max marker mm':>14} {'CM A mm':>9} {'CM B mm':>9}")
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        scenario = load_scenario(path)
        runs = [
            simulate(replace(scenario, simulation=replace(scenario.simulation, dt_s=dt)))
            for dt in (args.coarse, args.fine)
        ]
        marker = (
            1000 * np.linalg.norm(runs[0].markers_rest_m - runs[1].markers_rest_m, axis=-1).max()
        )
        cm = 1000 * np.linalg.norm(
            runs[0].motion.rest_position_m - runs[1].motion.rest_position_m, axis=-1
        )
        print(f"{path.stem:<22} {marker:>14.2f} {cm[0]:>9.2f} {cm[1]:>9.2f}")


if __name__ == "__main__":
    main()
