"""Write scenarios/oblique_rear_crush.toml: the oblique rear case with crush evidence.

    python tools/make_crush_case.py

Vehicle A's front and vehicle B's rear get CRASH3 stiffness of typical passenger cars and a
crush profile of a fixed shape, scaled so that each absorbs half of the energy that the
true impact dissipates. The rest positions are those of the truth, as in the base case.
"""

from __future__ import annotations

from pathlib import Path

import tomlkit

from pymrecon.core.crush import crush_energy_j
from pymrecon.forward import simulate
from pymrecon.io.atomic import write_text_atomic
from pymrecon.io.scenario_file import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SHAPE = (0.8, 1.0, 1.15, 1.15, 1.0, 0.8)
STIFFNESS = {"A": (45_000.0, 1_100_000.0, 1.40), "B": (35_000.0, 800_000.0, 1.35)}  # A, B, width


def depth_scale(target_j: float, a: float, b: float, width: float) -> float:
    low, high = 0.0, 2.0
    for _ in range(200):
        mid = 0.5 * (low + high)
        if crush_energy_j([mid * s for s in SHAPE], width, a, b) < target_j:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def main() -> None:
    base = ROOT / "scenarios" / "oblique_rear.toml"
    scenario = load_scenario(base)
    energy = simulate(scenario).crash.energy_dissipated_j
    doc = tomlkit.parse(base.read_text(encoding="utf-8"))
    doc["name"] = "Oblique rear collision with crush evidence"
    doc["description"] = (
        "The oblique rear case with measured crush of A's front and B's rear (profiles made "
        "by tools/make_crush_case.py to absorb half of the true impact energy each)."
    )
    crush = tomlkit.table()
    crush.add("weight_mm_per_kj", 100.0)
    for key, (a, b, width) in STIFFNESS.items():
        scale = depth_scale(0.5 * energy, a, b, width)
        sub = tomlkit.table()
        sub.add("depths_m", [round(scale * s, 6) for s in SHAPE])
        sub.add("width_m", width)
        sub.add("stiffness_a_npm", a)
        sub.add("stiffness_b_npm2", b)
        crush.add(key, sub)
    doc.add(tomlkit.nl())
    doc.add("crush", crush)
    target = ROOT / "scenarios" / "oblique_rear_crush.toml"
    write_text_atomic(target, tomlkit.dumps(doc))
    print(f"wrote {target} (impact energy {energy / 1000:.2f} kJ, half to each vehicle)")


if __name__ == "__main__":
    main()
