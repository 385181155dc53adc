"""The entry script `dosc-ros run` with three real node processes.

Lock-step through three processes must give `simulate`'s numbers to 1e-9 in
every column of trajectory.csv (values are written with ``repr``, so the CSV
round trip is exact), and no node process may outlive the run, whether it
finishes or is stopped by SIGTERM.
"""

from __future__ import annotations

import ast
import json
import os
import re
import selectors
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.recording import read_csv  # noqa: E402
from dosc_ros.core.simulator import simulate  # noqa: E402

pytestmark = pytest.mark.ros
TOLERANCE = 1e-9


def run_command(*args):
    return [sys.executable, "-m", "dosc_ros.cli", "run", "--no-figures", *args]


def child_pids(stderr_text: str) -> dict:
    match = re.search(r"pids (\{.*?\})", stderr_text)
    assert match, stderr_text
    return ast.literal_eval(match.group(1))


def assert_gone(pids: dict) -> None:
    for role, pid in pids.items():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)   # signal 0: "does this pid exist"; the run reaped its children


def test_run_lockstep_equals_simulate_and_leaves_no_process(ros_domain, tmp_path):
    out = tmp_path / "run"
    done = subprocess.run(run_command("--example", "1", "--tau", "0.1", "--duration", "0.3",
                                      "--out", str(out)),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert_gone(child_pids(done.stderr))
    header, data = read_csv(out / "trajectory.csv")
    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 0.3})
    reference = simulate(params).trajectory
    assert header == reference.columns
    assert data.shape == reference.data.shape
    assert np.max(np.abs(data - reference.data)) <= TOLERANCE
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "lockstep" and summary["finished"] is True
    assert summary["ros_domain_id"] == ros_domain
    assert summary["node_exit_codes"] == {"plant": 0, "actuator": 0, "controller": 0}


@pytest.mark.slow
def test_run_that_diverges_exits_3_with_the_data(ros_domain, tmp_path):
    out = tmp_path / "run"
    done = subprocess.run(run_command("--example", "1", "--tau", "1.0", "--duration", "2.0",
                                      "--out", str(out)),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 3, done.stderr
    params = load_suite_params(example_config_path(1), {"tau.offset": 1.0, "duration": 2.0})
    reference = simulate(params)
    assert f"diverged: {reference.diagnosis}" in done.stderr   # the one-line diagnosis
    assert_gone(child_pids(done.stderr))
    _, data = read_csv(out / "trajectory.csv")
    assert data.shape == reference.trajectory.data.shape
    assert np.max(np.abs(data - reference.trajectory.data)) <= TOLERANCE


@pytest.mark.slow
def test_sigterm_ends_every_child_and_leaves_readable_files(ros_domain, tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(run_command("--example", "1", "--tau", "0.1", "--duration", "30",
                                        "--out", str(out)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        selector = selectors.DefaultSelector()
        selector.register(proc.stderr, selectors.EVENT_READ)
        first = ""
        deadline = time.monotonic() + 60
        while "pids" not in first and time.monotonic() < deadline:
            if selector.select(timeout=1.0):
                first += proc.stderr.readline()
        pids = child_pids(first)
        proc.send_signal(signal.SIGTERM)
        _, rest = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, first + rest
    assert_gone(pids)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "interrupted" and summary["finished"] is False
    header, data = read_csv(out / "trajectory.csv")
    assert header[0] == "t" and data.shape[1] == len(header)


@pytest.mark.slow
def test_run_composed_equals_simulate_and_leaves_no_process(ros_domain, tmp_path):
    """`--composed`: the three nodes in one process, the same numbers bit for bit."""
    out = tmp_path / "run"
    done = subprocess.run(run_command("--composed", "--example", "1", "--tau", "0.1",
                                      "--duration", "0.3", "--out", str(out)),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    pids = child_pids(done.stderr)
    assert list(pids) == ["suite"]
    assert_gone(pids)
    header, data = read_csv(out / "trajectory.csv")
    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 0.3})
    reference = simulate(params).trajectory
    assert header == reference.columns and data.shape == reference.data.shape
    assert np.array_equal(data, reference.data)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] is True and summary["node_exit_codes"] == {"suite": 0}
