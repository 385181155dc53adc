"""The Padé comparator is selectable everywhere a method is: simulate, run (the nodes), sweep,
margin; its D_hat_i on the estimates topic and its own signals on the internals topic.

As for the predictor (``test_predictor_everywhere.py``): short runs, the point being that each
entry point takes the method unchanged and gives the core's numbers.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import sweep_and_margin
from dosc_ros.cli import main as cli_main
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.simulator import simulate


def pade_params(example=1, **overrides):
    return load_suite_params(example_config_path(example), {"method": "pade", **overrides})


def test_simulate_command_runs_the_comparator_and_writes_the_figures(tmp_path):
    out = tmp_path / "sim"
    code = cli_main(["simulate", "--example", "1", "--method", "pade", "--duration", "1.5",
                     "--out", str(out)])
    assert code == 3                     # diverged (at tau = 1 s: Fig. 1's case)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "pade" and summary["finished"] is False
    assert 1.0 <= summary["diverged_at"] < 1.5
    assert (out / "tracking.png").stat().st_size > 0 and (out / "states.png").exists()


def test_sweep_and_margin_take_the_comparator(tmp_path):
    table, report = sweep_and_margin(
        tmp_path, "pade", ["--example", 2, "--taus", 0.1],
        ["--example", 1, "--start", 0.5, "--resolution", 0.25])
    assert "pade" in table
    # The search of a method that needs tau > 0 stops at one grid step, never tries tau = 0.
    runs = [run for result in report["margins"] for run in result["runs"]]
    taus = [run["tau"] for run in runs]
    assert taus and min(taus) > 0 and all(run["method"] == "pade" for run in runs)


@pytest.mark.ros
@pytest.mark.parametrize("example,overrides", [
    (1, {"tau.offset": 0.02, "duration": 0.5}),   # diverges at 0.296 s: the record up to it
    (2, {"duration": 0.2}),                        # Example 2's own tau(t) = 0.8 + 0.5 sin t
])
def test_lockstep_nodes_run_the_comparator_bit_for_bit_like_simulate(
        ros_context, ros_executor, example, overrides):
    pytest.importorskip("rclpy")
    from dosc_ros.nodes.inprocess import run_in_process

    params = pade_params(example, **overrides)
    reference = simulate(params)
    outcome = run_in_process(params, ros_context, executor=ros_executor)
    assert outcome.state == ("finished" if reference.finished else "diverged"), outcome.fault
    assert outcome.result.steps == reference.steps
    assert outcome.result.diagnosis == reference.diagnosis
    got, want = outcome.result.trajectory.data, reference.trajectory.data
    assert got.shape == want.shape
    assert np.array_equal(got, want, equal_nan=True)


@pytest.mark.ros
def test_comparator_estimates_and_internals_on_the_topics(ros_context, ros_executor):
    pytest.importorskip("rclpy")
    from conftest import topics_of_two_states
    from dosc_ros.ros.messages import labels

    estimates, row, expected = topics_of_two_states(
        pade_params(**{"tau.offset": 0.5}), [[0.5, 0.0, 0.0], [0.501, 0.01, 0.02]],
        ros_context, ros_executor)
    assert labels(estimates) == ["k", "t", "Dhat1", "Dhat2", "Dhat3"]
    assert list(estimates.data) == [1, 0.001, *expected[1].d_hat]
    assert row["v"] == expected[1].v
    assert row["u_delayed"] == expected[1].u_delayed      # the Padé estimate x_{n+1} - m v
    for name in ("x_pade", "z_pade", "alpha_last", "tau_pade"):
        assert row[name] == expected[1].extras[name]
    assert row["tau_pade"] == 0.5 and row["x_pade"] != 0.0


@pytest.mark.ros
def test_live_pade_gain_change_through_the_parameter_services(ros_context, ros_executor):
    pytest.importorskip("rclpy")
    from conftest import LiveTuning
    from rclpy.parameter import Parameter

    live = LiveTuning(pade_params(**{"tau.offset": 0.5}), ros_context, ros_executor)
    good = live.set([Parameter("pade.k_last", Parameter.Type.DOUBLE, 10.0)])
    assert good[0].successful, good[0].reason
    bad = live.set([Parameter("pade.c", Parameter.Type.DOUBLE_ARRAY, [8.0, 0.0, 15.0])])
    assert not bad[0].successful
    assert bad[0].reason == "pade.c: every entry must be > 0, got 0.0 at index 1"
    frozen = live.set([Parameter("pade.form", Parameter.Type.STRING, "half")])
    assert not frozen[0].successful and "pade.form" in frozen[0].reason   # read-only
    node_v, core_v = live.second_commands({"pade.k_last": 10.0})
    assert live.controller.applied_changes == [(1, {"pade.k_last": 10.0})]
    assert node_v == core_v


@pytest.mark.ros
def test_realtime_nodes_run_the_comparator(ros_context, ros_executor):
    """As for the predictor: what holds under any load is that the run ends cleanly with
    latency figures and every sample before the first missed deadline or skipped state is
    simulate's sample at the same dt."""
    pytest.importorskip("rclpy")
    from dosc_ros.nodes.inprocess import run_in_process

    params = pade_params(2, **{"tau.offset": 1.0, "tau.amplitude": 0.0, "dt": 0.005,
                               "duration": 0.2, "mode": "realtime"})
    outcome = run_in_process(params, ros_context, executor=ros_executor)
    assert outcome.state in ("finished", "diverged"), outcome.fault
    plant = outcome.plant_status
    assert plant["latency_samples"] >= 1 and plant["latency_median_s"] >= 0
    exact = min(k for k in (plant["first_missed"], outcome.result.extras["first_gap"],
                            outcome.result.steps) if k is not None)
    reference = simulate({**params, "mode": "lockstep"}).trajectory.data[:exact]
    got = outcome.result.trajectory.data[:exact]
    assert np.array_equal(got, reference, equal_nan=True)
