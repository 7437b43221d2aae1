"""The Chipmunk fast paths (pymrecon.motion.pymunk.chipmunk): probed on first use, never at
import, and each fallback gives the same motions bit for bit."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pymunk
import pytest

from pymrecon.model.scenario import SimulationSettings
from pymrecon.motion.pymunk import chipmunk
from pymrecon.motion.pymunk.engine import simulate_motion

from .test_motion_many import SCENE, pushed_into_parked, run_many, three_body_candidates

IMPORT_CHECK = """
import pymunk
made = []
init = pymunk.Space.__init__
def counted(self, *args, **kwargs):
    made.append(1)
    init(self, *args, **kwargs)
pymunk.Space.__init__ = counted
import pymrecon.motion.pymunk.engine, pymrecon.motion.pymunk.batched
from pymrecon.motion.pymunk import chipmunk
print(len(made), [p.cache_info().currsize for p in chipmunk.PROBES])
"""


def test_importing_the_engine_runs_no_probe_and_makes_no_space():
    out = subprocess.run(
        [sys.executable, "-c", IMPORT_CHECK], capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ["0", "[0,", "0,", "0,", "0]"]


def test_the_probes_pass_on_this_pymunk():
    """Else the fast paths would not be the ones the tests below compare."""
    assert chipmunk.direct_ok() and chipmunk.compiled_loop_ok() and chipmunk.removal_mirrored()
    read, write = chipmunk.batch_layout()
    assert sorted(read.tolist()) == list(range(6)) and sorted(write.tolist()) == list(range(3))


def motions():
    """Single-candidate motions (poses every frame, contacts) and batched rests (with
    candidates leaving the space at many steps) of 2- and 3-body cases with contacts."""
    settings = SimulationSettings(dt_s=0.002)
    three = three_body_candidates(12, seed=8)
    two = [c[1:] for c in three]  # B into the van: no held pair, a contact
    single = [
        simulate_motion(c, SCENE, settings, held_pairs=held)
        for c, held in ((pushed_into_parked(), ((0, 1),)), (two[0], ()))
    ]
    batched = run_many(three, settings) + run_many_two(two, settings)
    return (
        [
            (m.trajectory.position_m.tolist(), m.trajectory.heading_rad.tolist(), m.steps)
            for m in single
        ],
        [s.secondary_impacts for s in single],
        [(b.rest_position_m.tolist(), b.rest_heading_rad.tolist(), b.end_time_s) for b in batched],
    )


def run_many_two(candidates, settings):
    from pymrecon.motion.pymunk.batched import simulate_many

    k = len(candidates)
    return simulate_many(
        candidates,
        SCENE,
        settings,
        held_pairs=(),
        contact_restitution=[0.2] * k,
        contact_friction=[0.3] * k,
    )


@pytest.mark.parametrize(
    "fallback",
    [
        {"direct_ok": False},  # pymunk.batch and Space.step, in Python
        {"compiled_loop_ok": False},  # the direct calls, stepped in Python
        {"removal_mirrored": False},  # rows laid out again after each removal
        {"direct_ok": False, "compiled_loop_ok": False, "removal_mirrored": False},
    ],
)
def test_each_fallback_gives_the_same_motions_bit_for_bit(monkeypatch, fallback):
    fast = motions()
    assert any(fast[1]) and len({r[2] for r in fast[2]}) > 5  # contacts; leaving at many steps
    for name, value in fallback.items():
        monkeypatch.setattr(chipmunk, name, lambda value=value: value)
    assert motions() == fast


def test_a_failing_probe_falls_back(monkeypatch):
    """A probe whose Pymunk internals changed answers False, it does not raise."""

    def broken(*args, **kwargs):
        raise AttributeError("no such internal")

    monkeypatch.setattr(chipmunk, "DirectChipmunk", broken)
    chipmunk.direct_ok.cache_clear()
    try:
        assert chipmunk.direct_ok() is False
    finally:
        chipmunk.direct_ok.cache_clear()
    monkeypatch.undo()
    assert chipmunk.direct_ok() is True
    assert np.all(np.asarray(chipmunk.batch_layout()[0]) >= 0)


def test_the_kernel_integrates_a_free_body_bit_for_bit_as_chipmunk_does():
    """kernel.integrate is Chipmunk's integration of a body with no contact (position with
    the velocity of the step before, then velocity with the force), to the last bit, over
    many steps of varied forces, velocities and zeros of either sign: a body out of the
    space moves exactly as it would in it."""
    from pymrecon.core import kernel
    from pymrecon.motion.pymunk.pairs import new_space

    rng = np.random.default_rng(5)
    n, dt = 12, 0.002
    mass, moment = rng.uniform(800, 2500, n), rng.uniform(1000, 5000, n)
    raw = np.column_stack(
        [rng.uniform(2.0**20, 2.0**21, (n, 2)), rng.uniform(-7, 7, n), rng.normal(0, 9, (n, 3))]
    )
    raw[0, 3:6] = [0.0, -0.0, 0.0]  # at rest, a negative zero among its velocities
    constants = np.zeros(n, dtype=[("inverse_mass", float), ("inverse_inertia", float)])
    constants["inverse_mass"], constants["inverse_inertia"] = 1.0 / mass, 1.0 / moment
    space = new_space()
    bodies = []
    for i in range(n):
        body = pymunk.Body(float(mass[i]), float(moment[i]))
        body.position = (raw[i, 0], raw[i, 1])
        body.angle = raw[i, 2]
        body.velocity = (raw[i, 3], raw[i, 4])
        body.angular_velocity = raw[i, 5]
        space.add(body)
        bodies.append(body)
    columns = np.array([0, 1, 2, 3, 4, 5, 0, 1, 2], dtype=np.intp)
    for step in range(200):
        out = rng.normal(0, 5000, (n, 3))
        out[0] = [0.0, -0.0, 0.0]
        out[1, 0] = -0.0
        for body, (fx, fy, torque) in zip(bodies, out.tolist(), strict=True):
            body.force = (fx, fy)
            body.torque = torque
        space.step(dt)
        kernel.integrate(raw, out, constants, columns, np.arange(n), np.zeros(n, bool), dt)
        chipmunk_state = [(*b.position, b.angle, *b.velocity, b.angular_velocity) for b in bodies]
        bits = np.array(chipmunk_state).view(np.uint64)  # signs of zeros included
        np.testing.assert_array_equal(raw.view(np.uint64), bits, err_msg=f"step {step}")
