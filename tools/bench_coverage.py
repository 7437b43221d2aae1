"""Coverage of the posterior's 90 % intervals over varied synthetic cases with a known truth.

    python tools/bench_coverage.py [--cases 40] [--seed 1] [--sigma 0.05] [--workers 2]
        [--quick] [--population N] [--generations N] [--posterior-evaluations N]
        [--set NAME=V ...] [--kinds "T-bone,rear-end"] [--out runs/coverage/NAME.json]

Draws the cases of tools/coverage_cases.py (the kinds cycled, the evidence the truth's rest
positions with Gaussian noise of --sigma m on each coordinate), reconstructs each with the
posterior, and counts how often the true speed of each vehicle lies within the posterior's
90 % interval (p05 to p95). A run whose posterior did not converge (or was skipped, or
failed) gives no interval: it counts as not covered and is listed apart. Prints, by case
kind: runs, coverage of the true speeds (both vehicles), the median interval width of each
speed (km/h and % of the truth) and the median run time; then the overall coverage (the goal
is 80 to 97 %) with its binomial standard error. The table and every run's record go to
--out (JSON, and the table as markdown beside it; default runs/coverage/, which git
ignores).

--quick runs a smaller search and posterior (population 40, 10 generations, 1000
refinement evaluations, at most 20000 posterior evaluations, an effective sample size of
300) to try the bench out, in about a minute a case on 2 cores; many of its posteriors stop
on the budget before they converge (the sampler says how many evaluations it would need),
so its coverage is not the one to quote.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
from coverage_cases import KINDS, Case, describe, make_cases  # tools/, this script's folder

import pymrecon

ROOT = Path(__file__).resolve().parent.parent
#: The quantities whose coverage is counted, and the interval's quantiles.
SPEEDS = ("A.speed_kmh", "B.speed_kmh")
LOW, HIGH = "p05", "p95"
GOAL = (0.80, 0.97)
QUICK = {
    "population": 40,
    "generations": 10,
    "refine_evaluations": 1000,
    "posterior_evaluations": 20000,
    "posterior_ess": 300,
}
#: Errors of the bench itself (the API it calls differs): stop, do not count them as runs.
API_ERRORS = (TypeError, AttributeError, ImportError, NameError)


def reconstruct_case(case: Case, settings: dict[str, Any], workers: int) -> dict[str, Any]:
    """Reconstruct one case with the posterior; its speed intervals and diagnostics.

    The one place that calls pymrecon's reconstruction API. Returns ``converged`` (the
    posterior converged and gave an interval for every speed), ``intervals`` (name to
    {"p05", "p50", "p95", "unit"}), ``diagnostics``, ``warnings``, ``fitness_mm`` and
    ``skipped`` (no posterior at all)."""
    from pymrecon.reconstruction import reconstruct, settings_from_scenario

    chosen = settings_from_scenario(case.scenario, posterior=True, **settings)
    result = reconstruct(case.scenario, chosen, workers=workers)
    u = result.uncertainty  # None when the posterior was skipped
    out: dict[str, Any] = {
        "fitness_mm": float(result.best.fitness_mm),
        "evaluations": int(result.evaluations),
        "skipped": u is None,
        "converged": False,
        "intervals": {},
        "diagnostics": {},
        "warnings": [],
    }
    if u is None:
        return out
    out["diagnostics"] = dict(u.diagnostics or {})
    out["warnings"] = list(u.warnings)
    if u.converged:
        out["intervals"] = {name: dict(u.intervals[name]) for name in SPEEDS if name in u.intervals}
        out["converged"] = all(name in out["intervals"] for name in SPEEDS)
        if not out["converged"]:
            missing = [n for n in SPEEDS if n not in u.intervals]
            out["warnings"].append(f"converged, but no interval of {', '.join(missing)}")
    return out


def plain(value: Any) -> Any:
    """JSON-ready: numpy numbers and arrays to Python ones, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run_case(case: Case, settings: dict[str, Any], workers: int) -> dict[str, Any]:
    """One case's record: the truth, the reconstruction's intervals, coverage and cost."""
    record: dict[str, Any] = {
        "index": case.index,
        "kind": case.kind,
        "variant": case.info.get("variant", ""),
        "truth": {name: case.truth[name] for name in SPEEDS},
        "truth_genes": dict(case.truth),
        "bounds": {
            name: [case.scenario.search.bounds[name].low, case.scenario.search.bounds[name].high]
            for name in SPEEDS
        },
        "search_seed": settings.get("seed"),
    }
    start = time.perf_counter()
    try:
        out = reconstruct_case(case, settings, workers)
    except KeyboardInterrupt:
        raise
    except API_ERRORS:
        raise
    except Exception as exc:  # a run that fails is recorded, not fatal
        out = {"converged": False, "skipped": False, "intervals": {}, "diagnostics": {},
               "warnings": [], "error": f"{type(exc).__name__}: {exc}",
               "traceback": traceback.format_exc(limit=3)}  # fmt: skip
    record["wall_s"] = time.perf_counter() - start
    record.update(out)
    record["covered"] = {}
    record["width_kmh"] = {}
    for name in SPEEDS:
        interval = record["intervals"].get(name) if record["converged"] else None
        truth = case.truth[name]
        record["covered"][name] = bool(
            interval is not None and interval[LOW] <= truth <= interval[HIGH]
        )
        if interval is not None:
            record["width_kmh"][name] = float(interval[HIGH] - interval[LOW])
            record.setdefault("median_error_kmh", {})[name] = float(interval["p50"] - truth)
    return plain(record)


def why_not(record: dict[str, Any]) -> str:
    """Why a run has no intervals: its error, or the posterior's first warning."""
    if record.get("error"):
        return str(record["error"])
    if record.get("skipped"):
        return "posterior skipped"
    warnings = record.get("warnings") or []
    return str(warnings[0]) if warnings else "posterior did not converge"


def _median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per kind and overall: runs, converged runs, coverage of the true speeds (not
    converged: not covered), median widths (km/h, % of the truth) and run time."""

    def group(rows: list[dict[str, Any]]) -> dict[str, Any]:
        covered = [r["covered"][n] for r in rows for n in SPEEDS]
        n = len(covered)
        p = sum(covered) / n if n else None
        out: dict[str, Any] = {
            "runs": len(rows),
            "converged": sum(r["converged"] for r in rows),
            "speeds": n,
            "covered": sum(covered),
            "coverage": p,
            "coverage_se": math.sqrt(p * (1 - p) / n) if n else None,
            "median_wall_s": _median([r["wall_s"] for r in rows]),
        }
        for name in SPEEDS:
            key = name.partition(".")[0]
            widths = [r["width_kmh"][name] for r in rows if name in r["width_kmh"]]
            relative = [
                100.0 * r["width_kmh"][name] / r["truth"][name]
                for r in rows
                if name in r["width_kmh"] and r["truth"][name] > 0
            ]
            out[f"coverage_{key}"] = (
                sum(r["covered"][name] for r in rows) / len(rows) if rows else None
            )
            out[f"median_width_{key}_kmh"] = _median(widths)
            out[f"median_width_{key}_pct"] = _median(relative)
        return out

    kinds = [k for k in KINDS if any(r["kind"] == k for r in records)]
    overall = group(records)
    converged = [r for r in records if r["converged"]]
    overall["coverage_of_converged"] = group(converged)["coverage"] if converged else None
    p = overall["coverage"]
    overall["goal"] = list(GOAL)
    overall["within_goal"] = p is not None and GOAL[0] <= p <= GOAL[1]
    return {
        "by_kind": {k: group([r for r in records if r["kind"] == k]) for k in kinds},
        "overall": overall,
        "not_converged": [
            {
                "index": r["index"],
                "kind": r["kind"],
                "why": why_not(r),
                "warnings": r.get("warnings", []),
            }
            for r in records
            if not r["converged"]
        ],
    }


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.0f} %"


def table(summary: dict[str, Any]) -> str:
    """The summary as a markdown table, the overall coverage and the runs that did not
    converge."""
    head = (
        "| kind | runs | converged | coverage | A width km/h | A width % | B width km/h "
        "| B width % | median time s |"
    )
    lines = [head, "|" + "---|" * 9]
    rows = [*summary["by_kind"].items(), ("all", summary["overall"])]
    for kind, g in rows:
        name = f"**{kind}**" if kind == "all" else kind
        lines.append(
            f"| {name} | {g['runs']} | {g['converged']} | "
            f"{_pct(g['coverage'])} ({g['covered']}/{g['speeds']})"
            f" | {_fmt(g['median_width_A_kmh'], '.1f')} | {_fmt(g['median_width_A_pct'], '.0f')}"
            f" | {_fmt(g['median_width_B_kmh'], '.1f')} | {_fmt(g['median_width_B_pct'], '.0f')}"
            f" | {_fmt(g['median_wall_s'], '.1f')} |"
        )
    o = summary["overall"]
    lines.append("")
    if o["coverage"] is not None:
        verdict = "within" if o["within_goal"] else "OUTSIDE"
        lines.append(
            f"Overall coverage of the true speeds by the 90 % intervals: "
            f"{100 * o['coverage']:.1f} % +- {100 * o['coverage_se']:.1f} % (binomial standard "
            f"error over {o['speeds']} speeds of {o['runs']} runs; the two speeds of a run are "
            f"not independent), {verdict} the goal of {100 * GOAL[0]:.0f} to "
            f"{100 * GOAL[1]:.0f} %. A: {100 * o['coverage_A']:.0f} %, "
            f"B: {100 * o['coverage_B']:.0f} %."
        )
        if o["coverage_of_converged"] is not None:
            lines.append(
                f"Of the {o['converged']} converged runs alone: "
                f"{100 * o['coverage_of_converged']:.1f} %."
            )
    missing = summary["not_converged"]
    lines.append("")
    lines.append(f"Runs without intervals (counted as not covered): {len(missing)}")
    for m in missing:
        lines.append(f"- case {m['index']} ({m['kind']}): {m['why']}")
    return "\n".join(lines)


def override(text: str) -> tuple[str, Any]:
    """NAME=V of --set: an int, float or bool by the look of V."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    if value.lower() in ("true", "false", "yes", "no"):
        return name, value.lower() in ("true", "yes")
    for kind in (int, float):
        try:
            return name, kind(value)
        except ValueError:
            pass
    return name, value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1, help="seed of the cases")
    parser.add_argument("--sigma", type=float, default=0.05, help="evidence noise, m")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--quick", action="store_true", help="a small search and posterior")
    parser.add_argument("--population", type=int)
    parser.add_argument("--generations", type=int)
    parser.add_argument("--posterior-evaluations", type=int)
    parser.add_argument("--set", action="append", default=[], type=override, metavar="NAME=V")
    parser.add_argument("--kinds", help="only these kinds, comma-separated")
    parser.add_argument("--out", type=Path, help="JSON file (the markdown table beside it)")
    parser.add_argument(
        "--only", metavar="FIRST-LAST", help="only the cases of these indices (a share of a run)"
    )
    parser.add_argument(
        "--merge",
        nargs="+",
        type=Path,
        metavar="JSONL",
        help="no run: the table of the records these runs wrote (their .jsonl files)",
    )
    args = parser.parse_args(argv)
    if args.merge:
        records = [
            json.loads(line) for path in args.merge for line in path.read_text().splitlines()
        ]
        records.sort(key=lambda r: r["index"])
        print(f"{len(records)} runs from {', '.join(map(str, args.merge))}")
        print(table(summarise(records)))
        return 0

    settings: dict[str, Any] = dict(QUICK) if args.quick else {}
    for name in ("population", "generations", "posterior_evaluations"):
        if getattr(args, name) is not None:
            settings[name] = getattr(args, name)
    settings.update(dict(args.set))
    kinds = None
    if args.kinds:
        kinds = [k.strip() for k in args.kinds.split(",")]
        unknown = [k for k in kinds if k not in KINDS]
        if unknown:
            parser.error(f"unknown kinds {unknown}; the kinds: {', '.join(KINDS)}")
    name = f"seed{args.seed}-n{args.cases}{'-quick' if args.quick else ''}.json"
    out = args.out or ROOT / "runs" / "coverage" / name
    if out.suffix == ".md":
        out = out.with_suffix(".json")

    start = time.perf_counter()
    cases = make_cases(args.cases, args.seed, args.sigma)
    drawn_s = time.perf_counter() - start
    if kinds is not None:
        cases = [c for c in cases if c.kind in kinds]
    if args.only:
        first, _, last = args.only.partition("-")
        cases = [c for c in cases if int(first) <= c.index <= int(last or first)]
    kept = f"{len(cases)} of {args.cases}" if kinds is not None else f"{len(cases)}"
    print(f"{kept} cases drawn in {drawn_s:.1f} s (seed {args.seed}, sigma {args.sigma} m)")
    print(f"settings: {settings or 'the defaults'}, posterior on, {args.workers} workers")
    records = []
    for case in cases:
        print(describe(case), flush=True)
        # each case its own search seed, so a rerun of one case gives the same result
        record = run_case(case, {"seed": 1000 * args.seed + case.index, **settings}, args.workers)
        records.append(record)
        out.parent.mkdir(parents=True, exist_ok=True)
        with out.with_suffix(".jsonl").open("a", encoding="utf-8") as f:  # kept as it goes
            f.write(json.dumps(record) + "\n")
        cells = []
        for name in SPEEDS:
            i = record["intervals"].get(name)
            mark = "in " if record["covered"][name] else "OUT"
            cells.append(f"{name[0]} {mark} [{i[LOW]:.1f}, {i[HIGH]:.1f}]" if i else f"{name[0]} -")
        status = "converged" if record["converged"] else why_not(record)[:100]
        print(f"    {'  '.join(cells)}  {status}  {record['wall_s']:.1f} s", flush=True)

    summary = summarise(records)
    text = table(summary)
    print()
    print(text)
    report = {
        "what": "coverage of the posterior 90 % intervals of the true speeds",
        "cases": args.cases,
        "case_seed": args.seed,
        "sigma_m": args.sigma,
        "kinds": kinds or list(KINDS),
        "settings": settings,
        "workers": args.workers,
        "quick": args.quick,
        "versions": {
            "pymrecon": pymrecon.__version__,
            "python": sys.version.split()[0],
            "platform": platform.platform(),
        },
        "wall_s": time.perf_counter() - start,
        "summary": summary,
        "runs": records,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(plain(report), indent=2) + "\n")
    markdown = out.with_suffix(".md")
    markdown.write_text(
        f"# Posterior coverage: {len(records)} cases, seed {args.seed}, sigma {args.sigma} m\n\n"
        f"Settings: {settings or 'the defaults'}, posterior on.\n\n{text}\n"
    )
    print(f"\nwrote {out} and {markdown}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
