"""Run a robustness study: grids and random perturbations of any parameter, on Dask.

SPEC is a study file (YAML; see config/studies/ and docs/studies.md): a base
configuration (an example or a params file), the methods, grid axes (every
combination is run) and random perturbations (uniform or normal, relative or
absolute, with a seed) of any number parameter: the plant's coefficients
(plant_coefficients), the dead-zone, reference, x0, the delay, the gains, and
every other parameter of the schema. The runs go to a dask.distributed cluster: an embedded
LocalCluster of --jobs worker processes (one thread each; default the
machine's cores; --jobs 1 runs in this process), or the running scheduler
given by --scheduler tcp://HOST:PORT. Each finished run is appended to
DIR/runs.jsonl at once: a study interrupted and started again skips the runs
it already has. Writes DIR/results.parquet and results.csv (one row per run),
DIR/study.md (share tracked per method with a 95 % Wilson interval, the error
distribution, the worst cases with the params file reproducing each),
heat maps for a two-axis grid and rms_distribution.png. An invalid study file
is refused with one line naming the field (exit status 2).
"""

from __future__ import annotations

import sys

from ..errors import EXIT_FAILED, EXIT_OK
from .common import (add_engine_arguments, engine_errors, engine_place, engine_settings,
                     make_out_dir)


def add_arguments(parser) -> None:
    parser.add_argument("spec", help="the study file (YAML)")
    parser.add_argument("--out", type=str, default=None,
                        help="output folder (default results/study/<name>)")
    add_engine_arguments(parser, dry_run="check the study file and print its runs' count, "
                                         "run nothing")


def main(args) -> int:
    from ..analysis.engine import Engine, TaskFailed
    from ..analysis.study import run_study
    from ..analysis.study_file import load_study
    from ..analysis.study_report import summary_lines, write_report, results_frame

    jobs, scheduler = engine_settings(args)
    study = load_study(args.spec)
    runs = study.runs()
    for line in study.describe():
        print(line)
    draws = max(1, study.samples + (1 if study.samples and study.include_nominal else 0))
    print(f"{len(runs)} runs ({len(study.methods)} method(s) x "
          f"{len(runs) // len(study.methods) // draws} grid point(s) x {draws} draw(s))",
          flush=True)
    if args.dry_run:
        return EXIT_OK
    out_dir = make_out_dir(args.out or f"results/study/{study.name}")
    try:
        with engine_errors(), Engine(jobs=jobs, scheduler=scheduler) as engine:
            print(f"running on {engine_place(engine, jobs, scheduler)}; "
                  f"journal {out_dir}/runs.jsonl", flush=True)
            rows, counts = run_study(study, out_dir, engine, label=f"study {study.name}")
    except TaskFailed as exc:
        print(f"dosc-ros study: error: {exc}; the runs done are kept in "
              f"{out_dir / 'runs.jsonl'}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        from ..analysis.study_journal import JOURNAL, read_journal
        kept = len(set(read_journal(out_dir / JOURNAL)) & {run.key for run in runs})
        print(f"interrupted: {kept} of {len(runs)} runs kept in {out_dir / JOURNAL}; the same "
              "command resumes the study", file=sys.stderr)
        raise
    if counts["reused"]:
        print(f"resumed: {counts['reused']} runs taken from {out_dir}/runs.jsonl, "
              f"{counts['ran']} run now")
    if counts.get("bad"):
        print(f"note: {counts['bad']} line(s) of {out_dir}/runs.jsonl are not a run's outcome "
              "(not JSON, or a field of the wrong type) and were skipped (a run they held ran "
              "again)")
    if counts["foreign"]:
        print(f"note: {counts['foreign']} entries of {out_dir}/runs.jsonl belong to no run of "
              "this study (another version of it) and were ignored")
    text, written = write_report(study, rows, out_dir, counts)
    print("\n".join(summary_lines(study, results_frame(rows))))
    print(f"wrote {', '.join(str(p) for p in written)}", file=sys.stdout)
    print(f"full report: {out_dir}/study.md")
    return EXIT_OK
