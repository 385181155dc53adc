"""Running a suite from a recorder's point of view: discovery, start, watch, diagnose.

The same logic serves the entry script (three child processes) and the
in-process tests and benchmark (three nodes on one executor): wait (bounded)
until every link of the loop is matched, send ``plant/start``, spin while
the recorder takes the topics, stop on the plant's final status or on a
fault, name a silent node from the newest sample each topic reached, and
hand back a :class:`dosc_ros.core.simulator.RunResult` of what was recorded.

An external plant (``external``: ``plant_interface: joint_state``) sends no status and
takes no start: the run waits until the controller's and the actuator's links to it are
matched (the controller says what it still waits for: ``waiting for
sensor_msgs/JointState on /dosc/joint_states (joint 'arm')``), then for its first state;
it ends when the controller has answered the last sample, or when the controller or the
actuator refuses the plant (``refused``: lock-step with a plant that does not step on
command). A plant node this host started for it (``mujoco_plant_node``) ends by itself
after the run (exit 0, not a death) or on a divergence (exit :data:`PLANT_DIVERGED_EXIT`:
the run is diverged, its rows those the plant was given).
"""

from __future__ import annotations

import time

from .base import COUNTER_PERIOD
from .executors import spin_for, spin_until
from .lifecycle import Aborted, LifecycleError, LifecycleTimeout, bring_up
from .messages import TOPICS
from .run_outcome import Outcome, run_outcome

__all__ = ["Outcome", "SuiteError", "ForeignSuiteError", "Supervisor", "foreign_suite_advice",
           "suite_on_graph"]


#: Seconds after which a start the plant has not acted on is sent again (it ignores repeats).
START_RESEND = 1.0
#: Seconds the run waits, once the plant has finished, for the controller and the actuator
#: to say ``finished`` too (they finish within a release-ahead window of it).
FINISH_WAIT = 2.0
#: The plant's states once its loop has started.
#: The exit status of a plant node of ours that stopped on a divergence (mujoco_plant_node).
PLANT_DIVERGED_EXIT = 3

STARTED_STATES = ("running", "finished", "diverged", "stalled")
#: Seconds a failed bring-up looks for signs of another suite before it blames the node.
FOREIGN_LOOK = 1.0


class SuiteError(RuntimeError):
    """The suite could not start or stopped on a fault (the text names the node)."""


class ForeignSuiteError(SuiteError):
    """Another suite runs on the same ROS domain and namespace; ``found`` says how it shows."""

    def __init__(self, namespace: str, found: str):
        super().__init__(f"another suite runs on this ROS domain under {namespace}: {found}")
        self.found = found


def foreign_suite_advice(namespace: str, domain_id: str) -> str:
    """What to change when another suite shares the domain and namespace."""
    return (f"set another ROS_DOMAIN_ID (now {domain_id}) or another --namespace "
            f"(now {namespace})")


#: The names of a suite's nodes (`run`'s recorder is ``run_recorder``, in-process ``recorder``).
SUITE_NODE_NAMES = ("plant", "actuator", "controller", "run_recorder", "recorder")


def suite_on_graph(node, namespace: str) -> list[str]:
    """Nodes and publishers of a suite already on ``namespace``, as ``node`` sees the graph.

    Run before this run's own nodes exist: a node of a suite's name in the namespace or
    any publisher on the suite's topics (other than ``node``'s) belongs to someone else.
    """
    ns = "/" + namespace.strip("/")
    found = sorted(f"{ns.rstrip('/')}/{name}" for name, node_ns in
                   node.get_node_names_and_namespaces()
                   if node_ns == ns and name in SUITE_NODE_NAMES)
    found = [f"node {name}" for name in found]
    for topic in TOPICS.values():
        name = f"{ns.rstrip('/')}/{topic}"
        others = [info for info in node.get_publishers_info_by_topic(name)
                  if (info.node_name, info.node_namespace) != (node.get_name(), ns)]
        if others:
            found.append(f"a publisher on {name}")
    return found


class _Progress:
    """The newest sample of a run's record, when it last moved, and the progress report."""

    def __init__(self, report, steps: int):
        self.report, self.steps = report, steps
        self.seen, self.at = -1, time.monotonic()

    def note(self, k: int) -> bool:
        """Take the newest sample ``k``; True if it moved (and report it)."""
        if k == self.seen:
            return False
        self.seen, self.at = k, time.monotonic()
        if self.report is not None:
            self.report(k + 1, self.steps)
        return True

    def quiet_for(self) -> float:
        """Seconds since the sample last moved (or since the watch began)."""
        return time.monotonic() - self.at


class Supervisor:
    """Watch one run through ``recorder`` spun on ``executor``.

    Parameters
    ----------
    recorder : Recorder
    executor : rclpy executor
        Has the recorder (and, in-process, the three nodes) added.
    params : dict
        The suite's validated parameters.
    alive : callable, optional
        ``alive() -> (name, message) | None``: a child process that ended (entry script).
    progress : callable, optional
        ``progress(k, steps)``: samples recorded so far (a terminal's progress bar).
    plant_here : bool
        Whether the plant runs on this host (default). A host without it (``run --nodes
        controller``) never starts the loop: the plant's host does, and this one takes
        the plant's status of its own run, once it says running or later, as the start
        (the loop was matched, since the plant started) and its final one as the end, so
        a short loop that ended before this host saw every link matched is still recorded.
    on_interrupt : callable, optional
        Called at a stop request, before the nodes' last statuses are taken (the entry
        script puts its ``SCHED_FIFO`` nodes back in the default class, so that this
        process gets its share of the cores meanwhile).
    """

    def __init__(self, recorder, executor, params: dict, alive=None, progress=None,
                 plant_here: bool = True, on_interrupt=None):
        self.external = params.get("plant_interface") == "joint_state"
        self.recorder = recorder
        self.plant_here = plant_here
        self.joined_at = None   # a host without the plant: the plant's state when it joined
        self.on_interrupt = on_interrupt or (lambda: None)
        self.progress = progress   # progress(k, steps) every check of the run loop
        self.executor = executor
        self.params = params
        self.alive = alive or (lambda: None)
        self.silence = params["silence_timeout"]
        self.local_roles = ()   # the nodes whose processes this host started (run sets it)
        self._plant_diverged = False   # a plant node of ours exited on a divergence

    def _resolve(self, relative: str) -> str:
        return f"{self.recorder.get_namespace().rstrip('/')}/{relative}"

    def missing_links(self) -> list[str]:
        """What the graph still lacks, in words (empty when the loop is ready)."""
        rec = self.recorder
        if self.external:
            return self._missing_external()
        need = [
            (TOPICS["state"], "subscribers", 2 if self.params["mode"] == "realtime" else 1,
             "controller" if self.params["mode"] != "realtime" else "controller and actuator"),
            (TOPICS["command"], "publishers", 1, "controller"),
            (TOPICS["command"], "subscribers", 1, "actuator"),
            (TOPICS["torque"], "publishers", 1, "actuator"),
            (TOPICS["torque"], "subscribers", 1, "plant"),
        ]
        missing = []
        for topic, kind, count, node in need:
            name = self._resolve(topic)
            have = (rec.count_subscribers(name) if kind == "subscribers"
                    else rec.count_publishers(name))
            if have < count:
                missing.append(f"{name} has {have} {kind} (waiting for the {node} node)")
        for key, node in (("applied", "plant"), ("internals", "controller")):
            if key in rec.subs and rec.subs[key].get_publisher_count() < 1:
                missing.append(f"recorder not yet matched to the {node} node's "
                               f"{rec.subs[key].topic_name}")
        if rec.start_pub.get_subscription_count() < 1:
            missing.append(f"{rec.start_pub.topic_name} has no subscriber (plant node)")
        for role in ("plant", "actuator", "controller"):
            status = rec.status[role]
            if status is None:
                missing.append(f"no status from the {role} node yet")
            elif status.get("unmatched"):
                # Its own side: the graph can list a peer before data flows to it.
                missing.append(f"the {role} node reports " + ", ".join(status["unmatched"]))
        return missing

    def _missing_external(self) -> list[str]:
        """An external plant: the controller's and the actuator's own links (they follow
        the remapping), and the command link between them."""
        rec = self.recorder
        missing = []
        for kind, node in (("publishers", "controller"), ("subscribers", "actuator")):
            name = self._resolve(TOPICS["command"])
            have = (rec.count_subscribers(name) if kind == "subscribers"
                    else rec.count_publishers(name))
            if have < 1:
                missing.append(f"{name} has {have} {kind} (waiting for the {node} node)")
        for role in ("controller", "actuator"):
            status = rec.status[role]
            if status is None:
                missing.append(f"no status from the {role} node yet")
            elif status.get("unmatched"):
                missing.append(f"the {role} node reports " + ", ".join(status["unmatched"]))
        return missing

    def awaiting_first_state(self) -> str:
        """An external plant: what the run waits for before its first state, in words."""
        controller = self.recorder.status["controller"] or {}
        return controller.get("awaiting") or "waiting for the plant's first state"

    def refusal(self) -> str | None:
        """The diagnosis of a node that refused the plant (status ``refused``), else None."""
        for role in ("controller", "actuator"):
            status = self.recorder.status[role] or {}
            if status.get("state") == "refused":
                return f"{role} node: {status.get('diagnosis')}"
        return None

    def deactivated(self) -> str | None:
        """A node of this run deactivated before its run ended (``ros2 lifecycle set ...
        deactivate``: status ``stopped``, lifecycle inactive), in words, else None. (A node
        whose process is ending, finalized, is left to the process and graph checks.)"""
        for role in ("plant", "actuator", "controller"):
            status = self.recorder.status[role] or {}
            if status.get("state") == "stopped" and status.get("lifecycle") == "inactive":
                return (f"the {role} node was deactivated (lifecycle state "
                        f"{status.get('lifecycle')}) at sample {status.get('k')}")
        return None

    def foreign_suite(self) -> str | None:
        """Signs of another suite on this domain and namespace, in words, else None.

        Statuses or records of another run id (the recorder notes them), or two nodes of
        one name in the namespace (two suites started at once both pass the graph check
        made before the nodes start).
        """
        rec = self.recorder
        found = []
        if rec.foreign_runs:
            found.append("messages of another run (" + ", ".join(sorted(rec.foreign_runs)[:3])
                         + ")")
        ns = rec.get_namespace()
        names = [name for name, node_ns in rec.get_node_names_and_namespaces() if node_ns == ns]
        twice = sorted({name for name in names if names.count(name) > 1})
        if twice:
            found.append("two nodes named " + ", ".join(f"{ns.rstrip('/')}/{name}"
                                                        for name in twice))
        return "; ".join(found) or None

    def plant_state(self) -> str | None:
        """The state of the plant's newest status of this run (None before one)."""
        return (self.recorder.status["plant"] or {}).get("state")

    def wait_for_discovery(self, timeout: float, say=None) -> None:
        """Spin until the loop is matched; raise :class:`SuiteError` naming what is missing,
        :class:`ForeignSuiteError` if another suite shares the domain and namespace.

        Without the plant here: until the plant's status says it started (or ended).
        ``say``: told once, after a second, what is still missing (an external plant).
        First this host's nodes (:attr:`local_roles`) are taken to active through their
        lifecycle services (:meth:`bring_up`), within the same ``timeout``.
        """
        foreign = [None]
        began = time.monotonic()
        self.bring_up(timeout)
        told = [say is None]

        def ready():
            if not told[0] and time.monotonic() - began > 1.0 and all(
                    self.recorder.status[role] for role in ("controller", "actuator")):
                missing = self.missing_links()   # (the nodes are up: what the plant lacks)
                if missing:
                    told[0] = True
                    say("; ".join(missing))
            foreign[0] = self.foreign_suite()
            if foreign[0] is not None:
                return True
            if self.alive() is not None:
                return False
            if self.external:
                return not self.missing_links() or self._external_run_over()
            if not self.plant_here:
                return self.plant_state() in STARTED_STATES
            return not self.missing_links()
        spin_until(self.executor, ready, max(0.5, timeout - (time.monotonic() - began)),
                   check_every=0.05)
        if foreign[0] is not None:
            raise ForeignSuiteError(self.recorder.get_namespace(), foreign[0])
        dead = self.alive()
        if dead is not None:
            raise SuiteError(f"{dead[0]} node exited during start-up: {dead[1]}")
        if not self.plant_here and not self.external:
            self.joined_at = self.plant_state()
            if self.joined_at not in STARTED_STATES:
                # The plant's host starts the loop once every node's links are matched.
                raise SuiteError(
                    f"the plant node (on another host) did not start the loop within "
                    f"{timeout:g} s (its status: {self.joined_at or 'none received'}); "
                    "still missing here: " + ("; ".join(self.missing_links()) or "nothing"))
            return
        missing = [] if self.external and self._external_run_over() else self.missing_links()
        if missing:
            self._raise_if_starting(timeout)
            raise SuiteError(f"discovery incomplete after {timeout:g} s: " + "; ".join(missing))

    def _external_run_over(self) -> bool:
        """An external plant: the controller answered the last sample already. A short run
        can be over before a loaded host looks at the graph; its rows are in the record
        files, and a plant node of ours has exited after it (its links with it)."""
        return (self.recorder.status["controller"] or {}).get("state") == "finished"

    def _raise_if_starting(self, timeout: float) -> None:
        """Raise :class:`SuiteError` if nodes of this host are still starting up."""
        starting = self.still_starting()
        if starting:
            raise SuiteError(
                f"start-up incomplete after {timeout:g} s: not on the ROS graph yet: the "
                f"{', '.join(starting)} node process(es), still starting up (a large "
                "configuration, such as many rbf.centres, takes long to read and build); "
                "raise --discovery-timeout")

    def bring_up(self, timeout: float) -> None:
        """Configure, then activate, this host's nodes (:attr:`local_roles`, an external
        plant apart) through their lifecycle services (:func:`dosc_ros.ros.lifecycle.
        bring_up`); raise :class:`SuiteError` naming the node and the reason."""
        roles = [role for role in self.local_roles if not (self.external and role == "plant")]
        if not roles:
            return
        ns = self.recorder.get_namespace().rstrip("/")

        def reason_of(name: str):
            return (self.recorder.status.get(name.rsplit("/", 1)[-1]) or {}).get(
                "lifecycle_error")

        try:
            bring_up(self.recorder, self.executor, [f"{ns}/{role}" for role in roles],
                     timeout, reason_of=reason_of, abort=self.alive)
        except Aborted as exc:
            dead = exc.why
            raise SuiteError(f"{dead[0]} node exited during start-up: {dead[1]}") from None
        except LifecycleError as exc:
            # Two suites started at once share the node names, so the services too: a
            # refusal may be the other suite's node, already configured by its own run.
            foreign = [None]

            def another_suite():
                foreign[0] = self.foreign_suite()
                return foreign[0] is not None

            spin_until(self.executor, another_suite, FOREIGN_LOOK, check_every=0.05)
            if foreign[0] is not None:
                raise ForeignSuiteError(self.recorder.get_namespace(), foreign[0]) from None
            if isinstance(exc, LifecycleTimeout):
                self._raise_if_starting(timeout)
                raise SuiteError(f"start-up incomplete after {timeout:g} s: {exc}") from None
            raise SuiteError(f"start-up failed: {exc}") from None

    def still_starting(self) -> list[str]:
        """The nodes of this host (:attr:`local_roles`) whose process runs but which are not
        on the ROS graph yet and sent no status: still reading their parameters or being
        built. Nodes on the graph whose data does not come are a discovery or transport
        fault (e.g. stale shared-memory files), not this."""
        ns = self.recorder.get_namespace()
        on_graph = {name for name, node_ns in self.recorder.get_node_names_and_namespaces()
                    if node_ns == ns}
        return [role for role in self.local_roles
                if self.recorder.status[role] is None and role not in on_graph]

    def start(self) -> None:
        self.recorder.note_own_publishers()
        self.recorder.start_foreign_watch()
        self.recorder.send_start()

    def silent_node(self, plant_alive: bool = True) -> str:
        """Which node holds up the loop, from the newest sample each topic reached.

        The plant writes its record of sample k (``last_k["truth"]``, the row the truth
        is computed for) once it has integrated sample k; its state k + 1 is out then,
        and it waits for torque k + 1. With internals no newer than that record the
        controller has not answered state k + 1: the controller. Otherwise (it has, and
        torque k + 1 has not come) the actuator if the plant itself reported the
        stall (it is alive and waits for a torque), else the plant.
        """
        last = self.recorder.last_k
        if last["internals"] <= last["truth"]:
            return "controller"
        return "actuator" if plant_alive else "plant"

    def _others_finished(self) -> bool:
        """Whether the controller and the actuator both say ``finished`` (a host without
        them: not known, taken as yes)."""
        statuses = [self.recorder.status[role] for role in ("controller", "actuator")]
        return all((status or {}).get("state") == "finished" for status in statuses) \
            or not self.plant_here

    def silent_external(self) -> str:
        """An external plant: which side holds up the loop, from the newest sample of the
        state the controller took, its internals and the torques the actuator sent."""
        rec = self.recorder
        if rec.last_k["internals"] < rec.newest_state:
            return "controller node silent"
        if rec.last_k["truth"] < rec.last_k["internals"]:
            return "actuator node silent"
        return (f"plant silent: no sensor_msgs/JointState for sample {rec.newest_state + 1} "
                f"on {(rec.status['controller'] or {}).get('state_topic', 'joint_states')}")

    def run_external(self, start_timeout: float = 10.0) -> Outcome:
        """An external plant: spin until the controller has answered the last sample, a
        node refuses the plant, or the loop falls silent; no start, no plant status."""
        rec = self.recorder
        progress = _Progress(self.progress, rec.steps)

        def check():
            refused = self.refusal()
            if refused is not None:
                return "refused", refused
            stopped = self.deactivated()
            if stopped is not None:
                return "stopped", stopped
            controller = rec.status["controller"] or {}
            if controller.get("state") in ("finished", "diverged"):
                return controller["state"], None
            dead = self.alive()
            if dead is not None and dead[0] == "plant" and \
                    dead[1].startswith(f"exit status {PLANT_DIVERGED_EXIT}"):
                # A plant node of ours (mujoco_plant_node) that stopped on a divergence.
                rec.poll()
                self._plant_diverged = True
                return "diverged", f"the plant node stopped on a divergence: {dead[1]}"
            if dead is not None:
                rec.poll()
                return self._died(dead, rec.newest_state)
            if rec.newest_state < 0:
                if progress.quiet_for() > start_timeout:
                    return "stalled", (f"no state within {start_timeout:g} s: "
                                       f"{self.awaiting_first_state()}")
                return None
            if not progress.note(rec.last_k["truth"]) \
                    and progress.quiet_for() > self.silence + 2.0:
                return "stalled", (f"{self.silent_external()} for {self.silence + 2.0:g} s "
                                   f"after sample {progress.seen}; last samples seen: "
                                   f"{rec.last_k}")
            return None

        return self._watch(check)

    def run(self, start_timeout: float = 10.0, send_start: bool = True) -> Outcome:
        """Spin until the run ends; return what was recorded and how it ended.

        With ``send_start`` (after :meth:`start`) the start is sent again every
        ``START_RESEND`` s while the plant still waits; ``dosc-ros record`` never starts it.
        An external plant: :meth:`run_external`.
        """
        if self.external:
            return self.run_external(start_timeout)
        rec = self.recorder
        progress = _Progress(self.progress, rec.steps)
        start_sent = time.monotonic()
        plant_started = False
        finished_at = None   # when the plant said finished
        checks = 0

        def check():
            nonlocal start_sent, plant_started, finished_at, checks
            checks += 1
            if checks % 10 == 0:
                rec.check_publishers()
            plant = rec.status["plant"] or {}
            pstate = plant.get("state")
            if pstate == "waiting" and not plant_started \
                    and progress.quiet_for() > start_timeout:
                return "stalled", "the plant node did not start the loop"
            if send_start and pstate in (None, "waiting") and not plant_started \
                    and time.monotonic() - start_sent > START_RESEND:
                self.start()   # plant/start is volatile: say it again until it is heard
                start_sent = time.monotonic()
            if pstate in STARTED_STATES:
                plant_started = True
            if pstate == "diverged":
                return pstate, None
            if pstate == "finished":
                # The plant may finish up to a release-ahead window before the
                # controller and the actuator: wait (bounded) until both have handled
                # their last messages too, so nothing of the run is still in flight.
                finished_at = finished_at or time.monotonic()
                if self._others_finished() or time.monotonic() - finished_at > FINISH_WAIT:
                    return pstate, None
            if pstate == "stalled":
                return "stalled", (f"{self.silent_node()} node silent: "
                                   f"{plant.get('diagnosis')}; last samples seen: "
                                   f"{rec.last_k}")
            if (rec.status["controller"] or {}).get("state") == "diverged":
                return "diverged", None
            stopped = self.deactivated()
            if stopped is not None:
                return "stopped", stopped
            dead = self.alive()
            if dead is not None:
                rec.poll()
                # The plant's newest state (its state record; the applied one lags it).
                return self._died(dead, max(rec.newest_state, rec.last_k["truth"] + 1))
            if not progress.note(rec.last_k["truth"]) and plant_started \
                    and progress.quiet_for() > self.silence + 2.0:
                return "stalled", (f"{self.silent_node(plant_alive=False)} node silent: no "
                                   f"new plant sample (its record) for "
                                   f"{self.silence + 2.0:g} s after sample {progress.seen}; "
                                   f"last samples seen: {rec.last_k}")
            return None

        return self._watch(check)

    def _watch(self, check) -> Outcome:
        """Spin, reading the nodes' records every 50 ms, until ``check()`` gives the run's
        end ``(state, fault)``; a Ctrl-C ends it as interrupted."""
        rec = self.recorder
        wall_start = time.perf_counter()
        try:
            while True:
                spin_for(self.executor, 0.05)   # checks every 50 ms, not per message
                rec.poll()                         # the rows the nodes wrote meanwhile
                ended = check()
                if ended is not None:
                    state, fault = ended
                    break
        except KeyboardInterrupt:
            state, fault = "interrupted", "interrupted"
            # A node re-publishes its status within COUNTER_PERIOD of a count change: take
            # what is on the way, so the summary has the counts up to the stop request.
            self.on_interrupt()
            spin_for(self.executor, 2 * COUNTER_PERIOD)
        return self._outcome(state, fault, time.perf_counter() - wall_start)

    def _died(self, dead, k: int) -> tuple:
        """The end of a run whose ``dead = (role, why)`` node died at sample ``k``."""
        return "died", (f"{dead[0]} node died at sample {k} "
                        f"(t = {k * self.params['dt']:g} s): {dead[1]}")

    def _outcome(self, state: str, fault: str | None, wall: float) -> Outcome:
        return run_outcome(self.recorder, self.executor, self.params, state, fault, wall,
                           plant_diverged=self._plant_diverged, joined_at=self.joined_at)
