"""Post-impact motion to rest on Pymunk (paper section 2.4).

Each vehicle is a Pymunk polygon body (its outline) with explicit mass and moment. Before
every step the four locked-wheel friction forces and the aerodynamic terms of every body
are computed in one call of the compiled kernel (pymrecon.core.kernel, held to the numpy
reference pymrecon.core.tyres) and written through ``pymunk.batch``; Pymunk integrates.
The analytic impulse is the crash: the contact of the vehicles that collided is ignored
until their outlines first part, after which any new contact (a secondary impact) is
resolved by Pymunk's contact solver. Rest is detected here (Pymunk never sleeps a body
under forces). No deap or matplotlib here.
"""

from __future__ import annotations

import ctypes
import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import pymunk
import pymunk.batch as batch
from numpy.typing import NDArray

from pymrecon.core import kernel, tyres
from pymrecon.model.scenario import Scene, SimulationSettings
from pymrecon.model.vehicle import Vehicle

Vec = NDArray[np.float64]

#: Allowed penetration of Pymunk contacts, m (Pymunk's default 0.1 would be 10 cm).
COLLISION_SLOP_M = 1e-4
#: Gap (m) between the outlines of a crash pair at which its contact goes to Pymunk.
RELEASE_GAP_M = 1e-6
#: A pair's shapes join Pymunk's collision detection below this gap between the outlines
#: (m, plus MAX_APPROACH_MPS x dt) and leave it above twice that.
NEAR_GAP_M = 0.25
#: Closing speed of two outlines that the near gap covers within one step, m/s.
MAX_APPROACH_MPS = 150.0
VEHICLE_COLLISION_TYPE = 1

READ_FIELDS = (
    batch.BodyFields.POSITION
    | batch.BodyFields.ANGLE
    | batch.BodyFields.VELOCITY
    | batch.BodyFields.ANGULAR_VELOCITY
)
WRITE_FIELDS = batch.BodyFields.FORCE | batch.BodyFields.TORQUE


class _Spares:
    """``pymunk.batch.Buffer`` objects for reuse: a Buffer never frees its C arrays, so a
    process makes only as many as it ever uses at once and passes them on (a read buffer's
    arrays stay as large as the most bodies it has read). Two kinds, never mixed: buffers
    Chipmunk fills (read), whose arrays Chipmunk grows, and buffers whose float array is
    set to a numpy array (write), which Chipmunk must never grow."""

    def __init__(self) -> None:
        self._free: list[batch.Buffer] = []

    def take(self) -> batch.Buffer:
        try:
            buffer = self._free.pop()
        except IndexError:  # none free (list.pop and append are atomic: threads are safe)
            buffer = batch.Buffer()
        buffer.clear()
        return buffer

    def give(self, buffer: batch.Buffer) -> None:
        self._free.append(buffer)

    def lend(self, owner: object) -> batch.Buffer:
        """A buffer that comes back when ``owner`` is collected."""
        buffer = self.take()
        weakref.finalize(owner, self.give, buffer)
        return buffer


#: Spare buffers that Chipmunk reads into (bodies' states, body ids).
READ_BUFFERS = _Spares()
#: Spare buffers holding forces to write (their float array set to a numpy array).
WRITE_BUFFERS = _Spares()


def _probe_batch_layout() -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Column orders of pymunk.batch buffers, found by experiment (the module is
    experimental and its order has changed between releases, 7.3 to 7.4).

    Returns ``read``, with raw[:, read] = (x, y, angle, vx, vy, omega), and ``write``, with
    raw[:, write] = (fx, fy, torque).
    """
    space = pymunk.Space()
    body = pymunk.Body(1.0, 1.0)
    body.position = (11.0, 12.0)
    body.angle = 13.0
    body.velocity = (14.0, 15.0)
    body.angular_velocity = 16.0
    space.add(body, pymunk.Circle(body, 1.0))
    buf = READ_BUFFERS.take()
    batch.get_space_bodies(space, READ_FIELDS, buf)
    raw = np.frombuffer(buf.float_buf(), dtype=float).tolist()
    READ_BUFFERS.give(buf)
    read = np.array([raw.index(v) for v in (11.0, 12.0, 13.0, 14.0, 15.0, 16.0)], dtype=np.intp)
    values = np.array([21.0, 22.0, 23.0])
    out = WRITE_BUFFERS.take()
    out.set_float_buf(values)
    batch.set_space_bodies(space, WRITE_FIELDS, out)
    WRITE_BUFFERS.give(out)
    got = [body.force.x, body.force.y, body.torque]
    write = np.array([values.tolist().index(v) for v in got], dtype=np.intp)
    return read, write


#: raw_read[:, BATCH_READ] is (x, y, angle, vx, vy, omega); raw_write[:, BATCH_WRITE] is
#: (fx, fy, torque).
BATCH_READ, BATCH_WRITE = _probe_batch_layout()


class DirectChipmunk:
    """The Chipmunk calls that ``pymunk.batch`` and ``Space.step`` make each step, with
    their arguments built once: about 8 us less Python per step. A step through it skips
    only what this module never needs (adding or removing inside a step, post-step
    callbacks, the mass check of bodies just added). It uses Pymunk internals, so
    :func:`_probe_direct` checks it against the public calls at import and
    :data:`DIRECT` falls back to them if anything differs.
    """

    def __init__(self, space: pymunk.Space, read: batch.Buffer, write: batch.Buffer) -> None:
        from pymunk._chipmunk_cffi import ffi, lib

        self._ffi, self._lib, self._space = ffi, lib, space._space
        self._read_arr, self._write_arr = read._float_arr, write._float_arr
        self._write_num = write._float_arr.num
        self._get_data = self._batched(ffi, READ_FIELDS, read)
        self._set_data = self._batched(ffi, WRITE_FIELDS, write)
        self._get_fn = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
        self._set_fn = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")
        self._view: NDArray[np.float64] | None = None
        self._view_of: object = None
        self.loop: tuple[object, ...] | None = None  #: the arguments of kernel.run_steps
        if COMPILED_LOOP:
            self.loop = self._loop_arguments(ffi, lib, read, write)

    def _loop_arguments(
        self, ffi: Any, lib: Any, read: batch.Buffer, write: batch.Buffer
    ) -> tuple[object, ...]:
        def address(pointer: object) -> int:
            return int(ffi.cast("uintptr_t", pointer))

        def header(array: object) -> NDArray[np.int32]:  # pmFloatArray's int num, max
            return np.frombuffer(ffi.buffer(array, 8), dtype=np.int32)

        read_address = np.frombuffer(
            ffi.buffer(read._float_arr, 16), dtype=np.uint64, offset=8, count=1
        )
        each_body, space_step = _chipmunk_pointers()
        return (
            each_body,
            space_step,
            address(self._space),
            address(self._get_fn),
            address(self._get_data),
            address(self._set_fn),
            address(self._set_data),
            header(read._float_arr),
            read_address,
            header(write._float_arr),
        )

    def loop_address(self) -> int:
        """Where the data of the current read view is (the ``address`` of run_steps)."""
        return int(self._ffi.cast("uintptr_t", self._view_of))

    @staticmethod
    def _batched(ffi: object, fields: batch.BodyFields, buffer: batch.Buffer) -> object:
        data = ffi.new("pmBatchedData *")  # type: ignore[attr-defined]
        data.fields = fields.value
        data.floatArray = buffer._float_arr
        data.intArray = buffer._int_arr
        return data

    def read(self) -> NDArray[np.float64]:
        """(N, 6) raw state of every body (a view, valid until the next read)."""
        arr = self._read_arr
        arr.num = 0
        self._lib.cpSpaceEachBody(self._space, self._get_fn, self._get_data)
        if self._view is None or arr.arr != self._view_of or self._view.size != arr.num:
            size = self._ffi.sizeof("cpFloat") * arr.num
            self._view = np.frombuffer(self._ffi.buffer(arr.arr, size), dtype=float)
            self._view = self._view.reshape(-1, 6)
            self._view_of = arr.arr
        return self._view

    def keep(self, bodies: int) -> NDArray[np.float64]:
        """The last read's view, cut to its first ``bodies`` rows: bodies left the space
        since, and the next read fills that much of the same memory."""
        assert self._view is not None
        self._view = self._view[:bodies]
        return self._view

    def write(self) -> None:
        """Apply the write buffer (force and torque) to every body."""
        self._write_arr.num = 0
        self._lib.cpSpaceEachBody(self._space, self._set_fn, self._set_data)
        self._write_arr.num = self._write_num

    def step(self, dt: float) -> None:
        self._lib.cpSpaceStep(self._space, dt)


@cache
def _chipmunk_pointers() -> tuple[object, object]:
    """ctypes pointers to cpSpaceEachBody and cpSpaceStep, for the compiled step loop."""
    from pymunk._chipmunk_cffi import ffi, lib

    def pointer(name: str, prototype: Any) -> object:
        return prototype(int(ffi.cast("uintptr_t", ffi.addressof(lib, name))))

    void_p = ctypes.c_void_p
    return (
        pointer("cpSpaceEachBody", ctypes.CFUNCTYPE(None, void_p, void_p, void_p)),
        pointer("cpSpaceStep", ctypes.CFUNCTYPE(None, void_p, ctypes.c_double)),
    )


def _probe_layout() -> bool:
    """Whether pymunk's float arrays are laid out as the compiled loop reads them."""
    try:
        from pymunk._chipmunk_cffi import ffi

        return (
            ffi.offsetof("pmFloatArray", "num") == 0
            and ffi.offsetof("pmFloatArray", "max") == 4
            and ffi.offsetof("pmFloatArray", "arr") == 8
            and ffi.sizeof("cpFloat") == 8
            and ffi.sizeof("uintptr_t") == 8
        )
    except Exception:  # any change of Pymunk's internals: no compiled loop
        return False


#: Whether steppers run their steps in the compiled loop (kernel.run_steps), which reads
#: pymunk's buffers itself (tests hold it bit for bit to the Python loop).
COMPILED_LOOP = _probe_layout()


def _probe_direct() -> bool:
    """Whether :class:`DirectChipmunk` reads, writes and steps exactly like the public calls
    on this Pymunk (two colliding bodies, a few steps each way)."""

    def run(direct: bool) -> list[float]:
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        for x, vx in ((0.0, 3.0), (2.5, -1.0)):
            body = pymunk.Body(2.0, 3.0)
            body.position, body.velocity, body.angular_velocity = (x, 0.1), (vx, 0.2), 0.5
            space.add(body, pymunk.Poly.create_box(body, (2.0, 1.0)))
        read, write = READ_BUFFERS.take(), WRITE_BUFFERS.take()
        forces = np.array([[1.0, -2.0, 0.5], [-1.5, 0.5, -0.25]])
        write.set_float_buf(forces)
        fast = DirectChipmunk(space, read, write) if direct else None
        out: list[float] = []
        try:
            for _ in range(40):
                if fast is not None:
                    out += fast.read().ravel().tolist()
                    fast.write()
                    fast.step(0.01)
                else:
                    read.clear()
                    batch.get_space_bodies(space, READ_FIELDS, read)
                    out += np.frombuffer(read.float_buf(), dtype=float).tolist()
                    batch.set_space_bodies(space, WRITE_FIELDS, write)
                    space.step(0.01)
        finally:
            READ_BUFFERS.give(read)
            WRITE_BUFFERS.give(write)
        return out

    try:
        return run(True) == run(False)
    except Exception:  # any change of Pymunk's internals: use the public calls
        return False


#: Whether steppers call Chipmunk directly (else through pymunk.batch and Space.step).
DIRECT = _probe_direct()


def space_order(space: pymunk.Space, bodies: Sequence[pymunk.Body]) -> NDArray[np.intp]:
    """The index in ``bodies`` of each body of the space, in the order Chipmunk keeps them
    (that of every batched read and write)."""
    buffer = READ_BUFFERS.take()
    try:
        batch.get_space_bodies(space, batch.BodyFields.BODY_ID, buffer)
        ids = np.frombuffer(buffer.int_buf(), dtype=np.uintp).copy()
    finally:
        READ_BUFFERS.give(buffer)
    body_ids = np.array([body.id for body in bodies], dtype=np.uintp)
    by_id = np.argsort(body_ids)
    return by_id[np.searchsorted(body_ids, ids, sorter=by_id)]


def _probe_removal() -> bool:
    """Whether removing a body from a space puts the space's last body in its place, all
    else in order (Chipmunk's cpArrayDeleteObj), as :meth:`Stepper.remove` assumes."""
    try:
        space = pymunk.Space()
        bodies = [pymunk.Body(1.0, 1.0) for _ in range(9)]
        for i, body in enumerate(bodies):
            space.add(body, *([pymunk.Circle(body, 1.0)] if i % 2 else []))
        expected = list(range(len(bodies)))
        for i in (2, 8, 0, 3, 4, 5):  # from the middle, the last, the first
            space.remove(bodies[i], *bodies[i].shapes)
            r = expected.index(i)
            expected[r] = expected[-1]
            expected.pop()
        return space_order(space, bodies).tolist() == expected
    except Exception:  # any change of Pymunk's internals: lay the rows out again
        return False


#: Whether :meth:`Stepper.remove` follows Chipmunk's body order by itself (else it reads the
#: order of the bodies left and lays out every row again).
REMOVAL_MIRRORED = _probe_removal()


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


class VehiclePairs:
    """The bodies of a space that may touch, in pairs, and their shapes in Pymunk.

    At the instant of impact the anchored outlines overlap (the overlap stands for the
    crush), and the analytic impulse is the crash: Pymunk must not resolve that contact
    again. So a pair's crash contact is *held* until the step kernel finds the outlines
    more than RELEASE_GAP_M apart. Any later contact is Pymunk's: the pair's shapes are in
    the collision detection while the outlines are *near* (the kernel's gap test, which
    never exceeds the true distance), so Pymunk sees every contact it would see with the
    shapes always present, and pays for none of the others. The time each later contact
    begins is recorded.
    """

    def __init__(
        self,
        space: pymunk.Space,
        bodies: Sequence[tuple[pymunk.Body, pymunk.Shape]],
        pairs: Sequence[tuple[int, int]],
        held: bool,
    ) -> None:
        self.space = space
        self.bodies = list(bodies)
        self.partner = np.full(len(self.bodies), -1, dtype=np.intp)
        for a, b in pairs:
            self.partner[a], self.partner[b] = b, a
        self.held = (self.partner >= 0) & held  #: crash contact still ignored
        self.near = np.zeros(len(self.bodies), dtype=bool)  #: shape in collision detection
        self.secondary_times: list[float] = []
        self.clock = np.zeros(1)  #: the time of the step being taken, s
        space.on_collision(VEHICLE_COLLISION_TYPE, VEHICLE_COLLISION_TYPE, begin=self._begin)

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self.secondary_times.append(float(self.clock[0]))

    def update(self, rows: Sequence[int], held: Sequence[bool], near: Sequence[bool]) -> None:
        """New held and near flags of these bodies: shapes join or leave the space."""
        for i, h, n in zip(rows, held, near, strict=True):
            self.held[i] = h
            if n != self.near[i]:
                shape = self.bodies[i][1]
                self.space.add(shape) if n else self.space.remove(shape)
                self.near[i] = n

    def stop(self, rows: Sequence[int]) -> None:
        """Hold these bodies still (they came to rest)."""
        for i in rows:
            body = self.bodies[i][0]
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0

    def remove(self, rows: Sequence[int]) -> None:
        """Take these bodies, and their shapes if present, out of the space."""
        for i in rows:
            body, shape = self.bodies[i]
            self.space.remove(body, shape) if self.near[i] else self.space.remove(body)
            self.near[i] = False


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
    state, placed ``offset`` metres away. The body joins the space; its shape is added
    when it may touch another (:class:`VehiclePairs`)."""
    vehicle = start.vehicle
    body = pymunk.Body(vehicle.mass_kg, vehicle.yaw_inertia_kgm2)
    body.position = (
        float(start.position_m[0] + offset[0]),
        float(start.position_m[1] + offset[1]),
    )
    body.angle = float(start.heading_rad)
    body.velocity = (float(start.velocity_mps[0]), float(start.velocity_mps[1]))
    body.angular_velocity = float(start.yaw_rate_radps)
    shape = pymunk.Poly(body, _outline(vehicle))
    shape.elasticity = float(restitution)
    shape.friction = float(friction)
    shape.collision_type = VEHICLE_COLLISION_TYPE
    space.add(body)
    return body, shape


@cache
def _outline(vehicle: Vehicle) -> list[tuple[float, float]]:
    return [(x, y) for x, y in vehicle.outline_local().tolist()]


@dataclass(frozen=True)
class MotionConstants:
    """Per-body constants of the tyre and aero kernel and of the rest test (arrays of N)."""

    wheels: NDArray[np.float64]
    wheel_friction: NDArray[np.float64]
    cap_mass: NDArray[np.float64]
    aero: NDArray[np.float64]
    speed_threshold: NDArray[np.float64]
    yaw_threshold: NDArray[np.float64]
    outline_box: NDArray[np.float64]  #: (N, 4) outline centre x, y (body axes), half sizes

    @classmethod
    def of(cls, starts: Sequence[BodyStart], scene: Scene, dt: float) -> MotionConstants:
        distinct: dict[int, int] = {}  # a population repeats the same few vehicles
        for s in starts:
            distinct.setdefault(id(s.vehicle), len(distinct))
        vehicles = list({id(s.vehicle): s.vehicle for s in starts}.values())
        index = np.array([distinct[id(s.vehicle)] for s in starts], dtype=np.intp)
        mass = np.array([v.mass_kg for v in vehicles])
        wheels = np.stack([v.wheels_local() for v in vehicles])
        return cls(
            wheels=wheels[index],
            wheel_friction=(scene.mu * mass * scene.g_mps2 / 4.0)[index],
            cap_mass=tyres.wheel_cap_mass(mass, [v.yaw_inertia_kgm2 for v in vehicles], wheels)[
                index
            ],
            aero=np.array([aero_of(s, scene) for s in starts]),
            speed_threshold=np.full(len(starts), scene.mu * scene.g_mps2 * dt),
            yaw_threshold=np.array([yaw_rest_threshold(v, scene, dt) for v in vehicles])[index],
            outline_box=np.array(
                [
                    (
                        0.5 * (v.cm_to_front_m - v.cm_to_rear_m),
                        0.0,
                        0.5 * (v.cm_to_front_m + v.cm_to_rear_m),
                        v.half_width_m,
                    )
                    for v in vehicles
                ]
            )[index],
        )

    def packed(self, dt: float) -> NDArray[np.float64]:
        """The (N, kernel.N_CONSTANTS) constants array of the step kernel."""
        k = np.empty((len(self.wheel_friction), kernel.N_CONSTANTS))
        k[:, kernel.WHEELS] = self.wheels.reshape(-1, 8)
        k[:, kernel.WHEEL_FRICTION] = self.wheel_friction
        k[:, kernel.CAP] = self.cap_mass / dt
        k[:, kernel.AERO] = self.aero
        k[:, kernel.SPEED_THRESHOLD] = self.speed_threshold
        k[:, kernel.YAW_THRESHOLD] = self.yaw_threshold
        k[:, kernel.BOX] = self.outline_box
        return k


class Stepper:
    """Steps the bodies of a space: one ``pymunk.batch`` read of them all, one call of the
    compiled kernel (rest test and wheel and aero forces of every body, the gap of every
    pair), one write of the forces, one Pymunk step. Buffers and constants are laid out
    once, in the space's body order, and follow it as bodies leave.

    Row r of the space's body array is body ``order[r]`` of ``pairs`` and of ``constants``
    (:meth:`MotionConstants.packed`) (default: the order added), and belongs to candidate
    ``candidate[r]`` (default: all to one). Bodies that leave (:meth:`remove`) take their
    rows with them: the first :attr:`live` rows of :attr:`order` and :attr:`candidate` are
    the space's bodies.

    The ``pymunk.batch`` buffers are borrowed from :data:`READ_BUFFERS` and
    :data:`WRITE_BUFFERS` and go back when the stepper is collected.
    """

    def __init__(
        self,
        pairs: VehiclePairs,
        constants: NDArray[np.float64],
        dt: float,
        order: NDArray[np.intp] | None = None,
        candidate: NDArray[np.intp] | None = None,
        candidates: int = 1,
    ) -> None:
        order = np.arange(len(pairs.bodies)) if order is None else order
        n = len(order)
        self.pairs = pairs
        self.dt = dt
        self.order = np.array(order, dtype=np.intp)  # its own: rows move when bodies leave
        self.live = n  #: rows (bodies) in the space
        self.read = READ_BUFFERS.lend(self)
        self.write = WRITE_BUFFERS.lend(self)
        self.out = np.zeros((n, 3))
        self.write.set_float_buf(self.out)
        self.rest = np.zeros(n, dtype=bool)  #: bodies at rest at the last :meth:`forces`
        #: moving bodies per candidate at the last :meth:`forces` (-1: none in the space)
        self.moving = np.zeros(candidates, dtype=np.intp)
        self.candidate = (
            np.zeros(n, dtype=np.intp) if candidate is None else np.array(candidate, np.intp)
        )
        self._constants = constants[order]
        self._row_of = np.full(len(pairs.partner), -1, dtype=np.intp)  #: body to row
        self._row_of[order] = np.arange(n)
        partner = pairs.partner[order]
        self._partner = np.where(partner >= 0, self._row_of[np.maximum(partner, 0)], -1)
        self._held = pairs.held[order]
        self._near = pairs.near[order]
        near = NEAR_GAP_M + MAX_APPROACH_MPS * dt
        self._gaps = np.array([RELEASE_GAP_M, near, 2.0 * near])
        self._rows = np.empty(2 * n, dtype=np.intp)
        self._counts = np.zeros(3, dtype=np.intp)
        self._axes = np.empty((n, 2))
        self._direct = DirectChipmunk(pairs.space, self.read, self.write) if DIRECT else None
        self._kernel_args = (
            BATCH_READ,
            self.out,
            BATCH_WRITE,
            self._constants,
            self.candidate,
            self.moving,
            self.rest,
            self._partner,
            self._held,
            self._near,
            self._gaps,
            self._rows,
            self._counts,
            self._axes,
        )

    def state(self) -> NDArray[np.float64]:
        """(N, 6) raw read of every body; columns BATCH_READ are x, y, angle, vx, vy, omega
        (valid until the next read)."""
        if self._direct is not None:
            return self._direct.read()
        self.read.clear()
        batch.get_space_bodies(self.pairs.space, READ_FIELDS, self.read)
        return np.frombuffer(self.read.float_buf(), dtype=float).reshape(-1, 6)

    def forces(self, raw: NDArray[np.float64]) -> int:
        """The forces of every body from its state ``raw``; bodies come to rest are held
        still, pairs' shapes join or leave. Returns how many candidates have all bodies
        at rest."""
        kernel.step(raw, *self._kernel_args)
        return self._events()

    def _events(self) -> int:
        counts = self._counts
        stopped, changed = counts[kernel.STOPPED], counts[kernel.CHANGED]
        if stopped:
            self.pairs.stop(self.order[self._rows[:stopped]].tolist())
        if changed:
            rows = self._rows[stopped : stopped + changed]
            self.pairs.update(
                self.order[rows].tolist(), self._held[rows].tolist(), self._near[rows].tolist()
            )
        return int(counts[kernel.DONE])

    def advance(self, step: int) -> None:
        """Write the forces of :meth:`forces` and step the space."""
        self.pairs.clock[0] = step * self.dt
        if self._direct is not None:
            self._direct.write()
            self._direct.step(self.dt)
            return
        batch.set_space_bodies(self.pairs.space, WRITE_FIELDS, self.write)
        self.pairs.space.step(self.dt)

    def remove(self, rows: NDArray[np.intp]) -> None:
        """Take the bodies of these rows (and their shapes) out of the space, and their
        rows out of the stepper; the forces :meth:`forces` gave the others stand. O(1) a
        body where Chipmunk's order of the bodies left is known (:data:`REMOVAL_MIRRORED`),
        else every row is laid out again."""
        bodies = self.order[rows]
        self.pairs.remove(bodies.tolist())
        if REMOVAL_MIRRORED:
            self.live = kernel.remove_rows(
                bodies,
                self.live,
                self._row_of,
                self.order,
                self.candidate,
                self._constants,
                self._partner,
                self._held,
                self._near,
                self.out,
                self.rest,
            )
        else:
            self._lay_out(space_order(self.pairs.space, [b for b, _ in self.pairs.bodies]))

    def _lay_out(self, order: NDArray[np.intp]) -> None:
        """Rows in this order of the bodies (those left in the space, in Chipmunk's order)."""
        n = len(order)
        old = self._row_of[order]
        partner = self._partner[old]
        partner_body = np.where(partner >= 0, self.order[np.maximum(partner, 0)], -1)
        self._row_of[:] = -1
        self._row_of[order] = np.arange(n)
        for rows in (self.order, self.candidate, self._constants, self._held, self._near):
            rows[:n] = rows[old]
        self.out[:n], self.rest[:n] = self.out[old], self.rest[old]
        self._partner[:n] = np.where(
            partner_body >= 0, self._row_of[np.maximum(partner_body, 0)], -1
        )
        self.live = n

    def run(
        self, step: int, max_steps: int, resume: bool = False
    ) -> tuple[int, NDArray[np.float64], int]:
        """:meth:`state`, :meth:`forces` and :meth:`advance` from ``step`` on, until a
        candidate has every body at rest or ``max_steps`` is reached (in the compiled loop
        where it can run). Returns that step, the state read there and the number of
        candidates at rest. With ``resume``, ``step`` is where the last run returned, before
        ``max_steps`` (bodies may have left since): its forces stand, and the run begins
        with their :meth:`advance`."""
        if resume and step >= max_steps:
            raise ValueError("a run ended at the step limit does not resume")
        if self._direct is not None and self._direct.loop is not None:
            return self._run_compiled(self._direct, step, max_steps, resume)
        if resume:
            self.advance(step)
            step += 1
        return self._run_python(step, max_steps)

    def _run_python(self, step: int, max_steps: int) -> tuple[int, NDArray[np.float64], int]:
        while True:
            raw = self.state()
            done = self.forces(raw)
            if done or step >= max_steps:
                return step, raw, done
            self.advance(step)
            step += 1

    def _run_compiled(
        self, direct: DirectChipmunk, step: int, max_steps: int, resume: bool
    ) -> tuple[int, NDArray[np.float64], int]:
        """:meth:`run` with the steps in kernel.run_steps, back in Python for events."""
        assert direct.loop is not None
        if resume:
            raw = direct.keep(self.live)
            direct.write()
            self.pairs.clock[0] = step * self.dt
            direct.step(self.dt)
            step += 1
        else:
            raw = direct.read()
        moved_at = -1
        while True:
            step, why = kernel.run_steps(
                *direct.loop,
                direct.loop_address(),
                self.pairs.clock,
                self.dt,
                step,
                max_steps,
                raw,
                self._kernel_args,
            )
            if why == kernel.MOVED:  # the read buffer grew: view it again
                if moved_at == step:  # it keeps moving: step in Python from here
                    return self._run_python(step, max_steps)
                moved_at = step
                raw = direct.read()
                continue
            if why == kernel.LIMIT:
                return step, raw, 0
            done = self._events()
            if done:
                return step, raw, done
            if step >= max_steps:
                return step, raw, 0
            direct.write()
            self.pairs.clock[0] = step * self.dt
            direct.step(self.dt)
            step += 1


def simulate_motion(
    starts: Sequence[BodyStart],
    scene: Scene,
    settings: SimulationSettings,
    *,
    hold_crash_contact: bool = True,
    contact_restitution: float = 0.1,
    contact_friction: float = 0.3,
) -> MotionResult:
    """Simulate one or two vehicles from their post-impact states until all rest or time
    runs out. With ``hold_crash_contact`` the two vehicles' initial contact is the crash
    (already applied) and ignored until they part; without, Pymunk resolves it."""
    n = len(starts)
    if n not in (1, 2):
        raise ValueError(f"simulate_motion takes one or two vehicles, not {n}")
    dt = settings.dt_s
    space = new_space()
    bodies = [
        add_vehicle(space, start, (0.0, 0.0), contact_restitution, contact_friction)
        for start in starts
    ]
    pairs = VehiclePairs(space, bodies, [(0, 1)] if n == 2 else [], hold_crash_contact)
    stepper = Stepper(pairs, MotionConstants.of(starts, scene, dt).packed(dt), dt)
    stride = max(1, round(1.0 / (settings.frame_rate_hz * dt)))
    max_steps = math.ceil(settings.time_limit_s / dt - 1e-9)
    frames_t: list[float] = []
    frames: list[Vec] = []
    stop_time = np.full(n, np.nan)
    step = 0
    while True:
        raw = stepper.state()  # bodies in the order added: the order of ``starts``
        state = raw[:, BATCH_READ]
        all_rest = stepper.forces(raw) == 1
        rest = stepper.rest
        newly = rest & np.isnan(stop_time)
        stop_time[newly] = step * dt
        stop_time[~rest] = np.nan
        if step % stride == 0 or all_rest or step >= max_steps:
            frames_t.append(step * dt)
            frames.append(state[:, 0:3].copy())
        if all_rest or step >= max_steps:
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
    )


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
