"""Figures and video show the right things in the right places."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import subprocess
import sys
import types
import warnings

import imageio_ffmpeg
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_hex, to_rgb
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from pymrecon.errors import InputError
from pymrecon.forward import simulate
from pymrecon.io.scenario_file import load_scenario
from pymrecon.model.scenario import MAX_VEHICLES, RestEvidence
from pymrecon.plot.drawing import (
    NAMED_COLOURS,
    WHEEL_COLOUR,
    body_polygon,
    contact_point,
    pose_from_evidence,
    poses_at,
    scale_bar_length,
    secondary_impact_label,
    secondary_impacts,
    vehicle_colours,
)
from pymrecon.plot.figures import (
    SECONDARY_IMPACTS_LISTED,
    convergence_figure,
    rest_overlay_figure,
    save_figure,
)
from pymrecon.plot.report import forward_for_video
from pymrecon.plot.video import (
    SECONDARY_MARK_S,
    MotionRenderer,
    VideoError,
    frame_times,
    progress_bar,
    render_video,
    vehicle_summary,
)

from .conftest import SCENARIOS


@pytest.fixture(scope="module")
def rear():
    scenario = load_scenario(SCENARIOS / "oblique_rear.toml")
    forward = forward_for_video(scenario, scenario.pre_impact, scenario.impact, fps=30, speed=1.0)
    return scenario, forward


def expected_fill(scenario, i, alpha=1.0):
    face = vehicle_colours(scenario.vehicles)[i].face
    return 255 * (alpha * np.array(to_rgb(face)) + (1 - alpha))


def patches_by_gid(fig):
    return {p.get_gid(): p for ax in fig.axes for p in ax.patches if p.get_gid()}


def test_frame_shows_each_vehicle_where_the_simulation_puts_it(rear):
    scenario, forward = rear
    renderer = MotionRenderer(scenario, forward, size=(640, 360), dpi=50)
    tr = forward.motion.trajectory
    for f in (0, len(tr.time_s) // 3, len(tr.time_s) - 1):
        t = float(tr.time_s[f])
        frame = renderer.draw(t).copy()
        assert frame.shape == (360, 640, 4)
        for i in range(2):
            col, row = renderer.pixel(*tr.position_m[f, i])
            np.testing.assert_allclose(frame[row, col, :3], expected_fill(scenario, i), atol=3)
    # and not where it is not: at the end, vehicle A has left its impact position
    end = renderer.draw(float(tr.time_s[-1])).copy()
    col, row = renderer.pixel(*tr.position_m[0, 0])
    assert np.abs(end[row, col, :3] - expected_fill(scenario, 0)).max() > 30


def test_video_decodes_with_the_expected_frame_count_and_size(rear, tmp_path):
    scenario, forward = rear
    renderer = MotionRenderer(scenario, forward, size=(320, 240), dpi=40)
    path = tmp_path / "clip.mp4"
    n = render_video(renderer, path, fps=10, speed=0.5, hold_s=0.5)
    assert n == len(frame_times(forward.motion.end_time_s, 10, 0.5, 0.5))
    assert n == int(np.ceil(forward.motion.end_time_s * 10 / 0.5 - 1e-9)) + 1 + 5
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    assert tuple(meta["size"]) == (320, 240)
    assert meta["fps"] == pytest.approx(10)
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(240, 320, 3) for f in reader]
    assert len(frames) == n
    # a decoded frame (lossy H.264) still shows vehicle B at its simulated place
    k = n // 2
    t = float(frame_times(forward.motion.end_time_s, 10, 0.5, 0.5)[k])
    pos, _ = renderer.pose(t)
    renderer.draw(t)
    col, row = renderer.pixel(*pos[1])
    np.testing.assert_allclose(frames[k][row, col], expected_fill(scenario, 1), atol=40)


def test_gif_option_writes_an_animated_gif(rear, tmp_path):
    scenario, forward = rear
    renderer = MotionRenderer(scenario, forward, size=(160, 120), dpi=20)
    path = tmp_path / "clip.gif"
    n = render_video(renderer, path, fps=5, speed=1.0, gif=True, hold_s=0.2)
    assert path.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    assert tuple(meta["size"]) == (160, 120)
    assert sum(1 for _ in reader) == n


def test_overlay_outlines_sit_at_the_simulated_and_measured_rest_poses():
    scenario = load_scenario(SCENARIOS / "oblique_lateral.toml")
    forward = simulate(scenario)
    fig = rest_overlay_figure(scenario, forward)
    patches = patches_by_gid(fig)
    for i, key in enumerate("AB"):
        vehicle = scenario.vehicles[i]
        sim = patches[f"simulated_rest_{key}"].get_xy()[:4]
        expected = body_polygon(
            vehicle, forward.motion.rest_position_m[i], forward.motion.rest_heading_rad[i]
        )
        np.testing.assert_allclose(sim, expected, atol=1e-9)
        # the simulated outline's front and rear face centres are the simulated markers
        np.testing.assert_allclose(0.5 * (sim[0] + sim[1]), forward.markers_rest_m[i, 0], atol=1e-9)
        np.testing.assert_allclose(0.5 * (sim[2] + sim[3]), forward.markers_rest_m[i, 1], atol=1e-9)
        measured = patches[f"measured_rest_{key}"].get_xy()[:4]
        ev = scenario.evidence[i]
        np.testing.assert_allclose(0.5 * (measured[0] + measured[1]), ev.front_m, atol=1e-9)
        cm, heading = pose_from_evidence(vehicle, ev)
        np.testing.assert_allclose(measured, body_polygon(vehicle, cm, heading), atol=1e-9)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "X (m)" and ax.get_ylabel() == "Y (m)"


def test_overlay_shows_the_severity_of_the_impact():
    """Delta-V arrows from each CM at impact, and the numbers of simulate's output."""
    from pymrecon.io.export import forward_to_dict

    scenario = load_scenario(SCENARIOS / "oblique_rear_crush.toml")
    forward = simulate(scenario)
    fig = rest_overlay_figure(scenario, forward)
    ax = fig.axes[0]
    arrows = [a for a in ax.texts if getattr(a, "arrow_patch", None) and a.get_text() == ""]
    data = forward_to_dict(scenario, forward)
    for key, vc in zip("AB", forward.crash.vehicles(), strict=True):
        arrow = next(a for a in arrows if np.allclose(a.xyann, vc.position_m))
        length_m = np.hypot(*(np.asarray(arrow.xy) - vc.position_m))
        assert length_m == pytest.approx(0.1 * data["vehicles"][key]["delta_v_kmh"], rel=1e-6)
    box = next(t.get_text() for t in ax.texts if "delta-V" in t.get_text())
    v = data["vehicles"]
    assert f"A: delta-V {v['A']['delta_v_kmh']:.1f} km/h" in box
    assert f"({v['B']['pdof_clock']} o'clock)" in box
    assert f"EES {data['crush']['B']['ees_kmh']:.1f} km/h" in box
    assert f"dissipates {data['impact']['energy_dissipated_kj']:.1f} kJ" in box


def test_convergence_figure_plots_the_logbook_on_a_log_scale():
    logbook = [{"gen": g, "best": 1000.0 / (g + 1), "mean": 5000.0 / (g + 1)} for g in range(6)]
    fig = convergence_figure(logbook, threshold_mm=100.0)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    lines = {line.get_label(): line for line in ax.get_lines()}
    np.testing.assert_allclose(lines["best"].get_ydata(), [e["best"] for e in logbook])
    np.testing.assert_allclose(
        lines["mean of physical candidates"].get_ydata(), [e["mean"] for e in logbook]
    )
    threshold = lines["stop threshold 100 mm"]
    assert set(np.asarray(threshold.get_ydata(), dtype=float)) == {100.0}


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "pymrecon.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


def test_cli_reconstruct_writes_figures_and_render_dir_makes_a_video(tmp_path):
    out = tmp_path / "run"
    proc = run_cli(
        "reconstruct",
        SCENARIOS / "intersection_side.toml",
        "--out",
        out,
        "--population",
        "6",
        "--generations",
        "1",
        "--workers",
        "1",
        "--quiet",
        "--no-refine",
        "--no-uncertainty",
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("convergence.png", "rest_overlay.png", "scenario.toml"):
        assert (out / name).is_file()
    assert (out / "convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    proc = run_cli("render", out, "--size", "320x240", "--fps", "10", "--quiet")
    assert proc.returncode == 0, proc.stderr
    reader = imageio_ffmpeg.read_frames(str(out / "animation.mp4"))
    assert tuple(reader.__next__()["size"]) == (320, 240)
    bad = run_cli("render", SCENARIOS / "oblique_rear.toml", "--size", "321x240")
    assert bad.returncode == 2 and "--size: width and height must be even" in bad.stderr
    missing = run_cli("render", tmp_path)
    assert missing.returncode == 2 and "not a finished reconstruction" in missing.stderr


# --- colours, names, arrows, scale bar, glyphs, progress (issue 12, items 18 and 19) ---


def named(scenario, *names, title=None):
    vehicles = tuple(
        dataclasses.replace(v, name=n) for v, n in zip(scenario.vehicles, names, strict=True)
    )
    return dataclasses.replace(scenario, vehicles=vehicles, name=title or scenario.name)


def test_each_vehicle_is_drawn_in_the_colour_its_name_says(rear):
    """oblique_rear's A is "red mid-size saloon", B "blue compact"."""
    scenario, forward = rear
    a, b = (np.array(to_rgb(c.face)) for c in vehicle_colours(scenario.vehicles))
    assert a[0] > 1.5 * max(a[1], a[2]) and b[2] > 1.5 * max(b[0], b[1])
    # in the video frame and in the overlay
    renderer = MotionRenderer(scenario, forward, size=(320, 240), dpi=40)
    frame = renderer.draw(0.0).copy()
    for i, key in enumerate("AB"):
        col, row = renderer.pixel(*forward.motion.trajectory.position_m[0, i])
        rgb = frame[row, col, :3].astype(float)
        assert np.argmax(rgb) == (0 if key == "A" else 2), rgb
    fig = rest_overlay_figure(scenario, forward)
    face = np.array(patches_by_gid(fig)["simulated_rest_A"].get_facecolor()[:3])
    assert face[0] > 1.5 * max(face[1], face[2])


@pytest.mark.parametrize(
    "names",
    [
        ("", ""),
        ("red van", "red saloon"),
        ("", "blue van"),
        ("grey car", "gray car"),
        ("white van", "silver estate"),
        ("Redford", "Bluebird"),
    ],
)
def test_the_two_vehicles_never_look_alike(rear, names):
    scenario, _ = rear
    a, b = vehicle_colours(named(scenario, *names).vehicles)
    assert np.linalg.norm(np.subtract(to_rgb(a.face), to_rgb(b.face))) > 0.2
    assert np.linalg.norm(np.subtract(to_rgb(a.line), to_rgb(b.line))) > 0.2
    if names == ("red van", "red saloon"):  # the first keeps the colour its name says
        r = np.array(to_rgb(a.face))
        assert r[0] > 1.5 * max(r[1], r[2])


def test_pale_vehicles_get_lines_that_show_on_white(rear):
    def luminance(colour):
        return float(np.dot([0.2126, 0.7152, 0.0722], to_rgb(colour)))

    scenario, _ = rear
    white, yellow = vehicle_colours(named(scenario, "white van", "Yellow cab").vehicles)
    for colour, word in ((white, "white"), (yellow, "yellow")):
        assert colour.face == NAMED_COLOURS[word]  # the fill is the pale colour itself
        assert luminance(colour.face) > 0.6
        assert luminance(colour.line) < 0.5  # paths, arrows and edges show on white


@given(st.floats(min_value=1.0, max_value=10_000.0, allow_nan=False))
def test_scale_bar_is_a_round_length_of_10_to_25_percent_of_the_span(span):
    length = scale_bar_length(span)
    assert 0.10 * span * (1 - 1e-9) <= length <= 0.25 * span * (1 + 1e-9)
    exponent = math.floor(math.log10(length) + 1e-9)
    mantissa = length / 10.0**exponent
    assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9, (span, length)


def scale_bar(fig):
    ax = fig.axes[0]
    bars = [a for a in ax.artists if isinstance(a, AnchoredSizeBar)]
    assert len(bars) == 1
    text = bars[0].txt_label.get_text()
    assert text.endswith(" m")
    return float(text[:-2]), ax


@pytest.mark.parametrize("far_m", [0.0, 400.0])
def test_overlay_scale_bar_stays_readable_at_any_scale(far_m):
    """A rest position 400 m away makes the scene wide: the bar grows with it."""
    scenario = load_scenario(SCENARIOS / "oblique_lateral.toml")
    forward = simulate(scenario)
    a, b = scenario.evidence
    far = RestEvidence(
        front_m=(b.front_m[0] + far_m, b.front_m[1]), rear_m=(b.rear_m[0] + far_m, b.rear_m[1])
    )
    fig = rest_overlay_figure(scenario, forward, evidence=(a, far))
    FigureCanvasAgg(fig).draw()
    length, ax = scale_bar(fig)
    x0, x1 = ax.get_xlim()
    assert 0.10 <= length / (x1 - x0) <= 0.25


@pytest.mark.parametrize("case", ["oblique_rear", "oblique_lateral"])
def test_overlay_shows_pre_impact_velocity_arrows_with_their_speeds(case):
    scenario = load_scenario(SCENARIOS / f"{case}.toml")
    forward = simulate(scenario)
    fig = rest_overlay_figure(scenario, forward)
    ax = fig.axes[0]
    patches = patches_by_gid(fig)
    texts = [t.get_text() for t in ax.texts]
    for key, state, vc in zip(
        "AB", scenario.pre_impact.states(), forward.crash.vehicles(), strict=True
    ):
        assert f"{state.speed_kmh:.1f} km/h" in texts
        arrow = patches[f"pre_impact_velocity_{key}"]
        np.testing.assert_allclose(arrow._posA_posB[0], vc.position_m, atol=1e-9)
        tip = np.asarray(arrow._posA_posB[1])
        # 1 m per 10 km/h, along the velocity
        np.testing.assert_allclose(
            tip - vc.position_m, 0.1 * 3.6 * np.asarray(vc.velocity_before_mps), atol=1e-9
        )
    assert "1 m per 10 km/h" in ax.get_legend().get_title().get_text()


def test_video_names_the_vehicles_and_gives_speed_and_time_to_rest(rear):
    scenario, forward = rear
    renderer = MotionRenderer(scenario, forward, size=(320, 240), dpi=40)
    renderer.draw(0.5)
    texts = [t.get_text() for t in renderer.ax.texts]
    legend = [t.get_text() for t in renderer.fig.legends[0].get_texts()]
    for i, (vehicle, state) in enumerate(
        zip(scenario.vehicles, scenario.pre_impact.states(), strict=True)
    ):
        assert vehicle.name in texts  # beside the outline
        line = next(t for t in legend if t.startswith(vehicle.name))
        stop = forward.motion.stop_time_s[i]
        assert f"{state.speed_kmh:.1f} km/h" in line
        assert f"at rest after {stop:.2f} s" in line
    # the name label sits just above the outline and follows it
    pos, _ = renderer.pose(0.5)
    label = next(t for t in renderer.ax.texts if t.get_text() == scenario.vehicles[0].name)
    assert label.xy[0] == pytest.approx(pos[0][0])
    assert label.xy[1] == pytest.approx(renderer.bodies[0].get_xy()[:, 1].max())


def test_non_latin_names_are_drawn_without_a_warning(rear, tmp_path):
    scenario, forward = rear
    scenario = named(scenario, "Škoda 北京", "Zürich Łódź", title="追突 Öl")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fig = rest_overlay_figure(scenario, forward, title=scenario.name)
        save_figure(fig, tmp_path / "overlay.png", dpi=40)
        save_figure(
            convergence_figure([{"gen": 0, "best": 9, "mean": 9}], title="北京"), tmp_path / "c.png"
        )
        renderer = MotionRenderer(scenario, forward, size=(160, 120), dpi=20)
        renderer.draw(0.0)
    assert [str(w.message) for w in caught] == []
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any("Škoda 北京" in t for t in labels)
    assert "A: Škoda 北京" in [t.get_text() for t in renderer.ax.texts]


def test_progress_on_a_log_file_is_a_few_plain_lines_and_on_a_terminal_one():
    log = io.StringIO()
    show = progress_bar(log)
    for done in range(1, 301):
        show(done, 300)
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert 1 <= len(lines) <= 4 and "300/300" in lines[-1]

    # on a terminal: one line redrawn in place
    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    show = progress_bar(tty)
    for done in range(1, 101):
        show(done, 100)
    assert tty.getvalue().count("\n") == 1 and "\r" in tty.getvalue()


@pytest.mark.parametrize(
    ("name", "gif"), [("clip.mp4", True), ("clip.gif", False), ("clip.txt", None), ("clip", None)]
)
def test_render_video_refuses_a_format_the_name_does_not_give(rear, tmp_path, name, gif):
    scenario, forward = rear
    renderer = MotionRenderer(scenario, forward, size=(64, 48), dpi=20)
    with pytest.raises(ValueError, match=r"\.mp4|\.gif"):
        render_video(renderer, tmp_path / name, fps=4, speed=8, gif=gif, hold_s=0)
    assert list(tmp_path.iterdir()) == []


def test_a_failing_encoder_leaves_no_file_and_keeps_the_old_one(rear, tmp_path, monkeypatch):
    import pymrecon.plot.video as video

    scenario, forward = rear
    renderer = MotionRenderer(scenario, forward, size=(64, 48), dpi=20)
    target = tmp_path / "clip.mp4"
    target.write_bytes(b"old video")
    command = video._ffmpeg_command

    def broken(*args):
        cmd = command(*args)
        at = cmd.index("libx264")
        return [*cmd[:at], "no-such-encoder", *cmd[at + 1 :]]

    monkeypatch.setattr(video, "_ffmpeg_command", broken)
    with pytest.raises(VideoError, match=r"ffmpeg failed.*no-such-encoder") as info:
        render_video(renderer, target, fps=4, speed=8, hold_s=0)
    assert info.value.filename == str(target) and "\n" not in str(info.value)
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]
    assert target.read_bytes() == b"old video"


# --- three or more vehicles, by name (pushed_into_parked: A into B, B into a parked van) ---


@pytest.fixture(scope="module")
def parked():
    """The three-vehicle case, its simulated rest positions as the evidence. Returns the
    scenario (with that evidence, where the scenario accepts it), the forward run and the
    evidence (in the order of the names)."""
    scenario = load_scenario(SCENARIOS / "pushed_into_parked.toml")
    assert scenario.names == ("A", "B", "van") and scenario.pair == ("A", "B")
    forward = simulate(scenario)
    evidence = forward.evidence()
    # the scenario refuses rest outlines that overlap more than crush explains, as a motion
    # that cannot yet resolve a contact leaves them (the figures draw them all the same)
    with contextlib.suppress(InputError):
        scenario = dataclasses.replace(scenario, evidence=evidence)
    return scenario, forward, evidence


def shows_vehicle(frame, renderer, position, heading, scenario, i, atol):
    """Whether the frame shows vehicle i's fill around its CM or around a point halfway to
    its front, rear or sides (one is enough: another vehicle, or a name, may cover the
    rest): most pixels of a 5 x 5 square there have that colour."""
    vehicle = scenario.vehicles[i]
    half_l, half_w = 0.25 * vehicle.length_m, 0.25 * vehicle.width_m
    local = np.array([[0.0, 0.0], [half_l, 0.0], [-half_l, 0.0], [0.0, half_w], [0.0, -half_w]])
    fill = expected_fill(scenario, i)
    for point in body_points(local, position, heading):
        col, row = renderer.pixel(*point)
        window = frame[row - 2 : row + 3, col - 2 : col + 3, :3].astype(float)
        if (np.abs(window - fill).max(axis=-1) <= atol).mean() > 0.6:
            return True
    return False


def body_points(local, position, heading):
    c, s = math.cos(heading), math.sin(heading)
    return [position + np.array([c * x - s * y, s * x + c * y]) for x, y in local]


def labels_of(fig):
    return [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def with_secondary_impacts(forward, *impacts):
    """The forward run, its motion reporting these secondary impacts (as the engine does)."""
    motion = types.SimpleNamespace(**{**vars(forward.motion), "secondary_impacts": tuple(impacts)})
    return dataclasses.replace(forward, motion=motion)


def secondary(time_s, bodies, impulse_ns=1500.0):
    return types.SimpleNamespace(time_s=time_s, bodies=bodies, impulse_ns=impulse_ns)


def test_colours_of_two_vehicles_are_as_before_and_further_vehicles_differ(rear, parked):
    scenario, _ = rear
    plain = named(scenario, "", "")
    assert [c.face for c in vehicle_colours(plain.vehicles)] == ["#1f5fbf", "#c0392b"]
    assert [c.face for c in vehicle_colours(scenario.vehicles)] == [
        NAMED_COLOURS["red"],
        NAMED_COLOURS["blue"],
    ]
    three, _, _ = parked
    colours = vehicle_colours(three.vehicles)
    assert len(colours) == 3
    assert colours[0].face == NAMED_COLOURS["grey"] and colours[1].face == NAMED_COLOURS["blue"]
    # as many vehicles as a scenario may have, nameless or all "red": none alike
    for name in ("", "red car"):
        many = [dataclasses.replace(three.vehicles[0], name=name)] * MAX_VEHICLES
        colours = vehicle_colours(many)
        assert len(colours) == MAX_VEHICLES
        for i in range(len(colours)):
            for j in range(i):
                assert not colours[i].resembles(colours[j]), (name, i, j)


def test_three_vehicle_overlay_draws_every_vehicle_by_name(parked):
    scenario, forward, evidence = parked
    fig = rest_overlay_figure(scenario, forward, evidence=evidence)
    patches = patches_by_gid(fig)
    colours = vehicle_colours(scenario.vehicles)
    motion = forward.motion
    for i, (key, vehicle) in enumerate(zip(scenario.names, scenario.vehicles, strict=True)):
        sim = patches[f"simulated_rest_{key}"]
        expected = body_polygon(vehicle, motion.rest_position_m[i], motion.rest_heading_rad[i])
        np.testing.assert_allclose(sim.get_xy()[:4], expected, atol=1e-9)
        np.testing.assert_allclose(sim.get_facecolor()[:3], to_rgb(colours[i].face))
        measured = patches[f"measured_rest_{key}"].get_xy()[:4]
        cm, heading = pose_from_evidence(vehicle, evidence[i])
        np.testing.assert_allclose(measured, body_polygon(vehicle, cm, heading), atol=1e-9)
    # the pair where the crash puts it, dashed; the van where it was parked, dotted
    for key, vc in zip(scenario.pair, forward.crash.vehicles(), strict=True):
        patch = patches[f"at_impact_{key}"]
        expected = body_polygon(scenario.vehicle(key), vc.position_m, vc.heading_rad)
        np.testing.assert_allclose(patch.get_xy()[:4], expected, atol=1e-9)
        assert patch.get_linestyle() == "--"
    van = scenario.pre_impact.others["van"]
    parked_at = patches["pre_impact_van"]
    expected = body_polygon(scenario.vehicle("van"), van.position_m, math.radians(van.heading_deg))
    np.testing.assert_allclose(parked_at.get_xy()[:4], expected, atol=1e-9)
    assert parked_at.get_linestyle() == ":" and parked_at.get_hatch()
    assert "at_impact_van" not in patches and "pre_impact_A" not in patches
    # one tyre set for each measured and each simulated rest outline
    wheels = [p for p in fig.axes[0].patches if p.get_facecolor()[:3] == to_rgb(WHEEL_COLOUR)]
    assert len(wheels) == 3 * 2 * 4
    # the CM paths, one per vehicle
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    for i, key in enumerate(scenario.names):
        np.testing.assert_allclose(
            lines[f"{key} CM path"].get_xydata(), motion.trajectory.position_m[:, i]
        )
    # the legend names every vehicle once per thing drawn, the pair's arrows only
    labels = labels_of(fig)
    for key in scenario.names:
        for what in ("measured rest", "CM path", "simulated rest"):
            assert labels.count(f"{key} {what}") == 1, (key, what)
    assert "A (grey estate) at impact" in labels and "B (blue compact) at impact" in labels
    assert "van (white panel van, parked) standing at impact" in labels
    for key in scenario.pair:
        assert f"{key} delta-V" in labels and f"{key} pre-impact velocity" in labels
    assert not any(t.startswith("van ") and ("delta-V" in t or "velocity" in t) for t in labels)
    # vehicle by vehicle: all of A's entries, then B's, then the van's
    shared = [t for t in labels if t == "collision place" or "secondary impact" in t]
    assert labels[-len(shared) :] == shared
    owners = [
        next(k for k in ("van", "A", "B") if t.startswith(k)) for t in labels if t not in shared
    ]
    assert owners == sorted(owners, key=scenario.names.index)
    # the severity of the primary impact: its two vehicles only
    box = next(t.get_text() for t in fig.axes[0].texts if "delta-V" in t.get_text())
    assert "A: delta-V" in box and "B: delta-V" in box and "van" not in box


def test_overlay_marks_each_reported_secondary_impact(parked):
    scenario, forward, evidence = parked
    # whatever the engine reports is listed, numbered in time order
    reported = secondary_impacts(forward.motion)
    labels = labels_of(rest_overlay_figure(scenario, forward, evidence=evidence))
    for k, impact in enumerate(reported[:SECONDARY_IMPACTS_LISTED]):
        assert f"{k + 1}: {secondary_impact_label(impact, scenario.names)}" in labels
    assert any("secondary impact" in t for t in labels) == bool(reported)
    # two impacts, as the engine reports them: B into the van, then A into B again
    times = forward.motion.trajectory.time_s
    t1, t2 = float(times[len(times) // 4]), float(times[len(times) // 2])
    hit = with_secondary_impacts(forward, secondary(t2, (0, 1), 800.0), secondary(t1, (1, 2)))
    fig = rest_overlay_figure(scenario, hit, evidence=evidence)
    ax = fig.axes[0]
    labels = labels_of(fig)
    first = f"1: secondary impact B-van at {t1:.2f} s (1.50 kN s)"
    second = f"2: secondary impact A-B at {t2:.2f} s (0.80 kN s)"
    assert labels[-2:] == [first, second]
    patches = patches_by_gid(fig)
    markers = {line.get_gid(): line for line in ax.get_lines() if line.get_gid()}
    numbers = {t.get_gid(): t for t in ax.texts if t.get_gid()}
    pos, heading = poses_at(forward.motion.trajectory, t1)
    outlines = []
    for i, key in ((1, "B"), (2, "van")):
        outline = body_polygon(scenario.vehicles[i], pos[i], heading[i])
        np.testing.assert_allclose(patches[f"secondary_impact_0_{key}"].get_xy()[:4], outline)
        outlines.append(outline)
    assert {g for g in patches if g.startswith("secondary_impact_1_")} == {
        "secondary_impact_1_A",
        "secondary_impact_1_B",
    }
    # the marker sits where the two outlines are closest, its number beside it
    point = markers["secondary_impact_0"].get_xydata()[0]
    np.testing.assert_allclose(point, contact_point(*outlines))
    assert numbers["secondary_impact_0_number"].get_text() == "1"
    np.testing.assert_allclose(numbers["secondary_impact_0_number"].xy, point)
    assert numbers["secondary_impact_1_number"].get_text() == "2"
    assert "secondary_impact_1" in markers


def test_overlay_lists_the_first_secondary_impacts_and_counts_the_rest(parked):
    scenario, forward, evidence = parked
    times = forward.motion.trajectory.time_s
    many = [secondary(float(times[k]), (1, 2)) for k in range(1, 8)]
    fig = rest_overlay_figure(scenario, with_secondary_impacts(forward, *many), evidence=evidence)
    labels = [t for t in labels_of(fig) if "secondary impact" in t]
    assert len(labels) == SECONDARY_IMPACTS_LISTED + 1
    assert labels[-1] == f"{SECONDARY_IMPACTS_LISTED + 1} to 7: 3 later secondary impacts"
    markers = [line for line in fig.axes[0].get_lines() if line.get_marker() == "X"]
    assert len(markers) == 7 + 1  # one each, and the legend's for the later ones
    outlines = [g for g in patches_by_gid(fig) if g.startswith("secondary_impact_")]
    assert len(outlines) == 2 * SECONDARY_IMPACTS_LISTED


def test_contact_point_is_the_middle_of_the_closest_points():
    square = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    np.testing.assert_allclose(contact_point(square, square + np.array([3.0, 0.5])), [1.5, 0.25])
    np.testing.assert_allclose(contact_point(square + np.array([0.0, 2.4]), square), [0.0, 1.2])


def test_three_vehicle_video_frame_draws_every_vehicle(parked):
    scenario, forward, evidence = parked
    renderer = MotionRenderer(scenario, forward, evidence=evidence, size=(640, 360), dpi=50)
    tr = forward.motion.trajectory
    assert [b.get_gid() for b in renderer.bodies] == ["vehicle_A", "vehicle_B", "vehicle_van"]
    for f in (0, len(tr.time_s) // 3, len(tr.time_s) - 1):
        t = float(tr.time_s[f])
        for text in renderer.ax.texts:  # the names, to see the outlines beneath
            text.set_visible(False)
        frame = renderer.draw(t).copy()
        pos, heading = renderer.pose(t)
        for i, (key, vehicle) in enumerate(zip(scenario.names, scenario.vehicles, strict=True)):
            np.testing.assert_allclose(
                renderer.bodies[i].get_xy()[:4], body_polygon(vehicle, pos[i], heading[i])
            )
            assert shows_vehicle(frame, renderer, pos[i], heading[i], scenario, i, atol=3), (key, t)
    # three filled outlines with four tyres each, three measured rest outlines
    ax = renderer.ax
    bodies = [p for p in ax.patches if tuple(p.get_edgecolor()) == (0.0, 0.0, 0.0, 1.0)]
    assert bodies == renderer.bodies
    colours = vehicle_colours(scenario.vehicles)
    assert [to_hex(b.get_facecolor()) for b in bodies] == [c.face for c in colours]
    wheels = [p for p in ax.patches if p.get_facecolor()[:3] == to_rgb(WHEEL_COLOUR)]
    assert len(wheels) == 3 * 4
    ghosts = {p.get_gid() for p in ax.patches if (p.get_gid() or "").startswith("measured")}
    assert ghosts == {"measured_rest_A", "measured_rest_B", "measured_rest_van"}
    # where the van stood: a dashed outline (the pair starts from the impact)
    van = scenario.pre_impact.others["van"]
    start = renderer.starts["van"]
    expected = body_polygon(scenario.vehicle("van"), van.position_m, math.radians(van.heading_deg))
    np.testing.assert_allclose(start.get_xy()[:4], expected, atol=1e-9)
    assert set(renderer.starts) == {"van"}
    # each name beside its outline, once, and a legend line for each vehicle
    texts = [t.get_text() for t in ax.texts]
    legend = [t.get_text() for t in renderer.fig.legends[0].get_texts()]
    for i, (key, vehicle) in enumerate(zip(scenario.names, scenario.vehicles, strict=True)):
        assert texts.count(vehicle.name) == 1, vehicle.name
        assert legend.count(f"{key} measured rest") == 1
        line = next(t for t in legend if t.startswith(f"{vehicle.name}: "))
        assert line == vehicle_summary(i, scenario, forward)
    van_line = next(t for t in legend if t.startswith("van (white panel van, parked): "))
    assert "standing before impact" in van_line
    names = ("A (grey estate)", "B (blue compact)")
    for key, state in zip(names, scenario.pre_impact.states(), strict=True):
        line = next(t for t in legend if t.startswith(f"{key}: "))
        assert f": {state.speed_kmh:.1f} km/h before impact" in line


@pytest.mark.parametrize(("size", "layout"), [((1920, 1080), "columns"), ((320, 240), "rows")])
def test_three_vehicle_legend_keeps_each_vehicle_together(parked, size, layout):
    """A column per vehicle (measured rest above its summary) where that fits the frame,
    else a row per vehicle."""
    scenario, forward, evidence = parked
    renderer = MotionRenderer(scenario, forward, evidence=evidence, size=size, dpi=100)
    renderer.draw(0.0)
    legend = renderer.fig.legends[0]
    canvas = renderer.canvas.get_renderer()
    boxes = {t.get_text(): t.get_window_extent(canvas) for t in legend.get_texts()}
    assert len(boxes) == 6
    rows = set()
    for i, key in enumerate(scenario.names):
        ghost = boxes[f"{key} measured rest"]
        summary = boxes[vehicle_summary(i, scenario, forward)]
        same_column = ghost.x0 == pytest.approx(summary.x0) and ghost.y0 > summary.y0
        same_row = ghost.y0 == pytest.approx(summary.y0) and ghost.x1 < summary.x0
        assert same_column if layout == "columns" else same_row, key
        rows.add(round(ghost.y0))
    assert len(rows) == (1 if layout == "columns" else 3)
    if layout == "columns":
        assert legend.get_window_extent(canvas).width <= size[0]


def test_video_marks_a_secondary_impact_while_it_happens(parked):
    scenario, forward, _ = parked
    t0 = float(forward.motion.trajectory.time_s[len(forward.motion.trajectory.time_s) // 4])
    renderer = MotionRenderer(
        scenario, with_secondary_impacts(forward, secondary(t0, (1, 2))), size=(320, 240), dpi=40
    )
    marker = next(
        line for line in renderer.ax.get_lines() if line.get_gid() == "secondary_impact_0"
    )
    renderer.draw(max(0.0, t0 - 0.1))
    assert not marker.get_visible() and "secondary" not in renderer.label.get_text()
    renderer.draw(t0 + 0.1)
    assert marker.get_visible() and "secondary impact B-van" in renderer.label.get_text()
    renderer.draw(t0 + SECONDARY_MARK_S + 0.1)
    assert not marker.get_visible()


def test_three_vehicle_video_decodes_showing_every_vehicle(parked, tmp_path):
    scenario, forward, evidence = parked
    renderer = MotionRenderer(scenario, forward, evidence=evidence, size=(320, 240), dpi=40)
    path = tmp_path / "three.mp4"
    n = render_video(renderer, path, fps=10, speed=1.0, hold_s=0.2)
    reader = imageio_ffmpeg.read_frames(str(path))
    assert tuple(reader.__next__()["size"]) == (320, 240)
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(240, 320, 3) for f in reader]
    assert len(frames) == n
    renderer.draw(0.0)
    pos, heading = renderer.pose(0.0)
    for i in range(3):
        assert shows_vehicle(frames[0], renderer, pos[i], heading[i], scenario, i, atol=40), i


def test_a_forward_run_of_other_vehicles_is_refused(parked, rear):
    scenario, _, _ = parked
    _, forward = rear
    with pytest.raises(ValueError, match="vehicles"):
        MotionRenderer(scenario, forward, size=(64, 48), dpi=20)
    with pytest.raises(ValueError, match="vehicles"):
        rest_overlay_figure(scenario, forward)


def test_reconstruction_figures_of_three_vehicles(parked, tmp_path):
    """What `reconstruct` writes for a three-vehicle case: both PNGs, the overlay with all."""
    from pymrecon.plot.report import write_reconstruction_figures

    scenario, forward, _ = parked
    best = types.SimpleNamespace(
        impact=scenario.impact, forward=forward, fitness_mm=12.3, values={}, inputs=None
    )
    result = types.SimpleNamespace(
        scenario=scenario,
        best=best,
        logbook=[{"gen": 0, "best": 50.0, "mean": 80.0}, {"gen": 1, "best": 12.3, "mean": 40.0}],
        settings=types.SimpleNamespace(threshold_mm=10.0),
    )
    paths = write_reconstruction_figures(result, tmp_path)
    assert [p.name for p in paths] == ["convergence.png", "rest_overlay.png"]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
