"""Command line: ``pymrecon simulate``, ``pymrecon reconstruct``, ``pymrecon study`` and
``pymrecon render``.

Bad input ends with one line on stderr naming the file, the field and the problem, and
exit code 2; no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib.util
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

from pymrecon import __version__
from pymrecon.errors import InputError, WorkerError
from pymrecon.io import jsontext

EXIT_INPUT = 2


def _format_simulation(data: dict[str, Any], residuals: bool = True) -> str:
    from pymrecon.forward import never_parted_warning
    from pymrecon.units import wrap_deg

    def deg(angle: float, decimals: int = 1) -> str:  # printed within (-180, 180]
        return f"{wrap_deg(round(wrap_deg(angle), decimals)) + 0.0:.{decimals}f}"

    imp = data["impact"]
    lines = [f"Scenario: {data['scenario']}"]
    pair = [k for k, v in data["vehicles"].items() if v.get("role", "primary impact") != "other"]
    lines.append(
        f"Impact{' of ' + ' and '.join(pair) if len(pair) < len(data['vehicles']) else ''} at "
        f"({imp['collision_place_m'][0]:.2f}, {imp['collision_place_m'][1]:.2f}) m, "
        f"normal {deg(imp['normal_deg'])} deg, e = {imp['restitution']:g}, "
        f"lambda = {imp['impulse_ratio']:g}: closing {imp['closing_speed_kmh']:.1f} km/h, "
        f"energy dissipated {imp['energy_dissipated_kj']:.1f} kJ"
    )
    rows: list[tuple[str, ...]] = [("", *data["vehicles"].keys())]

    def row(label: str, fn: Any, key: str = "") -> None:
        """A row of every vehicle that has ``key`` (its pre_impact, else the entry)."""
        rows.append(
            (
                label,
                *(
                    fn(v) if not key or key in v.get("pre_impact", {}) or key in v else "-"
                    for v in data["vehicles"].values()
                ),
            )
        )

    row("name", lambda v: v["name"])
    row("pre-impact speed km/h", lambda v: f"{v['pre_impact']['speed_kmh']:.1f}")
    row("pre-impact heading deg", lambda v: deg(v["pre_impact"]["heading_deg"]))
    others = [k for k, v in data["vehicles"].items() if v.get("role") == "other"]
    if others:
        row(
            "pre-impact position m",
            lambda v: "({:.2f}, {:.2f})".format(*v["pre_impact"]["position_m"]),
            "position_m",
        )
    row(
        "collided part",
        lambda v: (
            f"{v['pre_impact']['collided_part']['face']} "
            f"{v['pre_impact']['collided_part']['offset_m']:+.2f} m"
        ),
        "collided_part",
    )
    row("post-impact speed km/h", lambda v: f"{v['post_impact']['speed_kmh']:.1f}", "post_impact")
    row(
        "post-impact direction deg",
        lambda v: deg(v["post_impact"]["direction_deg"]),
        "post_impact",
    )
    row(
        "post-impact yaw rate deg/s",
        lambda v: f"{v['post_impact']['yaw_rate_degps']:.1f}",
        "post_impact",
    )
    row("delta-V km/h", lambda v: f"{v['delta_v_kmh']:.1f}", "delta_v_kmh")
    row("delta-V direction deg", lambda v: deg(v["delta_v_direction_deg"]), "delta_v_kmh")
    row(
        "PDOF deg (clock)",
        lambda v: (
            f"{deg(v['pdof_deg'], 0)} ({v['pdof_clock']} o'clock)" if "pdof_deg" in v else "-"
        ),
    )
    if "motion" in data:
        row("rest x m", lambda v: f"{v['rest_pose']['x_m']:.3f}")
        row("rest y m", lambda v: f"{v['rest_pose']['y_m']:.3f}")
        row("rest heading deg", lambda v: deg(v["rest_pose"]["heading_deg"]))
        row(
            "rest front marker m",
            lambda v: "({:.3f}, {:.3f})".format(*v["rest_markers_m"]["front"]),
        )
        row("rest rear marker m", lambda v: "({:.3f}, {:.3f})".format(*v["rest_markers_m"]["rear"]))
        row(
            "stopped at s",
            lambda v: "moving" if v["stop_time_s"] is None else f"{v['stop_time_s']:.2f}",
        )
    if "fitness_mm" in data:
        row("rest error vs evidence mm", lambda v: f"{v['rest_error_mm']:.1f}", "rest_error_mm")
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    for r in rows:
        lines.append(
            "  ".join(
                cell.ljust(widths[0]) if c == 0 else cell.rjust(widths[c])
                for c, cell in enumerate(r)
            )
        )
    if "motion" in data:
        m = data["motion"]
        hits = data.get("secondary_impacts", [])
        contacts = m["secondary_contact_times_s"]
        lines.append(
            f"Motion: {m['steps']} steps of {m['dt_s'] * 1000:g} ms, "
            f"ended at {m['end_time_s']:.2f} s"
            + (
                f"; secondary contact at {', '.join(f'{t:.2f}' for t in contacts)} s"
                if contacts and not hits
                else ""
            )
        )
        for hit in hits:
            lines.append(
                f"Secondary impact at {hit['time_s']:.2f} s: {' and '.join(hit['vehicles'])}, "
                + (
                    f"impulse {hit['impulse_ns'] / 1000:.2f} kN s"
                    if hit["impulse_ns"] >= 1.0
                    else "touching, no impulse"  # the crushed outlines' overlap, parting
                )
            )
        for hit in data.get("obstacle_impacts", []):
            x, y = hit["point_m"]
            lines.append(
                f"Obstacle impact at {hit['time_s']:.2f} s: {hit['vehicle']} struck "
                f"{hit['obstacle']} at ({x:.2f}, {y:.2f}) m, impulse "
                f"{hit['impulse_ns'] / 1000:.2f} kN s"
            )
        for key, text in data.get("wheels", {}).items():
            lines.append(f"Wheels of {key} after the impact: {text}")
        for a, b in m.get("never_parted", []):
            lines.append(f"WARNING: {never_parted_warning(a, b)} (look at the figure)")
        if m["time_limit_reached"]:
            lines.append(
                f"WARNING: time limit of {m['time_limit_s']:g} s reached before all "
                "vehicles came to rest; the rest positions are not final."
            )
    for key in ("set", "assumed"):
        for name, note in data.get(key, {}).items():
            why = (
                f"given on the command line ({note['how']})"
                if key == "set"
                else f"{note['how']} (not given; --set {name}=V to choose)"
            )
            lines.append(f"{name} = {note['value']:.12g} {note['unit']}: {why}")
    if "crush" in data:
        c = data["crush"]
        per = ", ".join(
            f"{k} {c[k]['crush_energy_kj']:.1f} kJ (EES {c[k]['ees_kmh']:.1f} km/h)" for k in pair
        )
        lines.append(
            f"Crush energy: {per}; impact dissipates {c['impact_energy_kj']:.1f} kJ, "
            f"mismatch {c['mismatch_kj']:+.2f} kJ"
        )
        lines.append(
            "Crush stiffness and peak force: "
            + "; ".join(
                f"{k}: A = {c[k]['stiffness_a_npm']:.0f} N/m, B = {c[k]['stiffness_b_npm2']:.0f} "
                f"N/m^2, force {c[k]['peak_force_kn']:.1f} kN"
                for k in pair
            )
            + f"; force difference {c['force_mismatch_kn']:+.1f} kN"
        )
    if "fitness_mm" in data:
        what = "of the rest positions" if data.get("evidence_residuals") else ""
        lines.append(
            f"Fitness (paper's evaluation function){' ' + what if what else ''}: "
            f"{data['fitness_mm']:.1f} mm"
        )
    if residuals and data.get("evidence_residuals"):
        lines.append(_format_evidence_residuals(data["evidence_residuals"], rest=False))
    return "\n".join(lines)


#: The most body-steps (bodies x steps to the time limit) that ``simulate`` runs with its
#: kernels as Python: about 30 us a body-step, against some 10 us compiled and about 1 s
#: for Numba's import and cache. Up to this many, interpreted is never much slower and
#: usually several times quicker (a motion rarely runs to its time limit).
INTERPRET_BODY_STEPS = 32_000


def _choose_kernels(scenario: Any, dt_s: float | None) -> None:
    """Interpreted kernels for a simulation short enough (:data:`INTERPRET_BODY_STEPS`),
    else compiled (pymrecon.core.jit; PYMRECON_KERNELS overrides either: the same results
    to the bit). Only where the process runs this one command (:func:`run`): a program
    that calls :func:`main` keeps its kernels compiled for what it runs next."""
    from pymrecon.core import jit

    dt = dt_s if dt_s is not None and dt_s > 0 else scenario.simulation.dt_s
    steps = scenario.simulation.time_limit_s / dt
    if steps * len(scenario.vehicles) <= INTERPRET_BODY_STEPS:
        jit.interpret()
    jit.mode()


def _cmd_simulate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from pymrecon.core import jit

    if _ONE_COMMAND[0]:  # compiled or interpreted: chosen once the scenario is read
        jit.defer()
    from pymrecon.forward import fill_crush_stiffness, simulate
    from pymrecon.inference.synthetic import extra_evidence_of, parse_items
    from pymrecon.io.atomic import write_bytes_atomic
    from pymrecon.io.export import (
        check_finite_data,
        forward_to_dict,
        write_forward_outputs,
    )
    from pymrecon.io.scenario_file import (
        evidence_is_measured,
        evidence_source,
        load_scenario,
        write_evidence,
    )
    from pymrecon.model.scenario import FRAME_RATE_RANGE_HZ

    scenario = load_scenario(args.scenario)
    if _ONE_COMMAND[0]:
        _choose_kernels(scenario, args.dt)
    # checked before anything is simulated or written
    items = parse_items(args.with_evidence, scenario) if args.with_evidence is not None else []
    chosen: dict[str, float] = {}
    for item in args.set or []:
        name, sep, text = item.partition("=")
        name = name.strip()
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not sep or not math.isfinite(value):
            raise InputError("--set", f"{item!r}: give NAME=VALUE with a finite number")
        if name in chosen:
            raise InputError("--set", f"{name} is given twice")
        chosen[name] = value
    in_place = False
    if args.with_evidence is not None and not args.write_evidence:
        raise InputError("--with", "writes evidence: give it with --write-evidence FILE")
    if args.write_evidence:
        target = Path(args.write_evidence)
        if target.is_dir():
            raise InputError("--write-evidence", f"{target} is a folder: give a file name")
        in_place = target.exists() and os.path.samefile(target, args.scenario)  # links too
        if target.exists() and not in_place and not args.force:
            raise InputError(
                "--write-evidence",
                f"{target} exists: choose a new file, or --force to replace it with a copy "
                "of the scenario and the simulated evidence",
            )
        if in_place and not args.force and evidence_is_measured(args.scenario):
            source = evidence_source(args.scenario) or "no source given"
            raise InputError(
                "--write-evidence",
                f"the file holds [evidence] that pymrecon did not simulate ({source!r}); "
                "writing in place would overwrite it: give a FILE for a copy, or --force",
                scenario.source,
            )
    if args.dt is not None:
        try:
            settings = replace(scenario.simulation, dt_s=args.dt)
        except InputError as exc:
            raise InputError("--dt", exc.problem) from None
        scenario = replace(scenario, simulation=settings)
    scenario, notes = fill_crush_stiffness(scenario, chosen)
    result = simulate(scenario)
    if not result.feasible:
        raise InputError(
            "pre_impact", f"the impact is not physical: {result.crash.reason}", scenario.source
        )
    data = forward_to_dict(scenario, result)
    for key in ("set", "assumed"):
        picked = {name: note for name, note in notes.items() if note["source"] == key}
        if picked:
            data[key] = picked
    check_finite_data(data, scenario.source)
    print(jsontext.dumps(data, indent=2) if args.json else _format_simulation(data))
    if result.motion is not None and result.motion.time_limit_reached:
        print("pymrecon: warning: time limit reached before rest", file=sys.stderr)
    if args.out:
        from pymrecon.io.rundir import RunDirectory

        # held while written, as any run's folder (its other files are left as they are)
        with RunDirectory(args.out, resume=True):
            paths = write_forward_outputs(args.out, scenario, result, data)
        if not args.json:
            for path in paths:
                print(f"wrote {path}")
    if args.write_evidence:
        if result.motion is not None and result.motion.time_limit_reached:
            raise InputError(
                "--write-evidence",
                "the vehicles were still moving at the time "
                "limit: their positions are not rest positions",
                scenario.source,
            )
        extra = None
        if items:
            fine = replace(
                scenario.simulation,
                frame_rate_hz=min(FRAME_RATE_RANGE_HZ[1], 1.0 / scenario.simulation.dt_s),
            )
            extra = extra_evidence_of(scenario, simulate(replace(scenario, simulation=fine)), items)
        try:  # what is written must read back: the evidence checks of a scenario
            replace(scenario, evidence=result.evidence(), extra_evidence=extra)
        except InputError as exc:
            raise InputError(
                "--write-evidence",
                f"the simulated rest positions are not valid evidence: {exc}",
                scenario.source,
            ) from None
        target = Path(args.write_evidence)
        if not in_place:
            write_bytes_atomic(target, Path(args.scenario).read_bytes())
        write_evidence(
            target,
            dict(zip(scenario.names, result.evidence(), strict=True)),
            note=f" from [pre_impact], dt = {scenario.simulation.dt_s:g} s",
            dt_s=scenario.simulation.dt_s if args.dt is not None else None,
            extra=extra,
        )
        if not args.json:
            print(f"wrote evidence to {target}")
    return 0


class _Progress:
    """Progress on stderr. A line per generation, with the time left at most (from the
    durations of the generations after the first, which also pays the start-up). The
    refinement, and the evaluation of a generation that takes more than a few seconds, on
    one updating line on a terminal; in a log (stderr not a terminal) a line at most every
    :attr:`LOG_EVERY_S` seconds, and no carriage returns."""

    BATCH_AFTER_S = 3.0
    LOG_EVERY_S = 15.0

    def __init__(self, generations: int, stream: Any = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        try:
            self.tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        self.generations = generations
        self.previous: tuple[int, float] | None = None  #: (gen, elapsed) of the last GA row
        self.durations: list[float] = []
        self.open = False  #: an updating line is on the terminal
        self.pending = ""  #: the last refinement line, not yet shown (in a log)
        self.shown_at = -math.inf
        self.batch_start = 0.0
        self.alive = True

    def _write(self, text: str, final: bool = True) -> None:
        if not self.alive:
            return
        try:
            if self.tty:
                self.stream.write(f"\r{text}\x1b[K" + ("\n" if final else ""))
                self.open = not final
            else:
                self.stream.write(text + "\n")
            self.stream.flush()
        except (OSError, ValueError):  # stderr closed: the run goes on without progress
            self.alive = False

    @staticmethod
    def _mm(value: float | None, width: int, decimals: int) -> str:
        """An objective in mm, or "-" where no candidate came to rest."""
        return f"{value:>{width}.{decimals}f}" if value is not None else f"{'-':>{width}}"

    def __call__(self, entry: dict[str, Any]) -> None:
        if entry.get("phase") == "posterior":
            ess = entry["ess_min"]
            tau = entry["tau_max"]
            text = (
                f"posterior step {entry['step']:>5}  acceptance {entry['acceptance']:.2f}  "
                f"tau {'-' if not math.isfinite(tau) else f'{tau:.0f}'} steps  ESS of the "
                f"speeds {0 if ess is None or not math.isfinite(ess) else ess:.0f}/"
                f"{entry['ess_target']:.0f}  evals {entry['evaluations']}  "
                f"{entry['elapsed_s']:6.1f} s"
            )
            self._throttled(text)
            return
        gen, elapsed = entry["gen"], entry["elapsed_s"]
        if entry.get("phase") == "refine":
            text = (
                f"refine {gen:>4}  best {self._mm(entry['best'], 10, 3)} mm  "
                f"evals {entry['nevals']:>3}  {elapsed:6.1f} s"
            )
            self._throttled(text)
            return
        self._generation(entry, gen, elapsed)

    def _throttled(self, text: str) -> None:
        """An updating line on a terminal; in a log, one line every LOG_EVERY_S."""
        now = time.monotonic()
        if self.tty:
            self._write(text, final=False)
        elif now - self.shown_at >= self.LOG_EVERY_S:
            self._write(text)
            self.shown_at, self.pending = now, ""
        else:
            self.pending = text

    def _generation(self, entry: dict[str, Any], gen: int, elapsed: float) -> None:
        if self.previous is not None and gen == self.previous[0] + 1:
            self.durations.append(elapsed - self.previous[1])
        self.previous = (gen, elapsed)
        left_text = ""
        if self.durations and gen < self.generations:
            recent = self.durations[-3:]
            left = sum(recent) / len(recent) * (self.generations - gen)
            left_text = f", GA at most about {left:.0f} s left" if left >= 1 else ""
        moving = entry.get("time_limit", 0)
        self._write(
            f"gen {gen:>3}/{self.generations}  best {self._mm(entry['best'], 10, 1)} mm  "
            f"mean {self._mm(entry['mean'], 10, 1)} mm  not physical {entry['infeasible']:>3}  "
            + (f"moving at time limit {moving:>3}  " if moving else "")
            + f"{elapsed:6.1f} s{left_text}"
        )

    def batch(self, done: int, total: int, what: str = "evaluating") -> None:
        """Within a batch: ``done`` of its ``total`` candidates evaluated (or checked)."""
        now = time.monotonic()
        if done == 0:
            self.batch_start = now
            return
        waited = now - self.batch_start
        if done >= total or waited < self.BATCH_AFTER_S:
            return
        share = 100 * done // total
        text = f"  {what}: {done} of {total} candidates ({share} %), {waited:.0f} s"
        if self.tty:
            self._write(text, final=False)
        elif now - self.shown_at >= self.LOG_EVERY_S:
            self._write(text)
            self.shown_at = now

    def end_line(self) -> None:
        """End the updating line (before another message is printed)."""
        if self.open:
            try:
                self.stream.write("\n")
                self.stream.flush()
            except (OSError, ValueError):
                self.alive = False
            self.open = False

    def close(self) -> None:
        """Finish the updating line, or show the last refinement line held back."""
        self.end_line()
        if self.pending:
            self._write(self.pending)
            self.pending = ""


def _format_reconstruction(data: dict[str, Any]) -> str:
    run = data["run"]
    lines = [
        f"Reconstruction of {data['scenario']}: seed {run['seed']}, {run['generations']} "
        f"generations, {run['evaluations']} evaluations, stopped by {run['stop_reason']}, "
        f"{data['execution']['wall_time_s']:.1f} s on {data['execution']['workers']} worker(s)",
    ]
    lines += [f"WARNING: {text}" for text in data.get("warnings", ())]
    lines.append(_format_simulation(data["solution"], residuals=False))
    residuals = _format_evidence_residuals(data.get("evidence_residuals", ()))
    if residuals:
        lines.append(residuals)
    if data.get("uncertainty"):
        lines.append(_format_uncertainty(data["uncertainty"]))
    error = data.get("truth_error")
    if error:
        parts = []
        for key, value in error.items():
            if isinstance(value, dict):
                parts += [f"{key}.{quantity} {v:+.3g}" for quantity, v in value.items()]
            else:
                parts.append(f"{key} {value:+.3g}")
        lines.append("Error against the known truth: " + ", ".join(parts))
    return "\n".join(lines)


def _format_evidence_residuals(rows: Sequence[dict[str, Any]], rest: bool = True) -> str:
    """The fit against every piece of evidence: value, sigma and their ratio, the sigmas
    that are their kind's defaults marked (``rest``: the best fit of a search, with its
    rest markers; else a simulation's, against the evidence beyond them)."""
    if not rows or all(r["default_sigma"] is None for r in rows):
        return ""  # rest (and crush) only: the table above says it
    what = "of the best fit" if rest else "beyond the rest positions"
    lines = [f"Evidence residuals {what} (residual / sigma; * a default sigma):"]
    for r in rows:
        mark = "*" if r["default_sigma"] else " "
        lines.append(
            f"  {r['name']:<24} {r['value']:>10.3g} {r['unit']:<4} sigma {r['sigma']:>7.3g}{mark}"
            f" {r['normalised']:>+7.2f}"
        )
    if any(r["default_sigma"] for r in rows):
        lines.append("  * the default of its kind: state the measurement's own (README: Evidence)")
    return "\n".join(lines)


#: Decimals of an interval by unit in the summary: speeds to 0.1 km/h.
_DECIMALS = {"km/h": 1, "deg": 1, "m": 2, "kJ": 1, "": 3, "deg/s": 1, "kg": 0}


def _format_uncertainty(u: dict[str, Any]) -> str:
    """The posterior in the summary: every interval as ``median [5 %, 95 %]``, the
    probabilities asked for, the diagnostics in a line, the identifiability in words."""
    d = u["diagnostics"]
    ess = [v for k, v in d["ess"].items() if k.endswith(".speed_kmh") and v is not None]
    lines = [
        f"Posterior: {d['samples']} samples of {d['ensembles']} ensemble(s) x {d['walkers']} "
        f"walkers, {d['steps']} steps ({d['burn_in_steps']} burn-in), {d['evaluations']} "
        f"evaluations, acceptance {d['acceptance']:.2f}, effective samples of the speeds "
        f"{min(ess) if ess else 0:.0f}, "
        + ("converged" if u["converged"] else "NOT CONVERGED: no interval is reported")
    ]
    if u["intervals"]:
        lines.append("  quantity                    median [5 %, 95 %]")
        for name, iv in u["intervals"].items():
            n = _DECIMALS.get(iv["unit"], 3)
            fixed = "  (fixed)" if iv.get("fixed") else ""
            lines.append(
                f"  {name:<26}  {iv['p50']:.{n}f} [{iv['p05']:.{n}f}, {iv['p95']:.{n}f}] "
                f"{iv['unit']}{fixed}".rstrip()
            )
    for name, p in u["probabilities"].items():
        quantity, _, limit = name.partition(">")
        lines.append(f"  P({quantity} > {limit} km/h) = {p:.2f}")
    lines += [f"  {text}" for text in u["identifiability"].get("text", ())]
    return "\n".join(lines)


#: The progress display of the run under way (at most one), so that any other message
#: first ends its updating line.
_ACTIVE_PROGRESS: list[_Progress] = []


def _end_progress_line() -> None:
    for progress in _ACTIVE_PROGRESS:
        progress.end_line()


class Aborted(KeyboardInterrupt):
    """A second Ctrl-C or SIGTERM: stop now (``signum`` says which)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


#: Signals that end a run after its current generation (the first time) or at once.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _EndsProgressLine(logging.Filter):
    """A log message first ends the progress display's updating line."""

    def filter(self, record: logging.LogRecord) -> bool:
        _end_progress_line()
        return True


def _signal_name(signum: int) -> str:
    return "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name


@contextmanager
def _signals_end_generation(
    when: str = "after this generation, with a checkpoint",
) -> Iterator[dict[str, int | None]]:
    """While inside: the first Ctrl-C or SIGTERM (what ``kill``, ``timeout`` and schedulers
    send) asks the run to stop after the current generation (``stop["signal"]``; ``when``
    says what it waits for); a second one aborts at once (:class:`Aborted`)."""
    stop: dict[str, int | None] = {"signal": None}

    def on_signal(signum: int, frame: object) -> None:
        if stop["signal"] is not None:
            raise Aborted(signum)
        stop["signal"] = signum
        _end_progress_line()
        print(
            f"pymrecon: {_signal_name(signum)}: stopping {when} (Ctrl-C again to abort now)",
            file=sys.stderr,
            flush=True,
        )

    previous = {s: signal.signal(s, on_signal) for s in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextmanager
def _say_if_slow(text: str, after_s: float = 1.0, quiet: bool = False) -> Iterator[None]:
    """Print ``text`` on stderr if the block is still running after ``after_s``."""
    timer = threading.Timer(after_s, lambda: print(f"pymrecon: {text}", file=sys.stderr))
    timer.daemon = True
    if not quiet:
        timer.start()
    try:
        yield
    finally:
        timer.cancel()


def _warm_up(problem: Any) -> None:
    """Simulate a few candidates drawn within the bounds (its own generator: the search's
    is untouched), so that the compiled kernel is loaded, or compiled, now."""
    import numpy as np

    space = problem.space
    rng = np.random.default_rng(0)
    vectors = space.low + rng.random((32, len(space))) * (space.high - space.low)
    problem.evaluate_many(vectors.tolist())


def _speed_limits(text: str | None, scenario: Any) -> dict[str, float]:
    """--speed-limit A=50,B=30: km/h by vehicle name, each a vehicle of the scenario."""
    from pymrecon.reconstruction import check_speed_limits

    if not text:
        return {}
    out: dict[str, float] = {}
    for item in text.split(","):
        name, sep, value = item.strip().partition("=")
        if not sep or not name.strip():
            raise InputError("--speed-limit", f"must be NAME=KMH[,NAME=KMH...], got {text!r}")
        try:
            number = float(value)
        except ValueError:
            raise InputError(
                "--speed-limit",
                f"{name.strip()}: the limit must be a number of km/h, got {value!r}",
            ) from None
        if not math.isfinite(number):
            raise InputError("--speed-limit", f"{name.strip()}: must be finite, got {value!r}")
        if name.strip() in out:
            raise InputError("--speed-limit", f"{name.strip()} is given twice")
        out[name.strip()] = number
    from pymrecon.inference.genes import GeneSpace

    return check_speed_limits(scenario, out, genes=GeneSpace.from_scenario(scenario).names)


def _resume_command(args: argparse.Namespace) -> str:
    return f"pymrecon reconstruct {args.scenario} --out {args.out} --resume (and the same options)"


def _cmd_reconstruct(args: argparse.Namespace) -> int:
    from pymrecon.io.rundir import RunDirectory
    from pymrecon.io.scenario_file import load_scenario
    from pymrecon.parallel.resources import (
        USABLE_FRACTION,
        available_memory_bytes,
        estimate_memory_bytes,
        gib,
    )
    from pymrecon.parallel.workers import usable_workers

    if args.no_refine and args.refine_evaluations is not None:
        raise InputError("--refine-evaluations", "contradicts --no-refine: give one or the other")
    if args.force and args.resume:
        raise InputError("--force", "contradicts --resume: --force starts anew, --resume continues")
    if args.scheduler is not None and args.workers is not None:
        raise InputError(
            "--workers", "contradicts --scheduler: the scheduler's workers evaluate the candidates"
        )
    if args.scheduler is not None:
        from pymrecon.parallel.cluster import check_address

        check_address(args.scheduler)
    if args.workers is None:
        args.workers = _default_workers()
    if args.workers < 1:
        raise InputError("--workers", f"must be at least 1, got {args.workers}")
    out = Path(args.out)
    scenario = load_scenario(args.scenario)
    with _say_if_slow(
        "loading the simulation kernel (the first run after an install compiles it: a few seconds)",
        after_s=3.0,  # imports alone take a second or two on a busy machine
        quiet=args.quiet,
    ):
        from pymrecon.inference.genes import truth_outside_bounds
        from pymrecon.inference.problem import ReconstructionProblem
        from pymrecon.io.checkpoint import (
            CHECKPOINT_INTERVAL_S,
            CHECKPOINT_NAME,
            CheckpointWriter,
            fingerprint,
            read_checkpoint,
        )
        from pymrecon.reconstruction import reconstruct, settings_from_scenario

    settings = settings_from_scenario(
        scenario,
        seed=args.seed,
        population=args.population,
        generations=args.generations,
        elite=args.elite,
        crossover_fraction=args.crossover_fraction,
        threshold_mm=args.threshold_mm,
        refine_evaluations=0 if args.no_refine else args.refine_evaluations,
        placement=False if args.no_placement else None,
        posterior=False if args.no_uncertainty else None,
        posterior_evaluations=args.posterior_evaluations,
    )
    limits = _speed_limits(args.speed_limit, scenario)
    if limits and not settings.posterior:
        raise InputError("--speed-limit", "needs the posterior: drop --no-uncertainty")
    problem = ReconstructionProblem.from_scenario(scenario)  # the gene space and evidence
    with _say_if_slow(
        "compiling the simulation kernel (once after an install: a few seconds)",
        after_s=3.0,  # a warm kernel takes a second or so on a busy machine
        quiet=args.quiet,
    ):
        _warm_up(problem)  # here, before the workers start: they inherit it compiled
    largest = max(settings.population, settings.refine_population)
    workers, why = usable_workers(args.workers, largest, settings.evaluation_spaces)
    if args.scheduler is not None:
        workers, why = 1, ""  # the scheduler's: counted once connected
    if why:
        print(f"pymrecon: note: {why}", file=sys.stderr)
    need = estimate_memory_bytes(
        len(problem.space),
        settings.population,
        settings.generations,
        settings.refine_evaluations,
        settings.evaluation_spaces,
        workers,
    )
    have = available_memory_bytes()
    if have is not None and need > USABLE_FRACTION * have:
        given = [
            o for o, v in (("population", args.population), ("generations", args.generations)) if v
        ]
        in_file = scenario.search.settings if scenario.search else {}

        def origin(name: str) -> str:
            if getattr(args, name) is not None:
                return f"--{name}"
            return f"search.{name} in {scenario.source}" if name in in_file else "the default"

        raise InputError(
            f"--{given[0]}" if given else "search.population",
            f"a run of {settings.population} candidates ({origin('population')}) for up to "
            f"{settings.generations} generations ({origin('generations')}) needs about "
            f"{gib(need)} of memory, and {gib(have)} is available: lower the population or "
            "the generations",
            None if given else scenario.source,
        )
    if need > 2 << 30:
        print(f"pymrecon: note: this run needs about {gib(need)} of memory", file=sys.stderr)
    for line in truth_outside_bounds(scenario, problem.space):
        print(f"pymrecon: warning: {line}", file=sys.stderr)

    with RunDirectory(out, force=args.force, resume=args.resume, keep=[args.scenario]) as folder:
        key = fingerprint(scenario, settings)
        checkpoint_path = out / CHECKPOINT_NAME
        resume = read_checkpoint(checkpoint_path, key) if args.resume else None
        if resume is not None and not args.quiet:
            where = {
                "ga": lambda: f"generation {resume['ga']['gen']}",
                "refine": lambda: f"refinement iteration {resume['refine']['gen']}",
                "posterior": lambda: "the posterior sampling",
            }[resume["phase"]]()
            print(f"pymrecon: resuming at {where} from {checkpoint_path}", file=sys.stderr)
        cleared = [False]

        def clear_once() -> None:
            """The earlier outputs go once this run is sure to write its own (its first
            checkpoint): a run refused at its start leaves them as they were."""
            if not cleared[0]:
                folder.clear_outputs(keep_checkpoint=resume is not None)
                cleared[0] = True

        writer = CheckpointWriter(checkpoint_path, key)  # the disk's waits off the search

        def checkpoint(state: dict[str, Any]) -> None:
            clear_once()
            writer.write(state)

        progress = None if args.quiet else _Progress(settings.generations)
        _ACTIVE_PROGRESS[:] = [progress] if progress else []
        with ExitStack() as stack, _signals_end_generation() as stop:
            stack.callback(writer.close)
            runner = None
            if args.scheduler is not None:
                runner = _cluster_runner(stack, args.scheduler, args.quiet)
            try:
                result = reconstruct(
                    scenario,
                    settings,
                    workers=workers,
                    runner=runner,
                    progress=progress,
                    on_checkpoint=checkpoint,
                    resume=resume,
                    should_stop=lambda: stop["signal"] is not None,
                    batch_progress=progress.batch if progress else None,
                    speed_limits=limits,
                    checkpoint_interval_s=CHECKPOINT_INTERVAL_S,
                )
            except KeyboardInterrupt:
                _end_progress_line()
                with contextlib.suppress(Exception):  # the last state given, on disk
                    writer.flush()
                if checkpoint_path.is_file():
                    print(
                        f"pymrecon: aborted; the checkpoint of the last finished generation "
                        f"is in {out}. Resume with: {_resume_command(args)}",
                        file=sys.stderr,
                    )
                raise
            except OSError as exc:  # a disk that filled up, a folder removed under the run
                _end_progress_line()
                kept = (
                    f"; the checkpoint of the last finished generation is in {out}, resume "
                    f"with: {_resume_command(args)}"
                    if checkpoint_path.is_file()
                    else ""
                )
                name = f"{exc.filename}: " if exc.filename else ""
                print(f"pymrecon: error: {name}{exc.strerror or exc}{kept}", file=sys.stderr)
                return 1
            finally:
                if progress is not None:
                    progress.close()
                _ACTIVE_PROGRESS[:] = []
            try:
                writer.flush()  # the checkpoint the run ended with, on disk before the results
            except OSError as exc:
                name = f"{exc.filename}: " if exc.filename else ""
                print(f"pymrecon: error: {name}{exc.strerror or exc}", file=sys.stderr)
                return 1
            # a first signal from here on lets the results be written in full
            if not args.quiet:
                print(f"pymrecon: writing the results to {out}", file=sys.stderr)
            clear_once()
            paths = result.write(out, figures=not args.no_figures)
    data = result.to_dict()
    if args.json:
        print(jsontext.dumps(data, indent=2))
        for text in data["warnings"]:
            print(f"pymrecon: warning: {text}", file=sys.stderr)
    else:
        print(_format_reconstruction(data))
        print("wrote " + ", ".join(str(p) for p in paths))
    if "interrupted" not in result.stop_reason and stop["signal"] is not None:
        print(
            f"pymrecon: {_signal_name(stop['signal'])} came as the results were written: "
            "they are complete",
            file=sys.stderr,
        )
    if "interrupted" in result.stop_reason:
        signum = stop["signal"] or signal.SIGINT
        print(
            f"pymrecon: stopped by {_signal_name(signum)}; partial results in {out}. "
            f"Resume with: {_resume_command(args)}",
            file=sys.stderr,
        )
        return 128 + int(signum)
    return 0


def _cluster_runner(stack: ExitStack, scheduler: str, quiet: bool) -> Any:
    """A runner of the candidates on the cluster of the scheduler at ``scheduler`` (one
    task per chunk of a batch, as on the process pool), its client closed with ``stack``."""
    from pymrecon.parallel.cluster import (
        ClusterRunner,
        check_workers,
        cluster_threads,
        dask_client,
        wait_for_workers,
    )

    client = stack.enter_context(dask_client(scheduler))
    wait_for_workers(client)
    check_workers(client)
    threads = cluster_threads(client)
    if not quiet:
        print(
            f"pymrecon: evaluating on the cluster at {scheduler}: {threads} worker thread(s)",
            file=sys.stderr,
        )
    return ClusterRunner(client, max(1, threads))


class _StudyProgress:
    """A study's progress on stderr: a bar (rich) on a terminal, else a line per task; a
    failed task always gets its line."""

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        try:
            self.tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        self.bar: Any = None
        self.bar_task: Any = None
        self.total = 0
        self.done = 0

    def _say(self, text: str) -> None:
        if self.bar is not None:
            self.bar.console.print(text, markup=False, highlight=False)
            return
        try:
            self.stream.write(text + "\n")
            self.stream.flush()
        except (OSError, ValueError):
            pass

    def __call__(self, event: dict[str, Any]) -> None:
        if event["event"] == "start":
            self.total, self.done = event["total"], event["reused"]
            if event["reused"]:
                self._say(
                    f"pymrecon: {event['reused']} of {self.total} tasks are done already; "
                    f"running the other {event['todo']}"
                )
            if self.tty and event["todo"]:
                from rich.console import Console
                from rich.progress import (
                    BarColumn,
                    MofNCompleteColumn,
                    Progress,
                    TextColumn,
                    TimeElapsedColumn,
                    TimeRemainingColumn,
                )

                self.bar = Progress(
                    TextColumn("study"),
                    BarColumn(),
                    MofNCompleteColumn(),
                    TimeElapsedColumn(),
                    TextColumn("left"),
                    TimeRemainingColumn(),
                    console=Console(file=self.stream),
                    transient=False,
                )
                self.bar.start()
                self.bar_task = self.bar.add_task("study", total=self.total, completed=self.done)
            return
        self.done += 1
        record, task = event["record"], event["task"]
        if record["status"] == "done":
            speeds = ", ".join(
                f"{name.removesuffix('.speed_kmh')} {value:.1f}"
                for name, value in record["speeds"].items()
            )
            fitness = record["fitness_mm"]
            text = (
                f"task {self.done}/{self.total} {task.key} {event['label']}: {speeds} km/h, "
                f"fitness {'-' if fitness is None else f'{fitness:.1f}'} mm, "
                f"{record['time_s']:.1f} s on {record.get('worker', '?')}"
            )
        else:
            text = f"task {self.done}/{self.total} {task.key} {event['label']}: FAILED: " + str(
                record["reason"]
            )
        if self.bar is not None:
            self.bar.update(self.bar_task, completed=self.done)
            if record["status"] != "done":
                self._say(text)
        else:
            self._say(text)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


def _cmd_study(args: argparse.Namespace) -> int:
    from pymrecon.io.rundir import RunDirectory
    from pymrecon.parallel.cluster import (
        check_address,
        check_workers,
        cluster_threads,
        dashboard_link,
        dask_client,
        wait_for_workers,
    )
    from pymrecon.study.plan import make_plan
    from pymrecon.study.runner import STUDY_OUTPUTS, check_resumable, run_study
    from pymrecon.study.spec import load_study
    from pymrecon.study.summary import format_summary

    if args.force and args.resume:
        raise InputError("--force", "contradicts --resume: --force starts anew, --resume continues")
    if args.scheduler is not None:
        if args.workers is not None:
            raise InputError(
                "--workers", "contradicts --scheduler: the scheduler's workers run the study"
            )
        check_address(args.scheduler)
    workers = args.workers if args.workers is not None else _default_workers()
    if workers < 1:
        raise InputError("--workers", f"must be at least 1, got {workers}")
    study = load_study(args.study)
    plan = make_plan(study)
    runs = study.runs_per_draw
    if not args.quiet:
        print(
            f"pymrecon: study {study.name}: {len(plan.tasks)} tasks ({len(study.scenarios)} "
            f"scenario(s) x {study.rows} input row(s) x {runs} seed(s))",
            file=sys.stderr,
        )
    keep = [study.source, *(s.path for s in study.scenarios)]
    out = Path(args.out)
    with RunDirectory(
        out, force=args.force, resume=args.resume, outputs=STUDY_OUTPUTS, keep=keep
    ) as folder:
        if args.resume:
            check_resumable(plan, out)  # before a cluster is started for nothing
        with dask_client(args.scheduler, workers, allowed_failures=study.retries) as client:
            if args.scheduler is not None:
                wait_for_workers(client)
                check_workers(client)
            if not args.quiet:
                where = args.scheduler or f"a local cluster of {workers} process(es)"
                link = dashboard_link(client)
                if link and importlib.util.find_spec("bokeh") is None:
                    link += " (it shows nothing without bokeh: pip install 'bokeh>=3.1')"
                print(
                    f"pymrecon: running on {where}, {cluster_threads(client)} worker "
                    f"thread(s); dashboard: {link or 'none'}",
                    file=sys.stderr,
                )
            progress = None if args.quiet else _StudyProgress()
            with _signals_end_generation("once the tasks under way are done and saved") as stop:
                try:
                    outcome = run_study(
                        plan,
                        folder,
                        client,
                        resume=args.resume,
                        progress=progress,
                        should_stop=lambda: stop["signal"] is not None,
                        figures=not args.no_figures,
                    )
                except KeyboardInterrupt:
                    if progress is not None:
                        progress.close()
                    print(
                        f"pymrecon: aborted; the tasks finished so far are saved in {out}. "
                        f"Continue with: pymrecon study {args.study} --out {out} --resume",
                        file=sys.stderr,
                    )
                    raise
                finally:
                    if progress is not None:
                        progress.close()
    summary = outcome.summary
    if args.json:
        print(jsontext.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
        print("wrote " + ", ".join(str(p) for p in outcome.paths))
    if summary["failed"]:
        print(
            f"pymrecon: warning: {summary['failed']} of {summary['tasks']} tasks failed: their "
            f"reasons are in {out / 'results.csv'}"
            + (
                " (those lost with their workers run again with --resume)"
                if summary["lost"]
                else ""
            ),
            file=sys.stderr,
        )
    if outcome.interrupted:
        signum = stop["signal"] or signal.SIGINT
        print(
            f"pymrecon: stopped by {_signal_name(signum)}; {summary['done'] + summary['failed']} "
            f"of {summary['tasks']} tasks are in {out}. Continue with: pymrecon study "
            f"{args.study} --out {out} --resume",
            file=sys.stderr,
        )
        return 128 + int(signum)
    return 0


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError("--size", f"must be WIDTHxHEIGHT in pixels, got {text!r}") from None
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise InputError("--size", f"width and height must be even and at least 16, got {text!r}")
    return w, h


def _render_target(out: str | None, default: Path, gif: bool) -> Path:
    """The video file ``render`` writes: --out (its extension gives the format), else
    ``default`` with .gif for --gif; its folder must exist and be writable."""
    from pymrecon.plot.video import video_format

    if out is None:
        target = default.with_suffix(".gif" if gif else ".mp4")
    else:
        target = Path(out)
        if target.is_dir():
            raise InputError(
                "--out", f"{target} is a directory: give a file name ending in .mp4 or .gif"
            )
        try:
            suffix = video_format(target)
        except ValueError as exc:
            raise InputError("--out", f"{target}: {exc}") from None
        if gif and suffix != ".gif":
            raise InputError(
                "--gif",
                f"contradicts --out {target} (an {suffix} name): drop --gif, or name the file .gif",
            )
    folder = target.parent
    if not folder.is_dir():
        raise InputError("--out", f"{target}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError("--out", f"{target}: the folder {folder} is not writable")
    return target


def _check_scenario_copy(result: dict[str, Any], result_path: Path, copy: Path) -> None:
    """Refuse a run directory whose scenario.toml is no longer the one the run read
    (result.json's scenario_sha256); warn if an older run recorded no hash."""
    import hashlib

    recorded = result.get("scenario_sha256")
    if recorded is None:
        print(
            f"pymrecon: warning: {result_path} has no scenario_sha256 (an older run): "
            f"cannot check that {copy} is unchanged since the run",
            file=sys.stderr,
        )
        return
    if hashlib.sha256(copy.read_bytes()).hexdigest() != recorded:
        raise InputError(
            "",
            "was edited after the run (its hash no longer matches result.json): "
            "re-run the reconstruction, or restore the file",
            str(copy),
        )


def _cmd_render(args: argparse.Namespace) -> int:
    from pymrecon.inference.genes import GeneSpace
    from pymrecon.io.results import SCENARIO_COPY
    from pymrecon.io.scenario_file import load_scenario
    from pymrecon.plot.report import render_motion
    from pymrecon.plot.video import progress_bar

    source = Path(args.path)
    size = _parse_size(args.size)
    for name, value in (("--fps", args.fps), ("--speed", args.speed)):
        if not (math.isfinite(value) and value > 0):
            raise InputError(name, f"must be a finite number > 0, got {value}")
    if not 10 <= args.dpi <= 1000:
        raise InputError("--dpi", f"must be between 10 and 1000, got {args.dpi}")
    if source.is_dir():
        result_path = source / "result.json"
        copy = source / SCENARIO_COPY
        if not result_path.is_file() or not copy.is_file():
            raise InputError(
                "",
                f"not a finished reconstruction (needs result.json and {SCENARIO_COPY})",
                str(source),
            )
        out = _render_target(args.out, source / "animation", args.gif)
        try:
            result = json.loads(result_path.read_text(encoding="utf-8"))
            if not isinstance(result, dict):
                raise TypeError("not a JSON object")
        except (json.JSONDecodeError, UnicodeDecodeError, TypeError) as exc:
            raise InputError("", f"unreadable result: {exc}", str(result_path)) from None
        _check_scenario_copy(result, result_path, copy)
        scenario = load_scenario(copy)
        try:
            genes = result["genes"]
            space = GeneSpace.from_scenario(scenario)
            vector = [float(genes[name]["value"]) for name in space.names]
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError("genes", f"unreadable result: {exc}", str(result_path)) from None
        pre, impact = space.decode(vector)
        inputs = space.inputs(vector)  # a searched road friction or mass: the solution's
        if inputs is not None:
            from pymrecon.forward import candidate_model

            road, vehicles, _ = candidate_model(scenario, inputs)
            scenario = dataclasses.replace(scenario, scene=road, vehicles=vehicles)
        title = f"{scenario.name or source.name}: reconstruction"
        state_field, state_source = "genes", str(result_path)
        for text in result.get("warnings") or ():  # what the run said of this solution
            print(f"pymrecon: warning: {result_path}: {text}", file=sys.stderr)
    else:
        scenario = load_scenario(source)
        if scenario.pre_impact is None:
            raise InputError(
                "pre_impact", "the scenario has no pre-impact state to render", scenario.source
            )
        pre, impact = scenario.pre_impact, scenario.impact
        out = _render_target(args.out, Path(source.stem), args.gif)
        title = f"{scenario.name or source.stem}: from [pre_impact]"
        state_field, state_source = "pre_impact", scenario.source
    from pymrecon.physics.crash import collide

    crash = collide(scenario.pair_vehicles, pre, impact)
    if not crash.feasible:
        raise InputError(state_field, f"the impact is not physical: {crash.reason}", state_source)
    frames = render_motion(
        scenario,
        pre,
        impact,
        out,
        fps=args.fps,
        speed=args.speed,
        size=size,
        dpi=args.dpi,
        title=title,
        progress=None if args.quiet else progress_bar(),
    )
    if not (out.is_file() and out.stat().st_size > 0):  # render_motion ensures it; say only
        raise OSError(f"{out}: the video was not written")  # what is true
    print(
        f"wrote {out} ({frames} frames, {size[0]}x{size[1]}, {args.fps:g} fps, "
        f"{args.speed:g}x real time)"
    )
    return 0


def _default_workers() -> int:
    from pymrecon.parallel.workers import available_cores

    return available_cores()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pymrecon",
        description="Reconstruct road-vehicle collisions from rest positions.",
    )
    parser.add_argument("--version", action="version", version=f"pymrecon {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    sim = sub.add_parser(
        "simulate",
        help="run the forward model from the scenario's pre-impact state",
        description="Impact and motion to rest from the scenario's [pre_impact] state.",
    )
    sim.add_argument("scenario", help="scenario file (TOML)")
    sim.add_argument("--json", action="store_true", help="print the results as JSON")
    sim.add_argument("--out", metavar="DIR", help="also write simulation.json and trajectory.csv")
    sim.add_argument(
        "--dt", type=float, metavar="S", help="time step in seconds (overrides the scenario)"
    )
    sim.add_argument(
        "--write-evidence",
        nargs="?",
        const="",
        metavar="FILE",
        help="write the simulated rest positions as [evidence] into the scenario "
        "(or into a copy at FILE); refused in place over measured evidence without --force",
    )
    sim.add_argument(
        "--force",
        action="store_true",
        help="let --write-evidence overwrite measured [evidence] in the scenario itself",
    )
    sim.add_argument(
        "--with",
        dest="with_evidence",
        metavar="ITEMS",
        help="with --write-evidence, also write this evidence of the simulated truth, each "
        "with its kind's default uncertainty: impact_point, NAME.direction, NAME.path_point, "
        "NAME.edr, NAME.mark=WHEEL (FL, FR, RL, RR, CM), NAME.pose, or all (comma-separated)",
    )
    sim.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="a value the scenario leaves to the search, for this run (repeatable), "
        "e.g. B.stiffness_b_npm2=800000; without it such a value is the middle of its "
        "search bounds, and the output says so",
    )
    sim.set_defaults(func=_cmd_simulate)

    rec = sub.add_parser(
        "reconstruct",
        help="search the pre-impact state that reproduces the measured rest positions",
        description="Genetic search (DEAP) over the scenario's [search.bounds] for the pre-impact "
        "state whose simulated rest positions match [evidence]. Settings default to the "
        "scenario's [search], else the paper's.",
    )
    rec.add_argument("scenario", help="scenario file (TOML)")
    rec.add_argument("--out", required=True, metavar="DIR", help="directory for the results")
    rec.add_argument("--seed", type=int, help="random seed (default: scenario, else 1)")
    rec.add_argument("--population", type=int, help="individuals per generation (paper: 100)")
    rec.add_argument("--generations", type=int, help="generation limit (paper: 20)")
    rec.add_argument("--elite", type=int, help="individuals carried unchanged (paper: 5)")
    rec.add_argument("--crossover-fraction", type=float, help="paper: 0.95")
    rec.add_argument("--threshold-mm", type=float, help="stop below this fitness (paper: 100)")
    rec.add_argument(
        "--refine-evaluations",
        type=int,
        help="CMA-ES refinement budget after the GA (default 3000)",
    )
    rec.add_argument(
        "--no-refine", action="store_true", help="the GA alone, as in the paper (no refinement)"
    )
    rec.add_argument(
        "--no-uncertainty",
        action="store_true",
        help="skip the posterior sampling after the search (no intervals)",
    )
    rec.add_argument(
        "--posterior-evaluations",
        type=int,
        help="the posterior sampler's budget of simulated candidates (default 200000)",
    )
    rec.add_argument(
        "--speed-limit",
        metavar="NAME=KMH,...",
        help="report the posterior probability that each named vehicle was faster, e.g. A=50,B=30",
    )
    rec.add_argument(
        "--no-placement",
        action="store_true",
        help="search the collision place and the common heading like other genes, instead "
        "of moving each candidate to its best fit (see README)",
    )
    rec.add_argument(
        "--workers",
        type=int,
        help="processes evaluating candidates (default: the number of cores; at most the "
        "cores and the Pymunk spaces per generation); the result does not depend on it",
    )
    rec.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="evaluate the candidates on the Dask cluster of the scheduler at ADDRESS "
        "(tcp://HOST:PORT) instead of local processes; the same result",
    )
    rec.add_argument("--json", action="store_true", help="print result.json instead of a summary")
    rec.add_argument("--quiet", action="store_true", help="no progress lines")
    rec.add_argument(
        "--force",
        action="store_true",
        help="replace an earlier run's outputs in DIR (they are removed first)",
    )
    rec.add_argument(
        "--resume",
        action="store_true",
        help="continue the run whose checkpoint is in DIR (same scenario and options)",
    )
    rec.add_argument(
        "--no-figures", action="store_true", help="skip convergence.png and rest_overlay.png"
    )
    rec.set_defaults(func=_cmd_reconstruct)

    stu = sub.add_parser(
        "study",
        help="many reconstructions at once on a Dask cluster: scenarios, seeds, input draws",
        description="Reconstruct every scenario of a study file at every input draw with "
        "every seed, each reconstruction a task on a Dask worker, each saved as it finishes "
        "(DIR/tasks/); then DIR/results.csv, the summary (each speed's spread across the "
        "draws beside its posterior interval; Sobol indices with sensitivity = 'sobol') "
        "and figures. The results do not depend on the cluster.",
    )
    stu.add_argument("study", help="study file (TOML)")
    stu.add_argument("--out", required=True, metavar="DIR", help="directory for the results")
    stu.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on the Dask cluster of the scheduler at ADDRESS (tcp://HOST:PORT); "
        "default: a local cluster",
    )
    stu.add_argument(
        "--workers",
        type=int,
        help="worker processes of the local cluster, one thread each (default: the cores)",
    )
    stu.add_argument("--json", action="store_true", help="print the summary as JSON")
    stu.add_argument("--quiet", action="store_true", help="no progress")
    stu.add_argument(
        "--force", action="store_true", help="replace an earlier study's outputs in DIR"
    )
    stu.add_argument(
        "--resume",
        action="store_true",
        help="continue the study in DIR: the tasks done are not run again",
    )
    stu.add_argument(
        "--no-figures", action="store_true", help="skip study_speeds.png and study_sensitivity.png"
    )
    stu.set_defaults(func=_cmd_study)

    ren = sub.add_parser(
        "render",
        help="render the post-impact motion to MP4 (or GIF)",
        description="Render a finished reconstruction (DIR) or a scenario's [pre_impact] "
        "state: vehicle outlines with wheels and names, the measured rest positions ghosted, "
        "a time label, and each vehicle's pre-impact speed and time to rest. A DIR whose "
        "scenario.toml was edited after the run is refused.",
    )
    ren.add_argument("path", help="a reconstruction directory or a scenario file")
    ren.add_argument(
        "--out",
        metavar="FILE",
        help="FILE.mp4 (H.264) or FILE.gif (animated GIF); the extension sets the format "
        "(default: DIR/animation.mp4 or SCENARIO-NAME.mp4, in the current folder)",
    )
    ren.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    ren.add_argument("--speed", type=float, default=1.0, help="real-time factor (default 1)")
    ren.add_argument("--size", default="1280x720", help="WIDTHxHEIGHT in pixels (default 1280x720)")
    ren.add_argument(
        "--dpi", type=int, default=100, help="dots per inch of the drawing (text size)"
    )
    ren.add_argument(
        "--gif",
        action="store_true",
        help="without --out: write the default name as .gif (with --out, optional: the "
        "extension decides)",
    )
    ren.add_argument("--quiet", action="store_true", help="no progress bar")
    ren.set_defaults(func=_cmd_render)
    return parser


class _QuietWhenClosed:
    """A text stream that goes quiet once its reader has gone (``| head`` closed the pipe):
    what is left to print is dropped, and the run goes on to write its files."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self.gone = False

    def write(self, text: str) -> int:
        if not self.gone:
            try:
                return int(self._stream.write(text))
            except BrokenPipeError:
                self._drop()
        return len(text)

    def flush(self) -> None:
        if not self.gone:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._drop()

    def _drop(self) -> None:
        """Point the stream's file at /dev/null, so not even the flush at exit fails."""
        self.gone = True
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


#: Set when a run was aborted (a second Ctrl-C or SIGTERM): :func:`run` then ends the
#: process at once, not waiting in the interpreter's exit for a pool's threads.
_ABORTED = [False]
#: Set by :func:`run`: this process runs one command and ends (its choices, such as
#: interpreted kernels for a short simulation, affect nothing after it).
_ONE_COMMAND = [False]


def run() -> None:
    """The ``pymrecon`` command: :func:`main`, then exit with its code. An aborted run ends
    the process at once (its checkpoint and outputs are already written atomically, its
    workers die with it), where the interpreter's exit could wait on a process pool's
    threads."""
    _ONE_COMMAND[0] = True
    code = main()
    if _ABORTED[0]:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)
    sys.exit(code)


def main(argv: Sequence[str] | None = None) -> int:
    streams = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = _QuietWhenClosed(sys.stdout), _QuietWhenClosed(sys.stderr)
    try:
        return _main(argv)
    finally:
        sys.stdout.flush()
        sys.stdout, sys.stderr = streams


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "write_evidence", None) == "":
        args.write_evidence = args.scenario
    logging.basicConfig(format="pymrecon: %(message)s", level=logging.WARNING)
    for handler in logging.getLogger().handlers:
        if not any(isinstance(f, _EndsProgressLine) for f in handler.filters):
            handler.addFilter(_EndsProgressLine())
    try:
        return int(args.func(args))
    except InputError as exc:
        _end_progress_line()
        print(f"pymrecon: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except WorkerError as exc:  # the checkpoint of the last generation is kept
        _end_progress_line()
        print(
            f"pymrecon: error: {exc}; the last checkpoint is in {args.out}, continue with --resume",
            file=sys.stderr,
        )
        return 1
    except OSError as exc:
        _end_progress_line()
        name = f"{exc.filename}: " if exc.filename else ""
        print(f"pymrecon: error: {name}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as exc:
        _end_progress_line()
        signum = getattr(exc, "signum", signal.SIGINT)
        print(f"pymrecon: aborted ({_signal_name(signum)})", file=sys.stderr)
        _ABORTED[0] = True
        return 128 + int(signum)


if __name__ == "__main__":
    run()
