"""Search the gains of a method: Optuna (TPE or CMA-ES) over any number parameters, on Dask.

SPEC is a tuning file (YAML; see config/tuning/ and docs/tuning.md): a base
configuration, the method, one or more scenarios (delays, disturbances, any
parameter), the search space (bounds, log scale, or a scale factor of a whole
gain array), the objectives and the sampler with its seed. Trials are asked,
run on the Dask engine (an embedded LocalCluster of --jobs workers, or the
scheduler given by --scheduler) and told in batches, the study kept in
DIR/journal.log: a search interrupted at any moment and started again with the
same command resumes where it stopped, never counting a trial twice. The
objective is the rms error over the last 10 s; a divergence scores above any
finished run, the higher the earlier it came. Writes DIR/trials.parquet,
DIR/best_params.yaml (a params file for simulate --config and run --config that
reproduces the best value), optimization_history.png, param_importances.png and
DIR/tuning.md. An invalid tuning file is refused with one line naming the field
(exit status 2).
"""

from __future__ import annotations

import sys
import time

from ..errors import EXIT_OK, CommandLineError
from .common import (add_engine_arguments, engine_errors, engine_place, engine_settings,
                     make_out_dir)


def add_arguments(parser) -> None:
    parser.add_argument("spec", help="the tuning file (YAML)")
    parser.add_argument("--out", type=str, default=None,
                        help="output folder (default results/tune/<name>); the same folder "
                             "resumes a search")
    parser.add_argument("--trials", type=int, default=None,
                        help="the budget of trials (default: the file's trials, else 60)")
    parser.add_argument("--tau", type=float, default=None,
                        help="a constant delay (s) replacing every scenario's")
    add_engine_arguments(parser, dry_run="check the tuning file and print its design, "
                                         "run nothing")


def main(args) -> int:
    from ..analysis.engine import Engine
    from ..analysis.tuning import load_tuning
    from ..analysis.tuning_report import write_tuning_outputs
    from ..analysis.tuning_search import open_study, run_search

    jobs, scheduler = engine_settings(args)
    if args.trials is not None and args.trials < 1:
        raise CommandLineError(f"--trials: expected an integer >= 1, got {args.trials}")
    spec = load_tuning(args.spec, trials=args.trials, tau=args.tau)
    for line in spec.describe():
        print(line)
    if args.dry_run:
        return EXIT_OK
    out_dir = make_out_dir(args.out or f"results/tune/{spec.name}")
    study = open_study(spec, out_dir)
    start = time.perf_counter()

    def progress(done, total, best, number):
        rate = done and f", {(time.perf_counter() - start):.0f} s"
        best_text = "none yet" if best is None else f"{best:.6g} (trial {number})"
        print(f"trials {done}/{total}, best {best_text}{rate or ''}", flush=True)

    try:
        with engine_errors(), Engine(jobs=jobs, scheduler=scheduler) as engine:
            print(f"running on {engine_place(engine, jobs, scheduler)}; "
                  f"journal {out_dir}/journal.log", flush=True)
            counts = run_search(spec, study, engine, progress=progress)
    except KeyboardInterrupt:
        print(f"interrupted: the trials told are kept in {out_dir}/journal.log; the same "
              "command resumes the search", file=sys.stderr)
        raise
    if counts["resumed"] or counts["reevaluated"] or counts["interrupted_failed"]:
        print(f"resumed: {counts['resumed']} trials taken from {out_dir}/journal.log, "
              f"{counts['reevaluated']} asked before the interruption run now, "
              f"{counts['interrupted_failed']} torn while asked (failed, not counted)")
    text, written = write_tuning_outputs(spec, study, out_dir)
    best = [line for line in text.splitlines() if line.startswith("- scenario")]
    print("\n".join(best) if best else "no trial completed")
    print(f"wrote {', '.join(str(p) for p in written)}")
    print(f"full report: {out_dir}/tuning.md")
    return EXIT_OK
