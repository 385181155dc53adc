"""Speed of the gain search: trials per second on the Dask engine, and its overhead per trial.

One search (the PID baseline on Example 2 at tau = 0.1 s, --duration simulated
seconds per run, TPE, --trials trials in batches of --batch) is run four ways,
each from a fresh journal: in a plain loop (the same trials' simulations, one
after the other, no Optuna, no Dask); by ``tune``'s ask/tell loop in this
process (Optuna and its journal, no Dask); and on an embedded Dask
LocalCluster of 1 and 2 workers. Printed: each way's wall time and trials per
second (the cluster's start-up apart), and the overhead per trial against the
plain loop: Optuna's (ask, tell, the journal on disk) and the engine's on top
(submission, transfer, results). Every worker runs one simulation before the
clock starts, and one throwaway search runs first (Optuna imports its samplers' dependencies
at the first ask). The load average is printed before and after: on a shared
machine the figures move with it.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("--trials", type=int, default=16, help="trials per search (default 16)")
    parser.add_argument("--duration", type=float, default=3.0,
                        help="simulated seconds of each run (default 3)")
    parser.add_argument("--batch", type=int, default=2, help="trials per batch (default 2)")
    parser.add_argument("--workers", type=str, default="1,2",
                        help="worker counts to time (default 1,2)")


def _spec_file(folder: Path, trials: int, duration: float, batch: int) -> Path:
    path = folder / "bench.yaml"
    path.write_text(
        "name: bench-tune\nbase: {example: 2}\nmethod: pid\n"
        f"duration: {duration}\ntrials: {trials}\nbatch: {batch}\n"
        "scenarios: [{tau: 0.1}]\n"
        "parameters:\n  pid.p: {low: 0.1, high: 1000, log: true}\n"
        "  pid.i: {low: 0.001, high: 1000, log: true}\n"
        "  pid.d: {low: 0.001, high: 100, log: true}\n"
        "sampler: {name: tpe, seed: 3}\n", encoding="utf-8")
    return path


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def _warm(_):
    from ..analysis.tuning import evaluate_trial
    from ..core.config import example_config_path, load_suite_params
    params = load_suite_params(example_config_path(2), {"method": "pid", "duration": 0.01})
    evaluate_trial((0, [params], ["score"], "mean", 0.05))
    return True


def time_search(spec, folder: Path, workers: int | None) -> tuple[float, float, list]:
    """(start-up s, search wall s, trial values) of one search from a fresh journal;
    ``workers`` None: in this process."""
    from ..analysis.engine import Engine
    from ..analysis.tuning_search import open_study, run_search
    folder.mkdir(parents=True)
    start = time.perf_counter()
    with Engine(jobs=workers or 1, serial=workers is None) as engine:
        if engine.client is not None:
            engine.client.run(_warm, 0)
        else:
            _warm(0)
        study = open_study(spec, folder)
        ready = time.perf_counter()
        run_search(spec, study, engine)
        end = time.perf_counter()
    values = [t.values[0] for t in study.get_trials(deepcopy=False)]
    return ready - start, end - ready, values


def time_plain_loop(spec, trial_params: list) -> float:
    """Wall s of the same trials' simulations in a plain loop in this process."""
    from ..analysis.tuning import evaluate_trial
    start = time.perf_counter()
    for number, params in enumerate(trial_params):
        evaluate_trial((number, spec.trial_params(params), spec.objectives, spec.aggregate,
                        spec.criterion.threshold))
    return time.perf_counter() - start


def main(args) -> int:
    from ..analysis.tuning import load_tuning
    from ..analysis.tuning_search import open_study
    from ..errors import CommandLineError

    for flag in ("trials", "batch"):
        if getattr(args, flag) < 1:
            raise CommandLineError(f"--{flag}: expected an integer >= 1")
    if not args.duration > 0:
        raise CommandLineError("--duration: expected a number > 0")
    try:
        workers = [int(w) for w in args.workers.split(",")]
    except ValueError:
        raise CommandLineError(f"--workers: expected counts like 1,2, got {args.workers!r}")
    if not workers or min(workers) < 1:
        raise CommandLineError(f"--workers: expected counts >= 1, got {args.workers!r}")
    print(f"bench tune: {args.trials} trials (PID, Example 2, tau = 0.1 s, {args.duration:g} s "
          f"runs, TPE, batches of {args.batch}); load average before: {_load()}")
    with tempfile.TemporaryDirectory(prefix="dosc-bench-tune-") as tmp:
        tmp = Path(tmp)
        spec = load_tuning(_spec_file(tmp, args.trials, args.duration, args.batch))
        # Optuna's samplers import their dependencies at the first ask: not in the figures.
        time_search(load_tuning(_spec_file(tmp, 2, 0.01, 2)), tmp / "warm-up", None)
        _, serial_wall, values = time_search(spec, tmp / "serial", None)
        trials = open_study(spec, tmp / "serial").get_trials(deepcopy=False)
        plain = time_plain_loop(spec, [t.params for t in trials])
        n = len(trials)
        rows = [("plain loop (no Optuna, no Dask)", None, plain),
                ("tune in this process (Optuna + journal)", None, serial_wall)]
        same = True
        for count in workers:
            startup, wall, got = time_search(spec, tmp / f"dask{count}", count)
            same = same and got == values
            rows.append((f"tune on {count} Dask worker(s)", startup, wall))
    print(f"{'way':44s} {'start-up s':>10s} {'wall s':>8s} {'trials/s':>9s} "
          f"{'overhead/trial ms':>18s}")
    for name, startup, wall in rows:
        overhead = (wall - plain) / n * 1e3
        start_text = "" if startup is None else f"{startup:.2f}"
        print(f"{name:44s} {start_text:>10s} {wall:8.2f} {n / wall:9.2f} {overhead:18.1f}")
    print(f"the same trial values on every engine: {same}")
    print(f"load average after: {_load()}")
    return 0
