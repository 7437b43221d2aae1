"""Checkpoints refuse wrong content in one line naming the field, say which setting or gene
differs, and no mutated checkpoint makes the resume raise anything but an InputError."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import random
from collections import Counter

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pymrecon.algorithms.ga import SearchSettings
from pymrecon.cli import main
from pymrecon.errors import InputError
from pymrecon.io.checkpoint import CHECKPOINT_NAME, fingerprint, read_checkpoint, write_checkpoint
from pymrecon.io.scenario_file import load_scenario
from pymrecon.model.scenario import Bound
from pymrecon.reconstruction import reconstruct

from .conftest import SCENARIOS

SETTINGS = SearchSettings(
    population=10,
    generations=2,
    refine_evaluations=40,
    refine_population=8,
    threshold_mm=0.0,
    refine_target_mm=0.0,
    posterior=False,
)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SCENARIOS / "oblique_lateral.toml")


@pytest.fixture(scope="module")
def snapshots(scenario):
    """Every checkpoint of a tiny run: GA generations 0 to 2, then 5 CMA-ES iterations."""
    states = []
    reconstruct(scenario, SETTINGS, on_checkpoint=lambda s: states.append(json.dumps(s)))
    assert [json.loads(s)["phase"] for s in states] == ["ga"] * 3 + ["refine"] * 5
    return states


@pytest.fixture
def ga_state(snapshots):
    return json.loads(snapshots[1])


@pytest.fixture
def refine_state(snapshots):
    return json.loads(snapshots[4])


def refused(tmp_path, state, key) -> str:
    path = tmp_path / CHECKPOINT_NAME
    write_checkpoint(path, key, state)
    with pytest.raises(InputError) as info:
        read_checkpoint(path, key)
    message = str(info.value)
    assert message.startswith(f"{path}: --resume: ") and "\n" not in message
    return message


def test_real_checkpoints_of_both_phases_are_accepted(tmp_path, scenario, snapshots):
    key = fingerprint(scenario, SETTINGS)
    path = tmp_path / CHECKPOINT_NAME
    for text in snapshots:
        write_checkpoint(path, key, json.loads(text))
        assert read_checkpoint(path, key) == json.loads(text)


def _set(*path, value):
    def edit(state):
        node = state
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value(node[path[-1]]) if callable(value) else value

    return edit


def _delete(*path):
    def edit(state):
        node = state
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return edit


GA_CASES = {
    "generation 999": (_set("ga", "gen", value=999), "ga.gen is 999, but ga.logbook has 2 rows"),
    "a population too short": (
        _set("ga", "population", value=lambda rows: rows[:-1]),
        "ga.population has 9 rows, must be between 10 and 10",
    ),
    "a gene vector too short": (
        _set("ga", "population", 3, value=lambda row: row[:-3] + row[-1:]),
        "ga.population[3] has 6 genes, the scenario searches 8",
    ),
    "a string for a gene": (
        _set("ga", "population", 1, 2, value="55"),
        "ga.population[1][2] is missing or not a number",
    ),
    "a dict for a cache row": (_set("ga", "cache", 0, value={}), "ga.cache[0] is missing or not"),
    "a missing logbook column": (
        _delete("ga", "logbook", 1, "best"),
        "ga.logbook[1].best is missing",
    ),
    "a NaN fitness": (
        _set("ga", "population", 2, 8, value=math.nan),
        "ga.population[2][8] (the fitness) is nan, not a finite number",
    ),
    "an infinite gene": (
        _set("ga", "hall_of_fame", 0, 0, value=math.inf),
        "ga.hall_of_fame[0][0] is inf, not a finite number",
    ),
    "a gene outside its bounds": (
        _set("ga", "population", 0, 2, value=120.0),
        "ga.population[0][2] is 120, outside [30, 90], the bounds of A.speed_kmh",
    ),
    "a short generator state": (_set("ga", "rng", 1, value=[0] * 10), "ga.rng[1] has 10 entries"),
    "a generator position out of range": (
        _set("ga", "rng", 1, 624, value=700),
        "ga.rng is not a state of Python's generator",
    ),
    "a generator word of 33 bits": (_set("ga", "rng", 1, 5, value=2**32), "ga.rng[1][5] is"),
    "evaluations the logbook does not count": (
        _set("ga", "evaluations", value=lambda n: n + 1),
        "ga.evaluations is 16, but ga.logbook counts 15",
    ),
    "a lost cache row": (
        _set("ga", "cache", value=lambda rows: rows[:-1]),
        "ga.cache has 14 rows, but ga.evaluations is 15",
    ),
    "a hall of fame too long": (
        _set("ga", "hall_of_fame", value=lambda rows: rows + rows[:1]),
        "ga.hall_of_fame has 11 rows, must be between 1 and 10",
    ),
    "an unknown phase": (
        _set("phase", value="cma"),
        'phase is "cma", not "ga", "refine" or "posterior"',
    ),
}

REFINE_CASES = {
    "a strategy array of the wrong shape": (
        _set("refine", "strategy", "B", value=lambda b: b[:-1]),
        "refine.strategy.B has 7 entries, not 8",
    ),
    "a centroid too long": (
        _set("refine", "strategy", "centroid", value=lambda c: [*c, 0.5]),
        "refine.strategy.centroid has 9 entries, not 8",
    ),
    "a dict for an array": (
        _set("refine", "strategy", "pc", value={"0": 1.0}),
        "refine.strategy.pc is missing or not a list",
    ),
    "a missing step size": (_delete("refine", "strategy", "sigma"), "refine.strategy.sigma is"),
    "an infinite step size": (
        _set("refine", "strategy", "sigma", value=math.inf),
        "refine.strategy.sigma is inf, not a finite number",
    ),
    "a covariance matrix edited": (
        _set("refine", "strategy", "C", 2, 2, value=lambda x: 3 * x),
        "refine.strategy.C does not match its eigen decomposition",
    ),
    "a CMA-ES constant edited": (
        _set("refine", "strategy", "cs", value=5.0),
        "refine.strategy.cs is 5, not the value of CMA-ES with 8 genes and 8 samples",
    ),
    "an attribute that is no CMA-ES state": (
        _set("refine", "strategy", "generate", value=1),
        'refine.strategy has "generate", which is no part of a CMA-ES state',
    ),
    "an evolution path of 1e300": (
        _set("refine", "strategy", "ps", 0, value=1e300),
        "refine.strategy.ps is longer than a CMA-ES path becomes",
    ),
    "a numpy generator state of garbage": (
        _set("refine", "np_random", 1, value="garbage"),
        "refine.np_random[1] is missing or not a list",
    ),
    "a numpy generator word below 0": (
        _set("refine", "np_random", 1, 0, value=-1),
        "refine.np_random[1][0] is -1, must be between 0 and 4294967295",
    ),
    "a logbook that does not start with the GA's": (
        _set("logbook", 0, "best", value=1.0),
        "logbook does not start with the GA's rows (ga.logbook)",
    ),
    "an iteration count the logbook does not have": (
        _set("refine", "gen", value=999),
        "refine.gen is 999, but the logbook has 2 refinement rows from generation 3",
    ),
    "evaluations beyond the budget": (
        _set("refine", "evaluations", value=80),
        "refine.evaluations is 80, must be between 0 and 40",
    ),
    "a best vector too short": (
        _set("refine", "best_vector", value=lambda v: v[:5]),
        "refine.best_vector has 5 entries, not 8",
    ),
    "a GA generation count the logbook does not have": (
        _set("ga", "generations", value=1),
        "ga.generations is 1, but ga.logbook has 3 rows",
    ),
}


@pytest.mark.parametrize("case", GA_CASES)
def test_a_wrong_ga_checkpoint_is_refused_naming_the_field(tmp_path, scenario, ga_state, case):
    edit, expected = GA_CASES[case]
    edit(ga_state)
    assert expected in refused(tmp_path, ga_state, fingerprint(scenario, SETTINGS))


@pytest.mark.parametrize("case", REFINE_CASES)
def test_a_wrong_refinement_checkpoint_is_refused_naming_the_field(
    tmp_path, scenario, refine_state, case
):
    edit, expected = REFINE_CASES[case]
    edit(refine_state)
    assert expected in refused(tmp_path, refine_state, fingerprint(scenario, SETTINGS))


def test_other_settings_are_named(tmp_path, scenario, ga_state):
    path = tmp_path / CHECKPOINT_NAME
    write_checkpoint(path, fingerprint(scenario, SETTINGS), ga_state)
    other = dataclasses.replace(SETTINGS, population=12, seed=4)
    with pytest.raises(InputError) as info:
        read_checkpoint(path, fingerprint(scenario, other))
    message = str(info.value)
    assert "search setting population is 10 in the checkpoint, 12 now" in message
    assert "search setting seed is 1 in the checkpoint, 4 now" in message
    assert "\n" not in message


def test_another_scenario_is_said_to_differ(tmp_path, scenario, ga_state):
    path = tmp_path / CHECKPOINT_NAME
    write_checkpoint(path, fingerprint(scenario, SETTINGS), ga_state)
    bounds = dict(scenario.search.bounds, **{"A.speed_kmh": Bound(30.0, 100.0)})
    wider = dataclasses.replace(
        scenario, search=dataclasses.replace(scenario.search, bounds=bounds)
    )
    with pytest.raises(InputError) as info:
        read_checkpoint(path, fingerprint(wider, SETTINGS))
    assert (
        "the scenario differs: the bounds of A.speed_kmh are [30, 90] in the checkpoint, "
        "[30, 100] now" in str(info.value)
    )
    wetter = dataclasses.replace(scenario, scene=dataclasses.replace(scenario.scene, mu=0.5))
    with pytest.raises(InputError) as info:
        read_checkpoint(path, fingerprint(wetter, SETTINGS))
    assert "the scenario differs: its content is not the same" in str(info.value)
    # the scenario's own [search] settings count only through the settings they give
    other_table = dataclasses.replace(
        scenario, search=dataclasses.replace(scenario.search, settings={"population": 50})
    )
    assert read_checkpoint(path, fingerprint(other_table, SETTINGS)) == ga_state


def test_a_checkpoint_of_an_older_format_is_refused_saying_so(tmp_path, scenario, ga_state):
    """Formats 1 and 2 held penalised fitness values, which do not turn into the ranks
    of evaluation records exactly, and format 3 evaluation records without the measurement
    uncertainties: they are refused in one line naming their version."""
    key = fingerprint(scenario, SETTINGS)
    path = tmp_path / CHECKPOINT_NAME
    content = dataclasses.replace(scenario, source=None)  # what format 1 hashed
    legacy = hashlib.sha256((repr(content) + repr(SETTINGS)).encode()).hexdigest()
    for version, fingerprint_ in ((1, legacy), (2, key.to_dict())):
        data = {"format": "pymrecon-checkpoint", "version": version, "fingerprint": fingerprint_}
        path.write_text(json.dumps({**data, "pymrecon_version": "0.1.0", "state": ga_state}))
        with pytest.raises(InputError) as info:
            read_checkpoint(path, key)
        message = str(info.value)
        assert f"checkpoint format version {version} is not 4 (written by pymrecon " in message
        assert "penalised fitness values" in message and "\n" not in message
    data = {"format": "pymrecon-checkpoint", "version": 3, "fingerprint": key.to_dict()}
    path.write_text(json.dumps({**data, "pymrecon_version": "0.2.0", "state": ga_state}))
    with pytest.raises(InputError) as info:
        read_checkpoint(path, key)
    message = str(info.value)
    assert "checkpoint format version 3 is not 4 (written by pymrecon " in message
    assert "lack the measurement uncertainties" in message and "\n" not in message
    # the current format is checked as before: its fingerprint, then its state
    write_checkpoint(path, key, ga_state)
    assert read_checkpoint(path, key) == ga_state
    ga_state["ga"]["gen"] = 999
    write_checkpoint(path, key, ga_state)
    with pytest.raises(InputError, match=r"ga\.gen is 999"):
        read_checkpoint(path, key)


# -- the fuzz: random edits anywhere in real checkpoints of both phases -----------------

JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=4),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=3), inner),
    max_leaves=4,
)
NUDGES = [-1.0, 0.0, 0.5, 1.0 + 1e-12, 1.5, 10.0, 1e6]


def _swapped(node):
    """The same content as another JSON type."""
    if isinstance(node, bool) or node is None:
        return int(bool(node))
    if isinstance(node, (int, float)):
        return str(node)
    if isinstance(node, str):
        return len(node)
    if isinstance(node, list):
        return {str(i): v for i, v in enumerate(node)}
    return list(node.values())


def _size(node) -> int:
    if isinstance(node, dict):
        return 1 + sum(map(_size, node.values()))
    return 1 + sum(map(_size, node)) if isinstance(node, list) else 1


def _mutate(data, tree) -> str:
    """One deletion, replacement, type swap or nudge at a random place; what it did. The
    place and the kind are drawn uniformly (by a generator seeded from hypothesis), the new
    values by hypothesis, which favours edge cases."""
    rng = random.Random(data.draw(st.integers(0, 2**32 - 1)))
    parent, key, node, path = None, None, tree, []
    while isinstance(node, (dict, list)) and node:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        if parent is None and "state" in node and rng.random() < 0.8:
            keys = ["state"]  # the file: mostly the state, sometimes its header
        elif parent is not None and rng.random() < 0.1:
            break  # edit this list or table itself
        weights = [math.log(2 + _size(node[k])) for k in keys]  # leaves, but not only
        parent, key = node, rng.choices(keys, weights)[0]
        node = node[key]
        path.append(key)
    kind = rng.choice(["delete", "replace", "swap", "nudge"])
    if kind == "delete":
        del parent[key]
    elif kind == "replace":
        parent[key] = data.draw(JSON_VALUES)
    elif kind == "swap":
        parent[key] = _swapped(node)
    elif isinstance(node, bool) or node is None:
        parent[key] = not node
    elif isinstance(node, int):
        parent[key] = node + data.draw(st.sampled_from([-2, -1, 1, 2, 10**6]))
    elif isinstance(node, float):
        parent[key] = node * data.draw(st.sampled_from(NUDGES))
    elif isinstance(node, list):
        parent[key] = node + node[-1:] if data.draw(st.booleans()) else node[:-1]
    elif isinstance(node, dict):
        parent[key] = {**node, "extra": 1}
    else:
        parent[key] = node + "x"
    return f"{kind} at {'.'.join(map(str, path))}"


def test_no_mutated_checkpoint_makes_the_resume_raise(tmp_path, scenario, snapshots):
    key = fingerprint(scenario, SETTINGS)
    path = tmp_path / CHECKPOINT_NAME
    files = []
    for text in (snapshots[0], snapshots[1], snapshots[4], snapshots[-1]):
        write_checkpoint(path, key, json.loads(text))
        files.append(path.read_text())
    outcomes: Counter[str] = Counter()
    tracebacks: list[str] = []

    @settings(
        max_examples=200,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(data=st.data())
    def fuzz(data):
        tree = json.loads(files[data.draw(st.integers(0, len(files) - 1))])
        done = [_mutate(data, tree) for _ in range(data.draw(st.integers(1, 3)))]
        path.write_text(json.dumps(tree))
        try:
            state = read_checkpoint(path, key)
        except InputError as exc:
            assert "\n" not in str(exc)
            outcomes["refused"] += 1
            return
        except Exception as exc:
            tracebacks.append(f"read, after {done}: {exc!r}")
            return
        try:
            reconstruct(scenario, SETTINGS, resume=copy.deepcopy(state))
        except Exception as exc:
            tracebacks.append(f"resume, after {done}: {exc!r}")
            return
        outcomes["resumed"] += 1

    fuzz()
    assert tracebacks == []
    assert sum(outcomes.values()) >= 50 and outcomes["resumed"] >= 5, outcomes


def test_the_cli_refuses_a_corrupt_checkpoint_in_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    run = ["reconstruct", str(SCENARIOS / "oblique_lateral.toml"), "--out", str(out)]
    run += ["--population", "6", "--generations", "1", "--no-refine", "--seed", "2"]
    run += ["--workers", "1", "--quiet", "--no-figures", "--no-uncertainty"]
    assert main(run) == 0
    data = json.loads((out / CHECKPOINT_NAME).read_text())
    data["state"]["ga"]["gen"] = 999
    (out / CHECKPOINT_NAME).write_text(json.dumps(data))
    capsys.readouterr()
    assert main([*run, "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"pymrecon: error: {out / CHECKPOINT_NAME}: --resume: corrupt")
    assert "ga.gen is 999" in err


class _Steps:
    """An algorithm of ``n`` steps that evaluates nothing (for drive's checkpoints)."""

    def __init__(self, n: int) -> None:
        self.n, self.step, self.best = n, 0, None

    @property
    def done(self) -> bool:
        return self.step >= self.n

    def ask(self) -> list:
        return []

    def tell(self, evaluations: list) -> dict:
        self.step += 1
        self.best = self.step
        return {"gen": self.step}


def test_checkpoints_at_an_interval_keep_the_last_and_the_one_at_a_stop():
    from pymrecon.reconstruction import drive

    def run(interval: float, stop_after: int | None = None) -> list[int]:
        algorithm, saved = _Steps(10), []
        drive(
            algorithm,
            lambda vectors: [],
            checkpoint=lambda: saved.append(algorithm.step),
            should_stop=(lambda: algorithm.step >= stop_after) if stop_after else None,
            checkpoint_interval_s=interval,
        )
        return saved

    assert run(0.0) == list(range(1, 11))  # every step
    assert run(1e9) == [10]  # the last
    assert run(1e9, stop_after=6) == [6]  # and the state a stop leaves
    assert run(0.0, stop_after=3) == [1, 2, 3]  # nothing pending: not written twice


def test_the_checkpoint_writer_leaves_the_last_state_and_reports_a_failed_write(tmp_path, scenario):
    """States handed to the writer thread end on disk as the last one given (those that
    waited behind a write in progress may be skipped, never reordered); a state changed
    after it was given is written as it was; a write that fails raises in the caller's
    thread at the next write or flush, and the writer goes on."""
    from pymrecon.io.checkpoint import CheckpointWriter

    key = fingerprint(scenario, SETTINGS)
    path = tmp_path / CHECKPOINT_NAME
    with CheckpointWriter(path, key) as writer:
        for i in range(200):
            state = {"step": i, "values": list(range(i))}
            writer.write(state)
            state["step"] = -1  # the search's next change: not in the file
        writer.flush()
        saved = json.loads(path.read_text())["state"]
        assert saved == {"step": 199, "values": list(range(199))}
        assert 1 <= writer.written <= 200
    blocked = tmp_path / "blocked"
    blocked.write_text("a file where the checkpoint's folder should be")
    writer = CheckpointWriter(blocked / CHECKPOINT_NAME, key)
    writer.write({"step": 0})
    with pytest.raises(OSError) as info:
        writer.flush()
    assert str(blocked / CHECKPOINT_NAME) in str(info.value)
    writer.close()  # the error was reported once; nothing waits
