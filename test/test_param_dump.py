"""``ros2 param dump`` of each node, reloaded as a params file, gives the same run.

The dump is made as ros2cli 0.36's ``ros2 param dump`` makes it (``ros2param/verb/dump.py``):
``list_parameters`` with no prefix, the names sorted, one ``get_parameters`` request for
all of them, each value through ``parameter_value_to_python``, dotted names nested, and
``yaml.dump(..., default_flow_style=False)`` of ``{node: {ros__parameters: ...}}``.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from dosc_ros.core.config import example_config_path, load_suite_params, node_params  # noqa
from dosc_ros.core.recording import read_csv  # noqa: E402
from dosc_ros.core.simulator import simulate  # noqa: E402

from conftest import spin_until  # noqa: E402

pytestmark = pytest.mark.ros
ROLES = ("plant", "actuator", "controller")


def node_classes():
    from dosc_ros.nodes.actuator_node import ActuatorNode
    from dosc_ros.nodes.controller_node import ControllerNode
    from dosc_ros.nodes.plant_node import PlantNode
    return {"plant": PlantNode, "actuator": ActuatorNode, "controller": ControllerNode}


def insert_nested(tree: dict, name: str, value) -> None:
    """``a.b.c`` -> ``tree[a][b][c]`` (the CLI's ``insert_dict``)."""
    head, dot, rest = name.partition(".")
    if dot:
        insert_nested(tree.setdefault(head, {}), rest, value)
    else:
        tree[name] = value


def param_dump(probe, executor, node_name: str) -> tuple[str, int, int]:
    """``(yaml text, names listed, values got)`` of ``ros2 param dump node_name``."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(probe, node_name)
    assert spin_until(executor, client.services_are_ready, 10.0), node_name
    listed = client.list_parameters()
    assert spin_until(executor, listed.done, 10.0)
    names = sorted(listed.result().result.names)
    got = client.get_parameters(names)
    assert spin_until(executor, got.done, 10.0)
    values = [parameter_value_to_python(value) for value in got.result().values]
    parameters: dict = {}
    for name, value in zip(names, values):
        insert_nested(parameters, name, value)
    document = {node_name: {"ros__parameters": parameters}}
    return yaml.dump(document, default_flow_style=False), len(names), len(values)


@pytest.fixture
def run_params():
    """A short Example 1 run (its plant_coefficients empty: the plant's nominal ones)."""
    return load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 0.3})


def dump_suite(ros_context, ros_executor, params, path) -> None:
    """Start the three nodes with ``params``, dump each into ``path`` (one file)."""
    import rclpy

    classes = node_classes()
    nodes = [classes[role](node_params(params, role), context=ros_context) for role in ROLES]
    probe = rclpy.create_node("dump_probe", context=ros_context)
    try:
        for node in [*nodes, probe]:
            ros_executor.add_node(node)
        texts = []
        for node in nodes:
            text, listed, got = param_dump(probe, ros_executor, node.get_fully_qualified_name())
            assert got == listed, f"{node.get_fully_qualified_name()}: {got} of {listed} values"
            assert "ros__parameters: {}" not in text
            texts.append(text)
        path.write_text("".join(texts))
    finally:
        for node in [*nodes, probe]:
            ros_executor.remove_node(node)
            node.destroy_node()


def test_each_node_dumps_every_parameter_and_the_dump_restarts_it_the_same(
        ros_context, ros_executor, run_params, tmp_path):
    dump = tmp_path / "dump.yaml"
    dump_suite(ros_context, ros_executor, run_params, dump)
    document = yaml.safe_load(dump.read_text())
    assert sorted(document) == ["/dosc/actuator", "/dosc/controller", "/dosc/plant"]
    plant = document["/dosc/plant"]["ros__parameters"]
    controller = document["/dosc/controller"]["ros__parameters"]
    assert plant["plant_coefficients"] == [] and controller["tau"]["offset"] == 0.1

    classes = node_classes()
    for role in ROLES:   # rcl's parser reads the dump: each node gets its values back
        node = classes[role](context=ros_context,
                             cli_args=["--ros-args", "--params-file", str(dump)])
        try:
            assert node.params == node_params(run_params, role), role
            if node.has_parameter("plant_coefficients"):   # still read-only while running
                assert node.describe_parameter("plant_coefficients").read_only, role
        finally:
            node.destroy_node()

    reloaded = load_suite_params(dump)   # the suite's loader (`--config`) reads it too
    assert reloaded == run_params
    assert np.array_equal(simulate(reloaded).trajectory.data,
                          simulate(run_params).trajectory.data)


def test_a_dump_with_rclpys_own_parameters_off_default_is_refused(tmp_path):
    from dosc_ros.core.parameters import ConfigError

    bad = tmp_path / "dump.yaml"
    bad.write_text("/dosc/plant:\n  ros__parameters:\n    use_sim_time: true\n")
    with pytest.raises(ConfigError, match="^use_sim_time: .*rclpy's own parameter"):
        load_suite_params(bad)


@pytest.mark.slow
def test_a_run_from_the_dump_equals_the_original_run(ros_context, ros_executor, run_params,
                                                     tmp_path):
    dump = tmp_path / "dump.yaml"
    dump_suite(ros_context, ros_executor, run_params, dump)
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "dosc_ros.cli", "run", "--no-figures",
                           "--config", str(dump), "--out", str(out),
                           "--namespace", "/reloaded"],   # the dumped nodes' linger on /dosc
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    header, data = read_csv(out / "trajectory.csv")
    reference = simulate(run_params).trajectory   # == the original run (test_run.py)
    assert header == reference.columns
    assert np.array_equal(data, reference.data)
