"""What tracking tyre marks and poses costs the batched path, and how close its chords are.

    python tools/bench_tracks.py [--scenario scenarios/oblique_lateral.toml] [--population 100]

Throughput (simulations per second) of ``simulate_many`` on one population (spread 2 % of
each gene's range about the scenario's truth, seed 0; only physical candidates are
simulated and counted) three ways: rest only (no tracks), one tyre mark (vehicle A's
front-left wheel, the polyline its path in the truth's motion, thinned to 10 points) and
that mark with one pose (vehicle B at the middle of the truth's motion). The three are
interleaved, in turn, ``--repeats`` times (the machine may be shared and noisy: each
time is this process's CPU time, the best of the repeats, and the median of the repeats'
paired ratios is printed too); PASS when the best-of ratio of one mark to rest only is at most 1.25.

Then the chords' accuracy: for ``--accuracy`` candidates, simulate_motion with every step
recorded; the numpy reference of the tracks on every step against that on the points
tracked every pymrecon.core.tracks.TRACK_INTERVAL_S (and other intervals, for the
choice), the largest differences of the mark residual (mm) and of the pose's distance
(mm) and heading (mrad).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from pathlib import Path

import numpy as np

from pymrecon.core import tracks
from pymrecon.core.tracks import Mark, Pose, TrackSpec
from pymrecon.forward import all_starts
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.scenario_file import load_scenario
from pymrecon.model.scenario import SimulationSettings
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.motion.pymunk.engine import simulate_motion
from pymrecon.physics.crash import collide_many

ROOT = Path(__file__).resolve().parent.parent
TARGET = 1.25


def population(problem, scenario, n, rng):
    """Starts, restitution and friction of the physical ones of n candidates about the truth."""
    low, high = problem.space.low, problem.space.high
    truth = problem.space.encode(scenario.pre_impact, scenario.impact)
    vectors = [np.clip(truth + rng.normal(0, 0.02, len(low)) * (high - low), low, high)
               for _ in range(n)]  # fmt: skip
    decoded = [problem.space.decode(v) for v in vectors]
    pres, impacts = [d[0] for d in decoded], [d[1] for d in decoded]
    crashes = collide_many(scenario.pair_vehicles, pres, impacts)
    physical = [i for i, c in enumerate(crashes) if c.feasible]
    starts = [all_starts(scenario, crashes[i], pres[i]) for i in physical]
    return (
        starts,
        [impacts[i].restitution for i in physical],
        [impacts[i].secondary_friction for i in physical],
    )


def dense_motion(scenario, starts, restitution, friction):
    """simulate_motion of one candidate with every step recorded."""
    dt = scenario.simulation.dt_s
    every = SimulationSettings(dt_s=dt, time_limit_s=scenario.simulation.time_limit_s,
                               frame_rate_hz=1.0 / dt)  # fmt: skip
    return simulate_motion(
        starts,
        scenario.scene,
        every,
        held_pairs=(scenario.pair_index,),
        contact_restitution=restitution,
        contact_friction=friction,
    )


def truth_specs(scenario):
    """The one-mark and the mark-and-pose specs, from the truth's motion."""
    crash = collide_many(scenario.pair_vehicles, [scenario.pre_impact], [scenario.impact])[0]
    starts = all_starts(scenario, crash, scenario.pre_impact)
    m = dense_motion(scenario, starts, scenario.impact.restitution,
                     scenario.impact.secondary_friction)  # fmt: skip
    a, b = scenario.names.index("A"), scenario.names.index("B")
    wheel = starts[a].vehicle.wheels_local()[0]  # front left
    h = m.trajectory.heading_rad[:, a]
    c, s = np.cos(h), np.sin(h)
    path = m.trajectory.position_m[:, a] + np.stack(
        [c * wheel[0] - s * wheel[1], s * wheel[0] + c * wheel[1]], axis=1
    )
    polyline = path[np.linspace(0, len(path) - 1, 10).round().astype(int)]
    mid = len(h) // 2
    pose = Pose(b, (*m.trajectory.position_m[mid, b], m.trajectory.heading_rad[mid, b]),
                0.2, 0.05)  # fmt: skip
    per, dt = len(starts), scenario.simulation.dt_s
    mark = Mark(a, (float(wheel[0]), float(wheel[1])), polyline)
    return TrackSpec.of(per, dt, [mark]), TrackSpec.of(per, dt, [mark], [pose])


def throughput(scenario, starts, restitution, friction, variants, repeats):
    """Best seconds of each variant and the per-repeat times, interleaved."""
    times = {name: [] for name in variants}
    names = list(variants)
    for r in range(repeats):
        for name in names[r % len(names) :] + names[: r % len(names)]:  # rotate the order
            start = time.process_time()
            simulate_many(
                starts,
                scenario.scene,
                scenario.simulation,
                held_pairs=(scenario.pair_index,),
                contact_restitution=restitution,
                contact_friction=friction,
                tracks=variants[name],
            )
            times[name].append(time.process_time() - start)
    return times


def accuracy(scenario, spec, starts, restitution, friction, count):
    """Largest differences, tracked every interval against every step: per interval (s),
    mark rms (m), pose distance (m), pose heading (rad)."""
    dt = scenario.simulation.dt_s
    intervals = sorted({tracks.TRACK_INTERVAL_S, 0.004, 0.02, 0.05})
    worst = {i: np.zeros(3) for i in intervals}
    for cand, e, f in list(zip(starts, restitution, friction, strict=True))[:count]:
        m = dense_motion(scenario, cand, e, f)
        pos, heading = m.trajectory.position_m, m.trajectory.heading_rad
        dense = tracks.reference(spec, pos, heading)
        for interval in intervals:
            stride = max(1, round(interval / dt))
            pick = np.unique(np.append(np.arange(0, len(pos), stride), len(pos) - 1))
            coarse = tracks.reference(spec, pos[pick], heading[pick])
            diff = np.array(
                [
                    np.max(np.abs(coarse.mark_rms_m - dense.mark_rms_m)),
                    np.max(np.abs(coarse.pose_distance_m - dense.pose_distance_m)),
                    np.max(np.abs(coarse.pose_heading_rad - dense.pose_heading_rad)),
                ]
            )
            worst[interval] = np.maximum(worst[interval], diff)
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "oblique_lateral.toml"))
    parser.add_argument("--population", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--accuracy", type=int, default=20, help="candidates checked")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    problem = ReconstructionProblem.from_scenario(scenario)
    starts, restitution, friction = population(
        problem, scenario, args.population, np.random.default_rng(0)
    )
    one_mark, mark_and_pose = truth_specs(scenario)
    variants = {"rest only": None, "one mark": one_mark, "mark + pose": mark_and_pose}
    print(
        f"scenario {Path(args.scenario).name}: {len(starts)} physical of {args.population}, "
        f"dt {scenario.simulation.dt_s * 1000:g} ms, tracked every {one_mark.stride} steps "
        f"({tracks.TRACK_INTERVAL_S:g} s), mark samples {len(one_mark.samples)}, "
        f"{os.cpu_count()} cores"
    )
    throughput(scenario, starts[:4], restitution, friction, variants, 1)  # compile
    times = throughput(scenario, starts, restitution, friction, variants, args.repeats)
    best = {name: min(t) for name, t in times.items()}
    base = best["rest only"]
    for name, t in times.items():
        paired = statistics.median(a / b for a, b in zip(t, times["rest only"], strict=True))
        print(
            f"  {name:12s} {len(starts) / best[name]:7.0f} simulations/s, "
            f"best-of ratio {best[name] / base:.3f}, median paired ratio {paired:.3f}"
        )
    ratio = best["one mark"] / base
    verdict = "PASS" if ratio <= TARGET else "FAIL"
    print(f"{verdict}: one mark / rest only = {ratio:.3f} (target <= {TARGET})")
    print("chords against every step, the largest differences:")
    worst = accuracy(scenario, mark_and_pose, starts, restitution, friction, args.accuracy)
    for interval, (rms, dist, head) in worst.items():
        mark = " (TRACK_INTERVAL_S)" if math.isclose(interval, tracks.TRACK_INTERVAL_S) else ""
        print(
            f"  every {interval:g} s{mark}: mark rms {rms * 1000:.4f} mm, pose distance "
            f"{dist * 1000:.4f} mm, heading {head * 1000:.4f} mrad"
        )


if __name__ == "__main__":
    main()
