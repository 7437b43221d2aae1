"""Batched simulation against a compiled reference of the same physics on the same
post-impact states (issue 18, goal 1: within 2.5x).

    python tools/bench_reference.py [--scenario scenarios/oblique_lateral.toml ...]
        [--population 100] [--generations 5] [--repeats 5]

For each scenario, ``--generations`` late generations (seed 0: each gene drawn about the
scenario's truth with a spread of 2 % of its range, what most of a search evaluates) go
through the impact model once; their physical candidates' post-impact states are then
simulated to rest, timed side by side in one run, interleaved, best of ``--repeats``:

- *reference*: tools/reference_motion.py, the kernel's per-body physics and Chipmunk's
  integration of a free body in one compiled loop, no engine (no contacts after the crash);
- *batched*: pymrecon.motion.pymunk.batched.simulate_many, a generation in one space;
- *evaluation*: the whole batched evaluation of the same vectors
  (ReconstructionProblem.evaluate_many: impact model, simulation, residuals), for scale.

The ratio batched / reference is goal 1's figure. The check line compares the rests: a
candidate whose vehicles do not touch again after they part rests where the reference puts
it, to the rounding of the cell origin (about 1e-9 m); one that touches again does not
(the reference has no contacts).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from pymrecon.forward import all_starts, clear_of_obstacles, held_pairs
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.scenario_file import load_scenario
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.motion.pymunk.motion_model import MotionModel
from pymrecon.physics.crash import collide_many

try:
    from reference_motion import simulate_reference
except ImportError:  # run from elsewhere than tools/
    from tools.reference_motion import simulate_reference

ROOT = Path(__file__).resolve().parent.parent
PAPER = ("oblique_lateral.toml", "oblique_rear.toml")


def late_generations(problem, truth, n, generations, rng):
    low, high = problem.space.low, problem.space.high
    return [
        [
            np.clip(truth + rng.normal(0, 0.02, len(low)) * (high - low), low, high).tolist()
            for _ in range(n)
        ]
        for _ in range(generations)
    ]


class Batch:
    """One generation's physical candidates after the impact: their starts, and the same
    states as the reference's arrays."""

    def __init__(self, scenario, problem, vectors):
        self.scenario, self.vectors = scenario, vectors
        decoded = [problem.space.decode(v) for v in vectors]
        pres, impacts = [p for p, _ in decoded], [i for _, i in decoded]
        crashes = collide_many(scenario.pair_vehicles, pres, impacts)
        crashes = [clear_of_obstacles(scenario, c, p) for c, p in zip(crashes, pres, strict=True)]
        physical = [i for i, c in enumerate(crashes) if c.feasible]
        self.starts = [all_starts(scenario, crashes[i], pres[i]) for i in physical]
        self.physical_vectors = [vectors[i] for i in physical]
        self.restitution = [impacts[i].restitution for i in physical]
        self.friction = [impacts[i].secondary_friction for i in physical]
        flat = [s for c in self.starts for s in c]
        self.per = len(self.starts[0])
        self.state = np.array(
            [[*s.position_m, s.heading_rad, *s.velocity_mps, s.yaw_rate_radps] for s in flat]
        )
        dt = scenario.simulation.dt_s
        self.constants = MotionModel.of(flat, scenario.scene, dt).constants.copy()
        self.inverse_mass = np.array([1.0 / s.vehicle.mass_kg for s in flat])
        self.inverse_inertia = np.array([1.0 / s.vehicle.yaw_inertia_kgm2 for s in flat])
        self.max_steps = math.ceil(scenario.simulation.time_limit_s / dt - 1e-9)

    def __len__(self):
        return len(self.starts)

    def batched(self):
        return simulate_many(
            self.starts,
            self.scenario.scene,
            self.scenario.simulation,
            held_pairs=held_pairs(self.scenario),
            contact_restitution=self.restitution,
            contact_friction=self.friction,
            exact_contacts=self.scenario.simulation.crushed_outlines,
        )

    def reference(self):
        return simulate_reference(
            self.state,
            self.constants,
            self.inverse_mass,
            self.inverse_inertia,
            self.per,
            self.scenario.simulation.dt_s,
            self.max_steps,
        )


def distances(batch: Batch) -> np.ndarray:
    """Each candidate's farthest vehicle from the reference's rest, m."""
    rests = batch.batched()
    final, _ = batch.reference()
    ours = np.concatenate([r.rest_position_m for r in rests])
    return np.hypot(*(ours - final[:, 0:2]).T).reshape(len(batch), batch.per).max(axis=1)


def timed(kinds, batches, repeats) -> dict:
    """Best seconds of each kind over all batches, interleaved."""
    for run in kinds.values():  # compile, warm the caches
        run(batches[0])
    best = dict.fromkeys(kinds, math.inf)
    for _ in range(repeats):
        for name, run in kinds.items():
            start = time.perf_counter()
            for b in batches:
                run(b)
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", nargs="+", default=[str(ROOT / "scenarios" / p) for p in PAPER]
    )
    parser.add_argument("--population", type=int, default=100)
    parser.add_argument("--generations", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    for path in args.scenario:
        scenario = load_scenario(path)
        problem = ReconstructionProblem.from_scenario(scenario)
        truth = problem.space.encode(scenario.pre_impact, scenario.impact)
        rng = np.random.default_rng(0)
        generations = late_generations(problem, truth, args.population, args.generations, rng)
        batches = [Batch(scenario, problem, g) for g in generations]
        simulations = sum(map(len, batches))
        kinds = {
            "reference": lambda b: b.reference(),
            "batched": lambda b: b.batched(),
            "evaluation": lambda b, problem=problem: problem.evaluate_many(b.vectors),
        }
        best = timed(kinds, batches, args.repeats)
        steps = sum(int(np.sum(b.reference()[1])) for b in batches)
        apart = [distances(b) for b in batches]
        close, median = int(np.sum(apart[0] < 1e-6)), float(np.median(apart[0]))
        rate = {name: simulations / s for name, s in best.items()}
        print(
            f"{Path(path).name}: {simulations} simulations ({len(batches)} generations of "
            f"{args.population}), dt {scenario.simulation.dt_s * 1000:g} ms, "
            f"{steps / simulations:.0f} steps each (reference)"
        )
        for name in kinds:
            print(
                f"  {name:10s} {rate[name]:7.0f} simulations/s, "
                f"{1e9 * best[name] / (steps * batches[0].per):6.1f} ns a body-step, "
                f"{best[name] / best['reference']:.2f}x the reference"
            )
        print(
            f"  check: {close} of {len(batches[0])} candidates of the first generation rest "
            f"within 1e-6 m of the reference (median distance {median:.1e} m; the others "
            "touch again after parting)"
        )
        free = [
            Batch(
                scenario,
                problem,
                [v for v, d in zip(b.physical_vectors, a, strict=True) if d < 1e-6],
            )
            for b, a in zip(batches, apart, strict=True)
        ]
        free = [b for b in free if len(b)]
        n_free = sum(map(len, free))
        if n_free < simulations:  # the same, on the candidates that never touch again
            some = {k: kinds[k] for k in ("reference", "batched")}
            best = timed(some, free, args.repeats)
            print(
                f"  the {n_free} candidates that do not touch again alone: batched "
                f"{n_free / best['batched']:.0f} simulations/s, "
                f"{best['batched'] / best['reference']:.2f}x the reference"
            )


if __name__ == "__main__":
    main()
