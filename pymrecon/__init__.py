"""pymrecon: reconstruction of road-vehicle collisions from rest positions.

The forward model: :func:`simulate` takes a :class:`Scenario` (or :func:`load_scenario`
reads one) through the impulse-momentum impact and a Pymunk simulation of the motion to
rest; :func:`reconstruct` searches the pre-impact state that reproduces the measured rest
positions. Names are imported lazily, so ``pymrecon.core`` stays free of pymunk.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("pymrecon")
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0+unknown"

_EXPORTS = {
    "ForwardResult": "pymrecon.forward",
    "simulate": "pymrecon.forward",
    "load_scenario": "pymrecon.io.scenario_file",
    "ImpactModel": "pymrecon.scenario",
    "PreImpact": "pymrecon.scenario",
    "RestEvidence": "pymrecon.scenario",
    "Scenario": "pymrecon.scenario",
    "Scene": "pymrecon.scenario",
    "SimulationSettings": "pymrecon.scenario",
    "VehicleState": "pymrecon.scenario",
    "Vehicle": "pymrecon.vehicle",
    "Bound": "pymrecon.scenario",
    "SearchSpace": "pymrecon.scenario",
    "SearchSettings": "pymrecon.search.ga",
    "reconstruct": "pymrecon.search.reconstruct",
    "ReconstructionResult": "pymrecon.search.result",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'pymrecon' has no attribute {name!r}")
