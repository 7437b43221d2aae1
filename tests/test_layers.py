"""The layers stay honest: the impact mathematics is free of pymunk, deap and matplotlib,
the simulation free of deap and matplotlib (as the import-linter contracts say)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ROOT

CASES = [
    (
        "pymrecon.core.impact, pymrecon.core.tyres, pymrecon.physics.crash, "
        "pymrecon.model.scenario",
        {"pymunk", "deap", "matplotlib"},
    ),
    (
        "pymrecon.motion.pymunk.engine, pymrecon.forward, pymrecon.io.scenario_file",
        {"deap", "matplotlib"},
    ),
    (  # a cluster and a study are imported only when asked for
        "pymrecon.cli, pymrecon.reconstruction, pymrecon.parallel.runner, pymrecon.io.rundir",
        {"dask", "distributed", "SALib"},
    ),
]


@pytest.mark.parametrize(("modules", "forbidden"), CASES)
def test_modules_do_not_load_forbidden_packages(modules, forbidden):
    names = sorted(forbidden)
    code = f"import sys, {modules}; print(sorted(m for m in {names!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_import_linter_contracts_hold():
    beside = Path(sys.executable).parent / "lint-imports"
    exe = str(beside) if beside.exists() else shutil.which("lint-imports")
    if exe is None:
        pytest.skip("import-linter is not installed")
    proc = subprocess.run([exe], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
