"""Command line: ``pymrecon simulate SCENARIO``.

Bad input ends with one line on stderr naming the file, the field and the problem, and
exit code 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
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
    if "fitness_mm" in data:
        lines.append(f"Fitness (paper's evaluation function): {data['fitness_mm']:.1f} mm")
    return "\n".join(lines)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from pymrecon.forward import simulate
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
        target = Path(args.write_evidence)
        if target != Path(args.scenario):
            target.write_bytes(Path(args.scenario).read_bytes())
        write_evidence(
            target,
            result.evidence(),
            note=f" from [pre_impact], dt = {scenario.simulation.dt_s:g} s",
        )
        if not args.json:
            print(f"wrote evidence to {target}")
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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "write_evidence", None) == "":
        args.write_evidence = args.scenario
    try:
        return int(args.func(args))
    except InputError as exc:
        print(f"pymrecon: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("pymrecon: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
