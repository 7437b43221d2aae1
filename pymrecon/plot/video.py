"""Offline rendering of the post-impact motion to MP4 (or GIF).

Frames are drawn with matplotlib on one Figure (Agg) whose artists are created once and
moved each frame (fixed axes, no per-frame rebuild), and piped to the ffmpeg binary that
the imageio-ffmpeg package ships, so no system ffmpeg is needed.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon
from numpy.typing import NDArray

from pymrecon.forward import ForwardResult
from pymrecon.plot.drawing import (
    COLOURS,
    LIGHT_COLOURS,
    WHEEL_COLOUR,
    body_polygon,
    pose_from_evidence,
    wheel_polygons,
)
from pymrecon.scenario import VEHICLE_KEYS, RestEvidence, Scenario


class MotionRenderer:
    """Draws the motion of a forward result at any time ``t`` (s) into an RGBA array."""

    def __init__(
        self,
        scenario: Scenario,
        forward: ForwardResult,
        evidence: tuple[RestEvidence, RestEvidence] | None = None,
        size: tuple[int, int] = (1280, 720),
        dpi: int = 100,
        title: str = "",
    ) -> None:
        if forward.motion is None:
            raise ValueError("an infeasible impact has no motion to render")
        width, height = size
        if width % 2 or height % 2:
            raise ValueError("video width and height must be even")
        self.size = size
        self.vehicles = scenario.vehicles
        self.motion = forward.motion
        tr = forward.motion.trajectory
        self.times = tr.time_s
        self.positions = tr.position_m
        self.headings = tr.heading_rad
        self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_axes((0.06, 0.08, 0.92, 0.86))
        self.ax = ax
        evidence = evidence if evidence is not None else scenario.evidence
        # fixed limits: everything any frame will show, and the measured rest outlines
        points = [
            body_polygon(v, self.positions[f, i], self.headings[f, i])
            for f in range(len(self.times))
            for i, v in enumerate(self.vehicles)
        ]
        if evidence is not None:
            for i, v in enumerate(self.vehicles):
                cm, heading = pose_from_evidence(v, evidence[i])
                outline = body_polygon(v, cm, heading)
                points.append(outline)
                ax.add_patch(
                    Polygon(
                        outline,
                        closed=True,
                        facecolor=LIGHT_COLOURS[i],
                        edgecolor=LIGHT_COLOURS[i],
                        alpha=0.6,
                        lw=1.5,
                        zorder=1,
                        label=f"{VEHICLE_KEYS[i]} measured rest",
                    )
                )
        allp = np.concatenate(points)
        lo, hi = allp.min(axis=0) - 1.5, allp.max(axis=0) + 1.5
        # widen the shorter side so one metre is as many pixels across as up
        box_aspect = (0.92 * width) / (0.86 * height)
        centre, span = 0.5 * (lo + hi), hi - lo
        span = np.maximum(span, [span[1] * box_aspect, span[0] / box_aspect])
        lo, hi = centre - 0.5 * span, centre + 0.5 * span
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("X (m)")
        ax.set_ylabel("Y (m)")
        ax.grid(True, alpha=0.3)
        ax.set_title(title or (scenario.name or "post-impact motion"))
        self.bodies = []
        self.wheels = []
        self.paths = []
        for i, v in enumerate(self.vehicles):
            body = Polygon(
                body_polygon(v, self.positions[0, i], self.headings[0, i]),
                closed=True,
                facecolor=COLOURS[i],
                edgecolor="k",
                lw=1.0,
                zorder=3,
                label=f"{VEHICLE_KEYS[i]} simulated",
            )
            ax.add_patch(body)
            self.bodies.append(body)
            wheels = []
            for w in wheel_polygons(v, self.positions[0, i], self.headings[0, i]):
                patch = Polygon(w, closed=True, facecolor=WHEEL_COLOUR, edgecolor="none", zorder=4)
                ax.add_patch(patch)
                wheels.append(patch)
            self.wheels.append(wheels)
            (line,) = ax.plot([], [], "-", color=COLOURS[i], lw=1.0, alpha=0.7, zorder=2)
            self.paths.append(line)
        self.label = ax.text(
            0.01,
            0.98,
            "",
            transform=ax.transAxes,
            va="top",
            ha="left",
            fontsize=14,
            family="monospace",
            zorder=6,
        )
        ax.legend(loc="upper right", fontsize=9)

    def pose(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """CM positions (N, 2) and headings (N,) at time t, interpolated between records."""
        t = min(max(t, float(self.times[0])), float(self.times[-1]))
        pos = np.stack(
            [
                np.stack([np.interp(t, self.times, self.positions[:, i, k]) for k in (0, 1)])
                for i in range(len(self.vehicles))
            ]
        )
        heading = np.array(
            [np.interp(t, self.times, self.headings[:, i]) for i in range(len(self.vehicles))]
        )
        return pos, heading

    def draw(self, t: float) -> NDArray[np.uint8]:
        """The frame at time t as an (height, width, 4) RGBA array (a view; copy to keep)."""
        pos, heading = self.pose(t)
        upto = self.times <= t
        for i, v in enumerate(self.vehicles):
            self.bodies[i].set_xy(body_polygon(v, pos[i], heading[i]))
            for patch, w in zip(self.wheels[i], wheel_polygons(v, pos[i], heading[i]), strict=True):
                patch.set_xy(w)
            path = np.vstack([self.positions[upto, i], pos[i][None, :]])
            self.paths[i].set_data(path[:, 0], path[:, 1])
        self.label.set_text(f"t = {t:5.2f} s")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())

    def pixel(self, x: float, y: float) -> tuple[int, int]:
        """(column, row) of the frame pixel that shows global point (x, y)."""
        px, py = self.ax.transData.transform((x, y))
        return math.floor(px), math.floor(self.size[1] - py)


def frame_times(
    end_time_s: float, fps: float, speed: float, hold_s: float = 1.0
) -> NDArray[np.float64]:
    """Simulated times of the frames: real-time factor ``speed``, then the rest held."""
    n_motion = math.ceil(end_time_s * fps / speed - 1e-9) + 1
    n_hold = math.ceil(hold_s * fps)
    t = np.arange(n_motion) * speed / fps
    t[-1] = min(t[-1], end_time_s)
    return np.concatenate([t, np.full(n_hold, end_time_s)])


def render_video(
    renderer: MotionRenderer,
    path: str | os.PathLike[str],
    fps: float = 30.0,
    speed: float = 1.0,
    gif: bool = False,
    hold_s: float = 1.0,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Encode the motion to ``path`` (MP4, H.264; or GIF); returns the number of frames.

    Written to a temporary file beside ``path`` and renamed when complete.
    """
    import imageio_ffmpeg

    if fps <= 0 or speed <= 0:
        raise ValueError("fps and speed must be positive")
    times = frame_times(renderer.motion.end_time_s, fps, speed, hold_s)
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{target.stem}.", suffix=target.suffix, dir=target.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        if gif:
            writer = imageio_ffmpeg.write_frames(
                str(tmp),
                renderer.size,
                pix_fmt_in="rgba",
                pix_fmt_out="pal8",
                fps=fps,
                codec="gif",
                macro_block_size=1,
                output_params=["-filter_complex", "split[a][b];[a]palettegen[p];[b][p]paletteuse"],
            )
        else:
            writer = imageio_ffmpeg.write_frames(
                str(tmp),
                renderer.size,
                pix_fmt_in="rgba",
                fps=fps,
                codec="libx264",
                quality=8,
                macro_block_size=2,
            )
        writer.send(None)
        try:
            for k, t in enumerate(times):
                writer.send(renderer.draw(float(t)).tobytes())
                if progress is not None:
                    progress(k + 1, len(times))
        finally:
            writer.close()
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return len(times)


def progress_bar(stream=sys.stderr) -> Callable[[int, int], None]:
    """A one-line text progress bar."""

    def show(done: int, total: int) -> None:
        if done != total and done % max(1, total // 50):
            return
        width = 30
        filled = int(width * done / total)
        stream.write(f"\rrendering [{'#' * filled}{'.' * (width - filled)}] {done}/{total} frames")
        if done == total:
            stream.write("\n")
        stream.flush()

    return show
