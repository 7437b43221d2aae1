"""Crushed outlines (``[simulation] crushed_outlines``): each vehicle of the primary impact
cut by the contact plane, so the two touch without overlap and their contact is Pymunk's
from the first step."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pymrecon.core.frames import local_to_global
from pymrecon.core.outline import cut_by_plane, outline_vertices, overlap_depth
from pymrecon.forward import CRUSHED_OVERLAP_M, crushed_outlines, run_forward
from pymrecon.io.scenario_file import load_scenario

from .conftest import SCENARIOS


def test_a_plane_cuts_a_rectangle_into_the_part_behind_it():
    rect = outline_vertices(2.0, 1.5, 0.9)
    part = cut_by_plane(rect, (10.0, 5.0), np.pi / 2, (10.0, 6.2), (0.0, 1.0))
    # heading 90 deg: the body's +x is global +y; the plane 1.2 m ahead of the CM
    assert part[:, 0].max() == pytest.approx(1.2) and part[:, 0].min() == pytest.approx(-1.5)
    assert len(part) == 4 and np.all(np.abs(part[:, 1]) <= 0.9 + 1e-12)
    whole = cut_by_plane(rect, (0.0, 0.0), 0.0, (5.0, 0.0), (1.0, 0.0))
    np.testing.assert_array_equal(whole, rect)  # wholly behind: itself


@pytest.mark.parametrize("name", ["oblique_lateral", "oblique_rear", "pushed_into_parked"])
def test_crushed_outlines_touch_at_impact_and_never_drive_into_each_other(name):
    """At the impact the rigid outlines overlap by the crush; the crushed ones only by
    CRUSHED_OVERLAP_M (one of them a face) to twice that, and in the motion they never drive
    more than 0.1 m deeper (the rigid ones do on the lateral case)."""
    base = load_scenario(SCENARIOS / f"{name}.toml")
    sim = replace(base.simulation, frame_rate_hz=500.0)
    depths = {}
    for crushed in (False, True):
        scenario = replace(base, simulation=replace(sim, crushed_outlines=crushed))
        result = run_forward(scenario, scenario.pre_impact)
        pair = scenario.pair_vehicles
        outlines = (
            crushed_outlines(pair, result.crash)
            if crushed
            else tuple(v.outline_local() for v in pair)
        )
        traj = result.motion.trajectory
        ia, ib = scenario.pair_index
        series = [
            overlap_depth(
                *(
                    local_to_global(np.asarray(o), traj.position_m[f, i], traj.heading_rad[f, i])
                    for o, i in zip(outlines, (ia, ib), strict=True)
                )
            )
            for f in range(len(traj.time_s))
        ]
        depths[crushed] = (series[0], max(series))
        if crushed:
            for o, v in zip(outlines, pair, strict=True):  # inside the rectangle
                rect = v.outline_local()
                assert np.all(np.asarray(o).min(axis=0) >= rect.min(axis=0) - 1e-9)
                assert np.all(np.asarray(o).max(axis=0) <= rect.max(axis=0) + 1e-9)
            assert result.motion.never_parted == ()  # nothing is held
    assert depths[False][0] > 0.05  # the rigid outlines overlap at impact
    # the crushed ones just overlap: their contact is certain at the first step
    assert CRUSHED_OVERLAP_M - 1e-9 <= depths[True][0] <= 2 * CRUSHED_OVERLAP_M + 1e-9
    assert depths[True][1] - depths[True][0] < 0.1
    if name == "oblique_lateral":
        assert depths[False][1] - depths[False][0] > 0.3  # what the crushed outlines mend


def test_crushed_motion_is_smooth_in_the_genes_and_the_same_batched_or_alone(monkeypatch):
    """Near the truth of the lateral case (where the pair's contact is resolved at once), a
    change of 1e-9 of each gene's range moves the objective by micrometres, and a
    candidate's rest is the same in a batch as alone. With outlines that exactly touch
    (no overlap) neither holds: whether Chipmunk finds the contact at the first step turns
    on rounding, and the rests jump by up to metres."""
    import pymrecon.forward as forward_module
    from pymrecon.inference.problem import ReconstructionProblem

    base = load_scenario(SCENARIOS / "oblique_lateral.toml")
    scenario = replace(base, simulation=replace(base.simulation, crushed_outlines=True))
    problem = ReconstructionProblem.from_scenario(scenario)
    space = problem.space
    truth = space.encode(scenario.pre_impact, scenario.impact)
    rng = np.random.default_rng(1)
    span = space.high - space.low
    near = [
        np.clip(truth + rng.normal(0, 0.02, truth.size) * span, space.low, space.high)
        for _ in range(40)
    ]
    nudged = [v + 1e-9 * span * rng.standard_normal(truth.size) for v in near]

    def changes(jump=False):
        base = problem.evaluate_many([v.tolist() for v in near])
        moved = problem.evaluate_many([v.tolist() for v in nudged])
        alone = problem.evaluate_each([v.tolist() for v in near[:15]])
        ok = [i for i, e in enumerate(base) if e.physical]
        assert len(ok) >= 30
        return (
            max(abs(base[i].objective - moved[i].objective) for i in ok),
            max(
                abs(b.objective - a.objective)
                for b, a in zip(base[:15], alone, strict=True)
                if a.physical
            ),
        )

    smooth, apart = changes()
    assert smooth < 1e-3 and apart < 1e-4  # mm
    monkeypatch.setattr(forward_module, "CRUSHED_OVERLAP_M", 0.0)  # exactly touching
    rough, _ = changes()
    assert rough > 1.0  # the knife edge the overlap removes
