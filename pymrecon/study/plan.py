"""The plan of a study: its unit draws, each input's values, and its tasks with their seeds.

The draws are made once, in the client, from the study's seed: points of the unit cube by
the plan (``random``; ``lhs``, ``sobol``: scipy.stats.qmc; ``saltelli``: SALib's design for
Sobol indices, draws x (inputs + 2) rows), each column turned into its input's distribution
by the quantile function. Each task's search seed is the study's ``seeds`` entry, or comes
from the study seed and the task's place (scenario, row, repeat) through numpy's
SeedSequence. Nothing here depends on the cluster, so the tasks are the same whatever runs
them.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from pymrecon.errors import InputError
from pymrecon.io.scenario_file import scenario_from_dict
from pymrecon.study.spec import Study, set_field

#: The spawn key of the draws' stream of the study seed (the tasks' seeds use keys of
#: three numbers, so the streams never meet).
DRAWS_STREAM = 0x5EED
#: Posterior samples of each speed a task keeps (evenly thinned), for the interval that
#: pools the draws.
SAMPLES_KEPT = 200


def unit_draws(plan: str, draws: int, dimensions: int, seed: int) -> np.ndarray:
    """Points of the unit cube, one row per input draw: ``draws`` of them, or with
    ``saltelli`` draws x (dimensions + 2) in SALib's order (A, AB_1 .. AB_d, B per base
    draw), which its analysis expects."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(DRAWS_STREAM,)))
    if dimensions == 0:
        return np.zeros((1, 0))
    if plan == "random":
        return rng.random((draws, dimensions))
    from scipy.stats import qmc

    if plan == "lhs":
        return qmc.LatinHypercube(dimensions, rng=rng).random(draws)
    if plan == "sobol":
        return qmc.Sobol(dimensions, scramble=True, rng=rng).random(draws)
    if plan == "saltelli":
        from SALib.sample import sobol as saltelli

        problem = {
            "num_vars": dimensions,
            "names": [f"x{i}" for i in range(dimensions)],
            "bounds": [[0.0, 1.0]] * dimensions,
        }
        return np.asarray(
            saltelli.sample(problem, draws, calc_second_order=False, scramble=True, seed=rng)
        )
    raise ValueError(f"unknown plan {plan!r}")


def task_seed(study_seed: int, scenario: int, row: int, repeat: int) -> int:
    """The search seed of the task at (scenario, row, repeat): a 32-bit number of the study
    seed's SeedSequence spawned at that place."""
    sequence = np.random.SeedSequence(study_seed, spawn_key=(scenario, row, repeat))
    return int(sequence.generate_state(1, dtype=np.uint32)[0])


@dataclass(frozen=True)
class Task:
    """One reconstruction of the study: a scenario at one row of the plan, with one seed."""

    index: int
    key: str  #: its name: the stem of its file under DIR/tasks/
    scenario: int
    row: int
    repeat: int
    seed: int
    inputs: dict[str, float]  #: each sampled field's value in this task

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "key": self.key,
            "scenario": self.scenario,
            "row": self.row,
            "repeat": self.repeat,
            "seed": self.seed,
            "inputs": self.inputs,
        }


def _digest(data: Any) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Plan:
    """A study's draws and tasks (see the module's docstring)."""

    study: Study
    unit: np.ndarray  #: rows x inputs, in [0, 1)
    tasks: tuple[Task, ...]

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(i.field for i in self.study.inputs)

    def payload(self, task: Task) -> dict[str, Any]:
        """What a worker needs to run ``task`` (plain data: it pickles small and needs no
        file on the worker's machine)."""
        s = self.study.scenarios[task.scenario]
        data = s.data
        for name, value in task.inputs.items():
            data = set_field(data, name, value)
        return {
            "key": task.key,
            "scenario": data,
            "source": s.label,
            "settings": dict(self.study.search),
            "seed": task.seed,
            "samples": SAMPLES_KEPT,
        }

    def task_fingerprint(self, task: Task) -> str:
        """The hash of everything that decides a task's result."""
        return _digest({"task": task.to_dict(), "payload": self.payload(task)})

    def parts(self) -> dict[str, str]:
        """A hash of each part of the plan, so a resumed study can say which one differs."""
        st = self.study
        return {
            "scenarios": _digest([[s.label, s.data] for s in st.scenarios]),
            "inputs": _digest([[i.field, i.distribution.to_dict()] for i in st.inputs]),
            "draws": _digest(
                {
                    "plan": st.plan,
                    "draws": st.draws,
                    "seed": st.seed,
                    "unit": self.unit.tolist(),
                }
            ),
            "seeds": _digest([t.seed for t in self.tasks]),
            "search": _digest(st.search),
        }

    def fingerprint(self) -> str:
        return _digest(self.parts())

    def describe(self) -> dict[str, Any]:
        """The plan as DIR/study.json holds it."""
        st = self.study
        return {
            "format": 1,
            "study": st.source,
            "name": st.name,
            "fingerprint": self.fingerprint(),
            "parts": self.parts(),
            "scenarios": [s.label for s in st.scenarios],
            "inputs": {i.field: i.distribution.to_dict() for i in st.inputs},
            "plan": st.plan,
            "draws": st.draws,
            "rows": st.rows,
            "seed": st.seed,
            "seeds": list(st.seeds) if st.seeds is not None else None,
            "repeats": st.repeats if st.seeds is None else None,
            "sensitivity": st.sensitivity,
            "retries": st.retries,
            "search": st.search,
            "unit_draws": self.unit.tolist(),
            "tasks": [t.to_dict() for t in self.tasks],
        }


def make_plan(study: Study) -> Plan:
    """The draws and tasks of ``study``; the draws checked to make scenarios their files'
    checks accept (a normal's tail may not: truncnormal then), refused in one line that
    names the input, the draw and the scenario (the draws that hold each input's least and
    greatest value are checked: a scenario's checks are ranges of each field)."""
    d = len(study.inputs)
    unit = unit_draws(study.plan, study.draws, d, study.seed)
    factors = (
        np.column_stack([i.distribution.ppf(unit[:, j]) for j, i in enumerate(study.inputs)])
        if d
        else np.zeros((1, 0))
    )
    runs = study.runs_per_draw
    widths = (len(str(len(study.scenarios) - 1)), len(str(len(unit) - 1)), len(str(runs - 1)))
    # the rows that hold each input's least and greatest draw: a scenario's checks are
    # ranges of each field, so these decide whether every draw is accepted
    extremes = sorted(
        {int(r) for j in range(d) for r in (factors[:, j].argmin(), factors[:, j].argmax())}
    )
    tasks = []
    for si, s in enumerate(study.scenarios):
        for row in range(len(unit)):
            inputs = {
                item.field: float(s.value(item, float(factors[row, j])))
                for j, item in enumerate(study.inputs)
            }
            if row in extremes:
                _check_draw(study, si, row, inputs)
            for k in range(runs):
                seed = (
                    study.seeds[k] if study.seeds is not None else task_seed(study.seed, si, row, k)
                )
                key = f"s{si:0{widths[0]}d}-d{row:0{widths[1]}d}-k{k:0{widths[2]}d}"
                tasks.append(Task(len(tasks), key, si, row, k, seed, inputs))
    return Plan(study, unit, tuple(tasks))


def _check_draw(study: Study, si: int, row: int, inputs: dict[str, float]) -> None:
    if not inputs:
        return
    s = study.scenarios[si]
    data = s.data
    for name, value in inputs.items():
        data = set_field(data, name, value)
    try:
        scenario_from_dict(data, s.label)
    except InputError as exc:
        name = exc.field if exc.field in inputs else next(iter(inputs))
        given = ", ".join(f"{k} = {v:.6g}" for k, v in inputs.items())
        raise InputError(
            f"inputs.{name}",
            f"draw {row} ({given}) makes a scenario {s.label} refuses ({exc.problem}): "
            "narrow the distribution, or truncate it (truncnormal = [mean, sd, low, high])",
            study.source,
        ) from None
