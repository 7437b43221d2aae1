"""The per-step kernel of the motion to rest, compiled with Numba: engine-free numerics.

One call of :func:`step` per step does, for every body of a space, what
:func:`pymrecon.core.tyres.chassis_forces` and :func:`pymrecon.core.tyres.at_rest` say
(they are the readable reference, and tests hold this kernel to them): the rest test, the
forces of the body's tyre model (pymrecon.core.tyre_models) and the aerodynamic terms. It
also watches every pair of bodies that may touch: the gap between their rectangular
outlines decides when a held crash contact is released and when the pair needs its
shapes in the engine's collision detection at all. :func:`integrate` steps the bodies the
engine does not hold (those no other body is near: no contact is possible within the
step), exactly as the engine would. :func:`remove_rows` keeps the rows of its arrays packed
when bodies leave (no new layout of them all).

Two kinds of data, kept apart. The *motion model* is frozen: one record of constants a
body (:func:`constants_dtype`: the chassis fields below, then its tyre model's), built once
and never written. The *state* is what is integrated (by :func:`integrate`, or by the engine
while a body is in it) and the kernel reads each step: x, y, angle, vx, vy, omega a body
(the columns ``columns[READ]`` of ``raw``), with the kernel's own bookkeeping (rest, held
and near flags, which bodies the engine holds) beside it.

Numpy alone spent most of a step on the overhead of some forty small array calls;
compiled, the kernel costs less than Pymunk's own step. Plain IEEE arithmetic (no
fastmath), body by body, so a body's result does not depend on which others share the call.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pymrecon.core import tyre_models, zones
from pymrecon.core.jit import njit
from pymrecon.core.tyre_models import TyreModel, source_digest, tyre_forces

#: The fields every body's constants record starts with (float64; shape () a scalar),
#: before those of its tyre model. The one declaration of the layout, with each model's
#: ``fields``.
CHASSIS_FIELDS = (
    ("speed_threshold", ()),  #: at rest below this speed, m/s ...
    ("yaw_threshold", ()),  #: ... and this yaw rate, rad/s (both the tyre model's to say)
    ("aero", (3,)),  #: linear aero damping b_Ax, b_Ay (N s/m, body axes), b_Az (N m s)
    ("box", (4,)),  #: the outline: centre x, y (body axes), half length, half width, m
    ("wheels", (4, 2)),  #: FL, FR, RL, RR wheel contact points (x, y), body axes, m
    ("mu", ()),  #: the road's tyre-road friction (a friction zone's is relative to it)
    ("inverse_mass", ()),  #: 1 / mass, 1/kg (as Chipmunk keeps it: :func:`integrate`)
    ("inverse_inertia", ()),  #: 1 / yaw moment of inertia, 1/(kg m^2)
)

#: Names the chassis fields in the record type with a digest of this file and of the tyre
#: models' dispatch: Numba caches functions of other files that call this kernel (the
#: engine's step loop), and it only watches their own files.
_CHASSIS_TITLE = (
    f"chassis, kernel source {source_digest(__file__, tyre_models.__file__, zones.__file__)}"
)


@cache
def constants_dtype(model: TyreModel) -> np.dtype[Any]:
    """The record of a body's constants with tyre model ``model``: the chassis fields,
    then the model's. The first field of each part carries a title that names it.

    One dtype object a model: Numba types a record array by looking its dtype up among
    those it has seen, which is quick for the same object and a field-by-field comparison
    (about a microsecond a call) for an equal one."""
    fields: list[Any] = []
    for title, part in ((_CHASSIS_TITLE, CHASSIS_FIELDS), (model.title, model.fields)):
        for n, (name, shape) in enumerate(part):
            fields.append(((title, name) if n == 0 else name, np.float64, shape))
    return np.dtype(fields, align=True)


#: Slots of the ``counts`` output of :func:`step`.
DONE, STOPPED, CHANGED = 0, 1, 2
#: The ``columns`` of :func:`step`: where x, y, angle, vx, vy, omega are in a row of the
#: state it reads (``columns[READ]``), and fx, fy, torque in a row of its output
#: (``columns[WRITE]``).
READ, WRITE = slice(0, 6), slice(6, 9)
#: The last axis of ``links`` (the other body, the pair) and of ``flags`` (held, near).
OTHER, PAIR = 0, 1
HELD, NEAR = 0, 1
#: Slots of :func:`step`'s ``limits``: the gap that releases a held pair, the gaps a step
#: must bring a pair's outlines within to make it near and leave them beyond to make it
#: no longer near (m), and how long after its last contact ended a pair stays near (s).
RELEASE, ENTER, LEAVE, KEEP = 0, 1, 2, 3


@njit(cache=True, nogil=True)
def _reach(k: Any, ux: float, uy: float, nx: float, ny: float) -> float:
    """How far a body's rectangle (constants ``k``, x axis (ux, uy)) reaches from its
    centre along n."""
    return k.box[2] * abs(ux * nx + uy * ny) + k.box[3] * abs(ux * ny - uy * nx)


@njit(cache=True, nogil=True)
def outline_gap(
    xi: float,
    yi: float,
    ui: float,
    vi: float,
    ki: Any,
    xj: float,
    yj: float,
    uj: float,
    vj: float,
    kj: Any,
) -> float:
    """Separation (m) of two rectangular outlines, the largest along the four axes of the
    rectangles (separating-axis test): > 0 apart, <= 0 touching or overlapping. Never more
    than their true distance. Bodies at (x, y), x axis (u, v) = (cos, sin) of the heading,
    constants records k."""
    dx = (xj + uj * kj.box[0] - vj * kj.box[1]) - (xi + ui * ki.box[0] - vi * ki.box[1])
    dy = (yj + vj * kj.box[0] + uj * kj.box[1]) - (yi + vi * ki.box[0] + ui * ki.box[1])
    gap = -np.inf
    for nx, ny in ((ui, vi), (-vi, ui), (uj, vj), (-vj, uj)):
        reach = _reach(ki, ui, vi, nx, ny) + _reach(kj, uj, vj, nx, ny)
        gap = max(gap, abs(dx * nx + dy * ny) - reach)
    return gap


@njit(cache=True, nogil=True)
def _radius(k: Any) -> float:
    """How far a body's rectangle reaches from its centre (its farthest corner), m."""
    return np.hypot(abs(k.box[0]) + k.box[2], abs(k.box[1]) + k.box[3])


@njit(cache=True, nogil=True)
def next_gap_within(
    gap: float, limit: float, raw: NDArray[np.float64], i: int, j: int,
    constants: NDArray[Any], columns: NDArray[np.intp], dt: float,
) -> bool:  # fmt: skip
    """Whether the outlines of rows i and j (``gap`` apart now) are at most ``limit`` apart
    where the step puts them, x + (v + 0) dt and angle + (omega + 0) dt as
    :func:`integrate` and Chipmunk move a body (Chipmunk then looks for contacts there).
    First the bound: no point of an outline moves more than (|v| + |omega| r) dt relative
    to the other's, r its farthest corner; only a pair within it takes the exact test."""
    vx, vy, w = columns[3], columns[4], columns[5]
    reach = (
        np.hypot(raw[i, vx] - raw[j, vx], raw[i, vy] - raw[j, vy])
        + abs(raw[i, w]) * _radius(constants[i])
        + abs(raw[j, w]) * _radius(constants[j])
    )
    if gap - reach * dt > limit:
        return False
    x, y, a = columns[0], columns[1], columns[2]
    ai = raw[i, a] + (raw[i, w] + 0.0) * dt
    aj = raw[j, a] + (raw[j, w] + 0.0) * dt
    after = outline_gap(
        raw[i, x] + (raw[i, vx] + 0.0) * dt, raw[i, y] + (raw[i, vy] + 0.0) * dt,
        np.cos(ai), np.sin(ai), constants[i],
        raw[j, x] + (raw[j, vx] + 0.0) * dt, raw[j, y] + (raw[j, vy] + 0.0) * dt,
        np.cos(aj), np.sin(aj), constants[j],
    )  # fmt: skip
    return after <= limit


@njit(cache=True, nogil=True)
def step(
    raw: NDArray[np.float64],
    constants: NDArray[Any],
    time_s: float,
    columns: NDArray[np.intp],
    out: NDArray[np.float64],
    candidate: NDArray[np.intp],
    moving: NDArray[np.intp],
    rest: NDArray[np.bool_],
    order: NDArray[np.intp],
    row_of: NDArray[np.intp],
    links: NDArray[np.intp],
    flags: NDArray[np.bool_],
    parted_s: NDArray[np.float64],
    in_engine: NDArray[np.bool_],
    limits: NDArray[np.float64],
    dt: float,
    rows: NDArray[np.intp],
    counts: NDArray[np.intp],
    axes: NDArray[np.float64],
    zone_points: NDArray[np.float64],
    zone_sizes: NDArray[np.intp],
    zone_mu: NDArray[np.float64],
    offsets: NDArray[np.float64],
    grip: NDArray[np.float64],
) -> int:
    """One step's work for the N bodies of a space (rows) at ``time_s`` after the impact;
    returns the sum of the three counts (0: nothing for the caller to do).

    Reads ``raw`` (x, y, angle, vx, vy, omega at ``columns[READ]``) and ``constants`` (N,)
    records (:func:`constants_dtype`); writes ``out`` (fx, fy, torque at
    ``columns[WRITE]``), zero for bodies at rest, and marks them in ``rest``. Each wheel's
    friction is the road's but in a friction zone (pymrecon.core.zones: the arrays
    ``zone_points``, ``zone_sizes``, ``zone_mu`` of :func:`~pymrecon.core.zones.pack`),
    found at the body's position less its candidate's ``offsets`` row (C, 2); ``grip`` (4,)
    is scratch, all ones when there are no zones. The body of
    row r is ``order[r]`` (``row_of`` is the inverse, -1 for a body gone) and belongs to
    candidate ``candidate[r]``; ``moving`` (one slot per candidate) gets its moving bodies
    (-1: none present).

    Pairs: ``links[b, s]`` (B, K, 2) is (OTHER, PAIR): a body that body b may touch (-1: a
    free slot) and the pair they form, a row of ``flags`` (P, 2), its HELD and NEAR flags,
    and of ``parted_s`` (P,), when its last contact in the engine ended (-inf: it never
    touched, inf: it touches now; the caller keeps it). Pairs never move. For each pair
    with both bodies present: while held (the crash contact, ignored), it is released once
    the outlines are more than ``limits[RELEASE]`` apart; once released, near says whether
    the pair's bodies should be in the engine (its collision detection): while it touches
    and ``limits[KEEP]`` s after (the engine may still hold the contact's impulses), and
    else from the step that would bring the outlines within ``limits[ENTER]`` until the
    one that would leave them more than ``limits[LEAVE]`` apart
    (:func:`next_gap_within`, steps of ``dt`` s). Pairs are visited by their lower row,
    then by slot.

    ``counts[DONE]``: candidates present with every body at rest. The first
    ``counts[STOPPED]`` entries of ``rows`` are rows of bodies at rest whose velocity was
    not yet zero and that are in the engine (``in_engine[body]``: the caller zeroes it
    there too), the next ``counts[CHANGED]`` the pairs whose held
    or near flag changed, in the order visited (``rows`` holds N + the pairs). ``axes``
    (N, 2) is scratch.
    """
    n = raw.shape[0]
    moving[:] = -1
    stopped = 0
    x_col, y_col, a_col = columns[0], columns[1], columns[2]
    fx_col, fy_col, torque_col = columns[6], columns[7], columns[8]
    for i in range(n):
        k = constants[i]
        vx = raw[i, columns[3]]
        vy = raw[i, columns[4]]
        omega = raw[i, columns[5]]
        c = candidate[i]
        if moving[c] < 0:
            moving[c] = 0
        angle = raw[i, a_col]
        cos, sin = np.cos(angle), np.sin(angle)
        axes[i, 0], axes[i, 1] = cos, sin
        speed = k.speed_threshold
        rest[i] = vx * vx + vy * vy <= speed * speed and abs(omega) <= k.yaw_threshold
        if rest[i]:
            out[i, fx_col] = 0.0
            out[i, fy_col] = 0.0
            out[i, torque_col] = 0.0
            if vx != 0.0 or vy != 0.0 or omega != 0.0:
                raw[i, columns[3]] = 0.0
                raw[i, columns[4]] = 0.0
                raw[i, columns[5]] = 0.0
                if in_engine[order[i]]:
                    rows[stopped] = i
                    stopped += 1
            continue
        moving[c] += 1
        u = cos * vx + sin * vy  # body axes
        v = cos * vy - sin * vx
        if zone_sizes.shape[0] > 0:  # else every wheel's grip stays 1 (grip is all ones)
            zones.wheel_grip(
                k, raw[i, x_col] - offsets[c, 0], raw[i, y_col] - offsets[c, 1], cos, sin,
                zone_points, zone_sizes, zone_mu, grip,
            )  # fmt: skip
        fu, fv, torque = tyre_forces(
            k, time_s, grip, u, v, omega, -k.aero[0] * u, -k.aero[1] * v, -k.aero[2] * omega
        )
        out[i, fx_col] = cos * fu - sin * fv
        out[i, fy_col] = sin * fu + cos * fv
        out[i, torque_col] = torque
    changed = 0
    slots = links.shape[1]
    for i in range(n):
        b = order[i]
        for s in range(slots):
            other = links[b, s, OTHER]
            if other < 0:
                continue
            j = row_of[other]
            if j <= i:  # gone, or visited from row j
                continue
            gap = outline_gap(
                raw[i, x_col], raw[i, y_col], axes[i, 0], axes[i, 1], constants[i],
                raw[j, x_col], raw[j, y_col], axes[j, 0], axes[j, 1], constants[j],
            )  # fmt: skip
            p = links[b, s, PAIR]
            was_held, was_near = flags[p, HELD], flags[p, NEAR]
            if was_held and gap > limits[RELEASE]:
                flags[p, HELD] = False
            if flags[p, HELD]:
                pass
            elif time_s - parted_s[p] <= limits[KEEP]:
                flags[p, NEAR] = True
            else:
                limit = limits[LEAVE] if was_near else limits[ENTER]
                flags[p, NEAR] = next_gap_within(gap, limit, raw, i, j, constants, columns, dt)
            if flags[p, HELD] != was_held or flags[p, NEAR] != was_near:
                rows[stopped + changed] = p
                changed += 1
    done = 0
    for c in range(moving.shape[0]):
        if moving[c] == 0:
            done += 1
    counts[DONE] = done
    counts[STOPPED] = stopped
    counts[CHANGED] = changed
    return done + stopped + changed


@njit(cache=True, nogil=True)
def integrate(
    raw: NDArray[np.float64],
    out: NDArray[np.float64],
    constants: NDArray[Any],
    columns: NDArray[np.intp],
    order: NDArray[np.intp],
    in_engine: NDArray[np.bool_],
    dt: float,
) -> None:
    """One step of every body of ``raw`` not in the engine (``in_engine[order[r]]`` False)
    under the forces :func:`step` wrote to ``out``: Chipmunk's integration of a free body
    (cpBodyUpdatePosition, then cpBodyUpdateVelocity, no gravity, damping 1), the same
    operations in the same order, so a body gets here bit for bit the state Chipmunk would
    give it. The position moves with the velocity of the step before, then the velocity
    takes the force: x += (v + 0) dt, v += (0 + f / m) dt, as Chipmunk adds its zero bias
    velocity and zero gravity (which turn a -0.0 into +0.0)."""
    x_col, y_col, a_col = columns[0], columns[1], columns[2]
    vx_col, vy_col, w_col = columns[3], columns[4], columns[5]
    fx_col, fy_col, torque_col = columns[6], columns[7], columns[8]
    for i in range(raw.shape[0]):
        if in_engine[order[i]]:
            continue
        k = constants[i]
        vx, vy, omega = raw[i, vx_col], raw[i, vy_col], raw[i, w_col]
        raw[i, x_col] = raw[i, x_col] + (vx + 0.0) * dt
        raw[i, y_col] = raw[i, y_col] + (vy + 0.0) * dt
        raw[i, a_col] = raw[i, a_col] + (omega + 0.0) * dt
        raw[i, vx_col] = vx + (0.0 + out[i, fx_col] * k.inverse_mass) * dt
        raw[i, vy_col] = vy + (0.0 + out[i, fy_col] * k.inverse_mass) * dt
        raw[i, w_col] = omega + out[i, torque_col] * k.inverse_inertia * dt


@njit(cache=True, nogil=True)
def remove_rows(
    bodies: NDArray[np.intp],
    live: int,
    row_of: NDArray[np.intp],
    order: NDArray[np.intp],
    candidate: NDArray[np.intp],
    constants: NDArray[Any],
    raw: NDArray[np.float64],
    out: NDArray[np.float64],
    rest: NDArray[np.bool_],
) -> int:
    """The rows of a space's first ``live`` bodies after ``bodies`` leave it, one by one in
    that order: the last body takes the place of each one leaving (O(1) a body, nothing
    else moves). Returns the rows left.

    ``row_of`` (body to row, -1: gone) and ``order`` (row to body) follow; so do the rows
    of the other arrays, the per-row arguments of :func:`step` and :func:`integrate` (pairs
    are kept by body, so a pair with a body gone is skipped by ``row_of``).
    """
    for b in bodies:
        r = row_of[b]
        last = live - 1
        if r != last:
            order[r] = order[last]
            row_of[order[r]] = r
            candidate[r] = candidate[last]
            constants[r] = constants[last]
            raw[r, :] = raw[last, :]
            out[r, :] = out[last, :]
            rest[r] = rest[last]
        row_of[b] = -1
        live -= 1
    return live
