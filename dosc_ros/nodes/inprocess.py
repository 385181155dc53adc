"""The three nodes and a recorder in one process under one executor (tests, benchmark)."""

from __future__ import annotations

import secrets
import tempfile

from ..core.simulator import sample_count
from ..ros.executors import make_executor
from ..ros.recorder import Recorder, plant_truth
from ..ros.supervisor import Outcome, Supervisor
from .actuator_node import ActuatorNode
from .controller_node import ControllerNode
from .plant_node import PlantNode


def run_in_process(params: dict, context, namespace: str = "/dosc",
                   discovery_timeout: float = 10.0, executor=None,
                   node_classes: dict | None = None, run_id: str | None = None,
                   before_start=None) -> Outcome:
    """Run ``params`` lock-step (or real time) with the three nodes in this process.

    Parameters
    ----------
    params : dict
        Validated suite parameters.
    context : rclpy.Context
        An initialised context (the test's private one).
    node_classes : dict, optional
        ``{"plant" | "actuator" | "controller": class}`` replacing a node (fault tests).
    run_id : str, optional
        The run's id (default: a random one, as ``dosc-ros run`` gives; "" for none).
    before_start : callable, optional
        ``before_start(nodes)`` once the loop is matched, just before ``plant/start``
        (fault tests: inject messages into a running suite).
    """
    own_executor = executor is None
    executor = executor or make_executor(context)
    run_id = secrets.token_hex(8) if run_id is None else run_id
    record_dir = tempfile.TemporaryDirectory(prefix="dosc_ros_records_")
    # Managed, as `dosc-ros run`'s: the supervisor configures and activates them through
    # their lifecycle services.
    node_params = {**params, "autostart": False, "record_dir": record_dir.name,
                   "run_id": run_id, "managed": True}
    nodes = []
    recorder = None
    try:
        classes = {"plant": PlantNode, "actuator": ActuatorNode, "controller": ControllerNode,
                   **(node_classes or {})}
        for role in ("plant", "actuator", "controller"):
            nodes.append(classes[role](node_params, context=context, namespace=namespace))
        recorder = Recorder(params["n"], sample_count(params["duration"], params["dt"]),
                            params["mode"], dt=params["dt"], run_id=run_id, context=context,
                            namespace=namespace, record_dir=record_dir.name,
                            truth_of=plant_truth(params))
        nodes.append(recorder)
        for node in nodes:
            executor.add_node(node)
        supervisor = Supervisor(recorder, executor, params)
        supervisor.local_roles = ("plant", "actuator", "controller")
        supervisor.wait_for_discovery(discovery_timeout)
        if before_start is not None:
            before_start(nodes)
        supervisor.start()
        outcome = supervisor.run()
        outcome.nodes = {node.get_name(): node for node in nodes}
        return outcome
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        if own_executor:
            executor.shutdown(timeout_sec=1.0)
        if recorder is not None:
            recorder.close_records()
        record_dir.cleanup()
