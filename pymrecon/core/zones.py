"""Friction zones of the road: polygons with their own tyre-road friction, engine-free.

A scene's zones (grass, gravel, a wet patch) are packed once into three arrays
(:func:`pack`): the vertices ``points`` (Z, V, 2) of each polygon (padded), their number
``sizes`` (Z,) and each zone's friction ``mu`` (Z,). A wheel's friction is that of the
last zone listed that holds its contact point (later zones lie over earlier ones), else
the road's; the kernel (pymrecon.core.kernel.step) finds it each step, compiled
(:func:`wheel_grip`), and :func:`grip_reference` is the readable numpy statement that
the tests hold it to.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pymrecon.core.jit import njit

Array = NDArray[np.float64]


def pack(
    polygons: Sequence[Sequence[tuple[float, float]]], mu: Sequence[float]
) -> tuple[Array, NDArray[np.intp], Array]:
    """The kernel's zone arrays of these polygons (each a sequence of (x, y), m) with these
    frictions: ``points`` (Z, V, 2), ``sizes`` (Z,), ``mu`` (Z,). No zones: Z = 0."""
    z = len(polygons)
    v = max((len(p) for p in polygons), default=1)
    points = np.zeros((z, v, 2))
    sizes = np.zeros(z, dtype=np.intp)
    for i, polygon in enumerate(polygons):
        points[i, : len(polygon)] = polygon
        sizes[i] = len(polygon)
    return points, sizes, np.asarray(mu, dtype=float).reshape(z)


@njit(cache=True, nogil=True)
def inside(points: Array, size: int, x: float, y: float) -> bool:
    """Whether (x, y) lies inside the polygon of the first ``size`` vertices of ``points``
    (even-odd crossings of a ray towards +x; a point on an edge may fall either way)."""
    hit = False
    j = size - 1
    for i in range(size):
        xi, yi = points[i, 0], points[i, 1]
        xj, yj = points[j, 0], points[j, 1]
        if (yi > y) != (yj > y) and x < xi + (y - yi) * (xj - xi) / (yj - yi):
            hit = not hit
        j = i
    return hit


@njit(cache=True, nogil=True)
def wheel_grip(
    k: Any,
    x: float,
    y: float,
    cos: float,
    sin: float,
    points: Array,
    sizes: NDArray[np.intp],
    mu: Array,
    grip: Array,
) -> None:
    """Each wheel's friction over the road's (``grip`` (4,), written) for a body of record
    ``k`` (its ``wheels`` and road friction ``mu``) at (x, y), heading (cos, sin)."""
    for w in range(4):
        grip[w] = 1.0
        wx, wy = k.wheels[w, 0], k.wheels[w, 1]
        px = x + cos * wx - sin * wy
        py = y + sin * wx + cos * wy
        for z in range(sizes.shape[0] - 1, -1, -1):  # the last zone lies on top
            if inside(points[z], sizes[z], px, py):
                grip[w] = mu[z] / k.mu
                break


def grip_reference(
    k: NDArray[Any], position: Array, angle: Array, polygons: Sequence[Any], mu: Sequence[float]
) -> Array:
    """(N, 4) each wheel's friction over the road's for N bodies (records ``k``) at
    ``position`` (N, 2), ``angle`` (N,): the even-odd test of :func:`inside`, in numpy."""
    wheels = k["wheels"]
    turn = np.exp(1j * np.asarray(angle))
    points = (position[:, 0] + 1j * position[:, 1])[:, None] + (
        wheels[..., 0] + 1j * wheels[..., 1]
    ) * turn[:, None]
    grip = np.ones(points.shape)
    assigned = np.zeros(points.shape, dtype=bool)
    for polygon, zone_mu in reversed(list(zip(polygons, mu, strict=True))):
        poly = np.asarray(polygon, dtype=float)
        px, py = points.real[..., None], points.imag[..., None]
        xi, yi = poly[:, 0], poly[:, 1]
        xj, yj = np.roll(xi, 1), np.roll(yi, 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            cross = ((yi > py) != (yj > py)) & (px < xi + (py - yi) * (xj - xi) / (yj - yi))
        hit = (np.count_nonzero(cross, axis=-1) % 2 == 1) & ~assigned
        grip[hit] = (zone_mu / k["mu"][:, None] * np.ones(points.shape))[hit]
        assigned |= hit
    return grip
