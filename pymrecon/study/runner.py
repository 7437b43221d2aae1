"""Running a study on a Dask cluster, saving each task as it finishes.

DIR gets ``study.json`` (the plan: scenarios, inputs, unit draws, every task and its seed,
and a fingerprint of each part), ``tasks/KEY.json`` per finished task (written atomically
by this process, the client, so the workers need no access to DIR), then ``results.csv``
(and ``results.parquet`` where pyarrow is installed), ``summary.json`` and the figures.

- Resume: ``resume`` runs only the tasks without a file (or whose file was written for
  other inputs, or that were lost with their worker); a DIR whose study.json was written
  for another plan is refused, naming the parts that differ.
- A worker that dies: Dask runs its task again elsewhere (the scheduler's
  ``allowed-failures``, which a local cluster sets to the study's ``retries``); a task that
  raises is run again ``retries`` times (Dask's ``retries=``). After that the task is
  marked failed with the reason and the study goes on; a task lost with its workers is
  run again by the next ``resume``.
- The same results whatever runs the study: the tasks, their inputs and seeds are fixed by
  the plan, and each reconstruction runs on one thread; the rows are in the plan's order.
- At most one task per worker thread is in the cluster at a time, so a stop
  (``should_stop``) lets the tasks under way finish, saves them, and starts no other.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymrecon.errors import InputError
from pymrecon.io import jsontext
from pymrecon.io.atomic import write_bytes_atomic, write_text_atomic
from pymrecon.io.rundir import RunDirectory
from pymrecon.parallel.cluster import cluster_threads, cluster_workers
from pymrecon.study.plan import Plan, Task
from pymrecon.study.summary import (
    columns,
    results_csv,
    results_parquet,
    rows,
    speed_names,
    summarise,
)
from pymrecon.study.task import run_task

STUDY_JSON = "study.json"
TASKS_DIR = "tasks"
RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"
SUMMARY_JSON = "summary.json"
SPEEDS_PNG = "study_speeds.png"
SENSITIVITY_PNG = "study_sensitivity.png"
#: Everything a study writes into its folder (what --force removes first).
STUDY_OUTPUTS = (
    STUDY_JSON,
    TASKS_DIR,
    RESULTS_CSV,
    RESULTS_PARQUET,
    SUMMARY_JSON,
    SPEEDS_PNG,
    SENSITIVITY_PNG,
)
TASK_FORMAT = 1
#: Hears of the study as it goes: {"event": "start", "total", "reused", "todo"}, then
#: {"event": "task", "task", "record", "label"} for each task finished here.
StudyProgress = Callable[[dict[str, Any]], None]


@dataclass
class StudyOutcome:
    """What a run of a study did: every finished task's record by task index, the
    summary, the files written, how many tasks ran here and how many were found done."""

    plan: Plan
    records: dict[int, dict[str, Any]]
    summary: dict[str, Any]
    paths: list[Path] = field(default_factory=list)
    ran: int = 0
    reused: int = 0
    interrupted: bool = False
    wall_time_s: float = 0.0


def task_path(directory: Path, task: Task) -> Path:
    return directory / TASKS_DIR / f"{task.key}.json"


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def saved_records(plan: Plan, directory: Path) -> dict[int, dict[str, Any]]:
    """The records of the tasks saved in ``directory`` that this plan can take as they are:
    written for the same task and inputs, and not lost with a worker (those run again)."""
    out = {}
    for task in plan.tasks:
        data = _read_json(task_path(directory, task))
        if not isinstance(data, dict) or data.get("format") != TASK_FORMAT:
            continue
        if data.get("fingerprint") != plan.task_fingerprint(task):
            continue
        record = data.get("record")
        if not isinstance(record, dict) or record.get("status") not in ("done", "failed"):
            continue
        if record.get("lost"):
            continue
        out[task.index] = record
    return out


def check_resumable(plan: Plan, directory: Path) -> bool:
    """Whether DIR holds this plan's study (True), or nothing of a study yet (False); a
    DIR of another plan, or of something else, is refused in one line."""
    where = directory / STUDY_JSON
    data = _read_json(where)
    if data is None:
        if where.exists():
            raise InputError("--resume", "unreadable (not valid JSON)", str(where))
        if (directory / TASKS_DIR).exists():
            raise InputError("--resume", f"{directory}: has tasks/ but no {STUDY_JSON}")
        others = [p.name for p in directory.iterdir() if not p.name.startswith(".")]
        if others:
            raise InputError("--resume", f"{directory}: holds no study to resume (no {STUDY_JSON})")
        return False
    if not isinstance(data, dict) or data.get("format") != 1:
        raise InputError("--resume", "not a pymrecon study", str(where))
    if data.get("fingerprint") != plan.fingerprint():
        theirs = data.get("parts") if isinstance(data.get("parts"), dict) else {}
        differ = [k for k, v in plan.parts().items() if theirs.get(k) != v]
        raise InputError(
            "--resume",
            f"was written for another study (what differs: {', '.join(differ) or 'the plan'}): "
            "resume with the same study file and scenarios, or start anew with --force or in "
            "a new folder",
            str(where),
        )
    return True


def _failure(exc: BaseException, retries: int) -> dict[str, Any]:
    """The record of a task whose future failed."""
    try:
        from distributed import KilledWorker
    except ImportError:  # pragma: no cover - the futures are Dask's
        KilledWorker = ()  # type: ignore[assignment]
    if isinstance(exc, KilledWorker):
        return {
            "status": "failed",
            "lost": True,
            "reason": f"its worker died each of the {retries + 1} times it ran (Dask: "
            f"{str(exc).splitlines()[0] if str(exc) else 'KilledWorker'}); --resume runs it "
            "again",
        }
    text = str(exc).splitlines()[0] if str(exc) else ""
    return {
        "status": "failed",
        "lost": False,
        "reason": f"{type(exc).__name__}{': ' + text if text else ''} (tried {retries + 1} times)",
    }


def run_study(
    plan: Plan,
    out: str | Path | RunDirectory,
    client: Any,
    *,
    force: bool = False,
    resume: bool = False,
    progress: StudyProgress | None = None,
    should_stop: Callable[[], bool] | None = None,
    figures: bool = True,
) -> StudyOutcome:
    """Run the tasks of ``plan`` not yet done in ``out`` on ``client``'s cluster, then
    write the results. ``out`` is a folder (taken here with the run-folder rules:
    ``force`` replaces an earlier study, ``resume`` continues it) or a RunDirectory
    already held. ``should_stop`` (asked after each task) stops the study once the tasks
    under way have finished and been saved."""
    start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if isinstance(out, RunDirectory):
            folder = out
        else:
            folder = stack.enter_context(
                RunDirectory(
                    out,
                    force=force,
                    resume=resume,
                    outputs=STUDY_OUTPUTS,
                    keep=[plan.study.source, *(s.path for s in plan.study.scenarios)],
                )
            )
        directory = folder.path
        resuming = (resume or folder.resume) and check_resumable(plan, directory)
        if resuming:
            records = saved_records(plan, directory)
            for stale in (directory / TASKS_DIR).glob(".*.tmp"):
                stale.unlink(missing_ok=True)
        else:
            folder.clear_outputs()
            records = {}
            write_text_atomic(
                directory / STUDY_JSON, jsontext.dumps(plan.describe(), indent=1) + "\n"
            )
            (directory / TASKS_DIR).mkdir(exist_ok=True)
        reused = len(records)
        todo = deque(t for t in plan.tasks if t.index not in records)
        if progress is not None:
            progress(
                {"event": "start", "total": len(plan.tasks), "reused": reused, "todo": len(todo)}
            )
        ran = _run(plan, directory, client, todo, records, progress, should_stop)
        outcome = StudyOutcome(
            plan=plan,
            records=records,
            summary={},
            ran=ran,
            reused=reused,
            interrupted=bool(todo),
        )
        outcome.wall_time_s = time.perf_counter() - start
        outcome.paths = write_outputs(outcome, directory, client, figures=figures)
    return outcome


def _run(
    plan: Plan,
    directory: Path,
    client: Any,
    todo: deque[Task],
    records: dict[int, dict[str, Any]],
    progress: StudyProgress | None,
    should_stop: Callable[[], bool] | None,
) -> int:
    """Submit the tasks of ``todo`` (it keeps those not started), one per worker thread at
    a time; save each as it finishes. Returns how many finished here."""
    from distributed import as_completed

    retries = plan.study.retries
    short = plan.fingerprint()[:10]
    running: dict[Any, Task] = {}
    finished = as_completed(loop=client.loop)
    ran = 0

    def top_up() -> None:
        if should_stop is not None and should_stop():
            return
        limit = max(1, cluster_threads(client))
        while todo and len(running) < limit:
            task = todo.popleft()
            future = client.submit(
                run_task,
                plan.payload(task),
                key=f"pymrecon-study-{short}-{task.key}",
                retries=retries,
                pure=False,
            )
            running[future] = task
            finished.add(future)

    try:
        top_up()
        for future in finished:
            task = running.pop(future)
            try:
                record = future.result()
            except Exception as exc:  # the task's own error after its retries, or a death
                record = _failure(exc, retries)
            future.release()
            save_task(plan, directory, task, record)
            records[task.index] = record
            ran += 1
            if progress is not None:
                label = plan.study.scenarios[task.scenario].label
                progress({"event": "task", "task": task, "record": record, "label": label})
            top_up()
    finally:
        if running:  # an abort: nothing of this study stays in the cluster
            with contextlib.suppress(Exception):
                client.cancel(list(running))
            for task in reversed(running.values()):
                todo.appendleft(task)
    return ran


def save_task(plan: Plan, directory: Path, task: Task, record: dict[str, Any]) -> Path:
    """DIR/tasks/KEY.json, atomically."""
    path = task_path(directory, task)
    data = {
        "format": TASK_FORMAT,
        "key": task.key,
        "fingerprint": plan.task_fingerprint(task),
        "task": task.to_dict(),
        "record": record,
    }
    write_text_atomic(path, jsontext.dumps(data, indent=1) + "\n")
    return path


def write_outputs(
    outcome: StudyOutcome, directory: Path, client: Any = None, figures: bool = True
) -> list[Path]:
    """results.csv (and .parquet), summary.json and (``figures``) the figures, from the
    records; the summary goes to ``outcome.summary``."""
    plan = outcome.plan
    speeds = speed_names(plan)
    header = columns(plan, speeds)
    table = rows(plan, outcome.records, speeds)
    paths = []
    write_text_atomic(directory / RESULTS_CSV, results_csv(header, table))
    paths.append(directory / RESULTS_CSV)
    parquet = results_parquet(header, table)
    if parquet is not None:
        write_bytes_atomic(directory / RESULTS_PARQUET, parquet)
        paths.append(directory / RESULTS_PARQUET)
    summary = summarise(plan, outcome.records)
    outcome.summary = summary
    execution: dict[str, Any] = {
        "wall_time_s": round(outcome.wall_time_s, 3),
        "ran": outcome.ran,
        "reused": outcome.reused,
    }
    if client is not None:
        with contextlib.suppress(Exception):
            execution["workers"] = cluster_workers(client)
    write_text_atomic(
        directory / SUMMARY_JSON,
        jsontext.dumps({**summary, "execution": execution}, indent=1) + "\n",
    )
    paths.append(directory / SUMMARY_JSON)
    if figures and summary["done"]:
        from pymrecon.plot.figures import save_figure
        from pymrecon.plot.study import sensitivity_figure, speeds_figure

        paths.append(save_figure(speeds_figure(summary), directory / SPEEDS_PNG))
        figure = sensitivity_figure(summary)
        if figure is not None:
            paths.append(save_figure(figure, directory / SENSITIVITY_PNG))
    return paths
