"""Shared drawing pieces: colours, vehicle outlines with wheels, poses from evidence."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from pymrecon.core.frames import local_to_global
from pymrecon.scenario import RestEvidence
from pymrecon.vehicle import Vehicle

Vec = NDArray[np.float64]

#: Simulated vehicles (A blue, B red, as in the paper's figures) and their light twins
#: for the measured rest positions.
COLOURS = ("#1f5fbf", "#c0392b")
LIGHT_COLOURS = ("#a9c8f0", "#f3b6ae")
WHEEL_COLOUR = "#222222"
WHEEL_SIZE_M = (0.62, 0.22)  # length, width of a drawn tyre


def body_polygon(vehicle: Vehicle, position: Vec, heading: float) -> Vec:
    """Outline corners in the global frame (4, 2)."""
    return local_to_global(vehicle.outline_local(), position, heading)


def wheel_polygons(vehicle: Vehicle, position: Vec, heading: float) -> Vec:
    """Tyre rectangles in the global frame (4 wheels, 4 corners, 2)."""
    half_l, half_w = 0.5 * WHEEL_SIZE_M[0], 0.5 * WHEEL_SIZE_M[1]
    box = np.array([[half_l, -half_w], [half_l, half_w], [-half_l, half_w], [-half_l, -half_w]])
    local = vehicle.wheels_local()[:, None, :] + box[None, :, :]
    return local_to_global(local, position, heading)


def pose_from_evidence(vehicle: Vehicle, evidence: RestEvidence) -> tuple[Vec, float]:
    """CM position and heading that put the two markers on the measured points.

    The markers lie on the vehicle's x axis, so the heading is the direction from the rear
    marker to the front marker, and the CM sits ``cm_to_front_m`` behind the front one.
    """
    front = np.asarray(evidence.front_m, dtype=float)
    rear = np.asarray(evidence.rear_m, dtype=float)
    heading = math.atan2(front[1] - rear[1], front[0] - rear[0])
    cm = front - vehicle.cm_to_front_m * np.array([math.cos(heading), math.sin(heading)])
    return cm, heading
