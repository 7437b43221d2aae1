"""Physics of the crash built on the numeric core: the geometry and impulse of the primary
impact (crash.py) and the severity of the crush (severity.py). No engine."""
