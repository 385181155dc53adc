"""Run the controller as three ROS 2 node processes (plant, actuator, controller).

Starts the nodes as child processes (no launch files; ``--composed``: one process
holding the three), waits until they have discovered each other, runs the loop
lock-step (the default: the same numbers as `simulate`) or in real time, collects
the records the nodes stream to files, and writes trajectory.csv, summary.json
(with the mode) and the figures to --out (a folder holding another run's files
is refused unless --overwrite). Every child is ended on success, failure,
Ctrl-C, SIGTERM and SIGHUP; a signal while the files are being written is
deferred until they are whole. Exit status: 0 finished,
3 diverged (data up to the divergence kept), 1 a node died or fell silent
(data so far kept, the node named), 2 bad input or an output folder that
cannot take the files, 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import sys

from ..errors import CommandLineError
from ..ros.scheduling import DEFAULT_SCHEDULING, parse_scheduling
from .common import add_run_arguments, finite_positive_option, params_from_args, ros_name
from .external_plant import check_external_plant
from .outputs import (check_memory, claim_out_dir, csv_size_estimate, disk_needs,
                      working_set_bytes)


def add_arguments(parser) -> None:
    add_run_arguments(parser, default_out="results/run")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep (deterministic, = simulate) or realtime (wall clock)")
    parser.add_argument("--namespace", default="/dosc",
                        help="ROS namespace of the suite (default /dosc)")
    parser.add_argument("--discovery-timeout", type=str, default="30",
                        help="seconds to wait for the nodes to find each other")
    parser.add_argument("--silence-timeout", type=str, default=None,
                        help="seconds without progress before a node is reported silent")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--nodes", default="plant,actuator,controller",
                        help="the nodes started on this host, e.g. plant,actuator (the others "
                             "run elsewhere on the same ROS_DOMAIN_ID; README: across machines)")
    parser.add_argument("--run-id", default=None,
                        help="the run's identity (8 to 32 lowercase hex digits; default a new "
                             "one): with --nodes, give every host the same")
    parser.add_argument("--no-bag", action="store_true",
                        help="skip the ROS 2 bag (<out>/bag, rosbag2 with MCAP storage)")
    parser.add_argument("--composed", action="store_true",
                        help="the three nodes in one process on one executor (faster, "
                             "no isolation; default: three processes)")
    parser.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
                        help="last: remappings given to every node started here, "
                             "--ros-args -r FROM:=TO ... (e.g. joint_states:=/joint_states "
                             "for a plant in the root namespace; docs/own-plant.md)")
    parser.add_argument("--scheduling", default=None,
                        help="the nodes' scheduling: comma-separated fifo (SCHED_FIFO where "
                             "permitted), affinity (a core per node, with fifo), gc, or none "
                             f"(default {DEFAULT_SCHEDULING['lockstep']} in lock-step, "
                             f"{DEFAULT_SCHEDULING['realtime']} in real time; see docs/ros.md)")


def main(args) -> int:
    from ..core.parameters import validate
    from ..core.simulator import sample_count

    overrides = {"mode": args.mode}
    namespace = ros_name("--namespace", args.namespace)
    discovery_timeout = finite_positive_option("--discovery-timeout", args.discovery_timeout)
    if args.silence_timeout is not None:
        overrides["silence_timeout"] = finite_positive_option("--silence-timeout",
                                                              args.silence_timeout)
    try:
        scheduling = None if args.scheduling is None else parse_scheduling(args.scheduling)
    except ValueError as exc:
        raise CommandLineError(f"--{exc}") from exc
    params = validate({**params_from_args(args), **overrides})
    roles = parse_nodes(args.nodes)
    remaps = parse_remaps(args.ros_args)
    check_external_plant(params, roles)
    if args.run_id is not None:
        params = validate({**params, "run_id": args.run_id})   # refused naming run_id
    if args.composed and len(roles) != 3:
        raise CommandLineError("--composed runs the three nodes in one process: no --nodes")
    if args.composed and params.get("plant_interface") == "joint_state":
        raise CommandLineError("--composed runs the suite's own plant node: with "
                               "plant_interface: joint_state the plant is a node of its own")
    steps = sample_count(params["duration"], params["dt"])
    check_memory(working_set_bytes(internals_width(params["n"]), figures=not args.no_figures),
                 f"duration {params['duration']:g} s at dt {params['dt']:g} s")
    out_dir = claim_out_dir(args.out, args.overwrite, csv_size_estimate(steps, params["n"]),
                            say=lambda line: print(line, file=sys.stderr),
                            other_bytes=disk_needs(steps, params["n"], bag=not args.no_bag,
                                                   records=record_bytes_per_sample(params["n"])),
                            figures=not args.no_figures)
    code, _summary_fields = run_suite(params, out_dir, namespace=namespace,
                                      discovery_timeout=discovery_timeout,
                                      figures=not args.no_figures, example=args.example,
                                      scheduling=scheduling, composed=args.composed,
                                      bag=not args.no_bag, roles=roles, run_id=args.run_id,
                                      remaps=remaps)
    return code


def parse_remaps(words) -> tuple:
    """``--ros-args -r FROM:=TO ...``: the remapping arguments for the nodes started here.

    Only topic remappings: the namespace is ``--namespace``, the parameters are the run's.
    """
    words = list(words or ())
    out = []
    for at in range(0, len(words), 2):
        flag, rule = words[at], words[at + 1] if at + 1 < len(words) else None
        if flag not in ("-r", "--remap") or rule is None or ":=" not in rule \
                or rule.startswith(("__ns:=", "__node:=", "__name:=")):
            raise CommandLineError(f"--ros-args: expected -r FROM:=TO pairs (topic remappings; "
                                   f"the namespace is --namespace), got {' '.join(words)!r}")
        source, target = rule.split(":=", 1)
        if not source or not target:
            raise CommandLineError(f"--ros-args: remapping {rule!r} needs FROM:=TO")
        out += ["-r", rule]
    return tuple(out)


def internals_width(n: int) -> int:
    """Values of a ``controller/internals`` row, with room for a method's extras."""
    return 7 * n + 4


def record_bytes_per_sample(n: int) -> int:
    """Disk bytes per sample of ``run``'s working record: the plant's and the controller's
    record files and the recorder's three tables (state, truth, internals), spilled to
    disk in the output folder while the run lasts. Each record row carries its wall time
    (one more 8-byte value); the commands, the torques and the bag's derived truth too."""
    nodes = 2 * (n + 4) + internals_width(n) + 1   # the plant's two records, the internals
    nodes += 2 * 4 + (2 * n + 4) + 1               # command, torque_sent; the truth
    recorder = n + (n + 2) + internals_width(n)
    return 8 * (nodes + recorder)


def parse_nodes(text: str) -> tuple:
    """``--nodes``: comma-separated roles, each once, at least one."""
    roles = tuple(part.strip() for part in text.split(",") if part.strip())
    known = ("plant", "actuator", "controller")
    unknown = [role for role in roles if role not in known]
    if not roles or unknown or len(set(roles)) != len(roles):
        raise CommandLineError(f"--nodes: expected distinct names among {', '.join(known)}, "
                               f"got {text!r}")
    return tuple(role for role in known if role in roles)


def run_suite(params: dict, out_dir, namespace: str = "/dosc", discovery_timeout: float = 30.0,
              figures: bool = True, example=None, quiet: bool = False,
              scheduling=None, composed: bool = False, bag: bool = False,
              roles=("plant", "actuator", "controller"), run_id=None, remaps=()):
    """Run the three node processes on ``params``; write the outputs; return (status, summary).

    The summary is None when the run was interrupted before anything was recorded.
    ``scheduling``: the settings of :mod:`dosc_ros.ros.scheduling` for the node processes
    (a comma-separated string or a sequence; empty: none; None: the mode's default,
    :data:`~dosc_ros.ros.scheduling.DEFAULT_SCHEDULING`). ``composed``: the three nodes
    in one process (``dosc_ros.nodes.suite_node``) instead of three.
    ``bag`` writes ``<out>/bag`` too (the command line's default; the benchmarks skip it).
    ``roles``: the nodes started here; with some of them on another host the recorder
    reads the recorded topics over DDS (the nodes' record files are on their own hosts),
    and every host gives the same ``run_id`` (else each refuses the other's messages).
    With ``plant_interface: joint_state`` the plant is the user's (``roles`` the actuator
    and the controller): their records make the trajectory, truth absent. ``remaps``:
    ``-r FROM:=TO`` arguments for every node started here.

    The run is the steps of :class:`~dosc_ros.commands.suite_run.SuiteRun` in order, each
    resource they take entered on one ``ExitStack`` that closes it however the run ends.
    A Ctrl-C, SIGTERM or SIGHUP at any step keeps what was recorded so far (exit 130); a
    step that ends the run early has said why (:class:`~.suite_run.EndRun`).
    """
    from .suite_run import EndRun, SuiteRun

    with contextlib.ExitStack() as stack:
        run = SuiteRun(stack, params, out_dir, namespace=namespace,
                       discovery_timeout=discovery_timeout, figures=figures, example=example,
                       quiet=quiet, scheduling=scheduling, composed=composed, bag=bag,
                       roles=roles, run_id=run_id, remaps=remaps)
        try:
            run.note_signals()
            run.stage_records()
            run.open_ros()
            run.refuse_another_suite()
            run.take_run_id()
            run.write_params_file()
            run.open_recorder()
            run.start_nodes()
            run.wait_for_discovery()
            run.check_agreement()
            run.start_loop()
            run.supervise()
        except KeyboardInterrupt:
            run.take_interrupt()
        except EndRun as end:
            return end.status, None
        run.stop_nodes()
        summary = run.write_files()
    return run.report(summary)
