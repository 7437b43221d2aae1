"""Export of a reconstruction: result.json, logbook.csv/.json and hall_of_fame.json."""

from __future__ import annotations

import csv
import hashlib
import io
import platform
from dataclasses import replace
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from pymrecon import __version__
from pymrecon.algorithms.logbook import COUNT_COLUMNS, LOGBOOK_COLUMNS
from pymrecon.errors import InputError
from pymrecon.inference.evaluation import Evaluation
from pymrecon.inference.extra import ExtraModel
from pymrecon.inference.genes import physical_values
from pymrecon.inference.result import ReconstructionResult, Solution, scenario_with_solution
from pymrecon.inference.uncertainty import Uncertainty
from pymrecon.io import jsontext
from pymrecon.io.atomic import write_bytes_atomic, write_text_atomic
from pymrecon.io.export import forward_to_dict, residual_rows
from pymrecon.model.quantities import quantity_of, unit_of
from pymrecon.model.scenario import Scenario
from pymrecon.units import wrap_deg

#: Keys of result.json that change from run to run of the same seed (timings, machine).
EXECUTION_KEY = "execution"
#: The scenario file as the run read it, kept beside the results.
SCENARIO_COPY = "scenario.toml"
#: The posterior samples.
POSTERIOR_CSV = "posterior.csv"


def _versions() -> dict[str, str]:
    out = {"pymrecon": __version__, "python": platform.python_version()}
    for name in ("numpy", "pymunk", "deap"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "unknown"
    return out


def _difference(name: str, value: float, truth: float, perimeters: dict[str, float]) -> float:
    diff = value - truth
    wrap = quantity_of(name).wrap  # how the quantity comes round (model.quantities)
    if wrap == "turn":
        return wrap_deg(diff)
    if wrap == "outline":
        p = perimeters[name.partition(".")[0]]
        return (diff + 0.5 * p) % p - 0.5 * p
    return diff


def truth_error(result: ReconstructionResult) -> dict[str, Any] | None:
    """Recovered minus true value of every searched quantity whose truth the scenario holds
    ([pre_impact] and [impact]; an unknown stiffness has none)."""
    scenario = result.scenario
    if scenario.pre_impact is None:
        return None
    truth = physical_values(scenario.pre_impact, scenario.impact, scenario.pair)
    out: dict[str, Any] = {key: {} for key in scenario.names}
    for name in (n for n in result.space.names if n in truth):
        diff = round(
            _difference(name, result.best.values[name], truth[name], result.space.perimeters_m), 6
        )
        key, _, quantity = name.rpartition(".")
        if key:
            out[key][quantity] = diff
        else:
            out[quantity] = diff
    return {k: v for k, v in out.items() if v != {}}


def _fitness(solution: Solution) -> float | None:
    """The fitness (mm) as written: None when the impact is not physical (there is none)."""
    return round(solution.fitness_mm, 3) if solution.physical else None


def evaluation_to_dict(evaluation: Evaluation) -> dict[str, Any]:
    """An evaluation record as result.json holds it: the objective, the constraint
    violation and its reason, whether the time limit was reached, and the residuals by
    name (each in the unit its name ends with)."""
    return {
        "objective": evaluation.objective if evaluation.physical else None,
        "violation": evaluation.violation,
        "reason": evaluation.reason,
        "time_limit_reached": evaluation.time_limit_reached,
        "residuals": dict(zip(evaluation.residual_names, evaluation.residuals, strict=True)),
    }


def evidence_residuals(scenario: Scenario, evaluation: Evaluation) -> list[dict[str, Any]]:
    """Each residual of a physical evaluation with its uncertainty
    (:func:`pymrecon.io.export.residual_rows`); empty when it has none."""
    if not evaluation.physical or len(evaluation.sigmas) != len(evaluation.residuals):
        return []
    extra = ExtraModel.of(scenario)
    return residual_rows(
        evaluation.residual_names,
        evaluation.residuals,
        evaluation.sigmas,
        extra.terms if extra is not None else (),
    )


def solution_summary(solution: Solution, space_names: tuple[str, ...]) -> dict[str, Any]:
    """A hall-of-fame entry: fitness, whether it is physical, and its genes."""
    entry: dict[str, Any] = {
        "fitness_mm": _fitness(solution),
        "physical": solution.physical,
        "genes": {name: round(solution.values[name], 6) for name in space_names},
    }
    return entry


def result_to_dict(result: ReconstructionResult) -> dict[str, Any]:
    """Everything result.json holds."""
    best = result.best
    scenario = scenario_with_solution(result.scenario, best)
    solution = forward_to_dict(scenario, best.forward, stiffness=best.values)
    out: dict[str, Any] = {
        "pymrecon_version": __version__,
        "scenario": scenario.source or scenario.name,
        "physical": best.physical,
        "fitness_mm": _fitness(best),
        "rest_error_mm": {k: v.get("rest_error_mm") for k, v in solution["vehicles"].items()},
        "solution": solution,
        "genes": {
            g.name: {
                "value": round(best.values[g.name], 6),
                "low": g.low,
                "high": g.high,
                "unit": unit_of(g.name),
            }
            for g in result.space.genes
        },
        "fixed": {name: value for name, value in sorted(result.space.fixed.items())},
        "run": {
            "seed": result.settings.seed,
            "settings": {
                name: getattr(result.settings, name) for name in type(result.settings).names()
            },
            "generations": result.generations,
            "evaluations": result.evaluations,
            "feasibility_checks": result.feasibility_checks,
            "stop_reason": result.stop_reason,
            "versions": _versions(),
        },
        EXECUTION_KEY: {"wall_time_s": round(result.wall_time_s, 3), "workers": result.workers},
    }
    if result.scenario.crush is not None and "crush" in solution:
        out["fitness_terms_mm"] = {
            "rest_positions": solution.get("fitness_mm"),
            "crush_energy": round(
                result.scenario.crush_weight_mm_per_kj * abs(solution["crush"]["mismatch_kj"]), 3
            ),
        }
    out["evaluation"] = evaluation_to_dict(best.evaluation)
    out["evidence_residuals"] = evidence_residuals(result.scenario, best.evaluation)
    out["converged"] = result.converged
    out["genes_at_bounds"] = result.genes_at_bounds
    out["warnings"] = result.warnings()
    if result.uncertainty is not None:
        out["uncertainty"] = uncertainty_to_dict(result.uncertainty)
        out[EXECUTION_KEY]["posterior_wall_time_s"] = round(result.uncertainty.wall_time_s, 3)
    elif result.settings.posterior:
        out["uncertainty"] = None
    error = truth_error(result)
    if error is not None:
        out["truth_error"] = error
    return out


def _rounded(value: Any, digits: int = 6) -> Any:
    if isinstance(value, float):
        return round(value, digits)
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_rounded(v, digits) for v in value]
    return value


def uncertainty_to_dict(u: Uncertainty) -> dict[str, Any]:
    """result.json's ``uncertainty``: ``intervals`` ("A.speed_kmh": {"p05", "p50", "p95",
    "unit"}, for every gene and derived quantity; empty when the sampler did not converge),
    ``probabilities`` ("A.speed_kmh>50": 0.93), ``diagnostics``, ``identifiability``,
    ``warnings``, the ``noise`` the likelihood assumed, and ``converged``."""
    return {
        "converged": u.converged,
        "intervals": _rounded(u.intervals),
        "probabilities": _rounded(u.probabilities, 4),
        "diagnostics": _rounded(u.diagnostics),
        "identifiability": _rounded(u.identifiability),
        "warnings": list(u.warnings),
        "noise": _rounded(u.noise),
        "samples_file": POSTERIOR_CSV,
    }


def posterior_csv(u: Uncertainty) -> str:
    """The posterior samples, one a row, in physical units (angles wrapped to
    (-180, 180]), with the mode each belongs to."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([*u.names, "mode"])
    degrees = [i for i, n in enumerate(u.names) if n.endswith("_deg")]
    for row, mode in zip(u.samples, u.mode, strict=True):
        values = [round(float(v), 6) if v == v else "" for v in row]
        for i in degrees:
            if values[i] != "":
                values[i] = round(wrap_deg(float(values[i])), 6)
        writer.writerow([*values, int(mode)])
    return buf.getvalue()


def logbook_csv(logbook: tuple[dict[str, Any], ...]) -> str:
    """The logbook as CSV (an objective column of a row without one is left empty)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=LOGBOOK_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for entry in logbook:
        writer.writerow({k: entry[k] for k in LOGBOOK_COLUMNS})
    return buf.getvalue()


def read_logbook_csv(text: str) -> list[dict[str, float | int | str | None]]:
    """The rows of logbook.csv with their types: int counts, float objective values (None
    where empty), float seconds, str phase."""
    ints = {"gen", "nevals", *COUNT_COLUMNS}
    rows = []
    for row in csv.DictReader(io.StringIO(text)):
        typed: dict[str, float | int | str | None] = {}
        for k, v in row.items():
            if k == "phase":
                typed[k] = v
            elif k in ints:
                typed[k] = int(v)
            else:
                typed[k] = float(v) if v != "" else None
        rows.append(typed)
    return rows


def write_results(result: ReconstructionResult, directory: str | Path) -> list[Path]:
    """Write the result files, each atomically."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    data = result_to_dict(result)
    logbook = [{k: entry[k] for k in LOGBOOK_COLUMNS} for entry in result.logbook]
    hall = [
        {"rank": i + 1, **solution_summary(s, result.space.names)}
        for i, s in enumerate(result.hall_of_fame)
    ]
    files = {
        "result.json": "",  # with the scenario's hash, below
        "logbook.csv": logbook_csv(result.logbook),
        "logbook.json": jsontext.dumps(logbook, indent=2) + "\n",
        "hall_of_fame.json": jsontext.dumps(hall, indent=2) + "\n",
    }
    if result.uncertainty is not None:
        files[POSTERIOR_CSV] = posterior_csv(result.uncertainty)
    bad = jsontext.non_finite_path(data)
    if bad is not None:  # written as null, and said so: never a silent gap
        data["warnings"].append(f"{bad} is not a finite number: written as null")
    scenario_bytes = scenario_file_bytes(result.scenario)
    data["scenario_sha256"] = hashlib.sha256(scenario_bytes).hexdigest()
    files["result.json"] = jsontext.dumps(data, indent=2) + "\n"
    # the scenario first: result.json, which holds its hash, never stands beside another
    write_bytes_atomic(d / SCENARIO_COPY, scenario_bytes)  # what `pymrecon render DIR` reads
    paths = [d / SCENARIO_COPY]
    for name, text in files.items():
        write_text_atomic(d / name, text)
        paths.append(d / name)
    return paths


def scenario_file_bytes(scenario: Scenario) -> bytes:
    """The scenario as a file: its source file's bytes (comments and layout kept) where
    that file still holds this scenario, else the scenario written out anew."""
    from pymrecon.io.scenario_file import load_scenario

    source = scenario.source
    if source and Path(source).is_file():
        try:
            on_disk = load_scenario(source)
        except InputError:
            on_disk = None
        if on_disk is not None and replace(on_disk, source=None) == replace(scenario, source=None):
            return Path(source).read_bytes()
    from pymrecon.io.scenario_file import scenario_to_toml

    return scenario_to_toml(scenario).encode("utf-8")
