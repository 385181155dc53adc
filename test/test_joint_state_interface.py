"""The external plant's standard interfaces (``plant_interface: joint_state``), node by node.

The controller reads x from ``sensor_msgs/JointState`` (joint by name, fields times scales,
k from the stamp) and refuses what does not fit, naming it; the actuator sends each torque
as a forward command labelled with its sample; both refuse a sample outside the run
(issue 22, item 9) and a lock-step plant that does not step on command.
"""

from __future__ import annotations

import math

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("sensor_msgs.msg")

from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from conftest import TopicProbe, spin_until  # noqa: E402
from dosc_ros.core.actuator import Actuator  # noqa: E402
from dosc_ros.core.builders import (make_controller_from_params,  # noqa: E402
                                    make_deadzone_from_params, make_delay_from_params)
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.parameters import ConfigError, validate  # noqa: E402
from dosc_ros.ros.joint_state import (JOINT_STATE_TOPICS, JointStateMap,  # noqa: E402
                                      StampSampler)
from dosc_ros.ros.messages import MessageError, labels  # noqa: E402
from dosc_ros.ros.qos import command_qos, loop_qos, record_qos  # noqa: E402

pytestmark = pytest.mark.ros

DT = 0.01


def joint_state(k=None, ns=None, name=("arm",), position=(0.5,), velocity=(0.0,),
                effort=(0.0,), dt=DT):
    msg = JointState(name=list(name), position=list(position), velocity=list(velocity),
                     effort=list(effort))
    ns = round(k * dt * 1e9) if ns is None else ns
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10 ** 9)
    return msg


@pytest.fixture
def params():
    return load_suite_params(example_config_path(1), {
        "tau.offset": 0.02, "duration": 0.05, "dt": DT, "eps": [0.05, 0.05],
        "plant_interface": "joint_state", "joint_state.joint": "arm",
        "joint_state.scales": [1.0, 1.0, 2.0]})


# -- the mapping and the stamps (no node) ---------------------------------------------
def test_the_joint_is_chosen_by_name_and_each_field_scaled():
    two = joint_state(0, name=("base", "arm"), position=(9.0, 0.25), velocity=(8.0, -1.5),
                      effort=(7.0, 0.75))
    mapped = JointStateMap("arm", ["position", "velocity", "effort"], [1.0, 1.0, 2.0])
    assert mapped.read(two, "js") == [0.25, -1.5, 1.5]
    assert JointStateMap("", ["effort", "position", "velocity"], [1.0, 1.0, 1.0]).read(
        joint_state(0, effort=(3.0,)), "js") == [3.0, 0.5, 0.0]
    extra = JointStateMap("arm", ["position", "velocity", "extra2"], [1.0, 1.0, -1.0])
    assert extra.read(joint_state(0), "js", [4.0, 5.0]) == [0.5, 0.0, -5.0]


@pytest.mark.parametrize("msg, joint, says", [
    (joint_state(0, name=("elbow",)), "arm", "no joint 'arm'"),
    (joint_state(0, name=("a", "b"), position=(1, 2), velocity=(1, 2), effort=(1, 2)), "",
     "holds 2 joints"),
    (joint_state(0, velocity=(0.0, 1.0)), "arm", "velocity has 2 entries for 1 joints"),
    (joint_state(0, effort=()), "arm", "effort is empty"),
    (joint_state(0, position=(math.nan,)), "arm", "non-finite position nan"),
    (joint_state(0, velocity=(math.inf,)), "arm", "non-finite velocity inf"),
])
def test_a_message_that_does_not_fit_is_refused_naming_what_was_wrong(msg, joint, says):
    with pytest.raises(MessageError, match=says):
        JointStateMap(joint, ["position", "velocity", "effort"], [1.0, 1.0, 1.0]).read(msg, "js")


def test_the_sample_index_comes_from_the_stamp():
    lockstep = StampSampler(0.001, "lockstep")
    assert [lockstep.sample(ns) for ns in (0, 1_000_000, 1_999_999_999 + 1, 7_000_000)] \
        == [0, 1, 2000, 7]
    with pytest.raises(MessageError, match="not a sample time k [*] dt"):
        lockstep.sample(1_500_000)
    realtime = StampSampler(0.01, "realtime")
    origin = 1_766_000_000_123_456_789   # a wall clock's stamp
    assert [realtime.sample(origin + d) for d in (0, 10_000_000, 24_000_000, 26_000_000)] \
        == [0, 1, 2, 3]
    with pytest.raises(MessageError, match="before the first state"):
        realtime.sample(origin - 1)


def test_the_joint_state_parameters_and_their_rules(params):
    assert validate(params)["joint_state.fields"] == ["position", "velocity", "effort"]
    for change, says in (({"joint_state.fields": ["position", "velocity"]}, "n = 3 entries"),
                         ({"joint_state.fields": ["position", "speed", "effort"]}, "'speed'"),
                         ({"joint_state.fields": ["position", "extra1", "extra1"]}, "repeats"),
                         ({"joint_state.fields": ["position", 2, "effort"]}, "list of strings"),
                         ({"joint_state.scales": [1.0, 0.0, 1.0]}, "nonzero"),
                         ({"plant_interface": "gazebo"}, "unknown option")):
        with pytest.raises(ConfigError, match=says):
            validate({**params, **change})


def test_string_array_parameters_are_declared_and_set_from_the_command_line(ros_context,
                                                                            params):
    from dosc_ros.nodes.controller_node import ControllerNode

    node = ControllerNode(params, context=ros_context, cli_args=[
        "--ros-args", "-p", "joint_state.fields:=[position, velocity, extra1]"])
    try:
        assert node.params["joint_state.fields"] == ["position", "velocity", "extra1"]
        assert node.get_parameter("joint_state.fields").value == ["position", "velocity",
                                                                  "extra1"]
        assert node.extra_sub is not None   # extra1: the further joint_states/extra topic
    finally:
        node.destroy_node()
    with pytest.raises(ConfigError, match="joint_state.fields"):
        ControllerNode(params, context=ros_context,
                       cli_args=["--ros-args", "-p", "joint_state.fields:=[position, torque, "
                                                     "effort]"])


# -- the controller -----------------------------------------------------------------
def _controller(params, ros_context, ros_executor, extra=False):
    from dosc_ros.nodes.controller_node import ControllerNode

    controller = ControllerNode(params, context=ros_context)
    ros_executor.add_node(controller)
    probe = TopicProbe(ros_context, ros_executor)
    states = probe.node.create_publisher(JointState, JOINT_STATE_TOPICS["joint_states"],
                                         loop_qos())
    probe.listen("command", command_qos())
    probe.got["seen"] = []
    probe.node.create_subscription(Float64MultiArray, JOINT_STATE_TOPICS["seen_state"],
                                   probe.got["seen"].append, record_qos())
    if extra:
        probe.extra = probe.node.create_publisher(Float64MultiArray,
                                                  JOINT_STATE_TOPICS["extra"], loop_qos())
    assert probe.matched(states)
    assert spin_until(ros_executor, lambda: not controller.unmatched_links(), 10)
    return controller, probe, states


def test_the_controller_commands_from_the_mapped_state_and_counts_what_it_refuses(
        ros_context, ros_executor, params):
    controller, probe, states = _controller(params, ros_context, ros_executor)
    bad = [joint_state(0, name=("elbow",)), joint_state(0, velocity=(0.0, 1.0)),
           joint_state(0, position=(math.nan,))]
    for msg in bad:
        states.publish(msg)
    assert spin_until(ros_executor, lambda: controller.counters.get("joint_state") == 3)
    assert probe.got["command"] == []
    states.publish(joint_state(0, position=(0.5,), velocity=(0.1,), effort=(0.25,)))
    states.publish(joint_state(1, position=(0.49,), velocity=(0.2,), effort=(0.5,)))
    assert probe.wait("command", 2) and probe.wait("seen", 2)
    core = make_controller_from_params(params)
    want = [core.command(0.0, [0.5, 0.1, 0.5]).v]
    core.advance(DT)
    want.append(core.command(DT, [0.49, 0.2, 1.0]).v)
    assert [list(m.data) for m in probe.got["command"]] == [[0.0, 0.0, want[0]],
                                                           [1.0, DT, want[1]]]
    assert labels(probe.got["seen"][1]) == ["k", "t", "x1", "x2", "x3"]
    assert list(probe.got["seen"][1].data) == [1.0, DT, 0.49, 0.2, 1.0]
    states.publish(joint_state(1, position=(0.49,), velocity=(0.2,), effort=(0.5,)))
    assert spin_until(ros_executor, lambda: controller.counters["duplicate"] == 1)
    assert probe.wait("command", 3) and probe.got["command"][2].data[2] == want[1]   # cached


def test_a_state_after_the_last_sample_is_refused_and_counted(ros_context, ros_executor,
                                                              params):
    """Issue 22, item 9: N = 5 samples (0..4); a state for k = 5 (what a plant publishes
    after the last torque) is refused as ``index``, never answered."""
    controller, probe, states = _controller(params, ros_context, ros_executor)
    for k in range(5):
        states.publish(joint_state(k))
        assert probe.wait("command", k + 1), k
    assert spin_until(ros_executor, lambda: controller.state == "finished")
    states.publish(joint_state(5))
    states.publish(joint_state(2000))
    assert spin_until(ros_executor, lambda: controller.counters["index"] == 2)
    assert len(probe.got["command"]) == 5


def test_lockstep_refuses_a_plant_whose_stamps_are_not_sample_times(ros_context, ros_executor,
                                                                    params):
    controller, probe, states = _controller(params, ros_context, ros_executor)
    states.publish(joint_state(ns=1_766_000_000_123_456_789))   # a wall clock's stamp
    assert spin_until(ros_executor, lambda: controller.state == "refused")
    assert "lock-step needs a plant that steps on command" in controller.diagnosis
    assert "not a sample time k * dt" in controller.diagnosis
    states.publish(joint_state(0))
    assert spin_until(ros_executor, lambda: controller.counters["after_end"] == 1)
    assert probe.got["command"] == []


def test_lockstep_refuses_a_plant_that_skips_a_sample(ros_context, ros_executor, params):
    controller, probe, states = _controller(params, ros_context, ros_executor)
    states.publish(joint_state(0))
    assert probe.wait("command", 1)
    states.publish(joint_state(2))
    assert spin_until(ros_executor, lambda: controller.state == "refused")
    assert "state k = 2 came after state 0" in controller.diagnosis


# -- the actuator -----------------------------------------------------------------
def _actuator(params, ros_context, ros_executor):
    from dosc_ros.nodes.actuator_node import ActuatorNode

    actuator = ActuatorNode(params, context=ros_context)
    ros_executor.add_node(actuator)
    probe = TopicProbe(ros_context, ros_executor)
    commands = probe.publisher("command", command_qos())
    states = probe.node.create_publisher(JointState, JOINT_STATE_TOPICS["joint_states"],
                                         loop_qos())
    probe.got["forward"] = []
    probe.node.create_subscription(Float64MultiArray, JOINT_STATE_TOPICS["forward_command"],
                                   probe.got["forward"].append, command_qos())
    probe.listen("torque", loop_qos())
    assert probe.matched(commands) and probe.matched(states)
    assert spin_until(ros_executor, lambda: not actuator.unmatched_links(), 10)
    return actuator, probe, commands, states


def test_the_actuator_sends_each_torque_as_a_forward_command_labelled_with_its_sample(
        ros_context, ros_executor, params):
    actuator, probe, commands, _ = _actuator(params, ros_context, ros_executor)
    core = Actuator(make_deadzone_from_params(params), make_delay_from_params(params))
    vs = [3.0, -4.0, 5.0, 6.0]
    for k, v in enumerate(vs):
        probe.send(commands, [k, k * DT, v])
        assert probe.wait("forward", k + 1), k
    want = [core.apply(k * DT, v) for k, v in enumerate(vs)]
    got = probe.got["forward"]
    assert [list(m.data) for m in got] == [[u] for u in want]
    assert [m.layout.dim[0].label for m in got] == ["k=0", "k=1", "k=2", "k=3"]
    assert probe.wait("torque", 4)   # its own labelled topic, for the record, still
    assert [m.data[2] for m in probe.got["torque"]] == want
    probe.send(commands, [3, 3 * DT, 6.0])   # a repeat: the same torque again, from the cache
    assert probe.wait("forward", 5) and list(got[4].data) == [want[3]]
    assert got[4].layout.dim[0].label == "k=3"


def test_the_actuator_refuses_a_command_after_the_last_sample(ros_context, ros_executor,
                                                              params):
    """Issue 22, item 9: the actuator died with KeyError: 2000 on the command of k = N."""
    actuator, probe, commands, _ = _actuator(params, ros_context, ros_executor)
    for k in range(5):
        probe.send(commands, [k, k * DT, 1.0])
    assert probe.wait("forward", 5)
    probe.send(commands, [5, 5 * DT, 1.0])
    probe.send(commands, [2000, 2000 * DT, 1.0])
    assert spin_until(ros_executor, lambda: actuator.counters["index"] == 2)
    assert len(probe.got["forward"]) == 5 and actuator.state == "finished"


def test_the_suite_actuator_refuses_a_command_after_the_last_sample(ros_context, ros_executor):
    """The same with the suite's own plant interface and a release ahead (the crash's
    set-up: ``released[j]`` of a sample past the run)."""
    from dosc_ros.nodes.actuator_node import ActuatorNode

    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 0.005})
    actuator = ActuatorNode(params, context=ros_context)
    ros_executor.add_node(actuator)
    probe = TopicProbe(ros_context, ros_executor)
    commands = probe.publisher("command", command_qos())
    probe.listen("torque", loop_qos())
    assert probe.matched(commands)
    assert spin_until(ros_executor, lambda: not actuator.unmatched_links(), 10)
    for k in range(6):   # N = 5: k = 5 is past the run
        probe.send(commands, [k, k * 0.001, 1.0])
    assert spin_until(ros_executor, lambda: actuator.counters["index"] == 1)
    assert actuator.state == "finished"


def test_lockstep_actuator_refuses_a_plant_that_steps_without_its_command(
        ros_context, ros_executor, params):
    actuator, probe, commands, states = _actuator(params, ros_context, ros_executor)
    states.publish(joint_state(0))
    probe.send(commands, [0, 0.0, 1.0])
    assert probe.wait("forward", 1)
    states.publish(joint_state(1))   # after torque 0: right
    states.publish(joint_state(2))   # before torque 1: the plant did not wait
    assert spin_until(ros_executor, lambda: actuator.state == "refused")
    assert "state k = 2 came before the command for sample 1" in actuator.refusal


# -- the command line ---------------------------------------------------------------
@pytest.mark.parametrize("args, says", [
    ([], "start it yourself and run --nodes actuator,controller"),
    (["--nodes", "controller"], "got --nodes controller"),
    (["--nodes", "actuator,controller", "--ros-args", "-p", "dt:=0.1"], "-r FROM:=TO pairs"),
    (["--nodes", "actuator,controller", "--ros-args", "-r", "__ns:=/x"], "--namespace"),
])
def test_run_refuses_an_external_plant_set_up_it_cannot_drive(tmp_path, capsys, args, says):
    from dosc_ros.cli import main

    config = tmp_path / "arm.yaml"
    config.write_text("/**:\n  ros__parameters:\n    plant_interface: joint_state\n")
    assert main(["run", "--config", str(config), "--out", str(tmp_path / "out"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0]
    assert not (tmp_path / "out").exists()


def test_a_higher_state_comes_from_joint_states_extra(ros_context, ros_executor, params):
    params = {**params, "joint_state.fields": ["position", "velocity", "extra1"],
              "joint_state.scales": [1.0, 1.0, 3.0]}
    controller, probe, states = _controller(params, ros_context, ros_executor, extra=True)
    extra = probe.extra
    states.publish(joint_state(0))   # no extra yet: refused, named
    assert spin_until(ros_executor, lambda: controller.counters.get("joint_state") == 1)
    probe.send(extra, [0.25])
    assert spin_until(ros_executor, lambda: controller._extra == [0.25])
    states.publish(joint_state(0))
    assert probe.wait("seen", 1)
    assert list(probe.got["seen"][0].data) == [0.0, 0.0, 0.5, 0.0, 0.75]


def test_realtime_actuator_watchdog_sends_zero_forward_commands_to_a_silent_controller(
        ros_context, ros_executor, params):
    import time

    params = {**params, "mode": "realtime", "watchdog_timeout": 0.2, "duration": 10.0}
    actuator, probe, commands, states = _actuator(params, ros_context, ros_executor)
    origin = time.time_ns()
    states.publish(joint_state(ns=origin))
    probe.send(commands, [0, 0.0, 5.0])
    assert probe.wait("forward", 1)
    assert spin_until(ros_executor, lambda: False, 0.4) is False   # no command for 0.4 s
    states.publish(joint_state(ns=origin + 50_000_000))   # sample 5 of the plant's clock
    assert spin_until(ros_executor, lambda: actuator.state == "safe_stop")
    assert probe.wait("forward", 2)
    assert list(probe.got["forward"][-1].data) == [0.0]
    assert probe.got["forward"][-1].layout.dim[0].label == "k=5"


def test_simulate_refuses_an_external_plant_it_has_no_model_of(tmp_path, capsys):
    from pathlib import Path

    from dosc_ros.cli import main

    config = Path(__file__).resolve().parents[1] / "config" / "joint_state_arm.yaml"
    assert main(["simulate", "--config", str(config), "--out",
                 str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "simulate has no model of" in err[0]


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_suite_plant_refuses_a_torque_after_the_last_sample(ros_context, ros_executor,
                                                                mode):
    from dosc_ros.nodes.plant_node import PlantNode

    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 0.005,
                                                        "mode": mode})
    plant = PlantNode({**params, "autostart": False, "retry_period": 30.0},
                      context=ros_context)
    ros_executor.add_node(plant)
    probe = TopicProbe(ros_context, ros_executor)
    torque = probe.publisher("torque", loop_qos())
    assert probe.matched(torque)
    for k in (5, 2000):   # N = 5 samples, 0..4
        probe.send(torque, [k, k * 0.001, 0.7])
    assert spin_until(ros_executor, lambda: plant.counters["index"] == 2)
