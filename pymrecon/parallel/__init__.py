"""Runners through which every batch of candidates is evaluated: serial, a pool of worker
processes with retry, or any executor (runner.py, workers.py)."""
