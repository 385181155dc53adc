"""Issue 22 item 5: every parameter that sets a count of steps, samples, centres or memory
has a rule on what it implies, at start-up (validate, a params file) and at a live change."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from dosc_ros.core.config import example_config_path, load_suite_params
from dosc_ros.core.parameters import ConfigError, validate
from dosc_ros.core.work_limits import MAX_PREDICTION_STEPS

REPO = Path(__file__).resolve().parents[1]


def example1(**overrides):
    return load_suite_params(example_config_path(1), overrides)


@pytest.mark.parametrize("name, value, says", [
    ("predictor.max_step", 1e-300, "RK4 steps every sample"),
    ("plant_substeps", 10 ** 6, "RK4 steps of the plant every sample"),
    ("state_queue_depth", 10 ** 7, "plant states queued in memory"),
    ("predictor.ar_order", 10 ** 4, "AR coefficients"),
    ("predictor.ar_backtest_origins", 10 ** 6, "back-test forecasts"),
    ("predictor.ar_window", 1e9, "samples held for the fit"),
    ("predictor.harmonic_frequencies", [1.0 + j for j in range(1001)], "terms"),
    ("rbf.centres", [0.0] * (10 ** 6 + 1), "centres"),
])
def test_a_parameter_implying_too_much_work_is_refused_naming_it_and_the_limit(
        name, value, says):
    params = example1(method="predictor")
    if name == "predictor.harmonic_frequencies":
        params["predictor.harmonic_channels"] = [1.0] * len(value)
    with pytest.raises(ConfigError, match=f"^{name}: .*{says}.*limit") as caught:
        validate({**params, name: value})
    assert len(str(caught.value).splitlines()) == 1


def test_the_prediction_bound_follows_the_delay():
    """The steps a sample are the delay over max_step: the same max_step passes a short
    delay and is refused for a long one."""
    step = 1.0 / MAX_PREDICTION_STEPS
    validate(example1(**{"method": "predictor", "tau.offset": 0.5, "predictor.max_step": step}))
    with pytest.raises(ConfigError, match="raise max_step to >= 1.5e-06"):
        validate(example1(**{"method": "predictor", "tau.offset": 1.5,
                             "predictor.max_step": step}))


def test_the_defaults_and_the_shipped_configurations_pass():
    for path in sorted((REPO / "config").glob("*.yaml")):
        load_suite_params(path, {})


def test_simulate_with_such_a_params_file_is_one_line_exit_2(tmp_path):
    config = tmp_path / "tiny_step.yaml"
    config.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "method": "predictor", "predictor": {"max_step": 1e-300}}}}))
    proc = subprocess.run([sys.executable, "-m", "dosc_ros.cli", "simulate", "--example", "1",
                           "--config", str(config), "--duration", "0.01", "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120,
                          cwd=REPO, env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "predictor.max_step" in lines[0] and "limit" in lines[0], \
        proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.ros
def test_a_live_max_step_that_implies_too_many_steps_is_refused(ros_context, ros_executor):
    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from conftest import LiveTuning

    params = example1(method="predictor")
    live = LiveTuning(params, ros_context, ros_executor)
    try:
        (result,) = live.set([Parameter("predictor.max_step", Parameter.Type.DOUBLE, 1e-300)])
        assert not result.successful
        assert result.reason.startswith("predictor.max_step: ") and "limit" in result.reason
        assert live.controller.get_parameter("predictor.max_step").value == \
            params["predictor.max_step"]
        (ok,) = live.set([Parameter("predictor.max_step", Parameter.Type.DOUBLE, 0.001)])
        assert ok.successful, ok.reason
    finally:
        live.controller.destroy_node()
        live.probe.node.destroy_node()
