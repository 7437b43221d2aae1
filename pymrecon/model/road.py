"""What lies on the road besides the vehicles: friction zones and fixed obstacles.

A :class:`FrictionZone` is a simple polygon (grass, gravel, a wet patch) with its own
tyre-road friction: a wheel whose contact point lies in it has that friction (the last
zone listed on top where zones overlap). An :class:`Obstacle` is fixed (a wall, a kerb, a
pole, a barrier): a convex polygon, a polyline of segments (of a thickness) or a circle,
with the restitution and friction of a vehicle's contact with it. The motion resolves
such contacts (Pymunk static shapes) and reports each as a secondary impact.

Coordinates are global, m, in the frame of the scenario.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pymrecon.core import zones
from pymrecon.errors import InputError
from pymrecon.model.evidence import polygon_area
from pymrecon.model.quantities import MU_MAX, check_point
from pymrecon.model.vehicle import check_finite, check_range

Point = tuple[float, float]
OBSTACLE_KINDS = ("polygon", "segments", "circle")
#: Default restitution of a vehicle's contact with an obstacle: 0.1, the restitution of
#: vehicle impacts at moderate and higher speeds (SAE 931842, "Vehicle Restitution Response
#: in Low Velocity Collisions", 1993; it falls as the impact speed rises: Monson and
#: Germane, SAE 1999-01-0097); low-speed impacts (delta-V of 3-8 km/h) reach 0.2-0.4.
OBSTACLE_RESTITUTION_DEFAULT = 0.1
#: Default friction of a vehicle's body sliding on an obstacle: 0.55, McHenry's
#: inter-vehicle (sheet metal on sheet metal) friction of SMAC-97 (SAE 970947, normal value
#: 0.55, range 0.3-1.0). No published body-on-barrier value was found: this one is
#: borrowed from vehicle-vehicle contact, and an analyst should give their own.
OBSTACLE_FRICTION_DEFAULT = 0.55
#: An obstacle spans at most this (m): the batched simulation keeps candidates 2 km apart,
#: each with its own copy of the obstacles.
OBSTACLE_EXTENT_MAX_M = 1000.0
#: A polygon's area must be at least this (m^2): less is a typing error or a line.
AREA_MIN_M2 = 1e-4


def points_of(name: str, value: object, at_least: int) -> tuple[Point, ...]:
    """At least ``at_least`` global points [[x, y], ...] (m)."""
    if not isinstance(value, (tuple, list)) or len(value) < at_least:
        raise InputError(name, f"must be a list of at least {at_least} points [x, y] in metres")
    return tuple(check_point(name, p) for p in value)


def check_simple_polygon(name: str, points: tuple[Point, ...]) -> None:
    """A simple polygon: no two edges cross, an area of at least AREA_MIN_M2."""
    n = len(points)
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # neighbours
            if _cross(points[i], points[(i + 1) % n], points[j], points[(j + 1) % n]):
                raise InputError(
                    name,
                    f"the polygon intersects itself (edge {i + 1} crosses edge {j + 1}): give "
                    "its vertices in order round it",
                )
    if abs(polygon_area(points)) < AREA_MIN_M2:
        raise InputError(name, "the polygon has no area")


def is_convex(points: tuple[Point, ...]) -> bool:
    n = len(points)
    signs = set()
    for i in range(n):
        a, b, c = points[i], points[(i + 1) % n], points[(i + 2) % n]
        cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        if abs(cross) > 1e-12:
            signs.add(cross > 0)
    return len(signs) <= 1


@dataclass(frozen=True)
class FrictionZone:
    """A simple polygon ``polygon_m`` of tyre-road friction ``mu``."""

    polygon_m: tuple[Point, ...]
    mu: float
    name: str = ""

    def __post_init__(self) -> None:
        points = points_of("polygon_m", self.polygon_m, 3)
        check_simple_polygon("polygon_m", points)
        check_finite("mu", self.mu, positive=True)
        check_range("mu", self.mu, 0.0, MU_MAX, "", "a tyre-road friction coefficient")
        if not isinstance(self.name, str):
            raise InputError("name", f"must be a string, got {self.name!r}")
        object.__setattr__(self, "polygon_m", points)
        object.__setattr__(self, "mu", float(self.mu))


@dataclass(frozen=True)
class Obstacle:
    """A fixed obstacle: ``kind`` "polygon" (``points_m`` a convex polygon), "segments"
    (``points_m`` a polyline, ``radius_m`` its half thickness) or "circle" (``points_m``
    its centre, one point, ``radius_m``); ``restitution`` and ``friction`` of a vehicle's
    contact with it."""

    kind: Literal["polygon", "segments", "circle"]
    points_m: tuple[Point, ...]
    radius_m: float = 0.0
    restitution: float = OBSTACLE_RESTITUTION_DEFAULT
    friction: float = OBSTACLE_FRICTION_DEFAULT
    name: str = ""

    def __post_init__(self) -> None:
        if self.kind not in OBSTACLE_KINDS:
            kinds = ", ".join(OBSTACLE_KINDS)
            raise InputError("kind", f"must be one of {kinds}, got {self.kind!r}")
        at_least = {"polygon": 3, "segments": 2, "circle": 1}[self.kind]
        points = points_of("points_m", self.points_m, at_least)
        if self.kind == "circle" and len(points) != 1:
            raise InputError("points_m", "a circle is one point, its centre")
        if self.kind == "polygon":
            check_simple_polygon("points_m", points)
            if not is_convex(points):
                raise InputError(
                    "points_m",
                    "an obstacle polygon must be convex: give a concave one as several convex ones",
                )
        if self.kind == "segments":
            for a, b in itertools.pairwise(points):
                if math.dist(a, b) == 0.0:
                    raise InputError("points_m", "two consecutive points are the same")
        check_range("radius_m", self.radius_m, 0.0, 100.0, "m")
        if self.kind == "circle" and self.radius_m <= 0.0:
            raise InputError("radius_m", "a circle needs a radius > 0")
        if self.kind == "polygon" and self.radius_m != 0.0:
            raise InputError("radius_m", "a polygon obstacle has no radius (its points are it)")
        xs, ys = [p[0] for p in points], [p[1] for p in points]
        extent = max(max(xs) - min(xs), max(ys) - min(ys)) + 2.0 * self.radius_m
        if extent > OBSTACLE_EXTENT_MAX_M:
            raise InputError(
                "points_m",
                f"the obstacle spans {extent:g} m: at most {OBSTACLE_EXTENT_MAX_M:g} m (give "
                "the part near the scene; the simulation keeps candidates 2 km apart)",
            )
        check_range("restitution", self.restitution, 0.0, 1.0)
        check_range("friction", self.friction, 0.0, MU_MAX)
        if not isinstance(self.name, str):
            raise InputError("name", f"must be a string, got {self.name!r}")
        object.__setattr__(self, "points_m", points)
        for f in ("radius_m", "restitution", "friction"):
            object.__setattr__(self, f, float(getattr(self, f)))

    def distance_m(self, point: Point) -> float:
        """Distance (m) from a point to the obstacle's surface (< 0 inside it)."""
        x, y = point
        if self.kind == "circle":
            cx, cy = self.points_m[0]
            return math.hypot(x - cx, y - cy) - self.radius_m
        pts = self.points_m
        edges = list(itertools.pairwise(pts))
        if self.kind == "polygon":
            edges.append((pts[-1], pts[0]))
        best = math.inf
        for (ax, ay), (bx, by) in edges:
            dx, dy = bx - ax, by - ay
            t = max(0.0, min(1.0, ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)))
            best = min(best, math.hypot(x - ax - t * dx, y - ay - t * dy))
        if self.kind == "polygon" and zones.inside(np.asarray(pts), len(pts), x, y):
            return -best
        return best - self.radius_m


#: A fixed obstacle may touch a vehicle at the impact, but reach no farther into its
#: outline than this (m): rounding of coordinates written to the micrometre.
OBSTACLE_TOUCH_M = 1.0e-6


def obstacle_overlaps(obstacle: Obstacle, corners: Sequence[Point]) -> bool:
    """Whether ``obstacle`` reaches more than OBSTACLE_TOUCH_M into the convex polygon of
    ``corners`` (a vehicle's outline, counter-clockwise): a corner inside the obstacle, a
    point of the obstacle inside the outline (a pole in the car), or an edge of the outline
    crossing the obstacle's or within its half thickness (a wall across the car)."""
    tol = OBSTACLE_TOUCH_M
    if any(obstacle.distance_m(c) < -tol for c in corners):
        return True
    if any(_inside_convex(corners, p, tol) for p in obstacle.points_m):
        return True
    core = list(obstacle.points_m)
    if obstacle.kind == "polygon":
        core.append(core[0])
    core_edges = list(itertools.pairwise(core)) or [(core[0], core[0])]
    for edge in itertools.pairwise([*corners, corners[0]]):
        for other in core_edges:
            if (
                _cross(*edge, *other, tol)
                or _segment_distance(*edge, *other) < obstacle.radius_m - tol
            ):
                return True
    return False


def _orient(a: Point, b: Point, c: Point) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _inside_convex(corners: Sequence[Point], p: Point, margin: float) -> bool:
    """Whether ``p`` lies inside a counter-clockwise convex polygon by more than ``margin``."""
    for a, b in itertools.pairwise([*corners, corners[0]]):
        if _orient(a, b, p) <= margin * math.dist(a, b):
            return False
    return True


def _cross(p: Point, q: Point, r: Point, s: Point, margin: float = 0.0) -> bool:
    """Whether segments pq and rs cross at a point inside both, each one's ends more than
    ``margin`` from the other's line."""

    def apart(a: Point, b: Point, c: Point, d: Point) -> bool:
        """c and d on either side of the line ab, each by more than the margin."""
        span = margin * math.dist(a, b)
        u, v = _orient(a, b, c), _orient(a, b, d)
        return (u > span and v < -span) or (u < -span and v > span)

    return apart(r, s, p, q) and apart(p, q, r, s)


def _segment_distance(p: Point, q: Point, r: Point, s: Point) -> float:
    """The least distance between segments pq and rs (m)."""
    if _cross(p, q, r, s):
        return 0.0

    def to_segment(x: Point, a: Point, b: Point) -> float:
        dx, dy = b[0] - a[0], b[1] - a[1]
        n2 = dx * dx + dy * dy
        t = 0.0 if n2 == 0.0 else max(0.0, min(1.0, ((x[0] - a[0]) * dx + (x[1] - a[1]) * dy) / n2))
        return math.hypot(x[0] - a[0] - t * dx, x[1] - a[1] - t * dy)

    return min(to_segment(p, r, s), to_segment(q, r, s), to_segment(r, p, q), to_segment(s, p, q))
