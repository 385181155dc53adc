"""What the three suite nodes share: parameters, counters, rejections, status.

A suite node is a lifecycle node (:class:`dosc_ros.ros.managed.ManagedNode`: what each
transition does). ``__init__`` declares its parameters and makes its status and
``/diagnostics`` publishers, so it says its state (``lifecycle`` in its status) in every
lifecycle state; configure checks the parameters (:meth:`SuiteNode.prepare`) and makes
the rest (each node's ``configure``). A node constructed with ``managed`` false (the
parameter's default: a node started by hand, or built by a test) configures and
activates itself in ``__init__`` (a bad parameter raises ``ConfigError`` there, as
before); ``managed`` true leaves it unconfigured for a manager (``dosc-ros run``:
:mod:`dosc_ros.ros.lifecycle`). Tests build a node with a private context, injected
parameters and QoS, and spin it on their own executor; ``main()`` is
:func:`dosc_ros.ros.node_main.run_node`. Bad input is never fatal: each rejected message
is counted by reason (``counters``) and logged, throttled.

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
import time

from rclpy.clock import Clock, ClockType
from std_msgs.msg import String

from ..core.config import params_fingerprint
from ..core.parameters import validate
from ..core.simulator import sample_time
from . import qos
from .diagnostics import NodeHealth
from .managed import ManagedNode
from .messages import (LOOP_PUBLISHER, TOPICS, ArrayData, ArrayEncoder, BadIndex, MessageError,
                       NonFiniteValue, check_array, decode_labelled_array, from_run,
                       make_array_message, message_label, run_tag, sample_index)
from .parameters import declare_node_parameters, integers_as_floats, to_python
from .qos import offered
from .run_filter import own_run_filter

DEFAULT_NAMESPACE = "/dosc"
#: Rejection reasons every node counts (issue 5 adds its own on top).
REJECT_REASONS = ("length", "non_finite", "stale", "future", "time", "duplicate", "after_end",
                  "index", "foreign", "inactive")
#: A node's states before its run starts: an input then is ``inactive``, after it ``after_end``.
BEFORE_START = ("ready", "waiting")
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


class SuiteNode(ManagedNode):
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

    # -- lifecycle (dosc_ros.ros.managed) ------------------------------------------------
    def prepare(self) -> None:
        """Configure, first: the parameters checked against the rules, the run's state
        and counts new."""
        self.params = validate(self.declared_values())
        self.mode = self.params["mode"]
        self.run_id = self.params.get("run_id", "")
        self.run_tag = run_tag(self.run_id)
        self.counters = {reason: 0 for reason in REJECT_REASONS}
        self.state = "ready"
        self._status_fields = {}
        self.health.run_started = False
        self.health.ended_at = None

    def declared_values(self) -> dict:
        """The current values of this node's suite parameters (``ros2 param set`` of a live
        one while unconfigured counts at the next configure)."""
        values = {}
        for name in self.params:
            value = self.get_parameter(name).value
            values[name] = to_python(value) if value is not None else []
        return values

    def deactivate(self) -> None:
        """The safe stop (each node's own): the run's state word becomes ``stopped``
        unless the run had ended."""
        if self.state not in FINAL_STATES:
            self.state = "stopped"

    def report(self, changed_only: bool = False) -> None:
        if changed_only and (self.last_status or {}).get("lifecycle") == self.lifecycle:
            return
        self.publish_status(self.state, **self._status_fields)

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

    def reject_not_running(self, error: str) -> None:
        """Refuse an input that came while this node does not run: ``inactive`` before its
        run starts (not activated yet, or waiting for the start), ``after_end`` after it."""
        self.reject("inactive" if self.state in BEFORE_START else "after_end", error)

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
