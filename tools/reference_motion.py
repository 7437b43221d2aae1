"""A compiled reference of the batched motion to rest, without Pymunk: the benchmark baseline
of tools/bench_reference.py (issue 18, goal 1). Not part of pymrecon.

Each candidate's bodies are integrated as Chipmunk integrates a free body (space damping 1,
no gravity): the position with the velocity of the step before, then the velocity with the
force and torque the kernel gives (pymrecon.core.kernel.step's per-body part: the rest test,
the tyre model's forces by pymrecon.core.tyre_models.tyre_forces, the aero terms), a body
at rest held still, candidate by candidate until all its bodies rest or the step limit. No
contacts: the held crash contact is ignored to the end and a later contact is not seen, so
a candidate that touches again moves otherwise than in pymrecon; no friction zones.

It is what the batched path computes, with nothing else: no engine, no events, no Python
between steps. A candidate whose vehicles do not touch again comes to rest where pymrecon
puts it, to the rounding of pymrecon's cell origin (bench_reference checks it).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from pymrecon.core.tyre_models import tyre_forces


@njit(cache=True, nogil=True)
def simulate_reference(
    state: NDArray[np.float64],
    constants: NDArray[Any],
    inverse_mass: NDArray[np.float64],
    inverse_inertia: NDArray[np.float64],
    per: int,
    dt: float,
    max_steps: int,
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Integrate every candidate's ``per`` bodies (rows c * per ... of ``state``: x, y,
    angle, vx, vy, omega; ``constants``: their kernel records) to rest. Returns the final
    states (N, 6) and each candidate's last step (the step its bodies were all at rest at,
    or ``max_steps``)."""
    s = state.copy()
    candidates = s.shape[0] // per
    end = np.empty(candidates, dtype=np.intp)
    grip = np.ones(4)
    f = np.empty((per, 3))
    for c in range(candidates):
        first = c * per
        step = 0
        while True:
            moving = 0
            for b in range(per):
                i = first + b
                k = constants[i]
                vx, vy, omega = s[i, 3], s[i, 4], s[i, 5]
                speed = k.speed_threshold
                if vx * vx + vy * vy <= speed * speed and abs(omega) <= k.yaw_threshold:
                    s[i, 3] = 0.0
                    s[i, 4] = 0.0
                    s[i, 5] = 0.0
                    f[b, 0] = 0.0
                    f[b, 1] = 0.0
                    f[b, 2] = 0.0
                    continue
                moving += 1
                cos, sin = np.cos(s[i, 2]), np.sin(s[i, 2])
                u = cos * vx + sin * vy
                v = cos * vy - sin * vx
                fu, fv, torque = tyre_forces(
                    k,
                    step * dt,
                    grip,
                    u,
                    v,
                    omega,
                    -k.aero[0] * u,
                    -k.aero[1] * v,
                    -k.aero[2] * omega,
                )
                f[b, 0] = cos * fu - sin * fv
                f[b, 1] = sin * fu + cos * fv
                f[b, 2] = torque
            if moving == 0 or step >= max_steps:
                end[c] = step
                break
            for b in range(per):
                i = first + b
                s[i, 0] = s[i, 0] + s[i, 3] * dt
                s[i, 1] = s[i, 1] + s[i, 4] * dt
                s[i, 2] = s[i, 2] + s[i, 5] * dt
                s[i, 3] = s[i, 3] + f[b, 0] * inverse_mass[i] * dt
                s[i, 4] = s[i, 4] + f[b, 1] * inverse_mass[i] * dt
                s[i, 5] = s[i, 5] + f[b, 2] * inverse_inertia[i] * dt
            step += 1
    return s, end
