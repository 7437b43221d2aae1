"""Two bodies move bit for bit as before issue 13 (N bodies, tyre-model protocol, probed
fast paths): the same starts through a checkout of the code before it (a subprocess on its
own PYTHONPATH) and through this one give equal rest poses, steps, trajectories and
contact times, single and batched. The checkout is $PYMRECON_BASELINE, else
/work/baseline; without one the test is skipped."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pymrecon.model.scenario import Scene, SimulationSettings
from pymrecon.model.vehicle import Vehicle
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.motion.pymunk.engine import BodyStart, simulate_motion

BASELINE = Path(os.environ.get("PYMRECON_BASELINE", "/work/baseline"))

#: The runner: the same text runs here and in the baseline (there after BASELINE_IMPORTS).
SHARED = r"""
def run_cases(cases):
    F = lambda l: np.array([float.fromhex(x) for x in l])
    H = lambda a: [float(x).hex() for x in np.asarray(a, dtype=float).ravel()]
    scene = Scene(mu=0.7, g_mps2=9.81)
    vehicles = {}
    out = {"single": [], "free": [], "one": [], "batch": [], "halves": []}
    pairs, settings = [], None
    for case in cases:
        vs = [
            vehicles.setdefault(json.dumps(d, sort_keys=True), Vehicle(**d))
            for d in case["vehicles"]
        ]
        starts = [
            BodyStart(v, F(s[0]), float.fromhex(s[1]), F(s[2]), float.fromhex(s[3]))
            for v, s in zip(vs, case["starts"])
        ]
        settings = SimulationSettings(dt_s=case["dt"])
        m = simulate_motion(starts, scene, settings, contact_restitution=case["e"])
        out["single"].append([
            H(m.rest_position_m), H(m.rest_heading_rad), m.steps, H(m.stop_time_s),
            H(m.trajectory.position_m), H(m.trajectory.heading_rad),
            list(m.secondary_contact_times_s),
        ])
        m = simulate_motion(starts, scene, settings, hold_crash_contact=False)
        out["free"].append([
            H(m.rest_position_m), H(m.rest_heading_rad), m.steps,
            list(m.secondary_contact_times_s),
        ])
        m = simulate_motion(starts[:1], scene, settings)
        out["one"].append([H(m.rest_position_m), H(m.rest_heading_rad), m.steps])
        pairs.append((tuple(starts), case["e"]))

    def many(part):
        rests = simulate_many(
            [p[0] for p in part], scene, settings,
            contact_restitution=[p[1] for p in part], contact_friction=[0.3] * len(part),
        )
        return [
            [H(r.rest_position_m), H(r.rest_heading_rad), r.end_time_s, r.time_limit_reached]
            for r in rests
        ]

    out["batch"] = many(pairs)
    out["halves"] = many(pairs[:5]) + many(pairs[5:])
    return out
"""

BASELINE_IMPORTS = """
import json, sys
import numpy as np
from pymrecon.vehicle import Vehicle
from pymrecon.scenario import Scene, SimulationSettings
from pymrecon.simulation import BodyStart, simulate_motion
from pymrecon.batch import simulate_many
"""

BASELINE_SCRIPT = (
    BASELINE_IMPORTS
    + SHARED
    + """
print(json.dumps(run_cases(json.load(open(sys.argv[1])))))
"""
)


def cases(n: int, seed: int) -> list[dict]:
    """Crash pairs side by side (B's front 2 cm into A's right side, both leaving in much
    the same direction, spinning): many part and strike again; and the vehicles' fields."""
    rng = np.random.default_rng(seed)
    a = dict(mass_kg=1300.0, yaw_inertia_kgm2=2031.25, length_m=4.4, width_m=1.75)
    a.update(cm_to_front_axle_m=1.1, cm_to_rear_axle_m=1.5, front_track_m=1.5, rear_track_m=1.5)
    b = dict(a, mass_kg=1700.0, yaw_inertia_kgm2=1700.0 * 1.4**2, length_m=4.9, width_m=1.9)
    va, vb = Vehicle(**a), Vehicle(**b)
    fields = [{f.name: getattr(v, f.name) for f in dataclasses.fields(v)} for v in (va, vb)]

    def h(x: float) -> str:
        return float(x).hex()

    out = []
    for _ in range(n):
        turn = rng.uniform(0.8, 2.2)  # B's heading: towards A's right side, from behind it
        reach = vb.cm_to_front_m - 0.02
        b_pos = np.array([rng.uniform(-1.5, 1.5), -va.half_width_m - reach * np.sin(turn)])
        b_pos[0] -= reach * np.cos(turn)
        a_v = np.array([rng.uniform(6, 14), rng.uniform(-6, -2)])
        b_v = a_v + rng.normal(0, 1.5, 2)  # leaving together, turning apart and back
        starts = [
            [[h(0.0), h(0.0)], h(0.0), [h(a_v[0]), h(a_v[1])], h(rng.uniform(-5, 5))],
            [[h(b_pos[0]), h(b_pos[1])], h(turn), [h(b_v[0]), h(b_v[1])], h(rng.uniform(-5, 5))],
        ]
        out.append(dict(vehicles=fields, starts=starts, dt=0.002, e=float(rng.choice([0.05, 0.3]))))
    return out


def run_here(data: list[dict]) -> dict:
    namespace = {
        "json": json,
        "np": np,
        "Vehicle": Vehicle,
        "Scene": Scene,
        "SimulationSettings": SimulationSettings,
        "BodyStart": BodyStart,
        "simulate_motion": simulate_motion,
        "simulate_many": simulate_many,
    }
    exec(SHARED, namespace)
    return namespace["run_cases"](data)  # type: ignore[no-any-return]


@pytest.mark.skipif(
    not (BASELINE / "pymrecon" / "simulation.py").exists(),
    reason="no checkout of the code before issue 13 (set PYMRECON_BASELINE)",
)
def test_two_bodies_move_bit_for_bit_as_before(tmp_path):
    data = cases(12, seed=5)
    path = tmp_path / "cases.json"
    path.write_text(json.dumps(data))
    script = tmp_path / "baseline_run.py"
    script.write_text(BASELINE_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(BASELINE)}
    done = subprocess.run(
        [sys.executable, str(script), str(path)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        check=True,
    )
    before = json.loads(done.stdout)
    now = run_here(data)
    assert sum(bool(s[-1]) for s in now["single"]) >= 4  # later contacts, after the release
    assert sum(bool(s[-1]) for s in now["free"]) >= 4
    for key, rows in before.items():
        assert now[key] == rows, key
