"""A lock-step run under a flood of another run's messages on its loop topics.

``bench flood`` starts ``dosc-ros run`` (Example 1, lock-step, tau = --tau) and, once its
plant runs, a separate process that publishes messages labelled with another run id on
the three loop topics (``plant/state``, ``controller/command``, ``actuator/torque``, in
turn) at --rate messages a second in all (shared by --processes flood processes), until
the run ends (at most --flood-seconds).
Then ``dosc-ros simulate`` of the same configuration, and it prints: the run's outcome,
whether its ``trajectory.csv`` is byte for byte ``simulate``'s, ``summary.json``'s
``foreign_seen`` (the flood messages the recorder's watch saw), the messages the flood
sent and the rate it achieved, the plant's retries, the wall time of the run and the load
average. DDS stays on localhost (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the
environment says otherwise. A figure never fails the benchmark; the exit status is 0.
"""

from __future__ import annotations

import filecmp
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .machine import load_average

DEFAULT_RATE = 4000.0
DEFAULT_DURATION = 30.0
DEFAULT_TAU = 0.1
#: The run id the flood's messages carry (another run's: not the one ``run`` draws).
FLOOD_RUN_ID = "f100d0f100d0f100"
#: Distinct messages (sample indices 0..) the flood sends on each topic, in turn.
FLOOD_VARIANTS = 1000
#: Seconds between the flood's bursts (rate * this messages each).
BURST_PERIOD = 0.01


def add_arguments(parser) -> None:
    parser.add_argument("--duration", type=float, default=DEFAULT_DURATION,
                        help=f"simulated seconds of the run (default {DEFAULT_DURATION:g})")
    parser.add_argument("--rate", type=float, default=DEFAULT_RATE,
                        help=f"flood messages a second, all three topics together "
                             f"(default {DEFAULT_RATE:g})")
    parser.add_argument("--tau", type=float, default=DEFAULT_TAU,
                        help=f"constant delay (default {DEFAULT_TAU:g} s)")
    parser.add_argument("--flood-seconds", type=float, default=600.0,
                        help="the flood stops after this many seconds at most (default 600)")
    parser.add_argument("--processes", type=int, default=1,
                        help="flood processes sharing --rate (default 1; on a loaded machine "
                             "one Python process may not reach the rate: see 'flood: sent')")
    parser.add_argument("--namespace", default="/dosc", help="the run's (default /dosc)")
    parser.add_argument("--keep", metavar="DIR", default=None,
                        help="keep the run's and simulate's outputs in DIR (default: a "
                             "temporary folder, removed at the end)")


def main(args) -> int:
    for option in ("rate", "duration", "flood_seconds", "processes"):
        value = getattr(args, option)
        if not value > 0:
            print(f"bench flood: --{option.replace('_', '-')} must be > 0, got {value:g}",
                  file=sys.stderr)
            return 2
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **os.environ, "MPLBACKEND": "Agg"}
    with tempfile.TemporaryDirectory(prefix="dosc_flood_") as tmp:
        base = Path(args.keep) if args.keep else Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        report = flood_run(args, base, env)
    print_report(report)
    return 0


def flood_run(args, base: Path, env: dict) -> dict:
    """Run, flood and simulate; return the figures (:func:`print_report`)."""
    common = ["--example", "1", "--tau", f"{args.tau:g}", "--duration", f"{args.duration:g}",
              "--no-figures"]
    cli = [sys.executable, "-m", "dosc_ros.cli"]
    load_before = load_average()
    run_out, sim_out = base / "run", base / "simulate"
    run = subprocess.Popen([*cli, "run", *common, "--no-bag", "--namespace", args.namespace,
                            "--out", str(run_out), "--overwrite"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    started = time.monotonic()
    processes = getattr(args, "processes", 1)
    floods = [subprocess.Popen([sys.executable, "-m", "dosc_ros.benchmarks.flood_bench",
                                f"{args.rate / processes:g}", f"{args.flood_seconds:g}",
                                args.namespace],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=env) for _ in range(processes)]
    outputs = []
    try:
        _, run_err = run.communicate()
        run_wall = time.monotonic() - started
    finally:
        for flood in floods:
            flood.terminate()   # it stops on SIGTERM and prints its figures
        outputs = [flood.communicate(timeout=30) for flood in floods]
    load_after = load_average()
    figures = _sum_figures([json.loads(text.strip().splitlines()[-1])
                            for text, _ in outputs if text.strip()])
    flood_err = "".join(err for _, err in outputs)
    subprocess.run([*cli, "simulate", *common, "--out", str(sim_out), "--overwrite"], env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    summary_path = run_out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    traj, ref = run_out / "trajectory.csv", sim_out / "trajectory.csv"
    equal = traj.exists() and ref.exists() and filecmp.cmp(traj, ref, shallow=False)
    return {"args": args, "exit": run.returncode, "summary": summary, "equal": equal,
            "flood": figures, "flood_err": flood_err[-400:], "run_err": run_err[-800:],
            "run_wall_s": run_wall, "load": (load_before, load_after)}


def _sum_figures(parts: list) -> dict:
    """The flood processes' figures together (sent and by topic summed, the longest time)."""
    if not parts:
        return {}
    by_topic = {}
    for part in parts:
        for topic, count in part["by_topic"].items():
            by_topic[topic] = by_topic.get(topic, 0) + count
    return {"sent": sum(part["sent"] for part in parts), "by_topic": by_topic,
            "seconds": max(part["seconds"] for part in parts), "processes": len(parts)}


def print_report(report: dict) -> None:
    args, summary, flood = report["args"], report["summary"], report["flood"]
    print(f"bench flood: dosc-ros run --example 1 --tau {args.tau:g} --duration "
          f"{args.duration:g} (lock-step) under {args.rate:g} foreign msg/s on the loop topics")
    print(f"  outcome: {summary.get('outcome')} (exit {report['exit']}), finished "
          f"{summary.get('finished')}; fault: {summary.get('fault')}")
    print(f"  trajectory.csv byte for byte simulate's: {'yes' if report['equal'] else 'NO'}")
    seen = summary.get("foreign_seen") or {}
    print(f"  foreign_seen (summary.json): total {seen.get('total')}, by topic "
          f"{seen.get('by_topic')}, filtered {seen.get('filtered')}")
    sent, seconds = flood.get("sent"), flood.get("seconds")
    rate = f"{sent / seconds:.0f} msg/s over {seconds:.1f} s" if sent and seconds else "n/a"
    print(f"  flood: sent {sent} ({rate}; {flood.get('processes')} process(es); by topic "
          f"{flood.get('by_topic')})")
    rejected = {role: {k: v for k, v in (counts or {}).items() if v}
                for role, counts in (summary.get("rejected") or {}).items()}
    print(f"  plant retries: {summary.get('repeats')}; rejected by the nodes: {rejected}")
    load = report["load"]
    print(f"  wall: {report['run_wall_s']:.1f} s for the run; load average "
          f"{_fmt(load[0])} before, {_fmt(load[1])} after")
    if not report["equal"] or report["exit"] != 0:
        print(f"  run's stderr (end): {report['run_err'].strip()[-600:]}")
        if report["flood_err"].strip():
            print(f"  flood's stderr (end): {report['flood_err'].strip()}")


def _fmt(value) -> str:
    return "n/a" if value is None else f"{value:.1f}"


# -- the flood process ---------------------------------------------------------------
def flood(rate: float, seconds: float, namespace: str) -> dict:
    """Wait for the run's plant to run, then publish another run's loop messages at ``rate``
    (all topics together) until SIGTERM, the plant's final status or ``seconds``."""
    import array
    import signal

    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64MultiArray, String

    from ..ros.messages import (COMMAND_FIELDS, TOPICS, TORQUE_FIELDS, ArrayEncoder,
                                state_fields)
    from ..ros.qos import status_qos
    from ..ros.run_filter import LOOP_TOPICS

    stop = []
    # rclpy's own SIGTERM handler would shut the context down under the loop: note it only.
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    node = rclpy.create_node(f"flood_{os.getpid()}", namespace=namespace)
    plant = {}
    node.create_subscription(String, TOPICS["plant_status"],
                             lambda msg: plant.update(json.loads(msg.data)), status_qos())
    deadline = time.monotonic() + seconds
    # Its publishers come once the plant runs: before, run would take them for another
    # suite's and refuse to start.
    while not stop and time.monotonic() < deadline and plant.get("state") != "running":
        rclpy.spin_once(node, timeout_sec=0.05)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    fields = {TOPICS["state"]: state_fields(3), TOPICS["command"]: COMMAND_FIELDS,
              TOPICS["torque"]: TORQUE_FIELDS}
    topics = [(topic, fields[topic]) for topic in LOOP_TOPICS]
    # Serialized ahead (FLOOD_VARIANTS samples a topic, sent in turn): a publish of bytes
    # is all the flood costs per message.
    links = []
    for topic, names in topics:
        encoder = ArrayEncoder(names, FLOOD_RUN_ID)
        ready = [encoder.encode(array.array("d", [k, k * 0.001] + [0.0] * (len(names) - 2)))
                 for k in range(FLOOD_VARIANTS)]
        links.append((topic, node.create_publisher(Float64MultiArray, topic, qos), ready))
    counts = {topic: 0 for topic, _ in topics}

    start = time.monotonic()
    sent = 0
    while not stop and time.monotonic() < deadline \
            and plant.get("state") in ("running", None):
        due = int((time.monotonic() - start) * rate)
        while sent < due:
            topic, pub, ready = links[sent % 3]
            pub.publish(ready[(sent // 3) % FLOOD_VARIANTS])
            counts[topic] += 1
            sent += 1
        rclpy.spin_once(node, timeout_sec=BURST_PERIOD)
    elapsed = time.monotonic() - start
    node.destroy_node()
    rclpy.try_shutdown()
    return {"sent": sent, "seconds": elapsed, "by_topic": counts}


if __name__ == "__main__":
    print(json.dumps(flood(float(sys.argv[1]), float(sys.argv[2]), sys.argv[3])), flush=True)
