"""Memory of long runs: resident memory (RSS) over time of `simulate` and `run`, and their files.

``bench soak`` starts ``dosc-ros simulate`` (``--command simulate``, the default),
``dosc-ros run`` in lock-step (``--command run``) or both, one after the other, on
Example 1 at tau = 0.1 s (which tracks at the default 2 ms) for --duration simulated
seconds at --dt, and looks at them from outside every --every seconds: the RSS of
the command's process and of each node process ``run`` starts, the size of its
working record (``run``'s node record files, and the spilled tables: the unnamed
files the processes hold open) and of its output files. At the end it prints each
process's peak RSS, the size of every output per sample, the wall time of the loop
and of the writing, and what a 24 h run at 1 ms would need by those figures.
``--recorder`` also feeds --recorder-samples synthetic samples into a spilled
:class:`dosc_ros.ros.recorder.Recorder` set up for a 24 h run at 1 ms and prints its
RSS. A figure never fails the benchmark.
"""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .core_bench import _load

DEFAULT_DURATION = 3600.0
DEFAULT_DT = 0.002
DEFAULT_TAU = 0.1
DAY = 86400.0
#: The sample period of the 24 h estimate.
DAY_DT = 0.001


def add_arguments(parser) -> None:
    parser.add_argument("--command", choices=("simulate", "run", "both"), default="simulate",
                        help="the command soaked (default simulate; run: lock-step)")
    parser.add_argument("--duration", type=float, default=DEFAULT_DURATION,
                        help=f"simulated seconds (default {DEFAULT_DURATION:g})")
    parser.add_argument("--dt", type=float, default=DEFAULT_DT,
                        help=f"sample period (default {DEFAULT_DT:g} s)")
    parser.add_argument("--tau", type=float, default=DEFAULT_TAU,
                        help=f"constant delay (default {DEFAULT_TAU:g} s)")
    parser.add_argument("--every", type=float, default=10.0,
                        help="seconds between the printed looks (default 10)")
    parser.add_argument("--write", metavar="DIR", default=None,
                        help="keep the outputs in DIR/<command> (default: a temporary "
                             "folder, removed at the end)")
    parser.add_argument("--recorder", action="store_true",
                        help="also soak the ROS recorder with synthetic samples")
    parser.add_argument("--recorder-samples", type=int, default=200_000,
                        help="samples fed to the recorder (default 200000)")


def rss_bytes(pid: int | str = "self") -> int:
    """Resident set size of process ``pid`` now (``/proc/<pid>/statm``; 0 once it is gone)."""
    try:
        with open(f"/proc/{pid}/statm", encoding="ascii") as stream:
            return int(stream.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (``/proc/<pid>/task/*/children``)."""
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(child) for child in (task / "children").read_text().split()]
        except (OSError, ValueError):
            continue
    return found


def process_name(pid: int) -> str:
    """A node process's role (its module, ``dosc_ros.nodes.<role>_node``), else its pid."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return str(pid)
    for arg in argv:
        text = arg.decode(errors="replace")
        for role in ("plant", "actuator", "controller", "suite"):
            if text == f"dosc_ros.nodes.{role}_node":
                return role
    return str(pid)


def open_spill_bytes(pid: int) -> int:
    """Bytes of the unnamed spill files (``.dosc-rows-``) process ``pid`` holds open."""
    total = 0
    for fd in Path(f"/proc/{pid}/fd").glob("*"):
        try:
            target = os.readlink(fd)
            if ".dosc-rows-" in target or "(deleted)" in target and "/#" in target:
                total += os.stat(fd).st_size
        except OSError:
            continue
    return total


def folder_bytes(folder: Path) -> tuple[int, int]:
    """``(working record, outputs)`` bytes in ``folder``: files under ``.dosc-work-*``,
    and every other file."""
    work = out = 0
    for path in folder.rglob("*"):
        try:
            if not path.is_file():
                continue
            size = path.stat().st_size
        except OSError:
            continue
        if any(part.startswith(".dosc-work-") for part in path.relative_to(folder).parts):
            work += size
        else:
            out += size
    return work, out


def soak_command(name: str, duration: float, dt: float, tau: float, out: Path,
                 every: float) -> None:
    """Run ``dosc-ros <name>`` and print its processes' RSS and its files over time."""
    args = [sys.executable, "-m", "dosc_ros.cli", name, "--example", "1", "--tau", f"{tau:g}",
            "--dt", f"{dt:g}", "--duration", f"{duration:g}", "--out", str(out)]
    steps = max(1, round(duration / dt))
    print(f"{name}: {' '.join(args[3:])} ({steps} samples; {_load()})")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    start = time.monotonic()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    roles: dict[int, str] = {}
    peaks: dict[str, int] = {}
    peak_work = 0
    writing_at = None
    last_print = -1e9
    print(f"  {'wall s':>7} {'load':>5} {'RSS MB: ' + name:>16} "
          f"{'plant':>7} {'actuator':>8} {'controller':>10} {'record MB':>10} "
          f"{'outputs MB':>10}")
    while proc.poll() is None:
        now = time.monotonic() - start
        for child in children(proc.pid):
            roles.setdefault(child, process_name(child))
        rss = {name: rss_bytes(proc.pid)}
        for child, role in roles.items():
            rss[role] = rss_bytes(child)
        spill = open_spill_bytes(proc.pid) + sum(open_spill_bytes(c) for c in roles)
        work, outputs = folder_bytes(out) if out.is_dir() else (0, 0)
        work += spill
        for key, value in rss.items():
            peaks[key] = max(peaks.get(key, 0), value)
        peak_work = max(peak_work, work)
        if writing_at is None and ((out / "trajectory.csv.tmp").exists()
                                   or (out / "trajectory.csv").exists()):
            writing_at = now
        if now - last_print >= every:
            last_print = now
            print(f"  {now:7.1f} {os.getloadavg()[0]:5.1f} {rss[name] / 1e6:16.1f} "
                  + " ".join(f"{rss.get(role, 0) / 1e6:{width}.1f}"
                             for role, width in (("plant", 7), ("actuator", 8),
                                                 ("controller", 10)))
                  + f" {work / 1e6:10.1f} {outputs / 1e6:10.1f}", flush=True)
        time.sleep(0.25)
    wall = time.monotonic() - start
    stdout, stderr = proc.communicate()
    status = proc.returncode
    report = (stdout.strip().splitlines() or stderr.strip().splitlines() or [""])[-1]
    print(f"  exit {status} after {wall:.1f} s: {report}")
    if status != 0:
        print("  " + stderr.strip().replace("\n", "\n  "))
        return
    print("  peak RSS: " + ", ".join(f"{key} {value / 1e6:.1f} MB"
                                     for key, value in peaks.items()))
    sizes = {"trajectory.csv": (out / "trajectory.csv").stat().st_size,
             "bag/bag.mcap": (out / "bag" / "bag.mcap").stat().st_size,
             "figures": sum(p.stat().st_size for p in out.glob("*.png"))}
    print("  files: " + ", ".join(f"{key} {size / 1e6:.1f} MB ({size / steps:.0f} bytes a "
                                  "sample)" for key, size in sizes.items())
          + f"; working record at its largest {peak_work / 1e6:.1f} MB "
          f"({peak_work / steps:.0f} bytes a sample)")
    if writing_at is None or writing_at >= wall:
        print(f"  wall: {wall:.1f} s (the writing too short to be told apart)")
        return
    loop, write = writing_at, wall - writing_at
    print(f"  wall: {loop:.1f} s to the start of the writing ({steps / loop:.0f} samples/s, "
          f"start-up included), {write:.1f} s writing ({steps / write:.0f} samples/s)")
    day = round(DAY / DAY_DT)
    disk = (sum(sizes.values()) - sizes["figures"] + peak_work) / steps * day
    hours = day * (loop + write) / steps / 3600
    print(f"  a 24 h run at dt = {DAY_DT:g} s ({day} samples) by these figures: disk about "
          f"{disk / 1e9:.0f} GB at its peak (outputs and working record), memory about "
          f"{max(peaks.values()) / 1e6:.0f} MB per process (flat), wall about {hours:.1f} h "
          "at this load")


def soak_recorder(samples: int) -> None:
    import rclpy

    from ..core.simulator import sample_count
    from ..ros.messages import applied_fields, internals_fields, make_array_message
    from ..ros.recorder import Recorder

    n, dt = 3, 0.001
    steps = sample_count(DAY, dt)
    context = rclpy.Context()
    rclpy.init(context=context)
    spill = tempfile.TemporaryDirectory(prefix="dosc_soak_")
    try:
        base = rss_bytes()
        recorder = Recorder(n, steps, context=context, node_name="soak_recorder",
                            spill=spill.name)
        created = rss_bytes()
        truth = make_array_message(applied_fields(n))
        internals = make_array_message(internals_fields(n))
        width_truth, width_internals = len(applied_fields(n)), len(internals_fields(n))
        print(f"recorder (tables spilled to disk) set up for a 24 h run at 1 ms ({steps} "
              f"samples): RSS +{(created - base) / 1e6:.1f} MB at creation")
        print(f"  {'samples fed':>11} {'RSS MB':>9} {'RSS - before':>13} {'on disk MB':>11}")
        every = max(1, samples // 5)
        for k in range(samples):
            truth.data = [float(k), k * dt] + [0.1] * (width_truth - 2)
            internals.data = [float(k), k * dt] + [0.2] * (width_internals - 2)
            recorder.on_applied(truth)
            recorder.on_internals(internals)
            if (k + 1) % every == 0:
                rss = rss_bytes()
                disk = sum(table.disk_bytes for table in
                           (recorder.x, recorder.truth, recorder.internals))
                print(f"  {k + 1:11d} {rss / 1e6:9.1f} {(rss - base) / 1e6:13.1f} "
                      f"{disk / 1e6:11.1f}")
        held = recorder.x.nbytes + recorder.truth.nbytes + recorder.internals.nbytes
        print(f"  recorder chunks in memory: {held / 1e6:.1f} MB for {samples} samples")
        recorder.close_tables()
        recorder.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        spill.cleanup()


def main(args) -> int:
    from ..errors import CommandLineError

    if not (args.duration > 0 and args.dt > 0 and args.tau >= 0 and
            args.recorder_samples >= 1 and args.every > 0):
        raise CommandLineError("--duration, --dt and --every must be > 0, --tau >= 0, "
                               "--recorder-samples >= 1")
    print(f"bench soak ({_load()})")
    names = ("simulate", "run") if args.command == "both" else (args.command,)
    scratch = None if args.write else tempfile.mkdtemp(prefix="dosc_soak_", dir=".")
    try:
        for name in names:
            out = Path(args.write or scratch) / name
            if out.exists():
                raise CommandLineError(f"--write: {str(out)!r} exists; choose a new folder")
            soak_command(name, args.duration, args.dt, args.tau, out, args.every)
            print(f"  ({_load()} at the end)")
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    if args.recorder:
        soak_recorder(args.recorder_samples)
        print(f"  ({_load()} at the end)")
    return 0
