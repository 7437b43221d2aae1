"""Scenario files (TOML): strict reading into a Scenario, writing one (scenario_to_toml),
and writing evidence back.

Every problem is an InputError naming the file, the dotted field and what is wrong;
unknown keys are refused with the closest valid name suggested.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections import Counter
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Any

# tomlkit (for writing TOML) is imported by the functions that write: reading needs
# only tomllib, and tomlkit's import would cost `pymrecon simulate` a tenth of its time.
from pymrecon import __version__
from pymrecon.core.frames import local_to_global
from pymrecon.core.outline import FACES
from pymrecon.errors import InputError
from pymrecon.io.atomic import write_text_atomic
from pymrecon.model.evidence import (
    EDR,
    Direction,
    ExtraEvidence,
    ImpactPoint,
    PassedPose,
    PathPoint,
    TyreMark,
    VehicleEvidence,
)
from pymrecon.model.road import OBSTACLE_KINDS, FrictionZone, Obstacle
from pymrecon.model.scenario import (
    ANGLE_MAX_DEG,
    CRUSH_SIGMA_M,
    FREE_GENES,
    GLOBAL_GENES,
    MAX_VEHICLES,
    REST_SIGMA_M,
    SEARCH_SETTINGS,
    SIGMA_RANGE_M,
    VEHICLE_GENES,
    Bound,
    CrushEvidence,
    FreeState,
    ImpactModel,
    PreImpact,
    RestEvidence,
    Scenario,
    Scene,
    SearchSpace,
    SimulationSettings,
    VehicleState,
    check_name,
    check_sigma,
)
from pymrecon.model.vehicle import Vehicle, check_finite, check_range
from pymrecon.model.wheels import STATES, WHEEL_NAMES, WheelPhase, Wheels
from pymrecon.units import deg_to_rad

_MISSING = object()

VEHICLE_FIELDS = tuple(f.name for f in fields(Vehicle) if f.name != "name")
#: Vehicle fields without a default (the yaw inertia may come as a radius of gyration).
REQUIRED_VEHICLE_FIELDS = tuple(
    f.name for f in fields(Vehicle) if f.default is MISSING and f.name != "yaw_inertia_kgm2"
)
STATE_FIELDS = ("speed_kmh", "heading_deg", "sideslip_deg", "yaw_rate_degps")
#: Fields of the state of a vehicle outside the primary impact ([pre_impact.NAME]).
FREE_STATE_FIELDS = ("position_m", "heading_deg", "speed_kmh", "sideslip_deg", "yaw_rate_degps")
__all__ = [
    "FREE_GENES",
    "GLOBAL_GENES",
    "SEARCH_SETTINGS",
    "VEHICLE_GENES",
    "evidence_source",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_toml",
    "write_evidence",
]
#: Marks evidence that pymrecon simulated (and may overwrite in place).
SIMULATED_SOURCE = "simulated by pymrecon"


class _Table:
    """A TOML table read strictly: typed getters, and unknown keys refused at the end."""

    def __init__(self, data: dict[str, Any], path: str, source: str) -> None:
        self.data = data
        self.path = path
        self.source = source
        self.used: set[str] = set()
        self.known: set[str] = set()
        #: Where tables are vehicles: their names (an unknown table names a vehicle).
        self.vehicles: tuple[str, ...] = ()

    def field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, problem: str) -> InputError:
        return InputError(self.field(key), problem, self.source)

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is _MISSING:
                unknown = [k for k in self.data if k not in self.used and k not in self.known]
                close = difflib.get_close_matches(key, unknown, n=1)
                hint = f" ({close[0]!r} is no key here: a typo of it?)" if close else ""
                raise self.error(key, f"is required{hint}")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = _MISSING) -> Any:
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value
        return self._number(key, value)

    def _number(self, key: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number, got {shown(value)}")
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value}")
        return float(value)

    def integer(self, key: str, default: Any = _MISSING) -> Any:
        value = self.raw(key, default)
        if key not in self.data:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be a whole number, got {shown(value)}")
        return value

    def boolean(self, key: str) -> bool:
        value = self.raw(key)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {shown(value)}")
        return value

    def text(self, key: str, default: Any = _MISSING) -> Any:
        value = self.raw(key, default)
        if key in self.data and not isinstance(value, str):
            raise self.error(key, f"must be a string, got {shown(value)}")
        return value

    def point(self, key: str, default: Any = _MISSING) -> Any:
        value = self.raw(key, default)
        if key not in self.data:
            return value
        if not isinstance(value, list) or len(value) != 2:
            raise self.error(key, f"must be [x, y] in metres, got {shown(value)}")
        return (self._number(key, value[0]), self._number(key, value[1]))

    def table(self, key: str, required: bool = True) -> _Table | None:
        value = self.raw(key, _MISSING if required else None)
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(key, f"must be a table, got {shown(value)}")
        return _Table(value, self.field(key), self.source)

    def finish(self) -> None:
        for key in self.data:
            if key not in self.used:
                if self.vehicles and isinstance(self.data[key], dict):
                    raise self.error(
                        key,
                        f"{key!r} is not a vehicle of [vehicles] ({', '.join(self.vehicles)})",
                    )
                close = difflib.get_close_matches(key, sorted(self.used | self.known), n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise self.error(key, f"unknown key{hint}")

    def expect(self, *keys: str, vehicles: tuple[str, ...] = ()) -> _Table:
        """Declare keys that are valid here even when absent (for suggestions), and the
        vehicles whose tables these are."""
        self.known = set(keys) | set(vehicles)
        self.vehicles = vehicles
        return self


def shown(value: Any) -> str:
    """A value as a refusal names it: "a table", "a list of 3", else its repr."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return repr(value)


def _wrap(error: InputError, table: _Table) -> InputError:
    return error.within(table.path, table.source)


def read_toml(path: str | Path) -> dict[str, Any]:
    """The tables of a TOML file, or an InputError naming the file and what is wrong."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("", "no such file", source) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError("", f"cannot read: {exc}", source) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError("", f"not valid TOML: {exc}", source) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    return scenario_from_dict(read_toml(path), str(path))


def scenario_from_dict(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Build a Scenario from parsed TOML data (the same checks as a file)."""
    top = _Table(data, "", source).expect(
        "name",
        "description",
        "scene",
        "vehicles",
        "impact",
        "simulation",
        "pre_impact",
        "evidence",
        "search",
        "crush",
    )
    name = top.text("name", "")
    description = top.text("description", "")
    scene = _scene(top.table("scene", required=False), source)
    vehicles_t = top.table("vehicles")
    assert vehicles_t is not None
    vehicles, wheels = _vehicles(vehicles_t)
    impact = _impact(top.table("impact", required=False), source, tuple(vehicles))
    pair = impact.pair or (*vehicles,)[:2]
    simulation = _simulation(top.table("simulation", required=False), source)
    pre_t = top.table("pre_impact", required=False)
    pre = _pre_impact(pre_t, vehicles, pair) if pre_t else None
    ev_t = top.table("evidence", required=False)
    evidence, extra = _evidence(ev_t, vehicles) if ev_t else (None, None)
    search_t = top.table("search", required=False)
    search = _search(search_t, vehicles, pair) if search_t is not None else None
    crush_t = top.table("crush", required=False)
    crush, crush_weight, force_weight = _crush(crush_t, pair) if crush_t else (None, 100.0, 0.0)
    top.finish()
    try:
        scenario = Scenario(
            vehicles=vehicles,
            scene=scene,
            impact=impact,
            pre_impact=pre,
            evidence=evidence,
            simulation=simulation,
            search=search,
            crush=crush,
            crush_weight_mm_per_kj=crush_weight,
            crush_force_weight_mm_per_kn=force_weight,
            extra_evidence=extra,
            name=name,
            description=description,
            source=source,
            wheels=wheels,
        )
    except InputError as exc:
        raise exc.within("", source) from None
    return scenario


def _sub(table: _Table, key: str) -> _Table:
    sub = table.table(key)
    assert sub is not None
    return sub


def _build(cls: type, table: _Table, kwargs: dict[str, Any]) -> Any:
    try:
        return cls(**kwargs)
    except InputError as exc:
        raise _wrap(exc, table) from None


def _scene(t: _Table | None, source: str) -> Scene:
    if t is None:
        return Scene()
    t.expect("mu", "g_mps2", "air_density_kgpm3", "zones", "obstacles")
    kwargs: dict[str, Any] = {
        k: t.number(k) for k in ("mu", "g_mps2", "air_density_kgpm3") if t.has(k)
    }
    kwargs["zones"] = tuple(_zone(z) for z in _tables(t, "zones"))
    kwargs["obstacles"] = tuple(_obstacle(o) for o in _tables(t, "obstacles"))
    t.finish()
    return _build(Scene, t, kwargs)


def _zone(t: _Table) -> FrictionZone:
    """[[scene.zones]]: a simple polygon of its own tyre-road friction."""
    t.expect("name", "polygon_m", "mu")
    kwargs = {
        "name": t.text("name", ""),
        "polygon_m": _points(t, "polygon_m"),
        "mu": t.number("mu"),
    }
    t.finish()
    return _build(FrictionZone, t, kwargs)


def _obstacle(t: _Table) -> Obstacle:
    """[[scene.obstacles]]: a fixed convex polygon, polyline or circle."""
    t.expect("name", "kind", "points_m", "radius_m", "restitution", "friction")
    kind = _choice(t, "kind", OBSTACLE_KINDS)
    points = t.raw("points_m")
    if kind == "circle" and isinstance(points, list) and len(points) == 2:
        if not any(isinstance(p, list) for p in points):
            raise t.error("points_m", "a circle's points_m is its centre, one point: [[x, y]]")
    kwargs: dict[str, Any] = {"kind": kind, "points_m": _points(t, "points_m")}
    if kind == "circle" and not t.has("radius_m"):
        raise t.error("radius_m", "is required for a circle (its radius, m)")
    kwargs |= _optional(t, ("radius_m", "restitution", "friction"))
    kwargs["name"] = t.text("name", "")
    t.finish()
    return _build(Obstacle, t, kwargs)


def _choice(t: _Table, key: str, choices: tuple[str, ...], default: Any = _MISSING) -> Any:
    """A string among ``choices`` (a typo gets the closest suggested)."""
    value = t.raw(key, default)
    if key not in t.data:
        return value
    if not isinstance(value, str):
        raise t.error(key, f"must be one of {', '.join(choices)}, got {shown(value)}")
    if value not in choices:
        close = difflib.get_close_matches(value, choices, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise t.error(key, f"must be one of {', '.join(choices)}, got {value!r}{hint}")
    return value


#: Keys of [vehicles.NAME.wheels] and of its [after] table.
WHEELS_KEYS = (
    "state",
    *WHEEL_NAMES,
    "braking",
    "steer_deg",
    "rolling_resistance",
    "cornering_stiffness_per_rad",
    "after",
)
AFTER_KEYS = ("time_s", "state", *WHEEL_NAMES, "braking", "steer_deg")


def _wheels(t: _Table) -> Wheels:
    """[vehicles.NAME.wheels]: the states of the wheels after the impact, the vehicle's
    braking fraction and steer, its tyre data, and [after], a change of the states."""
    t.expect(*WHEELS_KEYS)
    states, braking = _phase_wheels(t, ("locked",) * 4)
    phase = _build(WheelPhase, t, {"states": states, "braking": braking})
    kwargs: dict[str, Any] = {"phase": phase}
    kwargs |= _optional(t, ("braking", "steer_deg", "rolling_resistance"))
    key = "cornering_stiffness_per_rad"
    if t.has(key):
        value = t.raw(key)
        if isinstance(value, list):
            if len(value) != 2:
                raise t.error(key, f"must be one number or [front, rear], got {shown(value)}")
            kwargs[key] = tuple(t._number(key, v) for v in value)
        else:
            kwargs[key] = t.number(key)
    a = t.table("after", required=False)
    if a is not None:
        a.expect(*AFTER_KEYS)
        change_s = a.number("time_s")
        try:
            check_finite("time_s", change_s, nonneg=True)
        except InputError as exc:
            raise _wrap(exc, a) from None
        states, own = _phase_wheels(a, phase.states, phase.braking)
        fill = a.number("braking", None)
        if fill is not None:
            try:
                check_range("braking", fill, 0.0, 1.0, "", "a fraction of mu x the wheel load")
            except InputError as exc:
                raise _wrap(exc, a) from None
            filled = tuple(
                fill if s == "braked" and b is None else b for s, b in zip(states, own, strict=True)
            )
            if filled == own:
                raise a.error(
                    "braking",
                    "no wheel of this phase is braked without a braking of its own: it would "
                    "brake none",
                )
            own = filled
        steer = a.number("steer_deg", None)
        _finish_wheels(a)
        kwargs["change_s"] = change_s
        kwargs["after"] = _build(
            WheelPhase, a, {"states": states, "braking": own, "steer_deg": steer}
        )
    _finish_wheels(t)
    return _build(Wheels, t, kwargs)


def _phase_wheels(
    t: _Table,
    defaults: tuple[str, ...],
    default_braking: tuple[float | None, ...] = (None,) * 4,
) -> tuple[tuple[str, ...], tuple[float | None, ...]]:
    """Each wheel's state and own braking fraction in a phase's table: ``state`` (every
    wheel's; absent: ``defaults``, each with its ``default_braking``), then FL, FR, RL, RR,
    each a state or {state, braking}."""
    common = _choice(t, "state", STATES, None)
    states = [common or d for d in defaults]
    braking: list[float | None] = [None] * 4 if common else list(default_braking)
    for i, name in enumerate(WHEEL_NAMES):
        if not t.has(name):
            continue
        if isinstance(t.raw(name), dict):
            w = _Table(t.data[name], t.field(name), t.source).expect("state", "braking")
            states[i] = _choice(w, "state", STATES, states[i])
            braking[i] = w.number("braking", None)
            w.finish()
        elif isinstance(t.data[name], str):
            states[i] = _choice(t, name, STATES)
            braking[i] = None
        else:
            raise t.error(
                name,
                f"must be a wheel state ({', '.join(STATES)}) or {{state = ..., braking = ...}},"
                f" got {shown(t.data[name])}",
            )
    return tuple(states), tuple(braking)


def _finish_wheels(t: _Table) -> None:
    """:meth:`_Table.finish`, with a key like a wheel's name told the wheels' names."""
    for key in t.data:
        if key not in t.used and len(key) == 2 and set(key.upper()) <= set("FRL"):
            hint = f"; did you mean {key.upper()!r}?" if key.upper() in WHEEL_NAMES else ""
            raise t.error(
                key,
                f"{key!r} is not a wheel: the wheels are FL (front left), FR (front right), "
                f"RL (rear left) and RR (rear right){hint}",
            )
    t.finish()


def _vehicle(t: _Table, key: str) -> tuple[Vehicle, Wheels | None]:
    """[vehicles.NAME]: the vehicle, and its [wheels] (None: not given, locked wheels)."""
    t.expect(*VEHICLE_FIELDS, "name", "radius_of_gyration_m", "wheels")
    kwargs: dict[str, Any] = {"name": t.text("name", key)}
    for f in VEHICLE_FIELDS:
        if t.has(f):
            kwargs[f] = t.number(f)
    if t.has("radius_of_gyration_m"):
        if "yaw_inertia_kgm2" in kwargs:
            raise t.error(
                "radius_of_gyration_m", "give yaw_inertia_kgm2 or radius_of_gyration_m, not both"
            )
        rzz = t.number("radius_of_gyration_m")
        if rzz <= 0:
            raise t.error("radius_of_gyration_m", f"must be > 0, got {rzz:g}")
        if "mass_kg" in kwargs:
            kwargs["yaw_inertia_kgm2"] = kwargs["mass_kg"] * rzz * rzz
    for required in REQUIRED_VEHICLE_FIELDS:
        if required not in kwargs:
            raise t.error(required, "is required")
    if "yaw_inertia_kgm2" not in kwargs:
        raise t.error("yaw_inertia_kgm2", "is required (or radius_of_gyration_m)")
    wheels_t = t.table("wheels", required=False)
    t.finish()
    try:
        vehicle = Vehicle(**kwargs)
    except InputError as exc:
        if exc.field == "yaw_inertia_kgm2" and t.has("radius_of_gyration_m"):
            exc = InputError("radius_of_gyration_m", exc.problem)
        raise _wrap(exc, t) from None
    return vehicle, None if wheels_t is None else _wheels(wheels_t)


def _vehicles(t: _Table) -> tuple[dict[str, Vehicle], dict[str, Wheels]]:
    """[vehicles.NAME] tables, two or more, in the order written, and the wheels of those
    that give them."""
    if len(t.data) < 2:
        raise InputError(
            t.path,
            f"needs two or more vehicles, [vehicles.A], [vehicles.B] ..., got {len(t.data)}",
            t.source,
        )
    if len(t.data) > MAX_VEHICLES:
        raise InputError(
            t.path, f"gives {len(t.data)} vehicles: at most {MAX_VEHICLES} are supported", t.source
        )
    out = {}
    wheels = {}
    for key in t.data:
        try:
            check_name(t.field(key), key)
        except InputError as exc:
            raise InputError(exc.field, exc.problem, t.source) from None
        out[key], w = _vehicle(_sub(t, key), key)
        if w is not None:
            wheels[key] = w
    t.finish()
    return out, wheels


def _impact(t: _Table | None, source: str, names: tuple[str, ...]) -> ImpactModel:
    if t is None:
        return ImpactModel()
    t.expect("restitution", "impulse_ratio", "contact_normal", "secondary_friction", "pair")
    kwargs: dict[str, Any] = {
        k: t.number(k) for k in ("restitution", "impulse_ratio", "secondary_friction") if t.has(k)
    }
    if t.has("pair"):
        pair = t.raw("pair")
        if not (
            isinstance(pair, list) and len(pair) == 2 and all(isinstance(n, str) for n in pair)
        ):
            raise t.error("pair", f'must be two vehicle names, ["A", "B"], got {shown(pair)}')
        for name in pair:
            if name not in names:
                raise t.error("pair", f"{name!r} is not a vehicle (vehicles: {', '.join(names)})")
        kwargs["pair"] = tuple(pair)
    if t.has("contact_normal"):
        value = t.raw("contact_normal")
        if isinstance(value, str):
            kwargs["contact_normal"] = value
        else:
            kwargs["contact_normal"] = t.number("contact_normal")
    t.finish()
    return _build(ImpactModel, t, kwargs)


def _simulation(t: _Table | None, source: str) -> SimulationSettings:
    if t is None:
        return SimulationSettings()
    kinds = {f.name: f.type for f in fields(SimulationSettings)}
    t.expect(*kinds)
    kwargs = {
        k: t.boolean(k) if kinds[k] in (bool, "bool") else t.number(k) for k in kinds if t.has(k)
    }
    t.finish()
    return _build(SimulationSettings, t, kwargs)


def _face(t: _Table, key: str = "face") -> str:
    face = t.text(key)
    if face not in FACES:
        close = difflib.get_close_matches(face, FACES, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise t.error(key, f"must be one of {', '.join(FACES)}, got {face!r}{hint}")
    return face


def _part(t: _Table, key: str, vehicle: Vehicle, ranged: bool = False) -> Any:
    """A collided part written as {face = "...", offset_m = ...} -> perimeter coordinate."""
    part = t.table(key)
    assert part is not None
    part.expect("face", "offset_m")
    face = _face(part)
    half = vehicle.face_half_length_m(face)
    if ranged:
        bound = _bound(part, "offset_m")
        for value in (bound.low, bound.high):
            if abs(value) > half + 1e-9:
                raise part.error(
                    "offset_m", f"{value:g} m is off the {face} face (|offset| <= {half:g} m)"
                )
        part.finish()
        low, high, likely = vehicle.part_range(face, bound.low, bound.high, bound.likely)
        return Bound(low, high, likely, bound.spread)
    offset = part.number("offset_m", 0.0)
    if abs(offset) > half + 1e-9:
        raise part.error(
            "offset_m", f"{offset:g} m is off the {face} face (|offset| <= {half:g} m)"
        )
    part.finish()
    return vehicle.part_from_face(face, offset)


def _pre_impact(t: _Table, vehicles: dict[str, Vehicle], pair: tuple[str, ...]) -> PreImpact:
    t.expect("collision_place_m", vehicles=tuple(vehicles))
    place = t.point("collision_place_m")
    states = []
    others: dict[str, FreeState] = {}
    for key in vehicles:
        if key in pair or not t.has(key):
            continue
        st = _sub(t, key)
        st.expect(*FREE_STATE_FIELDS)
        kwargs = {f: st.number(f) for f in FREE_STATE_FIELDS[1:] if st.has(f) or f == "heading_deg"}
        kwargs["position_m"] = st.point("position_m")
        st.finish()
        others[key] = _build(FreeState, st, kwargs)
    for key in pair:
        vehicle = vehicles[key]
        st = _sub(t, key)
        st.expect(*STATE_FIELDS, "collided_part")
        kwargs = {
            f: st.number(f) for f in STATE_FIELDS if st.has(f) or f in ("speed_kmh", "heading_deg")
        }
        kwargs["part_m"] = _part(st, "collided_part", vehicle)
        st.finish()
        states.append(_build(VehicleState, st, kwargs))
    t.finish()
    return _build(
        PreImpact, t, {"collision_place_m": place, "a": states[0], "b": states[1], "others": others}
    )


def _evidence(
    t: _Table, vehicles: dict[str, Vehicle]
) -> tuple[dict[str, RestEvidence], ExtraEvidence | None]:
    """[evidence]: each vehicle's rest markers (a vehicle or a point may be left out: not
    measured) and the evidence beyond them (pymrecon.model.evidence)."""
    t.expect("source", "sigma_m", "impact_point", vehicles=tuple(vehicles))
    t.text("source", "")  # provenance of the measurements, for the record
    sigma = _sigma(t, "sigma_m", REST_SIGMA_M)  # every point's, unless its own is given
    impact = _impact_point(t)
    out = {}
    extra: dict[str, VehicleEvidence] = {}
    for key, vehicle in vehicles.items():
        if not t.has(key):
            continue
        ev = _sub(t, key)
        ev.expect("front_m", "rear_m", "rest_pose", "sigma_m", "front_sigma_m", "rear_sigma_m",
                  *EXTRA_KEYS)  # fmt: skip
        both = _sigma(ev, "sigma_m", sigma)
        sigmas = {k: _sigma(ev, k, both) for k in ("front_sigma_m", "rear_sigma_m")}
        if ev.has("rest_pose"):
            if ev.has("front_m") or ev.has("rear_m"):
                raise ev.error("rest_pose", "give rest_pose or front_m and rear_m, not both")
            pose = _sub(ev, "rest_pose")
            pose.expect("x_m", "y_m", "heading_deg")
            cm = (pose.number("x_m"), pose.number("y_m"))
            heading_deg = pose.number("heading_deg")
            try:
                check_range("heading_deg", heading_deg, -ANGLE_MAX_DEG, ANGLE_MAX_DEG, "deg")
            except InputError as exc:
                raise _wrap(exc, pose) from None
            heading = deg_to_rad(heading_deg)
            pose.finish()
            pts = local_to_global(vehicle.markers_local(), cm, heading)
            kwargs = {"front_m": tuple(map(float, pts[0])), "rear_m": tuple(map(float, pts[1]))}
        else:
            kwargs = {k: ev.point(k, None) for k in ("front_m", "rear_m")}
        extra[key] = _vehicle_evidence(ev)
        ev.finish()
        out[key] = _build(RestEvidence, ev, kwargs | sigmas)
    t.finish()
    more = ExtraEvidence(impact, extra)
    return out, None if more.empty else more


#: Keys of a vehicle's [evidence.NAME] beyond its rest markers.
EXTRA_KEYS = ("direction", "path_points", "tyre_marks", "poses", "edr")


def _points(t: _Table, key: str) -> list[tuple[float, float]]:
    """A list of [x, y] points (m); how many the model checks."""
    value = t.raw(key)
    if not isinstance(value, list):
        raise t.error(key, f"must be a list of [x, y] points in metres, got {shown(value)}")
    out = []
    for p in value:
        if not isinstance(p, list) or len(p) != 2:
            raise t.error(key, f"must be a list of [x, y] points in metres, got {shown(p)} in it")
        out.append((t._number(key, p[0]), t._number(key, p[1])))
    return out


def _tables(t: _Table, key: str) -> list[_Table]:
    """An array of tables ([[evidence.A.tyre_marks]]), each read strictly."""
    value = t.raw(key, [])
    if isinstance(value, dict):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise t.error(key, f"must be tables ([[{t.field(key)}]]), got {shown(value)}")
    return [_Table(v, f"{t.field(key)}[{i}]", t.source) for i, v in enumerate(value)]


def _optional(t: _Table, keys: tuple[str, ...]) -> dict[str, Any]:
    """The numbers among ``keys`` that are given."""
    return {k: t.number(k) for k in keys if t.has(k)}


def _impact_point(t: _Table) -> ImpactPoint | None:
    p = t.table("impact_point", required=False)
    if p is None:
        return None
    p.expect("position_m", "region_m", "sigma_m")
    kwargs: dict[str, Any] = {"position_m": p.point("position_m", None)}
    if p.has("region_m"):
        kwargs["region_m"] = _points(p, "region_m")
    kwargs |= _optional(p, ("sigma_m",))
    p.finish()
    return _build(ImpactPoint, p, kwargs)


def _vehicle_evidence(ev: _Table) -> VehicleEvidence:
    """A vehicle's evidence beyond its rest markers (marks the keys used)."""
    direction = None
    d = ev.table("direction", required=False)
    if d is not None:
        d.expect("heading_deg", "sigma_deg")
        kwargs = {"heading_deg": d.number("heading_deg")} | _optional(d, ("sigma_deg",))
        d.finish()
        direction = _build(Direction, d, kwargs)
    path_points = []
    for q in _tables(ev, "path_points"):
        q.expect("position_m", "distance_m", "sigma_m")
        kwargs = {"position_m": q.point("position_m")} | _optional(q, ("distance_m", "sigma_m"))
        q.finish()
        path_points.append(_build(PathPoint, q, kwargs))
    marks = []
    for m in _tables(ev, "tyre_marks"):
        m.expect("wheel", "points_m", "sigma_m", "partial")
        kwargs = {"wheel": m.text("wheel"), "points_m": _points(m, "points_m")}
        kwargs |= _optional(m, ("sigma_m",))
        if m.has("partial"):
            kwargs["partial"] = m.boolean("partial")
        m.finish()
        marks.append(_build(TyreMark, m, kwargs))
    poses = []
    for q in _tables(ev, "poses"):
        q.expect("position_m", "heading_deg", "sigma_m", "sigma_deg")
        kwargs = {"position_m": q.point("position_m"), "heading_deg": q.number("heading_deg")}
        kwargs |= _optional(q, ("sigma_m", "sigma_deg"))
        q.finish()
        poses.append(_build(PassedPose, q, kwargs))
    edr = None
    e = ev.table("edr", required=False)
    if e is not None:
        keys = tuple(f.name for f in fields(EDR))
        e.expect(*keys)
        kwargs = _optional(e, keys)
        e.finish()
        edr = _build(EDR, e, kwargs)
    return VehicleEvidence(direction, tuple(path_points), tuple(marks), tuple(poses), edr)


def _crush(
    t: _Table, pair: tuple[str, ...]
) -> tuple[tuple[CrushEvidence, CrushEvidence], float, float]:
    t.expect("weight_mm_per_kj", "force_weight_mm_per_kn", "depth_sigma_m", vehicles=pair)
    depth_sigma = _sigma(t, "depth_sigma_m", CRUSH_SIGMA_M)
    weights = []
    for key, default in (("weight_mm_per_kj", 100.0), ("force_weight_mm_per_kn", 0.0)):
        weights.append(t.number(key, default))
        if weights[-1] < 0:
            raise t.error(key, f"must be >= 0, got {weights[-1]:g}")
    out = []
    for key in pair:
        c = _sub(t, key)
        c.expect(
            "depths_m", "width_m", "face", "stiffness_a_npm", "stiffness_b_npm2", "depth_sigma_m"
        )
        depths = c.raw("depths_m")
        if not isinstance(depths, list):
            raise c.error(
                "depths_m", f"must be a list of crush depths in metres, got {shown(depths)}"
            )
        kwargs: dict[str, Any] = {
            "depths_m": tuple(c._number("depths_m", v) for v in depths),
            "width_m": c.number("width_m"),
            "face": _face(c),
            "depth_sigma_m": _sigma(c, "depth_sigma_m", depth_sigma),
        }
        for k in ("stiffness_a_npm", "stiffness_b_npm2"):
            if c.has(k):
                kwargs[k] = c.number(k)
        c.finish()
        out.append(_build(CrushEvidence, c, kwargs))
    t.finish()
    return (out[0], out[1]), weights[0], weights[1]


def _sigma(t: _Table, key: str, default: float) -> float:
    """A measurement uncertainty (m): a number > 0 within SIGMA_RANGE_M, else ``default``."""
    if not t.has(key):
        return default
    value = t.number(key)
    try:
        check_sigma(key, value, SIGMA_RANGE_M)
    except InputError as exc:
        raise t.error(key, exc.problem) from None
    return value


def _bound(t: _Table, key: str) -> Bound:
    value = t.raw(key)
    if isinstance(value, list):
        if len(value) != 2:
            raise t.error(key, f"must be [low, high], got {shown(value)}")
        low, high = (t._number(key, v) for v in value)
        kwargs: dict[str, Any] = {"low": low, "high": high}
    elif isinstance(value, dict):
        b = _Table(value, t.field(key), t.source).expect("low", "high", "likely", "spread")
        kwargs = {k: b.number(k) for k in ("low", "high")}
        for k in ("likely", "spread"):
            if b.has(k):
                kwargs[k] = b.number(k)
        b.finish()
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        fixed = t._number(key, value)
        kwargs = {"low": fixed, "high": fixed}
    else:
        raise t.error(key, f"must be [low, high], a table or a number, got {shown(value)}")
    try:
        return Bound(**kwargs)
    except InputError as exc:
        raise InputError(
            t.field(key) + (f".{exc.field}" if exc.field else ""), exc.problem, t.source
        ) from None


def _search(t: _Table, vehicles: dict[str, Vehicle], pair: tuple[str, ...]) -> SearchSpace:
    t.expect(*SEARCH_SETTINGS, "bounds")
    settings: dict[str, float | int | bool] = {}
    for key, kind in SEARCH_SETTINGS.items():
        if t.has(key):
            if kind is bool:
                settings[key] = t.boolean(key)
            else:
                settings[key] = t.integer(key) if kind is int else t.number(key)
    from pymrecon.model.settings import SearchSettings  # the settings' own ranges, checked now

    try:
        SearchSettings(**settings)
    except InputError as exc:
        raise _wrap(exc, t) from None
    bounds: dict[str, Bound] = {}
    bt = t.table("bounds", required=False)
    if bt is not None:
        bt.expect(*GLOBAL_GENES, vehicles=tuple(vehicles))
        for gene in GLOBAL_GENES:
            if bt.has(gene):
                bounds[gene] = _bound(bt, gene)
        for key, vehicle in vehicles.items():
            if not bt.has(key):
                continue
            vt = _sub(bt, key)
            genes = VEHICLE_GENES if key in pair else FREE_GENES
            vt.expect(*genes, *(("collided_part",) if key in pair else ()))
            for gene in genes:
                if vt.has(gene):
                    bounds[f"{key}.{gene}"] = _bound(vt, gene)
            if key in pair and vt.has("collided_part"):
                bounds[f"{key}.part_m"] = _part(vt, "collided_part", vehicle, ranged=True)
            vt.finish()
        bt.finish()
    t.finish()
    return _build(SearchSpace, t, {"bounds": bounds, "settings": settings})


def evidence_source(path: str | Path) -> str | None:
    """The ``source`` of a scenario file's [evidence] ("" when not given), or None when the
    file has no [evidence] (or cannot be read as TOML: the caller reports that)."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    evidence = data.get("evidence")
    if not isinstance(evidence, dict):
        return None
    source = evidence.get("source", "")
    return source if isinstance(source, str) else ""


def evidence_is_measured(path: str | Path) -> bool:
    """Whether the file holds [evidence] that pymrecon did not simulate (measured)."""
    source = evidence_source(path)
    return source is not None and not source.startswith(SIMULATED_SOURCE)


def write_evidence(
    path: str | Path,
    evidence: dict[str, RestEvidence],
    note: str = "",
    dt_s: float | None = None,
    extra: ExtraEvidence | None = None,
) -> None:
    """Replace the [evidence] of a scenario file (``evidence`` by vehicle name), keeping its
    comments and layout; with ``dt_s``, also set [simulation] dt_s (the time step that
    produced the evidence)."""
    import tomlkit

    text = Path(path).read_text(encoding="utf-8")
    doc = tomlkit.parse(text)
    if dt_s is not None:
        simulation = doc.get("simulation")
        if isinstance(simulation, dict):
            simulation["dt_s"] = dt_s
        else:
            table = tomlkit.table()
            table.add("dt_s", dt_s)
            doc.add(tomlkit.nl())
            doc.add("simulation", table)
    old = doc.get("evidence")
    sigma = old.get("sigma_m") if isinstance(old, dict) else None
    head: dict[str, Any] = {"source": f"{SIMULATED_SOURCE} {__version__}{note}"}
    if sigma is not None:  # the analyst's stated uncertainty stays
        head["sigma_m"] = sigma
    # simulated rest points carry no sigma of their own: the file's [evidence] sigma_m (kept
    # above) or the default applies to them, as the analyst set it
    table = _evidence_table(
        tuple(evidence), tuple(evidence.values()), extra, 6, head, rest_sigmas=False
    )
    if "evidence" in doc:
        doc["evidence"] = table
    else:
        doc.add(tomlkit.nl())
        doc.add("evidence", table)
    write_text_atomic(path, tomlkit.dumps(doc))


def _evidence_table(
    names: tuple[str, ...],
    rest: tuple[RestEvidence, ...] | None,
    extra: ExtraEvidence | None,
    digits: int | None = None,
    head: dict[str, Any] | None = None,
    rest_sigmas: bool = True,
) -> Any:
    """[evidence] (``head``: its first keys) of these rest markers (by vehicle, in the
    order of ``names``) and extra evidence, every value written (sigmas too, the defaults
    as the values used)."""
    import tomlkit

    def num(v: float) -> float:
        return round(v, digits) if digits is not None else v

    def pt(p: tuple[float, float]) -> list[float]:
        return [num(p[0]), num(p[1])]

    out = tomlkit.table(is_super_table=not head)
    for k, v in (head or {}).items():
        out.add(k, v)
    if extra is not None and extra.impact_point is not None:
        ip = extra.impact_point
        table = tomlkit.table()
        if ip.position_m is not None:
            table.add("position_m", pt(ip.position_m))
        else:
            table.add("region_m", [pt(p) for p in ip.points()])
        table.add("sigma_m", ip.sigma)
        out.add("impact_point", table)
    for i, key in enumerate(names):
        table = tomlkit.table()
        ev = rest[i] if rest is not None else None
        if ev is not None:
            for name, point, sigma in (
                ("front", ev.front_m, ev.front_sigma_m),
                ("rear", ev.rear_m, ev.rear_sigma_m),
            ):
                if point is not None:
                    table.add(f"{name}_m", pt(point))
                    if rest_sigmas:
                        table.add(f"{name}_sigma_m", sigma)
        more = extra.vehicles.get(key) if extra is not None else None
        if more is not None:
            _add_vehicle_extra(table, more, pt)
        if len(table):
            out.add(key, table)
    if not len(out):  # nothing measured: an empty [evidence] (a super table is not written)
        return tomlkit.table()
    return out


def _add_vehicle_extra(table: Any, ev: VehicleEvidence, pt: Any) -> None:
    import tomlkit

    if ev.direction is not None:
        table.add(
            "direction",
            _inline({"heading_deg": ev.direction.heading_deg, "sigma_deg": ev.direction.sigma}),
        )
    if ev.edr is not None:
        values = {f.name: getattr(ev.edr, f.name) for f in fields(EDR)}
        table.add("edr", _inline({k: v for k, v in values.items() if v is not None}))
    if ev.path_points:
        array = tomlkit.aot()
        for q in ev.path_points:
            item = tomlkit.table()
            item.add("position_m", pt(q.position_m))
            if q.distance_m is not None:
                item.add("distance_m", q.distance_m)
            item.add("sigma_m", q.sigma)
            array.append(item)
        table.add("path_points", array)
    if ev.tyre_marks:
        array = tomlkit.aot()
        for m in ev.tyre_marks:
            item = tomlkit.table()
            item.add("wheel", m.wheel)
            item.add("sigma_m", m.sigma)
            if m.partial:
                item.add("partial", True)
            item.add("points_m", [pt(p) for p in m.points_m])
            array.append(item)
        table.add("tyre_marks", array)
    if ev.poses:
        array = tomlkit.aot()
        for q in ev.poses:
            item = tomlkit.table()
            item.add("position_m", pt(q.position_m))
            item.add("heading_deg", q.heading_deg)
            item.add("sigma_m", q.sigmas[0])
            item.add("sigma_deg", q.sigmas[1])
            array.append(item)
        table.add("poses", array)


def scenario_to_toml(scenario: Scenario) -> str:
    """A scenario file (TOML) of a valid Scenario: :func:`scenario_from_dict` of it gives the
    scenario back (apart from ``source``; collided parts, written as a face and an offset,
    to rounding). Every value is written, defaults too, so the file says all it assumes
    (but for what only changes the layout: an empty name, a wheel's state when the common
    one, a braking fraction no wheel takes when 0)."""
    import tomlkit

    doc = tomlkit.document()
    doc.add(tomlkit.comment(f"written by pymrecon {__version__}"))
    doc.add("name", scenario.name)
    doc.add("description", scenario.description)
    doc.add("scene", _scene_table(scenario.scene))
    vehicles = tomlkit.table(is_super_table=True)
    for key, vehicle in zip(scenario.names, scenario.vehicles, strict=True):
        table = tomlkit.table()
        table.add("name", vehicle.name)
        for name in VEHICLE_FIELDS:
            table.add(name, getattr(vehicle, name))
        if key in scenario.wheels:
            try:
                table.add("wheels", _wheels_table(scenario.wheels[key]))
            except InputError as exc:
                raise exc.within(f"vehicles.{key}.wheels") from None
        vehicles.add(key, table)
    doc.add("vehicles", vehicles)
    impact = _values(scenario.impact)
    impact["pair"] = list(scenario.pair)
    doc.add("impact", impact)
    doc.add("simulation", _values(scenario.simulation))
    if scenario.pre_impact is not None:
        pre = tomlkit.table()
        pre.add("collision_place_m", list(scenario.pre_impact.collision_place_m))
        for key, vehicle, state in zip(
            scenario.pair, scenario.pair_vehicles, scenario.pre_impact.states(), strict=True
        ):
            table = tomlkit.table()
            for name in STATE_FIELDS:
                table.add(name, getattr(state, name))
            face, offset = vehicle.face_of_part(state.part_m)
            table.add("collided_part", _inline({"face": face, "offset_m": _offset(offset)}))
            pre.add(key, table)
        for key, free in scenario.pre_impact.others.items():
            table = tomlkit.table()
            table.add("position_m", list(free.position_m))
            for name in FREE_STATE_FIELDS[1:]:
                table.add(name, getattr(free, name))
            pre.add(key, table)
        doc.add("pre_impact", pre)
    if scenario.search is not None:
        doc.add("search", _search_table(scenario))
    if scenario.evidence is not None or scenario.extra_evidence is not None:
        doc.add(
            "evidence", _evidence_table(scenario.names, scenario.evidence, scenario.extra_evidence)
        )
    if scenario.crush is not None:
        crush = tomlkit.table()
        crush.add("weight_mm_per_kj", scenario.crush_weight_mm_per_kj)
        crush.add("force_weight_mm_per_kn", scenario.crush_force_weight_mm_per_kn)
        for key, c in zip(scenario.pair, scenario.crush, strict=True):
            table = tomlkit.table()
            table.add("face", c.face)
            table.add("depths_m", list(c.depths_m))
            table.add("width_m", c.width_m)
            table.add("depth_sigma_m", c.depth_sigma_m)
            for name in ("stiffness_a_npm", "stiffness_b_npm2"):
                if getattr(c, name) is not None:
                    table.add(name, getattr(c, name))
            crush.add(key, table)
        doc.add("crush", crush)
    return tomlkit.dumps(doc)


def _scene_table(scene: Scene) -> Any:
    """[scene], its [[scene.zones]] and [[scene.obstacles]] (an empty name and an
    obstacle's zero radius left out; the contact coefficients written, defaults too)."""
    import tomlkit

    table = tomlkit.table()
    for name in ("mu", "g_mps2", "air_density_kgpm3"):
        table.add(name, getattr(scene, name))
    if scene.zones:
        zones = tomlkit.aot()
        for z in scene.zones:
            item = tomlkit.table()
            if z.name:
                item.add("name", z.name)
            item.add("polygon_m", [list(p) for p in z.polygon_m])
            item.add("mu", z.mu)
            zones.append(item)
        table.add("zones", zones)
    if scene.obstacles:
        obstacles = tomlkit.aot()
        for o in scene.obstacles:
            item = tomlkit.table()
            if o.name:
                item.add("name", o.name)
            item.add("kind", o.kind)
            item.add("points_m", [list(p) for p in o.points_m])
            if o.radius_m != 0.0:
                item.add("radius_m", o.radius_m)
            item.add("restitution", o.restitution)
            item.add("friction", o.friction)
            obstacles.append(item)
        table.add("obstacles", obstacles)
    return table


def _wheels_table(w: Wheels) -> Any:
    """[vehicles.NAME.wheels] of ``w``: the states compactly (a common ``state`` and the
    wheels that differ), the vehicle's braking fraction when some wheel takes it (or it
    is not 0), its steer and tyre data always, and [after] if the states change."""
    import tomlkit

    table = tomlkit.table()  # (the first phase steers by the vehicle's steer: Wheels)
    _add_phase(table, w.phase, ("locked",) * 4)
    if w.has_braked or w.braking != 0.0:
        table.add("braking", w.braking)
    table.add("steer_deg", w.steer_deg)
    table.add("rolling_resistance", w.rolling_resistance)
    front, rear = w.cornering_stiffness_per_rad
    table.add("cornering_stiffness_per_rad", front if front == rear else [front, rear])
    if w.after is not None:
        after = tomlkit.table()
        after.add("time_s", w.change_s)
        _add_phase(after, w.after, w.phase.states, w.phase.braking)
        if w.after.steer_deg is not None:
            after.add("steer_deg", w.after.steer_deg)
        table.add("after", after)
    return table


def _add_phase(
    table: Any,
    phase: WheelPhase,
    defaults: tuple[str, ...],
    default_braking: tuple[float | None, ...] = (None,) * 4,
) -> None:
    """A phase's states as few keys as read back the same: no ``state`` (the wheels then
    take ``defaults`` with ``default_braking``, as [after] takes the first phase's) or one
    common to all (with no braking of their own), then each wheel that differs."""
    bases: list[tuple[str | None, tuple[str, ...], tuple[float | None, ...]]] = [
        (None, defaults, default_braking)
    ]
    bases += [(s, (s,) * 4, (None,) * 4) for s, _ in Counter(phase.states).most_common()]

    def entries(states: tuple[str, ...], braking: tuple[float | None, ...]) -> list[int]:
        return [
            i
            for i, (s, b) in enumerate(zip(phase.states, phase.braking, strict=True))
            if s != states[i] or b != braking[i]
        ]

    common, base, base_braking = min(
        bases, key=lambda c: len(entries(c[1], c[2])) + (c[0] is not None)
    )
    if common is not None:
        table.add("state", common)
    for i in entries(base, base_braking):
        name, state, braking = WHEEL_NAMES[i], phase.states[i], phase.braking[i]
        table.add(name, state if braking is None else _inline({"state": state, "braking": braking}))


def _offset(offset_m: float) -> float:
    """An offset along a face to 1e-12 m: the number people wrote, not its rounding noise."""
    return round(offset_m, 12) + 0.0


def _values(obj: Any) -> Any:
    import tomlkit

    table = tomlkit.table()
    for f in fields(obj):
        table.add(f.name, getattr(obj, f.name))
    return table


def _inline(values: dict[str, Any]) -> Any:
    import tomlkit

    table = tomlkit.inline_table()
    table.update(values)
    return table


def _bound_item(bound: Bound, low: float, high: float, likely: float | None) -> Any:
    """A bound as [low, high], or {low, high, likely, spread} when it has either."""
    if bound.likely is None and bound.spread is None:
        return [low, high]
    values: dict[str, Any] = {"low": low, "high": high}
    if likely is not None:
        values["likely"] = likely
    if bound.spread is not None:
        values["spread"] = bound.spread
    return _inline(values)


def _search_table(scenario: Scenario) -> Any:
    import tomlkit

    search = scenario.search
    assert search is not None
    table = tomlkit.table()
    for key, value in search.settings.items():
        table.add(key, value)
    if not search.bounds:
        return table
    bounds = tomlkit.table()
    for gene in GLOBAL_GENES:
        if gene in search.bounds:
            b = search.bounds[gene]
            bounds.add(gene, _bound_item(b, b.low, b.high, b.likely))
    for key, vehicle in zip(scenario.names, scenario.vehicles, strict=True):
        sub = tomlkit.table()
        for gene in VEHICLE_GENES if key in scenario.pair else FREE_GENES:
            b = search.bounds.get(f"{key}.{gene}")
            if b is not None:
                sub.add(gene, _bound_item(b, b.low, b.high, b.likely))
        part = search.bounds.get(f"{key}.part_m")
        if part is not None:
            on_face = vehicle.part_range_on_face(part.low, part.high)
            assert on_face is not None  # a valid Scenario's part bounds lie on one face
            face, low, high = on_face
            likely = None if part.likely is None else vehicle.offset_on_face(face, part.likely)
            offsets = _bound_item(
                part, _offset(low), _offset(high), None if likely is None else _offset(likely)
            )
            sub.add("collided_part", _inline({"face": face, "offset_m": offsets}))
        if len(sub):
            bounds.add(key, sub)
    table.add("bounds", bounds)
    return table
