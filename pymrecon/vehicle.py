"""Vehicle specification: an immutable, validated description of one vehicle."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from pymrecon.core import outline, tyres
from pymrecon.errors import InputError


def check_finite(name: str, value: float, *, positive: bool = False, nonneg: bool = False) -> None:
    """Raise InputError unless ``value`` is a finite real number (and > 0 / >= 0)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(name, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise InputError(name, f"must be finite, got {value!r}")
    if positive and value <= 0:
        raise InputError(name, f"must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise InputError(name, f"must be >= 0, got {value!r}")


@dataclass(frozen=True)
class Vehicle:
    """A rigid vehicle in plan view. Lengths in m, mass in kg, inertia in kg m^2.

    The outline is a rectangle; the CM lies on its centre line ``cm_to_front_axle_m``
    behind the front axle. ``front_overhang_m`` (front axle to front bumper) defaults to
    half of length minus wheelbase. Aerodynamic defaults are the paper's (Genta, 1997).
    """

    mass_kg: float
    yaw_inertia_kgm2: float
    length_m: float
    width_m: float
    cm_to_front_axle_m: float
    cm_to_rear_axle_m: float
    front_track_m: float
    rear_track_m: float
    front_overhang_m: float | None = None
    drag_cx: float = 0.3
    drag_cy: float = 0.8
    yaw_moment_cmz: float = 0.2
    frontal_area_m2: float = 2.0
    name: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "name" or getattr(self, f.name) is None:
                continue
            value = getattr(self, f.name)
            nonneg = f.name in ("drag_cx", "drag_cy", "yaw_moment_cmz", "front_overhang_m")
            check_finite(f.name, value, positive=not nonneg, nonneg=nonneg)
        if self.front_overhang_m is None:
            object.__setattr__(self, "front_overhang_m", 0.5 * (self.length_m - self.wheelbase_m))
        if self.wheelbase_m + self.front_overhang_m > self.length_m + 1e-9:
            if self.wheelbase_m > self.length_m:
                raise InputError(
                    "cm_to_front_axle_m",
                    f"the wheelbase ({self.wheelbase_m:g} m) is longer than the vehicle "
                    f"({self.length_m:g} m): the axles lie outside the outline",
                )
            raise InputError(
                "front_overhang_m",
                f"wheelbase + front overhang ({self.wheelbase_m + self.front_overhang_m:g} m) "
                f"exceeds the length ({self.length_m:g} m): the rear axle lies outside the outline",
            )
        for name in ("front_track_m", "rear_track_m"):
            if getattr(self, name) > self.width_m + 1e-9:
                raise InputError(
                    name,
                    f"{getattr(self, name):g} m is wider than the vehicle ({self.width_m:g} m): "
                    "the wheels lie outside the outline",
                )

    @classmethod
    def from_radius_of_gyration(cls, radius_of_gyration_m: float, **kwargs: float | str) -> Vehicle:
        """Build a vehicle from its yaw radius of gyration r_zz (J = m r_zz^2)."""
        check_finite("radius_of_gyration_m", radius_of_gyration_m, positive=True)
        mass = kwargs["mass_kg"]
        check_finite("mass_kg", mass, positive=True)  # type: ignore[arg-type]
        return cls(yaw_inertia_kgm2=float(mass) * radius_of_gyration_m**2, **kwargs)  # type: ignore[arg-type]

    # Derived geometry ----------------------------------------------------------------
    @property
    def wheelbase_m(self) -> float:
        return self.cm_to_front_axle_m + self.cm_to_rear_axle_m

    @property
    def radius_of_gyration_m(self) -> float:
        return math.sqrt(self.yaw_inertia_kgm2 / self.mass_kg)

    @property
    def cm_to_front_m(self) -> float:
        """CM to front bumper."""
        return self.cm_to_front_axle_m + float(self.front_overhang_m)  # type: ignore[arg-type]

    @property
    def cm_to_rear_m(self) -> float:
        """CM to rear bumper."""
        return self.length_m - self.cm_to_front_m

    @property
    def half_width_m(self) -> float:
        return 0.5 * self.width_m

    @property
    def perimeter_m(self) -> float:
        return outline.perimeter_length(self.cm_to_front_m, self.cm_to_rear_m, self.half_width_m)

    def outline_local(self) -> NDArray[np.float64]:
        """Corners of the outline, local frame, counter-clockwise (4, 2)."""
        return outline.outline_vertices(self.cm_to_front_m, self.cm_to_rear_m, self.half_width_m)

    def wheels_local(self) -> NDArray[np.float64]:
        """Wheel contact points, local frame: FL, FR, RL, RR (4, 2)."""
        return tyres.wheel_positions(
            self.cm_to_front_axle_m, self.cm_to_rear_axle_m, self.front_track_m, self.rear_track_m
        )

    def markers_local(self) -> NDArray[np.float64]:
        """The two opposed marker points whose rest positions are the evidence:
        the centres of the front and of the rear face (2, 2)."""
        return np.array([[self.cm_to_front_m, 0.0], [-self.cm_to_rear_m, 0.0]])

    def part_point(self, perimeter_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Collided point and outward normal at a perimeter coordinate, local frame."""
        return outline.perimeter_point(
            perimeter_s, self.cm_to_front_m, self.cm_to_rear_m, self.half_width_m
        )

    def part_from_face(self, face: str, offset_m: float) -> float:
        """Perimeter coordinate of a point given as a face and an offset from its middle."""
        return outline.face_offset_to_perimeter(
            face, offset_m, self.cm_to_front_m, self.cm_to_rear_m, self.half_width_m
        )

    def face_of_part(self, perimeter_s: float) -> tuple[str, float]:
        return outline.perimeter_to_face_offset(
            perimeter_s, self.cm_to_front_m, self.cm_to_rear_m, self.half_width_m
        )
