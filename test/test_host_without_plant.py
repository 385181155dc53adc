"""A host that does not run the plant (``dosc-ros run --nodes controller``), in-process.

The race of issue 13: the plant's host starts the loop once every node reports its links
matched; a short loop could end, and that host stop its nodes, before the other host's
supervisor saw those links matched, so the controller's host exited 1 with "links
unmatched" although the loop ran. Here it is made to happen every time: host b's recorder
joins only after host a's run finished and its actuator is gone (b then sees the
controller's links unmatched). Host b takes the plant's status of its own run as the
start and its final status as the end, and records the run equal to ``simulate`` from
the nodes' writers' history. Without any plant status it says so, naming what it waited
for.
"""

from __future__ import annotations

import tempfile

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from conftest import spin_until  # noqa: E402
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.simulator import sample_count, simulate  # noqa: E402
from dosc_ros.ros.recorder import Recorder, plant_truth  # noqa: E402
from dosc_ros.ros.supervisor import SuiteError, Supervisor  # noqa: E402

pytestmark = pytest.mark.ros
RUN_ID = "13b0c0ffee000001"


def run_params():
    return load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 0.3})


def host_b_recorder(params, context):
    """Host b's recorder, as ``run --nodes controller`` makes it (over DDS, no files)."""
    return Recorder(params["n"], sample_count(params["duration"], params["dt"]),
                    params["mode"], dt=params["dt"], run_id=RUN_ID, context=context,
                    node_name="run_recorder_controller", truth_of=plant_truth(params))


def test_a_host_without_the_plant_joining_after_the_run_ended_records_it_exactly(
        ros_context, ros_executor):
    from dosc_ros.nodes.actuator_node import ActuatorNode
    from dosc_ros.nodes.controller_node import ControllerNode
    from dosc_ros.nodes.plant_node import PlantNode

    params = run_params()
    steps = sample_count(params["duration"], params["dt"])
    records = tempfile.TemporaryDirectory(prefix="dosc_ros_records_")
    node_params = {**params, "autostart": False, "record_dir": records.name,
                   "run_id": RUN_ID}
    nodes = {"plant": PlantNode(node_params, context=ros_context),
             "actuator": ActuatorNode(node_params, context=ros_context),
             "controller": ControllerNode(node_params, context=ros_context)}
    nodes["recorder_a"] = Recorder(params["n"], steps, params["mode"], dt=params["dt"],
                                   run_id=RUN_ID, context=ros_context,
                                   namespace="/dosc", node_name="run_recorder",
                                   record_dir=records.name, truth_of=plant_truth(params))
    for node in nodes.values():
        ros_executor.add_node(node)
    try:
        host_a = Supervisor(nodes["recorder_a"], ros_executor, params)
        host_a.wait_for_discovery(10.0)
        host_a.start()
        assert host_a.run().state == "finished"
        # Host a stops its nodes: the actuator first (the controller loses its peer).
        ros_executor.remove_node(nodes["actuator"])
        nodes.pop("actuator").destroy_node()
        # Host b's supervisor joins only now.
        recorder_b = nodes["recorder_b"] = host_b_recorder(params, ros_context)
        ros_executor.add_node(recorder_b)
        assert spin_until(ros_executor, lambda: (
            (recorder_b.status["plant"] or {}).get("state") == "finished"
            and (recorder_b.status["controller"] or {}).get("unmatched")), 10.0), \
            recorder_b.status
        # The wait for every link matched (as before) stops here: the race, reproduced.
        with pytest.raises(SuiteError, match="the controller node reports .*matched to 0"):
            Supervisor(recorder_b, ros_executor, params).wait_for_discovery(1.0)
        host_b = Supervisor(recorder_b, ros_executor, params, plant_here=False)
        host_b.wait_for_discovery(10.0)
        assert host_b.joined_at == "finished"
        outcome = host_b.run(send_start=False)
        assert outcome.state == "finished", outcome.fault
        want = simulate(params).trajectory.data
        assert np.array_equal(outcome.result.trajectory.data, want)   # from the DDS history
    finally:
        for node in nodes.values():
            ros_executor.remove_node(node)
            node.destroy_node()
        records.cleanup()


def test_a_host_without_the_plant_that_sees_no_plant_says_what_it_waited_for(
        ros_context, ros_executor):
    params = run_params()
    recorder_b = host_b_recorder(params, ros_context)
    ros_executor.add_node(recorder_b)
    try:
        host_b = Supervisor(recorder_b, ros_executor, params, plant_here=False)
        with pytest.raises(SuiteError) as refused:
            host_b.wait_for_discovery(1.0)
        text = str(refused.value)
        assert text.startswith("the plant node (on another host) did not start the loop "
                               "within 1 s (its status: none received)"), text
        assert "no status from the plant node yet" in text, text
    finally:
        ros_executor.remove_node(recorder_b)
        recorder_b.destroy_node()
