"""Build the basic components (delay, dead-zone, reference, plant, disturbance) from a
parameter dict: what every method's controller and the simulator are made of."""

from __future__ import annotations

from .deadzone import DeadZone
from .delay import ConstantDelay, SinusoidalDelay
from .plant_registry import make_plant
from .disturbance import SinusoidDisturbance
from .reference import SinusoidReference


def make_delay_from_params(params: dict):
    """``tau(t)`` from ``tau.offset``, ``tau.amplitude``, ``tau.frequency``."""
    amplitude = params.get("tau.amplitude", 0.0)
    if amplitude == 0.0:
        return ConstantDelay(params["tau.offset"])
    return SinusoidalDelay(params["tau.offset"], amplitude, params.get("tau.frequency", 1.0))


def make_deadzone_from_params(params: dict) -> DeadZone:
    return DeadZone(params["deadzone.m"], params["deadzone.b_r"], params["deadzone.b_l"])


def make_reference_from_params(params: dict) -> SinusoidReference:
    return SinusoidReference(tuple(params["reference.amplitudes"]),
                             tuple(params["reference.frequencies"]),
                             tuple(params["reference.phases"]))


def make_plant_from_params(params: dict):
    """The plant ``plant`` names (a built-in name, ``module:attribute`` or an installed
    entry point; :mod:`.plant_registry`), with ``x0`` and ``plant_coefficients``; with
    ``disturbance.source: parameters`` its disturbance is the sum of sinusoids in
    ``disturbance.*`` instead of its own; with ``plant_substeps`` m > 1 it integrates each
    sample in m RK4 steps."""
    plant = make_plant(params["plant"], params.get("x0"), params.get("plant_coefficients"))
    if params.get("disturbance.source", "plant") == "parameters":
        plant = plant.with_disturbance(make_disturbance_from_params(params, plant.n))
    if params.get("plant_substeps", 1) != 1:
        plant = plant.with_substeps(params["plant_substeps"])
    # A plant with parameters of its own (a MuJoCo model: dt, mujoco.substeps) takes them.
    with_run_params = getattr(plant, "with_run_params", None)
    return plant if with_run_params is None else with_run_params(params)


def make_disturbance_from_params(params: dict, n: int) -> SinusoidDisturbance:
    """``d(t)`` from ``disturbance.amplitudes``, ``frequencies``, ``phases``, ``channels``."""
    return SinusoidDisturbance(n, params["disturbance.amplitudes"],
                               params["disturbance.frequencies"], params["disturbance.phases"],
                               params["disturbance.channels"])
