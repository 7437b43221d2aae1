"""Many post-impact simulations in one Pymunk space (a whole generation at once).

Each candidate's pair of vehicles is placed on its own cell of a grid far apart, and its
shapes only collide with shapes of the same candidate (collision filters, and a contact
callback that refuses any other pair), so candidates never touch each other. Every step
reads all bodies with ``pymunk.batch``, computes all wheel forces with one numpy call
(pymrecon.core.tyres) and writes them back. A candidate whose vehicles are both at rest
leaves the space and the work. Results agree with :func:`pymrecon.simulation.simulate_motion`
to rounding, and do not depend on which other candidates share the space
(tests/test_batch.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as batch
from numpy.typing import NDArray

from pymrecon.core import tyres
from pymrecon.scenario import Scene, SimulationSettings
from pymrecon.simulation import (
    BATCH_READ,
    READ_FIELDS,
    BodyStart,
    InitialContact,
    MotionConstants,
    add_vehicle,
    advance,
    new_space,
)

Vec = NDArray[np.float64]

#: Distance between the cells of neighbouring candidates, m.
CELL_SPACING_M = 2000.0
#: Where the grid of cells starts, m. Every cell origin is a whole number of metres inside
#: [2^20, 2^21), one binade of doubles: there (origin + x) rounds exactly like
#: origin + round(x), so a candidate's motion relative to its cell is bit for bit the same
#: on every cell, and the results do not depend on how candidates are grouped into spaces.
GRID_ORIGIN_M = 2.0**20
_CELLS_PER_ROW = int((2.0**20 - 2 * CELL_SPACING_M) // CELL_SPACING_M)

_READ = READ_FIELDS | batch.BodyFields.BODY_ID


@dataclass(frozen=True)
class BatchRest:
    """Where one candidate's vehicles came to rest."""

    rest_position_m: Vec  #: (2, 2)
    rest_heading_rad: Vec  #: (2,)
    end_time_s: float
    time_limit_reached: bool


class _CandidateContact(InitialContact):
    """Crash contacts ignored until first separation; contacts across candidates refused."""

    def begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        a, b = (self.index_of[s] for s in arbiter.shapes)
        if a // 2 != b // 2:
            arbiter.process_collision = False
            return
        super().begin(arbiter, space, data)


def simulate_many(
    candidates: Sequence[tuple[BodyStart, BodyStart]],
    scene: Scene,
    settings: SimulationSettings,
    *,
    contact_restitution: Sequence[float],
    contact_friction: Sequence[float],
) -> list[BatchRest]:
    """Simulate each candidate's two vehicles from their post-impact states to rest."""
    k = len(candidates)
    if k == 0:
        return []
    dt = settings.dt_s
    if k > _CELLS_PER_ROW**2:
        raise ValueError(f"at most {_CELLS_PER_ROW**2} candidates fit one space")
    cols = min(math.ceil(math.sqrt(k)), _CELLS_PER_ROW)
    offsets = (
        GRID_ORIGIN_M
        + CELL_SPACING_M
        + np.array([[(c % cols) * CELL_SPACING_M, (c // cols) * CELL_SPACING_M] for c in range(k)])
    )
    space = new_space()
    index_of: dict[pymunk.Shape, int] = {}
    bodies: list[tuple[pymunk.Body, pymunk.Shape]] = []
    starts = [s for pair in candidates for s in pair]
    for i, start in enumerate(starts):
        c = i // 2
        body, shape = add_vehicle(
            space,
            start,
            (offsets[c, 0], offsets[c, 1]),
            contact_restitution[c],
            contact_friction[c],
        )
        bit = 1 << (c % 32)
        shape.filter = pymunk.ShapeFilter(categories=bit, mask=bit)
        index_of[shape] = i
        bodies.append((body, shape))
    contact = _CandidateContact([(2 * c, 2 * c + 1) for c in range(k)], index_of)
    contact.attach(space)
    constants = MotionConstants.of(starts, scene, dt)

    id_to_index = {body.id: i for i, (body, _) in enumerate(bodies)}
    rest_pos = np.zeros((len(starts), 2))
    rest_heading = np.zeros(len(starts))
    end_time = np.zeros(k)
    limit_hit = np.zeros(k, dtype=bool)
    max_steps = math.ceil(settings.time_limit_s / dt - 1e-9)

    read, write = batch.Buffer(), batch.Buffer()
    reorder = True
    step = 0
    while True:
        read.clear()
        batch.get_space_bodies(space, _READ, read)
        if reorder:  # first step, or bodies left: Chipmunk reorders its body array
            ids = np.frombuffer(read.int_buf(), dtype=np.uintp)
            order = np.array([id_to_index[int(b)] for b in ids], dtype=np.intp)
            n = len(order)
            cand = order // 2
            present = np.zeros(k, dtype=bool)
            present[cand] = True
            rows = constants.rows(order)
            out = np.zeros((n, 6))
            write.set_float_buf(out)
            reorder = False
        state = np.frombuffer(read.float_buf(), dtype=float).reshape(n, 6)[:, BATCH_READ]
        rest = tyres.at_rest(state[:, 3:5], state[:, 5], rows.speed_threshold, rows.yaw_threshold)
        if step >= max_steps or rest.any():
            moving = np.zeros(k, dtype=bool)
            moving[cand[~rest]] = True
            if step >= max_steps:
                limit_hit[present & moving] = True
                done = present
            else:
                done = present & ~moving
            if done.any():  # both vehicles of these candidates rest: record, remove
                finished = np.flatnonzero(done[cand])
                rest_pos[order[finished]] = state[finished, 0:2] - offsets[cand[finished]]
                rest_heading[order[finished]] = state[finished, 2]
                end_time[done] = step * dt
                for r in finished:
                    space.remove(*bodies[order[r]])
                if len(finished) == n:
                    break
                reorder = True
                continue  # read the remaining bodies again, in their new order
        force, torque = tyres.chassis_forces(
            state[:, 2],
            state[:, 3:5],
            state[:, 5],
            rows.wheels,
            rows.wheel_friction,
            rows.cap_mass,
            rows.aero,
            dt,
        )
        advance(space, write, out, state, rest, force, torque, contact, step, dt)
        step += 1

    return [
        BatchRest(
            rest_position_m=rest_pos[2 * c : 2 * c + 2].copy(),
            rest_heading_rad=rest_heading[2 * c : 2 * c + 2].copy(),
            end_time_s=float(end_time[c]),
            time_limit_reached=bool(limit_hit[c]),
        )
        for c in range(k)
    ]
