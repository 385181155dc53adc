"""Lock-step recovers from one lost message on each link (issue 22 item 4).

A node's loop publisher is wrapped (in the test only) by one that drops the first message
of one sample index and passes every other: the plant's state, the controller's command,
the actuator's torque, or one of each. The plant's retry re-sends its recent states, the
controller answers from its cache of commands, the actuator with the torques it released
since the repeated command, each node taking each sample index once: the run finishes
and equals ``simulate`` bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy")

from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.simulator import simulate  # noqa: E402
from dosc_ros.nodes.actuator_node import ActuatorNode  # noqa: E402
from dosc_ros.nodes.controller_node import ControllerNode  # noqa: E402
from dosc_ros.nodes.inprocess import run_in_process  # noqa: E402
from dosc_ros.nodes.plant_node import PlantNode  # noqa: E402
from dosc_ros.ros.messages import decode_array  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: link -> (role, the node's publisher attribute, its class)
LINKS = {"state": ("plant", "state_pub", PlantNode),
         "command": ("controller", "command_pub", ControllerNode),
         "torque": ("actuator", "torque_pub", ActuatorNode)}


class DropOnce:
    """Stands for a publisher: drops the first message of sample ``k``, passes the rest."""

    def __init__(self, publisher, k: int):
        self.publisher, self.k, self.dropped = publisher, k, 0

    def publish(self, raw):
        if not self.dropped and decode_array(raw, "test")[0] == self.k:
            self.dropped += 1
            return
        self.publisher.publish(raw)

    def __getattr__(self, name):
        return getattr(self.publisher, name)


def dropping(node_class, attribute: str, k: int, dropped: list):
    """``node_class`` whose ``attribute`` publisher loses the first message of sample k
    (wrapped once configure has made it: the nodes are lifecycle nodes)."""
    class Dropping(node_class):
        def configure(self):
            super().configure()
            setattr(self, attribute, DropOnce(getattr(self, attribute), k))
            dropped.append(getattr(self, attribute))
    return Dropping


@pytest.mark.parametrize("tau, links", [
    (0.1, {"state": 120}), (0.1, {"command": 150}), (0.1, {"torque": 180}),
    (0.1, {"state": 100, "command": 200, "torque": 300}),
    (0.0, {"state": 100, "command": 200, "torque": 300}),
])
def test_one_lost_message_per_link_is_made_good_and_the_run_equals_simulate(
        ros_context, ros_executor, tau, links):
    params = load_suite_params(example_config_path(1), {
        "tau.offset": tau, "duration": 0.5, "retry_period": 0.2, "silence_timeout": 5.0})
    dropped = []
    classes = {LINKS[link][0]: dropping(LINKS[link][2], LINKS[link][1], k, dropped)
               for link, k in links.items()}
    outcome = run_in_process(params, ros_context, executor=ros_executor, node_classes=classes)
    assert [pub.dropped for pub in dropped] == [1] * len(links), "each link lost one message"
    assert outcome.state == "finished", outcome.fault
    assert outcome.plant_status["repeats"] >= 1, "the loss was made good by the plant's retry"
    got, want = outcome.result.trajectory, simulate(params).trajectory
    assert got.columns == want.columns
    assert np.array_equal(got.data, want.data), np.max(np.abs(got.data - want.data))
