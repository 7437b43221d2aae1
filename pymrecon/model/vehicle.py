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


def check_range(
    name: str, value: float, low: float, high: float, unit: str = "", what: str = ""
) -> None:
    """Raise InputError unless ``value`` is a finite number within [low, high]; the message
    states the limits (and ``what`` they are, e.g. "no road vehicle is faster")."""
    check_finite(name, value)
    if not low <= value <= high:
        units = f" {unit}" if unit else ""
        why = f" ({what})" if what else ""
        raise InputError(
            name, f"must be within [{low:g}, {high:g}]{units}{why}, got {value:g}{units}"
        )


#: Physical limits of a vehicle (kg, m): an e-scooter to a laden road train (the model
#: treats any vehicle as one rigid body: articulation is not modelled).
MASS_RANGE_KG = (10.0, 200000.0)
LENGTH_RANGE_M = (0.5, 60.0)
WIDTH_RANGE_M = (0.3, 4.0)
#: Drag and yaw-moment coefficients at most this (ordinary vehicles: 0.2 to 1.5).
COEFFICIENT_MAX = 5.0
FRONTAL_AREA_MAX_M2 = 50.0
#: The yaw radius of gyration is at least this fraction of the length (cars: about 0.28).
GYRATION_MIN_FRACTION = 0.1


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
        if not isinstance(self.name, str):
            raise InputError("name", f"must be a string, got {self.name!r}")
        check_range("mass_kg", self.mass_kg, *MASS_RANGE_KG, "kg", "an e-scooter to a road train")
        check_range("length_m", self.length_m, *LENGTH_RANGE_M, "m")
        check_range("width_m", self.width_m, *WIDTH_RANGE_M, "m")
        for name in ("drag_cx", "drag_cy", "yaw_moment_cmz"):
            check_range(name, getattr(self, name), 0.0, COEFFICIENT_MAX)
        check_range("frontal_area_m2", self.frontal_area_m2, 0.0, FRONTAL_AREA_MAX_M2, "m^2")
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
        gyration = self.radius_of_gyration_m
        corner = math.hypot(max(self.cm_to_front_m, self.cm_to_rear_m), self.half_width_m)
        low = GYRATION_MIN_FRACTION * self.length_m
        if not low <= gyration <= corner:
            raise InputError(
                "yaw_inertia_kgm2",
                f"{self.yaw_inertia_kgm2:g} kg m^2 gives a radius of gyration of {gyration:.3g} m; "
                f"for mass inside the outline it lies within [{low:.3g}, {corner:.3g}] m "
                f"({GYRATION_MIN_FRACTION:g} x the length to the CM-to-corner distance)",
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
        """The face a perimeter coordinate lies on and its offset from the face's middle
        (the inverse of :meth:`part_from_face`; a corner belongs to the face before it)."""
        return outline.perimeter_to_face_offset(
            perimeter_s, self.cm_to_front_m, self.cm_to_rear_m, self.half_width_m
        )

    def face_half_length_m(self, face: str) -> float:
        """Half the length of a face: half the width (front, rear) or the length (sides)."""
        return self.half_width_m if face in ("front", "rear") else 0.5 * self.length_m

    def offset_on_face(self, face: str, perimeter_s: float) -> float:
        """Offset along ``face`` of the point at ``perimeter_s``, read as a point of that
        face (for a corner, either face): the inverse of :meth:`part_from_face` for one face.
        A point off the face gives an offset beyond :meth:`face_half_length_m`."""
        perim = self.perimeter_m
        front, rear, w = self.cm_to_front_m, self.cm_to_rear_m, self.half_width_m
        mid_x = 0.5 * (front - rear)
        s = math.fmod(perimeter_s, perim)
        if s < 0.0:
            s += perim
        if face == "front":
            return s - perim if s > 0.5 * perim else s
        if face == "left":
            return w + (front - mid_x) - s
        if face == "rear":
            return 2.0 * w + (front + rear) - s
        if face == "right":
            return s - (3.0 * w + (front + rear) + (mid_x + rear))
        raise ValueError(f"face must be one of {', '.join(outline.FACES)}, not {face!r}")

    def part_range(
        self, face: str, low_offset_m: float, high_offset_m: float, likely_offset_m: float | None
    ) -> tuple[float, float, float | None]:
        """A range of collided parts on one face, given by offsets, as perimeter coordinates
        (low, high, likely): low <= high, low < 0 when the range spans s = 0 (the middle of
        the front face). The one mapping the scenario file and the scenario's own check use."""
        ends = sorted(self.part_from_face(face, v) for v in (low_offset_m, high_offset_m))
        perim = self.perimeter_m
        if ends[1] - ends[0] > 0.5 * perim:  # the range spans s = 0
            ends = [ends[1] - perim, ends[0]]
        likely = None
        if likely_offset_m is not None:
            likely = self.part_from_face(face, likely_offset_m)
            if likely > ends[1] + 1e-9:
                likely -= perim
            likely = min(max(likely, ends[0]), ends[1])
        return ends[0], ends[1], likely

    def part_range_on_face(self, low_m: float, high_m: float) -> tuple[str, float, float] | None:
        """The face holding the perimeter range [low_m, high_m] and the offsets of its ends
        (smaller first), or None when the range does not lie on one face."""
        if not high_m - low_m <= 2.0 * max(self.half_width_m, 0.5 * self.length_m) + 1e-9:
            return None
        face = self.face_of_part(0.5 * (low_m + high_m))[0]
        half = self.face_half_length_m(face)
        offsets = sorted(self.offset_on_face(face, s) for s in (low_m, high_m))
        if any(abs(o) > half + 1e-9 for o in offsets):
            return None
        return face, offsets[0], offsets[1]
