"""How a run treats its folder, its processes, its signals and its reader: one run per
folder, nothing stale after --force, no worker outliving its run, SIGTERM like Ctrl-C,
a closed pipe that ends quietly, honest warnings, contradictions refused in one line."""

from __future__ import annotations

import errno
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pymrecon import cli
from pymrecon.algorithms.ga import SearchSettings
from pymrecon.errors import InputError
from pymrecon.inference.genes import GeneSpace, genes_at_bounds
from pymrecon.io import atomic, rundir
from pymrecon.io.checkpoint import CHECKPOINT_NAME
from pymrecon.io.scenario_file import load_scenario
from pymrecon.parallel import resources
from pymrecon.parallel.workers import MAX_SPACE_CANDIDATES, spaces_for, usable_workers
from pymrecon.reconstruction import reconstruct

from .conftest import SCENARIOS
from .test_robustness import cli as spawn

LATERAL = SCENARIOS / "oblique_lateral.toml"
TINY = [
    "--population",
    "10",
    "--generations",
    "1",
    "--no-refine",
    "--no-uncertainty",
    "--workers",
    "1",
]


def run_main(capsys, *args):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def children(pid: int) -> set[int]:
    """The processes whose parent is ``pid``."""
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.add(int(entry.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for_workers(proc: subprocess.Popen, count: int = 2, timeout: float = 120) -> set[int]:
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        kids = {k for k in children(proc.pid) if alive(k)}
        if len(kids) >= count:
            return kids
        time.sleep(0.05)
    raise AssertionError("the workers never started")


def gone_within(pids: set[int], seconds: float) -> bool:
    deadline = time.time() + seconds
    while time.time() < deadline:
        if not any(alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


# --- the output folder ---------------------------------------------------------------


def test_a_second_run_in_a_folder_in_use_is_refused_naming_the_running_one(tmp_path, capsys):
    out = tmp_path / "run"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from pymrecon.io.rundir import RunDirectory\n"
            f"with RunDirectory({str(out)!r}):\n"
            "    print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        code, _, err = run_main(capsys, "reconstruct", LATERAL, "--out", out, *TINY, "--force")
        assert code == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert "another pymrecon run is writing here" in lines[0]
        assert f"pid {holder.pid}" in lines[0]
        assert not (out / "result.json").exists()
    finally:
        holder.kill()
        holder.wait()
    # the lock dies with its holder: the folder is free again
    code, _, err = run_main(capsys, "reconstruct", LATERAL, "--out", out, *TINY, "--force")
    assert code == 0, err


def test_force_removes_every_output_of_the_earlier_run(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    stale = ["animation.mp4", "animation.gif", "convergence.png", "rest_overlay.png"]
    for name in [*stale, "result.json", CHECKPOINT_NAME, ".result.json.x1.tmp"]:
        (out / name).write_text("stale")
    (out / "notes.txt").write_text("the analyst's own file")
    code, _, err = run_main(
        capsys, "reconstruct", LATERAL, "--out", out, *TINY, "--force", "--no-figures"
    )
    assert code == 0, err
    for name in stale:
        assert not (out / name).exists(), name
    assert not (out / ".result.json.x1.tmp").exists()
    assert json.loads((out / "result.json").read_text())["run"]["settings"]["population"] == 10
    assert json.loads((out / CHECKPOINT_NAME).read_text())["format"] == "pymrecon-checkpoint"
    assert (out / "notes.txt").read_text() == "the analyst's own file"


def test_a_run_leaves_no_lock_file_and_no_bookkeeping(tmp_path, capsys):
    out = tmp_path / "run"
    code, _, err = run_main(capsys, "reconstruct", LATERAL, "--out", out, *TINY, "--no-figures")
    assert code == 0, err
    names = {p.name for p in out.iterdir()}
    assert names == {
        "result.json",
        "logbook.csv",
        "logbook.json",
        "hall_of_fame.json",
        "scenario.toml",
        CHECKPOINT_NAME,
    }


def test_force_never_removes_the_input_and_keeps_the_old_results_if_the_run_cannot_start(
    tmp_path, capsys
):
    out = tmp_path / "run"
    args = ["reconstruct", LATERAL, "--out", out, *TINY]
    assert run_main(capsys, *args)[0] == 0
    before = (out / "result.json").read_text()
    # the scenario itself in the folder, under the name of an output, with bounds that
    # allow no physical impact: the run is refused, and nothing is lost
    scenario = out / "scenario.toml"
    text = LATERAL.read_text().replace("heading_deg = [45.0, 75.0]", "heading_deg = [-135, -105]")
    scenario.write_text(text)
    code, _, err = run_main(capsys, "reconstruct", scenario, "--out", out, *TINY, "--force")
    assert code == 2 and "search.bounds" in err
    assert scenario.read_text() == text
    assert (out / "result.json").read_text() == before
    assert (out / "convergence.png").is_file()


def test_a_refused_run_never_removes_the_folder_another_run_made(tmp_path, monkeypatch):
    """Two runs start on a new folder at the same instant: the one that did not make it
    (its mkdir found it there) must not remove it when it is refused."""
    out = tmp_path / "new"
    real_mkdir = os.mkdir

    def the_other_run_was_first(path, *args, **kwargs):
        real_mkdir(path, *args, **kwargs)
        raise FileExistsError(17, "File exists", str(path))

    monkeypatch.setattr(rundir.os, "mkdir", the_other_run_was_first)
    folder = rundir.RunDirectory(out)
    folder._make_folders()
    assert folder.created == []
    monkeypatch.setattr(rundir.os, "mkdir", real_mkdir)
    (out / "result.json").write_text("{}")
    with pytest.raises(InputError, match="is not empty"), rundir.RunDirectory(out):
        pass
    assert (out / "result.json").is_file()


def test_resume_without_figures_leaves_no_figure_of_another_solution(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["reconstruct", LATERAL, "--out", out, *TINY]
    assert run_main(capsys, *args)[0] == 0
    assert (out / "rest_overlay.png").is_file()
    code, _, err = run_main(capsys, *args, "--resume", "--no-figures")
    assert code == 0, err
    assert not (out / "rest_overlay.png").exists() and not (out / "convergence.png").exists()
    assert (out / "result.json").is_file()


def test_an_unusable_folder_is_refused_before_the_search_and_no_folder_is_left(
    tmp_path, capsys, monkeypatch
):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run_main(capsys, "reconstruct", LATERAL, "--out", blocker / "sub", *TINY)
    assert code == 2 and str(blocker / "sub") in err and len(err.strip().splitlines()) == 1
    # a full disk: the write check fails, names the user's path, and the new folder goes
    out = tmp_path / "new" / "run"

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(rundir.os, "fsync", full)
    started = time.perf_counter()
    code, _, err = run_main(capsys, "reconstruct", LATERAL, "--out", out, *TINY)
    assert code == 2
    assert err.strip() == (
        f"pymrecon: error: --out: {out}: cannot write here: No space left on device"
    )
    assert time.perf_counter() - started < 5  # refused before any search
    assert not out.exists() and not out.parent.exists()


def test_a_failed_atomic_write_names_the_users_file_not_the_temporary_one(tmp_path, monkeypatch):
    target = tmp_path / "result.json"

    def refuse(**kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / ".result.json.abc.tmp"))

    monkeypatch.setattr(atomic.tempfile, "mkstemp", refuse)
    with pytest.raises(OSError) as caught:
        atomic.write_text_atomic(target, "{}")
    assert caught.value.filename == str(target)


# --- processes and signals -----------------------------------------------------------

BIG = [
    "--population",
    "3000",
    "--generations",
    "4",
    "--threshold-mm",
    "0",  # every generation (the case's first one fits within its 3 m hand-over)
    "--no-refine",
    "--no-uncertainty",
    "--workers",
    "2",
]


def without_repair(tmp_path: Path) -> Path:
    """The lateral case without the repair's redraws: its workers start at once."""
    path = tmp_path / "no_repair.toml"
    text = LATERAL.read_text().replace("[search]\n", "[search]\nrepair_tries = 0\n", 1)
    assert "repair_tries = 0" in text
    path.write_text(text)
    return path


def test_sigterm_ends_the_generation_writes_the_checkpoint_and_exits_143(tmp_path):
    out = tmp_path / "run"
    proc = spawn("reconstruct", without_repair(tmp_path), "--out", out, *BIG, "--no-figures")
    workers = wait_for_workers(proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert f"--out {out} --resume" in err
    state = json.loads((out / CHECKPOINT_NAME).read_text())["state"]
    assert state["phase"] == "ga"
    result = json.loads((out / "result.json").read_text())
    assert "interrupted" in result["run"]["stop_reason"]
    assert any("interrupted" in w for w in result["warnings"])
    assert gone_within(workers, 5)


@pytest.mark.parametrize("first", [signal.SIGINT, signal.SIGTERM])
def test_a_second_signal_aborts_at_once_workers_included(tmp_path, first):
    out = tmp_path / "run"
    scenario = without_repair(tmp_path)
    proc = spawn("reconstruct", scenario, "--out", out, "--population", "20000", *BIG[2:])
    workers = wait_for_workers(proc)
    proc.send_signal(first)
    time.sleep(0.3)
    sent = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert time.perf_counter() - sent < 5
    assert proc.returncode == 143 and "Traceback" not in err
    assert gone_within(workers, 3)


def test_workers_die_with_the_main_process_even_under_sigkill(tmp_path):
    proc = spawn("reconstruct", without_repair(tmp_path), "--out", tmp_path / "run", *BIG)
    workers = wait_for_workers(proc)
    proc.kill()
    proc.wait()
    assert gone_within(workers, 3)


def test_workers_are_capped_at_what_can_work(tmp_path, capsys):
    code, _, err = run_main(
        capsys, "reconstruct", LATERAL, "--out", tmp_path / "r", *TINY[:-2], "--workers", "64"
    )
    assert code == 0, err
    used = json.loads((tmp_path / "r" / "result.json").read_text())["execution"]["workers"]
    assert used == min(os.cpu_count() or 1, 2) < 64  # 2 = the default evaluation spaces
    assert f"using {used} worker" in err and "not 64" in err
    n, why = usable_workers(64, 100, 2)
    assert n <= 2 and why
    assert usable_workers(1, 100, 2) == (1, "")
    assert spaces_for(100, 2) == 2 and spaces_for(1, 2) == 1
    assert spaces_for(10 * MAX_SPACE_CANDIDATES + 1, 2) == 11


def test_a_closed_stdout_ends_quietly_and_the_work_is_kept(tmp_path):
    read, write = os.pipe()
    os.close(read)  # nobody reads: every write to stdout fails with EPIPE
    try:
        sim = subprocess.run(
            [sys.executable, "-m", "pymrecon.cli", "simulate", str(LATERAL), "--json"],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
        out = tmp_path / "run"
        command = ["reconstruct", str(LATERAL), "--out", str(out), *TINY, "--no-figures"]
        rec = subprocess.run(
            [sys.executable, "-m", "pymrecon.cli", *command],
            stdout=write,
            stderr=write,
            timeout=120,
        )
    finally:
        os.close(write)
    assert sim.returncode == 0 and sim.stderr == ""
    assert rec.returncode == 0
    assert (out / "result.json").is_file()


# --- honest reporting ----------------------------------------------------------------


def test_an_unconverged_run_and_genes_on_their_bounds_are_warned_about_and_stored(tmp_path, capsys):
    scenario = tmp_path / "narrow.toml"
    text = LATERAL.read_text().replace("collision_x_m = [-0.5, 0.5]", "collision_x_m = [1.5, 2]")
    scenario.write_text(text)
    out = tmp_path / "run"
    code, stdout, err = run_main(
        capsys, "reconstruct", scenario, "--out", out, *TINY, "--threshold-mm", "1"
    )
    assert code == 0, err
    data = json.loads((out / "result.json").read_text())
    assert data["converged"] is False and data["fitness_mm"] > 1
    warnings = data["warnings"]
    assert any("did not converge" in w for w in warnings)
    assert "WARNING: the search did not converge" in stdout
    # the truth is at x = 0: placement holds the collision place on a bound of [1.5, 2]
    on_bounds = data["genes_at_bounds"]
    assert set(on_bounds) & {"collision_x_m", "collision_y_m"}
    for name, side in on_bounds.items():
        gene = data["genes"][name]
        assert gene["value"] == pytest.approx(gene[side], abs=1e-3 * (gene["high"] - gene["low"]))
        text = next(w for w in warnings if w.startswith(f"{name} = "))
        assert f"is on its {side} bound" in text and f"WARNING: {text}" in stdout


def test_genes_at_bounds_sees_only_real_bounds():
    space = GeneSpace.from_scenario(load_scenario(LATERAL))
    names = list(space.names)
    middle = (space.low + space.high) / 2
    assert genes_at_bounds(space, middle) == {}
    low = middle.copy()
    low[names.index("B.speed_kmh")] = space.low[names.index("B.speed_kmh")]
    assert genes_at_bounds(space, low) == {"B.speed_kmh": "low"}


def test_bounds_that_exclude_every_physical_impact_stop_the_run_naming_them(tmp_path, capsys):
    scenario = tmp_path / "away.toml"
    text = LATERAL.read_text().replace("heading_deg = [45.0, 75.0]", "heading_deg = [-135, -105]")
    scenario.write_text(text)
    started = time.perf_counter()
    code, _, err = run_main(capsys, "reconstruct", scenario, "--out", tmp_path / "r", *TINY)
    assert code == 2
    error = [line for line in err.splitlines() if line.startswith("pymrecon: error:")]
    assert len(error) == 1 and "Traceback" not in err
    assert f"{scenario}: search.bounds: none of the 10 initial candidates" in error[0]
    assert "search.bounds.B.heading_deg" in error[0]
    assert time.perf_counter() - started < 20
    assert not (tmp_path / "r" / "result.json").exists()


def test_bounds_with_a_physical_part_still_search():
    scenario = load_scenario(LATERAL)
    result = reconstruct(
        scenario,
        SearchSettings(population=10, generations=1, refine_evaluations=0, posterior=False),
        workers=1,
    )
    assert result.best.physical


# --- settings that contradict each other ---------------------------------------------


def test_contradicting_settings_name_both_and_where_each_came_from(tmp_path, capsys):
    out = tmp_path / "r"
    code, _, err = run_main(capsys, "reconstruct", LATERAL, "--out", out, "--population", "2")
    assert code == 2
    assert err.strip() == (
        f"pymrecon: error: --population: elite = 5 (search.elite in {LATERAL}) must be >= 0 "
        "and below the population, with population = 2 (--population, command line)"
    )
    code, _, err = run_main(
        capsys, "reconstruct", LATERAL, "--out", out, "--no-refine", "--refine-evaluations", "9"
    )
    assert code == 2 and "--refine-evaluations: contradicts --no-refine" in err
    code, _, err = run_main(capsys, "reconstruct", LATERAL, "--out", out, "--force", "--resume")
    assert code == 2 and "--force: contradicts --resume" in err
    assert not out.exists()


# --- memory --------------------------------------------------------------------------


def test_a_run_that_would_not_fit_in_memory_is_refused_before_it_starts(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.setattr(resources, "available_memory_bytes", lambda: 4 << 30)
    code, _, err = run_main(
        capsys, "reconstruct", LATERAL, "--out", tmp_path / "r", "--population", "1000000"
    )
    assert code == 2
    assert err.startswith("pymrecon: error: --population: a run of 1000000 candidates")
    assert "4.0 GB is available" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_the_memory_estimate_grows_with_the_work():
    base = dict(
        genes=9, population=100, generations=20, refine_evaluations=3000, evaluation_spaces=2
    )
    one = resources.estimate_memory_bytes(**base, workers=1)
    assert resources.estimate_memory_bytes(**base, workers=2) > one
    bigger = {**base, "population": 100_000}
    assert resources.estimate_memory_bytes(**bigger, workers=1) > 100 * one / 10
    longer = {**base, "generations": 200}
    assert resources.estimate_memory_bytes(**longer, workers=1) > one


# --- progress ------------------------------------------------------------------------


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def refine_rows(n: int, seconds: float) -> list[dict]:
    return [
        {"gen": 10 + i, "best": 1.0 / (i + 1), "nevals": 40, "elapsed_s": i * seconds / n}
        | {"phase": "refine"}
        for i in range(n)
    ]


def test_progress_in_a_log_has_no_carriage_returns_and_few_refinement_lines(monkeypatch):
    log = io.StringIO()
    progress = cli._Progress(20, stream=log)
    clock = iter(range(0, 10_000, 1))
    monkeypatch.setattr(cli.time, "monotonic", lambda: next(clock) * 0.05)  # 100 rows in 5 s
    for row in refine_rows(100, 5.0):
        progress(row)
    progress.close()
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert 1 <= len(lines) <= 2  # the first, and the last held back till the end
    assert lines[-1].startswith("refine  109")


def test_progress_on_a_terminal_updates_one_line_for_the_refinement():
    term = Terminal()
    progress = cli._Progress(20, stream=term)
    for row in refine_rows(50, 2.0):
        progress(row)
    progress.close()
    assert term.getvalue().count("\n") == 1 and term.getvalue().count("\r") == 50


def test_time_left_comes_from_the_generations_after_the_first():
    log = io.StringIO()
    progress = cli._Progress(20, stream=log)
    row = {"best": 1.0, "mean": 2.0, "infeasible": 0, "phase": "ga"}
    progress({**row, "gen": 0, "elapsed_s": 4.0})  # start-up: compilation, workers
    progress({**row, "gen": 1, "elapsed_s": 4.2})
    lines = log.getvalue().splitlines()
    assert "left" not in lines[0]
    assert lines[1].endswith("GA at most about 4 s left")  # 0.2 s x 19, not 4.2 / 1 x 19


def test_a_long_batch_reports_its_progress(monkeypatch):
    log = io.StringIO()
    progress = cli._Progress(20, stream=log)
    now = [0.0]
    monkeypatch.setattr(cli.time, "monotonic", lambda: now[0])
    progress.batch(0, 1000)
    now[0] = 1.0
    progress.batch(100, 1000)  # too early to say anything
    now[0] = 20.0
    progress.batch(500, 1000)
    assert log.getvalue() == "  evaluating: 500 of 1000 candidates (50 %), 20 s\n"


def test_a_slow_start_says_what_is_happening(capsys):
    with cli._say_if_slow("loading", after_s=0.05):
        time.sleep(0.3)
    with cli._say_if_slow("never shown", after_s=5):
        pass
    assert capsys.readouterr().err == "pymrecon: loading\n"


def test_a_resumed_run_says_where_it_resumes(tmp_path, capsys):
    out = tmp_path / "r"
    args = ["reconstruct", LATERAL, "--out", out, *TINY]
    assert run_main(capsys, *args)[0] == 0
    code, _, err = run_main(capsys, *args, "--resume")
    assert code == 0, err
    assert f"pymrecon: resuming at generation 1 from {out / CHECKPOINT_NAME}" in err


# --- results written from Python ---------------------------------------------------


def test_a_result_written_from_python_can_be_rendered(tmp_path, capsys):
    """The scenario script builds its case in Python (no file): its results folder still
    gets a scenario.toml that `pymrecon render DIR` reads, with a matching hash."""
    import hashlib
    import importlib.util

    spec = importlib.util.spec_from_file_location("build", SCENARIOS / "build_in_python.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    scenario = module.build()
    assert scenario.source is None
    result = reconstruct(
        scenario,
        SearchSettings(population=8, generations=1, refine_evaluations=0, posterior=False),
        workers=1,
    )
    out = tmp_path / "run"
    result.write(out, figures=False)
    data = json.loads((out / "result.json").read_text())
    copy = (out / "scenario.toml").read_bytes()
    assert data["scenario_sha256"] == hashlib.sha256(copy).hexdigest()
    reread = load_scenario(out / "scenario.toml")
    assert GeneSpace.from_scenario(reread).names == result.space.names
    gif = tmp_path / "clip.gif"
    code, stdout, err = run_main(
        capsys, "render", out, "--out", gif, "--size", "64x48", "--fps", "4", "--speed", "8"
    )
    assert code == 0, err
    assert gif.read_bytes()[:6] == b"GIF89a" and f"wrote {gif}" in stdout
