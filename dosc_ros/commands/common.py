"""Arguments and output steps shared by the subcommands."""

from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path

from ..errors import CommandLineError


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise CommandLineError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise CommandLineError(f"expected a finite number > 0, got {text!r}")
    return value


def finite_positive_option(flag: str, value) -> float:
    """``value`` (text or number) as a finite number > 0, else one line naming ``flag``."""
    try:
        return positive_float(str(value))
    except CommandLineError as exc:
        raise CommandLineError(f"{flag}: {exc}") from None


def ros_name(flag: str, text: str, kind: str = "namespace") -> str:
    """``text`` checked by ROS 2's own rules (``rclpy``'s validators), else one line.

    ``kind`` is ``namespace`` (absolute: a leading ``/`` is added, a trailing
    one dropped), ``topic`` (a topic name, relative or absolute) or ``node``
    (a node name, optionally behind its namespace: ``/dosc/controller``).
    """
    from rclpy.exceptions import (InvalidNamespaceException, InvalidNodeNameException,
                                  InvalidTopicNameException)
    from rclpy.validate_namespace import validate_namespace
    from rclpy.validate_node_name import validate_node_name
    from rclpy.validate_topic_name import validate_topic_name

    name = "/" + text.strip("/") if kind == "namespace" and text.strip() else text
    try:
        if kind == "namespace":
            validate_namespace(name)
        elif kind == "node":
            namespace, _, node = name.rpartition("/")
            if namespace:
                validate_namespace(namespace)
            validate_node_name(node)
        else:
            validate_topic_name(name)
    except (InvalidNamespaceException, InvalidNodeNameException,
            InvalidTopicNameException) as exc:
        # rclpy's text is three lines (the rule, the name, a caret): keep the rule.
        rule = str(exc).splitlines()[0].rstrip(":").split(": ", 1)[-1]
        raise CommandLineError(f"{flag}: {text!r} is not a valid ROS 2 {kind}: {rule}") \
            from None
    return name


def add_run_arguments(parser, default_out: str) -> None:
    """``--example --tau --duration --dt --config --method --out`` (simulate and run)."""
    parser.add_argument("--example", type=int, choices=(1, 2), default=None,
                        help="the paper's example (its config/exampleN.yaml); "
                             "optional with --config")
    parser.add_argument("--tau", type=str, default=None,
                        help="constant input delay (s) replacing the example's own")
    parser.add_argument("--duration", type=str, default=None, help="simulated seconds")
    parser.add_argument("--dt", type=str, default=None, help="sample period (s)")
    parser.add_argument("--config", type=str, default=None,
                        help="a ROS 2 params file replacing config/exampleN.yaml")
    parser.add_argument("--method", type=str, default=None, help="controller method")
    parser.add_argument("--out", type=str, default=default_out,
                        help="output folder (a folder holding another run's files is refused "
                             "unless --overwrite)")
    parser.add_argument("--overwrite", action="store_true",
                        help="remove an earlier run's files (trajectory.csv, summary.json, the "
                             "figures, ros_params.yaml, logs/) from --out before the run")


def params_from_args(args) -> dict:
    """The validated parameters a run's arguments select."""
    from ..core.config import example_config_path, load_suite_params

    overrides = {}
    if args.tau is not None:
        try:
            tau = float(args.tau)
        except ValueError:
            raise CommandLineError(f"--tau: expected a number, got {args.tau!r}") from None
        if not math.isfinite(tau) or tau < 0:
            raise CommandLineError(f"--tau: expected a finite number >= 0, got {args.tau!r}")
        overrides.update({"tau.offset": tau, "tau.amplitude": 0.0})
    for flag in ("duration", "dt"):
        text = getattr(args, flag)
        if text is not None:
            try:
                overrides[flag] = positive_float(text)
            except CommandLineError as exc:
                raise CommandLineError(f"--{flag}: {exc}") from None
    if args.method is not None:
        overrides["method"] = args.method
    if args.example is None and args.config is None:
        raise CommandLineError("give --example 1|2 or --config FILE")
    path = args.config if args.config is not None else example_config_path(args.example)
    config_file_check(args.config)
    return load_suite_params(path, overrides)


def config_file_check(config) -> None:
    """``--config`` must name a file: say which way it does not (missing, a folder...)."""
    if config is None or Path(config).is_file():
        return
    what = ("is a folder, not a params file" if Path(config).is_dir()
            else "not a regular file" if Path(config).exists() else "no such file")
    raise CommandLineError(f"--config: cannot read {config!r}: {what}")


def add_engine_arguments(parser, dry_run: str | None = None) -> None:
    """``--jobs N`` and ``--scheduler tcp://HOST:PORT`` of the commands that run on Dask
    (sweep, margin, study, tune), and ``--dry-run`` with its help where a command has one."""
    parser.add_argument("--jobs", type=int, default=None,
                        help="worker processes of the embedded Dask cluster (default: the "
                             "machine's cores; 1: in this process)")
    parser.add_argument("--scheduler", type=str, default=None, metavar="tcp://HOST:PORT",
                        help="send the runs to this running dask scheduler instead")
    if dry_run:
        parser.add_argument("--dry-run", action="store_true", help=dry_run)


def engine_settings(args) -> tuple[int, str | None]:
    """``(jobs, scheduler)`` from ``--jobs`` (default the machine's cores) and
    ``--scheduler``, each checked: a bad value is one line naming the flag."""
    from ..analysis.engine import default_jobs

    if args.jobs is not None and args.jobs < 1:
        raise CommandLineError(f"--jobs: expected an integer >= 1, got {args.jobs}")
    address = args.scheduler
    if address is not None and "://" not in address:
        raise CommandLineError(f"--scheduler: expected tcp://HOST:PORT, got {address!r}")
    return (default_jobs() if args.jobs is None else args.jobs), address


def engine_place(engine, jobs: int, scheduler: str | None) -> str:
    """Where a command's runs go, for its first line."""
    if scheduler:
        return f"the cluster at {scheduler} ({engine.workers()} workers)"
    return "this process" if engine.in_process else f"{jobs} local Dask workers"


@contextmanager
def engine_errors():
    """An engine that cannot reach its scheduler, as the one-line ``--scheduler`` error."""
    from ..analysis.engine import EngineError
    try:
        yield
    except EngineError as exc:
        raise CommandLineError(str(exc)) from None


def make_out_dir(path: str) -> Path:
    """Create ``--out``, lock it for this command and probe that it can be written (sweep,
    margin, study, record)."""
    from .outputs import lock_out_dir, probe

    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandLineError(f"--out: cannot create {path!r}: {exc.strerror}") from None
    lock_out_dir(out)
    probe(out)
    return out

