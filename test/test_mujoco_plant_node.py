"""The MuJoCo plant node: JointState out, effort commands in, both protocols of CONTRACT A.

Each node runs in-process on a private context and executor; every wait is bounded.
"""

from __future__ import annotations

import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("mujoco")

from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

from conftest import spin_until  # noqa: E402
from dosc_ros.core.config import load_suite_params  # noqa: E402
from dosc_ros.core.parameters import ConfigError  # noqa: E402
from dosc_ros.mujoco_plant import from_params  # noqa: E402

pytestmark = pytest.mark.ros

DISTURBED = {"disturbance.source": "parameters", "disturbance.amplitudes": [0.2, 0.3],
             "disturbance.frequencies": [2.0, 1.0], "disturbance.phases": [0.0, math.pi / 2],
             "disturbance.channels": [2.0, 3.0]}


def _params(**changes):
    return load_suite_params(None, {"x0": [0.1, 0.0, 0.0], "duration": 0.2, "dt": 0.001,
                                    "retry_period": 30.0, **DISTURBED, **changes})


def _command(u: float, k: int | None = None) -> Float64MultiArray:
    msg = Float64MultiArray(data=[u])
    if k is not None:
        msg.layout.dim = [MultiArrayDimension(label=f"k={k}", size=1, stride=1)]
    return msg


class Answerer:
    """A stand-in for the suite's actuator: answers each new JointState with a command."""

    def __init__(self, context, executor, answer=True):
        from rosgraph_msgs.msg import Clock
        self.node = rclpy.create_node("answerer", namespace="/dosc", context=context)
        executor.add_node(self.node)
        self.states, self.clocks, self.sent = [], [], []
        self.answer = answer
        self.pub = self.node.create_publisher(Float64MultiArray, "effort_controller/commands",
                                              10)
        self.node.create_subscription(JointState, "joint_states", self.on_state, 10)
        self.node.create_subscription(Clock, "/clock", self.clocks.append, 10)

    @staticmethod
    def effort(k: int) -> float:
        return 3.0 * math.sin(0.05 * k) + 0.5

    def on_state(self, msg):
        self.states.append(msg)
        k = round(msg.header.stamp.sec * 1000 + msg.header.stamp.nanosec * 1e-6)
        if self.answer and k == len(self.sent):
            self.sent.append(self.effort(k))
            self.pub.publish(_command(self.sent[-1], k))


def test_lockstep_node_equals_the_adapter_bit_for_bit(ros_context, ros_executor):
    from dosc_ros.nodes.mujoco_plant_node import MujocoPlantNode
    params = _params()
    node = MujocoPlantNode(params, context=ros_context)
    ros_executor.add_node(node)
    probe = Answerer(ros_context, ros_executor)
    assert spin_until(ros_executor, lambda: node.command_sub.get_publisher_count() >= 1, 10)
    # Until the answerer has matched, state 0 may be lost: the test publishes it again
    # as the retry timer would (its period is 30 s here).
    assert spin_until(ros_executor, lambda: node.state_pub.get_subscription_count() >= 1, 10)
    node.publish_state()
    assert spin_until(ros_executor, lambda: node.finished, 30)
    assert node.k == 200 and node.refused == {"length": 0, "not_finite": 0, "other_sample": 0}

    plant = from_params(params)
    x = plant.x0
    expected = [plant.sim.joint_state()]
    for k, u in enumerate(probe.sent):
        x = plant.step(k * 0.001, x, u, 0.001)
        expected.append(plant.sim.joint_state())
    seen = {}
    for msg in probe.states:
        stamp = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
        seen[stamp] = (msg.position[0], msg.velocity[0], msg.effort[0])
        assert list(msg.name) == ["shoulder"]
    assert sorted(seen) == [k * 10 ** 6 for k in range(200)]     # stamps k dt; state N kept
    assert [seen[k * 10 ** 6] for k in range(200)] == expected[:200]
    assert len(probe.sent) == 200
    clock_stamps = {c.clock.sec * 10 ** 9 + c.clock.nanosec for c in probe.clocks}
    assert clock_stamps == set(seen)


def test_lockstep_node_refuses_bad_and_foreign_commands(ros_context, ros_executor):
    from dosc_ros.nodes.mujoco_plant_node import MujocoPlantNode
    node = MujocoPlantNode(_params(retry_period=0.05), context=ros_context)
    ros_executor.add_node(node)
    probe = Answerer(ros_context, ros_executor, answer=False)
    assert spin_until(ros_executor, lambda: node.command_sub.get_publisher_count() >= 1, 10)
    # No command: the plant re-publishes state 0 (same stamp) every retry_period.
    assert spin_until(ros_executor, lambda: len(probe.states) >= 3, 10)
    assert {(m.header.stamp.sec, m.header.stamp.nanosec) for m in probe.states} == {(0, 0)}
    bad = [Float64MultiArray(data=[1.0, 2.0]), _command(float("nan"), 0), _command(1.0, 5)]
    for msg in bad:
        probe.pub.publish(msg)
    assert spin_until(ros_executor, lambda: sum(node.refused.values()) == 3, 10)
    assert node.refused == {"length": 1, "not_finite": 1, "other_sample": 1} and node.k == 0
    probe.pub.publish(_command(1.0))         # unlabelled: for the current sample
    assert spin_until(ros_executor, lambda: node.k == 1, 10)


@pytest.mark.serial
def test_realtime_node_steps_on_its_timer_and_holds_the_newest_command(ros_context,
                                                                       ros_executor):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from dosc_ros.nodes.mujoco_plant_node import MujocoPlantNode
    node = MujocoPlantNode(_params(mode="realtime", dt=0.01, duration=2.0),
                           context=ros_context)
    ros_executor.add_node(node)
    probe = Answerer(ros_context, ros_executor, answer=False)
    diagnostics = []
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    # It steps once a command answers state 0 (the loop is closed).
    assert spin_until(ros_executor, lambda: probe.states and
                      node.command_sub.get_publisher_count() >= 1, 10)
    assert node.k == 0 and not node.stepping
    probe.pub.publish(_command(2.0))
    assert spin_until(ros_executor, lambda: node.k >= 50, 20)
    # The machine stalls the node's process for 0.3 s (30 periods): the plant's time
    # falls behind the wall clock and it says so; it does not jump ahead.
    time.sleep(0.3)
    assert spin_until(ros_executor, lambda: node.finished, 20)
    assert node.k == 200 and node.commands == 1 and node.u_held == 2.0
    assert node.done      # unlabelled commands: it cannot wait for an answer to its last state
    assert probe.states[-1].effort[0] > 0.0          # the held command drove the motor
    stamps = [m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec for m in probe.states]
    # Each state is stamped with the plant's own time k dt, k = 0..N-1, one per step.
    assert sorted(set(stamps)) == [k * 10 ** 7 for k in range(200)]
    assert stamps == sorted(stamps)
    assert node.missed >= 25 and node.lag_s >= 0.25
    assert node.realtime_factor < 0.95
    assert spin_until(ros_executor, lambda: any(
        a.status[0].values and dict((v.key, v.value) for v in a.status[0].values).get(
            "state") == "finished" for a in diagnostics), 5)
    final = [a.status[0] for a in diagnostics][-1]
    values = {v.key: v.value for v in final.values}
    assert final.level == DiagnosticStatus.WARN and "missed" in final.message
    assert int(values["missed"]) == node.missed and values["k"] == "200"


def test_realtime_node_waits_for_the_answer_to_its_last_state(ros_context, ros_executor):
    """Labelled commands: it may exit once the command for sample N - 1 came; without it,
    it re-sends its last state every retry_period for silence_timeout s."""
    from dosc_ros.nodes.mujoco_plant_node import MujocoPlantNode
    params = _params(mode="realtime", duration=0.02, retry_period=0.05, silence_timeout=0.5)
    for answered, done_by_answer in ((range(20), True), (range(15), False)):
        node = MujocoPlantNode(params, context=ros_context, node_name=f"plant{len(answered)}")
        ros_executor.add_node(node)
        probe = Answerer(ros_context, ros_executor)
        probe.effort = lambda k, answered=answered: 1.0 if k in answered else math.nan
        try:
            assert spin_until(ros_executor, lambda: node.finished, 20)
            assert node.k == 20 and node.diverged is None
            if done_by_answer:
                assert spin_until(ros_executor, lambda: node.done, 0.4)   # < silence_timeout
                assert node._held_label == 19 and min(node.command_ages) >= 0
            else:
                repeats = node.repeats
                assert not node.done
                assert spin_until(ros_executor, lambda: node.done, 5)
                assert node.repeats > repeats     # its last state again, while it waited
                assert node.refused["not_finite"] >= 1
        finally:
            ros_executor.remove_node(probe.node)
            ros_executor.remove_node(node)
            probe.node.destroy_node()
            node.destroy_node()


def test_a_model_it_cannot_serve_is_refused_at_start(ros_context, tmp_path):
    from dosc_ros.nodes.mujoco_plant_node import MujocoPlantNode
    path = tmp_path / "passive.xml"
    path.write_text("""<mujoco><worldbody><body><joint name="j" type="hinge"/>
      <inertial pos="0 0 -1" mass="1" diaginertia="0.1 0.1 0.1"/></body></worldbody></mujoco>""")
    with pytest.raises(ConfigError, match="mujoco.model: the model has no actuator"):
        MujocoPlantNode(_params(**{"mujoco.model": str(path)}), context=ros_context)
