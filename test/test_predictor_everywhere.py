"""The predictor is selectable everywhere a method is: simulate, run (the nodes), sweep, margin.

Short runs of Example 2 at tau = 1 s: the point is that each entry point takes the
method unchanged and gives the core's numbers, not the tracking quality (that is
``test_predictor_controller.py``'s closed-loop test).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import sweep_and_margin
from dosc_ros.cli import main as cli_main
from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.simulator import simulate

TOLERANCE = 1e-9


def predictor_params(**overrides):
    return load_suite_params(example_config_path(2), {
        "method": "predictor", "tau.offset": 1.0, "tau.amplitude": 0.0, "duration": 0.2,
        **overrides})


def test_simulate_command_runs_the_predictor(tmp_path):
    out = tmp_path / "sim"
    code = cli_main(["simulate", "--example", "2", "--method", "predictor", "--tau", "1",
                     "--duration", "0.2", "--no-figures", "--out", str(out)])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "predictor" and summary["finished"] is True
    assert summary["steps"] == 200


def test_sweep_and_margin_take_the_predictor(tmp_path):
    # A 0.3 s run has no last-10 s window worth the name, so the verdicts mean little here;
    # what is checked is that the margin search runs the method and reports a bracket.
    table, report = sweep_and_margin(
        tmp_path, "predictor", ["--example", 2, "--taus", 1.0],
        ["--example", 2, "--start", 0.5, "--max-tau", 1.0, "--resolution", 0.25])
    assert "predictor" in table
    assert "predictor" in json.dumps(report)


def lockstep_difference(params, ros_context, ros_executor, samples: int) -> float:
    """The largest difference between a lock-step run of the nodes and ``simulate``."""
    pytest.importorskip("rclpy")
    from dosc_ros.nodes.inprocess import run_in_process

    outcome = run_in_process(params, ros_context, executor=ros_executor)
    assert outcome.state == "finished", outcome.fault
    got, want = outcome.result.trajectory.data, simulate(params).trajectory.data
    assert got.shape == want.shape == (samples, len(outcome.result.trajectory.columns))
    return float(np.max(np.abs(got - want)))


@pytest.mark.ros
def test_lockstep_nodes_run_the_predictor_like_simulate(ros_context, ros_executor):
    assert lockstep_difference(predictor_params(), ros_context, ros_executor, 200) <= TOLERANCE


@pytest.mark.ros
def test_predictor_internals_and_estimates_on_the_topics(ros_context, ros_executor):
    pytest.importorskip("rclpy")
    from conftest import topics_of_two_states

    estimates, row, expected = topics_of_two_states(
        predictor_params(), [[0.0, 0.0, 0.0], [0.001, 0.01, 0.02]], ros_context, ros_executor)
    # The estimates topic carries the predictor's F_hat.
    assert list(estimates.data) == [1, 0.001, *expected[1].d_hat]
    assert expected[1].d_hat == expected[1].extras["F_hat"]
    assert row["sigma"] == expected[1].extras["sigma"] == pytest.approx(1.001)
    assert [row[f"P{i}"] for i in (1, 2, 3)] == expected[1].extras["P"]
    assert [row[f"F_hat{i}"] for i in (1, 2, 3)] == expected[1].extras["F_hat"]
    thetas = [name for name in row if name.startswith("theta")]
    assert [row[name] for name in thetas] == expected[1].extras["theta"]


@pytest.mark.ros
def test_realtime_nodes_run_the_predictor(ros_context, ros_executor):
    """Real time on a shared machine misses deadlines by load: asserted is what holds under
    any load (the run ends cleanly with latency figures, and every sample before the first
    missed deadline is simulate's sample at the same dt)."""
    pytest.importorskip("rclpy")
    from dosc_ros.nodes.inprocess import run_in_process

    params = predictor_params(**{"dt": 0.005, "duration": 0.2, "mode": "realtime"})
    outcome = run_in_process(params, ros_context, executor=ros_executor)
    assert outcome.state in ("finished", "diverged"), outcome.fault
    plant = outcome.plant_status
    # tau = 1 s: the torques are released ahead of their states (latency 0).
    assert plant["latency_samples"] >= 1 and plant["latency_median_s"] >= 0
    exact = min(k for k in (plant["first_missed"], outcome.result.extras["first_gap"],
                            outcome.result.steps) if k is not None)
    reference = simulate({**params, "mode": "lockstep"}).trajectory.data[:exact]
    got = outcome.result.trajectory.data[:exact]
    assert np.max(np.abs(got - reference), initial=0.0) <= TOLERANCE


# --- the disturbance forecaster and configured disturbances, everywhere ----------------
# A forecaster that switches on early (window 1 s, AR(2), back-test over 2 origins) on a
# plant whose disturbance is given in the parameters, so that a short run exercises the
# forecast branch of the prediction.
FORECASTING = {
    "plant": "example2-shifted-disturbance", "tau.offset": 0.3, "tau.amplitude": 0.0,
    "duration": 1.6,
    "predictor.disturbance_model": "ar", "predictor.ar_order": 2,
    "predictor.ar_window": 1.0, "predictor.ar_backtest_origins": 2,
    "disturbance.source": "parameters", "disturbance.amplitudes": [0.3, 0.2, 0.3],
    "disturbance.frequencies": [0.55, 1.3, 2.3], "disturbance.phases": [0.5, 1.0, 2.0],
    "disturbance.channels": [1, 2, 3]}


def forecasting_config(tmp_path, settings=None, base="example2.yaml"):
    """``config/<base>`` with ``settings`` (default :data:`FORECASTING`) written into it."""
    import yaml

    from dosc_ros.core.config import config_dir
    tree = yaml.safe_load((config_dir() / base).read_text())
    blocks = {"plant": "/**/plant", "disturbance": "/**/plant"}
    for name, value in (FORECASTING if settings is None else settings).items():
        head, _, leaf = name.partition(".")
        block = tree[blocks.get(head, "/**/controller" if head == "predictor" else "/**")]
        target = block["ros__parameters"]
        if leaf:
            target = target.setdefault(head, {})
            name = leaf
        target[name] = value
    path = tmp_path / "forecasting.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def test_the_forecast_branch_runs_in_simulate_and_uses_the_configured_disturbance():
    from dosc_ros.core.simulator import Loop
    params = predictor_params(**FORECASTING)
    loop = Loop(params)
    result = loop.run()
    assert result.finished
    assert loop.controller.residual.forecaster.any_active
    assert loop.plant.d(1.0) == pytest.approx([0.3 * np.sin(1.05), 0.2 * np.sin(2.3),
                                               0.3 * np.sin(4.3)], abs=1e-15)
    # Not the hold's numbers: the forecast changed the commands once it switched on.
    hold = simulate({**params, "predictor.disturbance_model": "hold"}).trajectory.data
    assert np.max(np.abs(hold - result.trajectory.data)) > 1e-6


def sweep_and_margin_agree_with_simulate(tmp_path, config, params, margin_start: float):
    """``sweep`` at ``params``' tau gives simulate's rms; ``margin`` from ``margin_start`` runs."""
    example, tau, duration = str(2 if params["plant"].startswith("example2") else 1), \
        str(params["tau.offset"]), str(params["duration"])
    out = tmp_path / "sweep"
    code = cli_main(["sweep", "--example", example, "--config", str(config), "--taus", tau,
                     "--methods", "predictor", "--duration", duration, "--jobs", "1",
                     "--out", str(out)])
    assert code == 0
    import csv
    with open(out / "runs.csv", newline="", encoding="utf-8") as stream:
        (row,) = list(csv.DictReader(stream))
    from dosc_ros.core.simulator import summarise
    want = summarise(simulate(params), params)["rms_error_last10s"]
    assert float(row["rms_error_last10s"]) == pytest.approx(want, rel=1e-12)
    out = tmp_path / "margin"
    code = cli_main(["margin", "--example", example, "--config", str(config), "--methods",
                     "predictor", "--start", str(margin_start), "--max-tau", tau,
                     "--resolution", "0.2", "--duration", duration, "--jobs", "1",
                     "--out", str(out)])
    assert code == 0
    report = json.loads((out / "margin.json").read_text())
    assert "predictor" in json.dumps(report)
    return want


def test_sweep_and_margin_take_the_forecaster_from_a_config_file(tmp_path):
    sweep_and_margin_agree_with_simulate(tmp_path, forecasting_config(tmp_path),
                                         predictor_params(**FORECASTING), 0.1)


@pytest.mark.ros
def test_lockstep_nodes_run_the_forecaster_like_simulate(ros_context, ros_executor):
    params = predictor_params(**FORECASTING)
    assert lockstep_difference(params, ros_context, ros_executor, 1600) == 0.0


# --- the declared basis (predictor.basis: declared) on Example 1, everywhere ------------------
# Example 1's declared terms (core/plants.py, EXAMPLE1_BASIS), the nonlinear prediction, the
# model clamped to the states seen, the forecaster; short runs at tau = 0.3 s.
DECLARED = {"tau.offset": 0.3, "tau.amplitude": 0.0, "duration": 0.4,
            "predictor.basis": "declared", "predictor.model_input_clamp": True,
            "predictor.disturbance_model": "ar", "predictor.max_step": 0.002}


def declared_params(**overrides):
    return load_suite_params(example_config_path(1), {"method": "predictor", **DECLARED,
                                                      **overrides})


@pytest.mark.slow
def test_sweep_and_margin_take_the_declared_basis_from_a_config_file(tmp_path):
    config = forecasting_config(tmp_path, DECLARED, base="example1.yaml")
    want = sweep_and_margin_agree_with_simulate(tmp_path, config, declared_params(), 0.1)
    # Not the generic basis's number: the sweep ran the declared one.
    generic = declared_params(**{"predictor.basis": "generic",
                                 "predictor.model_input_clamp": False})
    from dosc_ros.core.simulator import summarise
    assert want != summarise(simulate(generic), generic)["rms_error_last10s"]


def test_simulate_command_runs_the_declared_basis(tmp_path):
    config = forecasting_config(tmp_path, DECLARED, base="example1.yaml")
    out = tmp_path / "sim"
    code = cli_main(["simulate", "--config", str(config), "--method", "predictor",
                     "--duration", "0.2", "--no-figures", "--no-bag", "--out", str(out)])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] is True and summary["steps"] == 200


@pytest.mark.ros
def test_lockstep_nodes_run_the_declared_basis_like_simulate(ros_context, ros_executor):
    assert lockstep_difference(declared_params(), ros_context, ros_executor, 400) == 0.0


# --- the declared disturbance model (predictor.disturbance_model: harmonic), everywhere -------
# Example 2 with configured disturbances, their frequencies declared to the controller.
HARMONIC = {**{k: v for k, v in FORECASTING.items() if not k.startswith("predictor.")},
            "duration": 0.4, "predictor.disturbance_model": "harmonic",
            "predictor.harmonic_frequencies": [0.55, 1.3, 2.3],
            "predictor.harmonic_channels": [1.0, 2.0, 3.0]}


def test_sweep_and_margin_take_the_harmonic_model_from_a_config_file(tmp_path):
    params = predictor_params(**HARMONIC)
    want = sweep_and_margin_agree_with_simulate(
        tmp_path, forecasting_config(tmp_path, HARMONIC), params, 0.1)
    # Not the hold's number: the sweep ran the harmonic model.
    from dosc_ros.core.simulator import summarise
    hold = {**params, "predictor.disturbance_model": "hold"}
    assert want != summarise(simulate(hold), hold)["rms_error_last10s"]


@pytest.mark.ros
def test_lockstep_nodes_run_the_harmonic_model_like_simulate(ros_context, ros_executor):
    params = predictor_params(**HARMONIC)
    assert lockstep_difference(params, ros_context, ros_executor, 400) == 0.0
