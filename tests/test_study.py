"""Studies (pymrecon.study): bad study files refused in one line; the plan fixed by the
study's seed; Sobol indices of a known model recovered; on a Dask cluster the same
results.csv with one worker or two, with a worker killed in the middle, and after a resume
that runs only the tasks not done; a task whose workers keep dying marked failed and run
again by --resume; a reconstruction on the cluster identical to the serial one."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from pymrecon import cli
from pymrecon.io.results import EXECUTION_KEY
from pymrecon.io.scenario_file import load_scenario
from pymrecon.model.settings import SearchSettings
from pymrecon.parallel import cluster as cluster_module
from pymrecon.parallel.cluster import ClusterRunner, dask_client
from pymrecon.parallel.runner import ExecutorRunner, SerialRunner
from pymrecon.reconstruction import reconstruct
from pymrecon.study.plan import make_plan, task_seed, unit_draws
from pymrecon.study.runner import RESULTS_CSV, SUMMARY_JSON, TASKS_DIR, run_study
from pymrecon.study.spec import load_study
from pymrecon.study.summary import RUN_COLUMNS, summarise

from .conftest import ROOT, SCENARIOS

TINY = ROOT / "tests" / "studies" / "tiny.toml"
BUNDLED = SCENARIOS / "studies" / "mu_and_masses.toml"
TINY_SEARCH = {
    "population": 12,
    "generations": 2,
    "elite": 2,
    "refine_evaluations": 0,
    "posterior": False,
}


def run_main(capsys, *args):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def without_run_columns(path: Path) -> str:
    """results.csv with the columns that vary from run to run (time, worker) dropped."""
    rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    keep = [i for i, name in enumerate(rows[0]) if name not in RUN_COLUMNS]
    assert len(keep) == len(rows[0]) - len(RUN_COLUMNS)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([[r[i] for i in keep] for r in rows])
    return buf.getvalue()


def summary_of(path: Path) -> dict:
    data = json.loads((path / SUMMARY_JSON).read_text(encoding="utf-8"))
    data.pop("execution")
    return data


def write_study(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


LATERAL = (SCENARIOS / "oblique_lateral.toml").as_posix()


def base_study(extra: str = "", inputs: str = "scene.mu = {normal = [0.7, 0.05]}") -> str:
    """A study of the lateral case that is refused before it runs (3 draws)."""
    return f'scenarios = ["{LATERAL}"]\ndraws = 3\n{extra}\n[inputs]\n{inputs}\n'


# --- bad input: one line naming the file and the field, exit code 2 ------------------------


BAD_STUDIES = [
    (
        'scenarios = ["no_such_case.toml"]\n',
        "scenarios: 'no_such_case.toml': no such file",
    ),
    ('scenarios = ["cases/*.toml"]\n', "scenarios: 'cases/*.toml' matches no file"),
    (
        base_study(inputs="scene.muu = {normal = [0.7, 0.05]}"),
        "inputs.scene.muu: is not a field of",
    ),
    (
        base_study(inputs="vehicles.C.mass_kg = {uniform = [1000, 1100]}"),
        "inputs.vehicles.C.mass_kg: is not a field of",
    ),
    (
        base_study(inputs="scene.mu = {normal = [0.7, -0.05]}"),
        "inputs.scene.mu.normal: the standard deviation (sd) must be > 0, got -0.05",
    ),
    (
        base_study(inputs="scene.mu = {uniform = [0.8, 0.6]}"),
        "inputs.scene.mu.uniform: low must be below high",
    ),
    (
        base_study(inputs="impact.contact_normal = {uniform = [0, 1]}"),
        "inputs.impact.contact_normal: is not a number in",
    ),
    (
        base_study(inputs="scene.mu = {normal = [0.02, 0.05]}"),
        "inputs.scene.mu: draw",  # a draw the scenario refuses (mu <= 0)
    ),
    (base_study(extra='sensitivity = "sobol"'), "draws: a Sobol sequence needs a power of 2"),
    (base_study(extra="seeds = [1]\nrepeats = 2"), "repeats: contradicts seeds"),
    (base_study(extra="[search]\npopulaton = 10"), "search.populaton: unknown setting"),
    (base_study(extra="[search]\nelite = 500"), "search.elite:"),
    (base_study(extra='plan = "sobl"'), "plan: must be one of"),
]


@pytest.mark.parametrize(("text", "expected"), BAD_STUDIES)
def test_a_bad_study_file_is_refused_in_one_line_naming_file_and_field(
    tmp_path, capsys, text, expected
):
    study = write_study(tmp_path, text)
    code, out, err = run_main(capsys, "study", study, "--out", tmp_path / "out")
    assert code == 2, err
    assert out == ""
    line = err.strip()
    assert "\n" not in line, err
    assert line.startswith(f"pymrecon: error: {study}: "), err
    assert expected in line, err
    assert not (tmp_path / "out").exists()  # refused before any folder was made


def test_a_sampled_input_that_the_scenario_searches_is_refused(tmp_path, capsys):
    scenario = tmp_path / "searched.toml"
    text = (SCENARIOS / "oblique_lateral.toml").read_text(encoding="utf-8")
    scenario.write_text(
        text.replace("[search.bounds]\n", "[search.bounds]\nmu = [0.6, 0.8]\n"), encoding="utf-8"
    )
    study = write_study(
        tmp_path,
        'scenarios = ["searched.toml"]\ndraws = 4\n[inputs]\nscene.mu = {uniform = [0.6, 0.8]}\n',
    )
    code, _, err = run_main(capsys, "study", study, "--out", tmp_path / "out")
    assert code == 2
    assert f"{study}: inputs.scene.mu: is searched in searched.toml (search.bounds.mu)" in err


def test_an_unreachable_scheduler_is_refused_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cluster_module, "CONNECT_TIMEOUT_S", 1.0)
    code, _, err = run_main(
        capsys, "study", TINY, "--out", tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9"
    )
    assert code == 2
    line = err.strip().splitlines()[-1]
    assert line.startswith(
        "pymrecon: error: --scheduler: cannot reach the scheduler at tcp://127.0.0.1:9"
    ), err
    assert not (tmp_path / "out").exists()  # the folder it made is removed again
    code, _, err = run_main(
        capsys, "study", TINY, "--out", tmp_path / "out", "--scheduler", "not an address"
    )
    assert code == 2 and "--scheduler: 'not an address' is not a scheduler address" in err
    code, _, err = run_main(
        capsys,
        "reconstruct",
        SCENARIOS / "oblique_lateral.toml",
        "--out",
        tmp_path / "r",
        "--scheduler",
        "tcp://127.0.0.1:9",
        "--quiet",
    )
    assert code == 2 and "--scheduler: cannot reach the scheduler at tcp://127.0.0.1:9" in err
    assert not (tmp_path / "r").exists()


def test_workers_of_another_pymrecon_are_refused():
    from pymrecon import __version__
    from pymrecon.errors import InputError
    from pymrecon.parallel.cluster import check_workers

    class Workers:
        def __init__(self, versions):
            self.versions = versions

        def run(self, fn):
            assert fn() == __version__  # what each worker is asked: its installed version
            return self.versions

    check_workers(Workers({"tcp://a:1": __version__, "tcp://b:1": __version__}))
    with pytest.raises(InputError, match=r"--scheduler: worker tcp://b:1 has pymrecon 0\.0\.1, "):
        check_workers(Workers({"tcp://a:1": __version__, "tcp://b:1": "0.0.1"}))


# --- the plan ------------------------------------------------------------------------------


def test_the_plan_is_fixed_by_the_study_seed():
    study = load_study(TINY)
    plan = make_plan(study)
    assert len(plan.tasks) == study.tasks == 2 * (2 + 2)  # Saltelli: draws x (inputs + 2)
    again = make_plan(load_study(TINY))
    assert np.array_equal(plan.unit, again.unit) and plan.tasks == again.tasks
    assert plan.fingerprint() == again.fingerprint()
    other = make_plan(dataclasses.replace(study, seed=8))
    assert not np.array_equal(other.unit, plan.unit)
    assert other.parts()["draws"] != plan.parts()["draws"]
    # the seeds given are every draw's search seed; the inputs are the distributions' values
    nominal = load_scenario(SCENARIOS / "oblique_lateral.toml").vehicles[0].mass_kg  # A
    for task in plan.tasks:
        assert task.seed == 3
        u_mu, u_mass = plan.unit[task.row]
        assert task.inputs["vehicles.A.mass_kg"] == pytest.approx(nominal * (0.95 + 0.1 * u_mass))
        from scipy.stats import norm

        assert task.inputs["scene.mu"] == pytest.approx(norm.ppf(u_mu, 0.7, 0.05))
    # without seeds, each task's seed is its place's in the study seed's SeedSequence
    repeats = make_plan(dataclasses.replace(study, seeds=None, repeats=2))
    seeds = [t.seed for t in repeats.tasks]
    assert seeds == [task_seed(7, t.scenario, t.row, t.repeat) for t in repeats.tasks]
    assert len(set(seeds)) == len(seeds) == 16
    expected = np.random.SeedSequence(7, spawn_key=(0, 1, 1)).generate_state(1)[0]
    assert repeats.tasks[3].seed == int(expected)
    # a Latin hypercube puts one draw in each of n equal bins of every input
    lhs = unit_draws("lhs", 10, 3, 1)
    for column in lhs.T:
        assert sorted((column * 10).astype(int)) == list(range(10))


def test_the_bundled_study_is_valid_and_sized_as_its_comment_says():
    study = load_study(BUNDLED)
    assert [s.label for s in study.scenarios] == ["../oblique_lateral.toml", "../oblique_rear.toml"]
    assert [i.field for i in study.inputs] == [
        "scene.mu",
        "vehicles.A.mass_kg",
        "vehicles.B.mass_kg",
    ]
    assert study.sensitivity == "sobol" and study.plan == "saltelli"
    assert study.tasks == 2 * 64 * (3 + 2) == 640
    plan = make_plan(study)
    masses = np.array([t.inputs["vehicles.B.mass_kg"] for t in plan.tasks if t.scenario == 1])
    own = study.scenarios[1].scenario.vehicles[1].mass_kg  # B of the rear case
    assert own * 0.95 <= masses.min() < masses.max() <= own * 1.05


# --- the summary ---------------------------------------------------------------------------


def test_sobol_indices_of_the_study_recover_a_linear_models():
    """y = a mu + b m_A + 0 m_B through the plan (Saltelli design, quantile functions,
    relative masses) and the summary: S1 = ST = a^2 var_i / sum_j a_j^2 var_j."""
    study = dataclasses.replace(load_study(BUNDLED), draws=1024)
    plan = make_plan(study)
    a, b = 1000.0, 1.5 / 1.4  # km/h per unit of mu, per kg of A's mass
    var_mu = 0.05**2
    var_ma = (0.1 * 1400.0) ** 2 / 12.0  # uniform over +-5 % of the lateral case's 1400 kg
    total = a * a * var_mu + b * b * var_ma
    records = {}
    for task in plan.tasks:
        x = task.inputs
        y = a * x["scene.mu"] + b * x["vehicles.A.mass_kg"] + 0.0 * x["vehicles.B.mass_kg"]
        records[task.index] = {"status": "done", "speeds": {"A.speed_kmh": y}}
    summary = summarise(plan, records)
    sobol = summary["scenarios"]["../oblique_lateral.toml"]["speeds"]["A.speed_kmh"]["sobol"]
    expected = {
        "scene.mu": a * a * var_mu / total,  # 0.571...
        "vehicles.A.mass_kg": b * b * var_ma / total,  # 0.428...
        "vehicles.B.mass_kg": 0.0,
    }
    for name, truth in expected.items():
        for index in ("S1", "ST"):
            value, conf = sobol[name][index], sobol[name][f"{index}_conf"]
            assert abs(value - truth) < 0.03, (name, index, value, truth)
            assert conf < 0.1 and abs(value - truth) <= 2 * conf + 1e-3, (name, index, conf)
            assert conf > 0 or truth == value == 0.0  # no effect: exactly none, surely
    spread = summary["scenarios"]["../oblique_lateral.toml"]["speeds"]["A.speed_kmh"]
    assert spread["across_draws"]["sd"] == pytest.approx(np.sqrt(total), rel=0.05)


def test_the_summary_sets_the_spread_beside_the_posterior_intervals():
    study = load_study(TINY)
    plan = make_plan(dataclasses.replace(study, seeds=(1, 2)))
    rng = np.random.default_rng(0)
    records = {}
    for task in plan.tasks:
        centre = 50.0 + task.row
        samples = centre + rng.normal(0, 1, 200)
        records[task.index] = {
            "status": "done",
            "speeds": {"A.speed_kmh": centre + task.repeat},
            "intervals": {
                "A.speed_kmh": {
                    "p05": centre - 1.6,
                    "p50": centre + 0.1 * task.repeat,
                    "p95": centre + 1.6,
                }
            },
            "samples": {"A.speed_kmh": samples.tolist()},
        }
    records[0]["intervals"]["A.speed_kmh"]["p95"] = 60.0  # one task's wider interval
    entry = summarise(plan, records)["scenarios"]["../../scenarios/oblique_lateral.toml"]
    speed = entry["speeds"]["A.speed_kmh"]
    assert speed["output"] == "posterior median"
    p50s = [records[t.index]["intervals"]["A.speed_kmh"]["p50"] for t in plan.tasks]
    assert speed["across_draws"]["p50"] == pytest.approx(np.percentile(p50s, 50), abs=1e-6)
    assert speed["across_draws"]["sd"] == pytest.approx(np.std(p50s, ddof=1), abs=1e-6)
    ends = [records[t.index]["intervals"]["A.speed_kmh"]["p95"] for t in plan.tasks]
    assert speed["posterior"]["p95"] == pytest.approx(np.median(ends), abs=1e-6)
    pooled = np.concatenate([records[t.index]["samples"]["A.speed_kmh"] for t in plan.tasks])
    assert speed["combined"]["p05"] == pytest.approx(np.percentile(pooled, 5), abs=1e-6)
    assert speed["search_sd"] == pytest.approx(np.sqrt(0.1**2 / 2), abs=1e-6)  # seeds 1, 2
    assert speed["sobol"] is not None and "rough" in speed["sobol_note"]
    # a failed task: no Sobol indices (a Saltelli design needs every row), and said so
    records[5] = {"status": "failed", "reason": "no physical impact", "lost": False}
    speed = summarise(plan, records)["scenarios"]["../../scenarios/oblique_lateral.toml"]["speeds"][
        "A.speed_kmh"
    ]
    assert speed["sobol"] is None and "1 of 16 tasks failed or have not run" in speed["sobol_note"]
    assert speed["across_draws"]["n"] == 15


# --- on a cluster --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def client():
    with dask_client(None, 2, allowed_failures=2, dashboard_address=":0") as c:
        c.wait_for_workers(2)
        yield c


@pytest.fixture(scope="module")
def undisturbed(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "undisturbed"
    outcome = run_study(make_plan(load_study(TINY)), out, client)
    assert outcome.ran == 8 and outcome.reused == 0 and not outcome.interrupted
    return out, outcome


def worker_pid(client, address):
    return client.run(os.getpid, workers=[address])[address]


def test_a_worker_killed_during_a_study_changes_no_result(client, undisturbed, tmp_path):
    reference, first = undisturbed
    assert {r["status"] for r in first.records.values()} == {"done"}
    killed = {}

    def kill_a_busy_worker(event):
        if event["event"] != "task" or killed:
            return
        busy = {w: keys for w, keys in client.processing().items() if keys}
        if not busy:  # both finished at once: the next task's turn
            return
        address, keys = next(iter(busy.items()))
        killed.update(address=address, keys=[str(k) for k in keys])
        os.kill(worker_pid(client, address), signal.SIGKILL)

    outcome = run_study(
        make_plan(load_study(TINY)), tmp_path / "killed", client, progress=kill_a_busy_worker
    )
    assert killed, "no worker was busy to kill"
    assert outcome.ran == 8 and not outcome.interrupted
    assert all(r["status"] == "done" for r in outcome.records.values())
    # the killed worker's task was run again, by another worker
    again = [t for t in outcome.plan.tasks if any(k.endswith(t.key) for k in killed["keys"])]
    assert again
    for task in again:
        assert outcome.records[task.index]["worker"] != killed["address"]
    assert without_run_columns(tmp_path / "killed" / RESULTS_CSV) == without_run_columns(
        reference / RESULTS_CSV
    )
    assert summary_of(tmp_path / "killed") == summary_of(reference)
    client.wait_for_workers(2)  # the nanny has started a new one


def test_resume_runs_only_the_tasks_not_done(client, undisturbed, tmp_path):
    reference, _ = undisturbed
    out = tmp_path / "resumed"
    shutil.copytree(reference, out)
    tasks = sorted((out / TASKS_DIR).glob("*.json"))
    for path in tasks[2:5]:
        path.unlink()
    (out / RESULTS_CSV).unlink()
    kept = json.loads(tasks[0].read_text(encoding="utf-8"))
    kept["record"]["time_s"] = 999.0  # a task found done is not run again: this stays
    tasks[0].write_text(json.dumps(kept), encoding="utf-8")
    plan = make_plan(load_study(TINY))
    with pytest.raises(Exception, match="is not empty"):  # neither --force nor --resume
        run_study(plan, out, client)
    outcome = run_study(plan, out, client, resume=True)
    assert (outcome.ran, outcome.reused) == (3, 5)
    assert outcome.records[0]["time_s"] == 999.0
    assert without_run_columns(out / RESULTS_CSV) == without_run_columns(reference / RESULTS_CSV)
    # a study of other draws is refused, naming what differs
    other = make_plan(dataclasses.replace(load_study(TINY), seed=99))
    with pytest.raises(Exception, match=r"written for another study \(what differs: draws\)"):
        run_study(other, out, client, resume=True)


def test_one_worker_on_the_command_line_gives_the_results_of_two(undisturbed, tmp_path, capsys):
    reference, _ = undisturbed
    out = tmp_path / "one"
    code, stdout, err = run_main(capsys, "study", TINY, "--out", out, "--workers", "1")
    assert code == 0, err
    assert "running on a local cluster of 1 process(es), 1 worker thread(s)" in err
    assert "Study tiny: 8 tasks, 8 done, 0 failed" in stdout
    assert "Sobol index" in stdout and "from only 2 base draws: rough" in stdout
    assert without_run_columns(out / RESULTS_CSV) == without_run_columns(reference / RESULTS_CSV)
    assert summary_of(out) == summary_of(reference)
    assert (out / "study_speeds.png").stat().st_size > 0
    assert (out / "study_sensitivity.png").stat().st_size > 0
    workers = {
        row["worker"] for row in csv.DictReader(io.StringIO((out / RESULTS_CSV).read_text()))
    }
    assert len(workers) == 1
    code, _, err = run_main(capsys, "study", TINY, "--out", out, "--workers", "1")
    assert code == 2 and "is not empty" in err  # one study per folder
    code, _, err = run_main(capsys, "study", TINY, "--out", out, "--resume", "--quiet")
    assert code == 0 and without_run_columns(out / RESULTS_CSV) == without_run_columns(
        reference / RESULTS_CSV
    )


def test_the_bundled_study_runs_end_to_end_in_a_tiny_version(client, tmp_path):
    study = dataclasses.replace(load_study(BUNDLED), draws=2, search=TINY_SEARCH)
    outcome = run_study(make_plan(study), tmp_path / "bundled", client)
    summary = outcome.summary
    assert (summary["tasks"], summary["done"], summary["failed"]) == (20, 20, 0)
    for label in ("../oblique_lateral.toml", "../oblique_rear.toml"):
        speeds = summary["scenarios"][label]["speeds"]
        assert set(speeds) == {"A.speed_kmh", "B.speed_kmh"}
        for speed in speeds.values():
            assert set(speed["sobol"]) == {"scene.mu", "vehicles.A.mass_kg", "vehicles.B.mass_kg"}
            assert speed["across_draws"]["n"] == 10 and speed["output"] == "best fit"
    header = (tmp_path / "bundled" / RESULTS_CSV).read_text().splitlines()[0].split(",")
    for column in (
        "scene.mu",
        "vehicles.A.mass_kg",
        "A.speed_kmh",
        "A.speed_kmh_p05",
        "fitness_mm",
        "converged",
        "time_s",
        "worker",
    ):
        assert column in header
    task = json.loads(next((tmp_path / "bundled" / TASKS_DIR).glob("*.json")).read_text())
    assert task["record"]["result"]["run"]["seed"] == 1  # the whole result.json is kept


def test_a_task_whose_workers_keep_dying_is_marked_failed_and_resumed(tmp_path):
    plan = make_plan(dataclasses.replace(load_study(TINY), retries=0))
    with dask_client(None, 1, allowed_failures=0, dashboard_address=":0") as c:
        c.wait_for_workers(1)
        done = threading.Event()

        def kill_the_first_task():
            while not done.is_set():
                busy = {w: keys for w, keys in c.processing().items() if keys}
                if busy:
                    os.kill(worker_pid(c, next(iter(busy))), signal.SIGKILL)
                    return
                time.sleep(0.02)

        killer = threading.Thread(target=kill_the_first_task, daemon=True)
        killer.start()
        try:
            outcome = run_study(plan, tmp_path / "out", c)
        finally:
            done.set()
            killer.join()
        lost = [i for i, r in outcome.records.items() if r["status"] == "failed"]
        assert len(lost) == 1 and outcome.records[lost[0]]["lost"]
        assert "its worker died" in outcome.records[lost[0]]["reason"]
        assert outcome.summary["done"] == 7 and outcome.summary["lost"] == 1
        assert (
            outcome.summary["scenarios"]["../../scenarios/oblique_lateral.toml"]["speeds"][
                "A.speed_kmh"
            ]["sobol"]
            is None
        )
        row = next(
            r
            for r in csv.DictReader(io.StringIO((tmp_path / "out" / RESULTS_CSV).read_text()))
            if r["status"] == "failed"
        )
        assert "its worker died" in row["reason"]
        c.wait_for_workers(1)
        again = run_study(plan, tmp_path / "out", c, resume=True)
        assert (again.ran, again.reused) == (1, 7)
        assert again.summary["done"] == 8 and again.summary["failed"] == 0


def test_a_reconstruction_on_the_cluster_equals_the_serial_one(client, tmp_path, capsys):
    scenario = load_scenario(SCENARIOS / "oblique_rear.toml")
    settings = SearchSettings(
        population=24, generations=3, seed=11, refine_evaluations=80, posterior=False
    )

    def comparable(result):
        data = result.to_dict()
        data.pop(EXECUTION_KEY)
        logbook = [{k: v for k, v in row.items() if k != "elapsed_s"} for row in result.logbook]
        return data, logbook, [(s.vector, s.evaluation) for s in result.hall_of_fame]

    serial = comparable(reconstruct(scenario, settings, runner=SerialRunner()))
    runner = ExecutorRunner(client.get_executor(pure=False), 2)
    assert comparable(reconstruct(scenario, settings, runner=runner)) == serial
    assert comparable(reconstruct(scenario, settings, runner=ClusterRunner(client, 2))) == serial
    # and from the command line, with --scheduler
    address = client.scheduler.address
    tiny = [
        "--population",
        "16",
        "--generations",
        "2",
        "--no-refine",
        "--no-uncertainty",
        "--seed",
        "4",
        "--no-figures",
        "--json",
    ]
    code, _, err = run_main(
        capsys,
        "reconstruct",
        SCENARIOS / "oblique_lateral.toml",
        "--out",
        tmp_path / "dask",
        "--scheduler",
        address,
        *tiny,
    )
    assert code == 0, err
    assert "evaluating on the cluster at" in err and "2 worker thread(s)" in err
    code, _, err = run_main(
        capsys,
        "reconstruct",
        SCENARIOS / "oblique_lateral.toml",
        "--out",
        tmp_path / "serial",
        "--workers",
        "1",
        *tiny,
    )
    assert code == 0, err
    on_cluster = json.loads((tmp_path / "dask" / "result.json").read_text())
    alone = json.loads((tmp_path / "serial" / "result.json").read_text())
    assert on_cluster.pop(EXECUTION_KEY)["workers"] == 2
    alone.pop(EXECUTION_KEY)
    assert on_cluster == alone
    code, _, err = run_main(
        capsys,
        "reconstruct",
        SCENARIOS / "oblique_lateral.toml",
        "--out",
        tmp_path / "both",
        "--scheduler",
        address,
        "--workers",
        "2",
    )
    assert code == 2 and "--workers: contradicts --scheduler" in err
