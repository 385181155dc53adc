"""Start-up and output costs: `dosc-ros --help`, an argument error, and the whole
`simulate` process against plain scripts that run the same loop.

Each round runs, in an order that rotates from round to round, (a) the plain numpy script
(:mod:`dosc_ros.benchmarks.plain_numpy_loop`: Example 1's closed loop written from the
paper in straightforward numpy, as a user would write it instead of ``simulate``; it
imports nothing of dosc_ros, and ``test_startup_bench.py`` checks that its trajectory is
``simulate``'s to 1e-9 of each column's scale), (b) the core script (the core's own plant,
actuator and controller in the simulator's loop, ``numpy.savetxt`` for the CSV: the
straight-line generated code of the core, so the lowest cost of the loop itself), (c)
``dosc-ros simulate --example 1 --tau TAU --duration D`` (CSV, summary, figures, bag)
and (d) the same with ``--no-figures``; then ``dosc-ros --help`` and ``dosc-ros
simulate --tau`` (an argument error). A process's cost is its CPU time (user + system,
from ``os.wait4``); each ratio (c) / (a), (d) / (a), (c) / (b), (d) / (b) is taken within
a round and the median of the rounds printed, so other work on the machine moves both
sides of a ratio alike.

Reading of the target (issue 23 item 8): the simulate process at most 0.5 of the plain
numpy script's CPU with its figures and 0.33 without; the plain script is (a), the one
the issue's figures imply (1.09 and 0.77 there). Against (b) no cut can bring ``simulate``
under 1: it runs (b)'s loop and more; that ratio is printed as what the outputs and the
start-up cost beyond the loop. ``--help`` and an argument error within 0.15 s wall.
Nothing fails on a missed target.

With ``PYTHONDONTWRITEBYTECODE`` set (as on the machines these figures were measured on)
every run compiles dosc_ros' modules from source; ``--pycache`` gives the children a
bytecode cache of their own in the work folder (as an installed package, or any second
run of a clone, has), filled by one unmeasured run of each command first.

``--phases`` adds where one ``simulate`` process's CPU goes (:data:`PHASES_SCRIPT`: the
command run in a child process with its main steps timed by ``time.process_time``, the
imports of matplotlib and of the bag writer timed on their own before the run, the
median of the rounds), and the figures' floor (:data:`FIGURES_FLOOR_SCRIPT`: a process
that only imports matplotlib and makes and saves the run's PNG files from its envelopes;
its CPU over the plain script's is the least any ``simulate`` with these figures adds to
``--no-figures``; printed with what it leaves of the target with figures).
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
#: The plain numpy script (run as a file: it imports nothing of dosc_ros).
PLAIN_NUMPY_SCRIPT = Path(__file__).with_name("plain_numpy_loop.py")

#: The core script: the core objects in the simulator's loop, the record in a numpy
#: array, ``numpy.savetxt`` for the CSV (argv: csv path, tau, duration).
CORE_SCRIPT = '''\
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


#: One ``simulate`` process with its steps timed (argv: out dir, then simulate's options):
#: each step's CPU, in its own order, printed as JSON on the last line of stdout.
PHASES_SCRIPT = '''\
import json, sys, time
clock = time.process_time
cpu = {"interpreter and site": clock()}


def timed(owner, name, label):
    inner = getattr(owner, name)

    def wrapper(*args, **kwargs):
        start = clock()
        try:
            return inner(*args, **kwargs)
        finally:
            cpu[label] = cpu.get(label, 0.0) + clock() - start
    setattr(owner, name, wrapper)


start = clock()
import numpy  # noqa: F401
cpu["import numpy"] = clock() - start
start = clock()
from dosc_ros.cli import main
import dosc_ros.commands.simulate, dosc_ros.core.simulator, dosc_ros.core.recording
cpu["import dosc_ros (cli, simulate, core)"] = clock() - start
figures = "--no-figures" not in sys.argv
if figures:
    start = clock()
    import dosc_ros.plotting
    dosc_ros.plotting.new_figure((1, 1), 10)
    cpu["import matplotlib"] = clock() - start
    timed(dosc_ros.plotting, "build_run_figures", "figures: build (tight_layout)")
    timed(dosc_ros.plotting, "save_png", "figures: draw and save PNG")
start = clock()
import dosc_ros.ros.bag
cpu["import the bag writer (rosbags)"] = clock() - start
simulator, recording = dosc_ros.core.simulator, dosc_ros.core.recording
timed(simulator, "simulate", "parameters' objects and the loop")
timed(recording.TrajectoryRows, "write_csv", "trajectory.csv")
timed(simulator, "summarise", "summary")
timed(recording, "write_summary", "summary")
timed(dosc_ros.ros.bag, "write_run_bag", "bag: write")
start = clock()
status = main(["simulate", "--out", sys.argv[1], *sys.argv[2:]])
cpu["the rest of the command"] = clock() - start - sum(
    v for k, v in cpu.items() if k not in ("interpreter and site",) and not k.startswith("import"))
print(json.dumps({"status": status, "cpu": cpu}))
'''


#: The figures' floor (argv: a run folder of ``simulate --example 1``, tau, duration, out
#: dir): a process that only imports matplotlib and makes and saves the run's PNG files from
#: its envelopes, each step's CPU printed as JSON (the run's CSV and parameters, read
#: first, are not counted: a simulate process holds them already).
FIGURES_FLOOR_SCRIPT = '''\
import json, sys, time
from pathlib import Path

from dosc_ros import plotting
from dosc_ros.commands.outputs import run_title
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.recording import read_csv

clock = time.process_time
run, tau, duration, out = Path(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
params = load_suite_params(example_config_path(1), {
    "tau.offset": tau, "tau.amplitude": 0.0, "duration": duration})
summary = json.loads((run / "summary.json").read_text())
columns, rows = read_csv(run / "trajectory.csv")
series = plotting.Envelopes(len(rows), len(columns), columns.index("t"))
series.add(0, rows)
context = plotting.FigureContext.of_run(summary, params)
start = clock()
plotting.new_figure((1, 1), 10)          # matplotlib, its Figure and Agg canvas
imported = clock()
written = plotting.draw_envelope_figures(columns, series, out, run_title(summary), context)
done = clock()
print(json.dumps({"import matplotlib": imported - start,
                  "make and save the figures": done - imported, "files": len(written)}))
'''


def add_arguments(parser) -> None:
    parser.add_argument("--rounds", type=int, default=5,
                        help="paired rounds (default 5); the medians are printed")
    parser.add_argument("--tau", type=float, default=0.1,
                        help="constant delay of the Example 1 runs (default 0.1 s)")
    parser.add_argument("--duration", type=float, default=10.0,
                        help="simulated seconds of each run (default 10)")
    parser.add_argument("--pycache", action="store_true",
                        help="the children cache bytecode in the work folder (one unmeasured "
                             "warm-up run each): as an installed package runs")
    parser.add_argument("--phases", action="store_true",
                        help="also print where one simulate process's CPU goes, step by step")


def dosc_ros_command() -> list[str]:
    """The ``dosc-ros`` console script beside this Python, else ``python -m dosc_ros.cli``."""
    script = Path(sys.executable).with_name("dosc-ros")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "dosc_ros.cli"]


def child_environment(work: str, pycache: bool = False) -> dict:
    """The children's environment: Agg; with ``pycache`` bytecode written and read under
    ``<work>/pycache`` (whatever ``PYTHONDONTWRITEBYTECODE`` says)."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    if pycache:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(Path(work) / "pycache")
    return env


def run_measured(argv: list[str], cwd: str, env: dict | None = None) -> tuple[float, float, int]:
    """``(cpu_s, wall_s, status)`` of one child process: its user + system CPU time."""
    start = time.perf_counter()
    child = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL,
                             env=child_environment(cwd) if env is None else env)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    child.returncode = os.waitstatus_to_exitcode(status)   # reaped here, not by Popen
    return usage.ru_utime + usage.ru_stime, wall, child.returncode


def measure(rounds: int, tau: float, duration: float, work: str,
            pycache: bool = False) -> dict:
    """Each round's CPU and wall time of the two scripts, the two simulate processes and the
    two commands."""
    dosc = dosc_ros_command()
    core_script = Path(work) / "core_loop.py"
    core_script.write_text(CORE_SCRIPT)
    times = [f"{tau:g}", f"{duration:g}"]
    run_args = ["--example", "1", "--tau", f"{tau:g}", "--duration", f"{duration:g}",
                "--overwrite"]
    kinds = {
        "plain": [sys.executable, str(PLAIN_NUMPY_SCRIPT), str(Path(work) / "plain.csv"),
                  *times],
        "core": [sys.executable, str(core_script), str(Path(work) / "core.csv"), *times],
        "simulate": [*dosc, "simulate", *run_args, "--out", str(Path(work) / "figures")],
        "no_figures": [*dosc, "simulate", *run_args, "--no-figures",
                       "--out", str(Path(work) / "no_figures")],
    }
    order = list(kinds)
    got = {name: [] for name in [*kinds, "help", "usage_error"]}
    env = child_environment(work, pycache)
    if pycache:                       # fill the cache: nothing measured
        for argv in kinds.values():
            run_measured(argv, work, env)
    for r in range(rounds):
        shift = r % len(order)
        for name in order[shift:] + order[:shift]:      # rotate: no side always first
            cpu, wall, status = run_measured(kinds[name], work, env)
            if status != 0:
                raise RuntimeError(f"{' '.join(kinds[name])} exited {status}")
            got[name].append((cpu, wall))
        for name, argv in (("help", [*dosc, "--help"]),
                           ("usage_error", [*dosc, "simulate", "--tau"])):
            cpu, wall, _ = run_measured(argv, work, env)
            got[name].append((cpu, wall))
    return got


def measure_phases(rounds: int, tau: float, duration: float, work: str,
                   figures: bool = True, pycache: bool = False) -> list[dict]:
    """Each round's step -> CPU seconds of one ``simulate`` process (:data:`PHASES_SCRIPT`),
    and its total (``os.wait4``) under ``"total (process)"``."""
    import json

    script = Path(work) / "simulate_phases.py"
    script.write_text(PHASES_SCRIPT)
    argv = [sys.executable, str(script), str(Path(work) / "phases"), "--example", "1",
            "--tau", f"{tau:g}", "--duration", f"{duration:g}", "--overwrite",
            *([] if figures else ["--no-figures"])]
    got = []
    for _ in range(rounds):
        child = subprocess.Popen(argv, cwd=work, stdout=subprocess.PIPE,
                                 stderr=subprocess.DEVNULL,
                                 env=child_environment(work, pycache))
        out = child.stdout.read()
        _, status, usage = os.wait4(child.pid, 0)
        child.stdout.close()
        child.returncode = os.waitstatus_to_exitcode(status)
        if child.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} exited {child.returncode}")
        cpu = json.loads(out.decode().strip().splitlines()[-1])["cpu"]
        cpu["total (process)"] = usage.ru_utime + usage.ru_stime
        got.append(cpu)
    return got


def report_phases(got: list[dict], label: str) -> list[str]:
    """The printed lines of :func:`measure_phases`: each step's median CPU and share."""
    import statistics

    total = statistics.median(r["total (process)"] for r in got)
    lines = [f"where the CPU of {label} goes (median of {len(got)}; total {total:.2f} s):"]
    for name in got[0]:
        if name == "total (process)":
            continue
        value = statistics.median(r.get(name, 0.0) for r in got)
        lines.append(f"  {name:42s} {value:6.3f} s  {100 * value / total:4.0f} %")
    return lines


def measure_figures_floor(rounds: int, tau: float, duration: float, work: str, run_dir: str,
                          pycache: bool = False) -> list[dict]:
    """Each round's CPU of :data:`FIGURES_FLOOR_SCRIPT` on the run in ``run_dir``: ``import
    matplotlib``, ``make and save the figures`` (process time, s) and ``files`` written."""
    import json

    script = Path(work) / "figures_floor.py"
    script.write_text(FIGURES_FLOOR_SCRIPT)
    out = Path(work) / "figures_floor"
    got = []
    for _ in range(rounds):
        if out.exists():
            for old in out.iterdir():
                old.unlink()
        out.mkdir(exist_ok=True)
        done = subprocess.run([sys.executable, str(script), str(run_dir), f"{tau:g}",
                               f"{duration:g}", str(out)], cwd=work, capture_output=True,
                              env=child_environment(work, pycache), check=False)
        if done.returncode != 0:
            raise RuntimeError(f"{script} exited {done.returncode}: "
                               f"{done.stderr.decode().strip().splitlines()[-1:]}")
        got.append(json.loads(done.stdout.decode().strip().splitlines()[-1]))
    return got


def report_figures_floor(floor: list[dict], plain_cpu: float,
                         no_figures_ratio: float) -> list[str]:
    """The printed lines of :func:`measure_figures_floor`: the floor's CPU, its share of the
    plain script's CPU ``plain_cpu`` and what it leaves of the target with figures, given
    ``simulate --no-figures`` at ``no_figures_ratio`` of the plain script."""
    import statistics

    imported = statistics.median(r["import matplotlib"] for r in floor)
    figures = statistics.median(r["make and save the figures"] for r in floor)
    share = (imported + figures) / plain_cpu
    room = TARGET_WITH_FIGURES - no_figures_ratio
    best_room = TARGET_WITH_FIGURES - TARGET_WITHOUT_FIGURES
    lines = [f"figures floor (a process that only imports matplotlib and makes and saves the "
             f"{floor[0]['files']} PNG files from the run's envelopes; median of {len(floor)}):"
             f" import matplotlib {imported:.3f} s + figures {figures:.3f} s = "
             f"{imported + figures:.3f} s CPU = {share:.2f} of the plain numpy script "
             f"({plain_cpu:.2f} s CPU, median)",
             f"  room for the figures in the target {TARGET_WITH_FIGURES:g}: "
             f"{TARGET_WITH_FIGURES:g} - simulate --no-figures {no_figures_ratio:.2f} = "
             f"{room:.2f} of the plain script ({best_room:.2f} with --no-figures at its "
             f"target {TARGET_WITHOUT_FIGURES:.2f}); the floor is {share:.2f}: "
             + ("within reach" if share <= room else
                "above the room even with --no-figures at its target: the target with "
                "figures cannot be met with "
                "matplotlib making these figures" if share > best_room else
                "met only if simulate --no-figures comes down by "
                f"{share - room:.2f} of the plain script")]
    return lines


def _verdict(value: float, target: float) -> str:
    return "met" if value <= target else "MISSED"


def median_of(got: dict, name: str, index: int) -> float:
    """The median over the rounds of ``got[name]``'s CPU (``index`` 0) or wall (1) time."""
    import statistics

    return statistics.median(v[index] for v in got[name])


def paired_ratios(got: dict, name: str, base: str) -> list[float]:
    """Each round's CPU of ``name`` over that same round's CPU of ``base``."""
    return [a[0] / b[0] for a, b in zip(got[name], got[base])]


def report(got: dict) -> list[str]:
    """The printed lines: medians, the paired ratios and the targets."""
    import statistics

    def median(name, index):
        return median_of(got, name, index)
    lines = []
    for name, label in (("help", "dosc-ros --help"),
                        ("usage_error", "dosc-ros simulate --tau (argument error)")):
        wall = median(name, 1)
        lines.append(f"{label}: {wall:.3f} s wall, {median(name, 0):.3f} s CPU (median; "
                     f"target <= {TARGET_HELP_S:g} s wall: {_verdict(wall, TARGET_HELP_S)})")
    for name, label in (("plain", "plain numpy script"),
                        ("core", "core script (the core's objects in a loop)")):
        lines.append(f"{label}: {median(name, 0):.2f} s CPU, {median(name, 1):.2f} s wall "
                     "(median)")
    for name, label, target in (("simulate", "simulate (CSV, summary, figures, bag)",
                                 TARGET_WITH_FIGURES),
                                ("no_figures", "simulate --no-figures", TARGET_WITHOUT_FIGURES)):
        lines.append(f"{label}: {median(name, 0):.2f} s CPU, {median(name, 1):.2f} s wall")
        for base, base_label, goal in (("plain", "plain numpy script", target),
                                       ("core", "core script", None)):
            ratios = paired_ratios(got, name, base)
            ratio = statistics.median(ratios)
            aim = (f"target <= {goal:.2f}: {_verdict(ratio, goal)}" if goal is not None
                   else "no target: it runs this loop and more")
            lines.append(f"  CPU / {base_label} {ratio:.2f} (paired rounds "
                         f"{', '.join(f'{v:.2f}' for v in ratios)}; {aim})")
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
    pycache = getattr(args, "pycache", False)
    print("bytecode: " + ("cached in the work folder (--pycache)" if pycache else
                          "compiled in every run (PYTHONDONTWRITEBYTECODE is set)"
                          if os.environ.get("PYTHONDONTWRITEBYTECODE") else
                          "Python's own cache (__pycache__ beside the sources)"))
    with tempfile.TemporaryDirectory(prefix="dosc-bench-startup-") as work:
        got = measure(args.rounds, args.tau, args.duration, work, pycache)
        for line in report(got):
            print(line)
        if args.phases:
            for figures, label in ((True, "simulate"), (False, "simulate --no-figures")):
                phases = measure_phases(args.rounds, args.tau, args.duration, work, figures,
                                        pycache)
                for line in report_phases(phases, label):
                    print(line)
            import statistics
            floor = measure_figures_floor(args.rounds, args.tau, args.duration, work,
                                          str(Path(work) / "figures"), pycache)
            no_figures = statistics.median(paired_ratios(got, "no_figures", "plain"))
            for line in report_figures_floor(floor, median_of(got, "plain", 0), no_figures):
                print(line)
    load = load_average()
    print(f"load average at the end: {'unknown' if load is None else f'{load:.2f}'}")
    return 0
