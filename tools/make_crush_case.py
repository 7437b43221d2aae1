"""Write the two synthetic crush cases, each built on a bundled paper case.

    python tools/make_crush_case.py

The damaged faces get CRASH3 stiffness of typical passenger cars and crush profiles of a
fixed shape, scaled so that together they absorb exactly the energy that the true impact
dissipates (with the (1 + tan^2 alpha) correction for the true principal direction of
force) and their peak forces balance (equal and opposite contact force). The rest
positions are those of the truth, as in the base case.

- scenarios/oblique_rear_crush.toml (on oblique_rear): the coefficient of restitution is
  unknown (a gene). Rest positions alone then leave the speeds ambiguous (a faster closing
  speed with less rebound ends in nearly the same places); the crush energy pins them.
- scenarios/oblique_lateral_stiffness.toml (on oblique_lateral): identification. B's side
  stiffness A and B are unknown (genes); the crush energy and the force balance identify
  them, the rest positions having fixed the speeds.
"""

from __future__ import annotations

from pathlib import Path

import tomlkit

from pymrecon.core.crush import (
    crush_energy_j,
    crush_force_n,
    pdof_offset_rad,
    principal_direction_of_force,
)
from pymrecon.forward import simulate
from pymrecon.io.atomic import write_text_atomic
from pymrecon.io.scenario_file import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SHAPE = (0.8, 1.0, 1.15, 1.15, 1.0, 0.8)
FRONT = (45_000.0, 1_100_000.0)  #: CRASH3 A (N/m), B (N/m^2) of a car's front
REAR = (35_000.0, 800_000.0)
SIDE = (15_000.0, 300_000.0)
STIFFNESS_BOUNDS = {"stiffness_a_npm": (2_000.0, 60_000.0), "stiffness_b_npm2": (5e4, 1.5e6)}


def profiles(energy_j: float, damage: dict[str, tuple]) -> dict[str, list[float]]:
    """Depths of both profiles (SHAPE scaled) that absorb ``energy_j`` between them with
    equal peak forces; ``damage[key]`` is (face, width, (A, B), alpha)."""

    def depths(scale: float) -> list[float]:
        return [scale * s for s in SHAPE]

    def force(key: str, scale: float) -> float:
        _, width, (a, b), _ = damage[key]
        return crush_force_n(depths(scale), width, a, b)

    def energy(key: str, scale: float) -> float:
        _, width, (a, b), alpha = damage[key]
        return crush_energy_j(depths(scale), width, a, b, alpha)

    def scale_b(scale_a: float) -> float:  # B's force is linear in its scale
        f0, f1 = force("B", 0.0), force("B", 1.0)
        return (force("A", scale_a) - f0) / (f1 - f0)

    low, high = 0.0, 2.0
    for _ in range(200):
        mid = 0.5 * (low + high)
        total = energy("A", mid) + energy("B", scale_b(mid))
        low, high = (mid, high) if total < energy_j else (low, mid)
    scale_a = 0.5 * (low + high)
    if scale_b(scale_a) <= 0:
        raise SystemExit("no balanced profiles for this energy and these stiffnesses")
    return {"A": depths(scale_a), "B": depths(scale_b(scale_a))}


def build(base: str, target: str, faces: dict[str, tuple], unknown: str | None, edit) -> None:
    """``faces[key]`` is (face, width, (A, B)); ``unknown`` the vehicle whose stiffness is
    left to identify; ``edit(doc)`` sets the name, description and search changes."""
    scenario = load_scenario(ROOT / "scenarios" / base)
    crash = simulate(scenario).crash
    damage = {}
    for key, vc in zip("AB", crash.vehicles(), strict=True):
        face, width, stiffness = faces[key]
        pdof = principal_direction_of_force(vc.delta_v_mps, vc.heading_rad)[0]
        damage[key] = (face, width, stiffness, pdof_offset_rad(pdof, face))
    doc = tomlkit.parse((ROOT / "scenarios" / base).read_text(encoding="utf-8"))
    edit(doc)
    crush = tomlkit.table()
    crush.add("weight_mm_per_kj", 20.0)
    crush.add("force_weight_mm_per_kn", 1.0 if unknown else 0.0)
    for key, depths in profiles(crash.energy_dissipated_j, damage).items():
        face, width, (a, b), _ = damage[key]
        sub = tomlkit.table()
        sub.add("face", face)
        sub.add("depths_m", [round(d, 6) for d in depths])
        sub.add("width_m", width)
        if key != unknown:
            sub.add("stiffness_a_npm", a)
            sub.add("stiffness_b_npm2", b)
        crush.add(key, sub)
    doc.add(tomlkit.nl())
    doc.add("crush", crush)
    path = ROOT / "scenarios" / target
    write_text_atomic(path, tomlkit.dumps(doc))
    print(f"wrote {path} (true impact energy {crash.energy_dissipated_j / 1000:.2f} kJ)")


def rear_with_unknown_restitution(doc: tomlkit.TOMLDocument) -> None:
    doc["name"] = "Oblique rear collision, restitution unknown, with crush evidence"
    doc["description"] = (
        "The oblique rear case with e unknown and measured crush of A's front and B's rear "
        "(synthetic: profiles made by tools/make_crush_case.py to absorb the true impact "
        "energy with balanced forces)."
    )
    doc["search"]["bounds"]["restitution"] = [0.0, 0.5]
    doc["search"]["refine_evaluations"] = 6000


def lateral_with_unknown_side_stiffness(doc: tomlkit.TOMLDocument) -> None:
    doc["name"] = "Oblique lateral collision: identify B's side stiffness"
    doc["description"] = (
        "The oblique lateral case with measured crush of A's front and B's left side, A's "
        "stiffness known and B's to identify from the impact energy and the force balance "
        "(synthetic: tools/make_crush_case.py)."
    )
    for gene, (low, high) in STIFFNESS_BOUNDS.items():
        doc["search"]["bounds"]["B"][gene] = [low, high]
    doc["search"]["refine_evaluations"] = 6000
    doc["search"]["refine_target_mm"] = 0.01


def main() -> None:
    build(
        "oblique_rear.toml",
        "oblique_rear_crush.toml",
        {"A": ("front", 1.40, FRONT), "B": ("rear", 1.35, REAR)},
        None,
        rear_with_unknown_restitution,
    )
    build(
        "oblique_lateral.toml",
        "oblique_lateral_stiffness.toml",
        {"A": ("front", 1.30, FRONT), "B": ("left", 1.60, SIDE)},
        "B",
        lateral_with_unknown_side_stiffness,
    )


if __name__ == "__main__":
    main()
