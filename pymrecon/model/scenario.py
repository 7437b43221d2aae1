"""A reconstruction case: scene, vehicles, impact model, states, evidence and search bounds.

Frozen dataclasses in the units people use where people read them (km/h, degrees) and SI
otherwise; the physics converts at its boundary. Validation of values lives here, so a
scenario built in Python is checked exactly like one read from a file.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Literal

import numpy as np

from pymrecon.core.frames import local_to_global, rotate
from pymrecon.core.outline import FACES
from pymrecon.errors import InputError
from pymrecon.model.evidence import ExtraEvidence
from pymrecon.model.quantities import (
    ANGLE_MAX_DEG,
    QUANTITIES,
    TIME_LIMIT_MAX_S,
    check_point,
    gene_field,
    names_for,
)
from pymrecon.model.road import FrictionZone, Obstacle, obstacle_overlaps
from pymrecon.model.settings import SearchSettings
from pymrecon.model.vehicle import Vehicle, check_finite, check_range
from pymrecon.model.wheels import Wheels
from pymrecon.units import deg_to_rad

#: Names of vehicles given as a sequence, in order (a mapping gives its own names).
DEFAULT_NAMES = tuple("ABCDEFGHIJKLMNOPQRSTUVWXYZ")
#: A vehicle name: a letter, then letters, digits, "_" or "-" (it is a TOML key and the
#: first part of its gene names, "van.x_m").
NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,39}")
#: Every pair of vehicles may touch: the motion's pair tests grow as N^2.
MAX_VEHICLES = 16

# Physical limits. Every value and every search bound is checked against them, so nothing
# beyond what the model can compute (or any vehicle can do) reaches the physics.
FRICTION_MAX = 2.0  #: tyre-road (mu) and vehicle-vehicle friction coefficients
G_RANGE_MPS2 = (1.0, 30.0)
AIR_DENSITY_MAX_KGPM3 = 5.0
DT_RANGE_S = (1.0e-4, 0.05)
FRAME_RATE_RANGE_HZ = (0.1, 1000.0)
CRUSH_WEIGHT_MAX = 1.0e6  #: mm per kJ, mm per kN
#: Measured rest markers must be the vehicle's marker spacing apart within this fraction
#: (survey error), plus the crush depth of a crushed front or rear face.
MARKER_SPACING_TOLERANCE = 0.05
#: The two rigid rest outlines may overlap by at most this much (m) plus what crush can
#: explain: the depths measured in [crush], else UNMEASURED_CRUSH_M. Vehicles that come to
#: rest engaged overlap by their crush (the model's own rigid outlines too).
REST_OVERLAP_TOLERANCE_M = 0.10
UNMEASURED_CRUSH_M = 1.0
#: A crush width may exceed the damaged face's length by at most this fraction.
CRUSH_WIDTH_TOLERANCE = 0.01
#: Measurement uncertainties (standard deviations, m) of evidence: from 0.1 mm (a laser
#: scan) to 10 m (a guess); zero would claim an exact measurement.
SIGMA_RANGE_M = (1.0e-4, 10.0)
#: The default uncertainty of a measured rest point (each coordinate) and of a crush depth.
REST_SIGMA_M = 0.05
CRUSH_SIGMA_M = 0.02
#: Evidence on the road (marks, poses, the point of impact) lies at most this far from the
#: scene's rest positions and collision place (m): farther is a typing or origin error.
SCENE_REACH_M = 500.0


def check_sigma(name: str, value: float, limits: tuple[float, float]) -> None:
    """A measurement uncertainty (a standard deviation): finite, > 0 and within ``limits``."""
    check_finite(name, value, positive=True)
    check_range(name, value, *limits, "m", "a measurement uncertainty")


#: Gene quantities of the case, of each vehicle of the primary impact and of each other
#: vehicle (the declaration: pymrecon.model.quantities).
GLOBAL_GENES = names_for("case")
PAIR_GENES = names_for("pair")
FREE_GENES = names_for("other")
#: Genes of the primary impact's vehicles but the collided part, as [search.bounds.A] has them.
VEHICLE_GENES = tuple(g for g in PAIR_GENES if g != "part_m")
STIFFNESS_GENES = ("stiffness_a_npm", "stiffness_b_npm2")


def gene_names(names: tuple[str, ...], pair: tuple[str, str]) -> tuple[str, ...]:
    """Every gene a search space of these vehicles (the primary impact between ``pair``)
    may bound, in the order of a gene vector."""
    return (
        *GLOBAL_GENES,
        *(f"{k}.{g}" for k in names for g in (PAIR_GENES if k in pair else FREE_GENES)),
    )


#: Every gene of a two-vehicle scenario (A and B).
GENE_NAMES = gene_names(("A", "B"), ("A", "B"))
#: Physical range of each gene quantity: (low, high, unit, what it is, low excluded).
GENE_LIMITS: dict[str, tuple[float, float, str, str, bool]] = {
    q.name: (q.low, q.high, q.unit, q.what, q.open_low) for q in QUANTITIES
}
#: Search settings a scenario may give, and their types: the fields of SearchSettings.
SEARCH_SETTINGS: dict[str, type] = {
    f.name: {"int": int, "float": float, "bool": bool}[str(f.type)] for f in fields(SearchSettings)
}


def check_limits(name: str, value: float, quantity: str | None = None) -> None:
    """Raise InputError unless ``value`` is finite and within the physical range of the
    gene quantity ``quantity`` (default: ``name``); the message states the range."""
    low, high, unit, _, open_low = GENE_LIMITS[quantity or name]
    check_finite(name, value)
    units = f" {unit}" if unit else ""
    if low == 0.0 and (value <= 0.0 if open_low else value < 0.0):
        raise InputError(name, f"must be {'>' if open_low else '>='} 0, got {value!r}")
    if not value <= high or not value >= low:
        raise InputError(name, f"must be within [{low:g}, {high:g}]{units}, got {value:g}{units}")


_point = check_point  # a global point [x, y] (m)


def check_name(where: str, name: object) -> str:
    """A vehicle name (NAME_PATTERN), or an InputError naming ``where``."""
    if not isinstance(name, str) or NAME_PATTERN.fullmatch(name) is None:
        raise InputError(
            where,
            f"{name!r} is not a vehicle name: a letter, then letters, digits, _ or - (at most 40)",
        )
    return name


def _set(obj: object, name: str, value: object) -> None:
    """Normalise a field of a frozen dataclass in its __post_init__."""
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class Scene:
    """Road and air: tyre-road friction, gravity, air density; the road's friction zones
    and fixed obstacles (pymrecon.model.road), if any."""

    mu: float = 0.7
    g_mps2: float = 9.81
    air_density_kgpm3: float = 1.20
    zones: tuple[FrictionZone, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()

    @property
    def uniform(self) -> bool:
        """The same friction everywhere and nothing to hit: shifting or turning a motion
        gives another motion (placement is exact)."""
        return not self.zones and not self.obstacles

    @property
    def mu_min(self) -> float:
        """The least tyre-road friction anywhere on the road."""
        return min([self.mu, *(z.mu for z in self.zones)])

    def __post_init__(self) -> None:
        for name, kind in (("zones", FrictionZone), ("obstacles", Obstacle)):
            value = getattr(self, name)
            if not isinstance(value, (tuple, list)) or not all(isinstance(v, kind) for v in value):
                raise InputError(name, f"must be a tuple of {kind.__name__}")
            _set(self, name, tuple(value))
        check_finite("mu", self.mu, positive=True)
        check_range("mu", self.mu, 0.0, FRICTION_MAX, "", "a tyre-road friction coefficient")
        check_finite("g_mps2", self.g_mps2, positive=True)
        check_range("g_mps2", self.g_mps2, *G_RANGE_MPS2, "m/s^2")
        check_finite("air_density_kgpm3", self.air_density_kgpm3, nonneg=True)
        check_range("air_density_kgpm3", self.air_density_kgpm3, 0.0, AIR_DENSITY_MAX_KGPM3)


@dataclass(frozen=True)
class ImpactModel:
    """Coefficients of the instantaneous impact.

    ``restitution`` e on the normal closing speed (0 plastic ... 1 elastic).
    ``impulse_ratio`` lambda = tangential / normal impulse, signed in the collision frame
    (y = the normal turned 90 degrees counter-clockwise), as in the paper's equation (6).
    Its physical range depends on the case: the impact refuses, as not physical, a lambda
    beyond the case's critical ratio lambda0 (which exceeds 10 in some glancing impacts), so
    a value need only be finite here; search bounds are limited to +-IMPULSE_RATIO_MAX.
    ``pair``: the names of the two vehicles of the primary impact, in order (None: the
    scenario's first two); every other vehicle starts with its own state and any later
    contact is a secondary impact, resolved by Pymunk. The first of the pair is "A" of the
    collision frame below, the second "B".
    ``contact_normal``: the contact plane is the face of a vehicle of the pair (by name) at
    its collided part, or a global angle in degrees of the normal pointing from the first
    vehicle of the pair into the second.
    ``secondary_friction``: Coulomb friction of later vehicle-vehicle contacts (Pymunk),
    whose restitution is ``restitution``. With ``[simulation] crushed_outlines`` the contact
    has these values; without it (the paper's rigid outlines, as every bundled case and
    figure of the README has run) Chipmunk's product of the two shapes' values applies,
    their squares (0.01 and 0.09 for 0.1 and 0.3), a known defect kept for reproducibility.
    """

    restitution: float = 0.1
    impulse_ratio: float = 0.0
    contact_normal: Literal["A", "B"] | str | float = "B"
    secondary_friction: float = 0.3
    pair: tuple[str, str] | None = None

    def __post_init__(self) -> None:
        check_finite("restitution", self.restitution, nonneg=True)
        if self.restitution > 1:
            raise InputError("restitution", f"must be between 0 and 1, got {self.restitution!r}")
        check_finite("impulse_ratio", self.impulse_ratio)
        check_finite("secondary_friction", self.secondary_friction, nonneg=True)
        check_range("secondary_friction", self.secondary_friction, 0.0, FRICTION_MAX)
        if self.pair is not None:
            if not isinstance(self.pair, (tuple, list)) or len(self.pair) != 2:
                raise InputError("pair", f"must be two vehicle names, got {self.pair!r}")
            for name in self.pair:
                check_name("pair", name)
            if self.pair[0] == self.pair[1]:
                raise InputError("pair", f"names one vehicle twice ({self.pair[0]!r})")
            _set(self, "pair", (str(self.pair[0]), str(self.pair[1])))
        if isinstance(self.contact_normal, str) and self.pair is None:
            check_name("contact_normal", self.contact_normal)  # the Scenario checks the pair
        elif isinstance(self.contact_normal, str):
            names = self.pair
            # "A" and "B" also name the first and second of the pair (the Scenario resolves
            # them to names, and refuses a vehicle outside the pair that is called so)
            if self.contact_normal not in (*names, "A", "B"):
                raise InputError(
                    "contact_normal",
                    f'must be "{names[0]}", "{names[1]}" (a vehicle of the primary impact) or '
                    f"an angle in degrees, got {self.contact_normal!r}",
                )
        else:
            check_range("contact_normal", self.contact_normal, -ANGLE_MAX_DEG, ANGLE_MAX_DEG, "deg")

    def normal_vehicle(self) -> int | None:
        """Which vehicle of the pair (0: the first, 1: the second) gives the contact plane
        by its face, or None for a global angle. A name of the pair counts first; "A" and
        "B" otherwise name the first and the second."""
        normal = self.contact_normal
        if not isinstance(normal, str):
            return None
        if self.pair is not None and normal in self.pair:
            return self.pair.index(normal)
        return ("A", "B").index(normal)


@dataclass(frozen=True)
class VehicleState:
    """Pre-impact motion of one vehicle and where it was struck.

    ``part_m`` is the collided part as a perimeter coordinate (see pymrecon.core.outline);
    a Scenario wraps it to [0, perimeter). ``sideslip_deg`` is the angle of the velocity
    from the heading; ``yaw_rate_degps`` is counter-clockwise positive.
    """

    speed_kmh: float
    heading_deg: float
    part_m: float
    sideslip_deg: float = 0.0
    yaw_rate_degps: float = 0.0

    def __post_init__(self) -> None:
        for name in ("speed_kmh", "heading_deg", "sideslip_deg", "yaw_rate_degps"):
            check_limits(name, getattr(self, name))
        check_finite("part_m", self.part_m)


@dataclass(frozen=True)
class FreeState:
    """Pre-impact state of a vehicle outside the primary impact: its centre of mass
    ``position_m`` (m, global), heading, and motion (parked: speed 0, the default).
    ``sideslip_deg`` is the angle of the velocity from the heading."""

    position_m: tuple[float, float]
    heading_deg: float
    speed_kmh: float = 0.0
    sideslip_deg: float = 0.0
    yaw_rate_degps: float = 0.0

    def __post_init__(self) -> None:
        _set(self, "position_m", _point("position_m", self.position_m))
        for name in ("heading_deg", "speed_kmh", "sideslip_deg", "yaw_rate_degps"):
            check_limits(name, getattr(self, name))


@dataclass(frozen=True)
class PreImpact:
    """The state just before the crash: the collision place, the states of the two vehicles
    of the primary impact (``a`` the first of the pair, ``b`` the second) and, by name, the
    state of every other vehicle."""

    collision_place_m: tuple[float, float]
    a: VehicleState
    b: VehicleState
    others: dict[str, FreeState] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _set(self, "collision_place_m", _point("collision_place_m", self.collision_place_m))
        for key, state in zip("ab", (self.a, self.b), strict=True):
            if not isinstance(state, VehicleState):
                raise InputError(key, f"must be a VehicleState, got {state!r}")
        if not isinstance(self.others, Mapping):
            raise InputError("others", "must be a dict of vehicle name to FreeState")
        for name, state in self.others.items():
            check_name("others", name)
            if not isinstance(state, FreeState):
                raise InputError(f"others.{name}", f"must be a FreeState, got {state!r}")
        _set(self, "others", dict(self.others))

    def states(self) -> tuple[VehicleState, VehicleState]:
        return (self.a, self.b)


@dataclass(frozen=True)
class RestEvidence:
    """Measured rest positions (m, global) of a vehicle's two marker points:
    the centre of its front face and the centre of its rear face, each with its measurement
    uncertainty: the standard deviation (m) of each coordinate of the point (isotropic
    Gaussian), default :data:`REST_SIGMA_M`. A point not measured (the vehicle was moved
    before the survey, say) is None: fewer residuals, wider intervals; ``RestEvidence()``
    says the vehicle's rest position is not known at all."""

    front_m: tuple[float, float] | None = None
    rear_m: tuple[float, float] | None = None
    front_sigma_m: float = REST_SIGMA_M
    rear_sigma_m: float = REST_SIGMA_M

    def __post_init__(self) -> None:
        for name in ("front_m", "rear_m"):
            if getattr(self, name) is not None:
                _set(self, name, _point(name, getattr(self, name)))
        if self.complete and math.dist(self.front_m, self.rear_m) == 0:  # type: ignore[arg-type]
            raise InputError("rear_m", "the two marker points coincide")
        for name in ("front_sigma_m", "rear_sigma_m"):
            check_sigma(name, getattr(self, name), SIGMA_RANGE_M)

    @property
    def measured(self) -> tuple[bool, bool]:
        """Whether the front and the rear point were measured."""
        return (self.front_m is not None, self.rear_m is not None)

    @property
    def complete(self) -> bool:
        """Both points measured (the rest pose is known)."""
        return self.front_m is not None and self.rear_m is not None

    def points(self) -> tuple[tuple[float, float], ...]:
        """The measured points, front first (both when complete)."""
        return tuple(p for p in (self.front_m, self.rear_m) if p is not None)

    def sigmas_m(self) -> tuple[float, ...]:
        """The uncertainty of each measured point (m, each coordinate), as :meth:`points`."""
        return tuple(
            s
            for p, s in ((self.front_m, self.front_sigma_m), (self.rear_m, self.rear_sigma_m))
            if p is not None
        )


@dataclass(frozen=True)
class SimulationSettings:
    """Time step, time limit and the frame rate at which the trajectory is recorded.

    ``crushed_outlines``: after the impact each vehicle of the primary impact has the
    outline it has after the crush (its rectangle cut by the contact plane: the part
    beyond it is crushed; pymrecon.forward.crushed_outlines), so the two outlines just
    overlap and their contact is Pymunk's from the first step; any second contact of the
    two is resolved. Without it (the default, the paper's model) they keep their rigid
    outlines and their contact is ignored until they first part."""

    dt_s: float = 0.002
    time_limit_s: float = 30.0
    frame_rate_hz: float = 30.0
    crushed_outlines: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.crushed_outlines, bool):
            raise InputError("crushed_outlines", "must be true or false")
        check_finite("dt_s", self.dt_s, positive=True)
        check_finite("time_limit_s", self.time_limit_s, positive=True)
        check_finite("frame_rate_hz", self.frame_rate_hz, positive=True)
        if self.dt_s > DT_RANGE_S[1]:
            raise InputError(
                "dt_s",
                f"{self.dt_s!r} s is too coarse for tyre friction; use <= {DT_RANGE_S[1]:g}",
            )
        if self.dt_s < DT_RANGE_S[0]:
            raise InputError(
                "dt_s",
                f"{self.dt_s!r} s is finer than the model needs (and slow); use >= "
                f"{DT_RANGE_S[0]:g}",
            )
        if self.time_limit_s < self.dt_s:
            raise InputError("time_limit_s", "must be at least one time step")
        if self.time_limit_s > TIME_LIMIT_MAX_S:
            raise InputError(
                "time_limit_s",
                f"must be at most {TIME_LIMIT_MAX_S:g} s (vehicles stop within seconds), "
                f"got {self.time_limit_s:g}",
            )
        check_range("frame_rate_hz", self.frame_rate_hz, *FRAME_RATE_RANGE_HZ, "Hz")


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


def _known_gene(name: object) -> bool:
    """A global gene, or NAME.quantity of a quantity some vehicle has."""
    if not isinstance(name, str):
        return False
    if name in GLOBAL_GENES:
        return True
    key, _, quantity = name.partition(".")
    return NAME_PATTERN.fullmatch(key) is not None and quantity in (*PAIR_GENES, *FREE_GENES)


def _check_bound(name: str, bound: Bound) -> None:
    """A gene's bounds within its quantity's physical range (parts: see Scenario)."""
    quantity = name.rpartition(".")[2]
    if quantity == "part_m":
        for which in ("low", "high"):
            check_finite(which, getattr(bound, which))
        return
    low, high, unit, what, open_low = GENE_LIMITS[quantity]
    units = f" {unit}" if unit else ""
    limits = f"{'(' if open_low else '['}{low:g}, {high:g}]{units}"
    if bound.low < low or (open_low and bound.low <= low):
        raise InputError(
            "",
            f"low {bound.low:g}{units} is {'not above' if open_low else 'below'} {low:g}{units}: "
            f"{what} is within {limits}",
        )
    if bound.high > high:
        raise InputError(
            "", f"high {bound.high:g}{units} is above {high:g}{units}: {what} is within {limits}"
        )


@dataclass(frozen=True)
class SearchSpace:
    """Gene bounds of the reconstruction, keyed by gene name (for example "A.speed_kmh",
    "A.part_m", "collision_x_m", "restitution") and the search settings given.

    Every bound is checked against its quantity's physical range here; a Scenario checks
    the collided-part bounds against its vehicles (and wraps them to the canonical form:
    low in [0, perimeter), or low < 0 <= high for a range across the middle of the front)."""

    bounds: dict[str, Bound] = field(default_factory=dict)
    settings: dict[str, float | int | bool] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.bounds, dict):
            raise InputError("bounds", "must be a dict of gene name to Bound")
        for name, bound in self.bounds.items():
            where = f"bounds.{gene_field(name)}" if isinstance(name, str) else "bounds"
            if not _known_gene(name):
                raise InputError(
                    "bounds",
                    f"unknown gene {name!r} (genes: {', '.join(GLOBAL_GENES)}, and per vehicle "
                    f"NAME.quantity: {', '.join(PAIR_GENES)} for the vehicles of the primary "
                    f"impact, {', '.join(FREE_GENES)} for the others)",
                )
            if not isinstance(bound, Bound):
                raise InputError(where, f"must be a Bound, got {bound!r}")
            try:
                _check_bound(name, bound)
            except InputError as exc:
                raise exc.within(where) from None
        if not isinstance(self.settings, dict):
            raise InputError("settings", "must be a dict of setting name to value")
        for key, value in self.settings.items():
            kind = SEARCH_SETTINGS.get(key)
            if kind is None:
                raise InputError(key, "unknown search setting")
            if kind is bool:
                ok = isinstance(value, bool)
            elif kind is int:
                ok = isinstance(value, int) and not isinstance(value, bool)
            else:
                ok = isinstance(value, (int, float)) and not isinstance(value, bool)
                ok = ok and math.isfinite(value)
            if not ok:
                raise InputError(key, f"must be {kind.__name__}, got {value!r}")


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
    #: Standard deviation of each measured depth, m.
    depth_sigma_m: float = CRUSH_SIGMA_M

    def __post_init__(self) -> None:
        check_sigma("depth_sigma_m", self.depth_sigma_m, SIGMA_RANGE_M)
        if not isinstance(self.depths_m, (tuple, list)) or len(self.depths_m) < 2:
            raise InputError("depths_m", "needs at least two crush depths")
        for value in self.depths_m:
            check_finite("depths_m", value, nonneg=True)
        _set(self, "depths_m", tuple(float(v) for v in self.depths_m))
        check_finite("width_m", self.width_m, positive=True)
        if self.face not in FACES:
            raise InputError("face", f"must be one of {', '.join(FACES)}, got {self.face!r}")
        for name in STIFFNESS_GENES:
            if getattr(self, name) is not None:
                check_limits(name, getattr(self, name))


def _crush_dimensions(vehicle: Vehicle, face: str) -> tuple[float, float]:
    """Length of a face and the vehicle's depth behind it (m)."""
    if face in ("front", "rear"):
        return vehicle.width_m, vehicle.length_m
    return vehicle.length_m, vehicle.width_m


def rest_overlap_m(
    vehicles: tuple[Vehicle, Vehicle], evidence: tuple[RestEvidence, RestEvidence]
) -> float:
    """How deep the two rest outlines placed on the measured markers overlap (m, 0 when
    apart): the smallest overlap of their projections on the four edge normals
    (separating-axis test). Each outline is centred on the middle of its markers (the
    middle of the outline) and turned along them."""
    boxes = []
    for v, e in zip(vehicles, evidence, strict=True):
        (fx, fy), (rx, ry) = e.front_m, e.rear_m
        d = math.hypot(fx - rx, fy - ry)
        ux, uy = (fx - rx) / d, (fy - ry) / d
        boxes.append((0.5 * (fx + rx), 0.5 * (fy + ry), ux, uy, 0.5 * v.length_m, v.half_width_m))
    (xa, ya, *_), (xb, yb, *_) = boxes
    depth = math.inf
    for _, _, ux, uy, _, _ in boxes:
        for nx, ny in ((ux, uy), (-uy, ux)):
            reach = sum(
                hl * abs(bx * nx + by * ny) + hw * abs(bx * ny - by * nx)
                for _, _, bx, by, hl, hw in boxes
            )
            depth = min(depth, reach - abs((xb - xa) * nx + (yb - ya) * ny))
    return max(depth, 0.0)


@dataclass(frozen=True)
class Scenario:
    """Everything pymrecon knows about one case.

    ``vehicles``: two or more, keyed by name: a dict of name to Vehicle, or a sequence
    (named A, B, C, ... unless ``names`` gives the names). The primary impact is between
    ``impact.pair`` (default: the first two); every other vehicle starts with its own
    state (``pre_impact.others``, or its genes). ``evidence`` gives every vehicle's rest
    markers (a dict by name, or a sequence in the order of the vehicles); ``crush`` the
    crush of the two vehicles of the primary impact (a dict by name, or a sequence in the
    order of the pair). Internally every per-vehicle tuple is in the order of ``names``.
    A vehicle left out of a dict of ``evidence`` has no rest measured (``RestEvidence()``).
    ``extra_evidence`` holds the evidence beyond rest and crush (pymrecon.model.evidence):
    each item names a vehicle of the scenario and lies within SCENE_REACH_M of the scene.

    Checked as a whole on construction: the measured rest markers fit each vehicle's
    marker spacing (within MARKER_SPACING_TOLERANCE) and no two rest outlines overlap
    (more than REST_OVERLAP_TOLERANCE_M plus what crush explains), crush widths fit their
    faces, collided-part bounds lie on one face, stiffness bounds come with crush
    evidence, each gene belongs to a vehicle that has it. Collided parts are wrapped to
    their canonical perimeter coordinates.
    """

    vehicles: tuple[Vehicle, ...]
    scene: Scene = Scene()
    impact: ImpactModel = ImpactModel()
    pre_impact: PreImpact | None = None
    evidence: tuple[RestEvidence, ...] | None = None
    simulation: SimulationSettings = SimulationSettings()
    search: SearchSpace | None = None
    #: Crush of the two vehicles of the primary impact, beside the rest positions (optional).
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
    #: The vehicles' names, in order (default: A, B, C, ... or the keys of a dict).
    names: tuple[str, ...] = ()
    #: Evidence beyond the rest positions and crush (point of impact, directions, tyre
    #: marks, poses passed, EDR): pymrecon.model.evidence.
    extra_evidence: ExtraEvidence | None = None
    #: The states of each vehicle's wheels after the impact, by name (pymrecon.model.wheels);
    #: a vehicle left out slides on four locked wheels (the paper's model).
    wheels: Mapping[str, Wheels] = field(default_factory=dict)

    def __post_init__(self) -> None:
        vehicles = self._vehicles()
        for name, kind in (
            ("scene", Scene),
            ("impact", ImpactModel),
            ("simulation", SimulationSettings),
        ):
            if not isinstance(getattr(self, name), kind):
                raise InputError(name, f"must be a {kind.__name__}")
        self._pair_names()
        for name in ("name", "description"):
            if not isinstance(getattr(self, name), str):
                raise InputError(name, f"must be a string, got {getattr(self, name)!r}")
        if self.pre_impact is not None:
            if not isinstance(self.pre_impact, PreImpact):
                raise InputError("pre_impact", "must be a PreImpact")
            self._check_others()
            self._wrap_parts()
        crush = self._per_vehicle("crush", self.crush, CrushEvidence, self.pair)
        if crush is not None:
            self._check_crush(crush)
        if isinstance(self.evidence, Mapping):  # a vehicle left out: its rest not measured
            given = self.evidence
            if any(k not in self.names for k in given):
                self._per_vehicle("evidence", given, RestEvidence, self.names)  # the error
            _set(self, "evidence", {k: given.get(k, RestEvidence()) for k in self.names})
        evidence = self._per_vehicle("evidence", self.evidence, RestEvidence, self.names)
        if evidence is not None:
            self._check_evidence(vehicles, evidence)
        self._check_weights(crush is not None)
        if self.extra_evidence is not None:
            self._check_extra()
        self._check_wheels()
        check_obstacles_clear(self)
        if self.search is None:
            self._check_wheel_genes({})
        if self.search is not None:
            if not isinstance(self.search, SearchSpace):
                raise InputError("search", "must be a SearchSpace")
            self._check_search(crush)

    # -- the vehicles and their names ---------------------------------------------------
    @property
    def pair(self) -> tuple[str, str]:
        """The names of the two vehicles of the primary impact, in order."""
        assert self.impact.pair is not None  # set on construction
        return self.impact.pair

    @property
    def pair_index(self) -> tuple[int, int]:
        """Where the two vehicles of the primary impact are in ``vehicles``."""
        return (self.names.index(self.pair[0]), self.names.index(self.pair[1]))

    @property
    def pair_vehicles(self) -> tuple[Vehicle, Vehicle]:
        i, j = self.pair_index
        return (self.vehicles[i], self.vehicles[j])

    @property
    def others(self) -> tuple[str, ...]:
        """The names of the vehicles outside the primary impact, in order."""
        return tuple(n for n in self.names if n not in self.pair)

    def vehicle(self, name: str) -> Vehicle:
        return self.vehicles[self.names.index(name)]

    def _vehicles(self) -> tuple[Vehicle, ...]:
        value = self.vehicles
        if not isinstance(self.names, (tuple, list)):
            raise InputError("names", f"must be a tuple of vehicle names, got {self.names!r}")
        names = tuple(self.names) if self.names else None
        if isinstance(value, Mapping):
            if names is not None and names != tuple(value):
                raise InputError("names", "differ from the names of the vehicles given")
            names, value = tuple(value), tuple(value.values())
        if not isinstance(value, (tuple, list)) or not 2 <= len(value) <= MAX_VEHICLES:
            got = f"{len(value)}" if isinstance(value, (tuple, list)) else repr(value)
            raise InputError(
                "vehicles", f"needs 2 to {MAX_VEHICLES} vehicles (a dict by name), got {got}"
            )
        if names is None:
            names = DEFAULT_NAMES[: len(value)]
        if len(names) != len(value):
            raise InputError("names", f"gives {len(names)} names for {len(value)} vehicles")
        for name in names:
            check_name("vehicles", name)
        if len(set(names)) != len(names):
            raise InputError("vehicles", f"names a vehicle twice: {', '.join(names)}")
        for key, item in zip(names, value, strict=True):
            if not isinstance(item, Vehicle):
                raise InputError(f"vehicles.{key}", f"must be a Vehicle, got {item!r}")
        _set(self, "vehicles", tuple(value))
        _set(self, "names", tuple(names))
        return self.vehicles

    def _pair_names(self) -> None:
        """The pair (default: the first two vehicles) and the contact normal as the name of
        a vehicle of the pair ("A"/"B", when no vehicle of the pair is called so, name its
        first/second), or an angle."""
        pair = self.impact.pair or self.names[:2]
        for name in pair:
            if name not in self.names:
                raise InputError(
                    "impact.pair", f"{name!r} is not a vehicle (vehicles: {', '.join(self.names)})"
                )
        normal = self.impact.contact_normal
        if isinstance(normal, str) and normal not in pair:
            if normal in self.names or normal not in ("A", "B"):
                raise InputError(
                    "impact.contact_normal",
                    f'must be "{pair[0]}" or "{pair[1]}" (the contact plane is the face of a '
                    "vehicle of the primary impact at its collided part) or a global angle in "
                    f"degrees, got {normal!r}",
                )
            normal = pair[("A", "B").index(normal)]
        if pair != self.impact.pair or normal != self.impact.contact_normal:
            _set(self, "impact", replace(self.impact, pair=pair, contact_normal=normal))

    def _per_vehicle(
        self, name: str, value: object, kind: type, keys: tuple[str, ...]
    ) -> tuple | None:
        """A dict by name, or a sequence in the order of ``keys``, as a tuple in that order."""
        if value is None:
            return None
        if isinstance(value, Mapping):
            missing = [k for k in keys if k not in value]
            extra = [k for k in value if k not in keys]
            if missing or extra:
                problem = f"has no {', '.join(missing)}" if missing else ""
                if extra:
                    problem += ("; " if problem else "") + f"names {', '.join(map(str, extra))}, "
                    problem += f"not one of {', '.join(keys)}"
                raise InputError(name, problem)
            value = tuple(value[k] for k in keys)
        if not isinstance(value, (tuple, list)) or len(value) != len(keys):
            got = f"{len(value)}" if isinstance(value, (tuple, list)) else repr(value)
            raise InputError(
                name, f"needs one {kind.__name__} for each of {', '.join(keys)}, got {got}"
            )
        for key, item in zip(keys, value, strict=True):
            if not isinstance(item, kind):
                raise InputError(f"{name}.{key}", f"must be a {kind.__name__}, got {item!r}")
        out = tuple(value)
        _set(self, name, out)
        return out

    # -- checks of the whole ---------------------------------------------------------------
    def _check_others(self) -> None:
        pre = self.pre_impact
        assert pre is not None
        given, wanted = set(pre.others), set(self.others)
        for name in sorted(given - wanted):
            where = "in the primary impact" if name in self.pair else "not a vehicle"
            raise InputError(f"pre_impact.{name}", f"{where}: only other vehicles take a state")
        for name in self.others:
            if name not in given:
                raise InputError(
                    f"pre_impact.{name}",
                    "is missing: every vehicle outside the primary impact needs its state "
                    "(position_m, heading_deg, speed_kmh)",
                )
        if list(pre.others) != list(self.others):  # in the order of the vehicles
            _set(self, "pre_impact", replace(pre, others={n: pre.others[n] for n in self.others}))

    def _wrap_parts(self) -> None:
        pre = self.pre_impact
        assert pre is not None
        states = []
        for state, vehicle in zip(pre.states(), self.pair_vehicles, strict=True):
            perim = vehicle.perimeter_m
            s = state.part_m
            if not 0.0 <= s < perim:
                s = math.fmod(s, perim)
                s = s + perim if s < 0.0 else s
                s = 0.0 if s >= perim else s
                state = replace(state, part_m=s)
            states.append(state)
        if states[0] is not pre.a or states[1] is not pre.b:
            _set(self, "pre_impact", replace(pre, a=states[0], b=states[1]))

    def _crush_depth(self, name: str) -> float | None:
        """The deepest measured crush of a vehicle (m), None if not measured."""
        if self.crush is None or name not in self.pair:
            return None
        return max(self.crush[self.pair.index(name)].depths_m)

    def _check_evidence(
        self, vehicles: tuple[Vehicle, ...], evidence: tuple[RestEvidence, ...]
    ) -> None:
        for key, vehicle, ev in zip(self.names, vehicles, evidence, strict=True):
            if not ev.complete:
                continue  # one point, or none: no spacing to check
            measured = math.dist(ev.front_m, ev.rear_m)  # type: ignore[arg-type]
            spacing = vehicle.length_m  # the centres of the front and rear faces
            depth = self._crush_depth(key)
            c = self.crush[self.pair.index(key)] if depth is not None and self.crush else None
            shortened = depth if c is not None and c.face in ("front", "rear") else 0.0
            low = spacing * (1.0 - MARKER_SPACING_TOLERANCE) - (shortened or 0.0)
            if not low <= measured <= spacing * (1.0 + MARKER_SPACING_TOLERANCE):
                extra = f" and {shortened:g} m of crush" if shortened else ""
                raise InputError(
                    f"evidence.{key}",
                    f"front_m and rear_m are measured {measured:.2f} m apart, vehicle {key}'s "
                    f"markers are {spacing:.2f} m apart (tolerance "
                    f"{100 * MARKER_SPACING_TOLERANCE:g} %{extra}): give the positions of the "
                    "centres of its front and rear faces",
                )
        n = len(vehicles)
        for i in range(n):
            for j in range(i + 1, n):
                if not (evidence[i].complete and evidence[j].complete):
                    continue
                overlap = rest_overlap_m((vehicles[i], vehicles[j]), (evidence[i], evidence[j]))
                di, dj = self._crush_depth(self.names[i]), self._crush_depth(self.names[j])
                measured = di is not None and dj is not None
                crushed = di + dj if di is not None and dj is not None else UNMEASURED_CRUSH_M
                allowed = REST_OVERLAP_TOLERANCE_M + crushed
                if overlap > allowed:
                    where = "the crush measured in [crush]" if measured else "unmeasured crush"
                    a, b = self.names[i], self.names[j]
                    raise InputError(
                        "evidence",
                        f"the rest outlines of {a} and {b} placed on the markers overlap by "
                        f"{overlap:.2f} m, more than {where} can explain (at most "
                        f"{allowed:.2f} m): check the markers",
                    )

    def _check_extra(self) -> None:
        """Each item of the extra evidence names a vehicle that can have it, and lies in
        the scene: within SCENE_REACH_M of the rest positions and the collision place."""
        extra = self.extra_evidence
        if not isinstance(extra, ExtraEvidence):
            raise InputError("extra_evidence", f"must be an ExtraEvidence, got {extra!r}")
        for key, ev in extra.vehicles.items():
            if key not in self.names:
                raise InputError(
                    f"evidence.{key}",
                    f"{key!r} is not a vehicle (vehicles: {', '.join(self.names)})",
                )
            if key not in self.pair and ev.edr is not None:
                if ev.edr.delta_v_long_kmh is not None or ev.edr.delta_v_lat_kmh is not None:
                    raise InputError(
                        f"evidence.{key}.edr.delta_v_long_kmh",
                        f"{key} is not in the primary impact ({' and '.join(self.pair)}): the "
                        "model gives no crash pulse of it",
                    )
        anchors = self._scene_anchors()
        if not anchors:
            return
        for where, point in extra.scene_points():
            far = min(math.dist(point, a) for a in anchors)
            if far > SCENE_REACH_M:
                raise InputError(
                    f"evidence.{where}",
                    f"[{point[0]:g}, {point[1]:g}] lies {far:.0f} m from the scene (the rest "
                    f"positions and the collision place; at most {SCENE_REACH_M:g} m): check "
                    "its coordinates and their origin",
                )

    def _scene_anchors(self) -> list[tuple[float, float]]:
        """Where the scene is: the measured rest points, the collision place (given, or
        the corners of its search bounds)."""
        out: list[tuple[float, float]] = []
        for ev in self.evidence or ():
            out += list(ev.points())
        if self.pre_impact is not None:
            out.append(self.pre_impact.collision_place_m)
        bounds = self.search.bounds if self.search is not None else {}
        bx, by = bounds.get("collision_x_m"), bounds.get("collision_y_m")
        if bx is not None and by is not None:
            out += [(x, y) for x in (bx.low, bx.high) for y in (by.low, by.high)]
        return out

    def _check_crush(self, crush: tuple[CrushEvidence, ...]) -> None:
        for key, vehicle, c in zip(self.pair, self.pair_vehicles, crush, strict=True):
            face_m, depth_m = _crush_dimensions(vehicle, c.face)
            if c.width_m > face_m * (1.0 + CRUSH_WIDTH_TOLERANCE):
                raise InputError(
                    f"crush.{key}.width_m",
                    f"{c.width_m:g} m is wider than vehicle {key}'s {c.face} face "
                    f"({face_m:g} m, tolerance {100 * CRUSH_WIDTH_TOLERANCE:g} %)",
                )
            deepest = max(c.depths_m)
            if deepest > depth_m:
                raise InputError(
                    f"crush.{key}.depths_m",
                    f"{deepest:g} m is deeper than vehicle {key} behind its {c.face} face "
                    f"({depth_m:g} m)",
                )

    def _check_weights(self, has_crush: bool) -> None:
        defaults = {"crush_weight_mm_per_kj": 100.0, "crush_force_weight_mm_per_kn": 0.0}
        for name, default in defaults.items():
            value = getattr(self, name)
            check_finite(name, value, nonneg=True)
            check_range(name, value, 0.0, CRUSH_WEIGHT_MAX)
            if not has_crush and value != default:
                raise InputError(name, "weighs crush evidence, but the scenario has none")

    def _check_wheels(self) -> None:
        if not isinstance(self.wheels, Mapping):
            raise InputError("wheels", "must be a dict of vehicle name to Wheels")
        for key, w in self.wheels.items():
            if key not in self.names:
                raise InputError(
                    "wheels", f"{key!r} is not a vehicle (vehicles: {', '.join(self.names)})"
                )
            if not isinstance(w, Wheels):
                raise InputError(f"vehicles.{key}.wheels", f"must be a Wheels, got {w!r}")
            if w.change_s is not None and w.change_s >= self.simulation.time_limit_s:
                raise InputError(
                    f"vehicles.{key}.wheels.after.time_s",
                    f"{w.change_s:g} s is beyond the simulation's time limit "
                    f"({self.simulation.time_limit_s:g} s)",
                )
        _set(self, "wheels", {k: self.wheels[k] for k in self.names if k in self.wheels})

    def _check_wheel_genes(self, bounds: Mapping[str, Bound]) -> None:
        """A braking or steer gene needs wheels it acts on; braked wheels need a fraction
        (their own, the vehicle's, or a gene's)."""
        for key, w in self.wheels.items():
            if w.has_braked and w.braking == 0.0 and f"{key}.braking" not in bounds:
                raise InputError(
                    f"vehicles.{key}.wheels.braking",
                    "braked wheels need a braking fraction (0 < b <= 1): give braking, "
                    "each wheel's own, or search.bounds." + f"{key}.braking",
                )
        for name in bounds:
            key, _, quantity = name.partition(".")
            if quantity not in ("braking", "steer_deg", "wheels_change_s"):
                continue
            w = self.wheels.get(key)
            where = f"search.bounds.{gene_field(name)}"
            if w is None:
                raise InputError(
                    where, f"{key} has no wheel states ([vehicles.{key}.wheels]): its wheels lock"
                )
            if quantity == "wheels_change_s" and w.after is None:
                raise InputError(
                    where, f"{key}'s wheels do not change ([vehicles.{key}.wheels.after])"
                )
            if quantity == "braking" and not w.has_braked:
                raise InputError(
                    where,
                    f"no wheel of {key} is braked at the vehicle's fraction (a braked wheel "
                    "that gives no braking of its own)",
                )
            steered = any(
                p.steer_deg is None and any(s != "locked" for s in p.states[:2]) for p in w.phases
            )
            if quantity == "steer_deg" and not steered:
                raise InputError(
                    where,
                    f"no phase of {key}'s wheels takes the vehicle's steer with a front wheel "
                    "rolling (a locked wheel is not steered)",
                )

    def _check_search(self, crush: tuple[CrushEvidence, ...] | None) -> None:
        assert self.search is not None
        bounds = dict(self.search.bounds)
        self._check_wheel_genes(bounds)
        for name in bounds:
            key, _, quantity = name.partition(".")
            if not quantity:
                continue
            where = f"search.bounds.{gene_field(name)}"
            if key not in self.names:
                raise InputError(
                    where, f"{key!r} is not a vehicle (vehicles: {', '.join(self.names)})"
                )
            if key in self.pair and quantity not in PAIR_GENES:
                raise InputError(
                    where,
                    f"{key} is in the primary impact, anchored by its collided part: its genes "
                    f"are {', '.join(PAIR_GENES)}",
                )
            if key not in self.pair and quantity not in FREE_GENES:
                raise InputError(
                    where,
                    f"{key} is not in the primary impact ({' and '.join(self.pair)}): its genes "
                    f"are {', '.join(FREE_GENES)}",
                )
        for key, vehicle in zip(self.pair, self.pair_vehicles, strict=True):
            for gene in STIFFNESS_GENES:
                if crush is None and f"{key}.{gene}" in bounds:
                    raise InputError(
                        f"search.bounds.{key}.{gene}",
                        "there is no [crush] evidence to identify it from",
                    )
            name = f"{key}.part_m"
            if name in bounds:
                bounds[name] = _canonical_part_bound(f"search.bounds.{key}", vehicle, bounds[name])
        if any(bounds[n] is not self.search.bounds[n] for n in bounds):
            _set(self, "search", replace(self.search, bounds=bounds))


def _canonical_part_bound(where: str, vehicle: Vehicle, bound: Bound) -> Bound:
    """A collided-part bound on one face, in the form a scenario file reads back."""
    on_face = vehicle.part_range_on_face(bound.low, bound.high)
    if on_face is None:
        raise InputError(
            f"{where}.collided_part",
            f"[{bound.low:g}, {bound.high:g}] m does not lie on one face of the vehicle "
            f"(perimeter {vehicle.perimeter_m:g} m): a collided-part range is on one face",
        )
    perim = vehicle.perimeter_m
    if (0.0 <= bound.low and bound.high < perim) or (bound.low < 0.0 <= bound.high):
        return bound
    face, low, high = on_face
    likely = None if bound.likely is None else vehicle.offset_on_face(face, bound.likely)
    lo, hi, likely_s = vehicle.part_range(face, low, high, likely)
    return Bound(lo, hi, likely_s, bound.spread)


def impact_poses(scenario: Scenario) -> dict[str, tuple[tuple[float, float], float]]:
    """Each vehicle's CM position (m) and heading (rad) at the impact of the scenario's
    pre-impact state, by name (none without one): the pair placed by their collided
    parts at the collision place, as pymrecon.physics.crash.collide places them, the other
    vehicles at their own states. Geometry of the model's data only (no impact solved)."""
    pre = scenario.pre_impact
    if pre is None:
        return {}
    poses = {}
    place = pre.collision_place_m
    for key, vehicle, state in zip(
        scenario.pair, scenario.pair_vehicles, pre.states(), strict=True
    ):
        part, _ = vehicle.part_point(state.part_m)
        heading = deg_to_rad(state.heading_deg)
        x, y = rotate(part, heading)
        poses[key] = ((place[0] - float(x), place[1] - float(y)), heading)
    for key, free in pre.others.items():
        poses[key] = (free.position_m, deg_to_rad(free.heading_deg))
    return poses


def vehicle_in_obstacle(
    scenario: Scenario, poses: Mapping[str, tuple[tuple[float, float], float]]
) -> tuple[int, str] | None:
    """The first (obstacle index, vehicle name) of a fixed obstacle that overlaps a
    vehicle's outline, the vehicles at these poses (CM position m, heading rad, by name;
    a vehicle not in ``poses`` is not checked); None when every vehicle is clear."""
    for i, obstacle in enumerate(scenario.scene.obstacles):
        for key, vehicle in zip(scenario.names, scenario.vehicles, strict=True):
            if key not in poses:
                continue
            cm, heading = poses[key]
            corners = [
                (float(x), float(y))
                for x, y in local_to_global(vehicle.outline_local(), np.asarray(cm), heading)
            ]
            if obstacle_overlaps(obstacle, corners):
                return i, key
    return None


def check_obstacles_clear(scenario: Scenario) -> None:
    """Raise InputError (the field ``scene.obstacles[i]``) if a fixed obstacle overlaps a
    vehicle's outline at the impact of the scenario's pre-impact state (a known impact
    state: nothing to check without one, or without obstacles)."""
    if scenario.pre_impact is None or not scenario.scene.obstacles:
        return
    hit = vehicle_in_obstacle(scenario, impact_poses(scenario))
    if hit is not None:
        i, key = hit
        obstacle = scenario.scene.obstacles[i]
        what = f"the obstacle {obstacle.name!r}" if obstacle.name else "the obstacle"
        raise InputError(
            f"scene.obstacles[{i}]",
            f"{what} overlaps vehicle {key} at the impact of [pre_impact]: no vehicle "
            "can be inside a fixed obstacle; move the obstacle (or the vehicle)",
        )
