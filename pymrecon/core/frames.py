"""Planar rotations and the transforms between local, collision and global frames.

Angles are radians, counter-clockwise. Arrays broadcast: a vector is the last axis of
length 2, an angle the matching leading shape.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def rotate(vec: ArrayLike, angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Rotate vectors by angle (counter-clockwise): R(angle) @ vec."""
    v = np.asarray(vec, dtype=float)
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    x, y = v[..., 0], v[..., 1]
    return np.stack((c * x - s * y, s * x + c * y), axis=-1)


def local_to_global(
    point_local: ArrayLike, origin: ArrayLike, angle_rad: ArrayLike
) -> NDArray[np.float64]:
    """A point given in a frame at `origin` rotated by `angle_rad`, in the outer frame."""
    return np.asarray(origin, dtype=float) + rotate(point_local, angle_rad)


def global_to_local(
    point: ArrayLike, origin: ArrayLike, angle_rad: ArrayLike
) -> NDArray[np.float64]:
    """Inverse of :func:`local_to_global`."""
    return rotate(
        np.asarray(point, dtype=float) - np.asarray(origin, dtype=float),
        -np.asarray(angle_rad, dtype=float),
    )


def point_velocity(
    velocity: ArrayLike, yaw_rate: ArrayLike, offset: ArrayLike
) -> NDArray[np.float64]:
    """Velocity of a body point at `offset` from the CM: v + omega x r (planar)."""
    v = np.asarray(velocity, dtype=float)
    r = np.asarray(offset, dtype=float)
    w = np.asarray(yaw_rate, dtype=float)[..., None]
    return v + w * np.stack((-r[..., 1], r[..., 0]), axis=-1)


def cross2(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """z component of the planar cross product a x b."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
