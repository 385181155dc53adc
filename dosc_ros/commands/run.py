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
import os
import signal
import sys
import tempfile
import time

from ..errors import (EXIT_DIVERGED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE,
                      CommandLineError)
from ..ros.scheduling import (DEFAULT_SCHEDULING, SCHEDULING_ENV, default_scheduling,
                              parse_scheduling)
from ..ros.shared_memory import stale_files
from .common import add_run_arguments, finite_positive_option, params_from_args, ros_name
from .outputs import (WORK_PREFIX, SignalGuard, check_memory, claim_out_dir,
                      csv_size_estimate, disk_needs, working_set_bytes)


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


#: Seconds a plant node that ends by itself (mujoco_plant_node) is given to exit after the
#: run's last sample, before it is stopped.
PLANT_EXIT_SECONDS = 20.0

#: Seconds `run` watches the graph for another suite before it starts its nodes.
PREFLIGHT_SECONDS = 1.0


class _Terminated(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP to the entry script."""


class _StopRequest:
    """SIGINT / SIGTERM / SIGHUP handler that only notes the signal.

    Raising from the handler itself could land inside an executor callback (C++
    calling Python), which leaves the executor unusable for the final drain; the
    supervisor's loops poll :meth:`check` between spins instead, where raising is safe.
    """

    def __init__(self):
        self.signum = None

    def __call__(self, signum, frame):
        self.signum = signum

    def check(self):
        if self.signum is not None:
            raise _Terminated()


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


def check_external_plant(params: dict, roles) -> None:
    """``plant_interface: joint_state``: the plant is a JointState node, so this host runs
    the actuator and the controller (their records make the trajectory), and with all three
    roles also the node of this package that serves the plant (a MuJoCo model's,
    :func:`~.simulate.serving_node`); any other plant is the user's own node."""
    from .simulate import serving_node
    if params.get("plant_interface") != "joint_state":
        return
    if tuple(roles) == ("plant", "actuator", "controller") and serving_node(params):
        return
    if tuple(roles) != ("actuator", "controller"):
        raise CommandLineError(
            "plant_interface: joint_state drives your own plant node (sensor_msgs/JointState "
            "in, forward commands out): start it yourself and run --nodes actuator,controller "
            f"(got --nodes {','.join(roles)}; docs/own-plant.md)")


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


def stale_shared_memory_hint(error: str) -> str:
    """For a discovery that did not complete: a hint when killed processes left Fast DDS
    files in ``/dev/shm`` (a stale port file has stopped one domain's nodes hearing each
    other; see docs/faults.md), else ""."""
    if not error.startswith("discovery incomplete"):
        return ""
    stale = stale_files()
    if not stale.paths:
        return ""
    return (f" ({len(stale.paths)} stale Fast DDS shared-memory files in /dev/shm, "
            f"{stale.size / 2**20:.0f} MiB, left by killed processes: `dosc-ros clean-shm` "
            "removes them)")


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
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from ..core.simulator import sample_count
    from ..ros.base import COUNTER_PERIOD
    from ..ros.executors import make_executor, spin_for
    from ..ros.processes import ROLES, NodeProcesses, write_params_file
    from ..ros.recorder import Recorder, plant_truth
    from ..ros.supervisor import ForeignSuiteError, SuiteError, Supervisor, foreign_suite_advice
    from .progress import SimTimeProgress
    from .simulate import report_line, serving_node, write_outputs

    def say(text, stream=sys.stderr):
        if not quiet:
            print(text() if callable(text) else text, file=stream)

    namespace = "/" + namespace.strip("/")
    # The run's identity: every loop and record message carries it, each node takes its own.
    # A host without the plant and without --run-id takes the one the plant's host
    # announces in its plant's status (the documented two-host commands give none).
    # An external plant (plant_interface: joint_state) announces none: this host makes one.
    adopt = run_id is None and "plant" not in roles and not composed \
        and params.get("plant_interface") != "joint_state"
    if not run_id and not adopt:
        import secrets
        run_id = secrets.token_hex(8)
    run_id = run_id or ""
    # The plant and the controller stream their records here; the recorder reads them
    # (no DDS message per sample to this process; see dosc_ros/ros/records.py). In the
    # output folder, whose disk was checked for them; the recorder spills its tables there.
    record_dir = tempfile.TemporaryDirectory(prefix=WORK_PREFIX, dir=out_dir)
    params_file = out_dir / "ros_params.yaml"      # written once the run id is known
    steps = sample_count(params["duration"], params["dt"])
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if scheduling is None:
        scheduling = default_scheduling(params["mode"])
    if isinstance(scheduling, str):
        scheduling = parse_scheduling(scheduling)
    env[SCHEDULING_ENV] = ",".join(scheduling) or "none"

    stop_request = _StopRequest()
    previous_handlers = {signum: signal.signal(signum, stop_request)
                         for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    executor = make_executor(context)
    recorder = None
    recording_from = time.time_ns()
    outcome = None
    start_failed = False
    writes = False      # set once the run goes on to write its files (not an early return)
    node_parameters = {}
    external = params.get("plant_interface") == "joint_state"
    # A JointState plant this package serves (a MuJoCo model): its node in the plant's
    # place; it publishes no suite status, and its exit 0 after the last sample is its end.
    serving = serving_node(params) if external and "plant" in roles else None
    # Every node here (or every node of ours, beside an external plant): their record files.
    local = composed or tuple(roles) == ROLES or external
    processes = NodeProcesses(params_file, namespace, out_dir / "logs", env=env,
                              # Across hosts the records go over DDS: a loop released
                              # ahead would outrun that recorder (release_ahead).
                              extra_ros_args=(("-p", f"record_dir:={record_dir.name}")
                                              if local else ("-p", "release_ahead:=false"))
                              # Managed: the supervisor configures and activates them.
                              + ("-p", "managed:=true") + tuple(remaps),
                              roles=("suite",) if composed else roles,
                              modules={"plant": serving} if serving else None)
    try:
        domain = env.get("ROS_DOMAIN_ID", "0")

        def refuse(found):
            say(f"dosc-ros run: error: another suite runs on ROS_DOMAIN_ID={domain} under "
                f"{namespace} ({found}): {foreign_suite_advice(namespace, domain)}")
            return EXIT_USAGE, None

        # Another suite on this domain and namespace would hear this one: refuse to start.
        # The look is taken from outside the namespace, so a run that is refused never
        # shows the running one a node of its own. With --nodes the other hosts' nodes of
        # this run (the same --run-id) are expected there: no look.
        others = preflight(context, executor, namespace, run_id) if local else []
        if others:
            return refuse(", ".join(others[:4]))
        if adopt:
            run_id, problem = announced_run_id(context, executor, namespace,
                                               discovery_timeout, stop_request.check)
            if problem:
                say(f"dosc-ros run: error: {problem}")
                return EXIT_FAILED, None
            say(f"run id {run_id}: announced by the plant node (on another host)")
        # The nodes stay up after the run (linger_after_run < 0): run stops them itself.
        write_params_file(params_file, {**params, "run_id": run_id, "linger_after_run": -1.0})
        recorder = Recorder(params["n"], steps, params["mode"], dt=params["dt"], run_id=run_id,
                            context=context, namespace=namespace,
                            node_name="run_recorder" if local
                            else "run_recorder_" + "_".join(roles),   # one per host
                            record_dir=record_dir.name if local else None,
                            spill=record_dir.name, external=external,
                            truth_of=None if external else plant_truth(params))
        executor.add_node(recorder)
        recording_from = time.time_ns()   # the bag's wall start if no start is sent here
        processes.start()
        started_at = time.monotonic()
        started = "plant, actuator, controller in one process" if composed \
            else ", ".join(processes.roles)
        say(f"started {started} (pids {processes.pids}) in {namespace}, "
            f"ROS_DOMAIN_ID={domain}, run id {run_id}")
        def ended():
            stop_request.check()
            return processes.ended()

        progress = None if quiet else SimTimeProgress(
            f"run {params['mode']}", params["duration"], params["dt"])
        # A host without the plant takes the plant's status as the start: it sends none.
        plant_here = "plant" in roles
        supervisor = Supervisor(recorder, executor, params, alive=ended, progress=progress,
                                plant_here=plant_here, on_interrupt=processes.to_default_class)
        supervisor.local_roles = ROLES if composed else tuple(roles)
        try:
            supervisor.wait_for_discovery(discovery_timeout, say=say if external else None)
        except ForeignSuiteError as exc:
            return refuse(exc.found)
        except SuiteError as exc:
            say(f"dosc-ros run: error: {exc}{stale_shared_memory_hint(str(exc))}")
            start_failed = True
        else:
            # Every node's parameters, whichever host runs it; refuse a suite whose nodes
            # disagree on a parameter that must agree (another host's other params file).
            # An external plant is no node of ours: it has no such parameters.
            node_parameters, disagree = suite_agreement(
                recorder, executor, params, namespace, ROLES if composed else roles, run_id,
                discovery_timeout, roles=("actuator", "controller") if external else ROLES)
            if disagree:
                say(f"dosc-ros run: error: {disagree}")
                return EXIT_USAGE, None
            if external:
                say(f"links to the plant matched; {supervisor.awaiting_first_state()}: "
                    "the plant starts the loop with its first state")
            elif plant_here:
                supervisor.start()
                say(f"loop started ({time.monotonic() - started_at:.1f} s after the nodes)")
            else:
                say(f"the plant node (on another host) started the loop: its status said "
                    f"{supervisor.joined_at} when this host joined")
            try:
                outcome = supervisor.run(send_start=plant_here and not external,
                                         start_timeout=max(10.0, discovery_timeout))
                if serving and outcome.state == "finished":
                    # It steps the last command and exits by itself: let it (bounded).
                    processes.wait_for("plant", PLANT_EXIT_SECONDS)
            finally:
                if progress is not None:
                    progress.close()
        writes = True
    except KeyboardInterrupt:
        writes = True
        say("dosc-ros run: interrupted; stopping the nodes")
        if recorder is not None and outcome is None:
            # A node re-publishes its status within COUNTER_PERIOD of a count change: take
            # what is already on the way, so summary.json has the counts up to the signal
            # (the nodes in the default class first: SCHED_FIFO nodes busy with a loop
            # would leave this process too little to take them).
            processes.to_default_class()
            spin_for(executor, 2 * COUNTER_PERIOD)
            outcome = Supervisor(recorder, executor, params)._outcome(
                "interrupted", "interrupted", 0.0)
    finally:
        codes = processes.stop()   # signals meanwhile are only noted by stop_request
        if not writes:             # an early return: nothing more to write
            for signum, handler in previous_handlers.items():
                signal.signal(signum, handler)
    # A signal from here on waits until the files are whole (then exit 130).
    writing = SignalGuard("dosc-ros run", quiet=quiet)
    try:
        with writing:
            if outcome is None:
                return (EXIT_FAILED if start_failed else EXIT_INTERRUPTED), None
            summary = _summary(outcome, params, example, namespace, env, codes, run_id)
            summary["node_parameters"] = node_parameters
            write_outputs(out_dir, outcome.result.trajectory, summary, figures=figures,
                          params=params)
            if bag:
                bag_path = _write_bag(out_dir, record_dir.name, outcome, recorder, params,
                                      namespace, run_id, wire=local and not external,
                                      recording_from=recording_from)
                say(f"wrote {bag_path} (rosbag2, MCAP)")
    finally:
        executor.shutdown(timeout_sec=1.0)
        if recorder is not None:
            recorder.close_records()
            recorder.close_tables()
            recorder.destroy_node()
        rclpy.try_shutdown(context=context)
        record_dir.cleanup()
        for signum, handler in previous_handlers.items():
            signal.signal(signum, handler)
    say(f"wrote {out_dir}/trajectory.csv, summary.json" + (" and figures" if figures else ""))
    foreign = _foreign_line(summary)
    if foreign:
        say(f"dosc-ros run: warning: {foreign}")
    for note in summary.get("quality_notes") or ():
        say(f"dosc-ros run: warning: {note}")
    if writing.requested():
        return EXIT_INTERRUPTED, summary
    if outcome.state == "finished":
        say(lambda: report_line(summary), sys.stdout)
        return EXIT_OK, summary
    if outcome.state == "diverged":
        say(lambda: report_line(summary))
        return EXIT_DIVERGED, summary
    if outcome.state == "interrupted":
        return EXIT_INTERRUPTED, summary
    say(f"dosc-ros run: error: {outcome.fault}")
    return (EXIT_USAGE if outcome.state == "refused" else EXIT_FAILED), summary


def suite_agreement(recorder, executor, params: dict, namespace: str, local_roles,
                    run_id: str, timeout: float, roles=None) -> tuple[dict, str | None]:
    """``(node_parameters, disagreement)``: each node's effective parameters (role ->
    values; those of this host's nodes as written to their params file, those of another
    host's read through its parameter services) and one line naming every parameter that
    must agree (:func:`~dosc_ros.core.config.agreeing_params`) on which a node differs
    from this host's, with both values, else None.

    A node's status carries the fingerprint of those parameters: only a node whose
    fingerprint differs is asked for its values (a status without one, of an older node,
    is taken as agreeing).
    """
    from ..core.config import agreeing_params, node_params, params_fingerprint
    from ..errors import CommandLineError
    from ..ros.parameters import to_python
    from ..ros.processes import ROLES
    from .record import node_parameter_values

    ours = {**params, "run_id": run_id}
    found, differences = {}, []
    for role in (ROLES if roles is None else roles):
        status = recorder.status[role] or {}
        mismatch = status.get("params_fingerprint") not in (None, params_fingerprint(ours,
                                                                                      role))
        if role in local_roles and not mismatch:
            found[role] = node_params(ours, role)
            continue
        try:
            values = node_parameter_values(recorder, executor, f"{namespace}/{role}",
                                           min(timeout, 10.0))
        except CommandLineError as exc:
            found[role] = None
            if mismatch:
                differences.append(f"the {role} node's parameters differ from this host's "
                                   f"(its fingerprint), and reading them failed: {exc}")
            continue
        theirs = {name: to_python(value) for name, value in values.items()
                  if name in params}
        found[role] = theirs
        if not mismatch:
            continue
        want, got = agreeing_params(ours, role), agreeing_params(theirs, role)
        named = [f"{name}: {_short(want.get(name))} here, {_short(got.get(name))} on the "
                 f"{role} node" for name in sorted(set(want) & set(got))
                 if want[name] != got[name]]       # (one it could not read is not named)
        differences.append(f"the {role} node's parameters differ from this host's ("
                           + ("; ".join(named) or "their fingerprints differ") + ")")
    if not differences:
        return found, None
    return found, ("the suite's nodes disagree on parameters that must agree across hosts: "
                   + "; ".join(differences) + "; give every host the same params file")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


#: Plant states whose run id a host without the plant may take: the plant waits for
#: its suite (a running plant's loop is another suite's, whose nodes are all matched).
ADOPTABLE_STATES = ("ready", "waiting")


def announced_run_id(context, executor, namespace: str, timeout: float,
                     check=lambda: None) -> tuple[str, str | None]:
    """``(run_id, problem)``: the run id in the status of a plant node on ``namespace``
    that waits for its suite, within ``timeout`` s; ``problem`` says why there is none
    (no such plant, or two of them)."""
    import json
    import secrets

    from rclpy.node import Node
    from std_msgs.msg import String

    from ..core.parameters import ConfigError, validate
    from ..ros.executors import spin_until
    from ..ros.qos import status_qos

    seen = {}

    def on_status(message):
        try:
            body = json.loads(message.data)
            if body.get("state") in ADOPTABLE_STATES and body.get("run_id"):
                validate({"run_id": body["run_id"]})
                seen[body["run_id"]] = body["state"]
        except (ValueError, AttributeError, ConfigError):
            pass       # not a status of a plant of a run: not this host's concern

    look = Node(f"dosc_run_id_look_{secrets.token_hex(4)}", namespace="/", context=context)
    look.create_subscription(String, f"{namespace.rstrip('/')}/plant/status", on_status,
                             status_qos())
    executor.add_node(look)
    try:
        def found():
            check()                     # a stop request ends the wait
            return bool(seen)
        spin_until(executor, found, timeout, check_every=0.1)
    finally:
        executor.remove_node(look)
        look.destroy_node()
    if len(seen) == 1:
        return next(iter(seen)), None
    if seen:
        return "", (f"two plant nodes wait under {namespace} (run ids {', '.join(sorted(seen))}"
                    "): give this host the run id of its suite (--run-id)")
    return "", (f"no plant node waiting for its suite under {namespace} within {timeout:g} s "
                "(none announced a run id): start the plant's host too, or give --run-id")


def preflight(context, executor, namespace: str, run_id: str) -> list[str]:
    """What of another suite a node outside ``namespace`` sees there within
    ``PREFLIGHT_SECONDS`` (nodes, publishers on the suite's topics); empty if nothing."""
    from rclpy.node import Node

    from ..ros.executors import spin_until
    from ..ros.supervisor import suite_on_graph

    look = Node(f"dosc_run_preflight_{run_id}", namespace="/", context=context)
    executor.add_node(look)
    try:
        spin_until(executor, lambda: bool(suite_on_graph(look, namespace)), PREFLIGHT_SECONDS,
                   check_every=0.1)
        return suite_on_graph(look, namespace)
    finally:
        executor.remove_node(look)
        look.destroy_node()


def _write_bag(out_dir, record_dir, outcome, recorder, params, namespace, run_id, wire,
               recording_from):
    """The run's bag: what was on the wire (the nodes' record files, every node here), else
    rebuilt from the record (across hosts, an external plant); see docs/ros.md, Bags. The
    wall start is when the start was sent, else (no start sent here) when the nodes were
    started."""
    from ..ros.bag import write_run_bag
    from ..ros.wire_bag import write_wire_bag

    wall_start = recorder.start_sent_ns or recording_from
    if wire:
        return write_wire_bag(out_dir, record_dir, outcome.result.trajectory, params,
                              wall_start_ns=wall_start,
                              statuses=recorder.status_received, namespace=namespace,
                              run_id=run_id)
    return write_run_bag(out_dir, outcome.result.trajectory, params,
                         statuses=outcome.recorder_status, namespace=namespace, run_id=run_id,
                         wall_start_ns=wall_start,
                         source="record: rebuilt from the run's record, one message per "
                                "topic and sample (the nodes' records are on their hosts)")


def _foreign_line(summary: dict) -> str | None:
    """One line on the messages and publishers of another run this run saw, else None."""
    counts = {role: (c or {}).get("foreign", 0) for role, c in summary["rejected"].items()}
    named = sorted({name for names in summary["foreign_publishers"].values()
                    for name in names or ()})
    parts = []
    if any(counts.values()):
        parts.append("refused messages of another run (" + ", ".join(
            f"{role} {n}" for role, n in counts.items() if n) + ")")
    seen = (summary.get("foreign_seen") or {}).get("total")
    if seen:
        parts.append(f"{seen} message(s) of another run on the loop topics, kept out of the "
                     "nodes' queues by the run-id filter")
    if named:
        parts.append(f"publishers not of this run: {'; '.join(named[:3])}"
                     + (f" and {len(named) - 3} more" if len(named) > 3 else ""))
    return "; ".join(parts) or None


def missed_quality(params: dict, missed, steps: int, first_missed=None) -> tuple:
    """``(quality, note)`` of a real-time run: ``clean`` while the samples that missed their
    torque are within ``missed_tolerance`` of the run's, else ``degraded`` and one line."""
    tolerance = params.get("missed_tolerance", 0.001)
    if not missed or missed <= tolerance * steps:
        return "clean", None
    return "degraded", (f"{missed} of {steps} samples missed their torque (integrated with "
                        f"the held one; the first at sample {first_missed}), more than "
                        f"missed_tolerance {tolerance:g} of the samples "
                        f"({int(tolerance * steps)}): a stall of the loop")


def _summary(outcome, params, example, namespace, env, codes, run_id=None) -> dict:
    from ..core.simulator import summarise

    plant = outcome.plant_status or {}
    fields = {
        "example": example,
        "mode": params["mode"],
        "namespace": namespace,
        "ros_domain_id": int(env.get("ROS_DOMAIN_ID", "0") or 0),
        "outcome": outcome.state,
        "fault": outcome.fault,
        "node_exit_codes": codes,
        # A node whose status never came (an early Ctrl-C) has no counts to report: an
        # empty mapping, and the node listed under rejected_unreported (never a null).
        "rejected": {role: dict((status or {}).get("counters") or {})
                     for role, status in outcome.recorder_status.items()},
        "rejected_unreported": [role for role, status in outcome.recorder_status.items()
                                if not (status or {}).get("counters")],
        "run_id": run_id,
        "foreign_publishers": {role: (status or {}).get("foreign_publishers") or []
                               for role, status in outcome.recorder_status.items()},
    }
    if params.get("plant_interface") == "joint_state":   # the plant is the user's own
        for key in ("rejected", "foreign_publishers"):
            fields[key].pop("plant", None)
        fields["rejected_unreported"] = [r for r in fields["rejected_unreported"]
                                         if r != "plant"]
    fields["rejected"]["recorder"] = outcome.recorder_counters
    # Another run's loop messages DDS kept out of the nodes' queues (ros/run_filter.py).
    fields["foreign_seen"] = outcome.result.extras.get("foreign_seen")
    # A lock-step run cut short: its last samples received from one node only (NaN columns).
    fields["partial_rows"] = outcome.result.extras.get("partial_rows")
    fields["foreign_publishers"]["recorder"] = outcome.recorder_foreign_publishers
    controller = (outcome.recorder_status or {}).get("controller") or {}
    fields["live_changes"] = controller.get("live_changes", [])
    if params["mode"] == "realtime":
        for key in ("latency_median_s", "latency_p99_s", "latency_samples", "late", "missed",
                    "slip_windows", "slip_windows_dropped",
                    "loop_start_monotonic"):
            fields[key] = plant.get(key)
        fields["quality"], note = missed_quality(params, plant.get("missed"),
                                                 outcome.result.steps, plant.get("first_missed"))
        fields["quality_notes"] = [note] if note else []
        fields["controller_gaps"] = outcome.result.extras.get("controller_gaps")
        actuator = (outcome.recorder_status or {}).get("actuator") or {}
        for key in ("released_ahead", "late_commands"):   # as of its last status
            fields[key] = actuator.get(key)
    else:
        fields["repeats"] = plant.get("repeats")
    if params.get("plant_interface") == "joint_state":
        fields["plant_interface"] = "joint_state"
        fields["truth"] = {"available": False, "reason": external_truth_reason(params)}
    return summarise(outcome.result, params, **fields)


#: Why an external plant's run has no disturbance truth (summary.json).
EXTERNAL_TRUTH_REASON = ("an external plant (plant_interface: joint_state) declares no "
                         "disturbance d(t): the D_hat are recorded, the truth is absent")


def external_truth_reason(params: dict) -> str:
    """Why a JointState plant's run has no truth: a served model's own reason (a MuJoCo
    model's), else :data:`EXTERNAL_TRUTH_REASON`."""
    from ..core.plant_registry import PlantReferenceError, nominal_plant
    from .simulate import serving_node
    if serving_node(params):
        try:
            return nominal_plant(params["plant"]).truth_reason
        except PlantReferenceError:
            pass
    return EXTERNAL_TRUTH_REASON
