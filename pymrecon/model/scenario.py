"""A reconstruction case: scene, vehicles, impact model, states, evidence and search bounds.

Frozen dataclasses in the units people use where people read them (km/h, degrees) and SI
otherwise; the physics converts at its boundary. Validation of values lives here, so a
scenario built in Python is checked exactly like one read from a file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from pymrecon.core.outline import FACES
from pymrecon.errors import InputError
from pymrecon.model.vehicle import Vehicle, check_finite, check_range

VEHICLE_KEYS = ("A", "B")

# Physical limits. Every value and every search bound is checked against them, so nothing
# beyond what the model can compute (or any vehicle can do) reaches the physics.
SPEED_MAX_KMH = 500.0  #: no road vehicle is faster
ANGLE_MAX_DEG = 3600.0  #: headings and angles: ten turns either way (wrap larger ones)
SIDESLIP_MAX_DEG = 180.0
YAW_RATE_MAX_DEGPS = 720.0  #: two turns a second
#: |lambda| of search bounds: impulses within 84 deg of the normal (a value: see ImpactModel)
IMPULSE_RATIO_MAX = 10.0
FRICTION_MAX = 2.0  #: tyre-road (mu) and vehicle-vehicle friction coefficients
PLACE_MAX_M = 1.0e5  #: |x|, |y| of places and rest positions (100 km)
G_RANGE_MPS2 = (1.0, 30.0)
AIR_DENSITY_MAX_KGPM3 = 5.0
DT_RANGE_S = (1.0e-4, 0.05)
TIME_LIMIT_MAX_S = 600.0
FRAME_RATE_RANGE_HZ = (0.1, 1000.0)
STIFFNESS_A_MAX_NPM = 1.0e6  #: CRASH3 A (cars: 2e4 to 8e4 N/m)
STIFFNESS_B_MAX_NPM2 = 1.0e8  #: CRASH3 B (cars: 2e5 to 3e6 N/m^2)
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

GLOBAL_GENES = ("collision_x_m", "collision_y_m", "restitution", "impulse_ratio")
VEHICLE_GENES = (
    "speed_kmh",
    "heading_deg",
    "sideslip_deg",
    "yaw_rate_degps",
    "stiffness_a_npm",
    "stiffness_b_npm2",
)
STIFFNESS_GENES = ("stiffness_a_npm", "stiffness_b_npm2")
#: Every gene a search space may bound.
GENE_NAMES = (
    *GLOBAL_GENES,
    *(f"{k}.{g}" for k in VEHICLE_KEYS for g in (*VEHICLE_GENES, "part_m")),
)
#: Physical range of each gene quantity: (low, high, unit, what it is, low excluded).
GENE_LIMITS: dict[str, tuple[float, float, str, str, bool]] = {
    "collision_x_m": (-PLACE_MAX_M, PLACE_MAX_M, "m", "a place", False),
    "collision_y_m": (-PLACE_MAX_M, PLACE_MAX_M, "m", "a place", False),
    "restitution": (0.0, 1.0, "", "the restitution", False),
    "impulse_ratio": (-IMPULSE_RATIO_MAX, IMPULSE_RATIO_MAX, "", "the impulse ratio", False),
    "speed_kmh": (0.0, SPEED_MAX_KMH, "km/h", "a speed", False),
    "heading_deg": (-ANGLE_MAX_DEG, ANGLE_MAX_DEG, "deg", "a heading", False),
    "sideslip_deg": (-SIDESLIP_MAX_DEG, SIDESLIP_MAX_DEG, "deg", "a side-slip angle", False),
    "yaw_rate_degps": (-YAW_RATE_MAX_DEGPS, YAW_RATE_MAX_DEGPS, "deg/s", "a yaw rate", False),
    "stiffness_a_npm": (0.0, STIFFNESS_A_MAX_NPM, "N/m", "the CRASH3 stiffness A", False),
    "stiffness_b_npm2": (0.0, STIFFNESS_B_MAX_NPM2, "N/m^2", "the CRASH3 stiffness B", True),
}
#: Search settings a scenario may give (the fields of pymrecon.algorithms.ga.SearchSettings).
SEARCH_SETTINGS: dict[str, type] = {
    "population": int,
    "generations": int,
    "elite": int,
    "crossover_fraction": float,
    "threshold_mm": float,
    "seed": int,
    "mutation_sigma": float,
    "mutation_shrink": float,
    "mutation_probability": float,
    "blend_alpha": float,
    "tournament_size": int,
    "child_mutation": float,
    "repair_tries": int,
    "placement": bool,
    "hall_of_fame_size": int,
    "evaluation_spaces": int,
    "refine_evaluations": int,
    "refine_target_mm": float,
    "refine_sigma": float,
    "refine_population": int,
}


def gene_field(name: str) -> str:
    """The name of a gene in a scenario file's [search.bounds] (part_m is collided_part)."""
    key, _, quantity = name.rpartition(".")
    if quantity == "part_m":
        quantity = "collided_part"
    return f"{key}.{quantity}" if key else quantity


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


def _point(name: str, value: object) -> tuple[float, float]:
    """A global point [x, y] (m): two finite numbers within +-PLACE_MAX_M."""
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise InputError(name, "must be [x, y] in metres")
    for v in value:
        check_finite(name, v)
        if abs(v) > PLACE_MAX_M:
            raise InputError(
                name, f"{v:g} m is beyond {PLACE_MAX_M:g} m from the origin: move the origin"
            )
    return (float(value[0]), float(value[1]))


def _set(obj: object, name: str, value: object) -> None:
    """Normalise a field of a frozen dataclass in its __post_init__."""
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class Scene:
    """Road and air: tyre-road friction, gravity, air density."""

    mu: float = 0.7
    g_mps2: float = 9.81
    air_density_kgpm3: float = 1.20

    def __post_init__(self) -> None:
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
        check_range("secondary_friction", self.secondary_friction, 0.0, FRICTION_MAX)
        if isinstance(self.contact_normal, str):
            if self.contact_normal not in VEHICLE_KEYS:
                raise InputError(
                    "contact_normal",
                    f'must be "A", "B" or an angle in degrees, got {self.contact_normal!r}',
                )
        else:
            check_range("contact_normal", self.contact_normal, -ANGLE_MAX_DEG, ANGLE_MAX_DEG, "deg")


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
class PreImpact:
    """The state just before the crash: the collision place and each vehicle's state."""

    collision_place_m: tuple[float, float]
    a: VehicleState
    b: VehicleState

    def __post_init__(self) -> None:
        _set(self, "collision_place_m", _point("collision_place_m", self.collision_place_m))
        for key, state in zip("ab", (self.a, self.b), strict=True):
            if not isinstance(state, VehicleState):
                raise InputError(key, f"must be a VehicleState, got {state!r}")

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
            _set(self, name, _point(name, getattr(self, name)))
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
            if name not in GENE_NAMES:
                raise InputError(
                    "bounds", f"unknown gene {name!r} (genes: {', '.join(GENE_NAMES)})"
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

    def __post_init__(self) -> None:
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

    Checked as a whole on construction: the measured rest markers fit each vehicle's
    marker spacing (within MARKER_SPACING_TOLERANCE) and the rest outlines do not overlap
    (more than REST_OVERLAP_TOLERANCE_M), crush widths fit their faces, collided-part
    bounds lie on one face, stiffness bounds come with crush evidence. Collided parts are
    wrapped to their canonical perimeter coordinates.
    """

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

    def __post_init__(self) -> None:
        vehicles = self._pair("vehicles", self.vehicles, Vehicle, required=True)
        for name, kind in (
            ("scene", Scene),
            ("impact", ImpactModel),
            ("simulation", SimulationSettings),
        ):
            if not isinstance(getattr(self, name), kind):
                raise InputError(name, f"must be a {kind.__name__}")
        for name in ("name", "description"):
            if not isinstance(getattr(self, name), str):
                raise InputError(name, f"must be a string, got {getattr(self, name)!r}")
        if self.pre_impact is not None:
            if not isinstance(self.pre_impact, PreImpact):
                raise InputError("pre_impact", "must be a PreImpact")
            self._wrap_parts(vehicles)
        evidence = self._pair("evidence", self.evidence, RestEvidence)
        if evidence is not None:
            self._check_evidence(vehicles, evidence)
        crush = self._pair("crush", self.crush, CrushEvidence)
        if crush is not None:
            self._check_crush(vehicles, crush)
        self._check_weights(crush is not None)
        if self.search is not None:
            if not isinstance(self.search, SearchSpace):
                raise InputError("search", "must be a SearchSpace")
            self._check_search(vehicles, crush)

    def _pair(self, name: str, value: object, kind: type, required: bool = False) -> tuple | None:
        if value is None and not required:
            return None
        if not isinstance(value, (tuple, list)) or len(value) != len(VEHICLE_KEYS):
            got = f"{len(value)}" if isinstance(value, (tuple, list)) else repr(value)
            raise InputError(
                name,
                f"pymrecon supports two vehicles, A and B, for now: give one {kind.__name__} "
                f"each, got {got}",
            )
        for key, item in zip(VEHICLE_KEYS, value, strict=True):
            if not isinstance(item, kind):
                raise InputError(f"{name}.{key}", f"must be a {kind.__name__}, got {item!r}")
        pair = tuple(value)
        _set(self, name, pair)
        return pair

    def _wrap_parts(self, vehicles: tuple[Vehicle, ...]) -> None:
        pre = self.pre_impact
        assert pre is not None
        states = []
        for state, vehicle in zip(pre.states(), vehicles, strict=True):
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

    def _check_evidence(
        self, vehicles: tuple[Vehicle, ...], evidence: tuple[RestEvidence, ...]
    ) -> None:
        crush = self._pair("crush", self.crush, CrushEvidence)
        for i, (key, vehicle, ev) in enumerate(zip(VEHICLE_KEYS, vehicles, evidence, strict=True)):
            measured = math.dist(ev.front_m, ev.rear_m)
            spacing = vehicle.length_m  # the centres of the front and rear faces
            shortened = (
                max(crush[i].depths_m) if crush and crush[i].face in ("front", "rear") else 0.0
            )
            low = spacing * (1.0 - MARKER_SPACING_TOLERANCE) - shortened
            if not low <= measured <= spacing * (1.0 + MARKER_SPACING_TOLERANCE):
                extra = f" and {shortened:g} m of crush" if shortened else ""
                raise InputError(
                    f"evidence.{key}",
                    f"front_m and rear_m are measured {measured:.2f} m apart, vehicle {key}'s "
                    f"markers are {spacing:.2f} m apart (tolerance "
                    f"{100 * MARKER_SPACING_TOLERANCE:g} %{extra}): give the positions of the "
                    "centres of its front and rear faces",
                )
        overlap = rest_overlap_m(vehicles, evidence)  # type: ignore[arg-type]
        crushed = sum(max(c.depths_m) for c in crush) if crush else UNMEASURED_CRUSH_M
        allowed = REST_OVERLAP_TOLERANCE_M + crushed
        if overlap > allowed:
            where = "the crush measured in [crush]" if crush else "unmeasured crush"
            raise InputError(
                "evidence",
                f"the rest outlines of A and B placed on the markers overlap by {overlap:.2f} m, "
                f"more than {where} can explain (at most {allowed:.2f} m): check the markers",
            )

    def _check_crush(self, vehicles: tuple[Vehicle, ...], crush: tuple[CrushEvidence, ...]) -> None:
        for key, vehicle, c in zip(VEHICLE_KEYS, vehicles, crush, strict=True):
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

    def _check_search(
        self, vehicles: tuple[Vehicle, ...], crush: tuple[CrushEvidence, ...] | None
    ) -> None:
        assert self.search is not None
        bounds = dict(self.search.bounds)
        for key, vehicle in zip(VEHICLE_KEYS, vehicles, strict=True):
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
