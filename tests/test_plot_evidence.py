"""The figures draw every kind of evidence beyond the rest positions where it was measured,
beside what the solution makes of it, and draw partial rest evidence as measured. (The
figures are matplotlib Figures on the Agg canvas: no pyplot, no display.)"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pymrecon.forward import simulate
from pymrecon.inference.extra import ExtraModel
from pymrecon.inference.synthetic import extra_evidence_of, parse_items
from pymrecon.io.scenario_file import load_scenario
from pymrecon.model.evidence import (
    EDR,
    Direction,
    ExtraEvidence,
    ImpactPoint,
    TyreMark,
    VehicleEvidence,
)
from pymrecon.model.scenario import RestEvidence
from pymrecon.plot.drawing import (
    body_polygon,
    pose_from_evidence,
    rest_pose_of,
)
from pymrecon.plot.evidence import DIRECTION_ARROW_M, edr_lines
from pymrecon.plot.figures import rest_overlay_figure, save_figure
from pymrecon.plot.video import MotionRenderer

from .conftest import SCENARIOS


@pytest.fixture(scope="module")
def case():
    """oblique_lateral with every kind of evidence its truth leaves (``--with all``: the
    point of impact, and for each vehicle its direction, a path point 15 m back, its EDR,
    the mark of its front-left wheel and its pose half way to rest), and the forward run
    of that truth (the best solution, a perfect one)."""
    scenario = load_scenario(SCENARIOS / "oblique_lateral.toml")
    forward = simulate(scenario)
    extra = extra_evidence_of(scenario, forward, parse_items("all", scenario))
    return dataclasses.replace(scenario, extra_evidence=extra), forward


@pytest.fixture(scope="module")
def overlay(case):
    scenario, forward = case
    return rest_overlay_figure(scenario, forward)


def artists_by_gid(fig):
    ax = fig.axes[0]
    out = {}
    for artist in [*ax.patches, *ax.lines, *ax.texts, *ax.artists]:
        if artist.get_gid():
            out.setdefault(artist.get_gid(), artist)
    return out


def legend_labels(fig):
    return [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def inside_limits(ax, points, tolerance=1e-9):
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return bool(
        np.all(pts[:, 0] >= x0 - tolerance)
        and np.all(pts[:, 0] <= x1 + tolerance)
        and np.all(pts[:, 1] >= y0 - tolerance)
        and np.all(pts[:, 1] <= y1 + tolerance)
    )


def wheel_path(forward, i, local):
    tr = forward.motion.trajectory
    c, s = np.cos(tr.heading_rad[:, i]), np.sin(tr.heading_rad[:, i])
    return tr.position_m[:, i] + np.stack(
        [c * local[0] - s * local[1], s * local[0] + c * local[1]], axis=-1
    )


def test_tyre_marks_are_drawn_as_measured_with_the_simulated_path_of_their_wheel(case, overlay):
    scenario, forward = case
    gids = artists_by_gid(overlay)
    for i, key in enumerate(scenario.names):
        mark = scenario.extra_evidence.vehicles[key].tyre_marks[0]
        measured = gids[f"tyre_mark_{key}_0"]
        np.testing.assert_allclose(np.column_stack(measured.get_data()), mark.points_m)
        assert measured.get_linestyle() == "-"  # a whole mark
        simulated = gids[f"tyre_mark_{key}_0_simulated"]
        fl = scenario.vehicles[i].wheels_local()[0]
        np.testing.assert_allclose(
            np.column_stack(simulated.get_data()), wheel_path(forward, i, fl), atol=1e-12
        )
        assert simulated.get_linewidth() < measured.get_linewidth()
        # every point of the mark lies on the simulated path of its wheel: the truth fits
        path = wheel_path(forward, i, fl)
        for p in mark.points_m:
            assert np.min(np.hypot(*(path - p).T)) < 1e-6


def test_the_point_of_impact_has_circles_of_one_and_two_sigma(case, overlay):
    scenario, _ = case
    ip = scenario.extra_evidence.impact_point
    gids = artists_by_gid(overlay)
    one, two = gids["impact_point_1sigma"], gids["impact_point_2sigma"]
    assert one.get_radius() == pytest.approx(ip.sigma)
    assert two.get_radius() == pytest.approx(2 * ip.sigma)
    assert two.get_linestyle() == "--"
    for circle in (one, two):
        np.testing.assert_allclose(circle.center, ip.position_m)
    np.testing.assert_allclose(np.column_stack(gids["impact_point"].get_data()), [ip.position_m])


def test_directions_are_arrows_to_the_collision_place_in_a_fan_of_one_sigma(case, overlay):
    scenario, forward = case
    gids = artists_by_gid(overlay)
    place = forward.crash.collision_place_m
    for key in scenario.names:
        direction = scenario.extra_evidence.vehicles[key].direction
        fan = gids[f"direction_fan_{key}"]
        np.testing.assert_allclose(fan.center, place)
        assert fan.r == pytest.approx(DIRECTION_ARROW_M)
        back = direction.heading_deg + 180.0
        assert fan.theta1 == pytest.approx(back - direction.sigma)
        assert fan.theta2 == pytest.approx(back + direction.sigma)
        assert f"direction_{key}" in gids


def test_path_points_have_a_one_sigma_circle_and_a_pointer_when_far(case, overlay):
    scenario, forward = case
    gids = artists_by_gid(overlay)
    ax = overlay.axes[0]
    for i, key in enumerate(scenario.names):
        q = scenario.extra_evidence.vehicles[key].path_points[0]
        circle = gids[f"path_point_{key}_0_1sigma"]
        np.testing.assert_allclose(circle.center, q.position_m)
        assert circle.get_radius() == pytest.approx(q.sigma)
        np.testing.assert_allclose(
            np.column_stack(gids[f"path_point_{key}_0"].get_data()), [q.position_m]
        )
        # the truth's CM 15 m back along its approach is the measured point
        fitted = np.column_stack(gids[f"path_point_{key}_0_simulated"].get_data())[0]
        np.testing.assert_allclose(fitted, q.position_m, atol=1e-6)
        # 15 m back lies beyond the scene: the axes do not shrink it, a pointer shows where
        assert not inside_limits(ax, [q.position_m])
        arrow = gids[f"path_point_{key}_0_beyond_arrow"]
        tip = np.asarray(arrow.xy, dtype=float)
        assert inside_limits(ax, [tip])
        cm = forward.crash.vehicles()[i].position_m
        towards = (np.asarray(q.position_m) - cm) / np.hypot(*(np.asarray(q.position_m) - cm))
        along = (tip - cm) / np.hypot(*(tip - cm))
        np.testing.assert_allclose(along, towards, atol=1e-9)  # on the line to the point
        assert f"{q.distance_m:g} m back" in gids[f"path_point_{key}_0_beyond"].get_text()


def test_poses_passed_show_the_measured_and_the_closest_simulated_outline(case, overlay):
    scenario, _ = case
    gids = artists_by_gid(overlay)
    for i, key in enumerate(scenario.names):
        pose = scenario.extra_evidence.vehicles[key].poses[0]
        vehicle = scenario.vehicles[i]
        expected = body_polygon(vehicle, pose.position_m, math.radians(pose.heading_deg))
        measured = gids[f"pose_{key}_0"]
        np.testing.assert_allclose(measured.get_xy()[:4], expected, atol=1e-9)
        assert measured.get_linestyle() == ":"
        # the pose was taken from a record of this very trajectory: its closest pass
        np.testing.assert_allclose(
            gids[f"pose_{key}_0_simulated"].get_xy()[:4], expected, atol=1e-4
        )


def test_edr_readings_are_printed_beside_the_fitted_values(case, overlay):
    scenario, forward = case
    text = artists_by_gid(overlay)["edr_text"].get_text()
    for i, key in enumerate(scenario.names):
        edr = scenario.extra_evidence.vehicles[key].edr
        speed = forward.pre_impact.states()[i].speed_kmh
        assert (
            f"{key} EDR speed {edr.speed_kmh:.1f} ± {edr.speed_sigma_kmh:.1f} km/h, "
            f"fitted {speed:.1f}" in text
        )
        sigma = edr.delta_v_sigma_kmh(edr.delta_v_long_kmh)
        assert f"{key} EDR delta-V long {edr.delta_v_long_kmh:+.1f} ± {sigma:.1f} km/h" in text
        assert f"{key} EDR delta-V lat {edr.delta_v_lat_kmh:+.1f}" in text


def test_fitted_edr_values_are_the_residuals_plus_the_readings(case):
    """The box's fitted values agree with the likelihood's EDR residuals (fitted minus
    recorded) for a solution other than the truth."""
    scenario, _ = case
    edr = EDR(speed_kmh=50.0, delta_v_long_kmh=-10.0, delta_v_lat_kmh=-5.0)
    only_edr = dataclasses.replace(
        scenario, extra_evidence=ExtraEvidence(vehicles={"A": VehicleEvidence(edr=edr)})
    )
    forward = simulate(only_edr)
    values, _ = ExtraModel.of(only_edr).residuals(forward.pre_impact, forward.crash, None)
    lines = edr_lines(only_edr, forward)
    fitted = [float(line.rpartition("fitted ")[2]) for line in lines]
    np.testing.assert_allclose(fitted, np.add(values, [50.0, -10.0, -5.0]), atol=0.051)


def test_a_legend_entry_for_each_kind_and_the_scene_holds_the_road_evidence(case, overlay):
    scenario, _ = case
    labels = legend_labels(overlay)
    for key in scenario.names:
        for start in (
            f"{key} direction of travel (measured",
            f"{key} tyre mark FL (measured)",
            f"{key} FL path (simulated)",
            f"{key} pose passed (measured)",
            f"{key} closest pass (simulated",
            f"{key} point on the approach (measured",
            f"{key} approach (simulated)",
        ):
            assert sum(label.startswith(start) for label in labels) == 1, start
    assert sum(label.startswith("point of impact (measured") for label in labels) == 1
    ax = overlay.axes[0]
    extra = scenario.extra_evidence
    ip = extra.impact_point
    assert inside_limits(ax, np.array(ip.position_m) + 2 * ip.sigma * np.array([[1, 1], [-1, -1]]))
    for i, key in enumerate(scenario.names):
        ev = extra.vehicles[key]
        for mark in ev.tyre_marks:
            assert inside_limits(ax, mark.points_m)
        for pose in ev.poses:
            vehicle = scenario.vehicles[i]
            outline = body_polygon(vehicle, pose.position_m, math.radians(pose.heading_deg))
            assert inside_limits(ax, outline)


def test_a_rest_only_figure_draws_no_evidence_of_other_kinds(case):
    scenario, forward = case
    plain = dataclasses.replace(scenario, extra_evidence=None)
    fig = rest_overlay_figure(plain, forward)
    gids = set(artists_by_gid(fig))
    kinds = ("impact_", "direction", "path_point", "approach", "tyre_mark", "pose_", "edr")
    assert not any(g.startswith(kinds) for g in gids)
    assert tuple(fig.get_size_inches()) == (8.0, 6.5)  # the legend inside, as before
    assert not any("measured)" in label for label in legend_labels(fig))
    assert {"measured_rest_A", "measured_rest_B", "measured_markers_A"} <= gids


def test_region_and_partial_mark_are_drawn_as_such(case):
    scenario, forward = case
    region = ((-1.0, -1.0), (1.5, -1.0), (1.5, 1.0), (-1.0, 1.2))
    points = scenario.extra_evidence.vehicles["A"].tyre_marks[0].points_m[:5]
    extra = ExtraEvidence(
        impact_point=ImpactPoint(region_m=region),
        vehicles={
            "A": VehicleEvidence(tyre_marks=(TyreMark("RR", points, partial=True),)),
            "B": VehicleEvidence(direction=Direction(60.0, sigma_deg=10.0)),
        },
    )
    fig = rest_overlay_figure(dataclasses.replace(scenario, extra_evidence=extra), forward)
    gids = artists_by_gid(fig)
    np.testing.assert_allclose(gids["impact_region"].get_xy()[:4], region)
    assert gids["impact_region"].get_hatch() == "//"
    assert "impact_point" not in gids
    mark = gids["tyre_mark_A_0"]
    np.testing.assert_allclose(np.column_stack(mark.get_data()), points)
    assert mark.get_linestyle() != "-"  # dashed: partial
    rr = scenario.vehicles[0].wheels_local()[3]
    np.testing.assert_allclose(
        np.column_stack(gids["tyre_mark_A_0_simulated"].get_data()), wheel_path(forward, 0, rr)
    )
    labels = legend_labels(fig)
    assert "A tyre mark RR (measured, dashed: partial)" in labels
    assert "impact region (measured)" in labels
    assert not any(label.startswith("A direction") for label in labels)
    assert sum(label.startswith("B direction") for label in labels) == 1
    assert "edr_text" not in gids
    assert inside_limits(fig.axes[0], region) and inside_limits(fig.axes[0], points)


@pytest.fixture(scope="module")
def partial(case):
    """A's rest measured at its front only, B's not at all; the road evidence as before."""
    scenario, forward = case
    front = forward.evidence()[0].front_m
    evidence = (RestEvidence(front_m=front), RestEvidence())
    return dataclasses.replace(scenario, evidence=evidence), forward


def test_partial_rest_evidence_draws_exactly_the_measured_markers(partial, tmp_path):
    scenario, forward = partial
    fig = rest_overlay_figure(scenario, forward)
    gids = artists_by_gid(fig)
    assert not any(g.startswith("measured_rest") for g in gids)  # no outline from one point
    markers = gids["measured_markers_A"]
    np.testing.assert_allclose(np.column_stack(markers.get_data()), [scenario.evidence[0].front_m])
    assert "measured_markers_B" not in gids
    assert "A measured rest: front marker only" in legend_labels(fig)
    assert inside_limits(fig.axes[0], [scenario.evidence[0].front_m])
    save_figure(fig, tmp_path / "partial.png")
    # and without any rest evidence, or any evidence at all
    for bare in (
        dataclasses.replace(scenario, evidence=None),
        dataclasses.replace(scenario, evidence=None, extra_evidence=None),
    ):
        gids = artists_by_gid(rest_overlay_figure(bare, forward))
        assert not any(g.startswith(("measured_rest", "measured_markers")) for g in gids)


def test_a_rest_pose_needs_both_markers():
    from .conftest import make_car

    car = make_car()
    assert rest_pose_of(car, RestEvidence(front_m=(1.0, 2.0))) is None
    assert rest_pose_of(car, RestEvidence()) is None
    assert rest_pose_of(car, None) is None
    with pytest.raises(ValueError, match="both"):
        pose_from_evidence(car, RestEvidence(rear_m=(1.0, 2.0)))
    cm, heading = rest_pose_of(car, RestEvidence(front_m=(3.0, 0.0), rear_m=(-1.4, 0.0)))
    assert heading == pytest.approx(0.0)
    assert cm[0] == pytest.approx(3.0 - car.cm_to_front_m)


def test_video_draws_the_road_evidence_once_and_partial_rest_markers(partial):
    scenario, forward = partial
    renderer = MotionRenderer(scenario, forward, size=(640, 360), dpi=50)
    ax = renderer.ax
    gids = {a.get_gid(): a for a in [*ax.patches, *ax.lines] if a.get_gid()}
    extra = scenario.extra_evidence
    for key in scenario.names:
        mark = gids[f"tyre_mark_{key}_0"]
        np.testing.assert_allclose(
            np.column_stack(mark.get_data()), extra.vehicles[key].tyre_marks[0].points_m
        )
        assert inside_limits(ax, extra.vehicles[key].tyre_marks[0].points_m)
        assert f"pose_{key}_0" in gids
    assert gids["impact_point_1sigma"].get_radius() == pytest.approx(extra.impact_point.sigma)
    np.testing.assert_allclose(
        np.column_stack(gids["measured_markers_A"].get_data()), [scenario.evidence[0].front_m]
    )
    assert not any(g.startswith("measured_rest") for g in gids)
    assert "measured_markers_B" not in gids
    before = len(ax.patches) + len(ax.lines)
    renderer.draw(0.3)
    renderer.draw(1.0)  # static: drawn once, never again
    assert len(ax.patches) + len(ax.lines) == before
    np.testing.assert_allclose(
        np.column_stack(gids["tyre_mark_A_0"].get_data()),
        extra.vehicles["A"].tyre_marks[0].points_m,
    )
    labels = [t.get_text() for t in renderer.fig.legends[0].get_texts()]
    assert "A measured rest: front marker only" in labels
    assert "A tyre mark FL" in labels and "B pose passed (measured)" in labels
    assert sum(label.startswith("point of impact") for label in labels) == 1


def test_without_a_motion_the_evidence_is_drawn_without_its_fit(case):
    """An infeasible best (no motion): the measured evidence alone, nothing simulated."""
    scenario, forward = case
    fig = rest_overlay_figure(scenario, dataclasses.replace(forward, motion=None))
    gids = set(artists_by_gid(fig))
    assert {"tyre_mark_A_0", "pose_A_0", "impact_point", "direction_A"} <= gids
    assert not any(g.endswith("_simulated") and g.startswith(("tyre", "pose")) for g in gids)


def test_a_long_legend_takes_more_columns_and_stays_in_the_figure():
    """Three vehicles with every kind of evidence: the legend beside the scene fits."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    scenario = load_scenario(SCENARIOS / "pushed_into_parked.toml")
    forward = simulate(scenario)
    extra = extra_evidence_of(scenario, forward, parse_items("all", scenario))
    fig = rest_overlay_figure(dataclasses.replace(scenario, extra_evidence=extra), forward)
    legend = fig.axes[0].get_legend()
    box = legend.get_window_extent(FigureCanvasAgg(fig).get_renderer())
    assert 0 <= box.y0 and box.y1 <= fig.bbox.height and box.x1 <= fig.bbox.width
    assert fig.get_size_inches()[0] > 11.0  # widened for a second column
    labels = legend_labels(fig)
    assert sum(label.startswith("van tyre mark FL") for label in labels) == 1


def test_video_legend_lines_up_each_kind_across_the_vehicles(partial):
    """B has no rest evidence: a blank entry keeps its tyre mark beside A's."""
    scenario, forward = partial
    renderer = MotionRenderer(scenario, forward, size=(1280, 720), dpi=100)
    renderer.draw(0.0)
    legend = renderer.fig.legends[0]
    canvas = renderer.canvas.get_renderer()
    boxes = {t.get_text(): t.get_window_extent(canvas) for t in legend.get_texts()}
    assert boxes["A tyre mark FL"].y0 == pytest.approx(boxes["B tyre mark FL"].y0)
    assert boxes["A pose passed (measured)"].y0 == pytest.approx(
        boxes["B pose passed (measured)"].y0
    )
    assert legend.get_window_extent(canvas).width <= 1280
