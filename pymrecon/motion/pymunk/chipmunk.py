"""Pymunk's batched buffers and the fast paths around them: every use of Pymunk internals.

``pymunk.batch`` reads and writes every body of a space in one call; this module owns its
buffers (:data:`READ_BUFFERS`, :data:`WRITE_BUFFERS`, reused: a Buffer never frees its C
arrays), their column layout, and three ways to go faster than the public calls:

- :class:`DirectChipmunk`: the Chipmunk calls of a batched read, write and step with their
  arguments built once (about 8 us less Python a step);
- :func:`run_steps`: many steps in compiled code, the kernel (pymrecon.core.kernel.step and
  integrate) and, for the bodies in the space, Chipmunk through ctypes pointers, without
  returning to Python (:func:`gather` and :func:`scatter` move the forces and states
  between the steppers' rows and Chipmunk's);
- removal mirrored: the list of the bodies in the space follows Chipmunk's body array as
  bodies leave (pymrecon.motion.pymunk.pairs.VehiclePairs.engine).

Each rests on Pymunk internals, so each is checked by a probe, run once in a process on
first use (functools.cache), never at import: :func:`batch_layout`, :func:`direct_ok`,
:func:`compiled_loop_ok`, :func:`removal_mirrored`. A probe that fails (or raises) sends
the steppers to the public ``pymunk.batch`` and ``Space.step`` path (or to reading the
order of the bodies in the space again), which gives the same results bit for bit
(tests/test_motion_paths.py).
"""

from __future__ import annotations

import ctypes
import weakref
from collections.abc import Sequence
from functools import cache
from typing import Any

import numpy as np
import pymunk
import pymunk.batch as batch
from numpy.typing import NDArray

from pymrecon.core import jit, kernel, tracks
from pymrecon.core.jit import njit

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


@cache
def batch_layout() -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Column orders of pymunk.batch buffers, found by experiment on first use (the module
    is experimental and its order has changed between releases, 7.3 to 7.4).

    Returns ``read``, with raw[:, read] = (x, y, angle, vx, vy, omega), and ``write``, with
    raw[:, write] = (fx, fy, torque) (arrays not to be written).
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


def read_columns() -> NDArray[np.intp]:
    """raw[:, read_columns()] of a batched read is (x, y, angle, vx, vy, omega)."""
    return batch_layout()[0]


class DirectChipmunk:
    """The Chipmunk calls that ``pymunk.batch`` and ``Space.step`` make each step, with
    their arguments built once: about 8 us less Python per step. A step through it skips
    only what the steppers never need (adding or removing inside a step, post-step
    callbacks, the mass check of bodies just added). It uses Pymunk internals, so
    :func:`direct_ok` checks it against the public calls first. With ``compiled``,
    :attr:`loop` holds the arguments of :func:`run_steps` for this space.
    """

    def __init__(
        self, space: pymunk.Space, read: batch.Buffer, write: batch.Buffer, compiled: bool
    ) -> None:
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
        self.loop: tuple[object, ...] | None = None  #: the first arguments of run_steps
        if compiled:
            self.loop = self._loop_arguments(ffi, read, write)

    def _loop_arguments(
        self, ffi: Any, read: batch.Buffer, write: batch.Buffer
    ) -> tuple[object, ...]:
        def address(pointer: object) -> int:
            return int(ffi.cast("uintptr_t", pointer))

        def header(array: object) -> NDArray[np.int32]:  # pmFloatArray's int num, max
            return np.frombuffer(ffi.buffer(array, 8), dtype=np.int32)

        read_address = np.frombuffer(
            ffi.buffer(read._float_arr, 16), dtype=np.uint64, offset=8, count=1
        )
        each_body, space_step = chipmunk_pointers()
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

    def write(self) -> None:
        """Apply the write buffer (force and torque) to every body."""
        self._write_arr.num = 0
        self._lib.cpSpaceEachBody(self._space, self._set_fn, self._set_data)
        self._write_arr.num = self._write_num

    def step(self, dt: float) -> None:
        self._lib.cpSpaceStep(self._space, dt)


@cache
def chipmunk_pointers() -> tuple[object, object]:
    """ctypes pointers to cpSpaceEachBody and cpSpaceStep, for the compiled step loop."""
    from pymunk._chipmunk_cffi import ffi, lib

    def pointer(name: str, prototype: Any) -> object:
        return prototype(int(ffi.cast("uintptr_t", ffi.addressof(lib, name))))

    void_p = ctypes.c_void_p
    return (
        pointer("cpSpaceEachBody", ctypes.CFUNCTYPE(None, void_p, void_p, void_p)),
        pointer("cpSpaceStep", ctypes.CFUNCTYPE(None, void_p, ctypes.c_double)),
    )


@cache
def compiled_loop_ok() -> bool:
    """Whether pymunk's float arrays are laid out as :func:`run_steps` reads them (then
    steppers run their steps there; tests hold it bit for bit to the Python loop). Never
    with interpreted kernels (pymrecon.core.jit): the loop is compiled or nothing."""
    if not jit.compiled():
        return False
    try:
        from pymunk._chipmunk_cffi import ffi

        return bool(
            ffi.offsetof("pmFloatArray", "num") == 0
            and ffi.offsetof("pmFloatArray", "max") == 4
            and ffi.offsetof("pmFloatArray", "arr") == 8
            and ffi.sizeof("cpFloat") == 8
            and ffi.sizeof("uintptr_t") == 8
        )
    except Exception:  # any change of Pymunk's internals: no compiled loop
        return False


@cache
def direct_ok() -> bool:
    """Whether :class:`DirectChipmunk` reads, writes and steps exactly like the public calls
    on this Pymunk (two colliding bodies, a few steps each way); else steppers use the
    public calls."""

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
        fast = DirectChipmunk(space, read, write, compiled=False) if direct else None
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


def space_order(space: pymunk.Space, bodies: Sequence[pymunk.Body | None]) -> NDArray[np.intp]:
    """The index in ``bodies`` of each of them in the space, in the order Chipmunk keeps
    them (that of every batched read and write); None: a body not made."""
    buffer = READ_BUFFERS.take()
    try:
        batch.get_space_bodies(space, batch.BodyFields.BODY_ID, buffer)
        ids = np.frombuffer(buffer.int_buf(), dtype=np.uintp).copy()
    finally:
        READ_BUFFERS.give(buffer)
    body_ids = np.array([0 if body is None else body.id for body in bodies], dtype=np.uintp)
    ids = ids[np.isin(ids, body_ids)]  # not the static bodies (obstacles)
    by_id = np.argsort(body_ids)
    return by_id[np.searchsorted(body_ids, ids, sorter=by_id)]


def static_bodies(space: pymunk.Space) -> int:
    """How many static bodies Chipmunk's batched reads of the space visit after its dynamic
    ones (the space's static body, which the obstacles' shapes are on, once it is used)."""
    buffer = READ_BUFFERS.take()
    try:
        batch.get_space_bodies(space, batch.BodyFields.BODY_ID, buffer)
        ids = np.frombuffer(buffer.int_buf(), dtype=np.uintp)
        return int(len(ids) - len(space.bodies))
    finally:
        READ_BUFFERS.give(buffer)


@cache
def removal_mirrored() -> bool:
    """Whether removing a body from a space puts the space's last body in its place, all
    else in order (Chipmunk's cpArrayDeleteObj), as the steppers' O(1) removal
    (pymrecon.core.kernel.remove_rows) assumes; else they read the order of the bodies
    left and lay out every row again."""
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
        return bool(space_order(space, bodies).tolist() == expected)
    except Exception:  # any change of Pymunk's internals: lay the rows out again
        return False


#: The probes, each run at most once a process (tests check none runs at import).
PROBES = (batch_layout, direct_ok, compiled_loop_ok, removal_mirrored)

#: Why :func:`run_steps` returned.
EVENT, LIMIT, MOVED = 1, 2, 3


@njit(cache=True, nogil=True)
def gather(
    out: NDArray[np.float64],
    engine: NDArray[np.intp],
    row_of: NDArray[np.intp],
    engine_out: NDArray[np.float64],
    write_columns: NDArray[np.intp],
) -> None:
    """The forces ``out`` (a row's fx, fy, torque) of the bodies in the space (``engine``:
    their bodies in Chipmunk's order; ``row_of``: body to row) into ``engine_out``, the
    batched write's rows (columns ``write_columns`` of :func:`batch_layout`)."""
    for j in range(engine.shape[0]):
        r = row_of[engine[j]]
        for c in range(3):
            engine_out[j, write_columns[c]] = out[r, c]


@njit(cache=True, nogil=True)
def scatter(
    engine_raw: NDArray[np.float64],
    engine: NDArray[np.intp],
    row_of: NDArray[np.intp],
    raw: NDArray[np.float64],
    read_columns: NDArray[np.intp],
) -> None:
    """The states of a batched read of the bodies in the space (``engine_raw``, Chipmunk's
    rows, columns ``read_columns`` of :func:`batch_layout`) into their rows of ``raw``."""
    for j in range(engine.shape[0]):
        r = row_of[engine[j]]
        for c in range(6):
            raw[r, c] = engine_raw[j, read_columns[c]]


@njit(cache=True)
def run_steps(
    each_body: object,  # a ctypes pointer to cpSpaceEachBody
    space_step: object,  # a ctypes pointer to cpSpaceStep
    space: int,
    get_iterator: int,
    get_data: int,
    set_iterator: int,
    set_data: int,
    read_head: NDArray[np.int32],
    read_address: NDArray[np.uint64],
    write_head: NDArray[np.int32],
    address: int,
    clock: NDArray[np.float64],
    dt: float,
    first_step: int,
    max_steps: int,
    raw: NDArray[np.float64],
    constants: NDArray[Any],
    step_args: tuple,  # type: ignore[type-arg]
    track_args: tuple | None,  # type: ignore[type-arg]
    free_args: tuple,  # type: ignore[type-arg]
    engine: NDArray[np.intp],
    engine_raw: NDArray[np.float64],
    engine_out: NDArray[np.float64],
    read_columns: NDArray[np.intp],
    write_columns: NDArray[np.intp],
) -> tuple[int, int]:
    """Steps of a space from ``first_step`` on, each: the kernel
    (pymrecon.core.kernel.step) on every body's state ``raw``, the bodies out of the space
    integrated (kernel.integrate), and those in it (``engine``, in Chipmunk's order; none:
    Chipmunk is not called) stepped by Chipmunk, without returning to Python: their forces
    written, the space stepped, their states read back (the batched read ``engine_raw``,
    whose data must stay at ``address``) into their rows. Chipmunk is called through the
    function pointers given (the iterators and data of ``pymunk.batch``): the read
    buffer's (num, max) header is ``read_head`` and its data pointer ``read_address``;
    ``write_head`` is the write buffer's header (its data ``engine_out``); ``clock`` gets
    each step's time before Chipmunk steps (for contact callbacks). The rows of
    ``engine_raw`` and ``engine_out`` after the bodies' are Chipmunk's static bodies (the
    obstacles').

    ``constants`` and ``step_args`` are the arguments of the kernel's step after ``raw``
    but the time, step x dt (the records apart: a tuple holding a record array costs Numba
    some microseconds more to type at every call). ``track_args``: those of
    :func:`pymrecon.core.tracks.track_step` after ``raw``, called each step before the
    kernel, or None: no tracking (Numba prunes the branch, so that specialisation is the
    loop without it). ``free_args``: the kernel's ``columns``, ``out``, ``order``,
    ``row_of`` and ``in_engine`` (those of ``step_args``), for kernel.integrate and the
    batched write and read.

    Returns the step reached and why: EVENT (the kernel has something for the caller,
    before this step's integration), LIMIT (``max_steps`` reached, not integrated) or
    MOVED (Chipmunk's read went elsewhere than ``engine_raw`` at the end of the step
    before the one returned: read again, scatter, and call again).
    """
    n_values = engine_raw.shape[0] * engine_raw.shape[1]
    write_values = write_head[0]
    columns, out, order, row_of, in_engine = free_args
    i = first_step
    while True:
        if track_args is not None and tracks.due(i, track_args):
            tracks.track_step(i, raw, *track_args)
        if kernel.step(raw, constants, i * dt, *step_args):
            return i, EVENT
        if i >= max_steps:
            return i, LIMIT
        kernel.integrate(raw, out, constants, columns, order, in_engine, dt)
        clock[0] = i * dt
        i += 1
        if engine.shape[0] == 0:
            continue
        gather(out, engine, row_of, engine_out, write_columns)
        write_head[0] = 0
        each_body(space, set_iterator, set_data)
        write_head[0] = write_values
        space_step(space, dt)
        read_head[0] = 0
        each_body(space, get_iterator, get_data)
        if read_head[0] != n_values or read_address[0] != address:
            return i, MOVED
        scatter(engine_raw, engine, row_of, raw, read_columns)
