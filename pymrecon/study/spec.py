"""Study files (TOML), read strictly: every problem is an InputError naming the study file
and the field, and unknown keys are refused with the closest valid name suggested.

::

    name = "Friction and masses"
    scenarios = ["../oblique_lateral.toml", "../more/*.toml"]  # files or globs, relative
                                                               # to this file
    seed = 2024        # the study's seed: the draws, and the tasks' seeds
    repeats = 1        # reconstructions per scenario and draw, each seeded from the study
                       # seed and its place; or seeds = [1, 2]: these search seeds for
                       # every draw (common random numbers)
    draws = 64         # input draws (the base sample of a Sobol analysis)
    plan = "lhs"       # random, lhs or sobol (scipy.stats.qmc); saltelli for Sobol indices
    sensitivity = "sobol"  # Sobol indices of every speed (SALib); needs plan saltelli
    retries = 2        # runs again of a task whose worker died or that raised

    [search]           # settings of every reconstruction, over each scenario's [search]
    generations = 20

    [inputs]           # the inputs sampled, each a dotted field of the scenario files
    scene.mu = {normal = [0.7, 0.05]}
    vehicles.A.mass_kg = {uniform = [1350, 1450]}
    vehicles.B.mass_kg = {uniform = [0.95, 1.05], relative = true}  # x its own value

Distributions: ``normal = [mean, sd]``, ``uniform = [low, high]``, ``truncnormal = [mean,
sd, low, high]``; ``relative = true`` makes the numbers factors of each scenario's own value.
"""

from __future__ import annotations

import difflib
import glob
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pymrecon.errors import InputError
from pymrecon.io.scenario_file import SEARCH_SETTINGS, read_toml, scenario_from_dict, shown
from pymrecon.model.scenario import GLOBAL_GENES, Scenario
from pymrecon.model.settings import SearchSettings

#: Distributions and the names of their numbers.
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "normal": ("mean", "sd"),
    "uniform": ("low", "high"),
    "truncnormal": ("mean", "sd", "low", "high"),
}
PLANS = ("random", "lhs", "sobol", "saltelli")
SENSITIVITIES = ("sobol",)
TOP_KEYS = (
    "name",
    "description",
    "scenarios",
    "seed",
    "seeds",
    "repeats",
    "draws",
    "plan",
    "sensitivity",
    "retries",
    "search",
    "inputs",
)
#: Bounds of the counts a study file gives.
MAX_DRAWS = 1 << 20
MAX_REPEATS = 1000
MAX_RETRIES = 10
MAX_TASKS = 1_000_000
#: Seeds are unsigned 32-bit numbers (numpy's SeedSequence takes any, the GA any int).
MAX_SEED = (1 << 32) - 1
#: A unit draw is kept this far from 0 and 1, where a normal's quantile is infinite.
_UNIT_EPS = 1e-12


def _number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


@dataclass(frozen=True)
class Distribution:
    """A distribution of one input: its kind (a key of DISTRIBUTIONS) and numbers; with
    ``relative`` its values are factors of each scenario's own value."""

    kind: str
    params: tuple[float, ...]
    relative: bool = False

    def ppf(self, u: Any) -> np.ndarray:
        """The quantiles at ``u`` in (0, 1) (clipped away from 0 and 1): how the unit draws
        of every plan become draws of this distribution."""
        from scipy import stats

        q = np.clip(np.asarray(u, dtype=float), _UNIT_EPS, 1.0 - _UNIT_EPS)
        p = self.params
        if self.kind == "normal":
            return np.asarray(stats.norm.ppf(q, loc=p[0], scale=p[1]), dtype=float)
        if self.kind == "uniform":
            return p[0] + q * (p[1] - p[0])
        a, b = (p[2] - p[0]) / p[1], (p[3] - p[0]) / p[1]
        return np.asarray(stats.truncnorm.ppf(q, a, b, loc=p[0], scale=p[1]), dtype=float)

    @property
    def centre(self) -> float:
        """The median (a value the checks try)."""
        return float(self.ppf(0.5))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {self.kind: list(self.params)}
        if self.relative:
            out["relative"] = True
        return out

    def describe(self) -> str:
        names = DISTRIBUTIONS[self.kind]
        text = ", ".join(f"{n} {v:g}" for n, v in zip(names, self.params, strict=True))
        return f"{self.kind} ({text}){' x its own value' if self.relative else ''}"


@dataclass(frozen=True)
class StudyInput:
    """An input sampled: a dotted field of the scenario files and its distribution."""

    field: str
    distribution: Distribution


@dataclass(frozen=True)
class StudyScenario:
    """A scenario of the study: its label (its path as the study file's folder sees it),
    its path, its parsed TOML (what the tasks change) and the scenario it reads as."""

    label: str
    path: Path
    data: dict[str, Any] = field(repr=False)
    scenario: Scenario = field(repr=False)
    #: Each input's own value in the file (None where the file does not give it).
    nominal: dict[str, float | None] = field(default_factory=dict)

    def value(self, item: StudyInput, drawn: float) -> float:
        """The value the field takes for a draw (a factor of its own value if relative)."""
        if item.distribution.relative:
            own = self.nominal[item.field]
            assert own is not None  # checked when the study was read
            return own * drawn
        return drawn


@dataclass(frozen=True)
class Study:
    """A study file, read and checked (see the module's docstring)."""

    source: str
    name: str
    scenarios: tuple[StudyScenario, ...]
    inputs: tuple[StudyInput, ...]
    seed: int
    #: Search seeds for every draw (common random numbers), or None: ``repeats`` seeds
    #: per scenario and draw, each from the study seed and its place.
    seeds: tuple[int, ...] | None
    repeats: int
    draws: int
    plan: str
    sensitivity: str | None
    retries: int
    #: Settings of every reconstruction, over each scenario's [search].
    search: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    @property
    def runs_per_draw(self) -> int:
        """Reconstructions of one scenario at one draw."""
        return len(self.seeds) if self.seeds is not None else self.repeats

    @property
    def rows(self) -> int:
        """Input rows of the plan: the draws, or for Saltelli's design draws x (inputs + 2)."""
        if not self.inputs:
            return 1
        if self.plan == "saltelli":
            return self.draws * (len(self.inputs) + 2)
        return self.draws

    @property
    def tasks(self) -> int:
        return len(self.scenarios) * self.rows * self.runs_per_draw

    def error(self, key: str, problem: str) -> InputError:
        return InputError(key, problem, self.source)


class _Reader:
    """The top table of a study file, read strictly."""

    def __init__(self, data: dict[str, Any], source: str) -> None:
        self.data = data
        self.source = source

    def error(self, key: str, problem: str) -> InputError:
        return InputError(key, problem, self.source)

    def integer(self, key: str, default: int | None, low: int, high: int) -> int | None:
        if key not in self.data:
            return default
        value = self.data[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be a whole number, got {shown(value)}")
        if not low <= value <= high:
            raise self.error(key, f"must be within [{low}, {high}], got {value}")
        return value

    def text(self, key: str, default: str | None, choices: tuple[str, ...] = ()) -> str | None:
        if key not in self.data:
            return default
        value = self.data[key]
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {shown(value)}")
        if choices and value not in choices:
            close = difflib.get_close_matches(value, choices, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise self.error(key, f"must be one of {', '.join(choices)}, got {value!r}{hint}")
        return value

    def unknown(self) -> None:
        for key in self.data:
            if key not in TOP_KEYS:
                close = difflib.get_close_matches(key, TOP_KEYS, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise self.error(key, f"unknown key{hint}")


def load_study(path: str | Path) -> Study:
    """Read and check a study file: its scenarios loaded (each refused in its own terms),
    each input a number that every scenario gives or may give and does not search, each
    setting valid for every scenario."""
    source = str(path)
    data = read_toml(path)
    top = _Reader(data, source)
    top.unknown()
    name = top.text("name", None) or Path(path).stem
    description = top.text("description", "") or ""
    base = Path(path).parent
    scenarios = _scenarios(top, base)
    inputs = _inputs(top)
    seed = top.integer("seed", 1, 0, MAX_SEED)
    assert seed is not None
    seeds = _seeds(top)
    repeats = top.integer("repeats", None, 1, MAX_REPEATS)
    if seeds is not None and repeats is not None:
        raise top.error(
            "repeats",
            "contradicts seeds: give seeds (these search seeds for every draw) or repeats "
            "(seeds from the study seed), not both",
        )
    sensitivity = top.text("sensitivity", None, SENSITIVITIES)
    plan = top.text("plan", None, PLANS)
    draws = top.integer("draws", None, 1, MAX_DRAWS)
    if not inputs:
        for key, given in (("draws", draws), ("plan", plan), ("sensitivity", sensitivity)):
            if given is not None:
                raise top.error(key, "needs [inputs]: the distributions to draw from")
        plan, draws = "random", 1
    else:
        if draws is None:
            raise top.error("draws", "is required with [inputs]: how many draws to make")
        if plan is None:
            plan = "saltelli" if sensitivity == "sobol" else "lhs"
        if sensitivity == "sobol" and plan != "saltelli":
            raise top.error(
                "plan",
                f"sensitivity = 'sobol' needs Saltelli's design: plan = 'saltelli' (or no "
                f"plan), got {plan!r}",
            )
        if plan == "saltelli" and sensitivity != "sobol":
            raise top.error("plan", "'saltelli' is the design of sensitivity = 'sobol': give that")
        if sensitivity == "sobol" and draws < 2:
            raise top.error("draws", "Sobol indices need at least 2 draws (64 or more to trust)")
        if plan in ("sobol", "saltelli") and draws & (draws - 1):
            below = 1 << (draws.bit_length() - 1)
            raise top.error(
                "draws",
                f"a Sobol sequence needs a power of 2, got {draws} (take {below} or {2 * below})",
            )
    retries = top.integer("retries", 2, 0, MAX_RETRIES)
    assert retries is not None
    search = _search(top, scenarios)
    study = Study(
        source=source,
        name=name,
        scenarios=tuple(_with_nominal(s, inputs, source) for s in scenarios),
        inputs=inputs,
        seed=seed,
        seeds=seeds,
        repeats=repeats or 1,
        draws=draws,
        plan=plan,
        sensitivity=sensitivity,
        retries=retries,
        search=search,
        description=description,
    )
    if study.tasks > MAX_TASKS:
        raise top.error("draws", f"the study would run {study.tasks} tasks: at most {MAX_TASKS}")
    return study


def _scenarios(top: _Reader, base: Path) -> list[StudyScenario]:
    raw = top.data.get("scenarios")
    if raw is None:
        raise top.error("scenarios", "is required: the scenario files (or globs) to reconstruct")
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not raw or not all(isinstance(p, str) for p in raw):
        raise top.error("scenarios", f"must be a list of file names or globs, got {shown(raw)}")
    found: dict[str, Path] = {}
    for pattern in raw:
        target = base / pattern
        if glob.has_magic(pattern):
            matches = sorted(glob.glob(str(target)))
            files = [Path(m) for m in matches if Path(m).is_file()]
            if not files:
                raise top.error("scenarios", f"{pattern!r} matches no file (in {base or '.'})")
        else:
            if not target.is_file():
                why = "is a folder, not a file" if target.is_dir() else "no such file"
                raise top.error("scenarios", f"{pattern!r}: {why} ({os.path.normpath(target)})")
            files = [target]
        for file in files:
            # labelled as the study file names it: relative to its folder, or absolute
            label = file if Path(pattern).is_absolute() else Path(os.path.relpath(file, base))
            found.setdefault(str(file.resolve()), (Path(os.path.normpath(file)), label))
    out = []
    for file, label in found.values():
        data = read_toml(file)
        scenario = scenario_from_dict(data, str(file))  # refused in its own terms
        out.append(StudyScenario(label=label.as_posix(), path=file, data=data, scenario=scenario))
    from pymrecon.inference.problem import ReconstructionProblem

    for s in out:
        ReconstructionProblem.from_scenario(s.scenario)  # evidence and genes to search
    return out


def _seeds(top: _Reader) -> tuple[int, ...] | None:
    raw = top.data.get("seeds")
    if raw is None:
        return None
    if isinstance(raw, int) and not isinstance(raw, bool):
        raw = [raw]
    if not isinstance(raw, list) or not raw:
        raise top.error("seeds", f"must be a list of whole numbers, got {shown(raw)}")
    for value in raw:
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SEED:
            raise top.error(
                "seeds", f"each must be a whole number in [0, {MAX_SEED}], got {value!r}"
            )
    if len(set(raw)) != len(raw):
        raise top.error("seeds", f"a seed is given twice: {raw}")
    return tuple(raw)


def _inputs(top: _Reader) -> tuple[StudyInput, ...]:
    raw = top.data.get("inputs")
    if raw is None:
        return ()
    if not isinstance(raw, dict):
        raise top.error("inputs", f"must be a table of distributions, got {shown(raw)}")
    leaves: list[tuple[str, Any]] = []

    def walk(table: dict[str, Any], prefix: str) -> None:
        for key, value in table.items():
            name = f"{prefix}.{key}" if prefix else key
            nested = (
                isinstance(value, dict)
                and value
                and not any(k in DISTRIBUTIONS or k == "relative" for k in value)
                and all(isinstance(v, dict) for v in value.values())
            )
            if nested:
                walk(value, name)
            else:
                leaves.append((name, value))

    walk(raw, "")
    out = []
    seen: set[str] = set()
    for name, value in leaves:
        key = f"inputs.{name}"
        if name in seen:
            raise top.error(key, "is given twice")
        seen.add(name)
        out.append(StudyInput(name, _distribution(top, key, value)))
    if not out:
        raise top.error("inputs", "is empty: give a distribution, or leave the table out")
    return tuple(out)


def _distribution(top: _Reader, key: str, value: Any) -> Distribution:
    example = "{normal = [mean, sd]} or {uniform = [low, high]}"
    if not isinstance(value, dict):
        raise top.error(key, f"must be a distribution such as {example}, got {shown(value)}")
    kinds = [k for k in value if k in DISTRIBUTIONS]
    for k in value:
        if k not in DISTRIBUTIONS and k != "relative":
            close = difflib.get_close_matches(k, [*DISTRIBUTIONS, "relative"], n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise top.error(
                f"{key}.{k}", f"unknown key{hint} (distributions: {', '.join(DISTRIBUTIONS)})"
            )
    if len(kinds) != 1:
        raise top.error(key, f"must give one distribution such as {example}, got {len(kinds)}")
    kind = kinds[0]
    names = DISTRIBUTIONS[kind]
    numbers = value[kind]
    field_key = f"{key}.{kind}"
    if not isinstance(numbers, list) or len(numbers) != len(names):
        raise top.error(field_key, f"must be [{', '.join(names)}], got {shown(numbers)}")
    for n, v in zip(names, numbers, strict=True):
        if not _number(v):
            raise top.error(field_key, f"{n} must be a finite number, got {shown(v)}")
    p = tuple(float(v) for v in numbers)
    if kind in ("normal", "truncnormal") and not p[1] > 0:
        raise top.error(field_key, f"the standard deviation (sd) must be > 0, got {p[1]:g}")
    if kind == "uniform" and not p[0] < p[1]:
        raise top.error(field_key, f"low must be below high, got [{p[0]:g}, {p[1]:g}]")
    if kind == "truncnormal":
        if not p[2] < p[3]:
            raise top.error(field_key, f"low must be below high, got [{p[2]:g}, {p[3]:g}]")
        from scipy import stats

        mass = stats.norm.cdf((p[3] - p[0]) / p[1]) - stats.norm.cdf((p[2] - p[0]) / p[1])
        if mass < 1e-9:
            raise top.error(field_key, "[low, high] holds none of the normal's probability")
    relative = value.get("relative", False)
    if not isinstance(relative, bool):
        raise top.error(f"{key}.relative", f"must be true or false, got {shown(relative)}")
    return Distribution(kind, p, relative)


def _search(top: _Reader, scenarios: list[StudyScenario]) -> dict[str, Any]:
    raw = top.data.get("search", {})
    if not isinstance(raw, dict):
        raise top.error("search", f"must be a table of search settings, got {shown(raw)}")
    out: dict[str, Any] = {}
    for key, value in raw.items():
        field_key = f"search.{key}"
        if key == "seed":
            raise top.error(
                field_key,
                "each task gets its seed from the study: give seed, seeds or repeats at the top",
            )
        if key == "bounds":
            raise top.error(field_key, "the bounds are each scenario's own ([search.bounds])")
        kind = SEARCH_SETTINGS.get(key)
        if kind is None:
            close = difflib.get_close_matches(key, list(SEARCH_SETTINGS), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise top.error(field_key, f"unknown setting{hint}")
        if kind is bool and not isinstance(value, bool):
            raise top.error(field_key, f"must be true or false, got {shown(value)}")
        if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
            raise top.error(field_key, f"must be a whole number, got {shown(value)}")
        if kind is float and not _number(value):
            raise top.error(field_key, f"must be a finite number, got {shown(value)}")
        out[key] = value
    for s in scenarios:
        given = dict(s.scenario.search.settings) if s.scenario.search else {}
        try:
            SearchSettings(**{**given, **out})
        except InputError as exc:
            where = "" if exc.field in out else f" (with {s.label}'s [search])"
            raise top.error(f"search.{exc.field}", f"{exc.problem}{where}") from None
    return out


def settings_of(study: Study, scenario: StudyScenario, seed: int) -> SearchSettings:
    """The settings of one task: the scenario's [search], the study's [search], its seed."""
    given = dict(scenario.scenario.search.settings) if scenario.scenario.search else {}
    return SearchSettings(**{**given, **study.search, "seed": seed})


def set_field(data: dict[str, Any], dotted: str, value: float) -> dict[str, Any]:
    """A copy of parsed TOML ``data`` with the dotted field set (the tables on its path
    copied, the rest shared)."""
    parts = dotted.split(".")
    out = dict(data)
    node = out
    for part in parts[:-1]:
        child = dict(node.get(part, {}))
        node[part] = child
        node = child
    node[parts[-1]] = value
    return out


def _searched_as(field_name: str, data: dict[str, Any]) -> str | None:
    """The [search.bounds] entry that searches the quantity this field fixes, if any."""
    bounds = data.get("search", {}).get("bounds", {})
    parts = field_name.split(".")
    leaf = parts[-1]
    if leaf in GLOBAL_GENES and parts[0] in ("scene", "impact") and leaf in bounds:
        return f"search.bounds.{leaf}"
    if len(parts) == 3 and parts[0] == "vehicles":
        vehicle = bounds.get(parts[1], {})
        if isinstance(vehicle, dict) and leaf in vehicle:
            return f"search.bounds.{parts[1]}.{leaf}"
    return None


def _with_nominal(s: StudyScenario, inputs: tuple[StudyInput, ...], source: str) -> StudyScenario:
    """The scenario with each input's own value; every input checked against it: a field
    of the file (or one it may give), a number, not searched, its median accepted."""
    nominal: dict[str, float | None] = {}
    for item in inputs:
        key = f"inputs.{item.field}"
        parts = item.field.split(".")
        node: Any = s.data
        for i, part in enumerate(parts[:-1]):
            node = node.get(part) if isinstance(node, dict) else None
            if not isinstance(node, dict):
                raise InputError(
                    key,
                    f"is not a field of {s.label}: it has no [{'.'.join(parts[: i + 1])}]",
                    source,
                )
        leaf = parts[-1]
        if leaf in node:
            value = node[leaf]
            if not _number(value):
                raise InputError(
                    key,
                    f"is not a number in {s.label} (it is {shown(value)}): only numbers are "
                    "sampled",
                    source,
                )
            nominal[item.field] = float(value)
        elif item.distribution.relative:
            raise InputError(
                key,
                f"{s.label} does not give it: a relative distribution needs the scenario's "
                "own value",
                source,
            )
        else:
            nominal[item.field] = None
        searched = _searched_as(item.field, s.data)
        if searched is not None:
            raise InputError(
                key,
                f"is searched in {s.label} ({searched}): a quantity is searched or sampled, "
                "not both",
                source,
            )
        trial = item.distribution.centre
        if item.distribution.relative:
            trial *= nominal[item.field] or 0.0
        try:
            scenario_from_dict(set_field(s.data, item.field, trial), str(s.path))
        except InputError as exc:
            if exc.field == item.field:
                raise InputError(
                    key, f"is not a field of {s.label}: {exc.problem}", source
                ) from None
            raise InputError(
                key, f"{s.label} refuses its median {trial:g}: {exc}", source
            ) from None
    return StudyScenario(s.label, s.path, s.data, s.scenario, nominal)
