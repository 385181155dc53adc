"""A plant that is not the suite's own node (``plant_interface: joint_state``).

Such a plant speaks ``sensor_msgs/JointState``: the user's own node, or one this package
serves for a model of its own (a MuJoCo model's, :func:`~.simulate.serving_node`). `run`
then starts the actuator and the controller (their records make the trajectory) and, with
all three roles, the serving node; the run's summary says why the disturbance truth is
absent.
"""

from __future__ import annotations

from ..errors import CommandLineError

#: Why an external plant's run has no disturbance truth (summary.json).
EXTERNAL_TRUTH_REASON = ("an external plant (plant_interface: joint_state) declares no "
                         "disturbance d(t): the D_hat are recorded, the truth is absent")


def check_external_plant(params: dict, roles) -> None:
    """``plant_interface: joint_state``: the plant is a JointState node, so this host runs
    the actuator and the controller (their records make the trajectory), and with all three
    roles also the node of this package that serves the plant (a MuJoCo model's,
    :func:`~.simulate.serving_node`); any other plant is the user's own node."""
    from .simulate import serving_node
    if params.get("plant_interface") != "joint_state":
        return
    if tuple(roles) == ("plant", "actuator", "controller") and serving_node(params):
        return
    if tuple(roles) != ("actuator", "controller"):
        raise CommandLineError(
            "plant_interface: joint_state drives your own plant node (sensor_msgs/JointState "
            "in, forward commands out): start it yourself and run --nodes actuator,controller "
            f"(got --nodes {','.join(roles)}; docs/own-plant.md)")


def external_truth_reason(params: dict) -> str:
    """Why a JointState plant's run has no truth: a served model's own reason (a MuJoCo
    model's), else :data:`EXTERNAL_TRUTH_REASON`."""
    from ..core.plant_registry import PlantReferenceError, nominal_plant
    from .simulate import serving_node
    if serving_node(params):
        try:
            return nominal_plant(params["plant"]).truth_reason
        except PlantReferenceError:
            pass
    return EXTERNAL_TRUTH_REASON
