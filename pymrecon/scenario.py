"""A reconstruction case: scene, vehicles, impact model, states, evidence and search bounds.

Frozen dataclasses in the units people use where people read them (km/h, degrees) and SI
otherwise; the physics converts at its boundary. Validation of values lives here, so a
scenario built in Python is checked exactly like one read from a file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from pymrecon.core.outline import FACES
from pymrecon.errors import InputError
from pymrecon.vehicle import Vehicle, check_finite

VEHICLE_KEYS = ("A", "B")


@dataclass(frozen=True)
class Scene:
    """Road and air: tyre-road friction, gravity, air density."""

    mu: float = 0.7
    g_mps2: float = 9.81
    air_density_kgpm3: float = 1.20

    def __post_init__(self) -> None:
        check_finite("mu", self.mu, positive=True)
        check_finite("g_mps2", self.g_mps2, positive=True)
        check_finite("air_density_kgpm3", self.air_density_kgpm3, nonneg=True)


@dataclass(frozen=True)
class ImpactModel:
    """Coefficients of the instantaneous impact.

    ``restitution`` e on the normal closing speed (0 plastic ... 1 elastic).
    ``impulse_ratio`` lambda = tangential / normal impulse, signed in the collision frame
    (y = the normal turned 90 degrees counter-clockwise), as in the paper's equation (6).
    ``contact_normal``: the contact plane is the face of vehicle "A" or "B" at its collided
    part, or a global angle in degrees of the normal pointing from A into B.
    ``secondary_friction``: Coulomb friction of later vehicle-vehicle contacts (Pymunk).
    """

    restitution: float = 0.1
    impulse_ratio: float = 0.0
    contact_normal: Literal["A", "B"] | float = "B"
    secondary_friction: float = 0.3

    def __post_init__(self) -> None:
        check_finite("restitution", self.restitution, nonneg=True)
        if self.restitution > 1:
            raise InputError("restitution", f"must be between 0 and 1, got {self.restitution!r}")
        check_finite("impulse_ratio", self.impulse_ratio)
        check_finite("secondary_friction", self.secondary_friction, nonneg=True)
        if isinstance(self.contact_normal, str):
            if self.contact_normal not in VEHICLE_KEYS:
                raise InputError(
                    "contact_normal",
                    f'must be "A", "B" or an angle in degrees, got {self.contact_normal!r}',
                )
        else:
            check_finite("contact_normal", self.contact_normal)


@dataclass(frozen=True)
class VehicleState:
    """Pre-impact motion of one vehicle and where it was struck.

    ``part_m`` is the collided part as a perimeter coordinate (see pymrecon.core.outline).
    ``sideslip_deg`` is the angle of the velocity from the heading; ``yaw_rate_degps`` is
    counter-clockwise positive.
    """

    speed_kmh: float
    heading_deg: float
    part_m: float
    sideslip_deg: float = 0.0
    yaw_rate_degps: float = 0.0

    def __post_init__(self) -> None:
        check_finite("speed_kmh", self.speed_kmh, nonneg=True)
        for name in ("heading_deg", "part_m", "sideslip_deg", "yaw_rate_degps"):
            check_finite(name, getattr(self, name))


@dataclass(frozen=True)
class PreImpact:
    """The state just before the crash: the collision place and each vehicle's state."""

    collision_place_m: tuple[float, float]
    a: VehicleState
    b: VehicleState

    def __post_init__(self) -> None:
        if len(self.collision_place_m) != 2:
            raise InputError("collision_place_m", "must be [x, y] in metres")
        for value in self.collision_place_m:
            check_finite("collision_place_m", value)

    def states(self) -> tuple[VehicleState, VehicleState]:
        return (self.a, self.b)


@dataclass(frozen=True)
class RestEvidence:
    """Measured rest positions (m, global) of a vehicle's two marker points:
    the centre of its front face and the centre of its rear face."""

    front_m: tuple[float, float]
    rear_m: tuple[float, float]

    def __post_init__(self) -> None:
        for name in ("front_m", "rear_m"):
            point = getattr(self, name)
            if len(point) != 2:
                raise InputError(name, "must be [x, y] in metres")
            for value in point:
                check_finite(name, value)
        if math.dist(self.front_m, self.rear_m) == 0:
            raise InputError("rear_m", "the two marker points coincide")

    def points(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return (self.front_m, self.rear_m)


@dataclass(frozen=True)
class SimulationSettings:
    """Time step, time limit and the frame rate at which the trajectory is recorded."""

    dt_s: float = 0.002
    time_limit_s: float = 30.0
    frame_rate_hz: float = 30.0

    def __post_init__(self) -> None:
        check_finite("dt_s", self.dt_s, positive=True)
        check_finite("time_limit_s", self.time_limit_s, positive=True)
        check_finite("frame_rate_hz", self.frame_rate_hz, positive=True)
        if self.dt_s > 0.05:
            raise InputError(
                "dt_s", f"{self.dt_s!r} s is too coarse for tyre friction; use <= 0.05"
            )
        if self.time_limit_s < self.dt_s:
            raise InputError("time_limit_s", "must be at least one time step")


@dataclass(frozen=True)
class Bound:
    """Search interval of one gene, optionally with a most likely value and spread."""

    low: float
    high: float
    likely: float | None = None
    spread: float | None = None

    def __post_init__(self) -> None:
        check_finite("low", self.low)
        check_finite("high", self.high)
        if self.low > self.high:
            raise InputError("", f"low ({self.low:g}) is greater than high ({self.high:g})")
        if self.likely is not None:
            check_finite("likely", self.likely)
            if not self.low <= self.likely <= self.high:
                raise InputError(
                    "likely", f"{self.likely:g} is outside [{self.low:g}, {self.high:g}]"
                )
        if self.spread is not None:
            check_finite("spread", self.spread, positive=True)

    def contains(self, value: float) -> bool:
        return self.low <= value <= self.high


@dataclass(frozen=True)
class SearchSpace:
    """Gene bounds of the reconstruction, keyed by gene name (for example "A.speed_kmh",
    "A.part_m", "collision_x_m", "restitution") and the search settings given."""

    bounds: dict[str, Bound] = field(default_factory=dict)
    settings: dict[str, float | int | bool] = field(default_factory=dict)


@dataclass(frozen=True)
class CrushEvidence:
    """Measured crush of one vehicle: depths (m) at equal spacing over the damage width of
    the damaged ``face`` (front, left, rear or right), and its CRASH3 stiffness A (N/m) and
    B (N/m^2) where known; unknown ones are search genes."""

    depths_m: tuple[float, ...]
    width_m: float
    face: str
    stiffness_a_npm: float | None = None
    stiffness_b_npm2: float | None = None

    def __post_init__(self) -> None:
        if len(self.depths_m) < 2:
            raise InputError("depths_m", "needs at least two crush depths")
        for value in self.depths_m:
            check_finite("depths_m", value, nonneg=True)
        check_finite("width_m", self.width_m, positive=True)
        if self.face not in FACES:
            raise InputError("face", f"must be one of {', '.join(FACES)}, got {self.face!r}")
        if self.stiffness_a_npm is not None:
            check_finite("stiffness_a_npm", self.stiffness_a_npm, nonneg=True)
        if self.stiffness_b_npm2 is not None:
            check_finite("stiffness_b_npm2", self.stiffness_b_npm2, positive=True)


@dataclass(frozen=True)
class Scenario:
    """Everything pymrecon knows about one case."""

    vehicles: tuple[Vehicle, Vehicle]
    scene: Scene = Scene()
    impact: ImpactModel = ImpactModel()
    pre_impact: PreImpact | None = None
    evidence: tuple[RestEvidence, RestEvidence] | None = None
    simulation: SimulationSettings = SimulationSettings()
    search: SearchSpace | None = None
    #: Crush of both vehicles as evidence beside the rest positions (optional).
    crush: tuple[CrushEvidence, CrushEvidence] | None = None
    #: Weight of the energy term in the fitness: mm per kJ of mismatch between the energy
    #: the impact dissipates and the crush energy of both vehicles.
    crush_weight_mm_per_kj: float = 100.0
    #: Weight of the force-balance term: mm per kN of difference between the two vehicles'
    #: peak crush forces (0: no such term).
    crush_force_weight_mm_per_kn: float = 0.0
    name: str = ""
    description: str = ""
    source: str | None = None
