"""Post-impact motion to rest on Pymunk (paper section 2.4).

Each vehicle is a Pymunk polygon body (its outline) with explicit mass and moment. Before
every step the four locked-wheel friction forces and the aerodynamic terms of every body
are computed at once with numpy (pymrecon.core.tyres) and written through ``pymunk.batch``;
Pymunk integrates. The analytic impulse is the crash: the contact of the vehicles that
collided is ignored until they first separate, after which any new contact (a secondary
impact) is resolved by Pymunk's contact solver. Rest is detected here (Pymunk never
sleeps a body under forces). No deap or matplotlib here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import pymunk
import pymunk.batch as batch
from numpy.typing import NDArray

from pymrecon.core import tyres
from pymrecon.scenario import Scene, SimulationSettings
from pymrecon.vehicle import Vehicle

Vec = NDArray[np.float64]

#: Allowed penetration of Pymunk contacts, m (Pymunk's default 0.1 would be 10 cm).
COLLISION_SLOP_M = 1e-4
VEHICLE_COLLISION_TYPE = 1

READ_FIELDS = (
    batch.BodyFields.POSITION
    | batch.BodyFields.ANGLE
    | batch.BodyFields.VELOCITY
    | batch.BodyFields.ANGULAR_VELOCITY
)
WRITE_FIELDS = (
    batch.BodyFields.VELOCITY
    | batch.BodyFields.ANGULAR_VELOCITY
    | batch.BodyFields.FORCE
    | batch.BodyFields.TORQUE
)


def _probe_batch_layout() -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Column orders of pymunk.batch buffers, found by experiment (the module is
    experimental and its order has changed between releases, 7.3 to 7.4).

    Returns ``read``, with raw[:, read] = (x, y, angle, vx, vy, omega), and ``write``, with
    raw[:, write] = (vx, vy, omega, fx, fy, torque).
    """
    space = pymunk.Space()
    body = pymunk.Body(1.0, 1.0)
    body.position = (11.0, 12.0)
    body.angle = 13.0
    body.velocity = (14.0, 15.0)
    body.angular_velocity = 16.0
    space.add(body, pymunk.Circle(body, 1.0))
    buf = batch.Buffer()
    batch.get_space_bodies(space, READ_FIELDS, buf)
    raw = np.frombuffer(buf.float_buf(), dtype=float).tolist()
    read = np.array([raw.index(v) for v in (11.0, 12.0, 13.0, 14.0, 15.0, 16.0)], dtype=np.intp)
    values = np.array([21.0, 22.0, 23.0, 24.0, 25.0, 26.0])
    out = batch.Buffer()
    out.set_float_buf(values)
    batch.set_space_bodies(space, WRITE_FIELDS, out)
    got = [
        body.velocity.x,
        body.velocity.y,
        body.angular_velocity,
        body.force.x,
        body.force.y,
        body.torque,
    ]
    write = np.array([values.tolist().index(v) for v in got], dtype=np.intp)
    return read, write


#: raw_read[:, BATCH_READ] is (x, y, angle, vx, vy, omega); raw_write[:, BATCH_WRITE] is
#: (vx, vy, omega, fx, fy, torque).
BATCH_READ, BATCH_WRITE = _probe_batch_layout()


@dataclass(frozen=True)
class BodyStart:
    """A vehicle's state just after the impact (global frame, SI)."""

    vehicle: Vehicle
    position_m: Vec
    heading_rad: float
    velocity_mps: Vec
    yaw_rate_radps: float


@dataclass(frozen=True)
class Trajectory:
    """Poses recorded at a fixed frame interval, and at the end of the run."""

    time_s: Vec  #: (F,)
    position_m: Vec  #: (F, N, 2) CM positions
    heading_rad: Vec  #: (F, N)


@dataclass(frozen=True)
class MotionResult:
    """Where the vehicles came to rest and how they got there."""

    rest_position_m: Vec  #: (N, 2) CM positions at the end
    rest_heading_rad: Vec  #: (N,)
    stop_time_s: Vec  #: (N,) time each body came to rest (nan: still moving at the limit)
    end_time_s: float
    time_limit_reached: bool
    steps: int
    trajectory: Trajectory
    secondary_contact_times_s: tuple[float, ...]  #: start of each later vehicle contact


class InitialContact:
    """Ignores the crash contact of given body pairs until they first separate.

    Refusing the contact in ``begin`` makes Chipmunk ignore it until the shapes separate,
    with no per-step callback (no pre_solve handler is registered, on purpose).
    """

    def __init__(self, pairs: Sequence[tuple[int, int]], index_of: dict[pymunk.Shape, int]) -> None:
        self.pending = {frozenset(p) for p in pairs}
        self.touched: set[frozenset[int]] = set()
        self.index_of = index_of
        self.secondary_times: list[float] = []
        self.time = 0.0

    def _key(self, arbiter: pymunk.Arbiter) -> frozenset[int]:
        a, b = arbiter.shapes
        return frozenset((self.index_of[a], self.index_of[b]))

    def begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        key = self._key(arbiter)
        if key in self.pending:
            arbiter.process_collision = False
            self.touched.add(key)
        else:
            self.secondary_times.append(self.time)

    def separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        if not arbiter.is_removal:  # also called when the space is freed
            self.pending.discard(self._key(arbiter))

    def attach(self, space: pymunk.Space) -> None:
        """Handle vehicle-vehicle contacts of ``space`` (begin and separate only)."""
        space.on_collision(
            VEHICLE_COLLISION_TYPE,
            VEHICLE_COLLISION_TYPE,
            begin=self.begin,
            separate=self.separate,
        )

    def after_first_step(self) -> None:
        """Pairs that did not touch in the first step are free from the start."""
        self.pending &= self.touched


def new_space() -> pymunk.Space:
    """A space for vehicles in plan view: no gravity, a contact slop of 0.1 mm."""
    space = pymunk.Space()
    space.collision_slop = COLLISION_SLOP_M
    space.gravity = (0.0, 0.0)
    return space


def add_vehicle(
    space: pymunk.Space,
    start: BodyStart,
    offset: tuple[float, float],
    restitution: float,
    friction: float,
) -> tuple[pymunk.Body, pymunk.Shape]:
    """A vehicle's polygon body (explicit mass and moment, a massless shape) at its start
    state, placed ``offset`` metres away."""
    vehicle = start.vehicle
    body = pymunk.Body(vehicle.mass_kg, vehicle.yaw_inertia_kgm2)
    body.position = (
        float(start.position_m[0] + offset[0]),
        float(start.position_m[1] + offset[1]),
    )
    body.angle = float(start.heading_rad)
    body.velocity = (float(start.velocity_mps[0]), float(start.velocity_mps[1]))
    body.angular_velocity = float(start.yaw_rate_radps)
    shape = pymunk.Poly(body, [tuple(p) for p in vehicle.outline_local().tolist()])
    shape.elasticity = float(restitution)
    shape.friction = float(friction)
    shape.collision_type = VEHICLE_COLLISION_TYPE
    space.add(body, shape)
    return body, shape


@dataclass(frozen=True)
class MotionConstants:
    """Per-body constants of the tyre and aero kernel and of the rest test (arrays of N)."""

    wheels: NDArray[np.float64]
    wheel_friction: NDArray[np.float64]
    cap_mass: NDArray[np.float64]
    aero: NDArray[np.float64]
    speed_threshold: NDArray[np.float64]
    yaw_threshold: NDArray[np.float64]

    @classmethod
    def of(cls, starts: Sequence[BodyStart], scene: Scene, dt: float) -> MotionConstants:
        vehicles = [s.vehicle for s in starts]
        mass = np.array([v.mass_kg for v in vehicles])
        wheels = np.stack([v.wheels_local() for v in vehicles])
        return cls(
            wheels=wheels,
            wheel_friction=scene.mu * mass * scene.g_mps2 / 4.0,
            cap_mass=tyres.wheel_cap_mass(mass, [v.yaw_inertia_kgm2 for v in vehicles], wheels),
            aero=np.array([aero_of(s, scene) for s in starts]),
            speed_threshold=np.full(len(starts), scene.mu * scene.g_mps2 * dt),
            yaw_threshold=np.array([yaw_rest_threshold(v, scene, dt) for v in vehicles]),
        )

    def rows(self, order: NDArray[np.intp]) -> MotionConstants:
        """The constants of the bodies ``order``, in that order."""
        return MotionConstants(*(getattr(self, f.name)[order] for f in fields(self)))


def simulate_motion(
    starts: Sequence[BodyStart],
    scene: Scene,
    settings: SimulationSettings,
    *,
    crash_pairs: Sequence[tuple[int, int]] = ((0, 1),),
    contact_restitution: float = 0.1,
    contact_friction: float = 0.3,
) -> MotionResult:
    """Simulate the bodies from their post-impact states until all rest or time runs out."""
    n = len(starts)
    dt = settings.dt_s
    space = new_space()
    index_of: dict[pymunk.Shape, int] = {}
    for i, start in enumerate(starts):
        _, shape = add_vehicle(space, start, (0.0, 0.0), contact_restitution, contact_friction)
        index_of[shape] = i
    contact = InitialContact(crash_pairs, index_of)
    contact.attach(space)
    c = MotionConstants.of(starts, scene, dt)

    read, write = batch.Buffer(), batch.Buffer()
    out = np.zeros((n, 6))
    write.set_float_buf(out)
    stride = max(1, round(1.0 / (settings.frame_rate_hz * dt)))
    max_steps = math.ceil(settings.time_limit_s / dt - 1e-9)
    frames_t: list[float] = []
    frames: list[Vec] = []
    stop_time = np.full(n, np.nan)
    step = 0
    state = np.empty((n, 6))
    while True:
        read.clear()
        batch.get_space_bodies(space, READ_FIELDS, read)
        state[:] = np.frombuffer(read.float_buf(), dtype=float).reshape(n, 6)[:, BATCH_READ]
        rest = tyres.at_rest(state[:, 3:5], state[:, 5], c.speed_threshold, c.yaw_threshold)
        newly = rest & np.isnan(stop_time)
        stop_time[newly] = step * dt
        stop_time[~rest] = np.nan
        if step % stride == 0 or rest.all() or step >= max_steps:
            frames_t.append(step * dt)
            frames.append(state[:, 0:3].copy())
        if rest.all() or step >= max_steps:
            break
        force, torque = tyres.chassis_forces(
            state[:, 2],
            state[:, 3:5],
            state[:, 5],
            c.wheels,
            c.wheel_friction,
            c.cap_mass,
            c.aero,
            dt,
        )
        advance(space, write, out, state, rest, force, torque, contact, step, dt)
        step += 1

    poses = np.stack(frames)
    return MotionResult(
        rest_position_m=state[:, 0:2].copy(),
        rest_heading_rad=state[:, 2].copy(),
        stop_time_s=stop_time,
        end_time_s=step * dt,
        time_limit_reached=not bool(rest.all()),
        steps=step,
        trajectory=Trajectory(
            time_s=np.array(frames_t), position_m=poses[:, :, 0:2], heading_rad=poses[:, :, 2]
        ),
        secondary_contact_times_s=tuple(contact.secondary_times),
    )


def advance(
    space: pymunk.Space,
    write: batch.Buffer,
    out: NDArray[np.float64],
    state: NDArray[np.float64],
    rest: NDArray[np.bool_],
    force: NDArray[np.float64],
    torque: NDArray[np.float64],
    contact: InitialContact,
    step: int,
    dt: float,
) -> None:
    """Write every body's velocities and forces (resting bodies zeroed) and step the space.

    ``out`` is the float array behind ``write``, rows in the space's body order.
    """
    out[:, BATCH_WRITE[0:3]] = state[:, 3:6]
    out[:, BATCH_WRITE[3:5]] = force
    out[:, BATCH_WRITE[5]] = torque
    out[rest] = 0.0
    batch.set_space_bodies(space, WRITE_FIELDS, write)
    contact.time = step * dt
    space.step(dt)
    if step == 0:
        contact.after_first_step()


def yaw_rest_threshold(vehicle: Vehicle, scene: Scene, dt: float) -> float:
    """Yaw rate (rad/s) below which friction would stop the spin within one step."""
    return (
        tyres.spin_deceleration(
            scene.mu, scene.g_mps2, vehicle.wheels_local(), vehicle.radius_of_gyration_m
        )
        * dt
    )


def aero_of(start: BodyStart, scene: Scene) -> tuple[float, float, float]:
    """The paper's linear aero damping about the body-frame speeds just after impact."""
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
