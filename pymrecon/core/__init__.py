"""Numeric core: plain functions on floats and numpy arrays.

Nothing here imports pymunk, deap or matplotlib (checked by tests/test_layers.py and by
the import-linter contracts in pyproject.toml).
"""
