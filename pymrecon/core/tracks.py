"""What a candidate's path after impact says against tyre marks and intermediate poses.

Evidence of the motion between impact and rest (a tyre mark on the road, a pose from a
video frame) is held against each simulated candidate through a few numbers about the
path each vehicle took, accumulated while the simulation runs (pymrecon.motion.pymunk:
in the compiled step loop of a batch), with no trajectory kept:

- a *mark* (:class:`Mark`): the path of one point of a vehicle (a wheel, or its CM)
  against a polyline on the road: the arc-length mean of the squared distance of the path
  to the mark (path to mark) and the mean over sample points of the mark of their least
  squared distance to the path (mark to path), and from them an RMS residual (m);
- a *pose* (:class:`Pose`): the closest pass of a vehicle to a position and heading, in
  the metric of the pose's own sigmas, and there the distance (m) and heading difference.

The path of a point is its *tracked points*, the state every :attr:`TrackSpec.stride`
steps (about :data:`TRACK_INTERVAL_S`) from the first step on and the final one (rest, or
the time limit), taken as straight chords between (a vehicle that has not moved since its
last tracked point, at rest, adds nothing and is skipped). :func:`reference` is the readable
numpy version for one candidate from its tracked points, which the compiled accumulators
(:func:`track_step`, :func:`track_rows`) are held to by the tests.

Plain numpy and Numba: scene coordinates, m and rad.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pymrecon.core import jit
from pymrecon.core.jit import njit
from pymrecon.core.tyre_models import source_digest

Vec = NDArray[np.float64]

#: Interval of the tracked points, s (a whole number of steps, at least one). The chords
#: between them cut the corners of a curved path by h^2 k / 8 (h the chord, k the
#: curvature). Against every step (dt 2 ms, 20 candidates of the paper's oblique case,
#: tools/bench_tracks.py): at 0.01 s a mark residual within 0.03 mm, a pose's distance
#: within 0.2 mm and heading 0.02 mrad; at 0.02 s 0.1 mm, 1.1 mm; at 0.05 s 0.7, 4 mm.
TRACK_INTERVAL_S = 0.01
#: Spacing of the sample points along a mark (at most, below MARK_SAMPLES_MAX of them), m.
MARK_SAMPLE_SPACING_M = 0.25
#: The most sample points of one mark (both ends included).
MARK_SAMPLES_MAX = 64

#: Numba caches a function that calls these accumulators (the engine's compiled step
#: loop) watching only its own file: the digest of this one is in the title of the
#: accumulator records, so a change here is compiled anew there.
_TITLE = f"tracks source {source_digest(__file__)}"

#: A mark's running state for one candidate: the last tracked point (x, y) and its squared
#: distance to the mark, the path length and the trapezoid integral of the squared
#: distance along it, the points tracked, and the vehicle's CM and raw heading there.
MARK_STATE = np.dtype(
    [((_TITLE, "x"), np.float64)]
    + [
        (name, np.float64)
        for name in ("y", "d2", "length", "integral", "points", "cx", "cy", "heading")
    ],
    align=True,
)
#: A pose's running state for one candidate: the last tracked CM and raw heading, the
#: points tracked, and at the closest pass so far: the normalised squared distance, the
#: distance (m) and the wrapped heading difference, simulated - target (rad).
POSE_STATE = np.dtype(
    [((_TITLE, "x"), np.float64)]
    + [
        (name, np.float64)
        for name in ("y", "heading", "points", "best", "distance", "heading_diff", "dx", "dy")
    ],
    align=True,
)


def _point(value: ArrayLike, size: int, name: str) -> tuple[float, ...]:
    out = np.asarray(value, dtype=float).reshape(-1)
    if out.shape != (size,) or not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be {size} finite numbers, got {value!r}")
    return tuple(float(v) for v in out)


@dataclass(frozen=True, eq=False)
class Mark:
    """A tyre mark: the road trace of one point of vehicle ``vehicle`` (its index within a
    candidate), ``local_m`` (x, y) in body axes about the CM (a wheel; (0, 0) the CM), as a
    polyline (P >= 2, 2) of scene points. ``partial``: the mark shows only part of the path
    (the residual is then mark to path alone)."""

    vehicle: int
    local_m: tuple[float, float]
    polyline: Vec
    partial: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "local_m", _point(self.local_m, 2, "a mark's local_m"))
        line = np.array(self.polyline, dtype=float)
        if line.ndim != 2 or line.shape[0] < 2 or line.shape[1] != 2:
            raise ValueError(f"a mark's polyline must be (P >= 2, 2), got {line.shape}")
        if not np.all(np.isfinite(line)):
            raise ValueError("a mark's polyline must be finite")
        line.flags.writeable = False
        object.__setattr__(self, "polyline", line)


@dataclass(frozen=True)
class Pose:
    """A pose vehicle ``vehicle`` passed through: ``target`` (x, y, heading rad) with
    sigmas ``sigma_m`` and ``sigma_rad`` (> 0), the metric of its closest pass."""

    vehicle: int
    target: tuple[float, float, float]
    sigma_m: float
    sigma_rad: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "target", _point(self.target, 3, "a pose's target"))
        for name in ("sigma_m", "sigma_rad"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"a pose's {name} must be finite and > 0, got {value!r}")
            object.__setattr__(self, name, value)


def mark_samples(polyline: Vec) -> Vec:
    """Sample points of a mark, uniform in arc length with both ends:
    min(MARK_SAMPLES_MAX, max(2, ceil(L / MARK_SAMPLE_SPACING_M) + 1)) of them."""
    line = np.asarray(polyline, dtype=float)
    cumulative = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    length = float(cumulative[-1])
    count = min(MARK_SAMPLES_MAX, max(2, math.ceil(length / MARK_SAMPLE_SPACING_M) + 1))
    if length == 0.0:
        return np.repeat(line[:1], count, axis=0)
    keep = np.concatenate([[True], np.diff(cumulative) > 0.0])  # np.interp: increasing xp
    s = np.linspace(0.0, length, count)
    return np.stack([np.interp(s, cumulative[keep], line[keep, j]) for j in (0, 1)], axis=1)


def _frozen(*arrays: NDArray[Any]) -> None:
    for a in arrays:
        a.flags.writeable = False


@dataclass(frozen=True, eq=False)
class TrackSpec:
    """What is tracked for every candidate of a batch (the same for all): M marks and Q
    poses of candidates of ``per`` vehicles, every ``stride`` steps. Plain arrays, built
    by :meth:`of`: polylines and sample points concatenated, mark m's vertices
    ``vertices[vertex_start[m]:vertex_start[m + 1]]``, its samples likewise."""

    per: int
    stride: int
    mark_vehicle: NDArray[np.intp]  #: (M,)
    mark_local: Vec  #: (M, 2) body axes about the CM
    mark_partial: NDArray[np.bool_]  #: (M,)
    vertex_start: NDArray[np.intp]  #: (M + 1,)
    vertices: Vec  #: (V, 2) scene
    sample_start: NDArray[np.intp]  #: (M + 1,)
    samples: Vec  #: (S, 2) scene
    pose_vehicle: NDArray[np.intp]  #: (Q,)
    pose_target: Vec  #: (Q, 3) x, y, heading
    pose_sigma: Vec  #: (Q, 2) m, rad

    @classmethod
    def of(
        cls, per: int, dt: float, marks: Sequence[Mark] = (), poses: Sequence[Pose] = ()
    ) -> TrackSpec:
        """The spec of these marks and poses, for candidates of ``per`` vehicles stepped
        at ``dt`` (s): a tracked point every max(1, round(TRACK_INTERVAL_S / dt)) steps."""
        per = int(per)
        if per < 1:
            raise ValueError(f"candidates need at least one vehicle, got per={per}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        for kind, items in (("mark", marks), ("pose", poses)):
            for item in items:
                if not 0 <= item.vehicle < per:
                    raise ValueError(f"a {kind}'s vehicle {item.vehicle} is not in 0..{per - 1}")
        lines = [m.polyline for m in marks]
        samples = [mark_samples(line) for line in lines]

        def starts(parts: list[Vec]) -> NDArray[np.intp]:
            return np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.intp)

        def stack(parts: list[Vec], width: int) -> Vec:
            return np.concatenate(parts) if parts else np.zeros((0, width))

        spec = cls(
            per=per,
            stride=max(1, round(TRACK_INTERVAL_S / dt)),
            mark_vehicle=np.array([m.vehicle for m in marks], dtype=np.intp),
            mark_local=np.array([m.local_m for m in marks], dtype=float).reshape(-1, 2),
            mark_partial=np.array([m.partial for m in marks], dtype=bool),
            vertex_start=starts(lines),
            vertices=stack(lines, 2),
            sample_start=starts(samples),
            samples=stack(samples, 2),
            pose_vehicle=np.array([p.vehicle for p in poses], dtype=np.intp),
            pose_target=np.array([p.target for p in poses], dtype=float).reshape(-1, 3),
            pose_sigma=np.array([(p.sigma_m, p.sigma_rad) for p in poses]).reshape(-1, 2),
        )
        _frozen(*(v for v in vars(spec).values() if isinstance(v, np.ndarray)))
        return spec

    @property
    def marks(self) -> int:
        return len(self.mark_vehicle)

    @property
    def poses(self) -> int:
        return len(self.pose_vehicle)


@dataclass(frozen=True, eq=False)
class TrackResult:
    """One candidate's path against each mark (M) and pose (Q)."""

    #: sqrt(0.5 (path to mark + mark to path)) of the mean squares, or for a partial mark
    #: sqrt(mark to path)
    mark_rms_m: Vec
    mark_path_to_mark_m: Vec  #: RMS distance of the path to the mark (arc-length mean)
    mark_to_path_m: Vec  #: RMS least distance of the mark's sample points to the path
    pose_distance_m: Vec  #: at the closest pass (in the pose's metric): distance
    pose_heading_rad: Vec  #: ... and heading, simulated - target, wrapped to [-pi, pi)
    path_length_m: Vec  #: length of each mark's tracked point's path (its chords)
    pose_offset_m: Vec  #: (Q, 2) at the closest pass: its position - the target's (m)


class Accumulators:
    """The running state of every candidate (k) against a spec: indexed by candidate, not
    by a space's rows, so rows may leave and move (pymrecon.core.kernel.remove_rows)."""

    def __init__(self, spec: TrackSpec, candidates: int) -> None:
        self.spec = spec
        self.marks = np.zeros((candidates, spec.marks), dtype=MARK_STATE)
        self.sample_min = np.full((candidates, len(spec.samples)), np.inf)
        self.poses = np.zeros((candidates, spec.poses), dtype=POSE_STATE)
        self.poses["best"] = np.inf
        self._samples = np.ascontiguousarray(spec.samples.T)  # (2, S): x, then y

    def args(
        self,
        columns: NDArray[np.intp],
        order: NDArray[np.intp],
        candidate: NDArray[np.intp],
        offsets: Vec,
    ) -> tuple[Any, ...]:
        """The arguments of :func:`track_step` and :func:`track_rows` after ``raw``, for a
        space whose row i is body ``order[i]`` of candidate ``candidate[i]`` (x, y, angle
        at ``columns[0:3]`` of ``raw``), candidate c's cell at ``offsets[c]`` (k, 2)."""
        s = self.spec
        args = (
            columns,
            order,
            candidate,
            np.ascontiguousarray(offsets, dtype=float),
            s.per,
            s.stride,
            s.mark_vehicle,
            s.mark_local,
            s.vertex_start,
            s.vertices,
            s.sample_start,
            self._samples,
            s.pose_vehicle,
            s.pose_target,
            s.pose_sigma,
            jit.writable_records(self.marks),
            self.sample_min,
            jit.writable_records(self.poses),
        )
        assert args[_STRIDE] is s.stride
        return args

    def results(self) -> list[TrackResult]:
        """Every candidate's result, in order (each needs its final point tracked first).
        One pass over all of them (a candidate's numbers do not depend on the others)."""
        st = self.marks
        length = st["length"]
        with np.errstate(invalid="ignore", divide="ignore"):
            path_ms = np.where(length > 0.0, st["integral"] / length, st["d2"])
        mark_ms = _sample_means(self.sample_min, self.spec.sample_start)
        return _results(
            self.spec, path_ms, mark_ms, length, self.poses["distance"],
            self.poses["heading_diff"], np.stack([self.poses["dx"], self.poses["dy"]], axis=-1),
        )  # fmt: skip


@njit(cache=True, nogil=True)
def _sample_means(sample_min: NDArray[np.float64], start: NDArray[np.intp]) -> Vec:
    """(k, M) mean of each mark's samples, each summed in order (the same whatever k)."""
    out = np.empty((sample_min.shape[0], start.shape[0] - 1))
    for c in range(sample_min.shape[0]):
        for m in range(start.shape[0] - 1):
            total = 0.0
            for s in range(start[m], start[m + 1]):
                total += sample_min[c, s]
            out[c, m] = total / (start[m + 1] - start[m])
    return out


def _results(
    spec: TrackSpec,
    path_ms: Vec,
    mark_ms: Vec,
    length: Vec,
    distance: Vec,
    heading: Vec,
    offset: Vec,
) -> list[TrackResult]:
    """Results of k candidates from (k, M) mean squares and lengths, (k, Q) pose numbers
    and (k, Q, 2) pose offsets."""
    partial = spec.mark_partial[None, :]
    columns = {
        "mark_rms_m": np.where(partial, np.sqrt(mark_ms), np.sqrt(0.5 * (path_ms + mark_ms))),
        "mark_path_to_mark_m": np.sqrt(path_ms),
        "mark_to_path_m": np.sqrt(mark_ms),
        "pose_distance_m": np.array(distance, dtype=float),
        "pose_heading_rad": np.array(heading, dtype=float),
        "path_length_m": np.array(length, dtype=float),
        "pose_offset_m": np.array(offset, dtype=float).reshape(len(length), -1, 2),
    }
    _frozen(*columns.values())  # each result's arrays are read-only rows of these
    rows = zip(*columns.values(), strict=True)
    return [TrackResult(*row) for row in rows]


# --- the compiled accumulators ---------------------------------------------------------


@njit(cache=True, nogil=True)
def wrap_to_pi(angle: float) -> float:
    """angle wrapped to [-pi, pi)."""
    return angle - 2.0 * np.pi * np.floor((angle + np.pi) / (2.0 * np.pi))


@njit(cache=True, nogil=True)
def segment_d2(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Squared distance of point p to the segment a-b (a point when a == b)."""
    dx, dy = bx - ax, by - ay
    ex, ey = px - ax, py - ay
    length2 = dx * dx + dy * dy
    if length2 > 0.0:
        t = min(1.0, max(0.0, (ex * dx + ey * dy) / length2))
        ex -= t * dx
        ey -= t * dy
    return ex * ex + ey * ey


@njit(cache=True, nogil=True)
def _track(
    raw: NDArray[np.float64],
    rows: NDArray[np.intp],
    every_row: bool,
    columns: NDArray[np.intp],
    order: NDArray[np.intp],
    candidate: NDArray[np.intp],
    offsets: NDArray[np.float64],
    per: int,
    mark_vehicle: NDArray[np.intp],
    mark_local: NDArray[np.float64],
    vertex_start: NDArray[np.intp],
    vertices: NDArray[np.float64],
    sample_start: NDArray[np.intp],
    samples: NDArray[np.float64],
    pose_vehicle: NDArray[np.intp],
    pose_target: NDArray[np.float64],
    pose_sigma: NDArray[np.float64],
    marks: NDArray[Any],
    sample_min: NDArray[np.float64],
    poses: NDArray[Any],
) -> None:
    """Rows ``rows`` of ``raw`` (or every row) as the next tracked point of their
    candidates' marks and poses (``samples`` (2, S): the x, then the y of the spec's).
    A vehicle that has not moved since its last tracked point (at rest) is skipped: the
    chord would have no length and change nothing. One loop over the rows, the work of
    each written out in it (a function called a row costs Numba the reference counts of
    its arrays)."""
    count = raw.shape[0] if every_row else rows.shape[0]
    for j in range(count):
        i = j if every_row else rows[j]
        c = candidate[i]
        vehicle = order[i] - c * per
        cx = raw[i, columns[0]] - offsets[c, 0]
        cy = raw[i, columns[1]] - offsets[c, 1]
        heading = raw[i, columns[2]]
        for m in range(mark_vehicle.shape[0]):
            if mark_vehicle[m] != vehicle:
                continue
            st = marks[c, m]
            if st.points > 0.0 and cx == st.cx and cy == st.cy and heading == st.heading:
                continue  # not moved (at rest): the point adds nothing
            cos, sin = np.cos(heading), np.sin(heading)
            x = cx + cos * mark_local[m, 0] - sin * mark_local[m, 1]
            y = cy + sin * mark_local[m, 0] + cos * mark_local[m, 1]
            d2 = np.inf
            for v in range(vertex_start[m], vertex_start[m + 1] - 1):
                d2 = min(d2, segment_d2(x, y, vertices[v, 0], vertices[v, 1],
                                        vertices[v + 1, 0], vertices[v + 1, 1]))  # fmt: skip
            if st.points == 0.0:  # the first point: a chord of no length
                px, py, pd2 = x, y, d2
            else:
                px, py, pd2 = st.x, st.y, st.d2
            dx, dy = x - px, y - py
            chord2 = dx * dx + dy * dy
            chord = np.sqrt(chord2)
            st.length += chord
            st.integral += 0.5 * (pd2 + d2) * chord
            inverse = 1.0 / chord2 if chord2 > 0.0 else 0.0
            sx, sy, least = samples[0], samples[1], sample_min[c]
            for s in range(sample_start[m], sample_start[m + 1]):  # segment_d2, written out
                ex, ey = sx[s] - px, sy[s] - py
                t = min(1.0, max(0.0, (ex * dx + ey * dy) * inverse))
                ex -= t * dx
                ey -= t * dy
                d2s = ex * ex + ey * ey
                if d2s < least[s]:
                    least[s] = d2s
            st.x, st.y, st.d2 = x, y, d2
            st.cx, st.cy, st.heading = cx, cy, heading
            st.points += 1.0
        for q in range(pose_vehicle.shape[0]):
            if pose_vehicle[q] != vehicle:
                continue
            st = poses[c, q]
            if st.points > 0.0 and cx == st.x and cy == st.y and heading == st.heading:
                continue  # not moved
            if st.points == 0.0:
                px, py, ph = cx, cy, heading
            else:
                px, py, ph = st.x, st.y, st.heading
            wm = 1.0 / (pose_sigma[q, 0] * pose_sigma[q, 0])
            wr = 1.0 / (pose_sigma[q, 1] * pose_sigma[q, 1])
            ax, ay = px - pose_target[q, 0], py - pose_target[q, 1]
            bx, by = cx - px, cy - py
            a = wrap_to_pi(ph - pose_target[q, 2])
            b = heading - ph
            den = (bx * bx + by * by) * wm + b * b * wr
            t = 0.0
            if den > 0.0:
                t = min(1.0, max(0.0, -((ax * bx + ay * by) * wm + a * b * wr) / den))
            ex, ey, e = ax + t * bx, ay + t * by, a + t * b
            d2 = ex * ex + ey * ey
            value = d2 * wm + e * e * wr
            if value < st.best:
                st.best = value
                st.distance = np.sqrt(d2)
                st.heading_diff = wrap_to_pi(e)
                st.dx, st.dy = ex, ey
            st.x, st.y, st.heading = cx, cy, heading
            st.points += 1.0


#: Where the stride is in :meth:`Accumulators.args`.
_STRIDE = 5


@njit(cache=True, nogil=True, inline="always")
def due(step: int, args: tuple) -> bool:  # type: ignore[type-arg]
    """Whether :func:`track_step` tracks at ``step`` (``args``: :meth:`Accumulators.args`).
    Inlined where called: a loop that asks first calls track_step only when due (a call
    with the arrays costs Numba their reference counts, some 0.3 us)."""
    return step % args[_STRIDE] == 0


@njit(cache=True, nogil=True)
def track_step(
    step: int,
    raw: NDArray[np.float64],
    columns: NDArray[np.intp],
    order: NDArray[np.intp],
    candidate: NDArray[np.intp],
    offsets: NDArray[np.float64],
    per: int,
    stride: int,
    mark_vehicle: NDArray[np.intp],
    mark_local: NDArray[np.float64],
    vertex_start: NDArray[np.intp],
    vertices: NDArray[np.float64],
    sample_start: NDArray[np.intp],
    samples: NDArray[np.float64],
    pose_vehicle: NDArray[np.intp],
    pose_target: NDArray[np.float64],
    pose_sigma: NDArray[np.float64],
    marks: NDArray[Any],
    sample_min: NDArray[np.float64],
    poses: NDArray[Any],
) -> None:
    """At a step that is a multiple of ``stride``: every row of ``raw`` (the state read at
    ``step``; row i is body ``order[i]``, vehicle ``order[i] - candidate[i] * per`` of
    candidate ``candidate[i]``, x, y, angle at ``columns[0:3]``, about ``offsets[c]``) as
    its candidate's next tracked point. The arguments after ``raw`` are
    :meth:`Accumulators.args`."""
    if step % stride == 0:
        _track(raw, columns[:0], True, columns, order, candidate, offsets, per,
               mark_vehicle, mark_local, vertex_start, vertices, sample_start, samples,
               pose_vehicle, pose_target, pose_sigma, marks, sample_min, poses)  # fmt: skip


@njit(cache=True, nogil=True)
def track_rows(
    rows: NDArray[np.intp],
    raw: NDArray[np.float64],
    columns: NDArray[np.intp],
    order: NDArray[np.intp],
    candidate: NDArray[np.intp],
    offsets: NDArray[np.float64],
    per: int,
    stride: int,
    mark_vehicle: NDArray[np.intp],
    mark_local: NDArray[np.float64],
    vertex_start: NDArray[np.intp],
    vertices: NDArray[np.float64],
    sample_start: NDArray[np.intp],
    samples: NDArray[np.float64],
    pose_vehicle: NDArray[np.intp],
    pose_target: NDArray[np.float64],
    pose_sigma: NDArray[np.float64],
    marks: NDArray[Any],
    sample_min: NDArray[np.float64],
    poses: NDArray[Any],
) -> None:
    """These rows as their candidates' next tracked point, whatever the step: the final
    state of candidates that finished (at rest, or at the time limit), so that a path
    ends where its candidate rests. A point tracked twice adds a chord of no length, which
    changes nothing. Arguments as :func:`track_step`'s."""
    _track(raw, rows, False, columns, order, candidate, offsets, per, mark_vehicle,
           mark_local, vertex_start, vertices, sample_start, samples, pose_vehicle,
           pose_target, pose_sigma, marks, sample_min, poses)  # fmt: skip


# --- the readable reference ------------------------------------------------------------


def _segments_d2(points: Vec, a: Vec, b: Vec) -> Vec:
    """(P, S) squared distances of points (P, 2) to segments a-b (S, 2 each)."""
    d = b - a
    e = points[:, None, :] - a[None, :, :]
    length2 = np.sum(d * d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(length2 > 0.0, np.sum(e * d, axis=2) / length2, 0.0)
    t = np.clip(t, 0.0, 1.0)
    r = e - t[..., None] * d
    return np.sum(r * r, axis=2)


def reference(spec: TrackSpec, positions: ArrayLike, headings: ArrayLike) -> TrackResult:
    """One candidate's result from its tracked points, in numpy: CM positions (T, per, 2)
    and raw (unwrapped) headings (T, per), in the order tracked (the final state last)."""
    pos = np.asarray(positions, dtype=float)
    heading = np.asarray(headings, dtype=float)
    path_ms, mark_ms, length = [], [], []
    for m in range(spec.marks):
        v = spec.mark_vehicle[m]
        lx, ly = spec.mark_local[m]
        c, s = np.cos(heading[:, v]), np.sin(heading[:, v])
        p = pos[:, v] + np.stack([c * lx - s * ly, s * lx + c * ly], axis=1)  # (T, 2)
        line = spec.vertices[spec.vertex_start[m] : spec.vertex_start[m + 1]]
        d2 = _segments_d2(p, line[:-1], line[1:]).min(axis=1)
        chords = np.hypot(*np.diff(p, axis=0).T)
        total = float(np.sum(chords))
        trapezoid = float(np.sum(0.5 * (d2[:-1] + d2[1:]) * chords))
        path_ms.append(trapezoid / total if total > 0.0 else float(d2[-1]))
        samples = spec.samples[spec.sample_start[m] : spec.sample_start[m + 1]]
        prev = np.concatenate([p[:1], p[:-1]])  # the first point: a chord of no length
        mark_ms.append(float(_segments_d2(samples, prev, p).min(axis=1).mean()))
        length.append(total)
    distance, heading_diff, offset = [], [], []
    for q in range(spec.poses):
        v = spec.pose_vehicle[q]
        tx, ty, th = spec.pose_target[q]
        wm, wr = 1.0 / spec.pose_sigma[q] ** 2
        cur, h = pos[:, v], heading[:, v]
        prev, ph = np.concatenate([cur[:1], cur[:-1]]), np.concatenate([h[:1], h[:-1]])
        big_a, big_b = prev - (tx, ty), cur - prev
        a = _wrap(ph - th)
        b = h - ph
        den = np.sum(big_b * big_b, axis=1) * wm + b * b * wr
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(den > 0.0, -(np.sum(big_a * big_b, axis=1) * wm + a * b * wr) / den, 0.0)
        t = np.clip(t, 0.0, 1.0)
        e_pos = big_a + t[:, None] * big_b
        e = a + t * b
        d2 = np.sum(e_pos * e_pos, axis=1)
        best = int(np.argmin(d2 * wm + e * e * wr))  # the first of equal ones
        distance.append(math.sqrt(d2[best]))
        heading_diff.append(float(_wrap(e[best])))
        offset.append(e_pos[best].tolist())
    return _results(
        spec, np.array([path_ms]).reshape(1, -1), np.array([mark_ms]).reshape(1, -1),
        np.array([length]).reshape(1, -1), np.array([distance]).reshape(1, -1),
        np.array([heading_diff]).reshape(1, -1), np.array([offset]).reshape(1, -1, 2),
    )[0]  # fmt: skip


def _wrap(angle: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(angle, dtype=float)
    return a - 2.0 * np.pi * np.floor((a + np.pi) / (2.0 * np.pi))
