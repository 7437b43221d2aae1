"""Figures and video show the right things in the right places."""

from __future__ import annotations

import subprocess
import sys

import imageio_ffmpeg
import numpy as np
import pytest
from matplotlib.colors import to_rgb

from pymrecon.forward import simulate
from pymrecon.io.scenario_file import load_scenario
from pymrecon.plot.drawing import COLOURS, body_polygon, pose_from_evidence
from pymrecon.plot.figures import convergence_figure, rest_overlay_figure
from pymrecon.plot.report import forward_for_video
from pymrecon.plot.video import MotionRenderer, frame_times, render_video

from .conftest import SCENARIOS


@pytest.fixture(scope="module")
def rear():
    scenario = load_scenario(SCENARIOS / "oblique_rear.toml")
    forward = forward_for_video(scenario, scenario.pre_impact, scenario.impact, fps=30, speed=1.0)
    return scenario, forward


def expected_fill(i, alpha=1.0):
    return 255 * (alpha * np.array(to_rgb(COLOURS[i])) + (1 - alpha))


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
            np.testing.assert_allclose(frame[row, col, :3], expected_fill(i), atol=3)
    # and not where it is not: at the end, vehicle A has left its impact position
    end = renderer.draw(float(tr.time_s[-1])).copy()
    col, row = renderer.pixel(*tr.position_m[0, 0])
    assert np.abs(end[row, col, :3] - expected_fill(0)).max() > 30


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
    np.testing.assert_allclose(frames[k][row, col], expected_fill(1), atol=40)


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
