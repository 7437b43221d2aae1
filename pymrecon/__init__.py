"""pymrecon: reconstruction of road-vehicle collisions from rest positions.

The forward model: :func:`simulate` takes a :class:`Scenario` (or :func:`load_scenario`
reads one) through the impulse-momentum impact and a Pymunk simulation of the motion to
rest; :func:`reconstruct` searches the pre-impact state that reproduces the measured rest
positions, then samples the posterior of every gene (its ``uncertainty``: intervals,
diagnostics, warnings). Names are imported lazily, so ``pymrecon.core`` stays free of pymunk.
"""

from __future__ import annotations

import importlib
from typing import Any

#: The one statement of the version (pyproject.toml reads it from here; importing
#: importlib.metadata to ask the installed package would cost a short command 30 ms).
__version__ = "0.1.0"

_EXPORTS = {
    "ForwardResult": "pymrecon.forward",
    "simulate": "pymrecon.forward",
    "load_scenario": "pymrecon.io.scenario_file",
    "ImpactModel": "pymrecon.model.scenario",
    "PreImpact": "pymrecon.model.scenario",
    "FreeState": "pymrecon.model.scenario",
    "RestEvidence": "pymrecon.model.scenario",
    "Scenario": "pymrecon.model.scenario",
    "Scene": "pymrecon.model.scenario",
    "SimulationSettings": "pymrecon.model.scenario",
    "VehicleState": "pymrecon.model.scenario",
    "Vehicle": "pymrecon.model.vehicle",
    "Bound": "pymrecon.model.scenario",
    "SearchSpace": "pymrecon.model.scenario",
    "SearchSettings": "pymrecon.model.settings",
    "reconstruct": "pymrecon.reconstruction",
    "Reconstruction": "pymrecon.reconstruction",
    "ReconstructionResult": "pymrecon.inference.result",
    "Evaluation": "pymrecon.inference.evaluation",
    "Uncertainty": "pymrecon.inference.uncertainty",
    "Inputs": "pymrecon.forward",
    **{
        name: "pymrecon.model.evidence"
        for name in (
            "ExtraEvidence",
            "VehicleEvidence",
            "ImpactPoint",
            "Direction",
            "PathPoint",
            "TyreMark",
            "PassedPose",
            "EDR",
        )
    },
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'pymrecon' has no attribute {name!r}")
