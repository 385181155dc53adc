"""The PID baseline is selectable everywhere a method is: simulate, run (the nodes), sweep,
margin and study; its terms on the internals topic.

As for the Padé comparator (``test_pade_everywhere.py``): short runs, the point being that
each entry point takes the method unchanged and gives the core's numbers.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import sweep_and_margin
from dosc_ros.cli import main as cli_main
from dosc_ros.core.config import example_config_path, load_suite_params, write_params_file
from dosc_ros.core.simulator import simulate

GAINS = {"pid.p": 20.0, "pid.i": 5.0, "pid.d": 5.0, "pid.derivative_filter": 0.5}


def pid_params(example=1, **overrides):
    return load_suite_params(example_config_path(example), {"method": "pid", **GAINS,
                                                            **overrides})


def test_simulate_command_takes_the_pid_and_its_params_file(tmp_path):
    config = write_params_file(tmp_path / "pid.yaml", pid_params(**{"duration": 1.0}))
    out = tmp_path / "sim"
    code = cli_main(["simulate", "--config", str(config), "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "pid" and summary["steps"] == 1000
    assert code == (0 if summary["finished"] else 3)
    reference = simulate(pid_params(**{"duration": 1.0}))
    assert summary["steps"] == reference.steps


def test_sweep_and_margin_take_the_pid(tmp_path):
    table, report = sweep_and_margin(
        tmp_path, "pid", ["--example", 2, "--taus", 0.1],
        ["--example", 1, "--start", 0.5, "--resolution", 0.25])
    assert "pid" in table
    runs = [run for result in report["margins"] for run in result["runs"]]
    assert runs and all(run["method"] == "pid" for run in runs)


def test_study_takes_the_pid(tmp_path):
    spec = tmp_path / "study.yaml"
    spec.write_text("name: pid-study\nbase: {example: 1}\nmethods: [pid]\nduration: 1.5\n"
                    "set: {pid.p: 20.0, pid.d: 5.0, tau.offset: 0.1}\n"
                    "grid:\n  pid.i: [0.0, 5.0]\n")
    assert cli_main(["study", str(spec), "--jobs", "1", "--out", str(tmp_path / "s")]) == 0
    rows = [json.loads(line) for line in (tmp_path / "s" / "runs.jsonl").read_text()
            .splitlines()]
    assert len(rows) == 2 and rows[0]["rms_error"] != rows[1]["rms_error"]


@pytest.mark.ros
def test_lockstep_nodes_run_the_pid_bit_for_bit_like_simulate(ros_context, ros_executor):
    pytest.importorskip("rclpy")
    from dosc_ros.nodes.inprocess import run_in_process

    params = pid_params(2, duration=0.3)
    reference = simulate(params)
    outcome = run_in_process(params, ros_context, executor=ros_executor)
    assert outcome.state == ("finished" if reference.finished else "diverged"), outcome.fault
    assert outcome.result.steps == reference.steps
    got, want = outcome.result.trajectory.data, reference.trajectory.data
    assert got.shape == want.shape
    assert np.array_equal(got, want, equal_nan=True)


@pytest.mark.ros
def test_pid_terms_on_the_internals_topic(ros_context, ros_executor):
    pytest.importorskip("rclpy")
    from conftest import topics_of_two_states

    _, row, expected = topics_of_two_states(
        pid_params(**{"tau.offset": 0.5}), [[0.5, 0.0, 0.0], [0.501, 0.01, 0.02]],
        ros_context, ros_executor)
    assert row["v"] == expected[1].v
    for name in ("p_term", "i_term", "d_term", "error_filtered"):
        assert row[name] == expected[1].extras[name]
