"""Bad messages: each node refuses, counts and logs (throttled) what breaks its topic's rules.

Every node is built in-process on the test's private context and ``ROS_DOMAIN_ID``
and fed hand-made messages by a probe node; every wait is bounded. The cases
(issue 5, "Bad messages"): a message of the wrong length, one with a non-finite
value, one whose sample index (its time stamp, ``t = k dt``) is older than the
last accepted one, a duplicate of one already applied, and one whose ``t`` does
not match its ``k``. What a node did is checked against the core fed only the
accepted inputs, with exact float equality: the node must do precisely the
core's arithmetic, so any trace of a rejected input shows as a difference.
"""

from __future__ import annotations

import array
import math
import warnings

import pytest

rclpy = pytest.importorskip("rclpy")

from std_msgs.msg import Empty, Float64MultiArray, String  # noqa: E402

from conftest import TopicProbe, spin_until  # noqa: E402
from dosc_ros.core.actuator import Actuator  # noqa: E402
from dosc_ros.core.builders import (make_controller_from_params,  # noqa: E402
                                    make_deadzone_from_params, make_delay_from_params,
                                    make_plant_from_params)
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.ros.messages import TORQUE_FIELDS  # noqa: E402
from dosc_ros.ros.qos import (command_qos, loop_qos, record_qos, start_qos,  # noqa: E402
                              status_qos)

pytestmark = pytest.mark.ros
NAN, INF = float("nan"), float("inf")
DT = 0.001


@pytest.fixture
def params():
    # tau = 0: the actuator releases D(v(t)) at once, so a command that slipped
    # through would show in the very next torque.
    return load_suite_params(example_config_path(1), {"tau.offset": 0.0, "duration": 0.05})


class FakeLogger:
    """Stands in for a node's logger to count what it writes."""

    def __init__(self):
        self.warnings, self.errors, self.infos = [], [], []

    def warning(self, text, *args, **kwargs):
        self.warnings.append(text)

    def error(self, text, *args, **kwargs):
        self.errors.append(text)

    def info(self, text, *args, **kwargs):
        self.infos.append(text)


def counts_published(probe, key, node, expected) -> bool:
    """Whether ``<role>/status`` came to carry ``expected`` counters (republished on change)."""
    return spin_until(probe.executor,
                      lambda: probe.last_status(key).get("counters") == expected
                      and node.counters == expected, 5.0)


def test_plant_never_integrates_a_rejected_torque(ros_context, ros_executor, params):
    from dosc_ros.nodes.plant_node import PlantNode

    plant = PlantNode({**params, "autostart": False, "retry_period": 30.0,
                       "silence_timeout": 30.0}, context=ros_context)
    ros_executor.add_node(plant)
    probe = TopicProbe(ros_context, ros_executor, "fault_probe", wait_for_match=True)
    probe.listen("state", loop_qos())
    probe.listen("applied", record_qos())
    probe.listen("plant_status", status_qos(), String)
    torque = probe.publisher("torque", loop_qos())
    start = probe.publisher("start", start_qos(), Empty)
    assert spin_until(ros_executor, lambda: plant.state_pub.get_subscription_count() >= 1, 10)
    start.publish(Empty())
    assert probe.wait("state", 1)

    accepted = [0.7, -0.4, 1.3]          # u of samples 0, 1, 2
    bad = [
        [0, 0.0, 5.0, 0, 2.5, 0.5],       # length (6 values for 3: the old torque layout)
        [0, 0.0],                         # length (2 values)
        [0, 0.0, NAN],                    # non-finite u
        [0, INF, 5.0],                    # non-finite t
        [0, 0.0005, 5.0],                 # t does not match k
        [0.5, 0.0, 5.0],                  # k is not a sample index
    ]
    for values in bad:
        probe.send(torque, values)
    probe.send(torque, [0, 0.0, accepted[0]])
    assert probe.wait("state", 2)
    probe.send(torque, [1, DT, accepted[1]])
    assert probe.wait("state", 3)
    probe.send(torque, [1, DT, 5.0])    # a duplicate of the last applied sample
    probe.send(torque, [0, 0.0, 5.0])   # older than the last accepted one
    probe.send(torque, [2, 2 * DT, accepted[2]])
    assert probe.wait("state", 4) and probe.wait("applied", 3)
    spin_until(ros_executor, lambda: False, 0.3)   # let any wrongly accepted step show

    core = make_plant_from_params(params)
    x = list(core.x0)
    expected = [[0.0, 0.0, *x, 0.0]]
    for k, u in enumerate(accepted):
        x = core.step(k * DT, x, u, DT)
        expected.append([k + 1.0, (k + 1) * DT, *x, u])   # u: what it applied over k
    assert [list(m.data) for m in probe.got["state"]] == expected
    assert [m.data[-1] for m in probe.got["applied"]] == accepted
    assert plant.k == 3
    want = {**plant.counters, "length": 2, "non_finite": 2, "time": 1, "duplicate": 1,
            "stale": 1, "index": 1}
    assert counts_published(probe, "plant_status", plant, want), \
        (plant.counters, probe.last_status("plant_status"))


def test_actuator_never_applies_a_rejected_command(ros_context, ros_executor, params):
    from dosc_ros.nodes.actuator_node import ActuatorNode

    actuator = ActuatorNode(params, context=ros_context)
    ros_executor.add_node(actuator)
    probe = TopicProbe(ros_context, ros_executor, "fault_probe", wait_for_match=True)
    probe.listen("torque", loop_qos())
    probe.listen("actuator_status", status_qos(), String)
    command = probe.publisher("command", command_qos())
    assert spin_until(ros_executor,
                      lambda: actuator.torque_pub.get_subscription_count() >= 1, 10)

    accepted = [3.0, -4.5, 6.0]
    probe.send(command, [0, 0.0, accepted[0]])
    assert probe.wait("torque", 1)
    for values in ([1, DT], [1, DT, 3.0, 4.0], [1, DT, NAN], [1, DT, -INF],
                   [1, 0.0015, 8.0], [1.5, DT, 8.0], [-1, -DT, 8.0]):
        probe.send(command, values)
    probe.send(command, [1, DT, accepted[1]])
    assert probe.wait("torque", 2)
    probe.send(command, [1, DT, 50.0])     # duplicate: answered from the cache, not applied
    assert probe.wait("torque", 3)
    probe.send(command, [0, 0.0, 50.0])    # older than the last accepted command
    probe.send(command, [2, 2 * DT, accepted[2]])
    assert probe.wait("torque", 4)
    spin_until(ros_executor, lambda: False, 0.3)

    reference = Actuator(make_deadzone_from_params(params), make_delay_from_params(params))
    rows = [[k, k * DT, reference.apply(k * DT, v)] for k, v in enumerate(accepted)]
    assert [list(m.data) for m in probe.got["torque"]] == [rows[0], rows[1], rows[1], rows[2]]
    assert rows[1][2] != 0.0 and rows[2][2] != 0.0, "the dead-zone must pass these commands"
    # [1.5, ...] is a fractional index and [-1, ...] a negative one: both "index".
    want = {**actuator.counters, "length": 2, "index": 2, "non_finite": 2, "time": 1,
            "duplicate": 1, "stale": 1}
    assert counts_published(probe, "actuator_status", actuator, want), \
        (actuator.counters, probe.last_status("actuator_status"))


def test_controller_never_uses_a_rejected_state(ros_context, ros_executor, params):
    from dosc_ros.nodes.controller_node import ControllerNode

    controller = ControllerNode(params, context=ros_context)
    ros_executor.add_node(controller)
    probe = TopicProbe(ros_context, ros_executor, "fault_probe", wait_for_match=True)
    probe.listen("command", command_qos())
    probe.listen("internals", record_qos())
    probe.listen("controller_status", status_qos(), String)
    state = probe.publisher("state", loop_qos())
    assert spin_until(ros_executor, lambda: controller.command_pub.get_subscription_count() >= 1
                      and controller.internals_pub.get_subscription_count() >= 1, 10)

    x = [[0.5, 0.0, 0.0], [0.49, 0.02, -0.1], [0.48, 0.03, -0.3]]
    probe.send(state, [0, 0.0, *x[0], 0.0])
    assert probe.wait("command", 1)
    for values in ([1, DT, 0.4, 0.0, 0.0], [1, DT, 0.4, 0.0, 0.0, 0.0, 0.0],
                   [1, DT, NAN, 0.0, 0.0, 0.0], [1, DT, 0.4, INF, 0.0, 0.0],
                   [1, 0.0, *x[1], 0.0]):
        probe.send(state, values)
    probe.send(state, [1, DT, *x[1], 0.0])
    assert probe.wait("command", 2)
    probe.send(state, [1, DT, 9.0, 9.0, 9.0, 0.0])   # duplicate: answered from the cache
    assert probe.wait("command", 3)
    # Older than the last accepted state: stale, answered with its command from the cache
    # (the plant's retry re-sends its recent states), the controller not advanced again.
    probe.send(state, [0, 0.0, 9.0, 9.0, 9.0, 0.0])
    assert probe.wait("command", 4)
    probe.send(state, [2, 2 * DT, *x[2], 0.0])
    assert probe.wait("command", 5) and probe.wait("internals", 3)
    spin_until(ros_executor, lambda: False, 0.3)

    core = make_controller_from_params(params)
    v = [core.update(k * DT, xk, DT).v for k, xk in enumerate(x)]
    assert [list(m.data) for m in probe.got["command"]] == [
        [0, 0.0, v[0]], [1, DT, v[1]], [1, DT, v[1]], [0, 0.0, v[0]], [2, 2 * DT, v[2]]]
    assert len(probe.got["internals"]) == 3
    want = {**controller.counters, "length": 2, "non_finite": 2, "time": 1, "duplicate": 1,
            "stale": 1}
    assert counts_published(probe, "controller_status", controller, want), \
        (controller.counters, probe.last_status("controller_status"))


def _answering_controller(ros_context, ros_executor, params, core=None):
    """A controller node (on ``core`` if given) that has answered state 0 from a probe.

    Returns ``(node, probe, state publisher)``; the probe records commands and statuses.
    """
    from dosc_ros.nodes.controller_node import ControllerNode

    controller = ControllerNode(params, context=ros_context, controller=core)
    ros_executor.add_node(controller)
    probe = TopicProbe(ros_context, ros_executor, "fault_probe", wait_for_match=True)
    probe.listen("command", command_qos())
    probe.listen("controller_status", status_qos(), String)
    state = probe.publisher("state", loop_qos())
    assert spin_until(ros_executor,
                      lambda: controller.command_pub.get_subscription_count() >= 1, 10)
    probe.send(state, [0, 0.0, 0.5, 0.0, 0.0, 0.0])
    assert probe.wait("command", 1)
    return controller, probe, state


def test_controller_never_emits_a_non_finite_command(ros_context, ros_executor, params):
    """A finite but huge state (|x| = 1e308) overflows the control law to v = -inf."""
    controller, probe, state = _answering_controller(ros_context, ros_executor, params)
    with warnings.catch_warnings():      # numpy warns of the overflow it makes
        warnings.simplefilter("ignore", RuntimeWarning)
        probe.send(state, [1, DT, 1e308, 1e308, 1e308, 0.0])
        assert spin_until(ros_executor,
                          lambda: probe.last_status("controller_status").get("state")
                          == "diverged", 5.0)
    probe.send(state, [2, 2 * DT, 0.5, 0.0, 0.0, 0.0])   # after the end: refused
    spin_until(ros_executor, lambda: False, 0.3)
    assert len(probe.got["command"]) == 1
    assert all(math.isfinite(value) for m in probe.got["command"] for value in m.data)
    status = probe.last_status("controller_status")
    assert status["diverged_at"] == DT and "not finite" in status["diagnosis"]
    assert controller.counters["after_end"] == 1


def test_an_overflow_inside_the_controller_is_reported_as_a_divergence(
        ros_context, ros_executor, params):
    """A control law that raises OverflowError (the oracle's exp(-x3)) does not kill the
    node: it reports diverged with the reason, as the simulator does, and sends nothing."""
    class Overflowing:
        def __init__(self, inner):
            self._inner = inner

        def __getattr__(self, name):
            return getattr(self._inner, name)

        def command(self, t, x):
            if t > 0.0:
                raise OverflowError("math range error")
            return self._inner.command(t, x)

    controller, probe, state = _answering_controller(
        ros_context, ros_executor, params, Overflowing(make_controller_from_params(params)))
    try:
        probe.send(state, [1, DT, 0.5, 0.0, 0.0, 0.0])
        assert spin_until(ros_executor, lambda: probe.last_status("controller_status")
                          .get("state") == "diverged", 5.0)
        status = probe.last_status("controller_status")
        assert status["diverged_at"] == DT
        assert status["diagnosis"] == (f"controller computation overflowed at t = {DT:g} "
                                       "(math range error)")
        assert len(probe.got["command"]) == 1
    finally:
        ros_executor.remove_node(controller)
        controller.destroy_node()


@pytest.mark.parametrize("role", ["plant", "actuator", "controller"])
def test_rejections_are_logged_throttled(ros_context, params, role):
    """Fifty bad messages in a burst: every one counted, one warning logged per period."""
    from dosc_ros.nodes.actuator_node import ActuatorNode
    from dosc_ros.nodes.controller_node import ControllerNode
    from dosc_ros.nodes.plant_node import PlantNode

    cls = {"plant": PlantNode, "actuator": ActuatorNode, "controller": ControllerNode}[role]
    node = cls({**params, "autostart": False}, context=ros_context)
    try:
        logger = FakeLogger()
        node.get_logger = lambda: logger
        callback = {"plant": "on_torque", "actuator": "on_command",
                    "controller": "on_state"}[role]
        msg = Float64MultiArray()
        msg.data = array.array("d", [0.0])       # wrong length for every topic
        for _ in range(50):
            getattr(node, callback)(msg)
        assert node.counters["length"] == 50
        assert len(logger.warnings) == 1 and "length, 1 so far" in logger.warnings[0]
        assert "expected" in logger.warnings[0], "the log says what is wrong"
        size = {"plant": len(TORQUE_FIELDS), "actuator": 3, "controller": 6}[role]
        msg.data = array.array("d", [NAN] * size)   # another reason: its own throttle
        getattr(node, callback)(msg)
        assert len(logger.warnings) == 2
    finally:
        node.destroy_node()
