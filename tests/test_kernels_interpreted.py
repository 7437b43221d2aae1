"""The kernels run as Python (pymrecon.core.jit, interpreted) give what Numba's compiled
kernels give, to the bit: every bundled scenario's whole motion one candidate at a time,
and a batch of candidates with later contacts in one space. The interpreted side runs in a
fresh process (the choice is one a process), which must never import Numba."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pymrecon.core import jit

from .conftest import SCENARIOS

ROOT = Path(__file__).resolve().parent.parent
BUNDLED = sorted(SCENARIOS.glob("*.toml")) + sorted(
    p for p in (SCENARIOS / "validation").glob("*.toml") if not p.name.startswith("_")
)
#: the batch: candidates about the truth of the rear case, most of which strike again
BATCH = ("oblique_rear", 10, 3, 0.03)


def _bits(value, out):
    """Every number of ``value`` (dataclasses, sequences, arrays, scalars) as bytes."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            out.append(f.name.encode())
            _bits(getattr(value, f.name), out)
    elif isinstance(value, np.ndarray):
        out.append(str(value.dtype).encode() + str(value.shape).encode())
        out.append(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, dict):
        for k in sorted(value):
            out.append(str(k).encode())
            _bits(value[k], out)
    elif isinstance(value, list | tuple):
        out.append(b"[%d" % len(value))
        for v in value:
            _bits(v, out)
    elif isinstance(value, bool | int | np.integer | np.bool_):
        out.append(b"i%d" % int(value))
    elif isinstance(value, float | np.floating):
        out.append(struct.pack("<d", float(value)))  # the bits: -0.0 and nan count
    else:
        out.append(repr(value).encode())


def digest(value) -> str:
    out: list[bytes] = []
    _bits(value, out)
    return hashlib.sha256(b"|".join(out)).hexdigest()


def digests() -> dict[str, str]:
    """Each bundled scenario's whole motion (one candidate), and the batch's evaluations,
    by name: what both processes compute."""
    from pymrecon.forward import fill_crush_stiffness, simulate
    from pymrecon.io.scenario_file import load_scenario

    out = {}
    for path in BUNDLED:
        scenario, _ = fill_crush_stiffness(load_scenario(path), {})
        result = simulate(scenario)
        out[path.stem] = digest(result.motion)
    from .test_batch import random_candidates

    name, n, seed, spread = BATCH
    _, problem, vectors = random_candidates(name, n, seed=seed, spread=spread)
    out["batch"] = digest(problem.evaluate_many(vectors))
    return out


def _interpreted_run(code: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYMRECON_KERNELS="interpreted")
    return subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
        timeout=600,
    )  # fmt: skip


def test_interpreted_kernels_give_the_compiled_results_to_the_bit():
    assert jit.compiled()  # this process: the suite runs the compiled kernels
    run = _interpreted_run(
        "import json, sys\n"
        "from tests.test_kernels_interpreted import digests\n"
        "from pymrecon.core import jit\n"
        "d = digests()\n"
        "print(json.dumps({'mode': jit.mode(), 'numba': 'numba' in sys.modules, 'd': d}))\n"
    )
    assert run.returncode == 0, run.stderr
    there = json.loads(run.stdout.strip().splitlines()[-1])
    assert there["mode"] == "interpreted"
    assert not there["numba"]  # Numba never imported
    here = digests()
    assert len(here) == len(BUNDLED) + 1
    differ = [name for name in here if here[name] != there["d"][name]]
    assert not differ, f"interpreted kernels differ on {differ}"


def test_the_batch_compared_has_later_contacts():
    """The batch holds the paths that join bodies to the space and remove them."""
    from pymrecon.forward import body_starts
    from pymrecon.motion.pymunk.engine import simulate_motion
    from pymrecon.physics.crash import collide

    from .test_batch import random_candidates

    name, n, seed, spread = BATCH
    scenario, problem, vectors = random_candidates(name, n, seed=seed, spread=spread)
    contacts = 0
    for v in vectors:
        pre, impact = problem.space.decode(v)
        crash = collide(scenario.vehicles, pre, impact)
        if crash.feasible:
            motion = simulate_motion(body_starts(scenario.vehicles, crash), scenario.scene,
                                     scenario.simulation)  # fmt: skip
            contacts += bool(motion.secondary_contact_times_s)
    assert contacts >= 3


def test_the_choice_is_one_a_process():
    # kernels are compiled here already: asking for interpreted ones changes nothing
    assert jit.interpret() is False
    assert jit.mode() == "compiled"


def _simulate(scenario: Path, kernels: str | None) -> subprocess.CompletedProcess[str]:
    """`pymrecon simulate --json` in a fresh process, as the command runs; stderr ends
    with whether Numba was imported."""
    env = {k: v for k, v in os.environ.items() if k != "PYMRECON_KERNELS"}
    if kernels is not None:
        env["PYMRECON_KERNELS"] = kernels
    code = (  # as the pymrecon command runs it (cli.run, which exits)
        "import atexit, sys\n"
        "atexit.register(lambda: print('NUMBA' if 'numba' in sys.modules else 'NO NUMBA',\n"
        "                              file=sys.stderr))\n"
        "sys.argv = ['pymrecon', 'simulate', '--json', sys.argv[1]]\n"
        "from pymrecon.cli import run\n"
        "run()\n"
    )
    return subprocess.run(
        [sys.executable, "-c", code, str(scenario)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_simulate_names_a_bad_choice_of_kernels():
    run = _simulate(SCENARIOS / "oblique_lateral.toml", "fast")
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[0] == (
        "pymrecon: error: PYMRECON_KERNELS: 'fast' is not one of compiled, interpreted"
    )


@pytest.mark.parametrize(
    ("scenario", "numba"),
    [
        # 2 bodies, 30 s of 2 ms steps: 30,000 body-steps at most, interpreted
        (SCENARIOS / "oblique_lateral.toml", False),
        # 60 s (cars rolling free): compiled, chosen after the scenario was read
        (SCENARIOS / "validation" / "ricsac10.toml", True),
    ],
)
def test_simulate_interprets_a_short_simulation_and_compiles_a_long_one(scenario, numba):
    from pymrecon.cli import INTERPRET_BODY_STEPS
    from pymrecon.io.scenario_file import load_scenario

    sim = load_scenario(scenario).simulation
    steps = sim.time_limit_s / sim.dt_s * len(load_scenario(scenario).vehicles)
    assert (steps > INTERPRET_BODY_STEPS) == numba
    chosen = _simulate(scenario, None)
    assert chosen.returncode == 0, chosen.stderr
    assert chosen.stderr.strip().splitlines()[-1] == ("NUMBA" if numba else "NO NUMBA")
    # the other mode, forced, prints the same report to the last digit
    other = _simulate(scenario, "interpreted" if numba else "compiled")
    assert other.returncode == 0, other.stderr
    assert other.stderr.strip().splitlines()[-1] == ("NO NUMBA" if numba else "NUMBA")
    assert json.loads(chosen.stdout)["vehicles"]
    assert chosen.stdout == other.stdout


def test_a_program_calling_main_keeps_its_kernels_compiled():
    """cli.main in a program that goes on (a notebook, a script of several commands): a
    short simulate chooses nothing for what follows."""
    code = (
        "import sys\n"
        "from pymrecon.cli import main\n"
        "from pymrecon.core import jit\n"
        "assert main(['simulate', sys.argv[1]]) == 0\n"
        "print(jit.mode(), 'numba' in sys.modules)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYMRECON_KERNELS"}
    run = subprocess.run(
        [sys.executable, "-c", code, str(SCENARIOS / "oblique_lateral.toml")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines()[-1] == "compiled True"
