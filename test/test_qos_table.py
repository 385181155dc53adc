"""The QoS table of ``docs/ros.md`` is what the suite puts on the wire (issue 25, item 2).

The table is :func:`dosc_ros.ros.qos.qos_table` (generated from the code) and must appear
in the doc as it is; a live suite (the three nodes and ``run``'s recorder, in each mode)
must offer exactly those profiles, as ``get_publishers_info_by_topic`` (what ``ros2 topic
info -v`` prints) reports them; every topic the nodes publish is in the table; and every
profile in it is compatible with a default-QoS reader (``ros2 topic echo``).
"""

from __future__ import annotations

from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.qos import (HistoryPolicy, QoSCompatibility, QoSProfile,  # noqa: E402
                       qos_check_compatible)

from conftest import spin_until  # noqa: E402
from dosc_ros.core.config import example_config_path, load_suite_params, node_params  # noqa
from dosc_ros.ros.qos import WRITERS, describe, qos_table, writer_profiles  # noqa: E402

pytestmark = pytest.mark.ros
DOC = Path(__file__).resolve().parents[1] / "docs" / "ros.md"
#: rclpy's own topics, which every node publishes.
RCLPY_TOPICS = {"/rosout", "/parameter_events"}


def absolute(topic: str) -> str:
    return topic if topic.startswith("/") else f"/dosc/{topic}"


def test_the_doc_holds_the_table_the_code_makes():
    assert qos_table() in DOC.read_text(encoding="utf-8")


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_every_profile_is_compatible_with_a_default_reader(mode):
    for topic, profile in writer_profiles(mode).items():
        compatibility, reason = qos_check_compatible(profile, QoSProfile(depth=10))
        # A WARNING only says a policy both leave at the middleware's default (liveliness,
        # deadline) cannot be judged here; the live test in test_ros_cli.py matches them.
        assert compatibility == QoSCompatibility.OK or (
            compatibility == QoSCompatibility.WARNING and "system_default" in reason
            and "ERROR" not in reason), (topic, reason)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_live_suite_offers_the_tables_profiles(ros_context, ros_executor, mode):
    from dosc_ros.nodes.actuator_node import ActuatorNode
    from dosc_ros.nodes.controller_node import ControllerNode
    from dosc_ros.nodes.plant_node import PlantNode
    from dosc_ros.ros.recorder import Recorder

    params = load_suite_params(example_config_path(1), {"duration": 0.2, "mode": mode,
                                                        "autostart": False})
    nodes = [cls(node_params(params, role), context=ros_context) for role, cls in
             (("plant", PlantNode), ("actuator", ActuatorNode),
              ("controller", ControllerNode))]
    recorders = [Recorder(params["n"], 10, mode, dt=params["dt"], run_id=run_id,
                          context=ros_context, node_name=name)
                 for name, run_id in (("recorder", "0123abcd0123abcd"), ("user_recorder", ""))]
    probe = rclpy.create_node("qos_probe", context=ros_context)
    everything = [*nodes, *recorders, probe]
    for node in everything:
        ros_executor.add_node(node)
    try:
        expected = {absolute(topic): profile for topic, profile in writer_profiles(mode).items()}
        per_topic = {"/diagnostics": 3}   # each node's

        def discovered():
            return all(len(probe.get_publishers_info_by_topic(topic)) >= per_topic.get(topic, 1)
                       for topic in expected)

        assert spin_until(ros_executor, discovered, 10.0), {
            topic: len(probe.get_publishers_info_by_topic(topic)) for topic in expected}
        wrong = []
        for topic, profile in expected.items():
            for info in probe.get_publishers_info_by_topic(topic):
                wire = info.qos_profile
                # Fast DDS' discovery carries no history: the graph says UNKNOWN, depth 0.
                history_known = wire.history != HistoryPolicy.UNKNOWN
                if (wire.reliability, wire.durability) != (profile.reliability,
                                                           profile.durability) \
                        or history_known and (wire.history, wire.depth) != (profile.history,
                                                                            profile.depth):
                    wrong.append(f"{topic} by {info.node_name}: {describe(wire)}, "
                                 f"the table says {describe(profile)}")
        # History and depth as each writer was created (what a graph with them would show).
        for node in [*nodes, *recorders]:
            for publisher in node.publishers:
                topic = publisher.topic_name
                if topic in RCLPY_TOPICS:
                    continue
                made, profile = publisher.qos_profile, expected.get(topic)
                if profile is None or describe(made) != describe(profile):
                    wrong.append(f"{topic} by {node.get_name()}: made {describe(made)}, "
                                 f"the table says {profile and describe(profile)}")
        assert not wrong, "\n".join(wrong)

        tabled = set(expected)
        for node in nodes:
            published = {name for name, _ in probe.get_publisher_names_and_types_by_node(
                node.get_name(), node.get_namespace())}
            # A lifecycle node's transition_event is rcl_lifecycle's own, as /rosout.
            own = RCLPY_TOPICS | {f"{node.get_fully_qualified_name()}/transition_event"}
            assert published - own <= tabled, (node.get_name(), published - tabled)
        assert {absolute(t) for t in WRITERS} == tabled
    finally:
        for node in everything:
            ros_executor.remove_node(node)
            node.destroy_node()
