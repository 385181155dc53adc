"""The composed suite: the plant, actuator and controller nodes in one process, one executor.

``dosc-ros run --composed`` starts this one process instead of three (as a ROS 2 component
container would hold the three nodes): the nodes, their parameters, topics and records
are the same, and lock-step gives ``simulate``'s numbers as the separate processes do.
Between nodes of one process Fast DDS delivers a message without a transport or a
wake-up of another process, so the loop is faster (``docs/ros.md``); what it gives up is
isolation: one node's crash ends all three, and they share one core's worth of Python.
Separate processes stay the default. It starts and stops as each node's own process does
(:func:`dosc_ros.ros.node_main.run_node`): ``--help``, exit 0 with no traceback on SIGINT or
SIGTERM.
"""

from __future__ import annotations

import sys

from ..ros.node_main import run_node
from .actuator_node import ActuatorNode
from .controller_node import ControllerNode
from .plant_node import PlantNode

NODE_CLASSES = (PlantNode, ActuatorNode, ControllerNode)


def main(argv=None) -> int:
    """``suite_node [--ros-args ...]``: build the three nodes, spin them until SIGINT / SIGTERM."""
    return run_node(NODE_CLASSES, argv, process="suite")


if __name__ == "__main__":
    sys.exit(main())
