"""Robustness with real processes and files: checkpoints, resume, Ctrl-C, dead workers,
random gene vectors, degenerate impacts and mutated scenario files."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pymrecon.algorithms.ga import SearchSettings
from pymrecon.core.impact import ImpactStatus, solve_impact
from pymrecon.errors import InputError
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.checkpoint import CHECKPOINT_NAME
from pymrecon.io.results import EXECUTION_KEY
from pymrecon.io.scenario_file import load_scenario, scenario_from_dict
from pymrecon.reconstruction import reconstruct

from .conftest import SCENARIOS

RUN = [
    "--population",
    "16",
    "--generations",
    "5",
    "--refine-evaluations",
    "160",
    "--seed",
    "3",
    "--workers",
    "1",
    "--quiet",
    "--no-figures",
    "--no-uncertainty",
]


def cli(*args, **kwargs):
    return subprocess.Popen(
        [sys.executable, "-m", "pymrecon.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def comparable(directory: Path) -> dict:
    data = json.loads((directory / "result.json").read_text())
    data.pop(EXECUTION_KEY)
    return data


def checkpoint_state(directory: Path) -> dict | None:
    try:
        return json.loads((directory / CHECKPOINT_NAME).read_text())["state"]
    except (FileNotFoundError, json.JSONDecodeError):
        return None


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "run"
    proc = cli("reconstruct", SCENARIOS / "oblique_lateral.toml", "--out", out, *RUN)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    return comparable(out)


def kill_when(out: Path, ready, sig) -> subprocess.Popen:
    proc = cli("reconstruct", SCENARIOS / "oblique_lateral.toml", "--out", out, *RUN)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        state = checkpoint_state(out)
        if state is not None and ready(state):
            proc.send_signal(sig)
            break
        time.sleep(0.005)
    proc.communicate(timeout=120)
    return proc


@pytest.mark.parametrize(
    "ready",
    [lambda s: s["phase"] == "ga" and s["ga"]["gen"] >= 2, lambda s: s["phase"] == "refine"],
    ids=["during the GA", "during the refinement"],
)
def test_sigkill_then_resume_gives_the_uninterrupted_result(tmp_path, uninterrupted, ready):
    out = tmp_path / "run"
    proc = kill_when(out, ready, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "result.json").exists()
    resumed = cli("reconstruct", SCENARIOS / "oblique_lateral.toml", "--out", out, *RUN, "--resume")
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert comparable(out) == uninterrupted


def test_ctrl_c_ends_the_generation_and_leaves_a_usable_checkpoint(tmp_path, uninterrupted):
    out = tmp_path / "run"
    proc = cli("reconstruct", SCENARIOS / "oblique_lateral.toml", "--out", out, *RUN)
    deadline = time.time() + 120
    while checkpoint_state(out) is None and time.time() < deadline:
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert "--resume" in err and "Traceback" not in err
    partial = json.loads((out / "result.json").read_text())
    assert "interrupted" in partial["run"]["stop_reason"]
    again = cli("reconstruct", SCENARIOS / "oblique_lateral.toml", "--out", out, *RUN, "--resume")
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    assert comparable(out) == uninterrupted


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "corrupt checkpoint (not valid JSON)"),
        ('{"format": "something-else"}', "not a pymrecon checkpoint"),
        (
            '{"format": "pymrecon-checkpoint", "version": 4, "fingerprint": '
            '{"scenario": "x", "settings": {}, "genes": []}, "state": {}}',
            "written for another scenario or other search settings",
        ),
    ],
)
def test_corrupt_or_foreign_checkpoints_are_refused(tmp_path, content, message):
    out = tmp_path / "run"
    out.mkdir()
    (out / CHECKPOINT_NAME).write_text(content)
    proc = cli("reconstruct", SCENARIOS / "oblique_lateral.toml", "--out", out, *RUN, "--resume")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert message in err and len(err.strip().splitlines()) == 1


def test_a_checkpoint_with_a_broken_state_is_refused(tmp_path):
    out = tmp_path / "run"
    proc = cli("reconstruct", SCENARIOS / "oblique_lateral.toml", "--out", out, *RUN)
    proc.communicate(timeout=300)
    data = json.loads((out / CHECKPOINT_NAME).read_text())
    del data["state"]["refine"]["strategy"]
    (out / CHECKPOINT_NAME).write_text(json.dumps(data))
    proc = cli("reconstruct", SCENARIOS / "oblique_lateral.toml", "--out", out, *RUN, "--resume")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert "corrupt checkpoint (refine.strategy is missing or not a dict)" in err


def test_resume_with_other_settings_is_refused(tmp_path):
    out = tmp_path / "run"
    proc = cli("reconstruct", SCENARIOS / "oblique_lateral.toml", "--out", out, *RUN)
    proc.communicate(timeout=300)
    other = [a if a != "16" else "18" for a in RUN]
    proc = cli("reconstruct", SCENARIOS / "oblique_lateral.toml", "--out", out, *other, "--resume")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "another scenario or other search settings" in err


def test_a_killed_worker_does_not_lose_the_run(tmp_path, monkeypatch):
    scenario = load_scenario(SCENARIOS / "oblique_rear.toml")
    cfg = SearchSettings(
        population=12, generations=3, seed=5, refine_evaluations=0, posterior=False
    )
    clean = reconstruct(scenario, cfg, workers=2).to_dict()
    marker = tmp_path / "kill-one-worker"
    marker.write_text("")
    original = ReconstructionProblem.evaluate_many  # what every evaluation of a chunk calls

    def dying(self, vectors, placed=False):
        try:
            marker.unlink()  # the first chunk after the marker appears kills its worker
        except FileNotFoundError:
            return original(self, vectors, placed)
        os._exit(1)

    monkeypatch.setattr(ReconstructionProblem, "evaluate_many", dying)
    faulty = reconstruct(scenario, cfg, workers=2).to_dict()
    assert not marker.exists()  # a worker really died
    clean.pop(EXECUTION_KEY)
    faulty.pop(EXECUTION_KEY)
    assert faulty == clean


def test_thousands_of_random_gene_vectors_give_finite_evaluations():
    rng = np.random.default_rng(2024)
    total = 0
    for name in ("oblique_lateral", "oblique_rear", "intersection_side"):
        problem = ReconstructionProblem.from_scenario(load_scenario(SCENARIOS / f"{name}.toml"))
        low, high = problem.space.low, problem.space.high
        vectors = (low + rng.random((700, len(low))) * (high - low)).tolist()
        vectors += [low.tolist(), high.tolist()]  # the corners of the box too
        evaluations = problem.evaluate_many(vectors)
        physical = [e for e in evaluations if e.physical]
        others = [e for e in evaluations if not e.physical]
        objectives = np.array([e.objective for e in physical])
        residuals = np.array([e.residuals for e in physical])
        assert np.all(np.isfinite(objectives)) and np.all(objectives >= 0)
        assert np.all(np.isfinite(residuals)) and residuals.shape[1] == 4
        violations = np.array([e.violation for e in others])
        assert np.all(np.isfinite(violations)) and np.all(violations > 0)
        assert all(e.reason and e.objective == np.inf and not e.residuals for e in others)
        assert any(e.at_rest for e in physical) and others  # both kinds
        total += len(vectors)
    assert total >= 2000


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ({"velocity_a": [1e-12, 0.0]}, {ImpactStatus.OK, ImpactStatus.NOT_CLOSING}),  # grazing
        ({"velocity_a": [0.0, 3.0]}, {ImpactStatus.NOT_CLOSING}),  # zero closing speed
        ({"restitution": 0.0}, {ImpactStatus.OK}),
        ({"mass_b": 1400.0, "inertia_b": 2300.0, "cm_b": [2.0, -0.3]}, {ImpactStatus.OK}),  # twins
    ],
)
def test_degenerate_impacts_are_handled(case, expected):
    base = dict(
        mass_a=1400.0,
        inertia_a=2300.0,
        cm_a=[-2.0, 0.3],
        velocity_a=[12.0, 1.0],
        yaw_rate_a=0.0,
        mass_b=1100.0,
        inertia_b=1500.0,
        cm_b=[0.8, -0.5],
        velocity_b=[0.0, 0.0],
        yaw_rate_b=0.0,
        restitution=0.2,
        impulse_ratio=0.0,
    )
    sol = solve_impact(**(base | case))
    assert ImpactStatus(int(sol.status)) in expected
    for value in (sol.velocity_a, sol.velocity_b, sol.energy_dissipated, sol.critical_ratio):
        assert np.all(np.isfinite(value)) or value is sol.critical_ratio
    # lambda exactly at the critical ratio is physical and leaves no sliding
    lam0 = float(solve_impact(**base).critical_ratio)
    at = solve_impact(**(base | {"impulse_ratio": lam0}))
    assert at.status == ImpactStatus.OK and math.isfinite(float(at.energy_dissipated))


JUNK = st.one_of(
    st.none().map(lambda _: "text"),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.booleans(),
    st.lists(st.floats(-10, 10), max_size=3),
    st.dictionaries(
        st.sampled_from(["low", "high", "face", "offset_m", "x"]), st.floats(-5, 5), max_size=3
    ),
)


def leaves(node, path=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from leaves(v, (*path, k))
    else:
        yield path


BASE = tomllib.loads((SCENARIOS / "intersection_side.toml").read_text())
LEAVES = sorted(leaves(BASE))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(LEAVES), JUNK), min_size=1, max_size=3))
def test_every_mutated_scenario_is_accepted_or_refused_in_one_line(mutations):
    data = json.loads(json.dumps(BASE))
    for path, value in mutations:
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    try:
        scenario_from_dict(data, "mutated.toml")
    except InputError as exc:
        text = str(exc)
        assert text.startswith("mutated.toml: ") and "\n" not in text


def test_a_known_truth_outside_the_bounds_is_warned_about(tmp_path):
    text = (
        (SCENARIOS / "oblique_rear.toml")
        .read_text()
        .replace("speed_kmh = [40.0, 110.0]", "speed_kmh = [75.0, 110.0]")
    )
    path = tmp_path / "narrow.toml"
    path.write_text(text)
    proc = cli("reconstruct", path, "--out", tmp_path / "run", *RUN)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0
    assert (
        f"pymrecon: warning: {path}: search.bounds.A.speed_kmh: the known pre-impact value "
        "70 km/h lies outside [75, 110]"
    ) in err
