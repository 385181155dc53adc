"""Arguments and output steps shared by the subcommands."""

from __future__ import annotations

import math
import sys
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
    parser.add_argument("--out", type=str, default=default_out, help="output folder")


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
    if args.config is not None and not Path(args.config).is_file():
        raise CommandLineError(f"--config: cannot read {args.config!r}: no such file")
    return load_suite_params(path, overrides)


def make_out_dir(path: str) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandLineError(f"--out: cannot create {path!r}: {exc.strerror}") from None
    return out


class Progress:
    """A one-line progress bar on stderr (only when stderr is a terminal, unless forced)."""

    def __init__(self, label: str, stream=None, force: bool = False):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = force or self.stream.isatty()
        self._last = -1

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        percent = int(100 * done / total)
        if percent == self._last:
            return
        self._last = percent
        bar = "#" * (percent // 4)
        self.stream.write(f"\r{self.label} [{bar:<25}] {percent:3d}%")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\r" + " " * (len(self.label) + 34) + "\r")
            self.stream.flush()
