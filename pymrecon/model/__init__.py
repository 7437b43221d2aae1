"""Frozen data of a case: vehicles, scene, impact model, states, evidence, the searchable
quantities (quantities.py) and the search settings (settings.py). Validated on
construction; no physics, no engine."""
