"""Runners: every batch is evaluated through one, in chunks cut by the settings alone, so
the same seed gives the same result data here, on worker processes or on any executor;
a pool whose worker dies evaluates the lost chunks again, and says so when it keeps dying."""

from __future__ import annotations

import json
import os
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import pytest

from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.results import EXECUTION_KEY
from pymrecon.io.scenario_file import load_scenario
from pymrecon.model.settings import SearchSettings
from pymrecon.parallel.chunks import split
from pymrecon.parallel.runner import BatchEvaluator, ExecutorRunner, SerialRunner
from pymrecon.parallel.workers import ProcessRunner, WorkerError
from pymrecon.reconstruction import reconstruct

from .conftest import SCENARIOS


class SubmitOnly:
    """The least an executor must offer (Dask's ``client.get_executor()`` offers this):
    ``submit`` returning a future; it runs the task at once, in this process."""

    def __init__(self) -> None:
        self.tasks = 0

    def submit(self, fn, *args):
        self.tasks += 1
        future: Future = Future()
        future.set_result(fn(*args))
        return future


def comparable(result):
    """What must not depend on the runner: result.json without timings, the logbook
    without its times, the hall of fame."""
    data = result.to_dict()
    data.pop(EXECUTION_KEY)
    logbook = [{k: v for k, v in row.items() if k != "elapsed_s"} for row in result.logbook]
    hall = [(s.vector, s.evaluation) for s in result.hall_of_fame]
    return data, logbook, hall


def test_serial_and_two_processes_and_any_executor_give_identical_result_data():
    scenario = load_scenario(SCENARIOS / "oblique_rear.toml")
    settings = SearchSettings(
        population=24, generations=3, seed=11, refine_evaluations=80, posterior=False
    )
    states = {}

    def run(name, **how):
        saved = states.setdefault(name, [])
        result = reconstruct(scenario, settings, on_checkpoint=saved.append, **how)
        return comparable(result)

    serial = run("serial", runner=SerialRunner())
    assert run("processes", workers=2) == serial
    with ProcessPoolExecutor(max_workers=2) as pool:
        assert run("pool", executor=pool) == serial
    submit_only = SubmitOnly()
    assert run("submit", runner=ExecutorRunner(submit_only)) == serial
    # two chunks a batch (4 generations, 2 iterations), then each hall-of-fame solution
    # simulated again on its own, one task each
    assert submit_only.tasks == 2 * (4 + 2) + len(serial[2])

    def strip(state):
        text = json.dumps(state)
        data = json.loads(text)
        for table in (data.get("ga", {}), data.get("refine", {})):
            table.pop("elapsed_s", None)
        for row in data.get("logbook", []) + data.get("ga", {}).get("logbook", []):
            row.pop("elapsed_s")
        return data

    reference = [strip(s) for s in states["serial"]]
    assert len(reference) == 6
    for name in ("processes", "pool", "submit"):
        assert [strip(s) for s in states[name]] == reference, name
    other = reconstruct(scenario, replace(settings, seed=12), runner=SerialRunner())
    assert comparable(other) != serial


def test_the_chunks_are_cut_by_the_settings_alone():
    problem = ReconstructionProblem.from_scenario(load_scenario(SCENARIOS / "oblique_lateral.toml"))
    rng = np.random.default_rng(1)
    low, high = problem.space.low, problem.space.high
    vectors = (low + rng.random((25, len(low))) * (high - low)).tolist()
    seen = []

    class Recording(SerialRunner):
        def map(self, fn, items, on_result=None):
            seen.append([len(i) for i in items])
            return super().map(fn, items, on_result)

    progress = []
    evaluate = BatchEvaluator(problem, Recording(), 3, lambda done, total: progress.append(done))
    evaluations = evaluate(vectors, placed=True)
    assert seen == [[8, 9, 8]] and [len(p) for p in split(vectors, 3)] == [8, 9, 8]
    assert progress == [0, 8, 17, 25]
    expected = [e for part in split(vectors, 3) for e in problem.evaluate_many(part, placed=True)]
    assert evaluations == expected
    assert evaluate([]) == [] and seen == [[8, 9, 8]]  # an empty batch costs nothing


def _square(x):
    return x * x


def _die_once(arg):
    marker, x = arg
    try:
        os.unlink(marker)  # the first task to find the marker kills its worker
    except FileNotFoundError:
        return x * x
    os._exit(1)


def _always_die(x):
    os._exit(3)


def test_a_dead_worker_is_replaced_and_its_chunk_evaluated_again(tmp_path, caplog):
    marker = tmp_path / "die"
    marker.write_text("")
    seen = []
    with ProcessRunner(2) as runner:
        out = runner.map(_die_once, [(str(marker), x) for x in range(6)], on_result=seen.append)
        assert out == [x * x for x in range(6)]
        assert sorted(seen) == sorted(out)  # each result heard once
        assert runner.map(_square, [7]) == [49]  # the new pool works on
    assert not marker.exists()
    assert "a worker process died (exit code 1)" in caplog.text
    assert "evaluating the" in caplog.text and "again in a new pool" in caplog.text


def test_workers_that_keep_dying_end_the_run_with_an_honest_error():
    with ProcessRunner(1) as runner:
        with pytest.raises(WorkerError) as info:
            runner.map(_always_die, [1, 2])
        message = str(info.value)
        assert f"died {ProcessRunner.RETRIES + 1} times while evaluating one batch" in message
        assert "exit code 3" in message
        assert runner.map(_square, [3]) == [9]  # a new pool is left for the next batch


def _identity_of(held, _item):
    return id(held), type(held).__name__


def test_workers_hold_the_problem_from_their_start_and_tasks_send_its_key_alone():
    """A ProcessRunner given the problem at its start sends tasks its key alone (a few
    bytes, not the problem), each worker answering with the one object it holds (its
    caches warm), and the evaluations equal the serial ones bit for bit."""
    import pickle
    from functools import partial

    from pymrecon.parallel.chunks import evaluate_chunk
    from pymrecon.parallel.runner import held

    scenario = load_scenario(SCENARIOS / "oblique_lateral.toml")
    problem = ReconstructionProblem.from_scenario(scenario)
    low, high = problem.space.low, problem.space.high
    rng = np.random.default_rng(4)
    chunks = [[(low + rng.random(len(low)) * (high - low)).tolist() for _ in range(5)]] * 4
    with ProcessRunner(2, resident={"problem": problem}) as runner:
        sent = held(runner, problem)
        assert len(pickle.dumps(sent)) < 100 < len(pickle.dumps(problem))
        assert held(runner, object()) is not sent  # anything else is sent as it is
        seen = runner.map(partial(_identity_of, sent), list(range(8)))
        assert {name for _, name in seen} == {"ReconstructionProblem"}
        assert len({i for i, _ in seen}) <= 2  # one object a worker, however many tasks
        got = runner.map(partial(evaluate_chunk, sent, False), chunks)
    assert got == [problem.evaluate_many(c) for c in chunks]
