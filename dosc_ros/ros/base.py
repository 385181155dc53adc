"""What the three suite nodes share: lifecycle, parameters, counters, rejections, status,
``main``.

A suite node is an ``rclpy.lifecycle.LifecycleNode`` (a managed node: ``ros2 lifecycle
get/set`` work on it, through ``<node>/get_state``, ``<node>/change_state``, ...).
``__init__`` declares its parameters and its status and ``/diagnostics`` publishers (so
it says its state in every lifecycle state); the transitions do the rest:

- configure: the parameters are checked (the same rules as the config loader) and the
  node's publishers, subscriptions, timers and record files are made
  (:meth:`SuiteNode.configure`); a parameter that breaks a rule fails the transition
  (back to unconfigured) with the reason in the log and in the status
  (``lifecycle_error``);
- activate: the node takes part in a run (the plant waits for its start, or starts it
  itself with ``autostart``; the controller and the actuator answer their inputs);
- deactivate: a safe stop (:meth:`SuiteNode.deactivate`: the plant stops integrating,
  the actuator sends zero torque, the controller stops commanding); the run's state word
  becomes ``stopped`` unless the run had ended;
- cleanup: everything configure made is destroyed (back to unconfigured);
- shutdown: a safe stop if active, the same clean-up, then finalized.

An exception inside a transition (a bug, not a bad parameter) moves the node to
ErrorProcessing, which releases what it holds and ends in finalized, with the reason in
the log and the status; :func:`run_node` then exits 1. A node constructed with
``managed`` false (the parameter's default: a node started by hand, or built by a test)
configures and activates itself in ``__init__`` (a bad parameter raises
``ConfigError`` there, as before); ``managed`` true leaves it unconfigured for a manager
(``dosc-ros run``: :mod:`dosc_ros.ros.lifecycle`). Tests build a node with a private
context, injected parameters and QoS, and spin it on their own executor. Bad input is
never fatal: each rejected message is counted by reason (``counters``) and logged,
throttled.

Run identity: with a ``run_id`` (set by ``dosc-ros run``) a node stamps it on every
message it publishes and takes only messages stamped with it; another run's are
counted ``foreign``. The publishers of an input topic are its run's if they are on the
graph at its first message of its own run and belong to the topic's own node (the plant
for ``plant/state``, ...); any other publisher on those topics, then or later, is named
in the log and in the status (``foreign_publishers``). (Kilted's EventsExecutor
cannot hand a callback the message's publisher GID, so the per-message check is the
run id, and publishers are checked on the graph: ``docs/faults.md``.)
"""

from __future__ import annotations

import json
import signal
import sys
import time

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from ..core.config import params_fingerprint
from ..core.parameters import ConfigError, node_parameters, validate
from ..core.simulator import sample_time
from ..errors import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from . import qos
from .diagnostics import NodeHealth
from .executors import make_executor
from .messages import (LOOP_PUBLISHER, TOPICS, ArrayData, ArrayEncoder, BadIndex, MessageError,
                       NonFiniteValue, check_array, decode_labelled_array, from_run,
                       make_array_message, message_label, run_tag, sample_index)
from .parameters import declare_node_parameters, descriptor, integers_as_floats, to_python
from .qos import offered
from .run_filter import own_run_filter
from .scheduling import tune_process

DEFAULT_NAMESPACE = "/dosc"
#: Rejection reasons every node counts (issue 5 adds its own on top).
REJECT_REASONS = ("length", "non_finite", "stale", "future", "time", "duplicate", "after_end",
                  "index", "foreign")
#: Seconds (steady clock) between checks whether the counters changed since the last status;
#: a change is republished on ``<role>/status`` so monitors and ``summary.json`` see the counts.
COUNTER_PERIOD = 0.25
#: States after which a node's status ``k`` stays what the final word said (``stopped``:
#: the node was deactivated before its run ended).
FINAL_STATES = ("finished", "diverged", "stalled", "refused", "stopped")
#: At most this many foreign publishers are named (a status stays small).
MAX_NAMED_PUBLISHERS = 20
#: rmw's node name of an endpoint whose node's name has not been discovered yet.
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
#: Seconds a foreign publisher of such an unnamed node waits for its name before it is named.
NODE_NAME_WAIT = 5.0
#: Seconds a node's spin waits at most, so a stop request is seen within this time.
STOP_LATENCY = 0.25


def count_and_log(node, counters: dict, last_log: dict, reason: str, error,
                  period: float = 2.0) -> None:
    """Count a refused message in ``counters[reason]``; log a warning on ``node`` at most
    once per ``period`` seconds per reason (``last_log`` keeps the times)."""
    counters[reason] = counters.get(reason, 0) + 1
    now = time.monotonic()
    if now - last_log.get(reason, -1e9) >= period:
        last_log[reason] = now
        node.get_logger().warning(f"rejected ({reason}, {counters[reason]} so far): {error}")


def name_foreign_publishers(node, own: dict, seen: dict, named: list, verb: str,
                            topic: str | None = None) -> None:
    """Log once and list in ``named`` each publisher of ``own``'s topics (or of ``topic``)
    whose GID is not in ``own[topic]`` (the run's) and was not named before.

    ``seen[topic]`` keeps ``(publisher count at the last look, GIDs named, GIDs waiting)``:
    a look costs one count per topic unless the count changed or a publisher is waiting;
    at most ``MAX_NAMED_PUBLISHERS`` are listed. A publisher whose node the graph does not
    know yet (rmw's ``_NODE_NAME_UNKNOWN_``: its endpoint is discovered before its node's
    name) waits for its name, up to ``NODE_NAME_WAIT`` seconds from the first look, and is
    then named as it is.
    """
    for name in (own if topic is None else [topic] if topic in own else []):
        count = node.count_publishers(name)
        last, known, waiting = seen.get(name, (None, set(), {}))
        seen[name] = (count, known, waiting)
        if (count == last and not waiting) or count <= len(own[name]):
            continue
        now = time.monotonic()
        publishers = node.get_publishers_info_by_topic(name)
        present = {bytes(info.endpoint_gid) for info in publishers}
        for gid in [gid for gid in waiting if gid not in present]:
            del waiting[gid]   # it left the graph unnamed: no reason to keep looking
        for info in publishers:
            gid = bytes(info.endpoint_gid)
            if gid in own[name] or gid in known:
                continue
            if info.node_name == UNKNOWN_NODE_NAME \
                    and now - waiting.setdefault(gid, now) < NODE_NAME_WAIT:
                continue
            waiting.pop(gid, None)
            known.add(gid)
            line = (f"{name}: {info.node_namespace.rstrip('/')}/{info.node_name} "
                    f"(gid {gid.hex()})")
            if len(named) < MAX_NAMED_PUBLISHERS:
                named.append(line)
            node.get_logger().warning(f"foreign publisher on {line}: its messages are not "
                                      f"this run's and are not {verb}")


class SuiteNode(LifecycleNode):
    """Base of the plant, actuator and controller nodes (lifecycle nodes: module docstring).

    Parameters
    ----------
    role : str
        ``plant``, ``actuator`` or ``controller`` (selects the parameters).
    params : dict, optional
        Parameter values injected by the caller (``--ros-args`` still win).
    context : rclpy.Context, optional
    namespace : str
        Default ``/dosc``; ``-r __ns:=/other`` on the command line replaces it.
    node_name : str, optional
        Default ``role``.
    qos : dict, optional
        Role name (``loop``, ``command``, ``record``, ``status``) -> QoSProfile replacing the
        suite's default profile for that role.
    managed : bool, optional
        Replaces the ``managed`` parameter: false configures and activates the node here
        (raising ``ConfigError`` on a bad parameter), true leaves it unconfigured.
    **node_kwargs
        Passed to ``rclpy.node.Node`` (e.g. ``cli_args``, ``parameter_overrides``).
    """

    def __init__(self, role: str, params: dict | None = None, *, context=None,
                 namespace: str = DEFAULT_NAMESPACE, node_name: str | None = None,
                 qos: dict | None = None, managed: bool | None = None, **node_kwargs):
        super().__init__(node_name or role, namespace=namespace, context=context,
                         **node_kwargs)
        self.role = role
        self.qos_overrides = dict(qos or {})
        # Declared here, checked against the rules at configure.
        self.params = declare_node_parameters(self, role, params, validated=False)
        self.add_pre_set_parameters_callback(integers_as_floats)
        self.lifecycle = "unconfigured"   # the lifecycle state the status reports
        self.lifecycle_error = None       # why the last transition failed, in words
        self.configured = False
        self._made = None                 # what configure made (destroyed at cleanup)
        self._configure_exception = None
        self.mode = self.params["mode"]
        self.run_id = self.params.get("run_id", "")
        self.run_tag = run_tag(self.run_id)
        self._own_publishers = {}      # input topic -> GIDs of its publishers of this run
        self.foreign_publishers = []   # "topic: node (gid ...)" of others seen since
        self._seen_foreign = {}        # input topic -> GIDs of the others named
        self.counters = {reason: 0 for reason in REJECT_REASONS}
        self.filtered_links = {}       # loop topic -> whether DDS filters it on the run id
        self._last_log = {}
        self.state = "ready"
        self._status_fields = {}
        self._published_counters = None
        self._published_linked = None
        self._published_figures = None
        self._published_progress = None
        self._published_foreign = 0
        self.status_pub = self.create_publisher(String, TOPICS[f"{role}_status"],
                                                self.profile("status"))
        self.last_status = None        # the body of the last status published
        self.health = NodeHealth(self)   # /diagnostics and the run's log lines
        self.counter_timer = self.create_timer(
            COUNTER_PERIOD, self._publish_changed_counters,
            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.publish_status("ready")
        if not (self.params.get("managed", False) if managed is None else managed):
            self.bring_up()

    # -- lifecycle ---------------------------------------------------------------
    def configure(self) -> None:
        """Make the node's publishers, subscriptions, timers and records from ``params``
        (checked); the configure transition destroys them again if this raises."""

    def activate(self) -> None:
        """Take part in the run (publish the status that says so)."""

    def deactivate(self) -> None:
        """The safe stop of this node (the run's state word becomes ``stopped``)."""
        if self.state not in FINAL_STATES:
            self.state = "stopped"

    def release(self) -> None:
        """Undo what :meth:`configure` did besides making entities (callbacks, ...)."""

    def bring_up(self) -> None:
        """Configure and activate this node itself (``managed`` false).

        Raises
        ------
        ConfigError
            A parameter breaks a rule (the node is destroyed first).
        RuntimeError
            A transition failed otherwise (the reason is in the text).
        """
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            error = self._configure_exception
            reason = self.lifecycle_error
            self.destroy_node()
            if isinstance(error, ConfigError):
                raise error
            raise RuntimeError(reason or "configure failed")
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise RuntimeError(self.lifecycle_error or "activate failed")

    def finish(self) -> None:
        """Bring the node to finalized (a safe stop first if active) unless it is there."""
        if self.lifecycle != "finalized":
            self.trigger_shutdown()

    def declared_values(self) -> dict:
        """The current values of this node's suite parameters (``ros2 param set`` of a live
        one while unconfigured counts at the next configure)."""
        values = {}
        for name in self.params:
            value = self.get_parameter(name).value
            values[name] = to_python(value) if value is not None else []
        return values

    def on_configure(self, state) -> TransitionCallbackReturn:
        before = self._entities()
        self._configure_exception = None
        try:
            self.params = validate(self.declared_values())
            self.mode = self.params["mode"]
            self.run_id = self.params.get("run_id", "")
            self.run_tag = run_tag(self.run_id)
            self.counters = {reason: 0 for reason in REJECT_REASONS}
            self.state = "ready"
            self.health.run_started = False
            self.health.ended_at = None
            self.configure()
        except (ConfigError, ValueError) as exc:   # a parameter that breaks a rule
            self._configure_exception = exc
            self._destroy_made(before)
            return self._failed("configure", exc, TransitionCallbackReturn.FAILURE,
                                "unconfigured")
        except Exception as exc:  # noqa: BLE001 - a bug: ErrorProcessing says why
            self._configure_exception = exc
            self._destroy_made(before)
            return self._failed("configure", exc, TransitionCallbackReturn.ERROR)
        self._made = self._entities() - before
        self.configured = True
        self.lifecycle = "inactive"
        self.lifecycle_error = None
        self.publish_status("ready")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self.lifecycle = "active"
        try:
            self.activate()
        except Exception as exc:  # noqa: BLE001
            return self._failed("activate", exc, TransitionCallbackReturn.ERROR)
        if (self.last_status or {}).get("lifecycle") != "active":   # (a run that ended)
            self.publish_status(self.state, **self._status_fields)
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.lifecycle = "inactive"
        try:
            self.deactivate()
        except Exception as exc:  # noqa: BLE001
            return self._failed("deactivate", exc, TransitionCallbackReturn.ERROR)
        self.publish_status(self.state, **self._status_fields)
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        try:
            self._unconfigure()
        except Exception as exc:  # noqa: BLE001
            return self._failed("cleanup", exc, TransitionCallbackReturn.ERROR)
        self.lifecycle = "unconfigured"
        self.state = "ready"
        self.publish_status("ready")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        try:
            if self.lifecycle == "active":
                self.lifecycle = "finalized"   # (its stop says it is ending, not paused)
                self.deactivate()
            self._unconfigure()
        except Exception as exc:  # noqa: BLE001
            return self._failed("shutdown", exc, TransitionCallbackReturn.ERROR)
        self.lifecycle = "finalized"
        self.publish_status(self.state, **self._status_fields)
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state) -> TransitionCallbackReturn:
        """ErrorProcessing: release what the node holds, then finalized (FAILURE)."""
        try:
            self._unconfigure()
        except Exception as exc:  # noqa: BLE001 - keep the first reason, log this one
            self.get_logger().error(f"error processing: {type(exc).__name__}: {exc}")
        self.lifecycle = "finalized"
        self.publish_status(self.state, **self._status_fields)
        return TransitionCallbackReturn.FAILURE

    def _failed(self, transition: str, exc: Exception, code, goal: str | None = None):
        """Log why ``transition`` failed, keep it in the status; return ``code``."""
        what = str(exc) if isinstance(exc, (ConfigError, ValueError)) \
            else f"{type(exc).__name__}: {exc}"
        self.lifecycle_error = f"{transition} failed: {what}"
        self.get_logger().error(self.lifecycle_error)
        if goal is not None:   # (ERROR: on_error publishes the status, finalized)
            self.lifecycle = goal
            self.publish_status(self.state)
        return code

    def _entities(self) -> set:
        return {*self.publishers, *self.subscriptions, *self.timers}

    def _destroy_made(self, before: set) -> None:
        """Destroy the entities made since ``before`` and close the records."""
        for entity in self._entities() - before:
            self._destroy(entity)
        self._close_records()

    def _unconfigure(self) -> None:
        """Undo configure: the subclass' :meth:`release`, the entities, the records."""
        if not self.configured:
            return
        self.configured = False
        self.release()
        for entity in self._made or ():
            self._destroy(entity)
        self._made = None
        self._close_records()

    def _destroy(self, entity) -> None:
        if entity in set(self.timers):
            self.destroy_timer(entity)
        elif entity in set(self.subscriptions):
            self.destroy_subscription(entity)
        elif entity in set(self.publishers):
            self.destroy_publisher(entity)

    def _close_records(self) -> None:
        for record in self.record_writers():
            record.close()

    def destroy_node(self):
        """Close this node's record files (``record_dir``), if it has any, then destroy."""
        for record in self.record_writers():
            record.close()
        return super().destroy_node()

    def record_writers(self) -> list:
        """This node's :class:`~dosc_ros.ros.records.RecordWriter` objects (none before
        configure)."""
        return [record for record in (getattr(self, name, None) for name in self.RECORDS)
                if record is not None]

    #: The attributes that hold this node's record writers.
    RECORDS = ("record",)

    # -- helpers ---------------------------------------------------------------
    def profile(self, role: str, default=None):
        """The QoS profile of ``role``: an injected one, else ``default``, else the suite's."""
        if role in self.qos_overrides:
            return self.qos_overrides[role]
        if default is not None:
            return default
        return {"loop": qos.loop_qos(self.mode), "command": qos.command_qos(self.mode),
                "record": qos.record_qos(), "status": qos.status_qos(),
                "start": qos.start_qos()}[role]

    def writer_profile(self, role: str) -> object:
        """The QoS of a writer in ``role``: an injected profile as is, else the suite's
        made RELIABLE (:func:`dosc_ros.ros.qos.offered`: a default reader matches it)."""
        if role in self.qos_overrides:
            return self.qos_overrides[role]
        return offered(self.profile(role))

    def array_subscription(self, topic: str, callback, qos):
        """A ``Float64MultiArray`` subscription taking serialized bytes (a loop link).

        The bytes are decoded straight into an ``array('d')`` (:func:`decode_array`, ~3 us
        where rclpy's message object cost ~15 us) and ``callback`` gets an object with
        that ``data``; a malformed message is rejected (``length``) and counted. With a run
        id the reader is content-filtered on it (:mod:`dosc_ros.ros.run_filter`): another
        run's messages never take a place in its queue (``filtered_links`` says where the
        middleware applies the filter).
        """
        from std_msgs.msg import Float64MultiArray

        def take(raw):
            try:
                data, label = decode_labelled_array(raw, topic)
            except MessageError as exc:
                self.reject("length", exc)
                return
            callback(ArrayData(data, label))

        options = own_run_filter(self.run_id)
        sub = self.create_subscription(Float64MultiArray, topic, take, qos, raw=True,
                                       content_filter_options=options)
        if options is not None:
            self.filtered_links[topic] = sub.is_cft_enabled
        return sub

    def array_encoder(self, fields: list[str]) -> ArrayEncoder:
        """Serializes the loop messages of ``fields`` (and this node's run id) for
        ``publisher.publish(bytes)``."""
        return ArrayEncoder(fields, self.run_id)

    def reject(self, reason: str, error: MessageError | str, period: float = 2.0) -> None:
        """Count a refused message under ``reason`` and log it, at most once per ``period``."""
        count_and_log(self, self.counters, self._last_log, reason, error, period)

    def array_message(self, fields: list[str]):
        """A preallocated array message labelled with ``fields`` and this node's run."""
        return make_array_message(fields, self.run_id)

    def read_sample(self, data, size: int, topic: str, msg=None) -> int | None:
        """The sample index of a message of ``size`` finite values, else None.

        ``msg`` (the whole message) is checked for this node's run first: another
        run's is ``foreign``. A message of the wrong length, with a non-finite value
        or an index that is not a non-negative integer is rejected and counted
        (``length``, ``non_finite`` or ``index``).
        """
        if msg is not None and not self.of_own_run(msg, topic):
            return None
        try:
            check_array(data, size, topic)
            k = sample_index(data[0], topic)
            if not self.health.run_started:
                self.health.sample_seen(k)
            return k
        except BadIndex as exc:
            self.reject("index", exc)
        except NonFiniteValue as exc:
            self.reject("non_finite", exc)
        except MessageError as exc:
            self.reject("length", exc)
        return None

    def of_own_run(self, msg, topic: str) -> bool:
        """Whether ``msg`` carries this node's run id; else counted ``foreign``.

        The first message of its own run on ``topic`` fixes that topic's own
        publishers: those on the graph then, of the node that publishes it in this
        namespace (``LOOP_PUBLISHER``); :meth:`check_publishers` names any other.
        """
        if not from_run(msg, self.run_tag):
            label = message_label(msg)
            label = label[-60:] if label is not None else None
            self.reject("foreign", f"{topic}: a message of another run (layout label ending "
                                   f"{label!r}, this run is {self.run_id!r})")
            self.check_publishers(topic)   # name its publisher at its first message
            return False
        if self.run_id and topic not in self._own_publishers:
            publisher = LOOP_PUBLISHER.get(topic)
            self._own_publishers[topic] = {
                bytes(info.endpoint_gid) for info in self.get_publishers_info_by_topic(topic)
                if publisher is None or (info.node_name, info.node_namespace)
                == (publisher, self.get_namespace())}
        return True

    def check_publishers(self, topic: str | None = None) -> None:
        """Name each publisher of an input topic (or of ``topic``) that is not one of its
        run's, once, in the log and ``foreign_publishers``."""
        name_foreign_publishers(self, self._own_publishers, self._seen_foreign,
                                self.foreign_publishers, "applied", topic)

    def stamped_at_sample(self, k: int, t: float, what: str) -> bool:
        """Whether ``t`` is sample ``k``'s time ``k dt``; else rejected as ``time``."""
        expected = sample_time(k, self.dt)
        if t != expected:
            self.reject("time", f"{what} k = {k} carries t = {t!r}, expected {expected!r}")
            return False
        return True

    def next_in_sequence(self, k: int, what: str, answer_repeat, answer_older=None) -> bool:
        """Whether sample ``k`` is the one to handle after ``self.last_k``.

        A repeat of the last sample is counted as ``duplicate`` and answered with
        ``answer_repeat()`` (from the cache); an older one is ``stale`` (and, in lock-step,
        answered with ``answer_older(k)`` from the cache if given: the plant's retry
        re-sends its recent states so that one lost message on any link is made good);
        in lock-step a gap is ``future``. In real time any newer sample is taken.
        """
        if k == self.last_k:
            self.counters["duplicate"] += 1
            answer_repeat()
            return False
        if k < self.last_k:
            self.reject("stale", f"{what} for sample {k} after sample {self.last_k}")
            if answer_older is not None and self.mode != "realtime":
                answer_older(k)
            return False
        if self.mode != "realtime" and k != self.last_k + 1:
            self.reject("future", f"{what} for sample {k} while expecting {self.last_k + 1}")
            return False
        return True

    def own_links(self) -> list:
        """``(endpoint, needed)`` of this node's loop links, seen from its own side.

        ``endpoint`` is a publisher or a subscription of this node; the link is
        matched when the middleware has matched ``needed`` peers to it (a
        subscription's matched writers, a publisher's matched readers). The
        graph view (``count_subscribers``) can list a peer before data flows
        between the two, and one side can match before the other, so a loop is
        ready only when every node reports its own links matched.
        """
        return []

    def unmatched_links(self) -> list[str]:
        """This node's own loop links that are not matched yet, in words (empty when ready)."""
        missing = []
        for endpoint, needed in self.own_links():
            if hasattr(endpoint, "get_publisher_count"):
                have, peers = endpoint.get_publisher_count(), "publishers"
            else:
                have, peers = endpoint.get_subscription_count(), "subscribers"
            if have < needed:
                missing.append(f"{endpoint.topic_name} matched to {have} of {needed} {peers}")
        return missing

    def publish_status(self, state: str, **fields) -> None:
        """Publish this node's status word as JSON on ``<role>/status`` (transient local).

        Besides ``fields`` it carries the rejection ``counters`` and ``unmatched``:
        this node's own loop links not matched yet (empty once the loop can run).
        """
        self.state = state
        if state in FINAL_STATES:
            # Another run's messages no longer reach the node (the run-id filter), so its
            # publishers are named from the graph only: look once more at the end.
            self.check_publishers()
        self._status_fields = fields
        self._published_counters = dict(self.counters)
        unmatched = self.unmatched_links() if self.configured else []
        self._published_linked = not unmatched
        figures = self.status_figures() if self.configured else {}
        self._published_figures = figures
        self._published_foreign = len(self.foreign_publishers)
        body = {"node": self.role, "state": state, "counters": self.counters,
                "unmatched": unmatched, "run_id": self.run_id,
                "foreign_publishers": self.foreign_publishers,
                "params_fingerprint": self.params_fingerprint(),
                "lifecycle": self.lifecycle, "lifecycle_error": self.lifecycle_error,
                **figures, **fields}
        self._published_progress = self.current_progress()
        if state not in FINAL_STATES and self._published_progress is not None:
            body["k"] = self._published_progress
        self.status_pub.publish(String(data=json.dumps(body, sort_keys=True)))
        self.last_status = body
        self.health.observe(body)

    def params_fingerprint(self) -> str:
        """The fingerprint of the parameters that must agree across the suite
        (:func:`~dosc_ros.core.config.params_fingerprint`), made again after a change."""
        if getattr(self, "_fingerprint_of", None) is not self.params:
            self._fingerprint = params_fingerprint(self.params, self.role)
            self._fingerprint_of = self.params
        return self._fingerprint

    def status_figures(self) -> dict:
        """Running figures of this node added to each status (none by default)."""
        return {}

    def progress(self) -> int | None:
        """The current sample, the status ``k`` while running (None: the fields' ``k``).

        Republished within ``COUNTER_PERIOD`` of a change, so a monitor of
        ``<role>/status`` sees the run advance; a final state keeps its own ``k``.
        """
        return None

    def current_progress(self) -> int | None:
        """:meth:`progress` once configured, else None."""
        return self.progress() if self.configured else None

    def _publish_changed_counters(self) -> None:
        """Republish the last status if a count, a figure or the links' match changed."""
        if self._published_counters is None or not self.configured:
            return
        self.check_publishers()
        if self.counters != self._published_counters \
                or len(self.foreign_publishers) != self._published_foreign \
                or self.status_figures() != self._published_figures \
                or (not self.unmatched_links()) != self._published_linked \
                or (self.state not in FINAL_STATES
                    and self.current_progress() != self._published_progress):
            self.publish_status(self.state, **self._status_fields)


def role_of(node_class) -> str:
    """The role of a suite node class: ``PlantNode`` -> ``"plant"``."""
    return node_class.__name__.removesuffix("Node").lower()


def node_usage(node_classes, process: str | None = None) -> str:
    """The ``--help`` text of a node executable: how to start it, and its parameters.

    ``node_classes``: one node class, or several started in one process (named
    ``process``, e.g. ``"suite"``); a parameter several of them declare is listed once,
    with the nodes that take it.
    """
    classes = node_class_tuple(node_classes)
    roles = [role_of(cls) for cls in classes]
    process = process or roles[0]
    if len(classes) == 1:
        summary = (sys.modules[classes[0].__module__].__doc__ or roles[0]).strip().splitlines()[0]
        starts = "Starts one node of the suite"
    else:
        summary = f"The {', '.join(roles)} nodes in one process, on one executor."
        starts = f"Starts the {', '.join(roles)} nodes"
    lines = [f"usage: {process}_node [-h] [--ros-args [-p NAME:=VALUE]... [--params-file FILE]"
             " [-r __ns:=/NAMESPACE]]", "", summary,
             "", f"{starts} (default namespace /dosc) and spins until Ctrl-C or SIGTERM.",
             "The parameter file `dosc-ros run` writes (<out>/ros_params.yaml) holds every "
             "node's values.", "", "parameters (ros2 param describe shows the same):"]
    specs = {}
    for role in roles:
        for spec in node_parameters(role):
            specs.setdefault(spec.name, (spec, []))[1].append(role)
    for spec, takers in specs.values():
        live = "" if spec.live else ", read-only while running"
        nodes = f", nodes: {', '.join(takers)}" if len(classes) > 1 else ""
        lines.append(f"  {spec.name} ({spec.kind}{live}{nodes}, default {spec.default!r}): "
                     f"{descriptor(spec).description}")
    return "\n".join(lines)


def node_class_tuple(node_classes) -> tuple:
    """``node_classes`` as a tuple: one class, or a sequence of them."""
    return tuple(node_classes) if isinstance(node_classes, (tuple, list)) else (node_classes,)


def wants_help(argv) -> bool:
    """Whether ``-h`` / ``--help`` comes before any ``--ros-args`` in ``argv[1:]``."""
    for arg in list(argv)[1:]:
        if arg == "--ros-args":
            return False
        if arg in ("-h", "--help"):
            return True
    return False


def run_node(node_classes, argv=None, process: str | None = None) -> int:
    """``main()`` of a node process: init, build, spin until SIGINT / SIGTERM, clean up; exit 0.

    ``node_classes``: one node class, or several spun in one process on one executor
    (the composed suite, ``process="suite"``); ``process`` names the process in its
    usage, its errors and its scheduling (default: the one node's role).

    The signals only note the request (rclpy's own handlers are off): raising
    ``KeyboardInterrupt`` inside an executor callback came out as ``RuntimeError: Unable
    to convert call argument`` and exit 1, and rclpy shutting the context down under a
    running timer as ``RCLError: publisher's context is invalid``. The loop ends at the
    next spin (at most ``STOP_LATENCY`` s), then the nodes are destroyed and the context
    shut down in order.

    ``-h`` / ``--help`` (before ``--ros-args``) prints the usage and returns 0 without
    starting a node. Every node's run over ``linger_after_run`` s ago (>= 0) also ends
    the loop, with 0; so does every node finalized (``ros2 lifecycle set <node>
    shutdown``), with 0, or one finalized by an error in a transition, with 1 and the
    reason. At the end each node not finalized yet is shut down (a safe stop if active).
    With ``managed`` true a node waits, unconfigured, for a manager's transitions; a
    configure that fails then leaves it unconfigured and the process running (the manager
    reads the reason from the status), as a lifecycle node does.
    """
    classes = node_class_tuple(node_classes)
    process = process or role_of(classes[0])
    argv = argv if argv is not None else sys.argv
    if wants_help(argv):
        print(node_usage(classes, process))
        return EXIT_OK

    stop_requests = []

    def request_stop(signum, _frame):
        stop_requests.append(signum)

    previous = {signum: signal.signal(signum, request_stop)
                for signum in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=argv,
               signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    executor = None
    try:
        for node_class in classes:
            try:
                nodes.append(node_class())
            except ConfigError as exc:
                print(f"{node_class.__name__}: configuration error: {exc}", file=sys.stderr)
                return EXIT_USAGE
        for line in tune_process(process):
            nodes[0].get_logger().info(line)
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        # spin_once in a loop: EventsExecutor.spin() (Kilted) busy-waits and ignores SIGINT here.
        # A node started on its own ends linger_after_run s after its run (dosc-ros run
        # sets < 0: it stops its nodes itself, once the recorder has every row).
        while rclpy.ok() and not stop_requests \
                and not all(node.health.run_over() for node in nodes) \
                and not all(node.lifecycle == "finalized" for node in nodes):
            executor.spin_once(timeout_sec=STOP_LATENCY)
            failed = [node for node in nodes
                      if node.lifecycle == "finalized" and node.lifecycle_error]
            if failed:
                for node in failed:
                    print(f"{type(node).__name__}: finalized: {node.lifecycle_error}",
                          file=sys.stderr)
                return EXIT_FAILED
        return EXIT_OK
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_OK
    except Exception as exc:  # noqa: BLE001 - a node must say why it stops
        if stop_requests or not rclpy.ok():
            return EXIT_OK   # raised by the stop itself (a context shut down under a callback)
        name = classes[0].__name__ if len(classes) == 1 else f"{process}_node"
        print(f"{name}: fatal: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        for node in nodes:
            if rclpy.ok():
                try:
                    node.finish()   # deactivate (safe stop) and shut down
                except Exception as exc:  # noqa: BLE001 - the node ends all the same
                    print(f"{type(node).__name__}: shutdown: {type(exc).__name__}: {exc}",
                          file=sys.stderr)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
