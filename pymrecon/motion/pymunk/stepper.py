"""Stepping the bodies of a space: one kernel call, the free bodies integrated there, the
bodies that may touch stepped by Chipmunk."""

from __future__ import annotations

from typing import Any

import numpy as np
import pymunk.batch as batch
from numpy.typing import NDArray

from pymrecon.core import jit, kernel, tracks, zones
from pymrecon.core.tracks import Accumulators
from pymrecon.motion.pymunk import chipmunk
from pymrecon.motion.pymunk import pairs as pairs_module
from pymrecon.motion.pymunk.chipmunk import READ_BUFFERS, READ_FIELDS, WRITE_BUFFERS, WRITE_FIELDS
from pymrecon.motion.pymunk.pairs import VehiclePairs

#: The columns of the steppers' own state and forces (x, y, angle, vx, vy, omega; fx, fy,
#: torque): the kernel's ``columns``.
COLUMNS = np.array([0, 1, 2, 3, 4, 5, 0, 1, 2], dtype=np.intp)


class Stepper:
    """Steps the bodies of a space. The stepper holds every body's state (:meth:`state`,
    in its own rows); each step one call of the compiled kernel gives every body its rest
    test and its tyre and aero forces and every pair its gap, the bodies no other is near
    are integrated there (pymrecon.core.kernel.integrate, bit for bit Chipmunk's
    integration of a free body), and only the bodies that may touch another are in the
    Pymunk space (:class:`~pymrecon.motion.pymunk.pairs.VehiclePairs` puts them there and
    takes them out): their forces are written to Chipmunk in one batched write, Chipmunk
    steps them (contacts and all) and one batched read brings their states back.

    Row r of the state is body ``order[r]`` of ``pairs``, of ``constants`` (the records of
    a :class:`~pymrecon.motion.pymunk.motion_model.MotionModel`) and of ``state`` (its
    start: x, y, angle, vx, vy, omega; :func:`~pymrecon.motion.pymunk.pairs.start_state`)
    (default: the order given), and belongs to candidate ``candidate[r]`` (default: all to
    one). Bodies that leave (:meth:`remove`) take their rows with them: the first
    :attr:`live` rows of :attr:`order` and :attr:`candidate` are the space's bodies.

    The fast paths of :mod:`pymrecon.motion.pymunk.chipmunk` are used where its probes
    pass. The ``pymunk.batch`` buffers are borrowed from :data:`READ_BUFFERS` and
    :data:`WRITE_BUFFERS` and go back when the stepper is collected.

    Candidate c's positions are taken about ``offsets[c]`` (k, 2; default zeros) for its
    friction zones (``zone_arrays``: those of :func:`pymrecon.core.zones.pack`, default
    none) and tracks. With ``tracks`` (pymrecon.core.tracks), every step of :meth:`run`
    tracks the paths of the bodies after its read (as :meth:`track` does); the caller
    tracks each candidate's final state (:meth:`track_rows`) when it finishes. ``extra``:
    static bodies of the space (the obstacles'), which Chipmunk's batched reads and writes
    visit after the others.
    """

    def __init__(
        self,
        pairs: VehiclePairs,
        constants: NDArray[Any],
        state: NDArray[np.float64],
        dt: float,
        order: NDArray[np.intp] | None = None,
        candidate: NDArray[np.intp] | None = None,
        candidates: int = 1,
        tracks: Accumulators | None = None,
        offsets: NDArray[np.float64] | None = None,
        zone_arrays: tuple[NDArray[Any], ...] | None = None,
        extra: int = 0,
    ) -> None:
        order = np.arange(len(pairs.bodies)) if order is None else order
        n = len(order)
        self.pairs = pairs
        self.dt = dt
        self.order = np.array(order, dtype=np.intp)  # its own: rows move when bodies leave
        self.live = n  #: rows (bodies) in the space
        self.extra = extra  #: static bodies after them
        self.read_columns = COLUMNS[kernel.READ]  #: x, y, angle, vx, vy, omega of a row
        #: every body's state, row by row (the first :attr:`live` rows)
        self.raw = np.array(state, dtype=float).reshape(-1, 6)[self.order]
        self.out = np.zeros((n, 3))  #: every body's force and torque at the last step
        self._engine_read, self._engine_write = chipmunk.batch_layout()
        self.read = READ_BUFFERS.lend(self)
        self.write = WRITE_BUFFERS.lend(self)
        # Chipmunk's rows of the write: the bodies in the space, then the static ones (0)
        self._engine_out = np.zeros((len(pairs.bodies) + extra, 3))
        self.write.set_float_buf(self._engine_out)
        self._engine_raw = np.zeros((0, 6))  # the last read of the bodies in the space
        self._engine = np.zeros(len(pairs.bodies), dtype=np.intp)  # their bodies, in order
        self._engine_count = 0
        self.rest = np.zeros(n, dtype=bool)  #: bodies at rest at the last :meth:`forces`
        #: moving bodies per candidate at the last :meth:`forces` (-1: none in the space)
        self.moving = np.zeros(candidates, dtype=np.intp)
        self.candidate = (
            np.zeros(n, dtype=np.intp) if candidate is None else np.array(candidate, np.intp)
        )
        # a copy in row order (rows move), as the kernels read it (pymrecon.core.jit)
        self._constants = jit.records(constants[self.order])
        self._row_of = np.full(len(pairs.bodies), -1, dtype=np.intp)  #: body to row
        self._row_of[self.order] = np.arange(n)
        self._rows = np.empty(n + len(pairs.held), dtype=np.intp)
        self._counts = np.zeros(3, dtype=np.intp)
        self._axes = np.empty((n, 2))
        direct = chipmunk.direct_ok()
        self._direct = (
            chipmunk.DirectChipmunk(
                pairs.space, self.read, self.write, compiled=chipmunk.compiled_loop_ok()
            )
            if direct
            else None
        )
        offsets = np.zeros((candidates, 2)) if offsets is None else offsets
        self._kernel_args = (  # after raw, self._constants and the time
            COLUMNS,
            self.out,
            self.candidate,
            self.moving,
            self.rest,
            self.order,
            self._row_of,
            pairs.links,
            pairs.flags,
            pairs.parted_s,
            pairs.in_engine,
            pairs_module.limits(dt),
            dt,
            self._rows,
            self._counts,
            self._axes,
            *(zones.pack([], []) if zone_arrays is None else zone_arrays),
            offsets,
            np.ones(4),
        )
        self._free_args = (COLUMNS, self.out, self.order, self._row_of, pairs.in_engine)
        self._track_args = (
            None if tracks is None else tracks.args(COLUMNS, self.order, self.candidate, offsets)
        )
        self._sync_engine()

    def state(self) -> NDArray[np.float64]:
        """(N, 6) state of every body, row by row; columns :attr:`read_columns` are x, y,
        angle, vx, vy, omega (a view: valid until the next step)."""
        return self.raw[: self.live]

    def track(self, raw: NDArray[np.float64], step: int) -> None:
        """Track the state ``raw`` read at ``step`` (at the steps the tracks ask for)."""
        if self._track_args is not None:
            tracks.track_step(step, raw, *self._track_args)

    def track_rows(self, rows: NDArray[np.intp], raw: NDArray[np.float64]) -> None:
        """Track these rows of ``raw`` whatever the step: a finished candidate's final
        state."""
        if self._track_args is not None:
            tracks.track_rows(np.asarray(rows, dtype=np.intp), raw, *self._track_args)

    def forces(self, raw: NDArray[np.float64], step: int) -> int:
        """The forces of every body from its state ``raw`` (:meth:`state`) at ``step``;
        bodies come to rest are held still, bodies join or leave the Pymunk space as their
        pairs come near or part. Returns how many candidates have all bodies at rest."""
        kernel.step(raw, self._constants, step * self.dt, *self._kernel_args)
        return self._events()

    def _events(self) -> int:
        counts = self._counts
        stopped, changed = counts[kernel.STOPPED], counts[kernel.CHANGED]
        if stopped:
            self.pairs.stop(self.order[self._rows[:stopped]].tolist())
        if changed:
            self.pairs.update(self._rows[stopped : stopped + changed].tolist(), self._row_of)
            self._sync_engine()
        return int(counts[kernel.DONE])

    def _sync_engine(self) -> None:
        """After bodies joined or left the space: the new ones take their state, and the
        batched buffers are laid out for the bodies in it."""
        pairs = self.pairs
        for b in pairs.entered:
            body = pairs.body(b)[0]
            x, y, angle, vx, vy, omega = self.raw[self._row_of[b]].tolist()
            body.position = (x, y)
            body.angle = angle
            body.velocity = (vx, vy)
            body.angular_velocity = omega
        pairs.entered.clear()
        m = len(pairs.engine)
        self._engine[:m] = pairs.engine
        self._engine_count = m
        self._engine_out[m:] = 0.0  # the static bodies' rows
        if m:
            self._engine_raw = self._read_engine()

    def _read_engine(self) -> NDArray[np.float64]:
        """(M + extra, 6) batched read of the bodies in the space (a view)."""
        if self._direct is not None:
            return self._direct.read()
        self.read.clear()
        batch.get_space_bodies(self.pairs.space, READ_FIELDS, self.read)
        return np.frombuffer(self.read.float_buf(), dtype=float).reshape(-1, 6)

    def advance(self, step: int) -> None:
        """Step every body under the forces of :meth:`forces`: those out of the space in
        the kernel, those in it by Chipmunk."""
        live = self.live
        kernel.integrate(
            self.raw[:live], self.out, self._constants, COLUMNS, self.order,
            self.pairs.in_engine, self.dt,
        )  # fmt: skip
        self.pairs.clock[0] = step * self.dt
        m = self._engine_count
        if not m:
            return
        engine = self._engine[:m]
        chipmunk.gather(self.out, engine, self._row_of, self._engine_out, self._engine_write)
        if self._direct is not None:
            self._direct.write()
            self._direct.step(self.dt)
        else:
            batch.set_space_bodies(self.pairs.space, WRITE_FIELDS, self.write)
            self.pairs.space.step(self.dt)
        self._engine_raw = self._read_engine()
        chipmunk.scatter(self._engine_raw, engine, self._row_of, self.raw, self._engine_read)

    def remove(self, rows: NDArray[np.intp]) -> None:
        """Take the bodies of these rows (and their shapes) out of the space, and their
        rows out of the stepper (O(1) a body: the last row takes the place of each); the
        forces :meth:`forces` gave the others stand."""
        bodies = self.order[rows]
        self.pairs.remove(bodies.tolist())
        self.live = kernel.remove_rows(
            bodies,
            self.live,
            self._row_of,
            self.order,
            self.candidate,
            self._constants,
            self.raw,
            self.out,
            self.rest,
        )
        self._sync_engine()

    def run(
        self, step: int, max_steps: int, resume: bool = False
    ) -> tuple[int, NDArray[np.float64], int]:
        """:meth:`state`, :meth:`track`, :meth:`forces` and :meth:`advance` from ``step``
        on, until a candidate has every body at rest or ``max_steps`` is reached (in the
        compiled loop where it can run). Returns that step, the state read there and the
        number of candidates at rest. With ``resume``, ``step`` is where the last run
        returned, before ``max_steps`` (bodies may have left since): its forces stand, and
        the run begins with their :meth:`advance`. Each step is tracked once, when read."""
        if resume and step >= max_steps:
            raise ValueError("a run ended at the step limit does not resume")
        if resume:
            self.advance(step)
            step += 1
        if self._direct is not None and self._direct.loop is not None:
            return self._run_compiled(self._direct, step, max_steps)
        return self._run_python(step, max_steps)

    def _run_python(self, step: int, max_steps: int) -> tuple[int, NDArray[np.float64], int]:
        while True:
            raw = self.state()
            self.track(raw, step)
            done = self.forces(raw, step)
            if done or step >= max_steps:
                return step, raw, done
            self.advance(step)
            step += 1

    def _run_compiled(
        self, direct: chipmunk.DirectChipmunk, step: int, max_steps: int
    ) -> tuple[int, NDArray[np.float64], int]:
        """:meth:`run` with the steps in chipmunk.run_steps, back in Python for events."""
        assert direct.loop is not None
        while True:
            raw = self.state()
            m = self._engine_count
            step, why = chipmunk.run_steps(
                *direct.loop,
                direct.loop_address() if m else 0,
                self.pairs.clock,
                self.dt,
                step,
                max_steps,
                raw,
                self._constants,
                self._kernel_args,
                self._track_args,
                self._free_args,
                self._engine[:m],
                self._engine_raw,
                self._engine_out,
                self._engine_read,
                self._engine_write,
            )
            if why == chipmunk.MOVED:  # the read went elsewhere: view it again
                self._engine_raw = self._read_engine()
                chipmunk.scatter(
                    self._engine_raw, self._engine[:m], self._row_of, self.raw, self._engine_read
                )
                continue
            if why == chipmunk.LIMIT:
                return step, raw, 0
            done = self._events()
            if done:
                return step, raw, done
            if step >= max_steps:
                return step, raw, 0
            self.advance(step)
            step += 1
