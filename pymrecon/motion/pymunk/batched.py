"""Many post-impact simulations in one Pymunk space (a whole generation at once).

Each candidate's N vehicles are placed on its own cell of a grid far apart, and its shapes
only collide with shapes of the same candidate (collision filters), so candidates never
touch each other; within a candidate any two vehicles may touch, as in
:func:`pymrecon.motion.pymunk.engine.simulate_motion`. Every step computes every tyre
force and every pair's gap in the compiled kernel (pymrecon.core.kernel), which also
integrates the bodies no other is near; the few that may touch another are in the space,
written, stepped and read back as ``pymunk.batch`` does, all in compiled code
(:meth:`pymrecon.motion.pymunk.stepper.Stepper.run`). A vehicle's Pymunk body and shape
are made only when it first comes near another. A candidate whose vehicles are all
at rest leaves the space and the work, at a cost that does not grow with the candidates
left (:meth:`pymrecon.motion.pymunk.stepper.Stepper.remove`).

Results agree with simulate_motion to rounding: positions are computed about the cell's
origin, near 2^20 m, where a double resolves 2^-32 m (rest positions differ by up to some
1e-9 m, two bodies or three). And the contact solver can take a candidate's contacts in
another order, or its two shapes the other way round, depending on the other shapes in
the space (Chipmunk's spatial index): a candidate with a later contact may differ in the
last bits from one grouping of candidates to another (a few 1e-10 m); one without is the
same bit for bit (tests/test_batch.py, tests/test_motion_many.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pymunk
from numpy.typing import NDArray

from pymrecon.core.tracks import Accumulators, TrackResult, TrackSpec
from pymrecon.core.tyre_models import TyreModel
from pymrecon.model.scenario import Scene, SimulationSettings
from pymrecon.motion.pymunk.chipmunk import static_bodies
from pymrecon.motion.pymunk.engine import default_held_pairs
from pymrecon.motion.pymunk.motion_model import BodyStart, MotionModel, zone_arrays
from pymrecon.motion.pymunk.pairs import (
    Made,
    ObstacleContacts,
    VehiclePairs,
    add_obstacles,
    add_vehicle,
    candidate_pairs,
    new_space,
    start_state,
)
from pymrecon.motion.pymunk.stepper import Stepper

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
    """Where one candidate's N vehicles came to rest (in the order of its starts)."""

    rest_position_m: Vec  #: (N, 2)
    rest_heading_rad: Vec  #: (N,)
    end_time_s: float
    time_limit_reached: bool
    #: the path against the marks and poses of simulate_many's ``tracks`` (None: none)
    tracks: TrackResult | None = None


def simulate_many(
    candidates: Sequence[Sequence[BodyStart]],
    scene: Scene | Sequence[Scene],
    settings: SimulationSettings,
    *,
    contact_restitution: Sequence[float],
    contact_friction: Sequence[float],
    held_pairs: Sequence[tuple[int, int]] | None = None,
    tyre_model: TyreModel | None = None,
    tracks: TrackSpec | None = None,
    exact_contacts: bool = False,
) -> list[BatchRest]:
    """Simulate each candidate's vehicles (N each, the same N for all) from their start
    states to rest. ``held_pairs`` (indices within a candidate; default (0, 1) for two
    bodies, else none) are held as in simulate_motion, and so are the contacts (with
    ``exact_contacts`` as there): each
    candidate's ``contact_restitution`` and ``contact_friction`` on its shapes. ``scene``
    is the road of every candidate, or one a candidate (each its own friction, say: still
    one space; the friction zones and obstacles are the first scene's (each candidate has
    its own copy of the obstacles, in its cell), each candidate's own friction
    ``mu`` outside them). A candidate's vehicles are its starts' (each its own mass, say,
    and wheel states: see simulate_motion's ``tyre_model``).

    ``tracks``: the marks and poses every candidate's path is held against
    (pymrecon.core.tracks; ``per`` its vehicles, built for this ``dt``), accumulated in the
    compiled step loop; each BatchRest then has its :class:`TrackResult`. A candidate's
    tracks, like its rest, are independent of the other candidates in the call."""
    k = len(candidates)
    if k == 0:
        return []
    if not isinstance(scene, Scene) and len(scene) != k:
        raise ValueError(f"{len(scene)} scenes for {k} candidates")
    per = len(candidates[0])
    if per < 1 or any(len(c) != per for c in candidates):
        raise ValueError("every candidate needs the same number (at least one) of vehicles")
    held = default_held_pairs(per) if held_pairs is None else tuple(held_pairs)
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
    road = scene if isinstance(scene, Scene) else scene[0]
    starts = [s for candidate in candidates for s in candidate]

    def maker(i: int) -> Callable[[], Made]:
        def make() -> Made:
            c = i // per
            made = add_vehicle(
                space,
                starts[i],
                (offsets[c, 0], offsets[c, 1]),
                contact_restitution[c],
                contact_friction[c],
                exact_contacts,
            )
            bit = 1 << (c % 32)
            made[1].filter = pymunk.ShapeFilter(categories=bit, mask=bit)
            return made

        return make

    bodies = [maker(i) for i in range(len(starts))]
    state = np.array(
        [start_state(s, (offsets[i // per, 0], offsets[i // per, 1])) for i, s in enumerate(starts)]
    )
    obstacles = bool(road.obstacles)
    pair_list, held_flags = candidate_pairs(k, per, held)
    pairs = VehiclePairs(
        space, bodies, pair_list, held_flags, filter_held=per > 2 or obstacles, always=obstacles
    )
    if obstacles:
        for c in range(k):
            add_obstacles(space, road.obstacles, (offsets[c, 0], offsets[c, 1]), 1 << (c % 32))
        ObstacleContacts(space, {}, pairs.clock)
    roads = scene if isinstance(scene, Scene) else [scene[i // per] for i in range(len(starts))]
    constants = MotionModel.of(starts, roads, dt, tyre_model).constants

    rest_pos = np.zeros((len(starts), 2))
    rest_heading = np.zeros(len(starts))
    end_time = np.zeros(k)
    limit_hit = np.zeros(k, dtype=bool)
    max_steps = math.ceil(settings.time_limit_s / dt - 1e-9)
    if tracks is not None and tracks.per != per:
        raise ValueError(f"tracks for {tracks.per} vehicles a candidate, not {per}")
    accumulators = None if tracks is None else Accumulators(tracks, k)

    order = np.arange(len(bodies), dtype=np.intp)
    stepper = Stepper(
        pairs,
        constants,
        state,
        dt,
        order,
        order // per,
        k,
        accumulators,
        offsets,
        zone_arrays(road),
        static_bodies(space),
    )
    read = stepper.read_columns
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
        # all vehicles of these candidates rest: record, remove
        finished = np.flatnonzero(done[cand])
        state = raw[finished][:, read]
        rest_pos[order[finished]] = state[:, 0:2] - offsets[cand[finished]]
        rest_heading[order[finished]] = state[:, 2]
        end_time[done] = step * dt
        stepper.track_rows(finished, raw)  # the final state: the last point of each path
        if len(finished) == len(order):
            break
        stepper.remove(finished)  # the others resume with this step's forces
        resume = True

    results = [None] * k if accumulators is None else accumulators.results()
    return [
        BatchRest(
            rest_position_m=rest_pos[per * c : per * c + per].copy(),
            rest_heading_rad=rest_heading[per * c : per * c + per].copy(),
            end_time_s=float(end_time[c]),
            time_limit_reached=bool(limit_hit[c]),
            tracks=results[c],
        )
        for c in range(k)
    ]
