"""Command line: ``pymrecon simulate``, ``pymrecon reconstruct`` and ``pymrecon render``.

Bad input ends with one line on stderr naming the file, the field and the problem, and
exit code 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pymrecon import __version__
from pymrecon.errors import InputError

EXIT_INPUT = 2


def _format_simulation(data: dict[str, Any]) -> str:
    imp = data["impact"]
    lines = [f"Scenario: {data['scenario']}"]
    lines.append(
        f"Impact at ({imp['collision_place_m'][0]:.2f}, {imp['collision_place_m'][1]:.2f}) m, "
        f"normal {imp['normal_deg']:.1f} deg, e = {imp['restitution']:g}, "
        f"lambda = {imp['impulse_ratio']:g}: closing {imp['closing_speed_kmh']:.1f} km/h, "
        f"energy dissipated {imp['energy_dissipated_kj']:.1f} kJ"
    )
    rows: list[tuple[str, ...]] = [("", *data["vehicles"].keys())]

    def row(label: str, fn: Any) -> None:
        rows.append((label, *(fn(v) for v in data["vehicles"].values())))

    row("name", lambda v: v["name"])
    row("pre-impact speed km/h", lambda v: f"{v['pre_impact']['speed_kmh']:.1f}")
    row("pre-impact heading deg", lambda v: f"{v['pre_impact']['heading_deg']:.1f}")
    row(
        "collided part",
        lambda v: (
            f"{v['pre_impact']['collided_part']['face']} "
            f"{v['pre_impact']['collided_part']['offset_m']:+.2f} m"
        ),
    )
    row("post-impact speed km/h", lambda v: f"{v['post_impact']['speed_kmh']:.1f}")
    row("post-impact direction deg", lambda v: f"{v['post_impact']['direction_deg']:.1f}")
    row("post-impact yaw rate deg/s", lambda v: f"{v['post_impact']['yaw_rate_degps']:.1f}")
    row("delta-V km/h", lambda v: f"{v['delta_v_kmh']:.1f}")
    row("delta-V direction deg", lambda v: f"{v['delta_v_direction_deg']:.1f}")
    row(
        "PDOF deg (clock)",
        lambda v: f"{v['pdof_deg']:.0f} ({v['pdof_clock']} o'clock)" if "pdof_deg" in v else "-",
    )
    if "motion" in data:
        row("rest x m", lambda v: f"{v['rest_pose']['x_m']:.3f}")
        row("rest y m", lambda v: f"{v['rest_pose']['y_m']:.3f}")
        row("rest heading deg", lambda v: f"{v['rest_pose']['heading_deg']:.1f}")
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
        row("rest error vs evidence mm", lambda v: f"{v['rest_error_mm']:.1f}")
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
        contacts = m["secondary_contact_times_s"]
        lines.append(
            f"Motion: {m['steps']} steps of {m['dt_s'] * 1000:g} ms, "
            f"ended at {m['end_time_s']:.2f} s"
            + (
                f"; secondary contact at {', '.join(f'{t:.2f}' for t in contacts)} s"
                if contacts
                else ""
            )
        )
        if m["time_limit_reached"]:
            lines.append(
                f"WARNING: time limit of {m['time_limit_s']:g} s reached before all "
                "vehicles came to rest; the rest positions are not final."
            )
    if "crush" in data:
        c = data["crush"]
        per = ", ".join(
            f"{k} {c[k]['crush_energy_kj']:.1f} kJ (EES {c[k]['ees_kmh']:.1f} km/h)"
            for k in ("A", "B")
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
                for k in ("A", "B")
            )
            + f"; force difference {c['force_mismatch_kn']:+.1f} kN"
        )
    if "fitness_mm" in data:
        lines.append(f"Fitness (paper's evaluation function): {data['fitness_mm']:.1f} mm")
    return "\n".join(lines)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from pymrecon.forward import simulate
    from pymrecon.io.atomic import write_bytes_atomic
    from pymrecon.io.export import forward_to_dict, write_forward_outputs
    from pymrecon.io.scenario_file import load_scenario, write_evidence

    scenario = load_scenario(args.scenario)
    if args.dt is not None:
        try:
            settings = replace(scenario.simulation, dt_s=args.dt)
        except InputError as exc:
            raise InputError("--dt", exc.problem) from None
        scenario = replace(scenario, simulation=settings)
    result = simulate(scenario)
    if not result.feasible:
        raise InputError(
            "pre_impact", f"the impact is not physical: {result.crash.reason}", scenario.source
        )
    data = forward_to_dict(scenario, result)
    print(json.dumps(data, indent=2) if args.json else _format_simulation(data))
    if result.motion is not None and result.motion.time_limit_reached:
        print("pymrecon: warning: time limit reached before rest", file=sys.stderr)
    if args.out:
        for path in write_forward_outputs(args.out, scenario, result):
            if not args.json:
                print(f"wrote {path}")
    if args.write_evidence:
        if result.motion is not None and result.motion.time_limit_reached:
            raise InputError(
                "--write-evidence",
                "the vehicles were still moving at the time "
                "limit: their positions are not rest positions",
                scenario.source,
            )
        target = Path(args.write_evidence)
        if target != Path(args.scenario):
            write_bytes_atomic(target, Path(args.scenario).read_bytes())
        write_evidence(
            target,
            result.evidence(),
            note=f" from [pre_impact], dt = {scenario.simulation.dt_s:g} s",
        )
        if not args.json:
            print(f"wrote evidence to {target}")
    return 0


class _Progress:
    """One line per generation on stderr: best, mean, evaluations, time and time left."""

    def __init__(self, generations: int) -> None:
        self.generations = generations

    def __call__(self, entry: dict[str, Any]) -> None:
        gen, elapsed = entry["gen"], entry["elapsed_s"]
        if entry.get("phase") == "refine":
            print(
                f"refine {gen:>4}  best {entry['best']:>10.3f} mm  evals {entry['nevals']:>3}  "
                f"{elapsed:6.1f} s",
                file=sys.stderr,
                flush=True,
            )
            return
        left = elapsed / gen * (self.generations - gen) if gen else float("nan")
        left_text = f", about {left:.0f} s left at most" if gen and gen < self.generations else ""
        print(
            f"gen {gen:>3}/{self.generations}  best {entry['best']:>10.1f} mm  "
            f"mean {entry['mean']:>10.1f} mm  not physical {entry['infeasible']:>3}  "
            f"{elapsed:6.1f} s{left_text}",
            file=sys.stderr,
            flush=True,
        )


def _prepare_out_dir(path: Path, force: bool) -> None:
    if path.exists() and not path.is_dir():
        raise InputError("--out", f"{path} exists and is not a directory")
    if path.is_dir() and any(path.iterdir()) and not force:
        raise InputError(
            "--out", f"{path} is not empty: choose a new directory, or --force to overwrite"
        )


def _format_reconstruction(data: dict[str, Any]) -> str:
    run = data["run"]
    lines = [
        f"Reconstruction of {data['scenario']}: seed {run['seed']}, {run['generations']} "
        f"generations, {run['evaluations']} evaluations, stopped by {run['stop_reason']}, "
        f"{data['execution']['wall_time_s']:.1f} s on {data['execution']['workers']} worker(s)",
    ]
    if "warning" in data:
        lines.append(f"WARNING: {data['warning']}")
    lines.append(_format_simulation(data["solution"]))
    error = data.get("truth_error")
    if error:
        parts = []
        for key in ("A", "B"):
            for quantity, value in error.get(key, {}).items():
                parts.append(f"{key}.{quantity} {value:+.3g}")
        for quantity, value in error.items():
            if quantity not in ("A", "B"):
                parts.append(f"{quantity} {value:+.3g}")
        lines.append("Error against the known truth: " + ", ".join(parts))
    return "\n".join(lines)


@contextmanager
def _sigint_ends_generation() -> Iterator[dict[str, bool]]:
    """While inside: the first Ctrl-C asks the run to stop after the current generation
    (``stop["asked"]``), a second one aborts at once."""
    stop = {"asked": False}

    def on_sigint(signum: int, frame: object) -> None:
        if stop["asked"]:
            raise KeyboardInterrupt
        stop["asked"] = True
        print(
            "pymrecon: stopping after this generation (Ctrl-C again to abort now)",
            file=sys.stderr,
            flush=True,
        )

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)


def _cmd_reconstruct(args: argparse.Namespace) -> int:

    from pymrecon.io.checkpoint import (
        CHECKPOINT_NAME,
        fingerprint,
        read_checkpoint,
        write_checkpoint,
    )
    from pymrecon.io.scenario_file import load_scenario
    from pymrecon.search.reconstruct import reconstruct, settings_from_scenario

    out = Path(args.out)
    _prepare_out_dir(out, args.force or args.resume)
    scenario = load_scenario(args.scenario)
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
    )
    if args.workers < 1:
        raise InputError("--workers", f"must be at least 1, got {args.workers}")
    from pymrecon.search.genes import GeneSpace, truth_outside_bounds

    for line in truth_outside_bounds(scenario, GeneSpace.from_scenario(scenario)):
        print(f"pymrecon: warning: {line}", file=sys.stderr)
    key = fingerprint(scenario, settings)
    checkpoint_path = out / CHECKPOINT_NAME
    resume = read_checkpoint(checkpoint_path, key) if args.resume else None
    out.mkdir(parents=True, exist_ok=True)

    with _sigint_ends_generation() as stop:
        result = reconstruct(
            scenario,
            settings,
            workers=args.workers,
            progress=None if args.quiet else _Progress(settings.generations),
            on_checkpoint=lambda state: write_checkpoint(checkpoint_path, key, state),
            resume=resume,
            should_stop=lambda: stop["asked"],
        )
    paths = result.write(out, figures=not args.no_figures)
    data = result.to_dict()
    print(json.dumps(data, indent=2) if args.json else _format_reconstruction(data))
    if not args.json:
        print("wrote " + ", ".join(str(p) for p in paths))
    if "interrupted" in result.stop_reason:
        print(
            f"pymrecon: interrupted; partial results in {out}. Resume with: pymrecon "
            f"reconstruct {args.scenario} --out {out} --resume (and the same options)",
            file=sys.stderr,
        )
        return 130
    return 0


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError("--size", f"must be WIDTHxHEIGHT in pixels, got {text!r}") from None
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise InputError("--size", f"width and height must be even and at least 16, got {text!r}")
    return w, h


def _cmd_render(args: argparse.Namespace) -> int:
    from pymrecon.io.results import SCENARIO_COPY
    from pymrecon.io.scenario_file import load_scenario
    from pymrecon.plot.report import render_motion
    from pymrecon.plot.video import progress_bar
    from pymrecon.search.genes import GeneSpace

    source = Path(args.path)
    size = _parse_size(args.size)
    for name, value in (("--fps", args.fps), ("--speed", args.speed)):
        if not (math.isfinite(value) and value > 0):
            raise InputError(name, f"must be a finite number > 0, got {value}")
    if not 10 <= args.dpi <= 1000:
        raise InputError("--dpi", f"must be between 10 and 1000, got {args.dpi}")
    suffix = ".gif" if args.gif else ".mp4"
    if source.is_dir():
        result_path = source / "result.json"
        if not result_path.is_file() or not (source / SCENARIO_COPY).is_file():
            raise InputError(
                "",
                f"not a finished reconstruction (needs result.json and {SCENARIO_COPY})",
                str(source),
            )
        scenario = load_scenario(source / SCENARIO_COPY)
        try:
            genes = json.loads(result_path.read_text(encoding="utf-8"))["genes"]
            space = GeneSpace.from_scenario(scenario)
            vector = [float(genes[name]["value"]) for name in space.names]
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise InputError("genes", f"unreadable result: {exc}", str(result_path)) from None
        pre, impact = space.decode(vector)
        out = Path(args.out) if args.out else source / f"animation{suffix}"
        title = f"{scenario.name or source.name}: reconstruction"
    else:
        scenario = load_scenario(source)
        if scenario.pre_impact is None:
            raise InputError(
                "pre_impact", "the scenario has no pre-impact state to render", scenario.source
            )
        pre, impact = scenario.pre_impact, scenario.impact
        out = Path(args.out) if args.out else Path(f"{source.stem}{suffix}")
        title = f"{scenario.name or source.stem}: from [pre_impact]"
    from pymrecon.crash import collide

    crash = collide(scenario.vehicles, pre, impact)
    if not crash.feasible:
        raise InputError(
            "pre_impact", f"the impact is not physical: {crash.reason}", scenario.source
        )
    frames = render_motion(
        scenario,
        pre,
        impact,
        out,
        fps=args.fps,
        speed=args.speed,
        size=size,
        dpi=args.dpi,
        gif=args.gif,
        title=title,
        progress=None if args.quiet else progress_bar(),
    )
    print(
        f"wrote {out} ({frames} frames, {size[0]}x{size[1]}, {args.fps:g} fps, "
        f"{args.speed:g}x real time)"
    )
    return 0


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
        "(or into a copy at FILE)",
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
        "--no-placement",
        action="store_true",
        help="search the collision place and the common heading like other genes, instead "
        "of moving each candidate to its best fit (see README)",
    )
    rec.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="processes evaluating candidates (default: the number of cores); "
        "the result does not depend on it",
    )
    rec.add_argument("--json", action="store_true", help="print result.json instead of a summary")
    rec.add_argument("--quiet", action="store_true", help="no progress lines")
    rec.add_argument("--force", action="store_true", help="write into a non-empty DIR")
    rec.add_argument(
        "--resume",
        action="store_true",
        help="continue the run whose checkpoint is in DIR (same scenario and options)",
    )
    rec.add_argument(
        "--no-figures", action="store_true", help="skip convergence.png and rest_overlay.png"
    )
    rec.set_defaults(func=_cmd_reconstruct)

    ren = sub.add_parser(
        "render",
        help="render the post-impact motion to MP4 (or GIF)",
        description="Render a finished reconstruction (DIR) or a scenario's [pre_impact] "
        "state: vehicle outlines with wheels, the measured rest positions ghosted, a time label.",
    )
    ren.add_argument("path", help="a reconstruction directory or a scenario file")
    ren.add_argument(
        "--out", metavar="FILE", help="default: DIR/animation.mp4 or SCENARIO-NAME.mp4"
    )
    ren.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    ren.add_argument("--speed", type=float, default=1.0, help="real-time factor (default 1)")
    ren.add_argument("--size", default="1280x720", help="WIDTHxHEIGHT in pixels (default 1280x720)")
    ren.add_argument(
        "--dpi", type=int, default=100, help="dots per inch of the drawing (text size)"
    )
    ren.add_argument("--gif", action="store_true", help="write an animated GIF instead of MP4")
    ren.add_argument("--quiet", action="store_true", help="no progress bar")
    ren.set_defaults(func=_cmd_render)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "write_evidence", None) == "":
        args.write_evidence = args.scenario
    import logging

    from pymrecon.search.reconstruct import WorkerError

    logging.basicConfig(format="pymrecon: %(message)s", level=logging.WARNING)
    try:
        return int(args.func(args))
    except InputError as exc:
        print(f"pymrecon: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except WorkerError as exc:  # the checkpoint of the last generation is kept
        print(
            f"pymrecon: error: {exc}; the last checkpoint is in {args.out}, continue with --resume",
            file=sys.stderr,
        )
        return 1
    except OSError as exc:
        name = f"{exc.filename}: " if exc.filename else ""
        print(f"pymrecon: error: {name}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("pymrecon: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
