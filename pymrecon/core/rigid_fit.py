"""The rigid motion of a scene that best fits simulated rest points to measured ones.

On a road whose friction is the same everywhere, turning and shifting a whole collision
(both vehicles, about the collision place) turns and shifts its motion to rest in the same
way. So a candidate's rest points tell, without another simulation, what the best collision
place and common heading turn would have given: the least-squares rigid fit of those points
to the measured ones, with the turn and shift kept inside given intervals.

Plain functions on arrays of K candidates.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Golden-section steps of the constrained turn search (the interval shrinks 0.618 per step).
TURN_SEARCH_STEPS = 40


def rotate(points: Array, turn_rad: Array) -> Array:
    """Points (K, N, 2) turned counter-clockwise by ``turn_rad`` (K,) about the origin."""
    c, s = np.cos(turn_rad)[:, None], np.sin(turn_rad)[:, None]
    x, y = points[..., 0], points[..., 1]
    return np.stack((c * x - s * y, s * x + c * y), axis=-1)


def fitted_squared_error(
    start: Array, target: Array, turn_rad: Array, shift_low: Array, shift_high: Array
) -> tuple[Array, Array]:
    """For each turn: the best shift inside [shift_low, shift_high] (K, 2) and the summed
    squared distance of the turned and shifted ``start`` points (K, N, 2) to ``target``."""
    turned = rotate(start, turn_rad)
    shift = np.clip(np.mean(target - turned, axis=1), shift_low, shift_high)
    error = np.sum((turned + shift[:, None, :] - target) ** 2, axis=(1, 2))
    return shift, error


def best_rigid_fit(
    points: Array,
    target: Array,
    pivot: Array,
    turn_low: Array,
    turn_high: Array,
    shift_low: Array,
    shift_high: Array,
) -> tuple[Array, Array, Array]:
    """The turn (rad, about ``pivot``) and shift that bring ``points`` closest to ``target``.

    ``points`` (K, N, 2), ``target`` (N, 2) or (K, N, 2), ``pivot`` (K, 2); the turn stays in
    [turn_low, turn_high] (K,) and the shift in [shift_low, shift_high] (K, 2), both of which
    must contain 0. Returns turn (K,), shift (K, 2) and the summed squared distance (K,)
    after the motion, never more than before it.
    """
    points = np.asarray(points, dtype=float)
    k = points.shape[0]
    a = points - pivot[:, None, :]
    b = np.broadcast_to(target, points.shape) - pivot[:, None, :]
    # unconstrained turn: the Procrustes angle of the centred point sets
    ac = a - a.mean(axis=1, keepdims=True)
    bc = b - b.mean(axis=1, keepdims=True)
    dot = np.sum(ac * bc, axis=(1, 2))
    cross = np.sum(ac[..., 0] * bc[..., 1] - ac[..., 1] * bc[..., 0], axis=1)
    tries = [np.zeros(k), np.clip(np.arctan2(cross, dot), turn_low, turn_high)]
    # a shift at its bound couples it to the turn: search the turn interval as well
    lo, hi = np.array(turn_low, dtype=float), np.array(turn_high, dtype=float)
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    f1 = fitted_squared_error(a, b, x1, shift_low, shift_high)[1]
    f2 = fitted_squared_error(a, b, x2, shift_low, shift_high)[1]
    for _ in range(TURN_SEARCH_STEPS):
        left = f1 <= f2  # the minimum is in [lo, x2], else in [x1, hi]
        lo, hi = np.where(left, lo, x1), np.where(left, x2, hi)
        x1, x2 = (
            np.where(left, hi - ratio * (hi - lo), x2),
            np.where(left, x1, lo + ratio * (hi - lo)),
        )
        fx = fitted_squared_error(a, b, np.where(left, x1, x2), shift_low, shift_high)[1]
        f1, f2 = np.where(left, fx, f2), np.where(left, f1, fx)
    # the search's end, and the interval's ends exactly (where a bound holds the best turn)
    tries += [
        (lo + hi) / 2.0,
        np.asarray(turn_low, dtype=float),
        np.asarray(turn_high, dtype=float),
    ]
    best_turn = tries[0]
    best_shift, best_error = fitted_squared_error(a, b, best_turn, shift_low, shift_high)
    for turn in tries[1:]:
        shift, error = fitted_squared_error(a, b, turn, shift_low, shift_high)
        better = error < best_error
        best_turn = np.where(better, turn, best_turn)
        best_shift = np.where(better[:, None], shift, best_shift)
        best_error = np.where(better, error, best_error)
    return best_turn, best_shift, best_error
