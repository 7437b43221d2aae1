"""Many post-impact simulations in one Pymunk space (a whole generation at once).

Each candidate's pair of vehicles is placed on its own cell of a grid far apart, and its
shapes only collide with shapes of the same candidate (collision filters), so candidates
never touch each other. Every step reads all bodies as ``pymunk.batch`` does, computes every
wheel force and every pair's gap in the compiled kernel (pymrecon.core.kernel) and writes
the forces back, all in compiled code (:meth:`pymrecon.motion.pymunk.engine.Stepper.run`). A
candidate whose vehicles are both at rest leaves the space and the work, at a cost that
does not grow with the candidates left (:meth:`pymrecon.motion.pymunk.engine.Stepper.remove`).
Results agree with :func:`pymrecon.motion.pymunk.engine.simulate_motion` to rounding, and do not
depend on which other candidates share the space (tests/test_batch.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymunk
from numpy.typing import NDArray

from pymrecon.model.scenario import Scene, SimulationSettings
from pymrecon.motion.pymunk.engine import (
    BATCH_READ,
    BodyStart,
    MotionConstants,
    Stepper,
    VehiclePairs,
    add_vehicle,
    new_space,
    space_order,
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


@dataclass(frozen=True)
class BatchRest:
    """Where one candidate's vehicles came to rest."""

    rest_position_m: Vec  #: (2, 2)
    rest_heading_rad: Vec  #: (2,)
    end_time_s: float
    time_limit_reached: bool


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
        bodies.append((body, shape))
    pairs = VehiclePairs(space, bodies, [(2 * c, 2 * c + 1) for c in range(k)], held=True)
    constants = MotionConstants.of(starts, scene, dt).packed(dt)

    rest_pos = np.zeros((len(starts), 2))
    rest_heading = np.zeros(len(starts))
    end_time = np.zeros(k)
    limit_hit = np.zeros(k, dtype=bool)
    max_steps = math.ceil(settings.time_limit_s / dt - 1e-9)

    order = space_order(space, [body for body, _ in bodies])
    stepper = Stepper(pairs, constants, dt, order, order // 2, k)
    step, resume = 0, False
    while True:
        # until a candidate rests, or the limit
        step, raw, _ = stepper.run(step, max_steps, resume=resume)
        order = stepper.order[: stepper.live]  # the bodies left, in the space's order
        cand = stepper.candidate[: stepper.live]
        moving = stepper.moving  # -1: candidate gone, 0: at rest, else still moving
        if step >= max_steps:
            limit_hit[moving > 0] = True
            done = moving >= 0
        else:
            done = moving == 0
        # both vehicles of these candidates rest: record, remove
        finished = np.flatnonzero(done[cand])
        state = raw[finished][:, BATCH_READ]
        rest_pos[order[finished]] = state[:, 0:2] - offsets[cand[finished]]
        rest_heading[order[finished]] = state[:, 2]
        end_time[done] = step * dt
        if len(finished) == len(order):
            break
        stepper.remove(finished)  # the others resume with this step's forces
        resume = True

    return [
        BatchRest(
            rest_position_m=rest_pos[2 * c : 2 * c + 2].copy(),
            rest_heading_rad=rest_heading[2 * c : 2 * c + 2].copy(),
            end_time_s=float(end_time[c]),
            time_limit_reached=bool(limit_hit[c]),
        )
        for c in range(k)
    ]
