"""The cost of the Dask path against the process pool, per task.

    python tools/bench_study.py [--workers 2] [--tasks 24] [--population 12]
        [--generations 2] [--batches 20] [--batch-population 100]

Two measurements, each after a warm-up (workers started, pymrecon imported, the kernel
loaded) so that only the steady state is timed; the start-up is printed apart:

- Study tasks (whole reconstructions, pymrecon.study.task.run_task): ``--tasks`` tiny
  reconstructions of the lateral paper case on a local Dask cluster of ``--workers``
  processes (one thread each, submitted as the study does, one per worker thread at a
  time) and on a ``concurrent.futures`` process pool of as many processes (all submitted
  at once). The overhead per task is (wall time x workers - the tasks' own time) / tasks:
  what each task costs beyond its reconstruction (scheduling, pickling, the round trip).
- Candidate chunks (``reconstruct --scheduler``): ``--batches`` batches of
  ``--batch-population`` candidates, each cut into ``evaluation_spaces`` = 2 chunks, on
  pymrecon's ProcessRunner and on ExecutorRunner(client.get_executor()); the overhead per
  chunk is the difference of the times per batch divided by the chunks.

Run it on an otherwise idle machine; each time is the best of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.scenario_file import load_scenario
from pymrecon.parallel.cluster import dask_client
from pymrecon.parallel.runner import BatchEvaluator, ExecutorRunner
from pymrecon.parallel.workers import ProcessRunner
from pymrecon.study.plan import make_plan
from pymrecon.study.spec import load_study
from pymrecon.study.task import run_task

ROOT = Path(__file__).resolve().parent.parent


def payloads(tasks: int, population: int, generations: int) -> list[dict]:
    import dataclasses

    study = load_study(ROOT / "tests" / "studies" / "tiny.toml")
    search = {**study.search, "population": population, "generations": generations}
    study = dataclasses.replace(study, search=search, seeds=None, repeats=max(1, tasks // 8 + 1))
    plan = make_plan(study)
    return [plan.payload(t) for t in plan.tasks[:tasks]]


def dask_tasks(client, items: list[dict]) -> tuple[float, float]:
    """Wall time and the tasks' own time, one task per worker thread at a time."""
    from distributed import as_completed

    from pymrecon.parallel.cluster import cluster_threads

    limit = cluster_threads(client)
    todo = list(items)
    own = 0.0
    start = time.perf_counter()
    finished = as_completed(loop=client.loop)
    for _ in range(min(limit, len(todo))):
        finished.add(client.submit(run_task, todo.pop(0), pure=False))
    for future in finished:
        own += future.result()["time_s"]
        future.release()
        if todo:
            finished.add(client.submit(run_task, todo.pop(0), pure=False))
    return time.perf_counter() - start, own


def pool_tasks(pool, items: list[dict]) -> tuple[float, float]:
    start = time.perf_counter()
    own = sum(r["time_s"] for r in pool.map(run_task, items))
    return time.perf_counter() - start, own


def batches(problem, n: int, population: int) -> list[list[list[float]]]:
    rng = np.random.default_rng(0)
    low, high = problem.space.low, problem.space.high
    return [(low + rng.random((population, len(low))) * (high - low)).tolist() for _ in range(n)]


def time_batches(runner, problem, work) -> float:
    evaluate = BatchEvaluator(problem, runner, 2)
    start = time.perf_counter()
    for vectors in work:
        evaluate(vectors, placed=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--tasks", type=int, default=24)
    parser.add_argument("--population", type=int, default=12)
    parser.add_argument("--generations", type=int, default=2)
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--batch-population", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    w = args.workers
    items = payloads(args.tasks, args.population, args.generations)
    problem = ReconstructionProblem.from_scenario(
        load_scenario(ROOT / "scenarios/oblique_lateral.toml")
    )
    work = batches(problem, args.batches, args.batch_population)
    chunks = 2 * args.batches

    start = time.perf_counter()
    with dask_client(None, w, dashboard_address=":0") as client:
        client.wait_for_workers(w)
        started = time.perf_counter() - start
        dask_tasks(client, items[: 2 * w])  # warm-up: imports, kernel
        d = min((dask_tasks(client, items) for _ in range(args.repeat)), key=lambda r: r[0])
        runner = ExecutorRunner(client.get_executor(pure=False), w)
        time_batches(runner, problem, work[:2])
        dask_batches = min(time_batches(runner, problem, work) for _ in range(args.repeat))
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=w) as pool:
        list(pool.map(run_task, items[: 2 * w]))
        pool_started = time.perf_counter() - start
        p = min((pool_tasks(pool, items) for _ in range(args.repeat)), key=lambda r: r[0])
    with ProcessRunner(w) as runner:
        time_batches(runner, problem, work[:2])
        pool_batches = min(time_batches(runner, problem, work) for _ in range(args.repeat))

    n = len(items)
    print(
        f"{n} study tasks (population {args.population}, {args.generations} generations), "
        f"{w} workers:"
    )
    for name, (wall, own) in (("Dask LocalCluster", d), ("process pool", p)):
        print(
            f"  {name:<18} wall {wall:6.2f} s, the tasks' own {own:6.2f} s, mean task "
            f"{own / n * 1000:6.1f} ms, overhead per task {(wall * w - own) / n * 1000:6.1f} ms"
        )
    print(
        f"  start-up with warm-up: Dask cluster {started:.2f} s to its workers (then "
        f"imports on first use); pool {pool_started:.2f} s including its warm-up tasks"
    )
    print(f"{args.batches} batches of {args.batch_population} candidates in 2 chunks each:")
    print(
        f"  ProcessRunner {pool_batches / args.batches * 1000:7.1f} ms a batch; Dask executor "
        f"{dask_batches / args.batches * 1000:7.1f} ms a batch; Dask's extra per chunk "
        f"{(dask_batches - pool_batches) / chunks * 1000:+6.1f} ms"
    )


if __name__ == "__main__":
    main()
