"""Benchmark the ROS 2 node suite: lock-step rate vs a bare ring, real-time latency.

In one run: (1) a bare three-process ring passing a Float64MultiArray around
(the same executor, QoS and spin loop as the nodes) gives the round-trip
rate the transport allows; (2) a lock-step `dosc-ros run` of Example 1 gives
the steps per second the suite reaches; the two alternate ``--repeats``
times (default 3) so a change of load falls on both, and the medians and the
median of the paired ratios are printed (target >= 80 % on a quiet machine),
with the load average and the hypervisor's steal time (``/proc/stat``);
(3) optionally (--long) the full 30 s Example 1 run at dt = 1 ms (target
< 25 s of wall time with start-up); (4) real-time runs at 1 kHz and 500 Hz
(Example 1, tau = ``--realtime-tau``, 0.02 s) report the state-to-torque
latency (median, p99) and the slipped samples (target <= 0.1 %), beside a
stall probe per CPU (:mod:`dosc_ros.benchmarks.machine`) that says how many of
them fall where the machine itself stopped. Figures are printed, never
asserted: the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import array
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..errors import CommandLineError
from ..ros.scheduling import DEFAULT_SCHEDULING, fifo_refusal, parse_scheduling
from .machine import (StallProbes, chance_explained, cpu_times, steal_share,
                      summary_slips_explained)

RING_QOS_DEPTH = 100


def add_arguments(parser) -> None:
    parser.add_argument("--tau", type=float, default=0.1, help="delay of the runs (s)")
    parser.add_argument("--duration", type=float, default=5.0,
                        help="simulated seconds of the lock-step rate run")
    parser.add_argument("--rounds", type=int, default=5000, help="bare ring round trips")
    parser.add_argument("--realtime-duration", type=float, default=5.0,
                        help="seconds of each real-time run")
    parser.add_argument("--realtime-tau", type=float, default=0.02,
                        help="delay of the real-time runs (s; the paper's method at 1 kHz)")
    parser.add_argument("--scheduling", default=None,
                        help="scheduling of the ring's and the lock-step suite's processes "
                             "(as for `dosc-ros run`; default lock-step's, "
                             f"{DEFAULT_SCHEDULING['lockstep']})")
    parser.add_argument("--realtime-scheduling", default=DEFAULT_SCHEDULING["realtime"],
                        help="scheduling of the real-time runs (default real time's, "
                             f"{DEFAULT_SCHEDULING['realtime']})")
    parser.add_argument("--repeats", type=int, default=3,
                        help="ring / lock-step pairs (the medians are printed)")
    parser.add_argument("--long", action="store_true",
                        help="also time the full 30 s Example 1 lock-step run")
    parser.add_argument("--skip-realtime", action="store_true")
    parser.add_argument("--skip-lockstep", action="store_true",
                        help="skip the ring / lock-step pairs (real-time runs only)")
    parser.add_argument("--realtime-rates", type=_rates, default=(1000.0, 500.0),
                        help="comma-separated rates (Hz) of the real-time runs (default "
                             "1000,500)")
    parser.add_argument("--realtime-repeats", type=int, default=1,
                        help="real-time runs per rate (default 1)")
    parser.add_argument("--no-stall-probe", action="store_true",
                        help="do not watch the machine's own stalls beside the real-time runs "
                             "(see `bench machine`)")
    parser.add_argument("--composed", action="store_true",
                        help="also `run --composed` (the three nodes in one process)")
    parser.add_argument("--out", default=None, help="keep the runs' outputs here")


def _rates(text: str) -> tuple[float, ...]:
    try:
        rates = tuple(float(item) for item in text.split(","))
    except ValueError:
        rates = ()
    if not rates or not all(0 < rate <= 10000 for rate in rates):
        raise argparse.ArgumentTypeError(f"expected comma-separated rates in (0, 10000] Hz, "
                                         f"got {text!r}")
    return rates


# -- the bare ring ---------------------------------------------------------------
def ring_node(role: str, rounds: int) -> int:
    """One process of the ring: ``a`` starts it and times ``rounds`` round trips."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from ..ros.executors import make_executor
    from ..ros.messages import ArrayEncoder, decode_array
    from ..ros.qos import loop_qos
    from ..ros.scheduling import tune_process

    after = {"a": "b", "b": "c", "c": "a"}[role]
    before = {"a": "c", "b": "a", "c": "b"}[role]
    rclpy.init()
    node = rclpy.create_node(f"ring_{role}", namespace="/dosc_bench")
    # The ring's processes are scheduled as the suite's (DOSC_ROS_SCHEDULING from main):
    # a, b, c stand for plant, actuator, controller.
    for line in tune_process({"a": "plant", "b": "actuator", "c": "controller"}[role]):
        print(line, file=sys.stderr)
    pub = node.create_publisher(Float64MultiArray, f"ring_{role}{after}", loop_qos())
    msg = Float64MultiArray()
    msg.data = array.array("d", [0.0] * 5)
    # As the nodes' loop links: serialized bytes each way (ArrayEncoder, decode_array).
    encoder = ArrayEncoder([f"f{i}" for i in range(5)])
    count = [0]
    started = [None]

    def on_message(raw):
        received = decode_array(raw, "ring")
        count[0] += 1
        msg.data[0] = received[0] + 1.0
        if role == "a":
            if count[0] == 1:
                started[0] = time.perf_counter()
            elif count[0] > rounds:
                elapsed = time.perf_counter() - started[0]
                print(f"ring_rate {rounds / elapsed}", flush=True)
                rclpy.shutdown()
                return
        pub.publish(encoder.encode(msg.data))

    node.create_subscription(Float64MultiArray, f"ring_{before}{role}", on_message,
                             loop_qos(), raw=True)

    def kick():
        # Start (and, until the ring is closed, restart) the ring from a.
        if role == "a" and count[0] == 0 and pub.get_subscription_count() >= 1:
            pub.publish(encoder.encode(msg.data))

    node.create_timer(0.5, kick)
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.5)
    except Exception:  # noqa: BLE001 - shutdown from inside a callback ends the spin
        pass
    finally:
        rclpy.try_shutdown()
    return 0


def bare_ring_rate(rounds: int, timeout: float = 120.0, scheduling=()) -> float | None:
    """Round trips per second of the three-process ring (None if it did not finish).

    ``scheduling``: the :mod:`dosc_ros.ros.scheduling` settings of its processes.
    """
    from ..ros.scheduling import SCHEDULING_ENV

    cmd = [sys.executable, "-m", "dosc_ros.benchmarks.ros_bench", "ring-node"]
    env = {**os.environ, SCHEDULING_ENV: ",".join(scheduling) or "none"}
    helpers = [subprocess.Popen(cmd + [role, "0"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True, env=env)
               for role in ("b", "c")]
    try:
        done = subprocess.run(cmd + ["a", str(rounds)], capture_output=True, text=True,
                              timeout=timeout, env=env)
        for line in done.stdout.splitlines():
            if line.startswith("ring_rate "):
                return float(line.split()[1])
        return None
    except subprocess.TimeoutExpired:
        return None
    finally:
        for proc in helpers:
            proc.terminate()
        for proc in helpers:
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


# -- suite runs --------------------------------------------------------------------
def suite_run(overrides: dict, out_dir: Path, scheduling=(),
              composed: bool = False) -> tuple[int, dict | None, float]:
    """A `dosc-ros run` of Example 1 with ``overrides``; (status, summary, total wall s)."""
    from ..commands.run import run_suite
    from ..core.config import example_config_path, load_suite_params

    params = load_suite_params(example_config_path(1), overrides)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    code, summary = run_suite(params, out_dir, figures=False, example=1, quiet=True,
                              scheduling=scheduling, composed=composed)
    if code != 0 and summary is None:
        # (run's own error line is quiet here: rclpy's executor needs a real stderr)
        print(f"  (run ended with status {code} before recording; its nodes' logs: "
              f"{out_dir / 'logs'})")
    return code, summary, time.perf_counter() - start


#: What the bare ring runs on: the nodes' own executor, QoS and spin loop.
RING_SETUP = ("rclpy EventsExecutor driven by spin_once, QoS RELIABLE VOLATILE KEEP_LAST "
              f"{RING_QOS_DEPTH} (the suite's lock-step loop profile), Float64MultiArray "
              "of 5 values published and taken as serialized bytes (as the nodes' loop "
              "links), three processes")


def _median(values):
    values = sorted(v for v in values if v is not None)
    if not values:
        return None
    mid = len(values) // 2
    return values[mid] if len(values) % 2 else 0.5 * (values[mid - 1] + values[mid])


def lockstep_rate(args, out_dir: Path):
    """Steps per second of one lock-step run of Example 1 (None if it did not finish)."""
    code, summary, total = suite_run({"tau.offset": args.tau, "duration": args.duration},
                                     out_dir, args.scheduling)
    if not (summary and summary.get("finished")):
        print(f"  lock-step run did not finish (status {code}): "
              f"{(summary or {}).get('diagnosis')}")
        return None, total
    return summary["steps"] / summary["wall_s"], total


def composed_rate(args, out_dir: Path) -> float | None:
    """Steps per second of one `dosc-ros run --composed` (the three nodes in one process)."""
    code, summary, _ = suite_run({"tau.offset": args.tau, "duration": args.duration},
                                 out_dir, args.scheduling, composed=True)
    return summary["steps"] / summary["wall_s"] if summary and summary.get("finished") \
        else None


def main(args) -> int:
    if args.repeats < 1:
        raise CommandLineError(f"--repeats: expected an integer >= 1, got {args.repeats}")
    if args.realtime_repeats < 1:
        raise CommandLineError(f"--realtime-repeats: expected an integer >= 1, got "
                               f"{args.realtime_repeats}")
    try:
        args.scheduling = parse_scheduling(DEFAULT_SCHEDULING["lockstep"]
                                           if args.scheduling is None else args.scheduling)
        realtime_scheduling = parse_scheduling(args.realtime_scheduling)
    except ValueError as exc:
        raise CommandLineError(f"--{exc}") from exc
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    base = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="dosc_ros_bench_"))
    print(f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}, outputs in {base}")
    print(f"bare ring: {RING_SETUP}")
    print("scheduling of the ring's and the lock-step suite's processes: "
          + (", ".join(args.scheduling) or "none")
          + ("" if "fifo" not in args.scheduling else
             f" (SCHED_FIFO not permitted here: {fifo_refusal()})" if fifo_refusal() else
             " (SCHED_FIFO permitted here)"))
    if not args.skip_realtime:
        print("scheduling of the real-time runs: " + (", ".join(realtime_scheduling) or "none"))
    _print_load("at start")
    cpu_start = cpu_times()

    rate = None if args.skip_lockstep else lockstep_section(args, base)

    if args.composed:
        composed = [composed_rate(args, base / f"composed_{repeat}")
                    for repeat in range(args.repeats)]
        rate_c = _median(composed)
        print("composed (`run --composed`: the three nodes in one process on one executor), "
              f"median of {args.repeats}: "
              + (f"{rate_c:.0f} steps/s ({1e3 / rate_c:.3f} ms a step)" if rate_c else "none")
              + (f"; separate processes (the default) {rate:.0f} steps/s" if rate else ""))

    if args.long:
        code, summary, total = suite_run({"tau.offset": args.tau, "duration": 30.0,
                                          "dt": 0.001}, base / "lockstep30",
                                         args.scheduling)
        if summary and summary.get("finished"):
            print(f"30 s Example 1 lock-step at dt = 1 ms: loop {summary['wall_s']:.1f} s, "
                  f"total {total:.1f} s wall (target < 25 s with start-up)")
        else:
            print(f"30 s lock-step run did not finish (status {code})")

    if not args.skip_realtime:
        realtime_section(args, base, realtime_scheduling)
    steal = steal_share(cpu_start, cpu_times())
    if steal is not None:
        print(f"hypervisor steal time over the whole benchmark: {100 * steal:.1f} % of CPU time")
    _print_load("at the end")
    return 0


def lockstep_section(args, base: Path):
    """Ring / lock-step pairs; prints the medians and returns lock-step's steps/s (or None)."""
    # The ring and the suite alternate, so a change of the machine's load falls on both;
    # each pair gives a ratio, and the medians are printed.
    rings, rates, ratios, totals = [], [], [], []
    for repeat in range(args.repeats):
        cpu_before = cpu_times()
        ring = bare_ring_rate(args.rounds, scheduling=args.scheduling)
        rate, total = lockstep_rate(args, base / f"lockstep_{repeat}")
        steal = steal_share(cpu_before, cpu_times())
        rings.append(ring)
        rates.append(rate)
        totals.append(total)
        if ring and rate:
            ratios.append(rate / ring)
        print(f"  repeat {repeat + 1}: bare ring "
              + (f"{ring:.0f} round trips/s" if ring else "did not finish")
              + ", lock-step " + (f"{rate:.0f} steps/s" if rate else "did not finish")
              + (f", ratio {100 * rate / ring:.0f} %" if ring and rate else "")
              + (f" (steal {100 * steal:.1f} %, load {os.getloadavg()[0]:.2f})"
                 if steal is not None else ""), flush=True)
    ring, rate, ratio = _median(rings), _median(rates), _median(ratios)
    print(f"bare three-process ring, median of {args.repeats}: "
          + (f"{ring:.0f} round trips/s ({1e3 / ring:.3f} ms a round)" if ring else "none"))
    print(f"lock-step Example 1, tau = {args.tau:g} s, {args.duration:g} s at dt = 1 ms, "
          f"median of {args.repeats}: "
          + (f"{rate:.0f} steps/s ({1e3 / rate:.3f} ms a step); with start-up and shutdown "
             f"{_median(totals):.2f} s a run" if rate else "none"))
    if ratio is not None:
        print(f"lock-step / bare ring, median of {len(ratios)} paired ratios: "
              f"{100 * ratio:.0f} % (range {100 * min(ratios):.0f}-{100 * max(ratios):.0f} %; "
              "target >= 80 % on a quiet machine)")
    return rate


def realtime_section(args, base: Path, scheduling) -> None:
    """Real-time runs at each rate of ``--realtime-rates``, ``--realtime-repeats`` times."""
    for repeat in range(args.realtime_repeats):
        for rate in args.realtime_rates:
            dt = 1.0 / rate
            label = f"{rate / 1000:g} kHz" if rate >= 1000 else f"{rate:g} Hz"
            cpu_before = cpu_times()
            run_dir = base / (f"realtime_{rate:g}" + (f"_{repeat}" if repeat else ""))
            with StallProbes(enabled=not args.no_stall_probe,
                             save_to=run_dir / "machine_stalls.json") as probes:
                code, summary, _ = suite_run(
                    {"tau.offset": args.realtime_tau, "duration": args.realtime_duration,
                     "dt": dt, "mode": "realtime"}, run_dir, scheduling)
            steal = steal_share(cpu_before, cpu_times())
            if summary is None:
                print(f"real time {label}: no result (status {code})")
                continue
            print(f"real time {label}, Example 1, tau = {args.realtime_tau:g} s: "
                  + realtime_line(summary, dt, args.realtime_tau, probes.report)
                  + (f"; steal {100 * steal:.1f} %" if steal is not None else ""), flush=True)
            if probes.report.cpus:
                print("  " + probes.report.describe().replace("\n", "\n  "), flush=True)


def realtime_line(summary: dict, dt: float, tau: float, report) -> str:
    """A real-time run's figures: latency, slipped samples, and how many a stall explains.

    A slipped sample is one the plant integrated with the held torque (``missed``);
    ``late`` counts those whose torque came after all, so it is a part of ``missed``,
    not added to it.
    """
    med, p99 = summary.get("latency_median_s"), summary.get("latency_p99_s")
    if med is None:
        return f"no latency figures (outcome {summary.get('outcome')})"
    steps = summary.get("steps") or 0
    missed = summary.get("missed") or 0
    line = (f"{steps} samples: state-to-torque latency median {1e3 * med:.3f} ms, p99 "
            f"{1e3 * p99:.3f} ms; slipped (integrated with the held torque) {missed} "
            f"({100 * missed / max(steps, 1):.3f} %; target <= 0.1 %), of which the torque "
            f"came late {summary.get('late')}; controller skipped "
            f"{summary.get('controller_gaps')}, torques released ahead "
            f"{summary.get('released_ahead')}; outcome {summary.get('outcome')}")
    explained = summary_slips_explained(summary, dt, tau, report)
    if explained is not None:
        windows = summary["slip_windows"]
        line += (f"; {explained} of {sum(k1 - k0 + 1 for k0, k1 in windows)} slipped samples "
                 f"within tau of >= 5 ms of machine stalls on one CPU (seen by the stall probe)")
        if windows:
            longest = max(k1 - k0 + 1 for k0, k1 in windows)
            chance = chance_explained(steps, longest, summary["loop_start_monotonic"], dt, tau,
                                      report.stalls(0.0))
            line += f"; a window of {longest} samples anywhere in the run: {100 * chance:.1f} %"
        if summary.get("slip_windows_dropped"):
            line += f" ({summary['slip_windows_dropped']} more runs of slips not kept)"
    return line


def _print_load(when: str) -> None:
    try:
        load = os.getloadavg()[0]
    except OSError:
        return
    print(f"load average (1 min) {when}: {load:.2f} on {os.cpu_count()} cores "
          "(other work on the machine slows every figure)")


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "ring-node":
        sys.exit(ring_node(sys.argv[2], int(sys.argv[3])))
    sys.exit("usage: python -m dosc_ros.benchmarks.ros_bench ring-node ROLE ROUNDS")
