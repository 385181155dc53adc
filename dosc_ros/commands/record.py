"""Record a suite started elsewhere (node executables, `ros2 run`, another host).

Reads the running nodes' parameters through their parameter services, records
the run like `dosc-ros run` does (it never starts the plant: start it with
`ros2 topic pub --once <ns>/plant/start std_msgs/msg/Empty "{}"` or autostart; a plant
given a `run_id` takes only `<ns>/plant/start_run` with that id, a `std_msgs/String`),
and when the plant reports its end writes trajectory.csv, summary.json and the
ROS 2 bag (<out>/bag, rosbag2 with MCAP storage) to --out. A recorder that joins
a run late gets the samples the nodes' writers still hold (20 s at 1 kHz). Use
the suite's ROS_DOMAIN_ID and discovery settings. A folder holding another run's files is
refused unless --overwrite, and the disk must have room for the run's files, as with
`run`. A suite stopped outside this command (its plant node leaves the ROS graph) is
said so, not taken for a silent node. Exit status: 0 finished, 3 diverged, 1 stalled,
stopped or no suite found, 2 bad input or output folder, 130 interrupted.
"""

from __future__ import annotations

import contextlib
import sys
import tempfile
import time

from ..errors import EXIT_DIVERGED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK
from .node_parameters import suite_parameters
from .outputs import (WORK_PREFIX, check_disk, check_memory, claim_out_dir,
                      csv_size_estimate, disk_needs, working_set_bytes)
from .run_summary import missed_quality
from .session import executor_of, node_on, ros_context, signals_noted


def add_arguments(parser) -> None:
    parser.add_argument("--namespace", default="/dosc",
                        help="ROS namespace of the suite (default /dosc)")
    parser.add_argument("--out", default="results/record", help="output folder")
    parser.add_argument("--timeout", type=float, default=30.0,
                        help="seconds to wait for the nodes and for the plant to start")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--overwrite", action="store_true",
                        help="remove an earlier run's files (trajectory.csv, summary.json, the "
                             "figures, the bag) from --out first (else such a folder is "
                             "refused)")


#: Seconds the plant node must be missing from the graph before the suite counts as stopped.
LEFT_GRAPH_SECONDS = 1.0


class SuiteWatch:
    """``alive()`` of the record's supervisor: raises ``KeyboardInterrupt`` once this
    command got SIGINT / SIGTERM / SIGHUP (noted by :meth:`note`, never raised inside an
    executor callback), and names the plant node once it has left the ROS graph for
    :data:`LEFT_GRAPH_SECONDS` (the suite was stopped outside this command)."""

    def __init__(self, node, namespace: str):
        self.node, self.namespace = node, namespace
        self.signum = None
        self.missing_since = None
        self.left = False

    def note(self, signum, frame):
        self.signum = signum

    def __call__(self):
        if self.signum is not None:
            raise KeyboardInterrupt
        present = ("plant", self.namespace) in self.node.get_node_names_and_namespaces()
        if present:
            self.missing_since = None
            return None
        now = time.monotonic()
        self.missing_since = self.missing_since or now
        if now - self.missing_since < LEFT_GRAPH_SECONDS:
            return None
        self.left = True
        return "plant", "it left the ROS graph"


def main(args) -> int:
    import rclpy

    from ..core.simulator import sample_count
    from ..ros.bag import write_run_bag
    from ..ros.recorder import Recorder, plant_truth
    from ..ros.supervisor import Supervisor
    from .simulate import write_outputs

    namespace = "/" + args.namespace.strip("/")
    # Locked, another run's files refused (or removed with --overwrite), probed; the disk
    # is checked once the nodes said how long the run is.
    out_dir = claim_out_dir(args.out, args.overwrite,
                            say=lambda line: print(line, file=sys.stderr))
    # Each resource entered once on one stack, closed in the reverse order however the
    # command ends (session.py).
    with contextlib.ExitStack() as stack:
        # The recorder's tables go to disk here (a few chunks in memory), as in `run`.
        work = stack.enter_context(tempfile.TemporaryDirectory(prefix=WORK_PREFIX, dir=out_dir))
        context = stack.enter_context(ros_context())
        executor = stack.enter_context(executor_of(context))
        helper = stack.enter_context(node_on(executor, rclpy.create_node("record_params",
                                                                        context=context)))
        params = suite_parameters(helper, executor, namespace, args.timeout)
        steps = sample_count(params["duration"], params["dt"])
        n, figures = params["n"], not args.no_figures
        check_memory(working_set_bytes(7 * n + 4, figures=figures),
                     f"duration {params['duration']:g} s at dt {params['dt']:g} s")
        check_disk(out_dir, csv_size_estimate(steps, n), disk_needs(steps, n), figures,
                   args.out)
        recorder = Recorder(params["n"], steps, params["mode"], dt=params["dt"],
                            run_id=params.get("run_id", ""), context=context,
                            namespace=namespace, node_name="dosc_record", spill=work,
                            truth_of=known_truth(params, plant_truth))
        stack.enter_context(node_on(executor, recorder,
                                    close=(recorder.close_records, recorder.close_tables)))
        print(f"recording {namespace} ({params['mode']}, {steps} samples of "
              f"{params['dt']:g} s); start the plant if it waits", file=sys.stderr)
        # From here a signal is only noted (the supervisor's loop raises it between spins).
        watch = SuiteWatch(helper, namespace)
        stack.enter_context(signals_noted(watch.note))
        recording_from = time.time_ns()   # the bag's wall start (the plant starts later)
        outcome = Supervisor(recorder, executor, params, alive=watch).run(
            start_timeout=args.timeout, send_start=False)
        if watch.left and outcome.state == "died":
            outcome.state = "stopped"
            outcome.fault = ("the suite was stopped outside dosc-ros record (by its user, "
                             "or killed): " + outcome.fault.replace(" died at ", " left at "))
        summary = record_summary(outcome, params, namespace)
        write_outputs(out_dir, outcome.result.trajectory, summary, figures=figures,
                      params=params)
        bag = write_run_bag(out_dir, outcome.result.trajectory, params,
                            statuses=outcome.recorder_status, namespace=namespace,
                            run_id=params.get("run_id", ""), wall_start_ns=recording_from,
                            source="record: rebuilt from the recorded topics, one message "
                                   "per topic and sample; wall start: when dosc-ros record "
                                   "began to record")
        print(f"wrote {out_dir}/trajectory.csv, summary.json, {bag}", file=sys.stderr)
        return report(outcome, summary)


def record_summary(outcome, params: dict, namespace: str) -> dict:
    """summary.json of a recorded run (a real-time one's quality warned about here)."""
    from ..core.simulator import summarise

    extra = {}
    if params["mode"] == "realtime":
        plant = outcome.plant_status or {}
        quality, note = missed_quality(params, plant.get("missed"), outcome.result.steps,
                                       plant.get("first_missed"))
        extra = {"missed": plant.get("missed"), "quality": quality,
                 "quality_notes": [note] if note else []}
        if note:
            print(f"dosc-ros record: warning: {note}", file=sys.stderr)
    return summarise(outcome.result, params, mode=params["mode"], namespace=namespace,
                     outcome=outcome.state, fault=outcome.fault, recorded_by="record", **extra)


def report(outcome, summary: dict) -> int:
    """The line on how the recorded run ended; the exit status."""
    from .simulate import report_line

    if outcome.state == "finished":
        print(report_line(summary))
        return EXIT_OK
    if outcome.state == "diverged":
        print(report_line(summary), file=sys.stderr)
        return EXIT_DIVERGED
    if outcome.state == "interrupted":
        return EXIT_INTERRUPTED
    print(f"dosc-ros record: error: {outcome.fault}", file=sys.stderr)
    return EXIT_FAILED


def known_truth(params: dict, plant_truth):
    """The suite plant's ``truth_of`` from the parameters the nodes declare, or None (an
    external plant, or a model the parameters read do not name: the truth is absent)."""
    from ..core.parameters import ConfigError

    if params.get("plant_interface") == "joint_state":
        return None
    try:
        return plant_truth(params)
    except (KeyError, ValueError, ConfigError):
        return None
