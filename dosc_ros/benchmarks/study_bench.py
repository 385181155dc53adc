"""Speed of the study engine: runs per second against the Dask workers, and its overhead.

Throughput: the same batch of offline runs (Example 1, the paper's method,
tau = 0.02 s, --duration simulated seconds each) in this process and on an
embedded Dask LocalCluster of 1 and 2 worker processes (one thread each);
runs per second from the first submission to the last result (the cluster's
start-up is printed apart). Overhead: --tiny runs of 10 samples each (almost
no computation) through the Dask engine and through a plain
``concurrent.futures.ProcessPoolExecutor`` of the same size: the wall time
per run of each, and the difference, which is what the engine adds to a run.
Every worker (and this process) runs one run before the clock starts, so
imports and first-run costs are left out. The load average is printed before
and after: on a shared machine the figures move with it.
"""

from __future__ import annotations

import os
import time


def add_arguments(parser) -> None:
    parser.add_argument("--runs", type=int, default=12, help="runs per batch (default 12)")
    parser.add_argument("--duration", type=float, default=3.0,
                        help="simulated seconds of each run (default 3)")
    parser.add_argument("--tiny", type=int, default=200,
                        help="10-sample runs for the overhead figure (default 200)")
    parser.add_argument("--workers", type=str, default="1,2",
                        help="worker counts to time (default 1,2)")


def _tasks(count: int, duration: float) -> list[tuple]:
    from ..analysis.study_design import run_key
    from ..core.config import example_config_path, load_suite_params
    tasks = []
    for j in range(count):
        # x0 differs by 1e-9 per run, so every run has its own key (and the same cost).
        params = load_suite_params(example_config_path(1), {
            "tau.offset": 0.02, "tau.amplitude": 0.0, "duration": duration,
            "x0": [0.5 + 1e-9 * j, 0.0, 0.0]})
        tasks.append((run_key(params), params, 0.05))
    return tasks


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def time_engine(tasks, workers: int | None) -> tuple[float, float]:
    """(start-up s, batch wall s) on ``workers`` Dask workers (None: in this process)."""
    from ..analysis.engine import Engine
    from ..analysis.study import execute
    start = time.perf_counter()
    with Engine(jobs=workers or 1, serial=workers is None) as engine:
        if engine.client is not None:
            engine.client.run(_warm, 0)    # every worker imports the simulator first
        else:
            execute(tasks[0])              # and so does this process
        ready = time.perf_counter()
        engine.run(execute, tasks)
        return ready - start, time.perf_counter() - ready


def time_pool(tasks, workers: int) -> tuple[float, float]:
    """(start-up s, batch wall s) on a ProcessPoolExecutor of ``workers`` processes."""
    from concurrent.futures import ProcessPoolExecutor

    from ..analysis.study import execute
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        # Start every worker process (and its imports) before the clock of the batch.
        list(pool.map(_warm, range(workers), chunksize=1))
        ready = time.perf_counter()
        list(pool.map(execute, tasks))
        return ready - start, time.perf_counter() - ready


def _warm(_):
    """Import the simulator and build one run's objects (the workers' first-run costs)."""
    from ..analysis.study import execute
    execute(_tasks(1, 0.001)[0])
    return os.getpid()


def main(args) -> int:
    from ..errors import CommandLineError
    try:
        counts = [int(v) for v in args.workers.split(",")]
    except ValueError:
        raise CommandLineError(f"--workers: expected comma-separated integers, got "
                               f"{args.workers!r}") from None
    if any(c < 1 for c in counts) or args.runs < 1 or args.tiny < 1 or not args.duration > 0:
        raise CommandLineError("--workers, --runs, --tiny must be >= 1 and --duration > 0")
    print(f"bench study: load average before {_load()} (1, 5, 15 min), "
          f"{os.cpu_count()} CPUs")
    tasks = _tasks(args.runs, args.duration)
    print(f"throughput: {args.runs} runs of Example 1 (paper, tau = 0.02 s, "
          f"{args.duration:g} s simulated each)")
    _, serial = time_engine(tasks, None)
    print(f"  in this process (serial):  {args.runs / serial:6.2f} runs/s  "
          f"({serial / args.runs * 1e3:.0f} ms a run)")
    base = args.runs / serial
    for workers in counts:
        startup, wall = time_engine(tasks, workers)
        rate = args.runs / wall
        print(f"  Dask, {workers} worker(s):        {rate:6.2f} runs/s  "
              f"({rate / base:.2f}x serial; cluster start-up {startup:.1f} s)")
    tiny = _tasks(args.tiny, 0.01)
    workers = max(counts)
    print(f"overhead: {args.tiny} runs of 10 samples each on {workers} worker process(es)")
    _, dask_wall = time_engine(tiny, workers)
    pool_startup, pool_wall = time_pool(tiny, workers)
    _, serial_wall = time_engine(tiny, None)
    per_dask, per_pool = dask_wall / args.tiny * 1e3, pool_wall / args.tiny * 1e3
    print(f"  serial, in this process:   {serial_wall / args.tiny * 1e3:6.2f} ms a run "
          "(the run itself)")
    print(f"  ProcessPoolExecutor:       {per_pool:6.2f} ms a run (start-up "
          f"{pool_startup:.1f} s)")
    print(f"  Dask engine:               {per_dask:6.2f} ms a run")
    print(f"  engine overhead over the plain pool: {per_dask - per_pool:+.2f} ms a run")
    print(f"load average after {_load()}")
    return 0
