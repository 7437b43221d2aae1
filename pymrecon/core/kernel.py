"""The per-step kernel of the motion to rest, compiled with Numba.

One call per Pymunk step does, for every body of a space, what
:func:`pymrecon.core.tyres.chassis_forces` and :func:`pymrecon.core.tyres.at_rest` say
(they are the readable reference, and tests hold this kernel to them): the rest test, the
four locked-wheel friction forces with their cap near standstill and the aerodynamic terms.
It also watches each pair of vehicles that may touch: the gap between their rectangular
outlines decides when the crash contact is released and when their shapes need to be in
Pymunk's collision detection at all.

:func:`run_steps` runs many steps of a space in one call, each a read of every body,
:func:`step`, a write of the forces and Chipmunk's step, through Chipmunk's own functions.
:func:`remove_rows` keeps the rows of those arrays in Chipmunk's order when bodies leave
the space (no new layout of them all).

Numpy alone spent most of a step on the overhead of some forty small array calls;
compiled, the kernel costs less than Pymunk's own step. Plain IEEE arithmetic (no
fastmath), body by body, so a body's result does not depend on which others share the call.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

#: Columns of the per-body constants array of :func:`step`.
WHEEL_0 = 0  #: FL, FR, RL, RR wheel (x, y), body axes, m: columns 0 to 7
WHEEL_FRICTION = 8  #: mu m g / 4 of one wheel, N
CAP_0 = 9  #: each wheel's quarter effective mass / dt, kg/s: columns 9 to 12
AERO_U, AERO_V, AERO_YAW = 13, 14, 15  #: b_Ax, b_Ay (N s/m), b_Az (N m s)
SPEED_THRESHOLD = 16  #: at rest below this speed, m/s ...
YAW_THRESHOLD = 17  #: ... and this yaw rate, rad/s
BOX_X, BOX_Y, HALF_LENGTH, HALF_WIDTH = 18, 19, 20, 21  #: the outline (centre in body axes), m
N_CONSTANTS = 22
WHEELS = slice(WHEEL_0, WHEEL_0 + 8)
CAP = slice(CAP_0, CAP_0 + 4)
AERO = slice(AERO_U, AERO_YAW + 1)
BOX = slice(BOX_X, HALF_WIDTH + 1)

#: Slots of the ``counts`` output of :func:`step`.
DONE, STOPPED, CHANGED = 0, 1, 2


@njit(cache=True, nogil=True)
def _reach(k: NDArray[np.float64], ux: float, uy: float, nx: float, ny: float) -> float:
    """How far a body's rectangle (constants ``k``, x axis (ux, uy)) reaches from its
    centre along n."""
    return k[HALF_LENGTH] * abs(ux * nx + uy * ny) + k[HALF_WIDTH] * abs(ux * ny - uy * nx)


@njit(cache=True, nogil=True)
def outline_gap(
    xi: float,
    yi: float,
    ui: float,
    vi: float,
    ki: NDArray[np.float64],
    xj: float,
    yj: float,
    uj: float,
    vj: float,
    kj: NDArray[np.float64],
) -> float:
    """Separation (m) of two rectangular outlines, the largest along the four axes of the
    rectangles (separating-axis test): > 0 apart, <= 0 touching or overlapping. Never more
    than their true distance. Bodies at (x, y), x axis (u, v) = (cos, sin) of the heading,
    constants k."""
    dx = (xj + uj * kj[BOX_X] - vj * kj[BOX_Y]) - (xi + ui * ki[BOX_X] - vi * ki[BOX_Y])
    dy = (yj + vj * kj[BOX_X] + uj * kj[BOX_Y]) - (yi + vi * ki[BOX_X] + ui * ki[BOX_Y])
    gap = -np.inf
    for nx, ny in ((ui, vi), (-vi, ui), (uj, vj), (-vj, uj)):
        reach = _reach(ki, ui, vi, nx, ny) + _reach(kj, uj, vj, nx, ny)
        gap = max(gap, abs(dx * nx + dy * ny) - reach)
    return gap


@njit(cache=True, nogil=True)
def step(
    raw: NDArray[np.float64],
    read_cols: NDArray[np.intp],
    out: NDArray[np.float64],
    write_cols: NDArray[np.intp],
    constants: NDArray[np.float64],
    candidate: NDArray[np.intp],
    moving: NDArray[np.intp],
    rest: NDArray[np.bool_],
    partner: NDArray[np.intp],
    held: NDArray[np.bool_],
    near: NDArray[np.bool_],
    gaps_m: NDArray[np.float64],
    rows: NDArray[np.intp],
    counts: NDArray[np.intp],
    axes: NDArray[np.float64],
) -> int:
    """One step's work for the N bodies of a space; returns the sum of the three counts
    (0: nothing for the caller to do).

    Reads ``raw`` (x, y, angle, vx, vy, omega at ``read_cols``) and ``constants``
    (N, N_CONSTANTS); writes ``out`` (fx, fy, torque at ``write_cols``), zero for bodies at
    rest, and marks them in ``rest``. Body i belongs to candidate ``candidate[i]``;
    ``moving`` (one slot per candidate) gets its moving bodies (-1: none present).

    ``partner[i]`` is the row of the body that body i may touch (-1: none). For each such
    pair: while ``held`` (the crash contact, ignored), it is released once the outlines
    are more than ``gaps_m[0]`` apart; once released, ``near`` says whether the pair's
    shapes should be in the collision detection: from a gap below ``gaps_m[1]`` until one
    above ``gaps_m[2]``.

    ``counts[DONE]``: candidates present with every body at rest. The first
    ``counts[STOPPED]`` entries of ``rows`` are bodies at rest whose velocity is not yet
    zero (the caller zeroes it), the next ``counts[CHANGED]`` the bodies of pairs whose
    ``held`` or ``near`` changed. ``axes`` (N, 2) is scratch.
    """
    n = raw.shape[0]
    moving[:] = -1
    stopped = 0
    x_col, y_col, a_col = read_cols[0], read_cols[1], read_cols[2]
    for i in range(n):
        k = constants[i]
        vx = raw[i, read_cols[3]]
        vy = raw[i, read_cols[4]]
        omega = raw[i, read_cols[5]]
        c = candidate[i]
        if moving[c] < 0:
            moving[c] = 0
        angle = raw[i, a_col]
        cos, sin = np.cos(angle), np.sin(angle)
        axes[i, 0], axes[i, 1] = cos, sin
        speed = k[SPEED_THRESHOLD]
        rest[i] = vx * vx + vy * vy <= speed * speed and abs(omega) <= k[YAW_THRESHOLD]
        if rest[i]:
            out[i, write_cols[0]] = 0.0
            out[i, write_cols[1]] = 0.0
            out[i, write_cols[2]] = 0.0
            if vx != 0.0 or vy != 0.0 or omega != 0.0:
                rows[stopped] = i
                stopped += 1
            continue
        moving[c] += 1
        u = cos * vx + sin * vy  # body axes
        v = cos * vy - sin * vx
        fu = -k[AERO_U] * u
        fv = -k[AERO_V] * v
        torque = -k[AERO_YAW] * omega
        for w in range(4):
            x, y = k[WHEEL_0 + 2 * w], k[WHEEL_0 + 2 * w + 1]
            cu = u - omega * y  # the wheel's contact-point velocity
            cv = v + omega * x
            # Coulomb friction per unit contact speed, capped near rest at what stops the
            # point within one step (1e-300 keeps a resting wheel at 0 / 0)
            scale = min(k[WHEEL_FRICTION] / (np.sqrt(cu * cu + cv * cv) + 1e-300), k[CAP_0 + w])
            fu -= scale * cu
            fv -= scale * cv
            torque -= scale * (x * cv - y * cu)
        out[i, write_cols[0]] = cos * fu - sin * fv
        out[i, write_cols[1]] = sin * fu + cos * fv
        out[i, write_cols[2]] = torque
    changed = 0
    for i in range(n):
        j = partner[i]
        if j <= i:
            continue
        gap = outline_gap(
            raw[i, x_col], raw[i, y_col], axes[i, 0], axes[i, 1], constants[i],
            raw[j, x_col], raw[j, y_col], axes[j, 0], axes[j, 1], constants[j],
        )  # fmt: skip
        was_held, was_near = held[i], near[i]
        if held[i] and gap > gaps_m[0]:
            held[i] = held[j] = False
        if not held[i]:
            near[i] = near[j] = gap <= (gaps_m[2] if near[i] else gaps_m[1])
        if held[i] != was_held or near[i] != was_near:
            rows[stopped + changed] = i
            rows[stopped + changed + 1] = j
            changed += 2
    done = 0
    for c in range(moving.shape[0]):
        if moving[c] == 0:
            done += 1
    counts[DONE] = done
    counts[STOPPED] = stopped
    counts[CHANGED] = changed
    return done + stopped + changed


#: Why :func:`run_steps` returned.
EVENT, LIMIT, MOVED = 1, 2, 3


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
    step_args: tuple,  # type: ignore[type-arg]
) -> tuple[int, int]:
    """Steps of a space from ``first_step`` on, each: read every body, :func:`step`, write
    the forces, step the space, without returning to Python. Chipmunk is called through
    the function pointers given (the iterators and data of ``pymunk.batch``): the read
    buffer's (num, max) header is ``read_head`` and its data pointer ``read_address``,
    which must stay ``address`` (``raw`` views that memory); ``write_head`` is the write
    buffer's header; ``clock`` gets each step's time before Chipmunk steps (for contact
    callbacks).

    ``step_args`` are the arguments of :func:`step` after ``raw``.

    Returns the step reached and why: EVENT (:func:`step` has something for the caller,
    before this step's write), LIMIT (``max_steps`` reached, read but not written) or
    MOVED (the read went elsewhere than ``raw``: read again and call again).
    """
    n_values = raw.shape[0] * raw.shape[1]
    write_values = write_head[0]
    i = first_step
    while True:
        read_head[0] = 0
        each_body(space, get_iterator, get_data)
        if read_head[0] != n_values or read_address[0] != address:
            return i, MOVED
        if step(raw, *step_args):
            return i, EVENT
        if i >= max_steps:
            return i, LIMIT
        write_head[0] = 0
        each_body(space, set_iterator, set_data)
        write_head[0] = write_values
        clock[0] = i * dt
        space_step(space, dt)
        i += 1


@njit(cache=True, nogil=True)
def remove_rows(
    bodies: NDArray[np.intp],
    live: int,
    row_of: NDArray[np.intp],
    order: NDArray[np.intp],
    candidate: NDArray[np.intp],
    constants: NDArray[np.float64],
    partner: NDArray[np.intp],
    held: NDArray[np.bool_],
    near: NDArray[np.bool_],
    out: NDArray[np.float64],
    rest: NDArray[np.bool_],
) -> int:
    """The rows of a space's first ``live`` bodies after ``bodies`` leave it, one by one in
    that order, as Chipmunk keeps its body array: the last body takes the place of each
    one leaving (O(1) a body, nothing else moves). Returns the rows left.

    ``row_of`` (body to row, -1: gone) and ``order`` (row to body) follow; so do the rows
    of the other arrays, the arguments of :func:`step` (``partner`` holds rows: a body
    whose partner leaves has none).
    """
    for b in bodies:
        r = row_of[b]
        last = live - 1
        if partner[r] >= 0:
            partner[partner[r]] = -1
        if r != last:
            order[r] = order[last]
            row_of[order[r]] = r
            candidate[r] = candidate[last]
            constants[r, :] = constants[last, :]
            partner[r] = partner[last]
            if partner[r] >= 0:
                partner[partner[r]] = r
            held[r] = held[last]
            near[r] = near[last]
            out[r, :] = out[last, :]
            rest[r] = rest[last]
        row_of[b] = -1
        live -= 1
    return live
