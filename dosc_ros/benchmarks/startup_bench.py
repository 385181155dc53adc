"""Start-up and output costs: `dosc-ros --help`, an argument error, and the whole
`simulate` process against a plain numpy script that runs the same loop.

Each round runs, in an order that rotates from round to round, (a) a plain script that
builds the core's plant, actuator and controller, runs them in the simulator's loop and
writes the trajectory with ``numpy.savetxt``, (b) ``dosc-ros simulate --example 1 --tau
TAU --duration D`` (CSV, summary, figures, bag) and (c) the same with ``--no-figures``;
then ``dosc-ros --help`` and ``dosc-ros simulate --tau`` (an argument error). A
process's cost is its CPU time (user + system, from ``os.wait4``); the ratios (b) / (a)
and (c) / (a) are taken within a round and their median printed, so other work on the
machine moves both sides of a ratio alike. Targets (issue 23): ``--help`` and an
argument error within 0.15 s wall; the simulate process at most 0.5 of the plain
script's CPU with its figures and 0.33 without. Nothing fails on a missed target.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_HELP_S = 0.15
TARGET_WITH_FIGURES = 0.5
TARGET_WITHOUT_FIGURES = 1 / 3

#: The plain script: the core objects in the simulator's loop, the record in a numpy
#: array, ``numpy.savetxt`` for the CSV (argv: csv path, tau, duration).
PLAIN_SCRIPT = '''\
import sys

import numpy as np

from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.recording import trajectory_columns
from dosc_ros.core.simulator import Loop, sample_count, sample_time

path, tau, duration = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
params = load_suite_params(example_config_path(1), {
    "tau.offset": tau, "tau.amplitude": 0.0, "duration": duration})
loop = Loop(params)
plant, actuator, controller, dt = loop.plant, loop.actuator, loop.controller, loop.dt
steps = sample_count(duration, dt)
rows = np.empty((steps, len(trajectory_columns(plant.n))))
x = list(plant.x0)
for k in range(steps):
    t = sample_time(k, dt)
    out = controller.command(t, x)
    u = actuator.apply(t, out.v)
    truth = plant.observer_truth(t, x, out.v, u, loop.deadzone)
    yd = loop.reference(t)
    rows[k] = [t, *x, yd, x[0] - yd, out.v, u, *out.mu, *out.z, *out.d_hat, *truth,
               *out.w_norm]
    controller.advance(dt)
    x = plant.step(t, x, u, dt)
np.savetxt(path, rows, delimiter=",", header=",".join(trajectory_columns(plant.n)),
           comments="")
'''


def add_arguments(parser) -> None:
    parser.add_argument("--rounds", type=int, default=5,
                        help="paired rounds (default 5); the medians are printed")
    parser.add_argument("--tau", type=float, default=0.1,
                        help="constant delay of the Example 1 runs (default 0.1 s)")
    parser.add_argument("--duration", type=float, default=10.0,
                        help="simulated seconds of each run (default 10)")


def dosc_ros_command() -> list[str]:
    """The ``dosc-ros`` console script beside this Python, else ``python -m dosc_ros.cli``."""
    script = Path(sys.executable).with_name("dosc-ros")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "dosc_ros.cli"]


def run_measured(argv: list[str], cwd: str) -> tuple[float, float, int]:
    """``(cpu_s, wall_s, status)`` of one child process: its user + system CPU time."""
    start = time.perf_counter()
    child = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL,
                             env={**os.environ, "MPLBACKEND": "Agg"})
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    child.returncode = os.waitstatus_to_exitcode(status)   # reaped here, not by Popen
    return usage.ru_utime + usage.ru_stime, wall, child.returncode


def measure(rounds: int, tau: float, duration: float, work: str) -> dict:
    """Each round's CPU and wall time of the three processes and the two commands."""
    dosc = dosc_ros_command()
    script = Path(work) / "plain_loop.py"
    script.write_text(PLAIN_SCRIPT)
    run_args = ["--example", "1", "--tau", f"{tau:g}", "--duration", f"{duration:g}",
                "--overwrite"]
    kinds = {
        "plain": [sys.executable, str(script), str(Path(work) / "plain.csv"), f"{tau:g}",
                  f"{duration:g}"],
        "simulate": [*dosc, "simulate", *run_args, "--out", str(Path(work) / "figures")],
        "no_figures": [*dosc, "simulate", *run_args, "--no-figures",
                       "--out", str(Path(work) / "no_figures")],
    }
    order = list(kinds)
    got = {name: [] for name in [*kinds, "help", "usage_error"]}
    for r in range(rounds):
        for name in order[r % 3:] + order[:r % 3]:      # rotate: no side always first
            cpu, wall, status = run_measured(kinds[name], work)
            if status != 0:
                raise RuntimeError(f"{' '.join(kinds[name])} exited {status}")
            got[name].append((cpu, wall))
        for name, argv in (("help", [*dosc, "--help"]),
                           ("usage_error", [*dosc, "simulate", "--tau"])):
            cpu, wall, _ = run_measured(argv, work)
            got[name].append((cpu, wall))
    return got


def _verdict(value: float, target: float) -> str:
    return "met" if value <= target else "MISSED"


def report(got: dict) -> list[str]:
    """The printed lines: medians, the paired ratios and the targets."""
    import statistics

    def median(name, index):
        return statistics.median(v[index] for v in got[name])
    lines = []
    for name, label in (("help", "dosc-ros --help"),
                        ("usage_error", "dosc-ros simulate --tau (argument error)")):
        wall = median(name, 1)
        lines.append(f"{label}: {wall:.3f} s wall, {median(name, 0):.3f} s CPU (median; "
                     f"target <= {TARGET_HELP_S:g} s wall: {_verdict(wall, TARGET_HELP_S)})")
    lines.append(f"plain numpy script: {median('plain', 0):.2f} s CPU, "
                 f"{median('plain', 1):.2f} s wall (median)")
    for name, label, target in (("simulate", "simulate (CSV, summary, figures, bag)",
                                 TARGET_WITH_FIGURES),
                                ("no_figures", "simulate --no-figures", TARGET_WITHOUT_FIGURES)):
        ratios = [a[0] / b[0] for a, b in zip(got[name], got["plain"])]
        ratio = statistics.median(ratios)
        lines.append(f"{label}: {median(name, 0):.2f} s CPU, {median(name, 1):.2f} s wall; "
                     f"CPU / plain script {ratio:.2f} (paired rounds "
                     f"{', '.join(f'{v:.2f}' for v in ratios)}; target <= {target:.2f}: "
                     f"{_verdict(ratio, target)})")
    return lines


def main(args) -> int:
    from ..errors import CommandLineError
    from .machine import load_average

    if args.rounds < 1 or not args.duration > 0 or not args.tau >= 0:
        raise CommandLineError("--rounds must be >= 1, --duration > 0 and --tau >= 0")
    load = load_average()
    print(f"bench startup: Example 1, tau = {args.tau:g} s, {args.duration:g} s, "
          f"{args.rounds} paired rounds (load average "
          f"{'unknown' if load is None else f'{load:.2f}'} on {os.cpu_count()} cores)")
    with tempfile.TemporaryDirectory(prefix="dosc-bench-startup-") as work:
        got = measure(args.rounds, args.tau, args.duration, work)
    for line in report(got):
        print(line)
    load = load_average()
    print(f"load average at the end: {'unknown' if load is None else f'{load:.2f}'}")
    return 0
