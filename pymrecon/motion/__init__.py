"""The motion to rest after the impact. One engine today, pymunk/: the only package that
imports pymunk; its entry points are engine.simulate_motion (one candidate) and
batched.simulate_many (many in one space)."""
