"""Figures of a study (pymrecon.study), drawn from its summary (plain data): each speed's
distribution across the input draws beside its posterior interval, and the Sobol indices
of each speed with respect to each sampled input."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from pymrecon.plot.drawing import COLOURS

#: Size of one panel, inches.
_PANEL = (4.2, 2.8)


def _panels(summary: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    """(scenario, speed, its summary) of every speed of every scenario, in order."""
    return [
        (label, name, sp)
        for label, entry in summary["scenarios"].items()
        for name, sp in entry["speeds"].items()
    ]


def speeds_figure(summary: dict[str, Any]) -> Figure:
    """One panel per scenario and speed: the histogram of the speed (km/h) across the
    tasks, its 5 % and 95 % points across the draws (dashed), the posterior interval at
    one draw (the median over the tasks of each end: the band) and the interval with the
    inputs' uncertainty (the bar above), where the tasks have posteriors."""
    panels = _panels(summary)
    speeds = sorted({name for _, name, _ in panels})
    scenarios = list(summary["scenarios"])
    nrows, ncols = max(1, len(scenarios)), max(1, len(speeds))
    fig = Figure(figsize=(_PANEL[0] * ncols, _PANEL[1] * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax in axes.flat:
        ax.set_visible(False)
    legend: dict[str, Any] = {}
    for label, name, sp in panels:
        ax = axes[scenarios.index(label), speeds.index(name)]
        ax.set_visible(True)
        values = np.asarray(sp["values"], dtype=float)
        colour = COLOURS[speeds.index(name) % len(COLOURS)]
        bins = max(5, min(30, int(np.sqrt(len(values))) + 1))
        if np.ptp(values) > 0:
            ax.hist(values, bins=bins, color=colour, alpha=0.6, label=f"each task's {sp['output']}")
        else:
            ax.axvline(values[0], color=colour, lw=2, label=f"each task's {sp['output']}")
        across = sp["across_draws"]
        for q in ("p05", "p95"):
            ax.axvline(across[q], color="0.2", ls="--", lw=1)
        ax.plot([], [], color="0.2", ls="--", lw=1, label="5 % and 95 % across the draws")
        posterior = sp.get("posterior")
        if posterior:
            ax.axvspan(
                posterior["p05"],
                posterior["p95"],
                color="0.85",
                zorder=0,
                label="posterior 90 % at one draw (median)",
            )
        combined = sp.get("combined")
        if combined:
            top = ax.get_ylim()[1]
            ax.set_ylim(0, top * 1.15)
            ax.errorbar(
                combined["p50"],
                top * 1.07,
                xerr=[[combined["p50"] - combined["p05"]], [combined["p95"] - combined["p50"]]],
                fmt="o",
                color="k",
                capsize=3,
                label="90 % with the inputs' uncertainty",
            )
        ax.set_xlabel(f"{name} [km/h]")
        ax.set_ylabel("tasks")
        ax.set_title(f"{Path(label).name}: {across['n']} tasks", fontsize=9)
        handles, labels = ax.get_legend_handles_labels()
        for h, text in zip(handles, labels, strict=True):
            legend.setdefault(text, h)
    fig.legend(
        list(legend.values()),
        list(legend),
        loc="outside lower center",
        ncols=2,
        fontsize=7,
        frameon=False,
    )
    fig.suptitle(f"{summary['study']}: speeds across the input draws", fontsize=10)
    return fig


def sensitivity_figure(summary: dict[str, Any]) -> Figure | None:
    """One panel per scenario and speed: a tornado of each input's first-order and total
    Sobol indices with their 95 % confidence intervals, the largest total index on top;
    None when the summary holds no indices."""
    panels = [(label, name, sp) for label, name, sp in _panels(summary) if sp.get("sobol")]
    if not panels:
        return None
    fields = list(next(iter(panels))[2]["sobol"])
    ncols = min(2, len(panels))
    nrows = -(-len(panels) // ncols)
    height = max(_PANEL[1], 0.5 * len(fields) + 1.2)
    fig = Figure(figsize=(_PANEL[0] * 1.2 * ncols, height * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax, (label, name, sp) in zip(axes.flat, panels, strict=False):
        sobol = sp["sobol"]
        order = sorted(fields, key=lambda f: sobol[f]["ST"] or 0.0)
        y = np.arange(len(order))

        def column(key: str, names: list[str] = order, table: dict[str, Any] = sobol) -> Any:
            return np.array([table[f][key] if table[f][key] is not None else np.nan for f in names])

        h = 0.38
        for key, shift, colour, label in (
            ("ST", h / 2, COLOURS[1], "total (ST)"),
            ("S1", -h / 2, COLOURS[0], "first order (S1)"),
        ):
            ax.barh(
                y + shift,
                column(key),
                h,
                xerr=column(f"{key}_conf"),
                color=colour,
                alpha=0.8,
                capsize=2,
                label=label,
            )
        ax.set_yticks(y, order, fontsize=8)
        ax.axvline(0, color="0.3", lw=0.8)
        ax.set_xlim(-0.25, 1.25)  # indices beyond are estimation noise (their bars say so)
        ax.set_xlabel("Sobol index (95 % confidence)")
        ax.set_title(f"{Path(label).name}: {name} ({sp['output']})", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{summary['study']}: what the speeds' spread comes from", fontsize=10)
    return fig
