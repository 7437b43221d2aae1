"""The figures of a reconstruction's posterior: the corner plot, the posterior samples' rest
outlines and speed intervals on the overlay, and posterior.png in the report."""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest
from matplotlib import pyplot as plt
from matplotlib.backends.backend_agg import FigureCanvasAgg

from pymrecon.forward import ForwardResult, run_forward
from pymrecon.inference.genes import GeneSpace
from pymrecon.inference.uncertainty import Uncertainty
from pymrecon.io.scenario_file import load_scenario
from pymrecon.model.quantities import unit_of
from pymrecon.plot import report
from pymrecon.plot.drawing import pose_from_evidence
from pymrecon.plot.figures import rest_overlay_figure
from pymrecon.plot.posterior import NOT_CONVERGED, plotted_quantities, posterior_figure
from pymrecon.plot.report import (
    NO_INTERVALS,
    POSTERIOR_OUTLINES,
    posterior_forwards,
    posterior_rows,
    speed_intervals_text,
    write_reconstruction_figures,
)

from .conftest import SCENARIOS

#: Standard deviation of the hand-made posterior about the truth, by gene.
SPREAD = {
    "collision_x_m": 0.02,
    "collision_y_m": 0.02,
    "A.speed_kmh": 0.6,
    "A.heading_deg": 0.3,
    "A.part_m": 0.02,
    "B.speed_kmh": 0.4,
    "B.heading_deg": 0.3,
    "B.part_m": 0.02,
}
SAMPLES = 20_000
WEAKEST = ["collision_x_m", "B.heading_deg"]


def make_uncertainty(space, truth, *, seed=0, weakest=WEAKEST, converged=True):
    """Samples drawn from a normal about the truth, genes then one derived quantity
    (a closing speed that is the same in every sample), with intervals from them."""
    rng = np.random.default_rng(seed)
    spread = np.array([SPREAD[n] for n in space.names])
    genes = truth + spread * rng.standard_normal((SAMPLES, len(truth)))
    samples = np.column_stack([genes, np.full(SAMPLES, 40.0)])
    names = (*space.names, "closing_speed_kmh")
    units = (*(unit_of(n) for n in space.names), "km/h")
    intervals = {}
    if converged:
        for i, name in enumerate(names):
            p05, p50, p95 = np.quantile(samples[:, i], [0.05, 0.5, 0.95])
            intervals[name] = {"p05": p05, "p50": p50, "p95": p95, "unit": units[i]}
    return Uncertainty(
        names=names,
        units=units,
        genes=len(space.names),
        samples=samples,
        mode=np.zeros(SAMPLES, dtype=np.int64),
        intervals=intervals,
        probabilities={},
        diagnostics={},
        identifiability={
            "weakest_pair": list(weakest),
            "singular_values": [1.0, 0.1],
            "text": ["collision_x_m and B.heading_deg trade off against each other"],
        },
        converged=converged,
    )


@pytest.fixture(scope="module")
def case():
    scenario = load_scenario(SCENARIOS / "oblique_lateral.toml")
    space = GeneSpace.from_scenario(scenario)
    truth = space.encode(scenario.pre_impact, scenario.impact)
    uncertainty = make_uncertainty(space, truth)
    best = run_forward(scenario, *space.decode(truth))
    posterior = posterior_forwards(scenario, space, uncertainty)
    return types.SimpleNamespace(
        scenario=scenario,
        space=space,
        truth=truth,
        uncertainty=uncertainty,
        best=best,
        posterior=posterior,
    )


def fake_result(case, uncertainty=None, *, with_attribute=True):
    best = types.SimpleNamespace(
        impact=case.scenario.impact, forward=case.best, fitness_mm=0.4, values={}, inputs=None
    )
    fields = dict(
        scenario=case.scenario,
        space=case.space,
        best=best,
        logbook=[{"gen": 0, "best": 50.0, "mean": 80.0}, {"gen": 1, "best": 0.4, "mean": 40.0}],
        settings=types.SimpleNamespace(threshold_mm=100.0),
    )
    if with_attribute:
        fields["uncertainty"] = uncertainty
    return types.SimpleNamespace(**fields)


def grid(fig, k):
    return np.array(fig.axes).reshape(k, k)


def dashed_lines(ax):
    return [line for line in ax.get_lines() if line.get_linestyle() == "--"]


# -- the corner plot -----------------------------------------------------------------------


def test_corner_plot_shows_the_speeds_and_the_weakest_pair_labelled_with_units(case):
    u = case.uncertainty
    figures_before = plt.get_fignums()
    fig = posterior_figure(u, title="lateral posterior")
    assert plt.get_fignums() == figures_before  # no pyplot figure left behind
    assert isinstance(fig.canvas, FigureCanvasAgg)
    expected = ["A.speed_kmh", "B.speed_kmh", *WEAKEST]
    assert plotted_quantities(u) == expected
    labels = [
        "A.speed_kmh [km/h]",
        "B.speed_kmh [km/h]",
        "collision_x_m [m]",
        "B.heading_deg [deg]",
    ]
    k = len(expected)
    assert len(fig.axes) == k * k
    axes = grid(fig, k)
    assert [ax.get_xlabel() for ax in axes[-1]] == labels
    assert [ax.get_ylabel() for ax in axes[1:, 0]] == labels[1:]
    for i, name in enumerate(expected):
        diagonal = axes[i, i]
        assert diagonal.get_title().startswith(f"{name} = ")
        # the 5, 50 and 95 % quantiles of the samples, dashed
        column = u.column(name)
        at = sorted(float(line.get_xdata()[0]) for line in dashed_lines(diagonal))
        spread = SPREAD[name]
        np.testing.assert_allclose(at, np.quantile(column, [0.05, 0.5, 0.95]), atol=0.02 * spread)
        # every sample lies within the panel
        low, high = diagonal.get_xlim()
        assert low <= column.min() and column.max() <= high
    assert "lateral posterior" in fig._suptitle.get_text()
    assert NOT_CONVERGED not in fig._suptitle.get_text()


def test_a_weakest_gene_that_is_a_speed_is_plotted_once(case):
    u = dataclasses.replace(
        case.uncertainty,
        identifiability={
            **case.uncertainty.identifiability,
            "weakest_pair": ["B.speed_kmh", "A.part_m"],
        },
    )
    fig = posterior_figure(u)
    assert plotted_quantities(u) == ["A.speed_kmh", "B.speed_kmh", "A.part_m"]
    assert len(fig.axes) == 9
    assert [ax.get_xlabel() for ax in grid(fig, 3)[-1]] == [
        "A.speed_kmh [km/h]",
        "B.speed_kmh [km/h]",
        "A.part_m [m]",
    ]


def test_a_quantity_with_no_spread_is_drawn_about_its_value(case):
    """The derived closing speed is 40 km/h in every sample: corner alone refuses it."""
    u = dataclasses.replace(
        case.uncertainty,
        identifiability={
            **case.uncertainty.identifiability,
            "weakest_pair": ["closing_speed_kmh", "A.heading_deg"],
        },
    )
    fig = posterior_figure(u)
    axes = grid(fig, 4)
    assert axes[-1, 2].get_xlabel() == "closing_speed_kmh [km/h]"
    low, high = axes[2, 2].get_xlim()
    assert low < 40.0 < high and high - low < 5.0
    assert axes[2, 2].get_title().startswith("closing_speed_kmh = ${40.0}")


def test_an_unconverged_posterior_is_drawn_but_says_no_interval_is_reported(case):
    u = make_uncertainty(case.space, case.truth, converged=False)
    assert u.intervals == {}
    fig = posterior_figure(u, title="lateral")
    title = fig._suptitle.get_text()
    assert title.splitlines()[0] == NOT_CONVERGED == "NOT CONVERGED: no interval is reported"
    assert "lateral" in title
    axes = grid(fig, 4)
    assert len(fig.axes) == 16
    for i in range(4):  # the histograms are there, no quantile is drawn or quoted
        assert axes[i, i].patches
        assert not dashed_lines(axes[i, i])
        assert axes[i, i].get_title() == ""


# -- the overlay ----------------------------------------------------------------------------


def posterior_patches(fig, key):
    return [p for p in fig.axes[0].patches if p.get_gid() == f"posterior_rest_{key}"]


def test_overlay_draws_each_posterior_samples_rest_near_the_measured_rest(case):
    scenario = case.scenario
    assert 45 <= len(case.posterior) <= POSTERIOR_OUTLINES
    text = speed_intervals_text(scenario.names, case.uncertainty)
    fig = rest_overlay_figure(scenario, case.best, posterior=case.posterior, intervals_text=text)
    ax = fig.axes[0]
    simulated = {p.get_gid(): p for p in ax.patches if p.get_gid()}
    for i, key in enumerate(scenario.names):
        patches = posterior_patches(fig, key)
        assert len(patches) == len(case.posterior)
        measured_cm, _ = pose_from_evidence(scenario.vehicles[i], scenario.evidence[i])
        centres = np.array([p.get_xy()[:4].mean(axis=0) for p in patches])
        assert np.max(np.hypot(*(centres - measured_cm).T)) < 3.0
        # and they differ from sample to sample: these are the samples' own rests
        assert np.ptp(centres, axis=0).max() > 0.05
        colour = patches[0].get_edgecolor()
        for p in patches:
            assert p.get_alpha() <= 0.2 and p.get_linewidth() <= 1.0
            assert p.get_facecolor()[3] == 0.0
            assert p.get_edgecolor() == colour
            assert p.get_zorder() < simulated[f"simulated_rest_{key}"].get_zorder()
    # the intervals are printed, below the scene, where they hide nothing of it
    box = next(t for t in ax.texts if t.get_gid() == "posterior_intervals")
    assert box.get_text() == text
    assert text.splitlines()[0].startswith("A speed 55.0 [")
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    extent = box.get_bbox_patch().get_window_extent(renderer)
    assert not extent.overlaps(ax.get_window_extent(renderer))
    assert fig.bbox.contains(extent.x0, extent.y0) and fig.bbox.contains(extent.x1, extent.y1)


def test_overlay_without_a_posterior_is_as_before(case):
    fig = rest_overlay_figure(case.scenario, case.best)
    ax = fig.axes[0]
    gids = {a.get_gid() for a in (*ax.patches, *ax.texts, *ax.lines) if a.get_gid()}
    assert not any(g.startswith("posterior") for g in gids)
    assert not any("posterior" in line.get_label() for line in ax.get_lines())
    same = rest_overlay_figure(case.scenario, case.best, posterior=None, intervals_text="")
    assert len(same.axes[0].patches) == len(ax.patches)
    assert [t.get_text() for t in same.axes[0].texts] == [t.get_text() for t in ax.texts]


def test_overlay_refuses_a_posterior_of_other_vehicles(case):
    other = dataclasses.replace(case.posterior[0], names=("A", "C"))
    with pytest.raises(ValueError, match="vehicles"):
        rest_overlay_figure(case.scenario, case.best, posterior=[other])


# -- the report -----------------------------------------------------------------------------


def test_posterior_rows_are_evenly_spaced_and_the_same_every_time():
    rows = posterior_rows(100_000)
    assert len(rows) == 50 and rows[0] == 0 and rows[-1] == 99_999
    assert np.ptp(np.diff(rows)) <= 1
    assert rows == posterior_rows(100_000)
    assert posterior_rows(7) == list(range(7))
    assert posterior_rows(0) == []


def test_speed_intervals_are_quoted_to_a_tenth_of_a_km_per_h(case):
    u = dataclasses.replace(
        case.uncertainty,
        intervals={
            "A.speed_kmh": {"p05": 53.14, "p50": 55.25, "p95": 57.36, "unit": "km/h"},
            "B.speed_kmh": {"p05": 33.96, "p50": 35.0, "p95": 36.04, "unit": "km/h"},
            "closing_speed_kmh": {"p05": 40.0, "p50": 40.0, "p95": 40.0, "unit": "km/h"},
        },
    )
    assert speed_intervals_text(("A", "B"), u) == (
        "A speed 55.2 [53.1, 57.4] km/h\nB speed 35.0 [34.0, 36.0] km/h"
    )
    assert speed_intervals_text(("A", "B"), dataclasses.replace(u, intervals={})) == NO_INTERVALS


def test_infeasible_posterior_samples_are_skipped(case, monkeypatch):
    calls = []

    def every_other_infeasible(scenario, pre, impact=None, settings=None, inputs=None):
        calls.append(pre)
        forward = run_forward(scenario, pre, impact, settings, inputs=inputs)
        if len(calls) % 2 == 0:
            return ForwardResult(pre, forward.crash, None, None, scenario.names)
        return forward

    monkeypatch.setattr(report, "run_forward", every_other_infeasible)
    u = dataclasses.replace(case.uncertainty, samples=case.uncertainty.samples[:1000])
    forwards = posterior_forwards(case.scenario, case.space, u, count=6)
    assert len(calls) == 6 and len(forwards) == 3
    assert all(f.motion is not None for f in forwards)
    # the rows asked for, in order: the first and the last sample among them
    np.testing.assert_allclose(
        case.space.encode(calls[0], case.scenario.impact), u.gene_samples[0], atol=1e-9
    )
    np.testing.assert_allclose(
        case.space.encode(calls[-1], case.scenario.impact), u.gene_samples[-1], atol=1e-9
    )


def test_report_writes_posterior_png_only_with_a_posterior(case, tmp_path, monkeypatch):
    drawn = []
    original = report.rest_overlay_figure

    def recording(*args, **kwargs):
        drawn.append(kwargs)
        return original(*args, **kwargs)

    monkeypatch.setattr(report, "rest_overlay_figure", recording)

    with_posterior = tmp_path / "with"
    paths = write_reconstruction_figures(fake_result(case, case.uncertainty), with_posterior)
    assert [p.name for p in paths] == ["convergence.png", "rest_overlay.png", "posterior.png"]
    for path in paths:
        data = path.read_bytes()
        assert len(data) > 10_000 and data[:8] == b"\x89PNG\r\n\x1a\n"
    # the same evenly spaced samples, simulated again: the same rests
    posterior = drawn[-1]["posterior"]
    assert len(posterior) == len(case.posterior)
    for got, expected in zip(posterior, case.posterior, strict=True):
        np.testing.assert_allclose(got.markers_rest_m, expected.markers_rest_m, atol=1e-9)
    assert drawn[-1]["intervals_text"] == speed_intervals_text(("A", "B"), case.uncertainty)

    for result in (fake_result(case, None), fake_result(case, with_attribute=False)):
        directory = tmp_path / f"without{len(drawn)}"
        paths = write_reconstruction_figures(result, directory)
        assert [p.name for p in paths] == ["convergence.png", "rest_overlay.png"]
        assert not (directory / "posterior.png").exists()
        assert drawn[-1]["posterior"] is None and drawn[-1]["intervals_text"] == ""


def test_report_of_an_unconverged_posterior_says_so_on_the_overlay(case, tmp_path, monkeypatch):
    drawn = []
    original = report.rest_overlay_figure

    def recording(*args, **kwargs):
        fig = original(*args, **kwargs)
        drawn.append(fig)
        return fig

    monkeypatch.setattr(report, "rest_overlay_figure", recording)
    monkeypatch.setattr(report, "posterior_forwards", lambda *a, **k: case.posterior[:5])
    monkeypatch.setattr(report, "save_figure", lambda fig, path: path)  # drawn, not written
    u = make_uncertainty(case.space, case.truth, converged=False)
    paths = write_reconstruction_figures(fake_result(case, u), tmp_path)
    assert paths[-1].name == "posterior.png"
    texts = [t.get_text() for t in drawn[-1].axes[0].texts]
    assert NO_INTERVALS in texts
    assert len(posterior_patches(drawn[-1], "B")) == 5
