"""How long `pymrecon simulate` takes from the shell, warm (byte code and Numba's cache on
disk), against the floor every Pymunk program pays: Python starting and importing numpy
and pymunk. Each command is run ``--repeats`` times, interleaved, in fresh processes;
each line gives the median and the best wall time.

    python tools/bench_startup.py [--repeats 15] [--scenario scenarios/oblique_lateral.toml]

``pymrecon simulate`` runs its kernels as Python (pymrecon.core.jit: Numba is never
imported); ``PYMRECON_KERNELS=compiled`` runs them compiled, as before. Byte code is
written (PYTHONDONTWRITEBYTECODE is cleared): a warm start has it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PYMRECON = Path(sys.executable).parent / "pymrecon"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "oblique_lateral.toml"))
    args = ap.parse_args()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE",)}
    env.pop("PYMRECON_KERNELS", None)
    python = sys.executable
    commands = {
        "python, nothing imported": ([python, "-c", "pass"], {}),
        "python, numpy and pymunk imported (the floor)": (
            [python, "-c", "import numpy, pymunk"],
            {},
        ),
        "pymrecon simulate": ([str(PYMRECON), "simulate", args.scenario], {}),
        "pymrecon simulate, PYMRECON_KERNELS=compiled": (
            [str(PYMRECON), "simulate", args.scenario],
            {"PYMRECON_KERNELS": "compiled"},
        ),
    }
    times: dict[str, list[float]] = {name: [] for name in commands}
    for cmd, extra in commands.values():  # warm: byte code and Numba's cache
        subprocess.run(cmd, env=env | extra, check=True, capture_output=True)
    for _ in range(args.repeats):
        for name, (cmd, extra) in commands.items():
            t = time.perf_counter()
            subprocess.run(cmd, env=env | extra, check=True, capture_output=True)
            times[name].append(time.perf_counter() - t)
    floor = statistics.median(times["python, numpy and pymunk imported (the floor)"])
    width = max(map(len, commands))
    print(f"{args.repeats} interleaved runs of each, wall time, median (best):")
    for name, values in times.items():
        median = statistics.median(values)
        print(
            f"  {name:<{width}}  {median:6.3f} s ({min(values):.3f})"
            f"  {median - floor:+.3f} s over the floor"
        )


if __name__ == "__main__":
    main()
