"""The code passes ruff (lint rules in pyproject.toml)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ROOT


def test_ruff_check_passes():
    ruff = Path(sys.executable).parent / "ruff"
    if not ruff.exists():
        pytest.skip("ruff is not installed")
    proc = subprocess.run(
        [str(ruff), "check", "pymrecon", "tests", "tools"], capture_output=True, text=True, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stdout
