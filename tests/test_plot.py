"""Figures and video show the right things in the right places."""

from __future__ import annotations

import dataclasses
import io
import math
import subprocess
import sys
import warnings

import imageio_ffmpeg
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from pymrecon.forward import simulate
from pymrecon.io.scenario_file import load_scenario
from pymrecon.model.scenario import RestEvidence
from pymrecon.plot.drawing import (
    NAMED_COLOURS,
    body_polygon,
    pose_from_evidence,
    scale_bar_length,
    vehicle_colours,
)
from pymrecon.plot.figures import convergence_figure, rest_overlay_figure, save_figure
from pymrecon.plot.report import forward_for_video
from pymrecon.plot.video import (
    MotionRenderer,
    VideoError,
    frame_times,
    progress_bar,
    render_video,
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
