"""One run of the suite, step by step: what `dosc-ros run` does between claiming its
output folder and saying what it wrote (:func:`dosc_ros.commands.run.run_suite` calls the
steps of :class:`SuiteRun` in order).

Each resource a step takes (the signal handlers that note a stop, the records' staging
folder, the rclpy context, the executor, the recorder, the node processes, the progress
bar, the guard that defers signals while the files are written) is entered once on the
run's ``contextlib.ExitStack``, which closes them in the reverse order however the run
ends. Two of them a step also ends where the next step needs them ended: the progress bar
once the loop is over (the lines after it start a line of their own) and the nodes before
the files are written (their records are whole only then); the stack's end is then a no-op.

A step that ends the run before it has anything to write (another suite on the graph, no
run id to take, nodes that disagree, a discovery that failed) says why and raises
:class:`EndRun` with the exit status.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

from ..errors import EXIT_DIVERGED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from ..ros.processes import ROLES, NodeProcesses, write_params_file
from ..ros.scheduling import SCHEDULING_ENV, default_scheduling, parse_scheduling
from .agreement import suite_agreement
from .outputs import WORK_PREFIX, SignalGuard
from .preflight import announced_run_id, preflight, stale_shared_memory_hint
from .suite_lock import SuiteLockUnavailable, suite_lock
from .run_summary import foreign_line, run_summary
from .session import StopRequest, executor_of, node_on, ros_context, signals_noted

#: Seconds a plant node that ends by itself (mujoco_plant_node) is given to exit after the
#: run's last sample, before it is stopped.
PLANT_EXIT_SECONDS = 20.0


class EndRun(Exception):
    """The run ends before it has anything to write, with exit ``status`` (said already)."""

    def __init__(self, status: int):
        super().__init__(status)
        self.status = status


class SuiteRun:
    """The state of one run of the suite and its steps (see the module's docstring).

    The arguments are :func:`~dosc_ros.commands.run.run_suite`'s, ``stack`` the
    ``contextlib.ExitStack`` the steps enter their resources on.
    """

    def __init__(self, stack, params: dict, out_dir, namespace: str = "/dosc",
                 discovery_timeout: float = 30.0, figures: bool = True, example=None,
                 quiet: bool = False, scheduling=None, composed: bool = False,
                 bag: bool = False, roles=ROLES, run_id=None, remaps=()):
        from ..core.simulator import sample_count
        from .simulate import serving_node

        self.stack, self.params, self.out_dir = stack, params, out_dir
        self.namespace = "/" + namespace.strip("/")
        self.discovery_timeout, self.figures, self.example = discovery_timeout, figures, example
        self.quiet, self.composed, self.bag = quiet, composed, bag
        self.roles, self.remaps = tuple(roles), tuple(remaps)
        # The run's identity: every loop and record message carries it, each node takes its
        # own. A host without the plant and without --run-id takes the one the plant's host
        # announces in its plant's status (the documented two-host commands give none).
        # An external plant (plant_interface: joint_state) announces none: this host makes one.
        self.external = params.get("plant_interface") == "joint_state"
        self.adopt = run_id is None and "plant" not in self.roles and not composed \
            and not self.external
        if not run_id and not self.adopt:
            import secrets
            run_id = secrets.token_hex(8)
        self.run_id = run_id or ""
        self.params_file = out_dir / "ros_params.yaml"      # written once the run id is known
        self.steps = sample_count(params["duration"], params["dt"])
        self.env = dict(os.environ)
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        if scheduling is None:
            scheduling = default_scheduling(params["mode"])
        if isinstance(scheduling, str):
            scheduling = parse_scheduling(scheduling)
        self.env[SCHEDULING_ENV] = ",".join(scheduling) or "none"
        self.domain = self.env.get("ROS_DOMAIN_ID", "0")
        # A JointState plant this package serves (a MuJoCo model): its node in the plant's
        # place; it publishes no suite status, and its exit 0 after the last sample is its end.
        self.serving = serving_node(params) if self.external and "plant" in self.roles else None
        # Every node here (or every node of ours, beside an external plant): their record
        # files; the roles this host runs.
        self.local = composed or self.roles == ROLES or self.external
        self.here = ROLES if composed else self.roles
        self.plant_here = "plant" in self.roles   # else the plant's status is the start
        self.stop_request = StopRequest()
        self.record_dir = self.context = self.executor = self.recorder = None
        self.processes = self.progress = self.supervisor = self.outcome = self.writing = None
        self.recording_from = self.started_at = None
        self.node_parameters, self.codes = {}, {}

    def say(self, text, stream=None) -> None:
        if not self.quiet:
            print(text() if callable(text) else text, file=stream or sys.stderr)

    def _refuse(self, found: str):
        from ..ros.supervisor import foreign_suite_advice
        self.say(f"dosc-ros run: error: another suite runs on ROS_DOMAIN_ID={self.domain} "
                 f"under {self.namespace} ({found}): "
                 f"{foreign_suite_advice(self.namespace, self.domain)}")
        raise EndRun(EXIT_USAGE)

    # --- the steps, in order ------------------------------------------------------------

    def note_signals(self) -> None:
        """SIGINT, SIGTERM and SIGHUP noted from here on, raised between spins
        (:class:`~.session.StopRequest`)."""
        self.stack.enter_context(signals_noted(self.stop_request))

    def stage_records(self) -> None:
        """The folder the plant and the controller stream their records to and the recorder
        spills its tables into: in --out, whose disk was checked for them (no DDS message
        per sample to this process; dosc_ros/ros/records.py)."""
        self.record_dir = self.stack.enter_context(
            tempfile.TemporaryDirectory(prefix=WORK_PREFIX, dir=self.out_dir))

    def open_ros(self) -> None:
        """A private rclpy context and its executor."""
        self.context = self.stack.enter_context(ros_context())
        self.executor = self.stack.enter_context(executor_of(self.context))

    def refuse_another_suite(self) -> None:
        """Another suite on this domain and namespace would hear this one: refuse to start.
        On this host the suite's lock says it at once (:mod:`.suite_lock`); another host's
        suite is looked for on the ROS graph. The look is taken from outside the namespace,
        so a run that is refused never shows the running one a node of its own. With
        --nodes the other hosts' nodes of this run (the same --run-id) are expected there:
        no lock and no look."""
        if not self.local:
            return
        try:
            holder = self.stack.enter_context(suite_lock(
                self.domain, self.namespace, f"dosc-ros run, run id {self.run_id}, "
                f"--out {self.out_dir}"))
        except SuiteLockUnavailable as exc:
            holder = None
            self.say(f"dosc-ros run: warning: no host lock for this suite ({exc}): only the "
                     "ROS graph is looked at for another suite")
        if holder:
            self._refuse(f"on this host: {holder}")
        others = preflight(self.context, self.executor, self.namespace, self.run_id)
        if others:
            self._refuse(", ".join(others[:4]))

    def take_run_id(self) -> None:
        """On a host without the plant and without --run-id: the one its plant announces."""
        if not self.adopt:
            return
        self.run_id, problem = announced_run_id(self.context, self.executor, self.namespace,
                                                self.discovery_timeout,
                                                self.stop_request.check)
        if problem:
            self.say(f"dosc-ros run: error: {problem}")
            raise EndRun(EXIT_FAILED)
        self.say(f"run id {self.run_id}: announced by the plant node (on another host)")

    def write_params_file(self) -> None:
        """<out>/ros_params.yaml, the nodes' parameters. They stay up after the run
        (linger_after_run < 0): the run stops them itself."""
        write_params_file(self.params_file,
                          {**self.params, "run_id": self.run_id, "linger_after_run": -1.0})

    def open_recorder(self) -> None:
        """The recorder on the executor (one per host: its name says the roles)."""
        from ..ros.recorder import Recorder, plant_truth

        recorder = Recorder(self.params["n"], self.steps, self.params["mode"],
                            dt=self.params["dt"], run_id=self.run_id, context=self.context,
                            namespace=self.namespace,
                            node_name="run_recorder" if self.local
                            else "run_recorder_" + "_".join(self.roles),
                            record_dir=self.record_dir if self.local else None,
                            spill=self.record_dir, external=self.external,
                            truth_of=None if self.external else plant_truth(self.params))
        self.recorder = self.stack.enter_context(node_on(
            self.executor, recorder, close=(recorder.close_records, recorder.close_tables)))
        self.recording_from = time.time_ns()   # the bag's wall start if no start is sent here

    def start_nodes(self) -> None:
        """The node processes of this host (one with --composed), each in its own process
        group with its log in <out>/logs."""
        # Across hosts the records go over DDS: a loop released ahead would outrun that
        # recorder (release_ahead).
        records = (("-p", f"record_dir:={self.record_dir}") if self.local
                   else ("-p", "release_ahead:=false"))
        self.processes = NodeProcesses(self.params_file, self.namespace, self.out_dir / "logs",
                                       env=self.env,
                                       # Managed: the supervisor configures and activates them.
                                       extra_ros_args=records + ("-p", "managed:=true")
                                       + self.remaps,
                                       roles=("suite",) if self.composed else self.roles,
                                       modules={"plant": self.serving} if self.serving
                                       else None)
        self.stack.enter_context(self.processes)      # started; stopped on every way out
        self.started_at = time.monotonic()
        started = "plant, actuator, controller in one process" if self.composed \
            else ", ".join(self.processes.roles)
        self.say(f"started {started} (pids {self.processes.pids}) in {self.namespace}, "
                 f"ROS_DOMAIN_ID={self.domain}, run id {self.run_id}")

    def _alive(self):
        self.stop_request.check()
        return self.processes.ended()

    def wait_for_discovery(self) -> None:
        """The supervisor (and the terminal's progress bar) until the nodes have matched
        each other's topics."""
        from ..ros.supervisor import ForeignSuiteError, SuiteError, Supervisor
        from .progress import SimTimeProgress

        if not self.quiet:
            self.progress = SimTimeProgress(f"run {self.params['mode']}",
                                            self.params["duration"], self.params["dt"])
            self.stack.callback(self.progress.close)
        self.supervisor = Supervisor(self.recorder, self.executor, self.params,
                                     alive=self._alive, progress=self.progress,
                                     plant_here=self.plant_here,
                                     on_interrupt=self.processes.to_default_class)
        self.supervisor.local_roles = self.here
        try:
            self.supervisor.wait_for_discovery(self.discovery_timeout,
                                               say=self.say if self.external else None)
        except ForeignSuiteError as exc:
            self._refuse(exc.found)
        except SuiteError as exc:
            self.say(f"dosc-ros run: error: {exc}{stale_shared_memory_hint(str(exc))}")
            raise EndRun(EXIT_FAILED) from None

    def check_agreement(self) -> None:
        """Every node's parameters, whichever host runs it; a suite whose nodes disagree on a
        parameter that must agree (another host's other params file) is refused. An external
        plant is no node of ours: it has no such parameters."""
        self.node_parameters, disagree = suite_agreement(
            self.recorder, self.executor, self.params, self.namespace, self.here, self.run_id,
            self.discovery_timeout,
            roles=("actuator", "controller") if self.external else ROLES)
        if disagree:
            self.say(f"dosc-ros run: error: {disagree}")
            raise EndRun(EXIT_USAGE)

    def start_loop(self) -> None:
        """The start sent to the plant here; else the line on who starts the loop."""
        if self.external:
            self.say(f"links to the plant matched; {self.supervisor.awaiting_first_state()}: "
                     "the plant starts the loop with its first state")
        elif self.plant_here:
            self.supervisor.start()
            self.say(f"loop started ({time.monotonic() - self.started_at:.1f} s after the "
                     "nodes)")
        else:
            self.say(f"the plant node (on another host) started the loop: its status said "
                     f"{self.supervisor.joined_at} when this host joined")

    def supervise(self) -> None:
        """The loop watched to its end (the outcome); a serving plant node that ends by
        itself is let exit (bounded)."""
        try:
            self.outcome = self.supervisor.run(send_start=self.plant_here and not self.external,
                                               start_timeout=max(10.0, self.discovery_timeout))
            if self.serving and self.outcome.state == "finished":
                self.processes.wait_for("plant", PLANT_EXIT_SECONDS)
        finally:
            if self.progress is not None:
                self.progress.close()

    def take_interrupt(self) -> None:
        """After Ctrl-C / SIGTERM / SIGHUP at any step: the outcome so far, with the counts
        the nodes' statuses already have on the way."""
        from ..ros.base import COUNTER_PERIOD
        from ..ros.executors import spin_for
        from ..ros.supervisor import Supervisor

        self.say("dosc-ros run: interrupted; stopping the nodes")
        if self.recorder is None or self.outcome is not None:
            return
        # A node re-publishes its status within COUNTER_PERIOD of a count change: take what
        # is already on the way, so summary.json has the counts up to the signal (the nodes
        # in the default class first: SCHED_FIFO nodes busy with a loop would leave this
        # process too little to take them).
        if self.processes is not None:
            self.processes.to_default_class()
        spin_for(self.executor, 2 * COUNTER_PERIOD)
        self.outcome = Supervisor(self.recorder, self.executor, self.params)._outcome(
            "interrupted", "interrupted", 0.0)

    def stop_nodes(self) -> None:
        """Every node of this host ended (signals meanwhile are only noted); their codes."""
        self.codes = self.processes.stop() if self.processes is not None else {}

    def write_files(self) -> dict | None:
        """trajectory.csv, summary.json, the figures and the bag; a signal meanwhile waits
        until they are whole. The summary, or None without an outcome (interrupted before
        the recorder)."""
        from .simulate import write_outputs

        if self.outcome is None:
            return None
        self.writing = self.stack.enter_context(SignalGuard("dosc-ros run", quiet=self.quiet))
        summary = run_summary(self.outcome, self.params, self.example, self.namespace,
                              self.env, self.codes, self.run_id)
        summary["node_parameters"] = self.node_parameters
        write_outputs(self.out_dir, self.outcome.result.trajectory, summary,
                      figures=self.figures, params=self.params)
        if self.bag:
            self.say(f"wrote {self._write_bag()} (rosbag2, MCAP)")
        return summary

    def report(self, summary: dict | None) -> tuple[int, dict | None]:
        """The lines on what was written and how the run ended; ``(exit status, summary)``."""
        from .simulate import report_line

        if summary is None:
            return EXIT_INTERRUPTED, None
        self.say(f"wrote {self.out_dir}/trajectory.csv, summary.json"
                 + (" and figures" if self.figures else ""))
        foreign = foreign_line(summary)
        if foreign:
            self.say(f"dosc-ros run: warning: {foreign}")
        for note in summary.get("quality_notes") or ():
            self.say(f"dosc-ros run: warning: {note}")
        state = self.outcome.state
        if self.writing.requested():
            return EXIT_INTERRUPTED, summary
        if state == "finished":
            self.say(lambda: report_line(summary), sys.stdout)
            return EXIT_OK, summary
        if state == "diverged":
            self.say(lambda: report_line(summary))
            return EXIT_DIVERGED, summary
        if state == "interrupted":
            return EXIT_INTERRUPTED, summary
        self.say(f"dosc-ros run: error: {self.outcome.fault}")
        return (EXIT_USAGE if state == "refused" else EXIT_FAILED), summary

    def _write_bag(self):
        """The run's bag: what was on the wire (the nodes' record files, every node here),
        else rebuilt from the record (across hosts, an external plant); see docs/ros.md,
        Bags. The wall start is when the start was sent, else (no start sent here) when the
        nodes were started."""
        from ..ros.bag import write_run_bag
        from ..ros.wire_bag import write_wire_bag

        trajectory = self.outcome.result.trajectory
        wall_start = self.recorder.start_sent_ns or self.recording_from
        if self.local and not self.external:
            return write_wire_bag(self.out_dir, self.record_dir, trajectory, self.params,
                                  wall_start_ns=wall_start,
                                  statuses=self.recorder.status_received,
                                  namespace=self.namespace, run_id=self.run_id)
        return write_run_bag(self.out_dir, trajectory, self.params,
                             statuses=self.outcome.recorder_status, namespace=self.namespace,
                             run_id=self.run_id, wall_start_ns=wall_start,
                             source="record: rebuilt from the run's record, one message per "
                                    "topic and sample (the nodes' records are on their hosts)")
