"""Post-impact motion to rest on Pymunk (paper section 2.4): one candidate, N bodies.

Each vehicle is a Pymunk polygon body (its outline) with explicit mass and moment. Before
every step the tyre forces (pymrecon.core.tyre_models; the paper's four locked wheels by
default) and the aerodynamic terms of every body are computed in one call of the compiled
kernel (pymrecon.core.kernel, held to the numpy reference pymrecon.core.tyres) and written
through ``pymunk.batch``; Pymunk integrates. The analytic impulse is the crash: the
contact of a held pair (the vehicles that collided) is ignored until their outlines first
part; any other contact of any two bodies (a secondary impact, a parked car struck) is
resolved by Pymunk's contact solver, and reported. Rest is detected here (Pymunk never
sleeps a body under forces). No deap or matplotlib here.

The parts, for a newcomer: :mod:`~pymrecon.motion.pymunk.motion_model` (the start states
and the frozen per-body constants), :mod:`~pymrecon.motion.pymunk.pairs` (bodies, shapes
and the pairs that may touch), :mod:`~pymrecon.motion.pymunk.stepper` (a step of a space),
:mod:`~pymrecon.motion.pymunk.chipmunk` (Pymunk's buffers and the probed fast paths),
this module (one candidate) and :mod:`~pymrecon.motion.pymunk.batched` (many at once).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pymrecon.core.tracks import Accumulators, TrackResult, TrackSpec
from pymrecon.core.tyre_models import TyreModel
from pymrecon.model.scenario import Scene, SimulationSettings
from pymrecon.motion.pymunk.chipmunk import (
    READ_BUFFERS,
    WRITE_BUFFERS,
    DirectChipmunk,
    space_order,
    static_bodies,
)
from pymrecon.motion.pymunk.motion_model import BodyStart, MotionModel, aero_of, zone_arrays
from pymrecon.motion.pymunk.pairs import (
    COLLISION_SLOP_M,
    RELEASE_GAP_M,
    VEHICLE_COLLISION_TYPE,
    ObstacleContacts,
    ObstacleImpact,
    SecondaryImpact,
    VehiclePairs,
    add_obstacles,
    add_vehicle,
    candidate_pairs,
    new_space,
    start_state,
)
from pymrecon.motion.pymunk.stepper import Stepper

__all__ = [
    "COLLISION_SLOP_M",
    "READ_BUFFERS",
    "RELEASE_GAP_M",
    "VEHICLE_COLLISION_TYPE",
    "WRITE_BUFFERS",
    "BodyStart",
    "DirectChipmunk",
    "MotionModel",
    "MotionResult",
    "ObstacleImpact",
    "SecondaryImpact",
    "Stepper",
    "Trajectory",
    "VehiclePairs",
    "add_vehicle",
    "aero_of",
    "default_held_pairs",
    "new_space",
    "simulate_motion",
    "space_order",
]

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class Trajectory:
    """Poses recorded at a fixed frame interval, and at the end of the run."""

    time_s: Vec  #: (F,)
    position_m: Vec  #: (F, N, 2) CM positions
    heading_rad: Vec  #: (F, N)


@dataclass(frozen=True)
class MotionResult:
    """Where the vehicles came to rest and how they got there (bodies in the order of the
    starts)."""

    rest_position_m: Vec  #: (N, 2) CM positions at the end
    rest_heading_rad: Vec  #: (N,)
    stop_time_s: Vec  #: (N,) time each body came to rest (nan: still moving at the limit)
    end_time_s: float
    time_limit_reached: bool
    steps: int
    trajectory: Trajectory
    secondary_contact_times_s: tuple[float, ...]  #: start of each later vehicle contact
    #: each contact Pymunk resolved, by its start: the bodies and the impulse
    secondary_impacts: tuple[SecondaryImpact, ...] = field(default=())
    #: Held (crash) pairs that never parted: their contact was ignored to the end, so they
    #: either came to rest engaged or passed through each other (worth a warning).
    never_parted: tuple[tuple[int, int], ...] = field(default=())
    #: the path against the marks and poses of simulate_motion's ``tracks`` (None: none)
    tracks: TrackResult | None = None
    #: each contact of a vehicle with a fixed obstacle of the scene, by its start
    obstacle_impacts: tuple[ObstacleImpact, ...] = field(default=())


def default_held_pairs(bodies: int) -> tuple[tuple[int, int], ...]:
    """The held pairs when none are given: the crash pair (0, 1) of two bodies, else none."""
    return ((0, 1),) if bodies == 2 else ()


def simulate_motion(
    starts: Sequence[BodyStart],
    scene: Scene | Sequence[Scene],
    settings: SimulationSettings,
    *,
    held_pairs: Sequence[tuple[int, int]] | None = None,
    hold_crash_contact: bool = True,
    contact_restitution: float = 0.1,
    contact_friction: float = 0.3,
    tyre_model: TyreModel | None = None,
    tracks: TrackSpec | None = None,
    exact_contacts: bool = False,
) -> MotionResult:
    """Simulate N >= 1 vehicles from their start states until all rest or time runs out.

    Any two bodies may touch, their contact of restitution ``contact_restitution`` and
    friction ``contact_friction`` with ``exact_contacts`` (else, Chipmunk's product of the
    two shapes', their squares: see pymrecon.motion.pymunk.pairs.add_vehicle).
    ``held_pairs`` (indices into ``starts``; default
    :func:`default_held_pairs`: (0, 1) for two bodies) are crash pairs: their initial
    contact is the crash (already applied) and ignored until they part; they must not share
    a body. ``hold_crash_contact=False`` holds none: Pymunk resolves every contact. A body
    that starts with zero velocity stays where it is until something strikes it. Every
    contact Pymunk resolves is reported (``secondary_impacts``; recording it changes
    nothing of the motion). ``scene`` is the road of every body (or one a start: see
    :meth:`MotionModel.of`); each body's mass and yaw inertia are its start's vehicle's.
    ``tyre_model``: the wheels' (default: the locked wheels, or the wheel states of the
    starts where any has them, pymrecon.motion.pymunk.motion_model.tyre_model_of). The
    friction zones and obstacles are those of ``scene`` (of the first, where each start
    has its own); every contact with an obstacle is reported (``obstacle_impacts``).
    ``tracks`` (pymrecon.core.tracks; built for N vehicles and this ``dt``): the marks and
    poses the path is held against, tracked as :func:`~pymrecon.motion.pymunk.batched.simulate_many`
    does (the result's :attr:`MotionResult.tracks`).
    """
    n = len(starts)
    if n < 1:
        raise ValueError("simulate_motion needs at least one vehicle")
    held = default_held_pairs(n) if held_pairs is None else tuple(held_pairs)
    if not hold_crash_contact:
        held = ()
    dt = settings.dt_s
    space = new_space()
    bodies = [
        add_vehicle(space, start, (0.0, 0.0), contact_restitution, contact_friction, exact_contacts)
        for start in starts
    ]
    road = scene if isinstance(scene, Scene) else scene[0]
    obstacles = bool(road.obstacles)
    pair_list, held_flags = candidate_pairs(1, n, held)
    pairs = VehiclePairs(
        space,
        bodies,
        pair_list,
        held_flags,
        filter_held=n > 2 or obstacles,
        report=True,
        always=obstacles,
    )
    if obstacles:
        add_obstacles(space, road.obstacles, (0.0, 0.0))
    contacts = ObstacleContacts(
        space, {shape: i for i, (_, shape) in enumerate(bodies)}, pairs.clock, report=True
    )
    model = MotionModel.of(starts, scene, dt, tyre_model)
    if tracks is not None and tracks.per != n:
        raise ValueError(f"tracks for {tracks.per} vehicles, not {n}")
    accumulators = None if tracks is None else Accumulators(tracks, 1)
    stepper = Stepper(
        pairs,
        model.constants,
        np.array([start_state(s, (0.0, 0.0)) for s in starts]),
        dt,
        tracks=accumulators,
        zone_arrays=zone_arrays(road),
        extra=static_bodies(space),
    )
    read = stepper.read_columns
    stride = max(1, round(1.0 / (settings.frame_rate_hz * dt)))
    max_steps = math.ceil(settings.time_limit_s / dt - 1e-9)
    frames_t: list[float] = []
    frames: list[Vec] = []
    stop_time = np.full(n, np.nan)
    step = 0
    while True:
        raw = stepper.state()  # bodies in the order added: the order of ``starts``
        state = raw[:, read]
        stepper.track(raw, step)
        all_rest = stepper.forces(raw, step) == 1
        rest = stepper.rest
        newly = rest & np.isnan(stop_time)
        stop_time[newly] = step * dt
        stop_time[~rest] = np.nan
        if step % stride == 0 or all_rest or step >= max_steps:
            frames_t.append(step * dt)
            frames.append(state[:, 0:3].copy())
        if all_rest or step >= max_steps:
            stepper.track_rows(np.arange(n), raw)  # the final state ends every path
            break
        stepper.advance(step)
        step += 1

    poses = np.stack(frames)
    return MotionResult(
        rest_position_m=state[:, 0:2].copy(),
        rest_heading_rad=state[:, 2].copy(),
        stop_time_s=stop_time,
        end_time_s=step * dt,
        time_limit_reached=not all_rest,
        steps=step,
        trajectory=Trajectory(
            time_s=np.array(frames_t), position_m=poses[:, :, 0:2], heading_rad=poses[:, :, 2]
        ),
        secondary_contact_times_s=tuple(pairs.secondary_times),
        secondary_impacts=pairs.finish(),
        never_parted=tuple(
            (int(a), int(b)) for (a, b), h in zip(pairs.pair_bodies, pairs.held, strict=True) if h
        ),
        tracks=None if accumulators is None else accumulators.results()[0],
        obstacle_impacts=contacts.finish(),
    )
