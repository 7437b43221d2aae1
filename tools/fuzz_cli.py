"""Tracebacks in the command line on mutated scenarios: every bundled scenario file, each
mutated at random (a key dropped, a number replaced by an extreme or a wrong type, a
table emptied, a list lengthened), then ``pymrecon simulate --json`` and a small
``pymrecon reconstruct`` of each. Every run must end with exit code 0 or 2 (a one-line
refusal on stderr); anything else is counted as a traceback and printed.

    python tools/fuzz_cli.py [--cases 500] [--seed 0] [--no-reconstruct]

The test suite's fuzz (tests/test_fuzz_scenarios.py) covers reading and simulating; this
one also runs the search, and takes a few minutes.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import random
import sys
import tempfile
import time
import tomllib
import traceback
from pathlib import Path
from typing import Any

import tomlkit

from pymrecon import cli

ROOT = Path(__file__).resolve().parent.parent
EXTREMES = [0, -1, 1e300, -1e300, 1e-300, 10**30, "", "x", [], [1.0, 2.0, 3.0], {}, True, 0.5]


def paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = []
    if isinstance(node, dict):
        for key, value in node.items():
            out.append((*prefix, key))
            out += paths(value, (*prefix, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out.append((*prefix, i))
            out += paths(value, (*prefix, i))
    return out


def mutate(data: dict, rng: random.Random) -> dict:
    data = copy.deepcopy(data)
    for _ in range(1 if rng.random() < 0.7 else 2):
        where = rng.choice(paths(data))
        parent = data
        for key in where[:-1]:
            parent = parent[key]
        last = where[-1]
        value = parent[last]
        action = rng.random()
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if action < 0.4 and number:  # a plausible change: what a typo or a guess makes
            parent[last] = value * rng.uniform(0.3, 1.7) + rng.uniform(-1, 1)
        elif action < 0.6 and number:
            parent[last] = value * rng.choice([-1, 0, 10, 1000, 1e-6, 1e9])
        elif action < 0.75 and isinstance(parent, dict):
            del parent[last]
        else:
            parent[last] = copy.deepcopy(rng.choice(EXTREMES))
    return data


def run(args: list[str]) -> tuple[int | None, str]:
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            code = cli.main(args)
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else 2
        except BaseException:
            return None, traceback.format_exc()
    return code, err.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-reconstruct", action="store_true")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    sources = sorted((ROOT / "scenarios").glob("*.toml"))
    originals = [tomllib.loads(p.read_text()) for p in sources]
    counts = {"cases": 0, "refused": 0, "simulated": 0, "reconstructed": 0, "tracebacks": 0}
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for case in range(args.cases):
            data = mutate(originals[case % len(originals)], rng)
            path = Path(tmp) / f"case{case}.toml"
            try:
                path.write_text(tomlkit.dumps(data))
            except (ValueError, TypeError):  # not expressible in TOML
                continue
            counts["cases"] += 1
            runs = [("simulate", ["simulate", str(path), "--json"])]
            if not args.no_reconstruct:
                out = Path(tmp) / f"run{case}"
                small = ["--population", "6", "--generations", "1", "--no-refine"]
                small.append("--no-uncertainty")  # the search's input handling, not the posterior
                small += ["--workers", "1", "--quiet", "--no-figures"]
                runs.append(("reconstruct", ["reconstruct", str(path), "--out", str(out), *small]))
            for kind, command in runs:
                code, err = run(command)
                if code is None or code not in (0, 2) or "Traceback" in err:
                    counts["tracebacks"] += 1
                    print(f"case {case} {kind}: exit {code}\n{json.dumps(data)[:400]}\n{err}")
                elif code == 2:
                    counts["refused"] += 1
                    lines = [ln for ln in err.splitlines() if ln.startswith("pymrecon: error:")]
                    if len(lines) != 1:
                        counts["tracebacks"] += 1
                        print(f"case {case} {kind}: not one error line:\n{err}")
                else:
                    counts["simulated" if kind == "simulate" else "reconstructed"] += 1
    print(
        f"{counts['cases']} mutated scenarios: {counts['simulated']} simulated, "
        f"{counts['reconstructed']} reconstructed, {counts['refused']} runs refused in one "
        f"line, {counts['tracebacks']} tracebacks ({time.perf_counter() - start:.0f} s)"
    )
    sys.exit(1 if counts["tracebacks"] else 0)


if __name__ == "__main__":
    main()
