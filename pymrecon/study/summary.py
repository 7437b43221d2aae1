"""What a study's tasks add up to: DIR/results.csv (one row per task) and the summary.

Per scenario and speed (km/h) the summary sets the spread across the input draws (the
quantity each task reports: its posterior median where every task has one, else its best
fit) beside the posterior interval of one draw (the median over the tasks of each end),
the interval that pools every task's posterior samples (the speed with the inputs'
uncertainty as well as the evidence's) and, with two or more seeds per draw, the spread the
search itself adds at a fixed draw. With ``sensitivity = "sobol"`` it gives each input's
first-order and total Sobol indices with their 95 % confidence intervals (SALib's
bootstrap), computed on the unit draws (the indices of independent inputs are the same for
any monotone transform of each, so the distributions need not be SALib's own).

Everything here is plain data in, plain data out, and the same for the same tasks: the
columns ``time_s`` and ``worker`` are the only ones that change from run to run.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from pymrecon.inference.genes import GeneSpace
from pymrecon.study.plan import Plan

#: Columns that vary from run to run of the same study (timings, placement).
RUN_COLUMNS = ("time_s", "worker")
QUANTILES = ("p05", "p50", "p95")
#: Bootstrap resamples of SALib's confidence intervals.
SOBOL_RESAMPLES = 200
SOBOL_CONFIDENCE = 0.95
#: Fewer base draws than this and the indices are said to be rough.
SOBOL_FEW_DRAWS = 64


def speed_names(plan: Plan) -> list[str]:
    """Every searched speed of the study's scenarios, in order of first appearance."""
    out: list[str] = []
    for s in plan.study.scenarios:
        for name in GeneSpace.from_scenario(s.scenario).names:
            if name.endswith(".speed_kmh") and name not in out:
                out.append(name)
    return out


def columns(plan: Plan, speeds: Sequence[str]) -> list[str]:
    """The columns of results.csv."""
    out = ["task", "scenario", "draw", "repeat", "seed", *plan.fields, "status", "reason"]
    for name in speeds:
        out += [name, *(f"{name}_{q}" for q in QUANTILES)]
    out += [
        "fitness_mm",
        "converged",
        "posterior_converged",
        "generations",
        "evaluations",
        "stop_reason",
        "warnings",
        *RUN_COLUMNS,
    ]
    return out


def rows(
    plan: Plan, records: dict[int, dict[str, Any]], speeds: Sequence[str]
) -> list[dict[str, Any]]:
    """One row per finished task (done or failed), in the order of the tasks: typed values,
    None where there is none."""
    out = []
    for task in plan.tasks:
        record = records.get(task.index)
        if record is None:
            continue
        done = record["status"] == "done"
        row: dict[str, Any] = {
            "task": task.key,
            "scenario": plan.study.scenarios[task.scenario].label,
            "draw": task.row,
            "repeat": task.repeat,
            "seed": task.seed,
            **task.inputs,
            "status": record["status"],
            "reason": record.get("reason", ""),
        }
        for name in speeds:
            row[name] = record.get("speeds", {}).get(name)
            interval = record.get("intervals", {}).get(name, {})
            for q in QUANTILES:
                row[f"{name}_{q}"] = interval.get(q)
        row.update(
            {
                "fitness_mm": record.get("fitness_mm"),
                "converged": record.get("converged") if done else None,
                "posterior_converged": record.get("posterior"),
                "generations": record.get("generations"),
                "evaluations": record.get("evaluations"),
                "stop_reason": record.get("stop_reason", ""),
                "warnings": "; ".join(record.get("warnings", ())),
                "time_s": record.get("time_s"),
                "worker": record.get("worker", ""),
            }
        )
        out.append(row)
    return out


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def results_csv(header: Sequence[str], table: Sequence[dict[str, Any]]) -> str:
    """results.csv: the rows under ``header`` (floats as their shortest exact text)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in table:
        writer.writerow([_cell(row.get(c)) for c in header])
    return buf.getvalue()


def results_parquet(header: Sequence[str], table: Sequence[dict[str, Any]]) -> bytes | None:
    """results.parquet's bytes, or None when pyarrow is not installed."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    data = {c: [row.get(c) for row in table] for c in header}
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(data), sink)
    return bytes(sink.getvalue().to_pybytes())


def _stats(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    p05, p50, p95 = np.percentile(v, [5, 50, 95])
    return {
        "n": len(v),
        "mean": round(float(v.mean()), 6),
        "sd": round(float(v.std(ddof=1)) if len(v) > 1 else 0.0, 6),
        "min": round(float(v.min()), 6),
        "p05": round(float(p05), 6),
        "p50": round(float(p50), 6),
        "p95": round(float(p95), 6),
        "max": round(float(v.max()), 6),
    }


def sobol_indices(
    unit: np.ndarray, outputs: Sequence[float], names: Sequence[str], seed: int
) -> dict[str, dict[str, float | None]]:
    """First-order (S1) and total (ST) Sobol indices of ``outputs`` (one per row of a
    Saltelli design ``unit``, in SALib's order) with respect to each input, and the half
    widths of their 95 % confidence intervals (SALib's bootstrap, seeded)."""
    from SALib.analyze import sobol

    y = np.asarray(outputs, dtype=float)
    problem = {"num_vars": len(names), "names": list(names), "bounds": [[0.0, 1.0]] * len(names)}
    if len(y) != len(unit) or len(y) % (len(names) + 2):
        raise ValueError("the outputs do not match the Saltelli design")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        found = sobol.analyze(
            problem,
            y,
            calc_second_order=False,
            num_resamples=SOBOL_RESAMPLES,
            conf_level=SOBOL_CONFIDENCE,
            seed=seed,
        )

    def num(x: Any) -> float | None:
        x = float(x)
        return round(x, 6) if math.isfinite(x) else None

    return {
        name: {
            "S1": num(found["S1"][i]),
            "S1_conf": num(found["S1_conf"][i]),
            "ST": num(found["ST"][i]),
            "ST_conf": num(found["ST_conf"][i]),
        }
        for i, name in enumerate(names)
    }


def summarise(plan: Plan, records: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """The study's summary (see the module's docstring): plain, JSON-ready data."""
    study = plan.study
    statuses = [records.get(t.index, {}).get("status", "pending") for t in plan.tasks]
    lost = sum(1 for t in plan.tasks if records.get(t.index, {}).get("lost"))
    out: dict[str, Any] = {
        "study": study.name,
        "source": study.source,
        "tasks": len(plan.tasks),
        "done": statuses.count("done"),
        "failed": statuses.count("failed"),
        "lost": lost,
        "pending": statuses.count("pending"),
        "inputs": {i.field: i.distribution.describe() for i in study.inputs},
        "plan": study.plan,
        "draws": study.draws,
        "rows": study.rows,
        "sensitivity": study.sensitivity,
        "scenarios": {},
    }
    speeds = speed_names(plan)
    for si, s in enumerate(study.scenarios):
        tasks = [t for t in plan.tasks if t.scenario == si]
        done = [(t, records[t.index]) for t in tasks if statuses[t.index] == "done"]
        entry: dict[str, Any] = {
            "tasks": len(tasks),
            "done": len(done),
            "failed": sum(1 for t in tasks if statuses[t.index] == "failed"),
            "speeds": {},
        }
        for name in speeds:
            have = [(t, r) for t, r in done if name in r.get("speeds", {})]
            if not have:
                continue
            entry["speeds"][name] = _speed_summary(plan, name, tasks, have, statuses)
        out["scenarios"][s.label] = entry
    return out


def _speed_summary(
    plan: Plan,
    name: str,
    tasks: Sequence[Any],
    have: Sequence[tuple[Any, dict[str, Any]]],
    statuses: Sequence[str],
) -> dict[str, Any]:
    study = plan.study
    posterior = all(name in r.get("intervals", {}) for _, r in have)
    values = [r["intervals"][name]["p50"] if posterior else r["speeds"][name] for _, r in have]
    out: dict[str, Any] = {
        "unit": "km/h",
        "output": "posterior median" if posterior else "best fit",
        "across_draws": _stats(values),
        "values": [round(float(v), 6) for v in values],
    }
    with_interval = [r["intervals"][name] for _, r in have if name in r.get("intervals", {})]
    out["posterior"] = (
        {
            "tasks": len(with_interval),
            **{q: round(float(np.median([iv[q] for iv in with_interval])), 6) for q in QUANTILES},
            "width_median": round(
                float(np.median([iv["p95"] - iv["p05"] for iv in with_interval])), 6
            ),
        }
        if with_interval
        else None
    )
    pooled = [r.get("samples", {}).get(name) for _, r in have]
    out["combined"] = None
    if posterior and all(pooled):
        p05, p50, p95 = np.percentile(np.concatenate([np.asarray(p) for p in pooled]), [5, 50, 95])
        out["combined"] = {
            "p05": round(float(p05), 6),
            "p50": round(float(p50), 6),
            "p95": round(float(p95), 6),
        }
    by_row: dict[int, list[float]] = {}
    for (t, _), v in zip(have, values, strict=True):
        by_row.setdefault(t.row, []).append(float(v))
    spreads = [np.var(v, ddof=1) for v in by_row.values() if len(v) > 1]
    out["search_sd"] = round(float(math.sqrt(np.mean(spreads))), 6) if spreads else None
    out["sobol"] = None
    out["sobol_note"] = ""
    if study.sensitivity == "sobol":
        missing = sum(1 for t in tasks if statuses[t.index] != "done")
        if missing:
            out["sobol_note"] = (
                f"not computed: {missing} of {len(tasks)} tasks failed or have not run (a "
                "Saltelli design needs every one)"
            )
        elif len(have) != len(tasks):
            out["sobol_note"] = "not computed: a task has no such speed"
        else:
            rows = [float(np.mean(by_row[row])) for row in range(len(plan.unit))]
            if np.var(rows) == 0.0:
                out["sobol_note"] = "not computed: the speed is the same at every draw"
            else:
                out["sobol"] = sobol_indices(plan.unit, rows, plan.fields, study.seed)
                if study.draws < SOBOL_FEW_DRAWS:
                    out["sobol_note"] = (
                        f"from only {study.draws} base draws: rough, and so are their "
                        f"confidence intervals (take {SOBOL_FEW_DRAWS} or more)"
                    )
    return out


def format_summary(summary: dict[str, Any]) -> str:
    """The summary in words and a table, speeds to 0.1 km/h, indices to 0.01."""
    lines = [
        f"Study {summary['study']}: {summary['tasks']} tasks, {summary['done']} done, "
        f"{summary['failed']} failed"
        + (f" ({summary['lost']} lost with their workers)" if summary["lost"] else "")
        + (f", {summary['pending']} not run" if summary["pending"] else "")
    ]
    if summary["inputs"]:
        lines.append(
            f"Inputs ({summary['plan']} plan, {summary['draws']} draws, {summary['rows']} rows): "
            + "; ".join(f"{k} {v}" for k, v in summary["inputs"].items())
        )

    def iv(d: dict[str, float] | None) -> str:
        return f"{d['p50']:.1f} [{d['p05']:.1f}, {d['p95']:.1f}]" if d else "-"

    for label, entry in summary["scenarios"].items():
        lines.append(f"{label}: {entry['done']} of {entry['tasks']} tasks done")
        for name, sp in entry["speeds"].items():
            across = sp["across_draws"]
            text = (
                f"  {name} ({sp['output']}) across the draws: {iv(across)} km/h, sd "
                f"{across['sd']:.2f}; posterior at one draw: {iv(sp['posterior'])}; with the "
                f"inputs' uncertainty: {iv(sp['combined'])}"
            )
            if sp["search_sd"] is not None:
                text += f"; the search's own sd at one draw {sp['search_sd']:.2f}"
            lines.append(text)
            if sp["sobol"]:
                lines.append(
                    f"    {'Sobol index (95 % conf.)':<28} {'first order':>14} {'total':>14}"
                )
                for field, s in sp["sobol"].items():

                    def pm(v: float | None, c: float | None) -> str:
                        return "-" if v is None else f"{v:.2f} +- {c if c is not None else 0:.2f}"

                    lines.append(
                        f"    {field:<28} {pm(s['S1'], s['S1_conf']):>14} "
                        f"{pm(s['ST'], s['ST_conf']):>14}"
                    )
            if sp["sobol_note"]:
                lines.append(f"    Sobol indices {sp['sobol_note']}")
    return "\n".join(lines)
