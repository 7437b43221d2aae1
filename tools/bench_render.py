"""Time to render a 5 s clip at 30 fps and 1280x720 on one core (target: under 20 s).

    python tools/bench_render.py [--scenario scenarios/oblique_rear.toml] [--out /tmp/bench.mp4]

The scenario's post-impact motion is stretched to 5 s of video (150 frames, no hold), and
the process and its ffmpeg child are pinned to one CPU. Any number of vehicles: a frame
draws each one (scenarios/pushed_into_parked.toml has three), so the time grows with them.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from pymrecon.io.scenario_file import load_scenario
from pymrecon.plot.report import forward_for_video
from pymrecon.plot.video import MotionRenderer, render_video

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "oblique_rear.toml"))
    parser.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "pymrecon_bench.mp4"))
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--fps", type=float, default=30.0)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    scenario = load_scenario(args.scenario)
    pre = scenario.pre_impact
    probe = forward_for_video(scenario, pre, scenario.impact, args.fps, 1.0)
    speed = probe.motion.end_time_s / args.seconds
    forward = forward_for_video(scenario, pre, scenario.impact, args.fps, speed)
    start = time.perf_counter()
    renderer = MotionRenderer(scenario, forward, size=(1280, 720), dpi=100)
    frames = render_video(renderer, args.out, fps=args.fps, speed=speed, hold_s=0.0)
    wall = time.perf_counter() - start
    print(
        f"{frames} frames of 1280x720 at {args.fps:g} fps ({frames / args.fps:.1f} s clip), "
        f"{len(scenario.names)} vehicles ({', '.join(scenario.names)}), in {wall:.2f} s on one "
        f"core: {frames / wall:.1f} frames/s -> {args.out}"
    )


if __name__ == "__main__":
    main()
