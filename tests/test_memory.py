"""The batched path's memory and its cost per candidate do not grow with the work: pymunk
buffers are reused (a ``pymunk.batch.Buffer`` never frees its C arrays), and candidates
leave a space without a new stepper each (tools/bench_memory.py measures both at scale)."""

from __future__ import annotations

import gc
import os
from pathlib import Path

import numpy as np
import pymunk.batch
import pytest

import pymrecon.motion.pymunk.batched
from pymrecon.forward import body_starts
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.scenario_file import load_scenario
from pymrecon.motion.pymunk import chipmunk
from pymrecon.motion.pymunk.batched import simulate_many
from pymrecon.motion.pymunk.engine import Stepper, simulate_motion, space_order
from pymrecon.physics.crash import collide

from .conftest import SCENARIOS


def physical(name: str, n: int, seed: int):
    """n physical candidates, uniform within the scenario's bounds: the scenario, the
    arguments of simulate_many and the gene vectors."""
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    problem = ReconstructionProblem.from_scenario(scenario)
    rng = np.random.default_rng(seed)
    low, high = problem.space.low, problem.space.high
    starts, restitution, friction, vectors = [], [], [], []
    while len(starts) < n:
        v = (low + rng.random(len(low)) * (high - low)).tolist()
        pre, impact = problem.space.decode(v)
        crash = collide(scenario.vehicles, pre, impact)
        if crash.feasible:
            starts.append(tuple(body_starts(scenario.vehicles, crash)))
            restitution.append(impact.restitution)
            friction.append(impact.secondary_friction)
            vectors.append(v)
    return scenario, problem, (starts, restitution, friction), vectors


def run_batch(scenario, candidates):
    starts, restitution, friction = candidates
    return simulate_many(
        starts,
        scenario.scene,
        scenario.simulation,
        contact_restitution=restitution,
        contact_friction=friction,
    )


@pytest.fixture(scope="module")
def lateral():
    return physical("oblique_lateral", 250, seed=3)


def test_one_stepper_a_batch_however_many_candidates_finish(lateral, monkeypatch):
    scenario, _, candidates, _ = lateral
    built = []

    class Counted(Stepper):
        def __init__(self, *args, **kwargs):
            built.append(1)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(pymrecon.motion.pymunk.batched, "Stepper", Counted)
    rests = run_batch(scenario, candidates)
    assert len({r.end_time_s for r in rests}) > 50  # candidates left at many steps
    assert len(built) == 1


def test_no_new_pymunk_buffers_after_the_first_batch(lateral, monkeypatch):
    scenario, _, candidates, _ = lateral
    few = tuple(c[:60] for c in candidates)
    run_batch(scenario, few)
    simulate_motion(few[0][0], scenario.scene, scenario.simulation)
    made = []

    class Counted(pymunk.batch.Buffer):
        def __init__(self) -> None:
            made.append(1)
            super().__init__()

    monkeypatch.setattr(pymunk.batch, "Buffer", Counted)
    for _ in range(3):
        run_batch(scenario, few)
        simulate_motion(few[0][0], scenario.scene, scenario.simulation)
    assert made == []


def resident_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs Linux /proc")
def test_resident_memory_stays_flat_over_batches(lateral):
    """12 batches of 250 candidates (a stepper per candidate leaving left two buffers of C
    arrays behind: some 3 MB a batch). Garbage is collected after each: a space is a
    reference cycle (Pymunk's collision handler holds it), left for the collector."""
    scenario, _, candidates, _ = lateral
    for _ in range(2):
        run_batch(scenario, candidates)
        gc.collect()
    before = resident_mb()
    for _ in range(12):
        run_batch(scenario, candidates)
        gc.collect()
    assert resident_mb() - before < 5.0


@pytest.mark.parametrize("mirrored", [True, False])
def test_the_bodies_in_the_space_are_kept_in_chipmunk_order(monkeypatch, mirrored):
    """Whether the list of the bodies in Pymunk's space follows Chipmunk's removal itself or
    reads its order again, it is the order Chipmunk holds them in (that of its batched reads
    and writes) after every removal, and the results are bit for bit the same. The rows of
    the stepper's own state stay packed: its first ``live`` rows are the candidates left."""
    _, problem, _, vectors = physical("oblique_rear", 80, seed=3)  # most touch again
    expected = problem.evaluate_many(vectors)
    checked = []

    class Checked(Stepper):
        def _sync_engine(self):  # after every join or leave, removals included
            super()._sync_engine()
            actual = space_order(self.pairs.space, self.pairs.space_bodies())
            assert self.pairs.engine == actual.tolist()
            in_space.append(len(actual))

        def remove(self, rows):
            super().remove(rows)
            live = self.order[: self.live]
            assert sorted(live.tolist()) == sorted(set(live.tolist()))
            assert np.all(self._row_of[live] == np.arange(self.live))
            assert self.candidate[: self.live].tolist() == (live // 2).tolist()
            checked.append(self.live)

    in_space = []
    monkeypatch.setattr(chipmunk, "removal_mirrored", lambda: mirrored)
    monkeypatch.setattr(pymrecon.motion.pymunk.batched, "Stepper", Checked)
    assert problem.evaluate_many(vectors) == expected
    assert len(checked) > 20 and sum(in_space) > 50
