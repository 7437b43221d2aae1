"""What the simulation starts from: each body's start state and its frozen motion model.

The motion of N bodies is split in two. The *motion model* (:class:`MotionModel`) is
frozen: every per-body constant of the step kernel and the rest test (the chassis fields
of pymrecon.core.kernel and the fields of the tyre model), one record a body, built once
from the vehicles, the scene and the step, and never written. The *state* is what Pymunk
integrates and the kernel reads each step, x, y, angle, vx, vy, omega a body; it starts
as the :class:`BodyStart` of each body.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pymrecon.core import kernel, tyres, zones
from pymrecon.core.tyre_models import TyreModel
from pymrecon.core.tyre_models.locked import LOCKED
from pymrecon.core.tyre_models.wheels import WHEELS
from pymrecon.model.scenario import Scene
from pymrecon.model.vehicle import Vehicle
from pymrecon.model.wheels import Wheels

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class BodyStart:
    """A vehicle's state where its motion begins (global frame, SI): just after the impact
    for the vehicles of the crash, its own for any other (velocity zero: parked)."""

    vehicle: Vehicle
    position_m: Vec
    heading_rad: float
    velocity_mps: Vec
    yaw_rate_radps: float
    #: the states of its wheels (None: four locked wheels, the paper's)
    wheels: Wheels | None = None
    #: its outline after the crush (local, counter-clockwise, convex; None: its rectangle)
    outline_m: tuple[tuple[float, float], ...] | None = None


@dataclass(frozen=True)
class _Body:
    """What a tyre model reads of a body: its vehicle's and its wheels'."""

    vehicle: Vehicle
    wheels: Wheels | None

    @property
    def mass_kg(self) -> float:
        return self.vehicle.mass_kg

    @property
    def yaw_inertia_kgm2(self) -> float:
        return self.vehicle.yaw_inertia_kgm2

    def wheels_local(self) -> Vec:
        return self.vehicle.wheels_local()


def tyre_model_of(starts: Sequence[BodyStart]) -> TyreModel:
    """The tyre model of a space of these bodies: the wheels' (pymrecon.core.tyre_models.
    wheels) when any body has wheel states, else the paper's locked wheels (one space, one
    record layout). The choice is the whole space's: a body without wheel states in a space
    with others that have them slides on the wheels' model's locked wheels, the same motion
    to rounding (1e-9 m; the forward model never mixes the two in one call)."""
    return WHEELS if any(s.wheels is not None for s in starts) else LOCKED


def zone_arrays(scene: Scene) -> tuple[NDArray[Any], ...]:
    """The kernel's friction-zone arrays of a scene (pymrecon.core.zones.pack)."""
    return zones.pack([z.polygon_m for z in scene.zones], [z.mu for z in scene.zones])


@dataclass(frozen=True)
class MotionModel:
    """The frozen per-body constants of N bodies: ``constants`` (N,) records of
    :func:`pymrecon.core.kernel.constants_dtype` of ``tyre_model`` (read-only), for steps of
    ``dt_s`` seconds. Fields by name: ``model.constants["aero"]`` (N, 3), and so on."""

    tyre_model: TyreModel
    dt_s: float
    constants: NDArray[Any]

    @classmethod
    def of(
        cls,
        starts: Sequence[BodyStart],
        scene: Scene | Sequence[Scene],
        dt: float,
        tyre_model: TyreModel | None = None,
    ) -> MotionModel:
        """The motion model of these bodies on this road (or each on its own: one scene a
        start, a candidate's friction say) with steps of ``dt`` s, with ``tyre_model``
        (default :func:`tyre_model_of` the starts). Equal (vehicle, wheels, scene) sets
        share one record of constants, so a population builds few. On a road with friction
        zones the rest thresholds are those of its least friction."""
        tyre_model = tyre_model_of(starts) if tyre_model is None else tyre_model
        scenes = [scene] * len(starts) if isinstance(scene, Scene) else list(scene)
        if len(scenes) != len(starts):
            raise ValueError(f"{len(scenes)} scenes for {len(starts)} bodies")
        # a population repeats the same few vehicles on the same few roads: by identity
        # first (cheap), then by value (a vehicle of a candidate's mass is a new object)
        distinct: dict[tuple[Vehicle, Wheels | None, Scene], int] = {}
        seen: dict[tuple[int, int, int], int] = {}
        index = np.empty(len(starts), dtype=np.intp)
        for i, (s, road) in enumerate(zip(starts, scenes, strict=True)):
            ids = (id(s.vehicle), id(s.wheels), id(road))
            j = seen.get(ids)
            if j is None:
                j = distinct.setdefault((s.vehicle, s.wheels, road), len(distinct))
                seen[ids] = j
            index[i] = j
        records = list(distinct)
        dtype = kernel.constants_dtype(tyre_model)
        table = np.zeros(len(records), dtype=dtype)
        todo = []  # the records not made before in this process
        for j, record in enumerate(records):
            row = _RECORDS.get((dtype, dt, record))
            if row is None:
                todo.append(j)
            else:
                table[j] = row
        if todo:
            _fill(table, todo, [records[j] for j in todo], tyre_model, dt)
            if len(_RECORDS) > _MOST_RECORDS:
                _RECORDS.clear()
            for j in todo:
                _RECORDS[(dtype, dt, records[j])] = table[j].copy()
        k = table[index]
        k["aero"] = np.array(
            [aero_of(s, road) for s, road in zip(starts, scenes, strict=True)]
        ).reshape(-1, 3)
        k.flags.writeable = False
        return cls(tyre_model, dt, k)

    def __len__(self) -> int:
        return len(self.constants)


#: Every record of constants made in this process, by (dtype, dt, (vehicle, wheels, road)):
#: a population repeats the same few, and each is a function of its key alone (every
#: field is computed vehicle by vehicle), so a record made again is the same to the bit.
_RECORDS: dict[tuple[Any, ...], Any] = {}
#: The cache is emptied when it grows past this (masses searched make a record a mass).
_MOST_RECORDS = 4096


def _fill(
    table: NDArray[Any],
    rows: Sequence[int],
    records: Sequence[tuple[Vehicle, Wheels | None, Scene]],
    tyre_model: TyreModel,
    dt: float,
) -> None:
    """The records of ``table`` at ``rows``, made from their (vehicle, wheels, road), all
    but the aero terms (each start's own)."""
    by_road: dict[Scene, list[int]] = {}  # the records of each road, in order
    for n, (_, _, road) in enumerate(records):
        by_road.setdefault(road, []).append(n)
    per_vehicle: dict[str, NDArray[Any]] = {}
    for road, those in by_road.items():
        bodies = [_Body(records[n][0], records[n][1]) for n in those]
        values = tyre_model.constants(bodies, road.mu, road.g_mps2, dt)
        values["wheels"] = np.stack([b.wheels_local() for b in bodies])
        values["mu"] = np.full(len(those), road.mu)
        if road.mu_min < road.mu:  # a wheel may stand on less friction
            for name in ("speed_threshold", "yaw_threshold"):
                values[name] = np.asarray(values[name]) * (road.mu_min / road.mu)
        for name, v in values.items():
            if name not in per_vehicle:
                per_vehicle[name] = np.empty((len(records), *np.shape(v)[1:]))
            per_vehicle[name][those] = v
    # as Chipmunk keeps them (cpBodySetMass, cpBodySetMoment): 1 / m, 1 / I
    per_vehicle["inverse_mass"] = np.array([1.0 / v.mass_kg for v, _, _ in records])
    per_vehicle["inverse_inertia"] = np.array([1.0 / v.yaw_inertia_kgm2 for v, _, _ in records])
    per_vehicle["box"] = np.array(
        [
            (
                0.5 * (v.cm_to_front_m - v.cm_to_rear_m),
                0.0,
                0.5 * (v.cm_to_front_m + v.cm_to_rear_m),
                v.half_width_m,
            )
            for v, _, _ in records
        ]
    )
    missing = set(table.dtype.names or ()) - set(per_vehicle) - {"aero"}
    if missing:
        raise ValueError(f"tyre model {tyre_model.name!r} gives no {sorted(missing)}")
    for name, values in per_vehicle.items():
        table[name][list(rows)] = values


def aero_of(start: BodyStart, scene: Scene) -> tuple[float, float, float]:
    """The paper's linear aero damping about the body-frame speeds at the start."""
    v = start.vehicle
    c, s = math.cos(start.heading_rad), math.sin(start.heading_rad)
    u0 = c * start.velocity_mps[0] + s * start.velocity_mps[1]
    v0 = -s * start.velocity_mps[0] + c * start.velocity_mps[1]
    return tyres.aero_coefficients(
        scene.air_density_kgpm3,
        v.drag_cx,
        v.drag_cy,
        v.yaw_moment_cmz,
        v.frontal_area_m2,
        v.wheelbase_m,
        u0,
        v0,
        start.yaw_rate_radps,
    )
