"""Closed loop on the paper's two examples with tau = 0, and the [reading] options.

Why 12 s runs stand for the paper's 30 s: the tracking error settles within ~2 s and is
then statistically stationary. Measured on full 30 s runs (dt = 1 ms):

    Example 1: rms e over [2,12) 0.00277, [10,20) 0.00280, [20,30) 0.00259 (the summary's
               rms_error_last10s of the 30 s run, 0.0026); max |e| over each 0.00511.
    Example 2: rms e over [2,12) 0.000281, [10,20) 0.000272, [20,30) 0.000276 (30 s run:
               0.00028); max |e| over [2,12) 0.000914, [20,30) 0.000905.

A 12 s run's ``rms_error_last10s`` is the window [2, 12), the same statistic. Each bound is
~1.5x the measured value: enough for rounding differences across platforms, while an
error that grows by half (a wrong sign, gain or option in the loop would do far more)
fails. For scale, |y_d| reaches 1 (Example 1) and 0.5 (Example 2).
"""

import numpy as np
import pytest

from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.simulator import simulate, summarise

BOUNDS = {   # example: (rms_error_last10s, max_abs_error_last10s)
    1: (0.004, 0.0075),
    2: (0.0004, 0.0014),
}


def _run(example, duration, **overrides):
    params = load_suite_params(example_config_path(example),
                               {"tau.offset": 0.0, "tau.amplitude": 0.0,
                                "duration": duration, **overrides})
    result = simulate(params)
    return result, summarise(result, params, example=example)


@pytest.mark.parametrize("example", [1, 2])
def test_example_tracks_at_zero_delay(example):
    result, summary = _run(example, 12.0)
    assert summary["finished"] and summary["diverged_at"] is None
    assert summary["steps"] == 12000
    rms_bound, max_bound = BOUNDS[example]
    assert summary["rms_error_last10s"] < rms_bound
    assert summary["max_abs_error_last10s"] < max_bound
    # All signals bounded after the initial DSC-filter transient (max |v| over [2, 12) s
    # measured 5.2 and 5.8; the start peaks at ~2e3 with omega(0) = 0).
    traj = result.trajectory
    settled = traj.column("t") >= 2.0
    assert np.abs(traj.column("v")[settled]).max() < 20
    assert np.all(np.isfinite(traj.data))


def _option_runs():
    base = _run(1, 3.0)[0].trajectory
    inside = _run(1, 3.0, sigma_placement="inside")[0].trajectory
    alpha = _run(1, 3.0, omega_init="alpha")[0].trajectory
    return base, inside, alpha


@pytest.fixture(scope="module")
def option_runs():
    return _option_runs()


@pytest.mark.xdist_group("option_runs")   # the module fixture computed on one worker
def test_sigma_placement_changes_the_result_and_runs(option_runs):
    # inside = Lambda (z Phi - sigma W) leaks the weights 1/Lambda = 100x slower than
    # outside: ||W_3|| at 3 s is 3.8e-7 (outside) against 0.21 (inside); e differs by up
    # to 8.5e-3. Both must run and track: rms e over [1, 3] s measured 0.0022 / 0.0075.
    base, inside, _ = option_runs
    assert inside.column("Wnorm3")[-1] > 1e3 * base.column("Wnorm3")[-1]
    assert np.abs(inside.column("e") - base.column("e")).max() > 1e-3
    for traj in (base, inside):
        t, e = traj.column("t"), traj.column("e")
        assert np.sqrt(np.mean(e[t >= 1.0] ** 2)) < 0.015


@pytest.mark.xdist_group("option_runs")   # the module fixture computed on one worker
def test_omega_init_changes_the_result_and_runs(option_runs):
    # alpha starts the DSC filters on the virtual controls, so the first command has no
    # omega' = alpha / eps kick: |v(0)| 383 against 2141 with omega(0) = 0. After the
    # transient both track alike (rms e over [1, 3] s: 0.0022 each).
    base, _, alpha = option_runs
    assert abs(alpha.column("v")[0]) < 0.5 * abs(base.column("v")[0])
    assert np.abs(alpha.column("e") - base.column("e")).max() > 1e-3
    t, e = alpha.column("t"), alpha.column("e")
    assert np.sqrt(np.mean(e[t >= 1.0] ** 2)) < 0.005
