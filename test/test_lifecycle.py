"""Issue 23 item 4: the suite nodes are lifecycle (managed) nodes.

Each node is built directly (private context, the test's executor) with ``managed`` true
and walked through its transitions by the standard lifecycle services, called as
``ros2 lifecycle get|list|set`` call them (ros2lifecycle's api: default service QoS,
``<node>/get_state``, ``<node>/get_available_transitions``, then ``<node>/change_state``
with the transition found there); every wait is bounded and every node destroyed in a
``finally``.
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from conftest import TopicProbe, spin_until  # noqa: E402
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.parameters import ConfigError  # noqa: E402
from dosc_ros.ros.messages import TOPICS  # noqa: E402
from dosc_ros.ros.qos import command_qos, loop_qos, status_qos  # noqa: E402

pytestmark = pytest.mark.ros

WAIT = 10.0


@pytest.fixture
def params():
    return load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 0.05})


def node_class(role: str):
    from dosc_ros.nodes.actuator_node import ActuatorNode
    from dosc_ros.nodes.controller_node import ControllerNode
    from dosc_ros.nodes.plant_node import PlantNode

    return {"plant": PlantNode, "actuator": ActuatorNode, "controller": ControllerNode}[role]


class LifecycleCli:
    """``ros2 lifecycle get|list|set`` as ros2lifecycle's api calls them, from a node of
    its own (default QoS clients), spun on the test's executor with bounded waits."""

    def __init__(self, context, executor):
        self.node = rclpy.create_node("lifecycle_cli", context=context)
        executor.add_node(self.node)
        self.executor = executor

    def _call(self, srv_type, service: str, request):
        client = self.node.create_client(srv_type, service)
        try:
            assert spin_until(self.executor, client.service_is_ready, WAIT), service
            future = client.call_async(request)
            assert spin_until(self.executor, future.done, WAIT), f"{service}: no answer"
            return future.result()
        finally:
            self.node.destroy_client(client)

    def get(self, name: str) -> str:
        return self._call(GetState, f"{name}/get_state",
                          GetState.Request()).current_state.label

    def list(self, name: str) -> dict:
        """Transition label -> its ``lifecycle_msgs/Transition`` (id and label)."""
        answer = self._call(GetAvailableTransitions, f"{name}/get_available_transitions",
                            GetAvailableTransitions.Request())
        return {item.transition.label: item.transition for item in answer.available_transitions}

    def set(self, name: str, label: str) -> bool:
        """``ros2 lifecycle set``: the transition of that label among the available ones."""
        transitions = self.list(name)
        assert label in transitions, (label, sorted(transitions))
        request = ChangeState.Request(transition=transitions[label])
        return self._call(ChangeState, f"{name}/change_state", request).success


class StatusWatch:
    """The newest ``<role>/status`` body of each role (transient local: late joiners too)."""

    def __init__(self, probe: TopicProbe):
        self.body = {}
        for role in ("plant", "actuator", "controller"):
            probe.node.create_subscription(
                String, TOPICS[f"{role}_status"],
                lambda msg, role=role: self.body.__setitem__(role, json.loads(msg.data)),
                status_qos())

    def says(self, role: str, executor, **fields) -> bool:
        return spin_until(executor, lambda: all(
            (self.body.get(role) or {}).get(k) == v for k, v in fields.items()), WAIT)


RUN_STATE = {"plant": "waiting", "actuator": "running", "controller": "running"}


@pytest.mark.parametrize("role", ["plant", "actuator", "controller"])
def test_a_managed_node_walks_every_transition_through_the_lifecycle_services(
        role, params, ros_context, ros_executor, tmp_path):
    name = f"/dosc/{role}"
    node = node_class(role)({**params, "managed": True, "autostart": False,
                             "record_dir": str(tmp_path)}, context=ros_context)
    ros_executor.add_node(node)
    probe = TopicProbe(ros_context, ros_executor)
    cli = LifecycleCli(ros_context, ros_executor)
    watch = StatusWatch(probe)
    output = {"plant": TOPICS["state"], "actuator": TOPICS["torque"],
              "controller": TOPICS["command"]}[role]
    try:
        assert cli.get(name) == "unconfigured"
        assert watch.says(role, ros_executor, lifecycle="unconfigured", state="ready")
        assert sorted(cli.list(name)) == ["configure", "shutdown"]
        assert node.count_publishers(f"/dosc/{output}") == 0   # nothing made yet

        assert cli.set(name, "configure")
        assert cli.get(name) == "inactive"
        assert watch.says(role, ros_executor, lifecycle="inactive", state="ready",
                          lifecycle_error=None)
        assert node.count_publishers(f"/dosc/{output}") == 1
        assert node.record_writers()   # its record files, open

        assert cli.set(name, "activate")
        assert cli.get(name) == "active"
        assert watch.says(role, ros_executor, lifecycle="active", state=RUN_STATE[role])

        assert cli.set(name, "deactivate")
        assert cli.get(name) == "inactive"
        assert watch.says(role, ros_executor, lifecycle="inactive", state="stopped")

        # A stopped run does not start again on activate (cleanup and configure do).
        assert cli.set(name, "activate")
        assert watch.says(role, ros_executor, lifecycle="active", state="stopped")
        assert cli.set(name, "deactivate")

        assert cli.set(name, "cleanup")
        assert cli.get(name) == "unconfigured"
        assert watch.says(role, ros_executor, lifecycle="unconfigured", state="ready")
        assert node.count_publishers(f"/dosc/{output}") == 0   # what configure made is gone

        assert cli.set(name, "configure")   # ready for a new run
        assert watch.says(role, ros_executor, lifecycle="inactive", state="ready")
        assert node.count_publishers(f"/dosc/{output}") == 1

        assert cli.set(name, "shutdown")
        assert cli.get(name) == "finalized"
        assert watch.says(role, ros_executor, lifecycle="finalized")
        assert cli.list(name) == {}
    finally:
        for each in (cli.node, probe.node, node):
            ros_executor.remove_node(each)
            each.destroy_node()


def test_deactivating_the_actuator_sends_zero_torque_then_none(params, ros_context,
                                                              ros_executor):
    """The safe stop: after command 0's torque (no delay: one torque a command) the next
    sample's torque is zero; a command after it gets no torque (refused, after_end)."""
    actuator = node_class("actuator")({**params, "tau.offset": 0.0, "managed": True},
                                      context=ros_context)
    ros_executor.add_node(actuator)
    probe = TopicProbe(ros_context, ros_executor)
    probe.listen("torque", loop_qos())
    cli = LifecycleCli(ros_context, ros_executor)
    try:
        assert cli.set("/dosc/actuator", "configure")
        assert cli.set("/dosc/actuator", "activate")
        command = probe.publisher("command", command_qos())
        assert probe.matched(command)
        assert spin_until(ros_executor,
                          lambda: actuator.torque_pub.get_subscription_count() >= 1, WAIT)
        probe.send(command, [0, 0.0, 5.0])
        assert probe.wait("torque", 1)
        assert list(probe.got["torque"][0].data)[:3] == [0.0, 0.0, 3.0]   # D(5) = 5 - 2

        assert cli.set("/dosc/actuator", "deactivate")
        assert probe.wait("torque", 2)
        assert list(probe.got["torque"][1].data)[:3] == [1.0, 0.001, 0.0]
        assert actuator.state == "stopped" and actuator.last_status["zero_torques"] == 1

        count = len(probe.got["torque"])
        probe.send(command, [1, 0.001, 0.5])
        assert spin_until(ros_executor, lambda: actuator.counters["after_end"] == 1, WAIT)
        assert len(probe.got["torque"]) == count
    finally:
        for each in (cli.node, probe.node, actuator):
            ros_executor.remove_node(each)
            each.destroy_node()


def test_deactivated_the_plant_stops_integrating_and_the_controller_stops_commanding(
        params, ros_context, ros_executor):
    """The other two safe stops: after deactivate a torque moves the plant no more and a
    state gets no command; each is refused and counted (after_end)."""
    from std_msgs.msg import Empty

    from dosc_ros.ros.qos import start_qos

    plant = node_class("plant")({**params, "autostart": False, "retry_period": 30.0},
                                context=ros_context)
    controller = node_class("controller")(params, context=ros_context)
    probe = TopicProbe(ros_context, ros_executor)
    nodes = [plant, controller, probe.node]
    for node in (plant, controller):
        ros_executor.add_node(node)
    try:
        probe.listen("state", loop_qos())
        probe.listen("command", command_qos())
        torque = probe.publisher("torque", loop_qos())
        state = probe.publisher("state", loop_qos())
        start = probe.publisher("start", start_qos(), Empty)
        assert probe.matched(torque) and probe.matched(start) and probe.matched(state, 2)
        assert spin_until(ros_executor, lambda: plant.state_pub.get_subscription_count() >= 2
                          and controller.command_pub.get_subscription_count() >= 1, WAIT)
        start.publish(Empty())
        assert probe.wait("state", 1) and probe.wait("command", 1)   # state 0, answered
        assert plant.state == "running"

        plant.trigger_deactivate()
        controller.trigger_deactivate()
        assert plant.last_status["state"] == "stopped"
        assert plant.last_status["diagnosis"] == "deactivated at sample 0 (lifecycle)"
        probe.send(torque, [0, 0.0, 0.7])
        probe.send(state, [0, 0.0, 0.5, 0.0, 0.0, 0.0])
        assert spin_until(ros_executor, lambda: plant.counters["after_end"] == 1
                          and controller.counters["after_end"] == 1, WAIT)
        assert plant.k == 0 and len(probe.got["command"]) == 1
        assert all(m.data[0] == 0.0 for m in probe.got["state"])   # no state 1 came
    finally:
        for node in nodes:
            ros_executor.remove_node(node)
            node.destroy_node()


def test_a_bad_parameter_fails_configure_with_the_reason_and_the_node_answers(
        params, ros_context, ros_executor):
    """dt = 0 passes the declaration (the range is inclusive) and breaks the rule dt > 0:
    configure fails, the node stays unconfigured with the reason in its status, keeps
    answering its services and shuts down."""
    from dosc_ros.ros.lifecycle import LifecycleError, bring_up

    plant = node_class("plant")({**params, "dt": 0.0, "managed": True},
                                context=ros_context)
    ros_executor.add_node(plant)
    probe = TopicProbe(ros_context, ros_executor)
    watch = StatusWatch(probe)
    cli = LifecycleCli(ros_context, ros_executor)
    try:
        began = time.monotonic()
        assert not cli.set("/dosc/plant", "configure")
        assert cli.get("/dosc/plant") == "unconfigured"
        assert time.monotonic() - began < WAIT
        assert watch.says("plant", ros_executor, lifecycle="unconfigured")
        assert "configure failed: dt" in watch.body["plant"]["lifecycle_error"]
        assert plant.count_publishers(f"/dosc/{TOPICS['state']}") == 0

        # The driver dosc-ros run uses names the node, the transition and the reason.
        with pytest.raises(LifecycleError) as refused:
            bring_up(probe.node, ros_executor, ["/dosc/plant"], WAIT,
                     reason_of=lambda _name: watch.body["plant"].get("lifecycle_error"))
        assert "/dosc/plant refused the configure transition: configure failed: dt" \
            in str(refused.value)

        assert cli.set("/dosc/plant", "shutdown")
        assert cli.get("/dosc/plant") == "finalized"
    finally:
        for each in (cli.node, probe.node, plant):
            ros_executor.remove_node(each)
            each.destroy_node()


def test_an_error_inside_a_transition_ends_in_finalized_with_the_reason(
        params, ros_context, ros_executor):
    """Not a bad parameter but a fault (here: building the controller raises): the node
    goes through ErrorProcessing to finalized, with the reason in its status."""
    from dosc_ros.nodes.controller_node import ControllerNode

    class Broken(ControllerNode):
        def configure(self):
            raise RuntimeError("the controller could not be built")

    controller = Broken({**params, "managed": True}, context=ros_context)
    ros_executor.add_node(controller)
    probe = TopicProbe(ros_context, ros_executor)
    watch = StatusWatch(probe)
    cli = LifecycleCli(ros_context, ros_executor)
    try:
        assert not cli.set("/dosc/controller", "configure")
        assert cli.get("/dosc/controller") == "finalized"
        assert watch.says("controller", ros_executor, lifecycle="finalized",
                          lifecycle_error="configure failed: RuntimeError: the controller "
                                          "could not be built")
        assert controller.errored   # through ErrorProcessing: its process would exit 1
    finally:
        for each in (cli.node, probe.node, controller):
            ros_executor.remove_node(each)
            each.destroy_node()


def test_a_node_not_managed_brings_itself_up_or_raises_the_bad_parameter(
        params, ros_context, ros_executor):
    from dosc_ros.ros.lifecycle import LifecycleClient

    controller = node_class("controller")(params, context=ros_context)
    ros_executor.add_node(controller)
    cli = LifecycleCli(ros_context, ros_executor)
    try:
        assert cli.get("/dosc/controller") == "active"
        assert controller.last_status["lifecycle"] == "active"
        # The same through the suite's own client (dosc_ros.ros.lifecycle).
        client = LifecycleClient(cli.node, ros_executor, "/dosc/controller")
        assert client.get_state(WAIT) == "active"
        assert sorted(client.available_transitions(WAIT)) == ["deactivate", "shutdown"]
        assert client.change_state("deactivate", WAIT) and client.get_state(WAIT) == "inactive"
        client.destroy()
        with pytest.raises(ConfigError, match="dt"):
            node_class("plant")({**params, "dt": 0.0}, context=ros_context,
                                node_name="bad_plant")
    finally:
        for each in (cli.node, controller):
            ros_executor.remove_node(each)
            each.destroy_node()


@pytest.mark.slow
def test_a_managed_node_process_waits_for_its_manager_and_ends_at_shutdown(
        ros_context, ros_executor, tmp_path):
    """A node started by hand with ``managed:=true``: unconfigured until ``ros2 lifecycle
    set``; the shutdown transition ends its process with exit 0."""
    cli = LifecycleCli(ros_context, ros_executor)
    proc = subprocess.Popen([sys.executable, "-m", "dosc_ros.nodes.actuator_node",
                             "--ros-args", "-p", "managed:=true"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert cli.get("/dosc/actuator") == "unconfigured"
        assert cli.set("/dosc/actuator", "configure")
        assert cli.set("/dosc/actuator", "activate")
        assert cli.get("/dosc/actuator") == "active"
        assert cli.set("/dosc/actuator", "shutdown")
        assert proc.wait(timeout=WAIT) == 0
        out = proc.stdout.read()
        assert "Traceback" not in out, out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=WAIT)
        ros_executor.remove_node(cli.node)
        cli.node.destroy_node()


def test_a_node_deactivated_during_a_run_ends_it_as_stopped(params, ros_context):
    """The supervisor names the deactivated node instead of waiting for a stall."""
    from dosc_ros.nodes.inprocess import run_in_process

    def deactivate_controller(nodes):
        (controller,) = [node for node in nodes if node.get_name() == "controller"]
        controller.trigger_deactivate()

    began = time.monotonic()
    outcome = run_in_process({**params, "duration": 1.0}, ros_context,
                             before_start=deactivate_controller)
    assert outcome.state == "stopped"
    assert outcome.fault.startswith("the controller node was deactivated (lifecycle state "
                                    "inactive)"), outcome.fault
    assert time.monotonic() - began < params["silence_timeout"]   # no stall wait


def test_a_fault_in_a_transition_ends_the_node_process_with_1_and_the_reason(
        ros_domain, capsys):
    """run_node (a node's main()) with a node whose configure fails by a fault: it exits 1
    at once with the reason, started by hand (managed false)."""
    from dosc_ros.nodes.actuator_node import ActuatorNode
    from dosc_ros.ros.node_main import run_node

    class Broken(ActuatorNode):
        def configure(self):
            raise RuntimeError("the delay line could not be built")

    began = time.monotonic()
    assert run_node(Broken, ["actuator_node"]) == 1
    assert time.monotonic() - began < WAIT
    assert "Broken: fatal: RuntimeError: configure failed: RuntimeError: the delay line " \
        "could not be built" in capsys.readouterr().err


def own_segments() -> set[str]:
    """The Fast DDS participant segments (``/dev/shm/fastdds_<guid>``) this process maps."""
    with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
        paths = {line.split(None, 5)[-1].strip() for line in maps}
    return {path for path in paths if path.startswith("/dev/shm/fastdds_")
            and "port" not in path and not path.endswith("(deleted)")}


def test_a_destroyed_node_releases_its_participant_without_the_garbage_collector(
        ros_context):
    """destroy_node takes the lifecycle state machine (which holds the rcl node) with it:
    the DDS participant, and its shared memory, go at once, not when the collector frees
    the node. Under ``gc.freeze()`` (``dosc-ros run``'s ``gc`` scheduling) a node in a
    reference cycle was never freed, and each node process left its segments at exit."""
    from dosc_ros.ros.managed import ManagedNode

    before = own_segments()
    gc.disable()
    try:
        node = ManagedNode("participant_probe", context=ros_context)
        node.create_timer(60.0, lambda: node)    # a cycle only the collector would free
        made = own_segments() - before
        assert made, "the node's participant mapped no shared-memory segment"
        node.destroy_node()
        assert not [path for path in made if os.path.exists(path)]
    finally:
        gc.enable()
