"""The vehicles of a space as Pymunk bodies and shapes, and the pairs of them that may touch.

Every pair of bodies of the same candidate may touch. A *held* pair is a crash pair: at the
instant of impact its anchored outlines overlap (the overlap stands for the crush) and the
analytic impulse is the crash, so Pymunk must not resolve that contact again; the step
kernel (pymrecon.core.kernel.step) releases the pair once the outlines are more than
RELEASE_GAP_M apart. Any other contact is Pymunk's: a body and its shape are in the space
while any of its released pairs is *near* (the kernel's gap test, which never exceeds the
true distance), so Pymunk sees every contact it would see with the shapes always present,
and pays for none of the others. A body out of the space moves as a free Chipmunk body
would, integrated by the step kernel (pymrecon.core.kernel.integrate, bit for bit
Chipmunk's integration). With a third body near, both shapes of a held pair can be
present: a shape filter group shared by the two (cleared at release) keeps Pymunk from
colliding them.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import pymunk
from numpy.typing import NDArray

from pymrecon.core import kernel
from pymrecon.model.road import Obstacle
from pymrecon.model.vehicle import Vehicle
from pymrecon.motion.pymunk import chipmunk
from pymrecon.motion.pymunk.motion_model import BodyStart

#: Allowed penetration of Pymunk contacts, m (Pymunk's default 0.1 would be 10 cm).
COLLISION_SLOP_M = 1e-4
#: Iterations of Chipmunk's contact solver a step (its default 10). Where one body has two
#: contacts at once (a car pinned between two others) the Gauss-Seidel solution with 10
#: depends on the order Chipmunk takes the contacts in, which the other candidates of a
#: batch change: a rest moved by 0.5 mm between a batch and alone. With 30 the two agree
#: within 1e-7 m, for no measurable cost (contacts are few).
SOLVER_ITERATIONS = 30
#: Gap (m) between the outlines of a crash pair at which its contact goes to Pymunk.
RELEASE_GAP_M = 1e-6
#: Steps Chipmunk keeps a contact's impulses after it ends (its collision persistence, 3:
#: it starts from them should the pair touch again within them). A pair stays near one
#: step longer, so its bodies never leave the space while the contact may resume.
CONTACT_PERSISTENCE = 3
#: A pair's bodies are in the space from the step that would bring its outlines within
#: this gap, m. Chipmunk makes a contact of two polygons only where
#: they overlap (cpCollision.c, poly2poly: distance <= 0) after the step has moved them,
#: which the kernel predicts exactly for bodies out of the space, and for bodies in it to
#: within Chipmunk's bias correction of an overlap with a third body (about 1 % of that
#: overlap a step at 2 ms: well under 0.1 mm) ...
ENTER_GAP_M = 0.001
#: ... until the step that leaves them more than this apart, m.
LEAVE_GAP_M = 0.002
VEHICLE_COLLISION_TYPE = 1
#: A vehicle's Pymunk body and shape.
Made = tuple[pymunk.Body, pymunk.Shape]
OBSTACLE_COLLISION_TYPE = 2


def limits(dt: float) -> NDArray[np.float64]:
    """The kernel's ``limits`` (pymrecon.core.kernel: RELEASE, ENTER, LEAVE, KEEP) for steps
    of ``dt`` s."""
    return np.array([RELEASE_GAP_M, ENTER_GAP_M, LEAVE_GAP_M, (CONTACT_PERSISTENCE + 1) * dt])


def candidate_pairs(
    candidates: int, bodies_each: int, held: Sequence[tuple[int, int]]
) -> tuple[list[tuple[int, int]], list[bool]]:
    """Every pair (i, j), i < j, of the bodies of each candidate (candidate c has bodies
    c * bodies_each to c * bodies_each + bodies_each - 1), candidate by candidate, and
    whether each is held (``held``: pairs of indices within a candidate)."""
    local = list(itertools.combinations(range(bodies_each), 2))
    held_local = {(min(a, b), max(a, b)) for a, b in held}
    unknown = held_local - set(local)
    if unknown:
        raise ValueError(f"held pairs {sorted(unknown)} are not pairs of {bodies_each} bodies")
    pairs, flags = [], []
    for c in range(candidates):
        base = c * bodies_each
        for a, b in local:
            pairs.append((base + a, base + b))
            flags.append((a, b) in held_local)
    return pairs, flags


@dataclass(frozen=True)
class SecondaryImpact:
    """A contact that Pymunk's solver resolved (not the crash contact, which is held).

    ``impulse_ns`` is the magnitude of the sum, over the contact's steps, of the impulse
    Pymunk's solver applied to the first body (normal and friction; equal and opposite on
    the other): the momentum the contact moved between them. Pymunk's correction of an
    overlap moves bodies apart without an impulse and is not in it."""

    time_s: float  #: the step at which the contact began, s
    bodies: tuple[int, int]  #: the two bodies (indices into the simulation's starts), i < j
    impulse_ns: float  #: magnitude of the total contact impulse over the contact, N s
    end_time_s: float = math.nan  #: the step at which it ended (nan: not before the end), s


class VehiclePairs:
    """The bodies of a space, the pairs of them that may touch and their shapes in Pymunk.

    ``bodies`` gives each body's Pymunk body and shape, or a function of no argument that
    makes them (:func:`add_vehicle`), called when the body first joins the space (a body
    that never comes near another is never made: the kernel integrates it);
    :meth:`body` gives them, made. ``pairs`` (body indices) are the pairs that may touch
    and ``held`` which of them are held. :attr:`links` (B, K, 2) gives each body's
    partners and the index of the pair it forms with each (-1: none), :attr:`flags` (P, 2)
    the pairs' held and near flags (also as the views :attr:`held` and :attr:`near`),
    :attr:`parted_s` when each pair's last contact ended and :attr:`in_engine` the bodies
    in the space: the step kernel's arguments. With
    ``filter_held``, the two shapes of a held pair share a shape filter group until the
    pair is released (held pairs must then be disjoint). With ``report``, every contact is
    recorded as a :class:`SecondaryImpact` (:attr:`impacts`), its impulse summed after each
    solve; else only the time each contact begins (:attr:`secondary_times`, recorded
    either way). With ``always`` every shape is in the collision detection from the start
    (a scene with obstacles: a vehicle may strike one whatever its gaps to the others);
    the held pairs must then be filtered (``filter_held``).
    """

    def __init__(
        self,
        space: pymunk.Space,
        bodies: Sequence[Made | Callable[[], Made]],
        pairs: Sequence[tuple[int, int]],
        held: Sequence[bool] | bool,
        *,
        filter_held: bool = False,
        report: bool = False,
        always: bool = False,
    ) -> None:
        self.space = space
        #: each body's Pymunk body and shape, once made
        self.bodies: list[Made | None] = [b if isinstance(b, tuple) else None for b in bodies]
        self._makers = [None if isinstance(b, tuple) else b for b in bodies]
        n = len(self.bodies)
        self._group = [0] * n  #: each shape's filter group (a held pair's, until released)
        self.pair_bodies = np.array(pairs, dtype=np.intp).reshape(-1, 2)
        npairs = len(self.pair_bodies)
        self.flags = np.zeros((npairs, 2), dtype=bool)  #: (held, near) of each pair
        self.held = self.flags[:, kernel.HELD]  #: crash contact still ignored
        self.near = self.flags[:, kernel.NEAR]  #: the pair's bodies in the space
        #: when each pair's last contact ended, s (-inf: never touched; inf: touching)
        self.parted_s = np.full(npairs, -np.inf)
        self.held[:] = held
        degree = np.bincount(self.pair_bodies.ravel(), minlength=n) if npairs else np.zeros(n)
        slots = max(1, int(degree.max(initial=0)))
        self.links = np.full((n, slots, 2), -1, dtype=np.intp)  #: (other body, pair)
        used = np.zeros(n, dtype=np.intp)
        for p, (a, b) in enumerate(self.pair_bodies.tolist()):
            for x, y in ((a, b), (b, a)):
                self.links[x, used[x]] = (y, p)
                used[x] += 1
        # Python's own bookkeeping, in lists (cheaper than numpy scalars one by one)
        self._pair_list: list[tuple[int, int]] = [(a, b) for a, b in self.pair_bodies.tolist()]
        self._pairs_of: list[list[int]] = [[] for _ in range(n)]  #: the pairs of each body
        for p, (a, b) in enumerate(self._pair_list):
            self._pairs_of[a].append(p)
            self._pairs_of[b].append(p)
        self._counted = [False] * npairs  #: near pairs counted in _near_pairs
        self._near_pairs = [0] * n  #: near released pairs of each body
        #: body and shape in the space (the step kernel's in_engine)
        self.in_engine = np.zeros(n, dtype=bool)
        #: the bodies in the space, in Chipmunk's order (that of its batched reads)
        self.engine: list[int] = []
        #: bodies that joined the space since the caller last cleared this (their state is
        #: the caller's to set)
        self.entered: list[int] = []
        self._grouped = [False] * npairs  #: held pair with a filter group
        self._always = always
        if filter_held:
            self._group_held()
        self.secondary_times: list[float] = []
        self.impacts: list[SecondaryImpact] = []
        self._open: dict[tuple[int, int], tuple[float, float, float]] = {}
        self._index = {made[1]: i for i, made in enumerate(self.bodies) if made is not None}
        self._pair_of = {pair: p for p, pair in enumerate(self._pair_list)}
        if always:
            for i in range(n):
                self._join(i)
        self.clock = np.zeros(1)  #: the time of the step being taken, s
        if report:
            space.on_collision(
                VEHICLE_COLLISION_TYPE,
                VEHICLE_COLLISION_TYPE,
                begin=self._begin_report,
                post_solve=self._post_solve,
                separate=self._separate,
            )
        else:
            space.on_collision(
                VEHICLE_COLLISION_TYPE,
                VEHICLE_COLLISION_TYPE,
                begin=self._begin,
                separate=self._part,
            )

    def _group_held(self) -> None:
        held = self.pair_bodies[self.held]
        if len(np.unique(held)) != held.size:
            raise ValueError("held pairs must not share a body (a shape has one filter group)")
        for p in np.flatnonzero(self.held).tolist():
            for b in self._pair_list[p]:
                self._set_group(b, p + 1)
            self._grouped[p] = True

    def _set_group(self, body: int, group: int) -> None:
        self._group[body] = group
        made = self.bodies[body]
        if made is not None:
            made[1].filter = made[1].filter._replace(group=group)

    def body(self, i: int) -> Made:
        """Body i's Pymunk body and shape (made now if not yet)."""
        made = self.bodies[i]
        if made is None:
            maker = self._makers[i]
            assert maker is not None
            made = self.bodies[i] = maker()
            self._makers[i] = None
            self._index[made[1]] = i
            if self._group[i]:
                made[1].filter = made[1].filter._replace(group=self._group[i])
        return made

    # contact callbacks (they record, and change nothing of the physics)
    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self.secondary_times.append(float(self.clock[0]))
        self.parted_s[self._pair_of[self._key(arbiter)[0]]] = np.inf

    def _part(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self.parted_s[self._pair_of[self._key(arbiter)[0]]] = self.clock[0]

    def _key(self, arbiter: pymunk.Arbiter) -> tuple[tuple[int, int], float]:
        """The bodies (i < j) of a contact, and the sign that turns an impulse on the
        arbiter's first shape's body into one on body i."""
        a, b = (self._index[s] for s in arbiter.shapes)
        return ((a, b), 1.0) if a < b else ((b, a), -1.0)

    def _begin_report(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self._begin(arbiter, space, data)
        key, _ = self._key(arbiter)
        self._close(key)  # a contact that begins again without separating is a new one
        self._open[key] = (float(self.clock[0]), 0.0, 0.0)

    def _post_solve(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        key, sign = self._key(arbiter)
        if key in self._open:
            start, jx, jy = self._open[key]
            impulse = arbiter.total_impulse
            self._open[key] = (start, jx + sign * impulse.x, jy + sign * impulse.y)

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self._part(arbiter, space, data)
        self._close(self._key(arbiter)[0], float(self.clock[0]))

    def _close(self, key: tuple[int, int], end: float = math.nan) -> None:
        if key in self._open:
            start, jx, jy = self._open.pop(key)
            self.impacts.append(SecondaryImpact(start, key, math.hypot(jx, jy), end))

    def finish(self) -> tuple[SecondaryImpact, ...]:
        """Every recorded contact by its start (those still open end at nan)."""
        for key in list(self._open):
            self._close(key)
        return tuple(sorted(self.impacts, key=lambda c: (c.time_s, c.bodies)))

    # what the kernel's events change
    def update(self, pairs: Sequence[int], row_of: NDArray[np.intp]) -> None:
        """Pairs whose held or near flags the kernel changed, in the order it visited them:
        a released pair loses its filter group; each pair's shapes join or leave the space,
        the body of the lower row first."""
        for p in pairs:
            a, b = self._pair_list[p]
            if row_of[a] > row_of[b]:
                a, b = b, a
            if self._grouped[p] and not self.held[p]:
                for body in (a, b):
                    self._set_group(body, 0)
                self._grouped[p] = False
            near = bool(self.near[p])
            if near != self._counted[p]:
                self._counted[p] = near
                for body in (a, b):
                    self._near_pairs[body] += 1 if near else -1
                    self._show(body)

    def _show(self, body: int) -> None:
        """The body and its shape in the space exactly while it has a near pair (always,
        with ``always``)."""
        wanted = self._always or self._near_pairs[body] > 0
        if wanted != self.in_engine[body]:
            self._join(body) if wanted else self._leave(body)

    def _join(self, i: int) -> None:
        self.space.add(*self.body(i))
        self.in_engine[i] = True
        self.engine.append(i)  # cpSpaceAddBody: at the end of the body array
        self.entered.append(i)

    def _leave(self, i: int) -> None:
        self.space.remove(*self.body(i))
        self.in_engine[i] = False
        if chipmunk.removal_mirrored():  # cpArrayDeleteObj: the last body takes its place
            r = self.engine.index(i)
            self.engine[r] = self.engine[-1]
            self.engine.pop()
        else:
            self.engine = chipmunk.space_order(self.space, self.space_bodies()).tolist()
        if i in self.entered:
            self.entered.remove(i)

    def space_bodies(self) -> list[pymunk.Body | None]:
        """Each body's Pymunk body (None: not made)."""
        return [None if made is None else made[0] for made in self.bodies]

    def stop(self, bodies: Sequence[int]) -> None:
        """Hold these bodies of the space still (they came to rest)."""
        for i in bodies:
            body = self.body(i)[0]
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0

    def remove(self, bodies: Sequence[int]) -> None:
        """Take these bodies and their shapes out of the space where present (in this
        order); their pairs are gone, and a partner left with no near pair leaves it too."""
        for i in bodies:
            if self.in_engine[i]:
                self._leave(i)
        gone = set(bodies)
        for i in bodies:
            for p in self._pairs_of[i]:
                if self._counted[p]:
                    self._counted[p] = False
                    for other in self._pair_list[p]:
                        self._near_pairs[other] -= 1
                        if other not in gone:
                            self._show(other)


@dataclass(frozen=True)
class ObstacleImpact:
    """A vehicle's contact with a fixed obstacle (pymrecon.model.road.Obstacle), resolved
    by Pymunk: when it began and ended, the body and the obstacle (indices into the starts
    and the scene's obstacles), the magnitude of the summed impulse on the body (N s) and
    the first contact point (m, the scenario's frame)."""

    time_s: float
    body: int
    obstacle: int
    impulse_ns: float
    point_m: tuple[float, float]
    end_time_s: float = math.nan


def add_obstacles(
    space: pymunk.Space,
    obstacles: Sequence[Obstacle],
    offset: tuple[float, float],
    category: int = 1,
) -> list[pymunk.Shape]:
    """The obstacles as static shapes of the space, ``offset`` metres away, colliding with
    the shapes of filter category ``category`` only. A shape's elasticity and friction are
    its obstacle's restitution and friction, and :func:`obstacle_contact` makes them the
    contact's own (Chipmunk would multiply them by the vehicle's)."""
    body = space.static_body
    shapes: list[pymunk.Shape] = []
    ox, oy = offset
    for n, ob in enumerate(obstacles):
        points = [(x + ox, y + oy) for x, y in ob.points_m]
        if ob.kind == "polygon":
            made = [pymunk.Poly(body, points)]
        elif ob.kind == "circle":
            made = [pymunk.Circle(body, ob.radius_m, points[0])]
        else:
            made = [pymunk.Segment(body, a, b, ob.radius_m) for a, b in itertools.pairwise(points)]
            for k, segment in enumerate(made):  # a polyline: no catching on its joints
                before = points[k - 1] if k > 0 else points[k]
                after = points[k + 2] if k + 2 < len(points) else points[k + 1]
                segment.set_neighbors(before, after)
        for shape in made:
            shape.elasticity = ob.restitution
            shape.friction = ob.friction
            shape.collision_type = OBSTACLE_COLLISION_TYPE
            shape.filter = pymunk.ShapeFilter(categories=category, mask=category)
            shape.obstacle_index = n  # type: ignore[attr-defined]
        shapes.extend(made)
    space.add(*shapes)
    return shapes


def obstacle_contact(arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
    """Before each solve of a vehicle-obstacle contact: its restitution and friction are
    the obstacle's."""
    obstacle = _vehicle_and_obstacle(arbiter)[1]
    arbiter.restitution = obstacle.elasticity
    arbiter.friction = obstacle.friction


def _vehicle_and_obstacle(arbiter: pymunk.Arbiter) -> tuple[pymunk.Shape, pymunk.Shape]:
    """The vehicle's and the obstacle's shape of a contact (in whichever order it has them)."""
    a, b = arbiter.shapes
    return (a, b) if b.collision_type == OBSTACLE_COLLISION_TYPE else (b, a)


class ObstacleContacts:
    """Records every vehicle-obstacle contact of a space as an :class:`ObstacleImpact`
    (with ``report``), and gives each its obstacle's restitution and friction."""

    def __init__(
        self,
        space: pymunk.Space,
        index: dict[pymunk.Shape, int],
        clock: NDArray[np.float64],
        offset: tuple[float, float] = (0.0, 0.0),
        report: bool = False,
    ) -> None:
        self._index, self._clock, self._offset = index, clock, offset
        self._open: dict[tuple[int, int], list[Any]] = {}
        self.impacts: list[ObstacleImpact] = []
        if report:
            space.on_collision(
                VEHICLE_COLLISION_TYPE,
                OBSTACLE_COLLISION_TYPE,
                begin=self._begin,
                pre_solve=obstacle_contact,
                post_solve=self._post_solve,
                separate=self._separate,
            )
        else:
            space.on_collision(
                VEHICLE_COLLISION_TYPE, OBSTACLE_COLLISION_TYPE, pre_solve=obstacle_contact
            )

    def _key(self, arbiter: pymunk.Arbiter) -> tuple[int, int]:
        vehicle, obstacle = _vehicle_and_obstacle(arbiter)
        return self._index[vehicle], int(obstacle.obstacle_index)

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        key = self._key(arbiter)
        self._close(key)
        points = arbiter.contact_point_set.points
        p = points[0].point_b if points else arbiter.shapes[0].body.position
        point = (float(p.x) - self._offset[0], float(p.y) - self._offset[1])
        self._open[key] = [float(self._clock[0]), 0.0, 0.0, point]

    def _post_solve(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        entry = self._open.get(self._key(arbiter))
        if entry is not None:
            impulse = arbiter.total_impulse
            entry[1] += impulse.x
            entry[2] += impulse.y

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self._close(self._key(arbiter), float(self._clock[0]))

    def _close(self, key: tuple[int, int], end: float = math.nan) -> None:
        entry = self._open.pop(key, None)
        if entry is not None:
            start, jx, jy, point = entry
            self.impacts.append(
                ObstacleImpact(start, key[0], key[1], math.hypot(jx, jy), point, end)
            )

    def finish(self) -> tuple[ObstacleImpact, ...]:
        """Every recorded contact by its start (those still open end at nan)."""
        for key in list(self._open):
            self._close(key)
        return tuple(sorted(self.impacts, key=lambda c: (c.time_s, c.body, c.obstacle)))


def new_space() -> pymunk.Space:
    """A space for vehicles in plan view: no gravity, a contact slop of 0.1 mm, the contact
    solver's :data:`SOLVER_ITERATIONS`."""
    space = pymunk.Space()
    space.collision_slop = COLLISION_SLOP_M
    space.iterations = SOLVER_ITERATIONS
    space.gravity = (0.0, 0.0)
    return space


def add_vehicle(
    space: pymunk.Space,
    start: BodyStart,
    offset: tuple[float, float],
    restitution: float,
    friction: float,
    exact: bool = False,
) -> tuple[pymunk.Body, pymunk.Shape]:
    """A vehicle's polygon body (explicit mass and moment, a massless shape) at its start
    state, placed ``offset`` metres away, its shape the start's crushed outline where it
    has one. Body and shape join the space while the body may touch another
    (:class:`VehiclePairs`); until then the step kernel integrates the body
    (pymrecon.core.kernel.integrate).

    Chipmunk multiplies the two shapes' restitution and friction for their contact. With
    ``exact`` each shape carries the square roots, so the contact of two vehicles has
    restitution ``restitution`` and friction ``friction``; without it (the paper's rigid
    model as it has always run here) the contact has their squares."""
    vehicle = start.vehicle
    body = pymunk.Body(vehicle.mass_kg, vehicle.yaw_inertia_kgm2)
    x, y, angle, vx, vy, omega = start_state(start, offset)
    body.position = (x, y)
    body.angle = angle
    body.velocity = (vx, vy)
    body.angular_velocity = omega
    outline = (
        _outline(vehicle)
        if start.outline_m is None
        else [(float(x), float(y)) for x, y in start.outline_m]
    )
    shape = pymunk.Poly(body, outline)
    shape.elasticity = math.sqrt(float(restitution)) if exact else float(restitution)
    shape.friction = math.sqrt(float(friction)) if exact else float(friction)
    shape.collision_type = VEHICLE_COLLISION_TYPE
    return body, shape


def start_state(
    start: BodyStart, offset: tuple[float, float]
) -> tuple[float, float, float, float, float, float]:
    """A body's x, y, angle, vx, vy, omega at its start, placed ``offset`` metres away (the
    steppers' state, pymrecon.motion.pymunk.stepper)."""
    return (
        float(start.position_m[0] + offset[0]),
        float(start.position_m[1] + offset[1]),
        float(start.heading_rad),
        float(start.velocity_mps[0]),
        float(start.velocity_mps[1]),
        float(start.yaw_rate_radps),
    )


@cache
def _outline(vehicle: Vehicle) -> list[tuple[float, float]]:
    return [(x, y) for x, y in vehicle.outline_local().tolist()]
