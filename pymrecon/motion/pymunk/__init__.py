"""The Pymunk engine: bodies and pairs (pairs.py), per-body constants (motion_model.py),
the stepper (stepper.py), the Chipmunk fast paths probed on first use (chipmunk.py)."""
