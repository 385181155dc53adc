"""A run owns its loop: foreign and malformed messages inside a running lock-step suite.

The three nodes and the recorder run in this process (``run_in_process``, a random
run id as ``dosc-ros run`` gives), on the test's private context and domain. A
second node on the same namespace plays another suite or a broken program:

- a **forger** answers every genuine plant state k with the next messages the loop
  expects (torque k with u = 1e300, command k, state k + 1, the plant's record and
  internals k,
  a plant status saying "finished"), stamped with another run's id;
- a **hypothesis** injector throws arbitrary ``Float64MultiArray`` (mid-run, at
  sample 100 of 300) and ``String`` (statuses, before the start) messages at every topic
  the suite subscribes to: any content under another run id
  (or none), and, under the run's own id, messages that break a stateless rule
  (length, a non-finite value, an index that is not a sample, ``t != k dt``, a status
  that is not JSON or breaks the status schema).

Each time the record must equal ``simulate``'s bit for bit and every injected message
must be counted by the node (or the recorder) that received it.
"""

from __future__ import annotations

import array
import json
import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String  # noqa: E402

from conftest import spin_until  # noqa: E402
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.simulator import simulate  # noqa: E402
from dosc_ros.nodes.inprocess import run_in_process  # noqa: E402
from dosc_ros.ros.messages import (TOPICS, TORQUE_FIELDS, applied_fields,  # noqa: E402
                                   internals_fields, run_tag, state_fields)
from dosc_ros.ros.qos import command_qos, loop_qos, record_qos, status_qos  # noqa: E402

pytestmark = pytest.mark.ros
DT = 0.001
RUN_ID = "0123456789abcdef"
OTHER_RUN = "fedcba9876543210"
#: The array topics the suite subscribes to (the records reach run's recorder by file).
ARRAY_TOPICS = {"state": len(state_fields(3)), "command": 3, "torque": len(TORQUE_FIELDS)}
STATUS_TOPICS = ("plant_status", "actuator_status", "controller_status")
#: Which suite node counts what arrives on each topic (lock-step).
RECEIVER = {"state": "controller", "command": "actuator", "torque": "plant",
            "plant_status": "recorder", "actuator_status": "recorder",
            "controller_status": "recorder"}
QOS = {"state": loop_qos, "command": command_qos, "torque": loop_qos,
       "applied": record_qos, "internals": record_qos}


def params(duration=0.3):
    return load_suite_params(example_config_path(1), {"tau.offset": 0.1,
                                                      "duration": duration})


def array_message(values, label=None):
    msg = Float64MultiArray()
    if label is not None:
        msg.layout.dim = [MultiArrayDimension(label=label, size=len(values),
                                              stride=len(values))]
    msg.data = array.array("d", values)
    return msg


def counts(outcome) -> dict:
    """Each receiver's refusals by reason, after the run."""
    nodes = outcome.nodes
    got = {role: dict(nodes[role].counters) for role in ("plant", "actuator", "controller")}
    got["recorder"] = dict(outcome.recorder_counters)
    return got


def assert_equals_simulate(outcome, run_params) -> None:
    assert outcome.state == "finished", outcome.fault
    want = simulate(run_params).trajectory.data
    got = outcome.result.trajectory.data
    assert got.shape == want.shape
    assert np.array_equal(got, want), float(np.max(np.abs(got - want)))


class Forger:
    """Answers each genuine plant state k with forged next messages of another run."""

    def __init__(self, context, executor, forge_until=100):
        self.node = rclpy.create_node("forger", namespace="/dosc", context=context)
        executor.add_node(self.node)
        self.forge_until = forge_until
        self.pubs = {}
        self.sent = {key: 0 for key in (*ARRAY_TOPICS, "applied", "internals",
                                        "plant_status")}
        self.node.create_subscription(Float64MultiArray, TOPICS["state"], self.on_state,
                                      loop_qos())

    def publisher(self, key):
        if key not in self.pubs:   # created mid-run: the nodes must name them
            kind = String if key.endswith("status") else Float64MultiArray
            qos = status_qos() if key.endswith("status") else QOS[key]()
            self.pubs[key] = self.node.create_publisher(kind, TOPICS[key], qos)
        return self.pubs[key]

    def send(self, key, msg):
        pub = self.publisher(key)
        if pub.get_subscription_count() >= 1:   # published unmatched, it would be lost
            pub.publish(msg)
            self.sent[key] += 1

    def on_state(self, msg):
        if len(msg.data) < 1 or not msg.layout.dim or RUN_ID not in msg.layout.dim[0].label:
            return   # only the genuine states (not the forger's own)
        k = int(msg.data[0])
        if k >= self.forge_until:
            return
        t, label = k * DT, f"|run={OTHER_RUN}"
        huge = 1e300
        self.send("torque", array_message([k, t, huge],
                                           ",".join(TORQUE_FIELDS) + label))
        self.send("command", array_message([k, t, huge], "k,t,v" + label))
        self.send("state", array_message([k + 1, t + DT, 5.0, 5.0, 5.0, huge],
                                         "k,t,x1,x2,x3,u" + label))
        # The record topics: nobody in the suite reads them (run's recorder takes the
        # nodes' record files), so these are never matched, never sent, never recorded.
        self.send("applied",
                  array_message([k, t] + [huge] * (len(applied_fields(3)) - 2),
                                ",".join(applied_fields(3)) + label))
        self.send("internals",
                  array_message([k, t] + [huge] * (len(internals_fields(3)) - 2),
                                ",".join(internals_fields(3)) + label))
        # Once: a loaded machine can deliver state 10 twice (the plant sends it again when
        # no torque came back in time), and the recorder is to count one forged status.
        if k == 10 and not self.sent["plant_status"]:
            self.send("plant_status", String(data=json.dumps(
                {"node": "plant", "state": "finished", "k": k, "counters": {},
                 "unmatched": [], "run_id": OTHER_RUN})))


def test_forged_next_messages_of_another_run_are_counted_foreign_and_never_applied(
        ros_context, ros_executor):
    """The issue's case 3 (u = 1e300 at the next sample diverged the run at t = 0.001 s)
    and case 2 (forged record rows in trajectory.csv), from a publisher of another run."""
    run_params = params(duration=0.5)
    forger = Forger(ros_context, ros_executor)
    try:
        outcome = run_in_process(run_params, ros_context, executor=ros_executor,
                                 run_id=RUN_ID)
    finally:
        ros_executor.remove_node(forger.node)
        forger.node.destroy_node()
    assert_equals_simulate(outcome, run_params)
    assert forger.sent["torque"] >= 50 and forger.sent["plant_status"] == 1, forger.sent
    got = counts(outcome)
    # The loop readers are content-filtered on the run id: the forged messages never reach
    # the nodes; the recorder's watch sees them (summary.json's foreign_seen).
    assert got["plant"]["foreign"] == got["actuator"]["foreign"] \
        == got["controller"]["foreign"] == 0, got
    assert [outcome.nodes[role].filtered_links for role in ("plant", "actuator", "controller")] \
        == [{"actuator/torque": True}, {"controller/command": True}, {"plant/state": True}]
    seen = outcome.result.extras["foreign_seen"]
    assert seen["filtered"] is True
    assert seen["by_topic"] == {"plant/state": forger.sent["state"],
                                "controller/command": forger.sent["command"],
                                "actuator/torque": forger.sent["torque"]}, (seen, forger.sent)
    assert forger.sent["applied"] == forger.sent["internals"] == 0
    assert got["recorder"]["foreign"] == 1   # the forged plant status
    for role, what in (("plant", "actuator/torque"), ("actuator", "controller/command"),
                       ("controller", "plant/state")):
        named = outcome.nodes[role].foreign_publishers
        assert any(line.startswith(f"{what}: /dosc/forger (gid ") for line in named), named
    for what in ("plant/status",):
        named = outcome.recorder_foreign_publishers
        assert any(line.startswith(f"{what}: /dosc/forger (gid ") for line in named), named
    print(f"forged and refused: {forger.sent}")


# -- hypothesis: arbitrary messages at every topic ------------------------------------------
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
any_float = st.floats(width=64)
foreign_label = st.one_of(st.none(), st.text(max_size=20),
                          st.just(f"k,t|run={OTHER_RUN}"),
                          st.text(max_size=8).map(lambda t: f"{t}|run={OTHER_RUN}"))


@st.composite
def foreign_array(draw, key):
    """Any content: no layout, a label without the run id, or another run's."""
    label = draw(foreign_label)
    values = draw(st.lists(any_float, max_size=ARRAY_TOPICS[key] + 3))
    return ("foreign", key, values, label)   # (the reason its receiver must count, ...)


@st.composite
def own_bad_array(draw, key):
    """Stamped with the run's own id but breaking a stateless rule."""
    size = ARRAY_TOPICS[key]
    k = draw(st.integers(0, 250))
    values = [float(k), k * DT] + draw(st.lists(finite, min_size=size - 2, max_size=size - 2))
    fault = draw(st.sampled_from(["length", "non_finite", "index", "time"]))
    if fault == "length":
        wrong = draw(st.integers(0, size + 3).filter(lambda m: m != size))
        values = (values * 2)[:wrong]
    elif fault == "non_finite":
        values[draw(st.integers(0, size - 1))] = draw(st.sampled_from([math.nan, math.inf,
                                                                       -math.inf]))
    elif fault == "index":
        values[0] = draw(st.one_of(st.floats(max_value=-1.0, allow_nan=False,
                                             allow_infinity=False),
                                   st.floats(0.01, 0.99).map(lambda f: k + f)))
    else:
        values[1] = draw(finite.filter(lambda t: t != k * DT))
    return (fault, key, values, "x" + run_tag(RUN_ID))


@st.composite
def bad_status(draw, key):
    """A status String that is another run's, not JSON, or breaks the status schema."""
    role = key.split("_")[0]
    base = {"node": role, "state": "running", "k": 1, "counters": {}, "unmatched": [],
            "run_id": RUN_ID}
    how = draw(st.sampled_from(["foreign", "text", "not_object", "state", "missing",
                                "k", "nan", "node"]))
    if how == "foreign":
        body = {**base, "run_id": draw(st.sampled_from([OTHER_RUN, ""]))}
        return ("foreign", key, json.dumps(body), None)
    if how == "text":
        text = draw(st.text(max_size=30).filter(lambda t: not _is_json(t)))
        return ("status", key, text, None)   # not JSON
    if how == "not_object":   # no run id can be read from it
        return ("foreign", key, json.dumps(draw(st.lists(st.integers(), max_size=3))), None)
    if how == "state":
        body = {**base, "state": draw(st.text(max_size=8).filter(
            lambda s: s not in ("ready", "waiting", "running", "finished", "diverged",
                                "stalled", "safe_stop")))}
    elif how == "missing":
        body = dict(base)
        del body[draw(st.sampled_from(["node", "state", "counters", "unmatched"]))]
    elif how == "k":
        body = {**base, "k": draw(st.one_of(st.floats(allow_nan=False, allow_infinity=False)
                                            .filter(lambda v: v != int(v)),
                                            st.text(max_size=3), st.integers(max_value=-2)))}
    elif how == "nan":
        return ("status", key, json.dumps(base)[:-1] + ', "diverged_at": NaN}', None)
    else:
        body = {**base, "node": draw(st.sampled_from(
            [r for r in ("plant", "actuator", "controller", "x") if r != role]))}
    return ("status", key, json.dumps(body), None)


def _is_json(text):
    try:
        json.loads(text)
    except ValueError:
        return False
    return True


injection = st.one_of(
    *[st.one_of(foreign_array(key), own_bad_array(key)) for key in ARRAY_TOPICS],
    *[bad_status(key) for key in STATUS_TOPICS])


class Injector:
    """Publishes the drawn statuses once matched, before the start (each once the recorder
    counted the last: a status reader keeps one sample), and the drawn arrays mid-run, all
    at once when the plant's genuine state 100 comes."""

    INJECT_AT = 100

    def __init__(self, context, executor, messages, namespace):
        self.node = rclpy.create_node("injector", namespace=namespace, context=context)
        executor.add_node(self.node)
        self.executor = executor
        self.messages = messages
        self.injected_at = None
        self.pubs = {}
        for key in {m[1] for m in messages}:
            if key.endswith("status"):
                self.pubs[key] = self.node.create_publisher(String, TOPICS[key], status_qos())
            else:
                self.pubs[key] = self.node.create_publisher(Float64MultiArray, TOPICS[key],
                                                            QOS[key]())
        self.node.create_subscription(Float64MultiArray, TOPICS["state"], self.on_state,
                                      loop_qos())

    def __call__(self, nodes):
        recorder = nodes[-1]
        assert spin_until(self.executor, lambda: all(
            pub.get_subscription_count() >= 1 for pub in self.pubs.values()), 10.0)
        for _, key, text, _ in self.messages:
            if key.endswith("status"):
                before = sum(recorder.counters.values())
                self.pubs[key].publish(String(data=text))
                assert spin_until(self.executor,
                                  lambda: sum(recorder.counters.values()) > before, 5.0)

    def on_state(self, msg):
        if self.injected_at is not None or not msg.layout.dim \
                or not msg.layout.dim[0].label.endswith(run_tag(RUN_ID)) \
                or len(msg.data) < 1 or msg.data[0] != self.INJECT_AT:
            return
        self.injected_at = int(msg.data[0])
        for _, key, values, label in self.messages:
            if not key.endswith("status"):
                self.pubs[key].publish(array_message(values, label))


_examples = [0]


def injected_mid_run(injector, messages) -> bool:
    """Whether the arrays went out mid-run (there were any to send)."""
    arrays = [m for m in messages if not m[1].endswith("status")]
    return not arrays or injector.injected_at == Injector.INJECT_AT


@pytest.mark.serial
@pytest.mark.slow
@settings(max_examples=6, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(messages=st.lists(injection, min_size=1, max_size=12))
def test_arbitrary_messages_at_every_topic_are_counted_and_change_nothing(
        ros_context, ros_executor, messages):
    run_params = params(duration=0.3)
    # A namespace per example: the graph still lists a destroyed node for a while, and two
    # nodes of one name in a namespace are refused as another suite.
    _examples[0] += 1
    namespace = f"/dosc_example{_examples[0]}"
    injector = Injector(ros_context, ros_executor, messages, namespace)
    try:
        outcome = run_in_process(run_params, ros_context, namespace=namespace,
                                 executor=ros_executor, run_id=RUN_ID, before_start=injector)
    finally:
        ros_executor.remove_node(injector.node)
        injector.node.destroy_node()
    assert_equals_simulate(outcome, run_params)
    assert injected_mid_run(injector, messages)
    got = counts(outcome)
    want = {role: {} for role in got}
    # Another run's array on a loop topic never reaches its receiver (the readers are
    # content-filtered on the run id): the recorder's watch sees it if it has a layout
    # label (one without any layout dimension matches no filter: DDS drops it).
    want_seen = {TOPICS[key]: 0 for key in ARRAY_TOPICS}
    for reason, key, _, label in messages:
        if reason == "foreign" and key in ARRAY_TOPICS:
            want_seen[TOPICS[key]] += label is not None
            continue
        receiver = want[RECEIVER[key]]
        receiver[reason] = receiver.get(reason, 0) + 1
    assert outcome.result.extras["foreign_seen"]["by_topic"] == want_seen, messages
    # A loaded machine may make the plant re-send a state (answered as a duplicate): the
    # genuine loop's only refusals. Everything else refused is an injected message, under
    # the reason it was made to break.
    refused = {role: {reason: n for reason, n in c.items() if n and reason != "duplicate"}
               for role, c in got.items()}
    assert refused == want, (got, messages)


def test_the_events_executor_cannot_give_a_callback_the_publisher_gid(ros_context):
    """Why the per-message check is the run id (docs/faults.md): a callback taking
    ``(msg, message_info)``, which would carry ``publisher_gid``, fails under the suite's
    executor (rclpy.experimental.EventsExecutor of the Kilted wheels) on the first message.
    If this starts to pass, the nodes can check each message's publisher GID too."""
    from rclpy.experimental import EventsExecutor

    node = rclpy.create_node("gid_probe", context=ros_context)
    executor = EventsExecutor(context=ros_context)
    try:
        got = []
        node.create_subscription(String, "gid_probe", lambda msg, info: got.append(info), 10)
        pub = node.create_publisher(String, "gid_probe", 10)
        executor.add_node(node)
        assert spin_until(executor, lambda: pub.get_subscription_count() >= 1, 10.0)
        pub.publish(String(data="x"))
        with pytest.raises(SystemError, match="null argument to internal routine"):
            spin_until(executor, lambda: bool(got), 5.0)
        assert not got
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()


# -- the start: a run's plant takes only its own run's start ---------------------------------
def start_senders(context, executor):
    """Another run's supervisor (a recorder of OTHER_RUN: its start names that run) and a
    user's default-QoS ``std_msgs/Empty`` publisher (as ``ros2 topic pub --once``)."""
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Empty

    from dosc_ros.ros.recorder import Recorder

    other = Recorder(3, 300, run_id=OTHER_RUN, context=context, node_name="other_run")
    user = rclpy.create_node("user_start", namespace="/dosc", context=context)
    empty = user.create_publisher(Empty, f"/dosc/{TOPICS['start']}", QoSProfile(depth=10))
    for node in (other, user):
        executor.add_node(node)
    return other, user, empty


def test_a_start_from_another_run_or_a_plain_empty_leaves_a_runs_plant_waiting(
        ros_context, ros_executor):
    """issue 9: the start carried no run id, so another suite's supervisor or a stray
    ``ros2 topic pub`` could start a run's waiting plant. Both are now counted ``foreign``
    and the plant waits for its own run's start."""
    from std_msgs.msg import Empty

    from dosc_ros.nodes.plant_node import PlantNode
    from dosc_ros.ros.executors import spin_for
    from dosc_ros.ros.recorder import Recorder

    plant = PlantNode({**params(), "autostart": False, "run_id": RUN_ID}, context=ros_context)
    own = Recorder(3, 300, run_id=RUN_ID, context=ros_context)
    ros_executor.add_node(plant)
    ros_executor.add_node(own)
    other, user, empty = start_senders(ros_context, ros_executor)
    nodes = (plant, own, other, user)
    try:
        assert spin_until(ros_executor, lambda: all(
            pub.get_subscription_count() >= 1
            for pub in (own.start_pub, other.start_pub, empty)), 10.0)
        assert plant.state == "waiting"
        other.send_start()
        empty.publish(Empty())
        assert spin_until(ros_executor, lambda: plant.counters["foreign"] == 2, 5.0), \
            plant.counters
        spin_for(ros_executor, 0.5)   # a start taken late would show here
        assert plant.state == "waiting"
        own.send_start()   # its own run's supervisor
        assert spin_until(ros_executor, lambda: plant.state == "running", 5.0), plant.state
        assert plant.counters["foreign"] == 2
    finally:
        for node in nodes:
            ros_executor.remove_node(node)
            node.destroy_node()


def test_a_standalone_plant_takes_the_users_empty_start_but_not_a_runs(
        ros_context, ros_executor):
    """A plant without a run id (started by a user, autostart false) starts on the plain
    default-QoS Empty; another run's start, which names that run, is not for it."""
    from std_msgs.msg import Empty

    from dosc_ros.nodes.plant_node import PlantNode
    from dosc_ros.ros.executors import spin_for

    plant = PlantNode({**params(), "autostart": False}, context=ros_context)
    ros_executor.add_node(plant)
    other, user, empty = start_senders(ros_context, ros_executor)
    nodes = (plant, other, user)
    try:
        assert spin_until(ros_executor, lambda: other.start_pub.get_subscription_count() >= 1
                          and empty.get_subscription_count() >= 1, 10.0)
        other.send_start()
        assert spin_until(ros_executor, lambda: plant.counters["foreign"] == 1, 5.0)
        spin_for(ros_executor, 0.5)
        assert plant.state == "waiting"
        empty.publish(Empty())
        assert spin_until(ros_executor, lambda: plant.state == "running", 5.0), plant.state
    finally:
        for node in nodes:
            ros_executor.remove_node(node)
            node.destroy_node()


def test_forged_starts_before_a_runs_own_start_change_nothing(ros_context, ros_executor):
    """In a whole run: another run's start and a plain Empty sent while the plant waits
    are counted ``foreign`` by the plant, it still waits, and the run equals ``simulate``."""
    from std_msgs.msg import Empty

    run_params = params()
    other, user, empty = start_senders(ros_context, ros_executor)
    waiting_after = []

    def forge(nodes):
        plant = nodes[0]
        assert spin_until(ros_executor, lambda: other.start_pub.get_subscription_count() >= 1
                          and empty.get_subscription_count() >= 1, 10.0)
        other.send_start()
        empty.publish(Empty())
        assert spin_until(ros_executor, lambda: plant.counters["foreign"] == 2, 5.0)
        waiting_after.append(plant.state)

    try:
        outcome = run_in_process(run_params, ros_context, executor=ros_executor,
                                 run_id=RUN_ID, before_start=forge)
    finally:
        for node in (other, user):
            ros_executor.remove_node(node)
            node.destroy_node()
    assert waiting_after == ["waiting"]
    assert_equals_simulate(outcome, run_params)
    assert counts(outcome)["plant"]["foreign"] == 2


class _Graph:
    """A node's view of one topic's publishers, as ``name_foreign_publishers`` reads it."""

    def __init__(self, publishers):
        self.publishers = publishers          # [(gid, node_name, node_namespace)]
        self.warnings = []

    def count_publishers(self, name):
        return len(self.publishers)

    def get_publishers_info_by_topic(self, name):
        from types import SimpleNamespace
        return [SimpleNamespace(endpoint_gid=gid, node_name=node, node_namespace=ns)
                for gid, node, ns in self.publishers]

    def get_logger(self):
        from types import SimpleNamespace
        return SimpleNamespace(warning=self.warnings.append)


def test_a_foreign_publisher_is_named_once_its_node_name_is_discovered(monkeypatch):
    """An endpoint can be discovered before its node's name: rmw then calls it
    _NODE_NAME_UNKNOWN_. It is looked at again (not named as unknown, nor forgotten) until
    the name comes, or until NODE_NAME_WAIT has passed."""
    from dosc_ros.ros import base
    own, seen, named = {"plant/state": {b"own"}}, {}, []
    graph = _Graph([(b"own", "plant", "/dosc"),
                    (b"\x01\x02", base.UNKNOWN_NODE_NAME, base.UNKNOWN_NODE_NAME)])
    base.name_foreign_publishers(graph, own, seen, named, "applied")
    assert named == [] and graph.warnings == []
    graph.publishers[1] = (b"\x01\x02", "fault_watch", "/dosc")   # the same count
    base.name_foreign_publishers(graph, own, seen, named, "applied")
    assert named == ["plant/state: /dosc/fault_watch (gid 0102)"]
    assert len(graph.warnings) == 1 and "not applied" in graph.warnings[0]
    base.name_foreign_publishers(graph, own, seen, named, "applied")
    assert len(named) == 1 and len(graph.warnings) == 1              # once
    # A name that never comes: named as it is after NODE_NAME_WAIT.
    graph.publishers.append((b"\x03", base.UNKNOWN_NODE_NAME, base.UNKNOWN_NODE_NAME))
    now = [100.0]
    monkeypatch.setattr(base.time, "monotonic", lambda: now[0])
    base.name_foreign_publishers(graph, own, seen, named, "applied")
    now[0] += base.NODE_NAME_WAIT / 2
    base.name_foreign_publishers(graph, own, seen, named, "applied")
    assert len(named) == 1
    now[0] += base.NODE_NAME_WAIT / 2
    base.name_foreign_publishers(graph, own, seen, named, "applied")
    assert named[1].startswith(f"plant/state: {base.UNKNOWN_NODE_NAME}/") and len(named) == 2
    # One that leaves the graph before its name comes stops being looked for.
    graph.publishers.append((b"\x04", base.UNKNOWN_NODE_NAME, base.UNKNOWN_NODE_NAME))
    base.name_foreign_publishers(graph, own, seen, named, "applied")
    assert set(seen["plant/state"][2]) == {b"\x04"}
    graph.publishers.pop()
    base.name_foreign_publishers(graph, own, seen, named, "applied")
    assert seen["plant/state"][2] == {} and len(named) == 2
