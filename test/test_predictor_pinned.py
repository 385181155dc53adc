"""The predictor's numbers pinned, one short run per lumped-model kind (issue 23 item 2).

The digests were computed from the predictor as it was before it was split into parts
(one module, ``dosc_ros/core/predictor.py`` at commit 0500438): a refactor that changes
any output of any kind by one bit fails here. Each run closes the loop on Example 1
through the test's own Euler steps of its f and d (so the numbers depend on the
predictor's code, not on the simulator's integrator), with a real-time gap every 40
samples (``advance`` over several sub-steps), and hashes every sample's command,
prediction, arrival time, estimates, residuals and fitted weights.
"""

import hashlib
from dataclasses import replace

import numpy as np
import pytest

from dosc_ros.core.components import make_plant_from_params
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.predictor import PredictorController, build_predictor

#: The ``predictor`` / ``predictor-true-f`` runs: Example 1 with a 0.05 s delay, and the
#: options that pick each kind (and the paths through it that differ).
_SHORT_AR = {"predictor.disturbance_model": "ar", "predictor.ar_order": 3,
             "predictor.ar_window": 0.3, "predictor.ar_sample_period": 0.01,
             "predictor.ar_refit_period": 0.01, "predictor.ar_backtest_origins": 5}
CASES = {
    "hold": {},
    "hold-loop-recovery": {"predictor.recovery_torque_bound": 30.0,
                           "predictor.recovery_region": 0.5, "predictor.recovery_time": 0.2},
    "ar": {**_SHORT_AR, "predictor.ar_blend_time": 0.05},
    "harmonic": {"predictor.disturbance_model": "harmonic", "predictor.harmonic_warmup": 0.05,
                 "predictor.harmonic_gate": 0.5},
    "declared": {"predictor.basis": "declared", "predictor.model_filter": "trapezoid"},
    "declared-rosenbrock-ar": {"predictor.basis": "declared", **_SHORT_AR,
                               "predictor.prediction_integrator": "rosenbrock",
                               "predictor.model_input_clamp": True},
    "true-f": {"method": "predictor-true-f", "predictor.model_filter": "trapezoid",
               "predictor.recovery_torque_bound": 30.0, "predictor.recovery_region": 0.5},
    "true-f-harmonic": {"method": "predictor-true-f", "predictor.disturbance_model": "harmonic",
                        "predictor.harmonic_warmup": 0.05},
    "true-f-true-d": {"method": "predictor-true-f", "predictor.oracle_disturbance": "plant",
                      "predictor.prediction_integrator": "rosenbrock"},
}

#: sha256 of every sample's outputs, and the last command as float.hex, per case.
PINNED = {
    "ar": ("0c7a83e648c3c05a221372973144338dd376610e3b11805d649c2bf1f5b09fb9",
        "-0x1.3ba964b200daep+3"),
    "declared": ("905188a8fb5fdaf90f419b98399d19b07662659a8540e35d4d8c860c9b1a2247",
        "-0x1.c60357d2186c4p+2"),
    "declared-rosenbrock-ar": ("65553eb85f270d39d5aea3cd4ef47126d4eb62d70c3ed57ea288187f564bcca4",
        "-0x1.003d4f59d6964p+3"),
    "harmonic": ("871ab2cad9ca607924033496616388777616d2cb2715d1b550c4b24712db2581",
        "-0x1.5f67684746240p+3"),
    "hold": ("d434a9eb1c37f64316025e4fd3040d421a8391b4e074d4083b99e60c0d7fe6ca",
        "-0x1.cc8a65b3263f4p+2"),
    "hold-loop-recovery": ("086ebc2d0dae9c7eaf25a01169a24cf65cfe34251949f2083b719e2f73a81858",
        "-0x1.77015c00c55f8p+3"),
    "true-f": ("4965b7d25970968a60a0a1fb7254c8c02a10d580c4d0403298d2e1b9292087bb",
        "-0x1.001cbd113cd64p+4"),
    "true-f-harmonic": ("208dc95df131e4255d9ae6b68fe8c232508fec0a502db018770c4d5a10577196",
        "-0x1.3ad425bf39b67p+3"),
    "true-f-true-d": ("56093a83109abc8e47ab4801deb850daa2d36d8350cb5080af6add9ae704acc3",
        "-0x1.fb8285e8fce6cp+2"),
}

#: Settings no parameter sets (the benchmark's step loop of the affine prediction).
SETTINGS = {"hold-loop-recovery": {"fast_prediction": False}}

SAMPLES = 800


def _plant_step(plant, t: float, x: list, u: float, dt: float) -> list:
    """Example 1 over ``dt`` by 4 forward Euler steps of its f and d with ``u`` held (the
    test's own loop, so that the numbers do not depend on the simulator's integrator)."""
    h = dt / 4
    for j in range(4):
        f, d = plant.f(x), plant.d(t + j * h)
        rates = [x[i + 1] + f[i] + d[i] for i in range(len(x) - 1)]
        rates.append(f[-1] + plant.b * u + d[-1])
        x = [a + h * r for a, r in zip(x, rates)]
    return x


def run_case(name: str):
    """``(digest, last command as float.hex, output rows, extras)`` of case ``name``'s run."""
    overrides = {"method": "predictor", "tau.offset": 0.05, "tau.amplitude": 0.0,
                 **CASES[name]}
    params = load_suite_params(example_config_path(1), overrides)
    controller = build_predictor(params, oracle=params["method"] == "predictor-true-f")
    plant = make_plant_from_params(params)
    if name in SETTINGS:
        controller = PredictorController(
            replace(controller.settings, **SETTINGS[name]), controller.deadzone,
            controller.delay, controller.reference, controller.dt)
    digest = hashlib.sha256()
    dt, t, x = params["dt"], 0.0, list(params["x0"])
    outputs, trace = [], []
    for k in range(SAMPLES):
        out = controller.command(t, x)
        extras = out.extras
        values = [out.v, *out.z, *out.alpha, out.u_delayed, *out.d_hat, *out.w_norm,
                  *extras["P"], extras["sigma"], extras["H"], extras["prediction_steps"],
                  *extras["theta"], *extras["delta_hat"], extras["u_c"],
                  *extras.get("forecast_weight", ()), *extras.get("r_at_sigma", ()),
                  *extras.get("harmonic_rejected", ()), extras.get("recovering", -1.0)]
        row = np.array(values, dtype=float)
        digest.update(row.tobytes())
        outputs.append(row)
        trace.append(extras)
        step = 3 * dt if k % 40 == 39 else dt     # a real-time gap: sub-steps
        x = _plant_step(plant, t, x, out.u_delayed, step)
        controller.advance(step, applied_input=None if k % 3 else out.u_delayed)
        t += step
    return digest.hexdigest(), float(outputs[-1][0]).hex(), outputs, trace


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_short_predictor_run_of_each_lumped_model_kind_gives_its_pinned_numbers(name):
    digest, last_command, outputs, _ = run_case(name)
    assert all(np.isfinite(row).all() for row in outputs)
    assert (digest, last_command) == PINNED[name]
