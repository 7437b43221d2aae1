"""What evidence beyond the rest positions buys: the posterior's 90 % speed intervals of
synthetic cases reconstructed from the rest positions alone, then with one more item.

    python tools/bench_evidence.py [--quick] [--only KIND] [--jsonl FILE] [--seed 1]
        [--sets a,b,c,d] [--index KIND=I ...] [--workers 2] [--scan N] [--merge JSONL ...]

Four synthetic configurations of tools/coverage_cases.py (a T-bone, a parking-lot impact,
an SUV against a city car, an offset head-on) whose rest positions alone leave at least
one speed loose, each reconstructed with the posterior (pymrecon.reconstruction.reconstruct,
the sampler's settings of tools/bench_coverage.py: 24 walkers, an effective sample size of
400) from four evidence sets:

- (a) the rest positions alone (the case's own: the truth's simulated rest markers with
  Gaussian noise of 0.05 m on each coordinate, as coverage_cases.py draws them);
- (b) (a) + the point of impact: the true collision place moved by N(0, sigma) in each
  coordinate;
- (c) (a) + A's EDR pre-impact speed: the true speed plus N(0, sigma) (the speed alone,
  no delta-V);
- (d) (a) + one tyre mark: the whole post-impact path of A's front-left wheel (the truth
  simulated at 500 frames a second, pymrecon.inference.synthetic), shifted rigidly by
  N(0, sigma) in each coordinate.

Each sigma is its kind's default (pymrecon.model.evidence; the run prints them), and the
noise is drawn with that same sigma, so the stated uncertainty is honest. Every draw is
seeded by (--seed, case index), and every set of a case is searched with the same seed
(1000 x seed + index): a run is deterministic, only the evidence differs between the rows
of a configuration, and one configuration (--only) gives the numbers of the full table.

It prints a markdown table: configuration, evidence set, each vehicle's 90 % interval
(km/h), its width (km/h and % of the truth), the width's change from (a) and whether it
holds the truth, the wall time; then, for each configuration, whether every interval with
more evidence is narrower than with the rest positions alone and still holds the truth,
and which are narrower by more than twice the sampling error of the change (a width is
known to about 0.91 / sqrt(effective sample size) of itself, as for a normal posterior:
some 4 % at the bench's settings, so a change of 10 % is not yet clear; the table marks
such changes ~). An interval marked * comes from a posterior that did not converge (its
samples' 5 to 95 % points: no interval pymrecon would report). ``--merge FILE`` prints
the table of the records of earlier runs.
The progress goes to stderr; --jsonl appends each run's record (intervals, widths,
posterior diagnostics, warnings, the noise drawn) as soon as it is done, so a long run
loses no work.

How the configurations were chosen (:data:`DEFAULT_INDICES`, for --seed 1): a loose
interval needs a rest-only posterior, so ``--scan N`` (the rest-only runs of the first N
cases of each kind with the bench's settings) went through the cases of each kind of seed
1 in order, and the first whose rest-only posterior converged and gave an interval of A's
or B's speed wider than 10 % of its truth was taken. The scan found (90 % width / truth,
A and B): T-bone case 0, 27 % and 8 %; parking-lot case 6 (a rear-end), 25 % and 112 %
(B's whole bounds); SUV vs city car case 5 (the SUV strikes), 28 % and 16 %; offset
head-on: cases 2 and 10 are loose (36 to 68 %) but their rest-only posteriors did not
converge within the budget (120000 evaluations: autocorrelation times of 300 steps and
more), so case 18, 53 % and 10 %. With another --seed the first case of each kind is taken
(or --index KIND=I); the table says whether its rest-only intervals are loose.

--quick (a smaller search and posterior) is a smoke run of the path, not the numbers to
quote (most of its posteriors stop on the budget). A full run (16 reconstructions) takes
about 15 to 25 min on 2 cores, the tyre-mark runs the longest (the marks are tracked in
every simulation).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import traceback
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from bench_coverage import plain  # tools/, this script's folder
from coverage_cases import KINDS, Case, describe, make_case

from pymrecon.forward import simulate
from pymrecon.inference.synthetic import extra_evidence_of, parse_items
from pymrecon.model.evidence import (
    EDR,
    EDR_SPEED_SIGMA_KMH,
    MARK_SIGMA_M,
    WHEELS,
    ExtraEvidence,
    ImpactPoint,
    TyreMark,
    VehicleEvidence,
)
from pymrecon.model.scenario import FRAME_RATE_RANGE_HZ

#: The configurations: kind to its case index for --seed 1 (chosen by --scan, see above).
CONFIGURATIONS = ("T-bone", "parking-lot", "SUV vs city car", "offset head-on")
DEFAULT_SEED = 1
DEFAULT_INDICES = {"T-bone": 0, "parking-lot": 6, "SUV vs city car": 5, "offset head-on": 18}
#: The rest-only noise of the cases (m, each coordinate), as coverage_cases draws it.
REST_SIGMA_M = 0.05
#: "Loose": a rest-only 90 % interval wider than this fraction of the true speed.
LOOSE = 0.10
SPEEDS = ("A.speed_kmh", "B.speed_kmh")
#: The sampling error of a 90 % interval's width, times sqrt(effective sample size), as a
#: fraction of the width (a normal posterior: sqrt(2) x 2.11 / 3.29).
WIDTH_NOISE = 0.91
SETS = {
    "a": "rest positions alone",
    "b": "+ point of impact",
    "c": "+ A's EDR speed",
    "d": "+ the longest tyre mark",
}
#: The search and posterior of a full run (the sampler as in tools/bench_coverage.py).
SETTINGS: dict[str, Any] = {
    "population": 60,
    "generations": 12,
    "refine_evaluations": 1200,
    "posterior_walkers": 24,
    "posterior_ess": 400,
    "posterior_evaluations": 120_000,
}
QUICK: dict[str, Any] = {
    "population": 30,
    "generations": 6,
    "refine_evaluations": 400,
    "posterior_walkers": 24,
    "posterior_ess": 60,
    "posterior_evaluations": 8000,
}
#: Errors of the bench itself (the API it calls differs): stop, do not record them.
API_ERRORS = (TypeError, AttributeError, ImportError, NameError)
#: The uncertainty of the point of impact in set (b), stated and drawn (m, each
#: coordinate): a gouge or a scrape, not the looser default of a debris field (0.5 m, as
#: wide as the collision place's search bounds here, 1 m).
IMPACT_SIGMA_M = 0.2


def bench_case(index: int, seed: int) -> Case:
    """Case ``index`` of coverage_cases (seed ``seed``) with the bench's rest noise."""
    return make_case(index, seed, REST_SIGMA_M)


def first_of_kind(kind: str) -> int:
    """The index of the first case of ``kind`` (coverage_cases cycles the kinds)."""
    return KINDS.index(kind)


def exact_evidence(case: Case) -> ExtraEvidence:
    """The truth's point of impact, A's EDR and the longest tyre mark (of the eight
    wheels, the path from impact to rest that is longest: the mark an analyst would find
    and survey), exact (pymrecon.inference.synthetic), the truth simulated finely as
    ``pymrecon simulate --with`` does; the mark under its vehicle's name."""
    scenario = case.scenario
    fine = replace(
        scenario.simulation,
        frame_rate_hz=min(FRAME_RATE_RANGE_HZ[1], 1.0 / scenario.simulation.dt_s),
    )
    truth = simulate(replace(scenario, simulation=fine))
    marks = ",".join(f"{k}.mark={w}" for k in scenario.pair for w in WHEELS)
    every = extra_evidence_of(scenario, truth, parse_items(f"impact_point,A.edr,{marks}", scenario))
    key, mark = max(
        ((k, m) for k in scenario.pair for m in every.vehicles[k].tyre_marks),
        key=lambda km: km[1].length_m,
    )
    vehicles = {"A": VehicleEvidence(edr=every.vehicles["A"].edr)}
    vehicles[key] = replace(vehicles.get(key, VehicleEvidence()), tyre_marks=(mark,))
    return ExtraEvidence(every.impact_point, vehicles)


def noisy_sets(case: Case, seed: int) -> tuple[dict[str, ExtraEvidence | None], dict[str, Any]]:
    """The extra evidence of each set (None for the rest alone) and the noise drawn: the
    impact point by N(0, IMPACT_SIGMA_M (stated)) a coordinate, the EDR speed by
    N(0, EDR_SPEED_SIGMA_KMH), the mark rigidly by N(0, MARK_SIGMA_M) a coordinate. The
    draws depend on (seed, case index) alone, in a fixed order."""
    exact = exact_evidence(case)
    rng = np.random.default_rng([seed, case.index, 2])
    d_impact = rng.normal(0.0, IMPACT_SIGMA_M, 2)
    d_speed = float(rng.normal(0.0, EDR_SPEED_SIGMA_KMH))
    d_mark = rng.normal(0.0, MARK_SIGMA_M, 2)
    assert exact.impact_point is not None and exact.impact_point.position_m is not None
    a = exact.vehicles["A"]
    assert a.edr is not None and a.edr.speed_kmh is not None
    (mark_key,) = [k for k, v in exact.vehicles.items() if v.tyre_marks]
    x, y = exact.impact_point.position_m
    impact = ImpactPoint(
        position_m=(x + float(d_impact[0]), y + float(d_impact[1])), sigma_m=IMPACT_SIGMA_M
    )
    edr = EDR(speed_kmh=round(max(a.edr.speed_kmh + d_speed, 0.0), 2))
    mark = exact.vehicles[mark_key].tyre_marks[0]
    points = tuple((px + float(d_mark[0]), py + float(d_mark[1])) for px, py in mark.points_m)
    shifted = TyreMark(mark.wheel, points)
    sets: dict[str, ExtraEvidence | None] = {
        "a": None,
        "b": ExtraEvidence(impact_point=impact),
        "c": ExtraEvidence(vehicles={"A": VehicleEvidence(edr=edr)}),
        "d": ExtraEvidence(vehicles={mark_key: VehicleEvidence(tyre_marks=(shifted,))}),
    }
    noise = {
        "impact_point_m": [float(v) for v in d_impact],
        "edr_speed_kmh": d_speed,
        "mark_shift_m": [float(v) for v in d_mark],
        "mark": f"{mark_key}'s {mark.wheel}",
        "mark_points": len(points),
        "mark_length_m": shifted.length_m,
        "measured": {
            "impact_point_m": list(impact.position_m),  # type: ignore[arg-type]
            "edr_speed_kmh": edr.speed_kmh,
        },
    }
    return sets, noise


def reconstruct_set(
    case: Case, extra: ExtraEvidence | None, settings: dict[str, Any], workers: int
) -> dict[str, Any]:
    """One reconstruction with the posterior: its speed intervals and diagnostics. An
    unconverged posterior gives no interval; its samples' 5 / 50 / 95 % points are kept
    as ``quantiles`` (marked, not quoted as intervals)."""
    from pymrecon.reconstruction import reconstruct, settings_from_scenario

    scenario = replace(case.scenario, extra_evidence=extra)
    chosen = settings_from_scenario(scenario, posterior=True, **settings)
    result = reconstruct(scenario, chosen, workers=workers)
    u = result.uncertainty
    out: dict[str, Any] = {
        "fitness_mm": float(result.best.fitness_mm),
        "evaluations": int(result.evaluations),
        "skipped": u is None,
        "converged": False,
        "intervals": {},
        "quantiles": {},
        "warnings": [],
        "posterior": {},
    }
    if u is None:
        return out
    d = dict(u.diagnostics or {})
    out["posterior"] = {
        k: d.get(k)
        for k in ("stop_reason", "evaluations", "steps", "walkers", "acceptance", "fit_p_value")
    }
    out["posterior"]["ess"] = {n: (d.get("ess") or {}).get(n) for n in SPEEDS}
    out["warnings"] = list(u.warnings)
    out["converged"] = bool(u.converged) and all(n in u.intervals for n in SPEEDS)
    for name in SPEEDS:
        if u.converged and name in u.intervals:
            i = u.intervals[name]
            out["intervals"][name] = {k: float(i[k]) for k in ("p05", "p50", "p95")}
        if name in u.names and len(u.samples):
            q = np.percentile(u.column(name), [5.0, 50.0, 95.0])
            out["quantiles"][name] = dict(zip(("p05", "p50", "p95"), map(float, q), strict=True))
    return out


def run(
    case: Case, key: str, extra: ExtraEvidence | None, settings: dict[str, Any], workers: int
) -> dict[str, Any]:
    """One (configuration, evidence set)'s record."""
    record: dict[str, Any] = {
        "kind": case.kind,
        "index": case.index,
        "case_seed": case.seed,
        "set": key,
        "evidence": SETS[key],
        "truth": {n: case.truth[n] for n in SPEEDS},
        "bounds": {
            n: [case.scenario.search.bounds[n].low, case.scenario.search.bounds[n].high]  # type: ignore[union-attr]
            for n in SPEEDS
        },
        "settings": settings,
    }
    start = time.perf_counter()
    try:
        out = reconstruct_set(case, extra, settings, workers)
    except KeyboardInterrupt:
        raise
    except API_ERRORS:
        raise
    except Exception as exc:  # a run that fails is recorded, not fatal
        out = {"converged": False, "intervals": {}, "quantiles": {}, "warnings": [],
               "error": f"{type(exc).__name__}: {exc}",
               "traceback": traceback.format_exc(limit=3)}  # fmt: skip
    record["wall_s"] = time.perf_counter() - start
    record.update(out)
    record["width_kmh"], record["covered"] = {}, {}
    for name in SPEEDS:
        i = record["intervals"].get(name) or record["quantiles"].get(name)
        if i is not None:
            record["width_kmh"][name] = i["p95"] - i["p05"]
            record["covered"][name] = bool(i["p05"] <= case.truth[name] <= i["p95"])
    return plain(record)


# -- the table ---------------------------------------------------------------------------


def _interval(record: dict[str, Any], name: str) -> tuple[dict[str, float] | None, bool]:
    """A speed's interval, or an unconverged posterior's quantiles (True: those)."""
    i = record["intervals"].get(name)
    if i is not None:
        return i, False
    return record.get("quantiles", {}).get(name), True


def width_noise(record: dict[str, Any], name: str) -> float | None:
    """The sampling error of a 90 % interval's width as a fraction of it, from the
    speed's effective sample size N: 0.91 / sqrt(N), as for a normal posterior (each end,
    a 5 % quantile, is known to 2.11 sigma / sqrt(N); the width is 3.29 sigma)."""
    ess = (record.get("posterior") or {}).get("ess", {}).get(name)
    return WIDTH_NOISE / math.sqrt(ess) if ess else None


def change(record: dict[str, Any], base: dict[str, Any] | None, name: str) -> dict[str, Any]:
    """A speed's width relative to (a): the fraction, its sampling error, and whether it
    is narrower beyond twice that error."""
    if base is None or base is record:
        return {}
    w, w0 = record["width_kmh"].get(name), base["width_kmh"].get(name)
    if w is None or not w0:
        return {}
    n, n0 = width_noise(record, name), width_noise(base, name)
    se = math.hypot(n, n0) * w / w0 if n is not None and n0 is not None else None
    ratio = w / w0 - 1.0
    return {"ratio": ratio, "se": se, "clear": se is not None and ratio < -2.0 * se}


def _cells(record: dict[str, Any], base: dict[str, Any] | None, name: str) -> list[str]:
    """Interval, width, change vs (a), truth inside, of one speed (* unconverged)."""
    i, star = _interval(record, name)
    if i is None:
        return ["-"] * 4
    width = i["p95"] - i["p05"]
    truth = record["truth"][name]
    pct = f" ({100.0 * width / truth:.0f} %)" if truth > 0 else ""
    c = change(record, base, name)
    vs = "-" if not c else f"{100 * c['ratio']:+.0f} %" + ("" if c["clear"] else " ~")
    inside = "yes" if record["covered"][name] else "**no**"
    return [
        f"[{i['p05']:.1f}, {i['p95']:.1f}]{'*' if star else ''}",
        f"{width:.1f}{pct}",
        vs,
        inside,
    ]


def by_configuration(records: list[dict[str, Any]]) -> dict[tuple[str, int], dict[str, Any]]:
    out: dict[tuple[str, int], dict[str, Any]] = {}
    for r in records:
        out.setdefault((r["kind"], r["index"]), {})[r["set"]] = r
    return out


def verdicts(records: list[dict[str, Any]]) -> dict[tuple[str, int], dict[str, Any]]:
    """For each configuration: did every interval with more evidence shrink relative to
    (a) and hold the truth (``ok``; an unconverged posterior gives no interval: not ok),
    which of them shrank by more than twice the sampling error (``clear``), and is (a)
    loose?"""
    result = {}
    for key, by_set in by_configuration(records).items():
        base = by_set.get("a")
        notes: list[str] = []
        clear: list[str] = []
        ok = base is not None and base.get("converged", False)
        if base is None:
            notes.append("no rest-only run")
        elif not base.get("converged"):
            notes.append("the rest-only posterior did not converge")
        else:
            for name in SPEEDS:
                if not base["covered"].get(name, False):
                    ok = False
                    notes.append(f"(a) {name[0]} misses the truth")
        for s, r in sorted(by_set.items()):
            if s == "a":
                continue
            if not r.get("converged"):
                ok = False
                notes.append(f"({s}) did not converge")
                continue
            for name in SPEEDS:
                v = name[0]
                if not r["covered"].get(name, False):
                    ok = False
                    notes.append(f"({s}) {v} misses the truth")
                c = change(r, base, name)
                if c and not c["ratio"] < 0.0:
                    ok = False
                    notes.append(f"({s}) {v} not narrower ({100 * c['ratio']:+.1f} %)")
                if c and c["clear"]:
                    clear.append(f"({s}) {v}")
        loose = base is not None and any(
            base["width_kmh"].get(n, 0.0) > LOOSE * base["truth"][n] for n in SPEEDS
        )
        result[key] = {
            "ok": ok,
            "notes": notes,
            "clear": clear,
            "loose": loose,
            "sets": sorted(by_set),
        }
    return result


def table(records: list[dict[str, Any]]) -> str:
    head = (
        "| configuration | evidence | A 90 % interval km/h | A width km/h | A vs (a) "
        "| A truth in | B 90 % interval km/h | B width km/h | B vs (a) | B truth in | wall s |"
    )
    lines = [head, "|" + "---|" * 11]
    groups = by_configuration(records)
    for r in records:
        base = groups[(r["kind"], r["index"])].get("a")
        truth = "/".join(f"{r['truth'][n]:.1f}" for n in SPEEDS)
        config = f"{r['kind']} (case {r['index']}; truth {truth})"
        evidence = f"({r['set']}) {r['evidence']}"
        if r.get("error"):
            evidence += f" - error: {r['error'][:60]}"
        cells = [*_cells(r, base, SPEEDS[0]), *_cells(r, base, SPEEDS[1])]
        lines.append(f"| {config} | {evidence} | {' | '.join(cells)} | {r['wall_s']:.0f} |")
    lines.append("")
    noise = [width_noise(r, n) for r in records for n in SPEEDS]
    known = [100.0 * x for x in noise if x is not None]
    here = f": {min(known):.1f} to {max(known):.1f} % here" if known else ""
    lines.append(
        "vs (a): the width's change from the rest positions alone; ~ marks a change within "
        "twice its sampling error (each width's about 0.91 / sqrt(effective sample size), "
        f"as for a normal posterior{here}), i.e. no clear change."
    )
    if any(not r["intervals"] and r.get("quantiles") for r in records):
        lines.append(
            r"\* the posterior did not converge: the samples' 5 to 95 % points, no interval"
        )
    lines.append("")
    v = verdicts(records)
    for (kind, index), got in v.items():
        word = "yes" if got["ok"] else "no"
        loose = "" if got["loose"] else " (its rest-only intervals are not loose)"
        detail = f" ({'; '.join(got['notes'])})" if got["notes"] else ""
        clear = ", ".join(got["clear"]) or "none"
        lines.append(
            f"- {kind} (case {index}){loose}: every interval of "
            f"{', '.join(f'({s})' for s in got['sets'] if s != 'a')} narrower than (a) and "
            f"holding the truth: **{word}**{detail}; clearly narrower: {clear}"
        )
    if v:
        every = all(g["ok"] for g in v.values())
        lines.append("")
        lines.append(
            f"Every interval narrower than with the rest positions alone and holding the "
            f"truth, in all configurations: **{'yes' if every else 'no'}**."
        )
    return "\n".join(lines)


def sigmas_text() -> str:
    return (
        f"Noise (1 sigma, drawn and stated): rest points {REST_SIGMA_M} m a coordinate; "
        f"point of impact {IMPACT_SIGMA_M} m a coordinate (stated: a gouge); EDR speed "
        f"{EDR_SPEED_SIGMA_KMH} km/h; tyre mark {MARK_SIGMA_M} m a coordinate (a rigid shift) "
        "- the defaults of pymrecon.model.evidence."
    )


def parse_index(text: str) -> tuple[str, int]:
    kind, sep, value = text.rpartition("=")
    if not sep or kind not in KINDS:
        raise argparse.ArgumentTypeError(f"expected KIND=I with KIND one of {KINDS}, got {text!r}")
    return kind, int(value)


def scan(n: int, seed: int, kinds: list[str], settings: dict[str, Any], workers: int) -> int:
    """The rest-only intervals of the first ``n`` cases of each kind, and the first loose
    one of each: how the default configurations were chosen."""
    chosen = {}
    for kind in kinds:
        for k in range(n):
            case = bench_case(first_of_kind(kind) + len(KINDS) * k, seed)
            r = run(case, "a", None, {"seed": 1000 * seed + case.index, **settings}, workers)
            cells = []
            for name in SPEEDS:
                w = r["width_kmh"].get(name)
                pct = "-" if w is None else f"{100 * w / r['truth'][name]:.0f} %"
                cells.append(f"{name[0]} {_cells(r, None, name)[0]} {pct}")
            loose = any(r["width_kmh"].get(name, 0.0) > LOOSE * r["truth"][name] for name in SPEEDS)
            print(
                f"{describe(case)}\n    {'  '.join(cells)}  {'loose' if loose else 'tight'}  "
                f"{'converged' if r['converged'] else 'NOT converged'}  {r['wall_s']:.0f} s",
                flush=True,
            )
            if loose and r["converged"] and kind not in chosen:
                chosen[kind] = case.index
    print(f"the first loose case of each kind: {chosen}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a small search and posterior")
    parser.add_argument("--only", choices=CONFIGURATIONS, metavar="KIND", help="one configuration")
    parser.add_argument("--jsonl", type=Path, help="append each run's record to this file")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of the cases")
    parser.add_argument("--sets", default="a,b,c,d", help="evidence sets, of a,b,c,d")
    parser.add_argument(
        "--index", action="append", default=[], type=parse_index, metavar="KIND=I",
        help="the case index of a configuration",
    )  # fmt: skip
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--scan", type=int, metavar="N", help="no table: scan N cases a kind")
    parser.add_argument(
        "--merge", nargs="+", type=Path, metavar="JSONL",
        help="no run: the table of the records of these --jsonl files",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.merge:
        records = [json.loads(x) for p in args.merge for x in p.read_text().splitlines() if x]
        print(sigmas_text())
        print()
        print(table(records))
        return 0
    kinds = [args.only] if args.only else list(CONFIGURATIONS)
    settings = dict(QUICK if args.quick else SETTINGS)
    if args.scan:
        return scan(args.scan, args.seed, kinds, settings, args.workers)
    sets = [s.strip() for s in args.sets.split(",")]
    if not sets or any(s not in SETS for s in sets):
        parser.error(f"--sets: of {', '.join(SETS)}, got {args.sets!r}")
    if "a" not in sets:
        sets.insert(0, "a")
    indices = dict(DEFAULT_INDICES) if args.seed == DEFAULT_SEED else {}
    indices.update(dict(args.index))

    print(
        f"# Evidence beyond rest positions: case seed {args.seed}{', quick' if args.quick else ''}"
    )
    print()
    print(sigmas_text())
    print(f"Settings: {settings}, posterior on, {args.workers} workers.")
    print()
    start = time.perf_counter()
    records: list[dict[str, Any]] = []
    for kind in kinds:
        case = bench_case(indices.get(kind, first_of_kind(kind)), args.seed)
        print(describe(case), file=sys.stderr, flush=True)
        extra, noise = noisy_sets(case, args.seed)
        for key in sets:
            # the same search seed for every set of a case: only the evidence differs
            record = run(
                case,
                key,
                extra[key],
                {"seed": 1000 * args.seed + case.index, **settings},
                args.workers,
            )
            record["noise"] = noise
            if key == "d":
                record["evidence"] = f"+ {noise['mark']} tyre mark (the longest)"
            record["quick"] = args.quick
            records.append(record)
            if args.jsonl:
                with args.jsonl.open("a", encoding="utf-8") as f:  # kept as it goes
                    f.write(json.dumps(record) + "\n")
            a, b = _cells(record, None, SPEEDS[0]), _cells(record, None, SPEEDS[1])
            status = (
                "converged" if record["converged"] else (record.get("error") or "NOT converged")
            )
            print(
                f"    ({key}) A {a[0]} {a[3]}  B {b[0]} {b[3]}  {status}  {record['wall_s']:.0f} s",
                file=sys.stderr,
                flush=True,
            )
    print(table(records))
    print()
    print(f"Total wall time: {time.perf_counter() - start:.0f} s.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
