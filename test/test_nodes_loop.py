"""The three nodes in one process under one executor, against the offline simulator.

The lock-step loop runs the same core objects in the same call order as
``dosc_ros.core.simulator.Loop.run`` and passes float64 values through the
messages unchanged, so the records agree to far better than the issue's
1e-9 (they are bit-identical); 1e-9 is the criterion asserted.
"""

from __future__ import annotations

import time
import types

import numpy as np
import pytest

pytest.importorskip("rclpy")

from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.simulator import simulate  # noqa: E402
from dosc_ros.nodes.plant_node import MAX_SLIP_WINDOWS, PlantNode  # noqa: E402
from dosc_ros.nodes.inprocess import run_in_process  # noqa: E402

pytestmark = pytest.mark.ros
TOLERANCE = 1e-9


def example1(**overrides):
    return load_suite_params(example_config_path(1), overrides)


def test_lockstep_in_one_process_equals_simulate(ros_context, ros_executor):
    params = example1(**{"tau.offset": 0.1, "duration": 0.3})
    outcome = run_in_process(params, ros_context, executor=ros_executor)
    reference = simulate(params)
    assert outcome.state == "finished", outcome.fault
    got, want = outcome.result.trajectory, reference.trajectory
    assert got.columns == want.columns
    assert got.data.shape == want.data.shape == (300, len(want.columns))
    assert np.max(np.abs(got.data - want.data)) <= TOLERANCE
    assert outcome.plant_status["repeats"] == 0, "no state should have needed a repeat"
    counters = {role: status["counters"] for role, status in outcome.recorder_status.items()}
    assert all(v == 0 for c in counters.values() for v in c.values()), counters


def test_a_silent_controller_is_named_and_the_data_so_far_kept(ros_context, ros_executor):
    from dosc_ros.nodes.controller_node import ControllerNode

    class GoesSilent(ControllerNode):
        def on_state(self, msg):
            if msg.data[0] < 100:
                super().on_state(msg)

    params = example1(**{"tau.offset": 0.1, "duration": 0.3, "silence_timeout": 1.0,
                         "retry_period": 0.2})
    outcome = run_in_process(params, ros_context, executor=ros_executor,
                             node_classes={"controller": GoesSilent})
    assert outcome.state == "stalled"
    assert outcome.fault.startswith("controller node silent"), outcome.fault
    assert outcome.plant_status["repeats"] >= 1, "the plant re-sent state 100 before giving up"
    reference = simulate(params).trajectory
    got = outcome.result.trajectory
    assert np.max(np.abs(got.data[:100] - reference.data[:100])) <= TOLERANCE
    # The plant ran up to a release-ahead window past the controller's last sample: those
    # samples are kept (the plant's columns simulate's), the controller's columns empty.
    partial = outcome.result.extras["partial_rows"]
    assert partial["from"] == 100 and got.data.shape[0] == 100 + partial["count"], partial
    assert partial["without_controller_record"] == partial["count"] >= 1, partial
    tail = got.data[100:]
    plant_columns = [got.columns.index(name) for name in ("t", "x1", "x2", "x3", "u")]
    assert np.array_equal(tail[:, plant_columns],
                          reference.data[100:len(got.data), plant_columns])
    assert np.isnan(tail[:, got.columns.index("v")]).all()


@pytest.mark.parametrize("tau", [0.1, 0.0])
def test_realtime_mode_runs_on_the_wall_clock_and_reports_latency(ros_context, ros_executor,
                                                                  tau):
    """Real time on a shared machine misses deadlines by load, so only what holds under any
    load is asserted: the run ends cleanly, reports its latency and late/missed counts, and
    every sample before the first missed deadline is the lock-step (= simulate) sample.
    With tau = 0.1 s the actuator releases the torques ahead of their commands (a torque
    that came before its state has latency 0); with tau = 0 each waits for its command."""
    params = example1(**{"tau.offset": tau, "duration": 0.5, "dt": 0.002, "mode": "realtime"})
    outcome = run_in_process(params, ros_context, executor=ros_executor)
    assert outcome.state in ("finished", "diverged"), outcome.fault
    plant = outcome.plant_status
    ahead = outcome.recorder_status["actuator"].get("released_ahead")
    if tau > 0:
        assert ahead > 0
        assert plant["latency_samples"] >= 1 and plant["latency_median_s"] >= 0
    else:
        assert ahead == 0
        assert plant["latency_samples"] >= 1 and plant["latency_median_s"] > 0
    assert plant["latency_p99_s"] >= plant["latency_median_s"]
    assert 0 <= plant["missed"] <= outcome.result.steps and plant["late"] >= 0
    # The runs of held-torque samples add up to the missed count and start at the first.
    windows = plant["slip_windows"]
    assert plant["slip_windows_dropped"] == 0
    assert sum(k1 - k0 + 1 for k0, k1 in windows) == plant["missed"]
    assert all(k0 <= k1 and k1 + 1 < nxt for (k0, k1), (nxt, _) in zip(windows, windows[1:]))
    assert (windows[0][0] if windows else None) == plant["first_missed"]
    assert 0 < plant["loop_start_monotonic"] < time.monotonic()
    # Exact up to the first held torque or skipped state (a later command then differs).
    exact = min(k for k in (plant["first_missed"], outcome.result.extras["first_gap"],
                            outcome.result.steps) if k is not None)
    reference = simulate({**params, "mode": "lockstep"}).trajectory.data[:exact]
    got = outcome.result.trajectory.data[:exact]
    assert np.max(np.abs(got - reference), initial=0.0) <= TOLERANCE


def test_the_plant_keeps_runs_of_missed_samples_up_to_its_cap():
    plant = types.SimpleNamespace(missed=0, first_missed=None, slip_windows=[],
                                  slip_windows_dropped=0)
    for k in (3, 4, 5, 9, 11, 12):
        PlantNode._count_missed(plant, k)
    assert plant.slip_windows == [[3, 5], [9, 9], [11, 12]]
    assert (plant.missed, plant.first_missed) == (6, 3)
    for k in range(20, 20 + 2 * (MAX_SLIP_WINDOWS + 5), 2):   # isolated misses
        PlantNode._count_missed(plant, k)
    assert len(plant.slip_windows) == MAX_SLIP_WINDOWS
    assert plant.slip_windows_dropped == 3 + MAX_SLIP_WINDOWS + 5 - MAX_SLIP_WINDOWS


def test_overflow_inside_a_plant_step_is_a_divergence_like_simulate(ros_context, ros_executor):
    # Without compensation at tau = 0.05, exp(-x3) overflows within an RK4 step while |x| is
    # still below the bound (see test_cli): the plant node must stop as diverged, not crash.
    params = example1(**{"tau.offset": 0.05, "method": "no-compensation", "duration": 1.0})
    reference = simulate(params)
    assert "could not be integrated" in reference.diagnosis
    outcome = run_in_process(params, ros_context, executor=ros_executor)
    assert outcome.state == "diverged"
    assert outcome.result.diagnosis == reference.diagnosis
    assert outcome.result.steps == reference.steps
    got, want = outcome.result.trajectory.data, reference.trajectory.data
    assert got.shape == want.shape and np.max(np.abs(got - want)) <= TOLERANCE
