"""Tyre marks and poses against the path after impact (pymrecon.core.tracks): closed forms
of a straight slide, the compiled accumulators against the numpy reference, and the
batched path against the one-candidate path, whatever the batch and the fast paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pymrecon.core import tracks
from pymrecon.core.tracks import Mark, Pose, TrackSpec, mark_samples, reference
from pymrecon.forward import body_starts
from pymrecon.model.scenario import Scene, SimulationSettings
from pymrecon.motion.pymunk import chipmunk
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.motion.pymunk.engine import BodyStart, simulate_motion
from pymrecon.physics.crash import collide

from .conftest import make_car
from .test_batch import random_candidates

SCENE = Scene(mu=0.7, g_mps2=9.81)
DT = 0.002
STRIDE = max(1, round(tracks.TRACK_INTERVAL_S / DT))
#: a frame at every tracked step (and the last): the trajectory is the tracked points
TRACKED_FRAMES = SimulationSettings(dt_s=DT, frame_rate_hz=1.0 / (STRIDE * DT))
CAR = make_car(drag_cx=0.0, drag_cy=0.0, yaw_moment_cmz=0.0)
WHEEL_FL = tuple(CAR.wheels_local()[0])


def line(*points):
    return np.array(points, dtype=float)


# --- a straight slide to rest along x --------------------------------------------------


@pytest.fixture(scope="module")
def slide():
    """A car sliding on locked wheels along x from the origin: exactly straight (y and the
    heading stay 0), coming to rest at x = L between two tracked steps."""
    start = [BodyStart(CAR, np.zeros(2), 0.0, np.array([14.0, 0.0]), 0.0)]
    m = simulate_motion(start, SCENE, TRACKED_FRAMES)
    assert np.all(m.trajectory.position_m[:, 0, 1] == 0.0) and np.all(m.rest_heading_rad == 0)
    assert m.steps % STRIDE != 0  # so the path's last point is the rest, not a tracked step
    return start, float(m.rest_position_m[0, 0])


def tracked(start, marks=(), poses=()):
    spec = TrackSpec.of(len(start), DT, marks, poses)
    return spec, simulate_motion(start, SCENE, TRACKED_FRAMES, tracks=spec).tracks


def test_a_mark_on_the_path_has_no_residual_and_the_path_its_length(slide):
    start, length = slide
    _, r = tracked(start, [Mark(0, (0, 0), line((0, 0), (length, 0)))])
    assert r.mark_rms_m[0] < 1e-9 and r.mark_path_to_mark_m[0] < 1e-9
    assert r.mark_to_path_m[0] < 1e-9
    assert r.path_length_m[0] == pytest.approx(length, rel=1e-12)


def test_a_mark_beside_the_path_gives_its_offset_both_ways(slide):
    start, length = slide
    d = 0.4
    wx, wy = WHEEL_FL
    marks = [
        Mark(0, (0, 0), line((0, d), (0.5 * length, d), (length, d))),
        Mark(0, WHEEL_FL, line((wx, wy - d), (length + wx, wy - d))),  # the wheel's, right
    ]
    _, r = tracked(start, marks)
    for got in (r.mark_rms_m, r.mark_path_to_mark_m, r.mark_to_path_m):
        np.testing.assert_allclose(got, d, rtol=1e-9)


def test_a_mark_of_part_of_the_path(slide):
    """A mark of the first half: the path beyond it is at distance s - L/2 from its end,
    a mean square of (L/2)^3 / 3 / L = L^2 / 24 over the path (trapezoids on chords of
    at most 0.14 m); every sample of the mark lies on the path. A partial mark is judged
    by mark to path alone."""
    start, length = slide
    half = line((0, 0), (0.5 * length, 0))
    _, r = tracked(start, [Mark(0, (0, 0), half), Mark(0, (0, 0), half, partial=True)])
    assert r.mark_path_to_mark_m == pytest.approx([length / math.sqrt(24)] * 2, rel=1e-3)
    assert np.all(r.mark_to_path_m < 1e-9)
    assert r.mark_rms_m[0] == pytest.approx(length / math.sqrt(48), rel=1e-3)
    assert r.mark_rms_m[1] < 1e-9


def test_a_path_that_overshoots_the_mark_or_stops_short_of_it(slide):
    """Overshoot by 0.2 L: mean square (0.2 L)^3 / 3 / L along the path. Stopping short of
    a mark 1.2 L long: its samples beyond the rest are their distance to it, exactly (the
    rest is the path's last point, not the last tracked step before it)."""
    start, length = slide
    long = line((0, 0), (1.2 * length, 0))
    short = line((0, 0), (0.8 * length, 0))
    spec, r = tracked(start, [Mark(0, (0, 0), short), Mark(0, (0, 0), long)])
    assert r.mark_path_to_mark_m[0] == pytest.approx(math.sqrt(0.2**3 / 3) * length, rel=1e-3)
    assert r.mark_to_path_m[0] < 1e-9 and r.mark_path_to_mark_m[1] < 1e-9
    beyond = np.maximum(mark_samples(long)[:, 0] - length, 0.0)
    assert r.mark_to_path_m[1] == pytest.approx(math.sqrt(np.mean(beyond**2)), rel=1e-9)
    counts = [min(64, math.ceil(f * length / 0.25) + 1) for f in (0.8, 1.2)]
    assert np.diff(spec.sample_start).tolist() == counts


def test_poses_on_beside_and_beyond_the_path(slide):
    start, length = slide
    poses = [
        Pose(0, (length / 3, 0.0, 0.0), 0.1, 0.05),  # passed through
        Pose(0, (length / 3, 0.3, 0.0), 0.1, 0.05),  # 0.3 m to the left
        Pose(0, (length / 2, 0.0, 0.1), 0.1, 0.05),  # turned 0.1 rad more than the car
        Pose(0, (length + 1.0, 0.0, 2 * math.pi), 0.1, 0.05),  # beyond the rest, 2 pi
    ]
    _, r = tracked(start, (), poses)
    np.testing.assert_allclose(r.pose_distance_m, [0.0, 0.3, 0.0, 1.0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(r.pose_heading_rad, [0.0, 0.0, -0.1, 0.0], rtol=1e-9, atol=1e-12)
    # the signed offset of the closest pass from the pose (the vehicle slides along +x)
    np.testing.assert_allclose(
        r.pose_offset_m, [[0.0, 0.0], [0.0, -0.3], [0.0, 0.0], [-1.0, 0.0]], atol=1e-9
    )
    np.testing.assert_allclose(np.hypot(*r.pose_offset_m.T), r.pose_distance_m, atol=1e-12)


# --- against the reference, and the paths through the engine ---------------------------


@pytest.fixture(scope="module")
def oblique():
    """Two-vehicle candidates of the paper's oblique case (spinning, a few with later
    contacts) and a spec of wheel and CM marks (partial, and of several segments) and
    poses, about the truth's paths."""
    scenario, problem, vectors = random_candidates("oblique_lateral", 16, seed=3, spread=0.04)
    vectors[0] = problem.space.encode(scenario.pre_impact, scenario.impact).tolist()
    cases = []
    for v in vectors:
        pre, impact = problem.space.decode(v)
        crash = collide(scenario.vehicles, pre, impact)
        if crash.feasible:
            starts = body_starts(scenario.vehicles, crash)
            cases.append((starts, impact.restitution, impact.secondary_friction))
    assert len(cases) >= 12
    rng = np.random.default_rng(3)
    truth = simulate_motion(cases[0][0], scenario.scene, TRACKED_FRAMES)
    pos, heading = truth.trajectory.position_m, truth.trajectory.heading_rad
    a_wheel = tuple(scenario.vehicles[0].wheels_local()[0])
    c, s = np.cos(heading[:, 0]), np.sin(heading[:, 0])
    wx, wy = a_wheel
    wheel = pos[:, 0] + np.stack([c * wx - s * wy, s * wx + c * wy], axis=1)
    pick = np.linspace(0, len(pos) - 1, 9).round().astype(int)
    marks = [
        Mark(0, a_wheel, wheel[pick] + rng.normal(0, 0.05, (9, 2))),
        Mark(1, (0.0, 0.0), pos[pick[:5], 1] + (0.3, -0.2), partial=True),
        Mark(1, (-1.5, -0.73), line((0, 0), (3, 1))),
    ]
    mid = len(pos) // 2
    poses = [
        Pose(0, (*pos[mid, 0] + 0.1, heading[mid, 0] + 0.2), 0.2, 0.05),
        Pose(1, (*pos[mid // 2, 1], heading[mid // 2, 1] - 7.0), 0.1, 0.1),
    ]
    return scenario, cases, TrackSpec.of(2, DT, marks, poses)


def motions(scenario, cases, spec):
    return [
        simulate_motion(st, scenario.scene, TRACKED_FRAMES, contact_restitution=e,
                        contact_friction=f, tracks=spec)
        for st, e, f in cases
    ]  # fmt: skip


def batched(scenario, cases, spec, settings=TRACKED_FRAMES):
    return simulate_many(
        [c[0] for c in cases],
        scenario.scene,
        settings,
        contact_restitution=[c[1] for c in cases],
        contact_friction=[c[2] for c in cases],
        tracks=spec,
    )


def as_lists(result):
    return [getattr(result, f).tolist() for f in result.__dataclass_fields__]


def test_the_compiled_accumulators_agree_with_the_reference(oblique):
    """The one-candidate path's frames at every tracked step are the tracked points."""
    scenario, cases, spec = oblique
    for m in motions(scenario, cases[:6], spec):
        want = reference(spec, m.trajectory.position_m, m.trajectory.heading_rad)
        for got, ref in zip(as_lists(m.tracks), as_lists(want), strict=True):
            np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
        assert np.all(np.abs(m.tracks.pose_heading_rad) < math.pi)


def test_batched_tracks_agree_with_the_one_candidate_path(oblique):
    """To rounding: positions about a cell's origin near 2^20 m resolve 2^-32 m, so the
    batched path is not the one-candidate path bit for bit (nor are its rests)."""
    scenario, cases, spec = oblique
    singles = motions(scenario, cases, spec)
    many = batched(scenario, cases, spec)
    assert len({b.end_time_s for b in many}) > 3  # candidates leave at many steps
    for one, b in zip(singles, many, strict=True):
        for got, want in zip(as_lists(b.tracks), as_lists(one.tracks), strict=True):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-8)


def test_a_candidates_tracks_do_not_depend_on_the_batch(oblique):
    """Bit for bit alone, among others and in another order, for candidates with no later
    vehicle contact (with one, Chipmunk's contact order may change the last bits)."""
    scenario, cases, spec = oblique
    clean = [
        i for i, m in enumerate(motions(scenario, cases, None)) if not m.secondary_contact_times_s
    ]
    assert len(clean) >= 4
    whole = batched(scenario, cases, spec)
    reverse = batched(scenario, cases[::-1], spec)[::-1]
    for i in clean:
        alone = batched(scenario, [cases[i]], spec)[0]
        assert as_lists(whole[i].tracks) == as_lists(alone.tracks) == as_lists(reverse[i].tracks)


def test_no_tracks_leaves_the_rests_unchanged(oblique):
    scenario, cases, spec = oblique
    with_tracks = batched(scenario, cases, spec)
    without = batched(scenario, cases, None)
    assert all(b.tracks is None for b in without)
    for a, b in zip(with_tracks, without, strict=True):
        assert a.rest_position_m.tolist() == b.rest_position_m.tolist()
        assert a.rest_heading_rad.tolist() == b.rest_heading_rad.tolist()
        assert a.end_time_s == b.end_time_s
    single = simulate_motion(cases[1][0], scenario.scene, TRACKED_FRAMES, tracks=spec)
    plain = simulate_motion(cases[1][0], scenario.scene, TRACKED_FRAMES)
    assert plain.tracks is None
    assert single.trajectory.position_m.tolist() == plain.trajectory.position_m.tolist()


@pytest.mark.parametrize(
    "fallback",
    [
        {"compiled_loop_ok": False},  # the step loop in Python
        {"direct_ok": False, "compiled_loop_ok": False, "removal_mirrored": False},
    ],
)
def test_the_python_loop_tracks_as_the_compiled_loop(monkeypatch, oblique, fallback):
    scenario, cases, spec = oblique
    fast = [as_lists(b.tracks) for b in batched(scenario, cases, spec)]
    for name, value in fallback.items():
        monkeypatch.setattr(chipmunk, name, lambda value=value: value)
    assert [as_lists(b.tracks) for b in batched(scenario, cases, spec)] == fast


def test_specs_are_checked_and_sampled():
    assert len(mark_samples(line((0, 0), (10, 0)))) == 41
    assert len(mark_samples(line((0, 0), (100, 0), (100, 100)))) == tracks.MARK_SAMPLES_MAX
    assert mark_samples(line((0, 0), (0.1, 0))).tolist() == [[0, 0], [0.1, 0]]
    bend = mark_samples(line((0, 0), (1, 0), (1, 0), (1, 1)))  # a repeated vertex
    steps = np.arange(5) / 4
    want = np.concatenate(
        [np.stack([steps, 0 * steps], 1), np.stack([1 + 0 * steps, steps], 1)[1:]]
    )
    np.testing.assert_allclose(bend, want, atol=1e-15)
    assert TrackSpec.of(2, 0.001).stride == round(tracks.TRACK_INTERVAL_S / 0.001)
    assert TrackSpec.of(2, 0.05).stride == 1
    with pytest.raises(ValueError, match="vehicle 2"):
        TrackSpec.of(2, DT, [Mark(2, (0, 0), line((0, 0), (1, 0)))])
    with pytest.raises(ValueError, match="polyline"):
        Mark(0, (0, 0), line((0, 0)))
    with pytest.raises(ValueError, match="sigma_m"):
        Pose(0, (0, 0, 0), 0.0, 0.1)
    start = [BodyStart(CAR, np.zeros(2), 0.0, np.array([1.0, 0.0]), 0.0)]
    with pytest.raises(ValueError, match="2 vehicles"):
        simulate_motion(start, SCENE, TRACKED_FRAMES, tracks=TrackSpec.of(2, DT))
