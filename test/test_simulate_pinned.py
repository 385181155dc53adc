"""The offline simulator's numbers pinned, bit for bit (issue 23 item 8).

The digests were computed on the simulator as it was at commit ac045c5, before its
per-sample loop was made cheaper: a change of the loop's code (plant RK4, dead-zone,
delay line, the paper controller's RBF networks, observers, auxiliary system and RK4,
the Padé comparator, the predictor, the record) that moves any float of a run by one
bit fails here. Each case runs :func:`dosc_ros.core.simulator.simulate` (what
``dosc-ros simulate`` and the lock-step run use) on a short span of a shipped config and
hashes the exact bytes of the trajectory (every column: states, command, torque, mu, z,
D-hat, the truth, ||W||), with the number of samples and the diagnosis.
"""

import hashlib

import numpy as np
import pytest

from dosc_ros.core.components import make_plant_from_params
from dosc_ros.core.config import config_dir, example_config_path, load_suite_params
from dosc_ros.core.methods import METHODS
from dosc_ros.core.simulator import simulate

#: name -> (config file, overrides). A few simulated seconds each: the paper's method on
#: both examples at their own delays (both diverge: the loop's exit path) and at delays
#: where they track, its options and ablations, the Padé comparator, a predictor, PID.
CASES = {
    "example1-paper": ("example1.yaml", {"duration": 3.0}),
    "example2-paper": ("example2.yaml", {"duration": 3.0}),
    "example1-paper-tau0.1": ("example1.yaml", {"duration": 3.0, "tau.offset": 0.1}),
    "example2-paper-tau0.02": ("example2.yaml", {"duration": 2.0, "tau.offset": 0.02,
                                                 "tau.amplitude": 0.0}),
    "example1-paper-inside-alpha": ("example1.yaml", {"duration": 1.0,
                                                      "sigma_placement": "inside",
                                                      "omega_init": "alpha"}),
    "example2-no-compensation": ("example2.yaml", {"duration": 1.0,
                                                   "method": "no-compensation"}),
    "example1-no-observer": ("example1.yaml", {"duration": 1.0, "method": "no-observer"}),
    "example1-pade": ("example1.yaml", {"duration": 2.0, "method": "pade"}),
    "example2-pade": ("example2.yaml", {"duration": 1.0, "method": "pade"}),
    "example1-predictor": ("predictor_example1.yaml", {"duration": 0.3}),
    "example2-pid": ("example2.yaml", {"duration": 1.0, "method": "pid"}),
    "example1-paper-diverges": ("example1.yaml", {"duration": 3.0, "k": [2000.0, 30.0, 40.0],
                                                  "dt": 0.01}),
}

#: sha256 of the trajectory's float64 bytes, samples run, diagnosis (computed at ac045c5).
PINNED = {
    "example1-no-observer": (
        "37876429aa1ca5a463137417559827147311ac6b97d3d9888037783bc9a4f3fd",
        1000, None),
    "example1-pade": (
        "549968e176f5a7f61d2074d2b815c17318a577989be231cd87ee936286374b04",
        1228, "diverged at t = 1.228 s: |x3| = 1005.75 exceeds the divergence bound 1000"),
    "example1-paper": (
        "c1f773659d8756cfb3f9cdac8bad11d5b29fa6c46b064db27f38018f6d53c577",
        1846, "diverged at t = 1.846 s: |x2| = 1026.46 exceeds the divergence bound 1000"),
    "example1-paper-diverges": (
        "3d9354ecaf739e8a3f0b73b1f46df29b7afb6090dc77c5ce90098dae33967a89",
        102, "diverged at t = 1.02 s: |x3| = 1292.67 exceeds the divergence bound 1000"),
    "example1-paper-inside-alpha": (
        "cef91ecfeeaec2b09345d217867386e876a2ef774eefe9d620a1a5df2808e664",
        1000, None),
    "example1-paper-tau0.1": (
        "a17d7275e8329bd7c59339bdb6d5b9729083bdfe7a6cb482cf9b497badee4163",
        3000, None),
    "example1-predictor": (
        "86d21e21664aa92149281ac800f27fcf70bac23c7fc1c43da003fb9440d07d3d",
        300, None),
    "example2-no-compensation": (
        "72fb59d7878f9cc3d0b063337ad92e39c45c277279c5be88fe7dfc43ba8b9671",
        1000, None),
    "example2-pade": (
        "3cb61338ddd2cccefe09e8cb785e08e9eeb01327214436a41f28f9cbfe45284a",
        1000, None),
    "example2-paper": (
        "f68a473e062d6bb962facfac3e10a32c3899385e5d698d5de67505524354f9af",
        3000, "diverged at t = 3 s: |x3| = 1000.35 exceeds the divergence bound 1000"),
    "example2-paper-tau0.02": (
        "f624be010d6162dc6b9f01a09c1f2e33161126ced3bdfae5d6b2bc8dd10005b6",
        2000, None),
    "example2-pid": (
        "ae6ac415652e504be262d89d74bac62bcfaef1eb11d7abf237a699f83d979219",
        1000, None),
}


#: The paper controller driven by hand with a real-time gap every 40 samples (its
#: ``advance`` over several RK4 sub-steps, as the ROS node runs it): sha256 of every
#: sample's outputs and the final states.
GAPS_PINNED = "0c27895c3b9929ce2f9d2676ffdf9bc8b8c478ed152b22e27114e6e564aeedf8"
#: The same on Example 2 with its gains changed live every 300 samples (computed at ac045c5).
TUNING_PINNED = "bc1f58c6807a6b20938b3961b09c685c2ca68cf9ed00c272d06381990368899b"


def run_case(name: str):
    """``(digest, steps, diagnosis, trajectory array)`` of case ``name``'s run."""
    config, overrides = CASES[name]
    params = load_suite_params(config_dir() / config, overrides)
    result = simulate(params)
    data = np.ascontiguousarray(result.trajectory.data, dtype=np.float64)
    digest = hashlib.sha256(data.tobytes()).hexdigest()
    return digest, result.steps, result.diagnosis, data


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_short_simulation_of_each_case_gives_its_pinned_numbers(name):
    digest, steps, diagnosis, data = run_case(name)
    assert data.shape[0] == steps > 0
    assert (digest, steps, diagnosis) == PINNED[name]


def test_the_cases_cover_the_paper_family_pade_predictor_and_both_examples():
    methods = {load_suite_params(config_dir() / c, o)["method"] for c, o in CASES.values()}
    assert {"paper", "no-compensation", "no-observer", "pade", "predictor"} <= methods
    assert methods <= set(METHODS)
    assert config_dir() / "example1.yaml" == example_config_path(1)
    plants = {make_plant_from_params(load_suite_params(config_dir() / c, o)).name
              for c, o in CASES.values()}
    assert {"example1", "example2"} <= plants


def run_with_gaps(samples: int = 1500) -> str:
    """sha256 of Example 1's paper controller with a gap of 3 samples every 40 samples."""
    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1})
    controller = METHODS["paper"].build(params)
    plant = make_plant_from_params(params)
    digest = hashlib.sha256()
    dt, t, x = params["dt"], 0.0, list(plant.x0)
    for k in range(samples):
        out = controller.command(t, x)
        digest.update(np.array([out.v, *out.z, *out.mu, *out.d_hat, *out.w_norm, *out.alpha,
                                out.u_delayed]).tobytes())
        step = 3 * dt if k % 40 == 39 else dt
        x = plant.step(t, x, out.u_delayed, step)
        controller.advance(step)
        t += step
    digest.update(controller.state.tobytes())
    return digest.hexdigest()


def test_the_paper_controller_over_real_time_gaps_gives_its_pinned_numbers():
    assert run_with_gaps() == GAPS_PINNED


def run_with_live_tuning(samples: int = 1200) -> str:
    """sha256 of Example 2's paper controller whose gains (leak, weight gain, observers)
    change every 300 samples, as ``set_parameters`` applies them between samples."""
    params = load_suite_params(example_config_path(2), {"tau.offset": 0.02,
                                                        "tau.amplitude": 0.0})
    controller = METHODS["paper"].build(params)
    plant = make_plant_from_params(params)
    digest = hashlib.sha256()
    dt, x = params["dt"], list(plant.x0)
    for k in range(samples):
        if k % 300 == 299:
            scale = 1.0 + 0.25 * (k // 300)
            controller.set_parameters({**params, "sigma": [s * scale for s in params["sigma"]],
                                       "Lambda": [v / scale for v in params["Lambda"]],
                                       "l": [v * scale for v in params["l"]]})
        t = k * dt
        out = controller.command(t, x)
        digest.update(np.array([out.v, *out.d_hat, *out.w_norm]).tobytes())
        x = plant.step(t, x, out.u_delayed, dt)
        controller.advance(dt)
    digest.update(controller.state.tobytes())
    return digest.hexdigest()


def test_the_paper_controller_tuned_live_gives_its_pinned_numbers():
    assert run_with_live_tuning() == TUNING_PINNED


def test_the_reference_gives_each_time_its_own_value_whatever_was_asked_before():
    from dosc_ros.core.components import make_reference_from_params

    params = load_suite_params(example_config_path(1), {})
    times = [0.0, -0.0, 0.0, 0.25, 0.25, -0.0, 1e-300, 1e-300, 3.0, 0.25, 0.25]
    asked = make_reference_from_params(params)
    for t in times:
        fresh = make_reference_from_params(params)
        assert np.array(asked(t)).tobytes() == np.array(fresh(t)).tobytes()
        assert asked.derivative(t) == fresh.derivative(t)
