"""Sweep constant input delays: every (method, tau) pair, verdicts, table and figure.

Runs the offline simulator for each method and constant delay tau, in
parallel over the machine's cores (--jobs; Dask workers) or on a running Dask
cluster (--scheduler tcp://HOST:PORT; each task carries its full parameter
set, so the workers need no file of this machine), and writes DIR/table.md,
DIR/table.csv (one row per method, one column per tau: rms_error_last10s or
the divergence time, and the verdict), DIR/runs.csv (one run a row) and
DIR/error_vs_tau.png. The criterion is printed with the table: tracked =
finished without divergence and rms_error_last10s <= --threshold (0.05, a
tenth of the reference amplitude). Delays at or beyond the example's
open-loop escape time are marked "beyond escape": no causal controller can
keep the state bounded there. --own-delay adds a column with the example's
own (possibly time-varying) delay from its config.
"""

from __future__ import annotations

import math
import sys

from ..errors import EXIT_INTERRUPTED, EXIT_OK, CommandLineError
from .common import (add_engine_arguments, config_file_check, engine_errors, engine_settings,
                     make_out_dir, positive_float)
from .outputs import SignalGuard, output_errors

DEFAULT_TAUS = "0.02,0.1,1.0,1.5,2.0,3.0"
DEFAULT_METHODS = "paper,no-compensation,no-observer"


def parse_taus(text: str, flag: str = "--taus") -> list[float]:
    """Comma-separated delays (s), each finite and >= 0, no duplicates."""
    taus = []
    for item in (part.strip() for part in text.split(",")):
        try:
            tau = float(item)
        except ValueError:
            raise CommandLineError(f"{flag}: expected comma-separated numbers, got "
                                   f"{item!r} in {text!r}") from None
        if not math.isfinite(tau) or tau < 0:
            raise CommandLineError(f"{flag}: each value must be a finite number >= 0, "
                                   f"got {item!r}")
        if tau in taus:
            raise CommandLineError(f"{flag}: {item!r} is given twice")
        taus.append(tau)
    return taus


def parse_methods(text: str) -> list[str]:
    """Comma-separated names registered in :data:`dosc_ros.core.methods.METHODS`."""
    from ..core.methods import METHODS
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise CommandLineError("--methods: expected at least one method name")
    unknown = [name for name in names if name not in METHODS]
    if unknown:
        raise CommandLineError(f"--methods: unknown method(s) {unknown}; known: "
                               f"{sorted(METHODS)}")
    if len(set(names)) != len(names):
        raise CommandLineError(f"--methods: a method is given twice in {text!r}")
    return names


def parse_positive(text: str | None, flag: str) -> float | None:
    if text is None:
        return None
    try:
        return positive_float(text)
    except CommandLineError as exc:
        raise CommandLineError(f"{flag}: {exc}") from None


def add_common_arguments(parser, out_root: str) -> None:
    """Arguments shared by sweep and margin."""
    parser.add_argument("--example", type=int, choices=(1, 2), default=None,
                        help="the paper's example (its config/exampleN.yaml); optional with "
                             "--config")
    parser.add_argument("--methods", type=str, default=DEFAULT_METHODS,
                        help=f"comma-separated registered methods (default {DEFAULT_METHODS})")
    parser.add_argument("--duration", type=str, default="30",
                        help="simulated seconds of each run (default 30)")
    parser.add_argument("--dt", type=str, default=None,
                        help="sample period (s; default the config's, 0.001)")
    parser.add_argument("--threshold", type=str, default="0.05",
                        help="largest rms_error_last10s that counts as tracking (default 0.05)")
    add_engine_arguments(parser)
    parser.add_argument("--config", type=str, default=None,
                        help="a ROS 2 params file replacing config/exampleN.yaml")
    parser.add_argument("--out", type=str, default=None,
                        help=f"output folder (default {out_root}/example<N>, or "
                             f"{out_root}/<plant> with --config alone)")
    parser.set_defaults(out_root=out_root)


def resolve_common(args) -> dict:
    """The validated settings shared by sweep and margin."""
    from ..analysis.criterion import TrackingCriterion
    from ..analysis.runs import config_for_example
    from ..core.config import load_suite_params

    config_file_check(args.config)
    if args.example is None and args.config is None:
        raise CommandLineError("give --example 1|2 or --config FILE")
    config = config_for_example(args.example, args.config)
    methods = parse_methods(args.methods)
    duration = parse_positive(args.duration, "--duration")
    base = load_suite_params(config, {"duration": duration} if duration else {})
    dt = parse_positive(args.dt, "--dt") or base["dt"]
    criterion = TrackingCriterion(parse_positive(args.threshold, "--threshold"))
    jobs, scheduler = engine_settings(args)
    return {"config": config, "params": base, "scheduler": scheduler, "methods": methods,
            "duration": duration or base["duration"], "dt": dt,
            "criterion": criterion, "jobs": jobs,
            "bound": base["divergence_bound"],
            "label": subject_label(args.example, base["plant"]),
            "out": args.out or f"{args.out_root}/" + (f"example{args.example}" if args.example
                                                      else _folder_name(base["plant"]))}


def subject_label(example: int | None, plant: str) -> str:
    """What a sweep or margin is of: ``Example N``, or ``plant <reference>`` (--config alone)."""
    return f"Example {example}" if example else f"plant {plant}"


def _folder_name(plant: str) -> str:
    """A plant reference as one folder name (``my_module:my_arm`` -> ``my_module-my_arm``)."""
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in plant)


def own_constant_delay(config: str) -> float | None:
    """The config's own delay if it is constant, else None."""
    from ..core.config import load_suite_params
    params = load_suite_params(config, {})
    return float(params["tau.offset"]) if params["tau.amplitude"] == 0.0 else None


def add_arguments(parser) -> None:
    parser.add_argument("--taus", type=str, default=DEFAULT_TAUS,
                        help=f"comma-separated constant delays (s; default {DEFAULT_TAUS})")
    parser.add_argument("--own-delay", action="store_true",
                        help="also run each method at the example's own delay from its config")
    add_common_arguments(parser, out_root="results/sweep")


def main(args) -> int:
    from ..analysis.escape import describe_escape, escape_time_of_config
    from ..analysis.figures import draw_error_vs_tau
    from ..plotting import output_unit
    from ..analysis.runs import RunSpec, run_many
    from ..analysis.tables import (markdown_table, table_header_lines, write_runs_csv,
                                   write_table_csv, write_table_md)
    from ..analysis.criterion import verdict_legend

    settings = resolve_common(args)
    taus = parse_taus(args.taus)
    config, criterion = settings["config"], settings["criterion"]
    out_dir = make_out_dir(settings["out"])
    escape = escape_time_of_config(config)
    print(describe_escape(settings["label"], escape, settings["bound"]))
    grid_taus: list[float | None] = list(taus)
    if args.own_delay:
        own = own_constant_delay(config)
        # A constant own delay is a column like any other (once); a varying one is its own.
        if own is None:
            grid_taus.append(None)
        elif own not in grid_taus:
            grid_taus.append(own)
    specs = [RunSpec(args.example, settings["params"], method, tau, settings["duration"],
                     settings["dt"])
             for method in settings["methods"] for tau in grid_taus]
    where = (f"the cluster at {settings['scheduler']}" if settings["scheduler"] else
             f"{min(settings['jobs'], len(specs))} process(es) (Dask workers)")
    print(f"{len(specs)} runs ({len(settings['methods'])} methods x {len(grid_taus)} delays), "
          f"{settings['duration']:g} s each, on {where}", flush=True)
    with engine_errors():
        outcomes = run_many(specs, jobs=settings["jobs"], scheduler=settings["scheduler"],
                            label=f"sweep {settings['label']}")
    for outcome in outcomes:
        outcome["verdict"] = criterion.verdict(outcome, escape)
    header = table_header_lines(settings["label"], criterion, escape, settings["duration"],
                                settings["dt"], settings["bound"])
    # Each file whole, signals deferred until they are, a full disk told in one line.
    with SignalGuard("dosc-ros sweep") as writing, output_errors(out_dir):
        write_table_md(out_dir / "table.md", outcomes, header, criterion)
        write_table_csv(out_dir / "table.csv", outcomes)
        write_runs_csv(out_dir / "runs.csv", outcomes)
        draw_error_vs_tau(out_dir / "error_vs_tau.png", outcomes, criterion, escape,
                          title=f"{settings['label']}: tracking error against the delay "
                                "tau [s]",
                          unit=output_unit(settings["params"]["plant"]))
    print(f"Criterion: {criterion.describe()}")
    print(markdown_table(outcomes))
    for line in verdict_legend(criterion):
        print(f"  {line}")
    print(f"wrote {out_dir}/table.md, table.csv, runs.csv, error_vs_tau.png", file=sys.stdout)
    return EXIT_INTERRUPTED if writing.requested() else EXIT_OK
