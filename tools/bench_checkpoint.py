"""What checkpoints cost a reconstruction: the paper cases' search (GA and refinement, no
posterior), seed 1, one worker, without checkpoints, with one after every generation and
refinement iteration, and at the command line's interval (pymrecon.io.checkpoint.
CHECKPOINT_INTERVAL_S), written in the search's thread (JSON, atomic, fsync) and from a
thread of their own, as `pymrecon reconstruct` writes them (pymrecon.io.checkpoint.
CheckpointWriter, the last one on disk before the time stops). They are interleaved,
``--repeats`` times; each line gives the best time of each and the cost against no
checkpoint.

    python tools/bench_checkpoint.py [--repeats 5] [--posterior] [--cases oblique_lateral]

With ``--posterior`` the whole run is timed, the posterior's checkpoints too.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from pymrecon.io.checkpoint import (
    CHECKPOINT_INTERVAL_S,
    CheckpointWriter,
    fingerprint,
    write_checkpoint,
)
from pymrecon.io.scenario_file import load_scenario
from pymrecon.reconstruction import reconstruct, settings_from_scenario

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--posterior", action="store_true", help="time the whole run")
    ap.add_argument("--cases", default="oblique_lateral,oblique_rear")
    args = ap.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="pymrecon-ckpt-"))
    for case in args.cases.split(","):
        scenario = load_scenario(ROOT / "scenarios" / f"{case}.toml")
        settings = settings_from_scenario(scenario, seed=1, posterior=args.posterior)
        key = fingerprint(scenario, settings)
        every = f"every {CHECKPOINT_INTERVAL_S:g} s"
        modes = {  # (interval, written from a thread of its own)
            "none": (None, False),
            "every step": (0.0, False),
            f"{every}, written in the run's thread": (CHECKPOINT_INTERVAL_S, False),
            f"{every}, as the command line writes them": (CHECKPOINT_INTERVAL_S, True),
        }
        best = dict.fromkeys(modes, float("inf"))
        written = dict.fromkeys(modes, 0)
        reconstruct(scenario, settings)  # compiled, warm
        for _ in range(args.repeats):
            for mode, (interval, threaded) in modes.items():
                count = [0]
                path = folder / "checkpoint.json"
                writer = CheckpointWriter(path, key) if threaded else None

                def save(state, count=count, key=key, writer=writer, path=path):
                    if writer is None:
                        write_checkpoint(path, key, state)
                    else:
                        writer.write(state)
                    count[0] += 1

                start = time.perf_counter()
                reconstruct(
                    scenario,
                    settings,
                    on_checkpoint=None if interval is None else save,
                    checkpoint_interval_s=interval or 0.0,
                )
                if writer is not None:
                    writer.close()  # the last one on disk: part of the run's time
                best[mode] = min(best[mode], time.perf_counter() - start)
                written[mode] = count[0]
        base = best["none"]
        print(
            f"{case}: "
            + "; ".join(
                f"{m} {t:.2f} s ({written[m]} written, {100 * (t / base - 1):+.1f} %)"
                if m != "none"
                else f"no checkpoint {t:.2f} s"
                for m, t in best.items()
            )
        )


if __name__ == "__main__":
    main()
