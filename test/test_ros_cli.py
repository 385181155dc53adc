"""The suite as the ros2 command line sees it (issue 13).

- ``ros2 topic pub --once /dosc/plant/start std_msgs/msg/Empty "{}"`` (a default-QoS,
  volatile writer) starts a plant run;
- every reader of the three nodes matches a default-QoS writer and every writer of
  the suite a default-QoS reader (``ros2 topic echo``), in both modes, checked by
  the middleware's own matching (each endpoint's matched count, incompatible-QoS
  events), the profiles read back with ``get_*_info_by_topic``;
- ``ros2 param set /dosc/controller use_sim_time true`` and integers for a float array
  (``k "[25, 30, 40]"``) are taken through the parameter services;
- ``plant_node --help`` (each executable, and the composed ``suite_node``) prints the
  usage and exits 0;
- the status ``k`` follows the run, and controller and actuator end ``finished``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from std_msgs.msg import Empty, String  # noqa: E402

from conftest import spin_until  # noqa: E402
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.ros.messages import TOPICS  # noqa: E402

pytestmark = pytest.mark.ros
DEFAULT_QOS = QoSProfile(depth=10)   # what ros2 topic pub / echo use by default


def suite_params(mode="lockstep", **extra):
    return load_suite_params(example_config_path(2), {
        "duration": 0.2, "mode": mode, "autostart": False, **extra})


def node_classes():
    from dosc_ros.nodes.actuator_node import ActuatorNode
    from dosc_ros.nodes.controller_node import ControllerNode
    from dosc_ros.nodes.plant_node import PlantNode
    return {"plant": PlantNode, "actuator": ActuatorNode, "controller": ControllerNode}


def suite_endpoints(node):
    """(publishers, subscriptions) of ``node`` on the suite's topics (not rosout etc.)."""
    def ours(endpoint):
        return endpoint.topic_name.startswith("/dosc/") or endpoint.topic_name == "/clock"
    return ([p for p in node.publishers if ours(p)],
            [s for s in node.subscriptions if ours(s)])


def test_a_default_qos_start_message_starts_the_plant(ros_context, ros_executor):
    plant = node_classes()["plant"](suite_params(), context=ros_context)
    probe = rclpy.create_node("cli_pub", namespace="/dosc", context=ros_context)
    for node in (plant, probe):
        ros_executor.add_node(node)
    try:
        start = probe.create_publisher(Empty, "/dosc/plant/start", DEFAULT_QOS)
        assert spin_until(ros_executor, lambda: start.get_subscription_count() >= 1, 10.0)
        assert plant.state == "waiting"
        start.publish(Empty())
        assert spin_until(ros_executor, lambda: plant.state == "running", 5.0), plant.state
    finally:
        for node in (plant, probe):
            ros_executor.remove_node(node)
            node.destroy_node()


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_every_endpoint_matches_a_default_qos_peer(ros_context, ros_executor, mode):
    """Each node alone with a probe: a default writer per reader, a default reader per writer."""
    from dosc_ros.ros.recorder import Recorder

    params = suite_params(mode)
    report, refused = [], []
    for role, cls in [*node_classes().items(), ("recorder", None)]:
        node = cls(params, context=ros_context) if cls else \
            Recorder(params["n"], 10, mode, context=ros_context)
        probe = rclpy.create_node(f"default_peer_{role}", namespace="/dosc",
                                  context=ros_context)
        incompatible = []
        for n in (node, probe):
            ros_executor.add_node(n)
        try:
            publishers, subscriptions = suite_endpoints(node)
            assert publishers or subscriptions
            peers = []
            for sub in subscriptions:
                events = PublisherEventCallbacks(incompatible_qos=lambda e, t=sub.topic_name:
                                                 incompatible.append(("pub", t, e)))
                peers.append((sub, probe.create_publisher(sub.msg_type, sub.topic_name,
                                                          DEFAULT_QOS,
                                                          event_callbacks=events)))
            for pub in publishers:
                events = SubscriptionEventCallbacks(incompatible_qos=lambda e, t=pub.topic_name:
                                                    incompatible.append(("sub", t, e)))
                peers.append((pub, probe.create_subscription(pub.msg_type, pub.topic_name,
                                                             lambda m: None, DEFAULT_QOS,
                                                             event_callbacks=events)))

            def matched(endpoint):
                return (endpoint.get_subscription_count() if endpoint in publishers
                        else endpoint.get_publisher_count()) >= 1

            expected_refusals = set()
            if role == "recorder":
                # By design (ros/qos.py): the recorder's readers are TRANSIENT_LOCAL.
                expected_refusals = {s.topic_name for s in subscriptions}
            wanted = [e for e, _ in peers if e.topic_name not in expected_refusals]
            spin_until(ros_executor, lambda: all(matched(e) for e in wanted)
                       and len(incompatible) >= len(expected_refusals), 10.0)
            for endpoint, _ in peers:
                kind = "writer" if endpoint in publishers else "reader"
                infos = (probe.get_publishers_info_by_topic(endpoint.topic_name)
                         if kind == "writer" else
                         probe.get_subscriptions_info_by_topic(endpoint.topic_name))
                mine = [i for i in infos if i.node_name == node.get_name()]
                profile = mine[0].qos_profile if mine else None
                report.append(f"{mode} {role} {kind} {endpoint.topic_name}: "
                              f"{'matched' if matched(endpoint) else 'NOT matched'} "
                              f"({profile.reliability.name if profile else '?'}, "
                              f"{profile.durability.name if profile else '?'})")
                if not matched(endpoint):
                    refused.append((role, endpoint.topic_name))
            assert {t for r, t in refused if r == role} == expected_refusals, report
            assert {t for _, t, _ in incompatible} == expected_refusals, incompatible
        finally:
            for n in (node, probe):
                ros_executor.remove_node(n)
                n.destroy_node()
    print("\n".join(report))


def test_recorder_readers_take_the_nodes_transient_local_writers(ros_context, ros_executor):
    from dosc_ros.ros.recorder import Recorder
    rec = Recorder(3, 10, context=ros_context)
    probe = rclpy.create_node("tl_peer", namespace="/dosc", context=ros_context)
    for n in (rec, probe):
        ros_executor.add_node(n)
    try:
        _, subs = suite_endpoints(rec)
        for sub in subs:
            probe.create_publisher(sub.msg_type, sub.topic_name, QoSProfile(
                depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        assert spin_until(ros_executor, lambda: all(s.get_publisher_count() >= 1
                                                    for s in subs), 10.0)
    finally:
        for n in (rec, probe):
            ros_executor.remove_node(n)
            n.destroy_node()


def set_through_service(executor, probe, node_name, parameter):
    from rclpy.parameter_client import AsyncParameterClient
    client = AsyncParameterClient(probe, node_name)
    assert spin_until(executor, client.services_are_ready, 10.0)
    future = client.set_parameters([parameter])
    assert spin_until(executor, future.done, 10.0)
    return future.result().results[0]


def test_use_sim_time_and_integer_gains_are_set_live(ros_context, ros_executor):
    from rclpy.parameter import Parameter

    controller = node_classes()["controller"](suite_params(), context=ros_context)
    probe = rclpy.create_node("param_cli", context=ros_context)
    for n in (controller, probe):
        ros_executor.add_node(n)
    try:
        name = "/dosc/controller"
        result = set_through_service(ros_executor, probe, name,
                                     Parameter("use_sim_time", Parameter.Type.BOOL, True))
        assert result.successful, result.reason
        assert controller.get_parameter("use_sim_time").value is True
        assert controller._pending is None   # not a suite parameter: nothing queued
        # ros2 param set ... k "[25, 30, 40]" sends an INTEGER_ARRAY.
        result = set_through_service(ros_executor, probe, name, Parameter(
            "k", Parameter.Type.INTEGER_ARRAY, [25, 30, 40]))
        assert result.successful, result.reason
        assert list(controller.get_parameter("k").value) == [25.0, 30.0, 40.0]
        assert controller._pending == {"k": [25.0, 30.0, 40.0]}
        # A list mixing integers and floats comes from ros2 param set as a string: taken.
        result = set_through_service(ros_executor, probe, name, Parameter(
            "k", Parameter.Type.STRING, "[26, 30.5, 40]"))
        assert result.successful, result.reason
        assert list(controller.get_parameter("k").value) == [26.0, 30.5, 40.0]
        # Any other string is still refused, with rclpy's reason.
        result = set_through_service(ros_executor, probe, name, Parameter(
            "k", Parameter.Type.STRING, "fast"))
        assert not result.successful and result.reason
        # A rule still refuses a bad integer array, naming the parameter.
        result = set_through_service(ros_executor, probe, name, Parameter(
            "k", Parameter.Type.INTEGER_ARRAY, [25, -30, 40]))
        assert not result.successful and "k" in result.reason, result.reason
    finally:
        for n in (controller, probe):
            ros_executor.remove_node(n)
            n.destroy_node()


@pytest.mark.parametrize("role", ["plant", "actuator"])
def test_use_sim_time_is_set_live_on_the_other_nodes(ros_context, ros_executor, role):
    from rclpy.parameter import Parameter

    node = node_classes()[role](suite_params(), context=ros_context)
    probe = rclpy.create_node("param_cli", context=ros_context)
    for n in (node, probe):
        ros_executor.add_node(n)
    try:
        result = set_through_service(ros_executor, probe, f"/dosc/{role}",
                                     Parameter("use_sim_time", Parameter.Type.BOOL, True))
        assert result.successful, result.reason
        assert node.get_parameter("use_sim_time").value is True
    finally:
        for n in (node, probe):
            ros_executor.remove_node(n)
            n.destroy_node()


def test_start_up_with_integer_gains_says_write_floats(ros_context):
    from dosc_ros.core.parameters import ConfigError
    cls = node_classes()["controller"]
    with pytest.raises(ConfigError, match=r"write floats: \[20.0, 10.0, 10.0\]|write floats"):
        cls(suite_params(), context=ros_context,
            cli_args=["--ros-args", "-p", "k:=[25, 30, 40]"])


@pytest.mark.parametrize("role", ["plant", "actuator", "controller"])
def test_node_help_prints_usage_and_exits(role):
    done = subprocess.run([sys.executable, "-m", f"dosc_ros.nodes.{role}_node", "--help"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: {role}_node")
    assert " dt (double" in done.stdout


def test_composed_suite_help_prints_every_nodes_parameters_and_exits():
    done = subprocess.run([sys.executable, "-m", "dosc_ros.nodes.suite_node", "--help"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: suite_node")
    assert " dt (double, read-only while running, nodes: plant, actuator, controller" \
        in done.stdout
    assert ", nodes: controller," in done.stdout and ", nodes: plant," in done.stdout


def test_status_k_follows_the_run_and_every_node_ends_finished(ros_context, ros_executor):
    """A 10 s lock-step run in process (long enough for a few 0.25 s status periods):
    statuses while running carry growing k."""
    from dosc_ros.nodes.inprocess import run_in_process

    seen = {role: [] for role in ("plant", "actuator", "controller")}
    probe = rclpy.create_node("status_watch", namespace="/dosc", context=ros_context)
    for role in seen:
        probe.create_subscription(String, TOPICS[f"{role}_status"],
                                  lambda m, r=role: seen[r].append(json.loads(m.data)),
                                  DEFAULT_QOS)
    ros_executor.add_node(probe)
    try:
        params = load_suite_params(example_config_path(2), {"tau.offset": 0.0,
                                                            "tau.amplitude": 0.0,
                                                            "duration": 10.0})
        outcome = run_in_process(params, ros_context, executor=ros_executor)
        assert outcome.state == "finished"
        spin_until(ros_executor, lambda: all(s and s[-1]["state"] == "finished"
                                             for s in seen.values()), 5.0)
        steps = 10000
        for role, statuses in seen.items():
            running = [s["k"] for s in statuses if s["state"] == "running"]
            assert any(0 < k < steps - 1 for k in running), (role, running)
            assert running == sorted(running), (role, running)
            assert statuses[-1]["state"] == "finished", (role, statuses[-1])
        assert seen["controller"][-1]["k"] == steps - 1
        assert seen["actuator"][-1]["k"] == steps - 1
        assert seen["plant"][-1]["k"] == steps
    finally:
        ros_executor.remove_node(probe)
        probe.destroy_node()


def test_the_composed_suite_and_the_param_tool_in_process(capsys):
    # The same entry points as the subprocess tests above, in this process.
    from dosc_ros.nodes import suite_node
    from dosc_ros.ros.tools import parse_value

    try:
        status = suite_node.main(["suite_node", "--help"])   # argv as sys.argv
    except SystemExit as exc:
        status = exc.code
    assert status in (0, None)
    assert capsys.readouterr().out.startswith("usage: suite_node")
    assert parse_value("[25, 30, 40]") == [25, 30, 40] and parse_value("0.5") == 0.5
    with pytest.raises(ValueError, match=r"value '\[1, 2' is not valid YAML: "):
        parse_value("[1, 2")
