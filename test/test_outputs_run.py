"""`dosc-ros run` outputs under signals (issue 9): Ctrl-C then repeated SIGINT/SIGTERM while
the nodes stop and the files are written leaves whole files equal to `simulate` (exit 130,
no `.tmp`); an early Ctrl-C leaves no null `rejected` count."""

from __future__ import annotations

import ast
import json
import os
import re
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
from test_outputs import hammer, leftovers, read_until  # noqa: E402

pytestmark = pytest.mark.ros


def start_run(out, duration=30):
    return subprocess.Popen(
        [sys.executable, "-m", "dosc_ros.cli", "run", "--example", "1", "--tau", "0.1",
         "--duration", str(duration), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "MPLBACKEND": "Agg"})


def children_gone(stderr_text):
    pids = ast.literal_eval(re.search(r"pids (\{.*?\})", stderr_text).group(1))
    for pid in pids.values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@pytest.mark.slow
@pytest.mark.parametrize("first_signal", [signal.SIGINT, signal.SIGHUP], ids=["SIGINT", "SIGHUP"])
def test_repeated_signals_while_run_stops_and_writes_lose_no_sample(ros_domain, tmp_path,
                                                                     first_signal):
    out = tmp_path / "run"
    proc = start_run(out)
    try:
        first = read_until(proc, "loop started", 60)
        assert "pids" in first and "loop started" in first, first
        # Let the loop run a while (the trajectory grows), then Ctrl-C and keep signalling
        # through the nodes' stop and the writing of the files.
        time.sleep(2.0)
        proc.send_signal(first_signal)   # SIGHUP: the terminal was closed
        sent = hammer(proc)
        rest = proc.stderr.read()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stderr = first + rest
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and sent > 5, (sent, stderr)
    children_gone(first)
    assert leftovers(out) == []
    summary = json.loads((out / "summary.json").read_text())
    header, data = read_csv(out / "trajectory.csv")
    assert summary["outcome"] == "interrupted"
    assert data.shape == (summary["steps"], len(header)) and summary["steps"] > 0
    # simulate's run of the rows kept (its first rows are those of the 30 s run).
    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 30.0})
    reference = simulate({**params, "duration": len(data) * 0.001}).trajectory.data
    # Every sample received is kept: the last ones, received from one node only, have the
    # other's columns empty (summary.json partial_rows); every value present is simulate's.
    whole = (summary["partial_rows"] or {}).get("from", len(data))
    present = ~np.isnan(data)
    assert present[:whole].all()
    assert np.array_equal(data[present], reference[present])
    for role, counts in summary["rejected"].items():
        assert isinstance(counts, dict), (role, counts)


@pytest.mark.slow
def test_an_early_ctrl_c_leaves_no_null_rejected_count(ros_domain, tmp_path):
    out = tmp_path / "run"
    proc = start_run(out)
    try:
        first = read_until(proc, "pids", 60)   # the nodes are starting, far from matched
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=90)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, first + rest
    assert "Traceback" not in first + rest
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "interrupted"
    assert set(summary["rejected"]) == {"plant", "actuator", "controller", "recorder"}
    for role, counts in summary["rejected"].items():
        assert isinstance(counts, dict), (role, counts)
        assert all(isinstance(v, int) for v in counts.values()), (role, counts)
    # A node whose status never came is named, not reported as a clean zero.
    for role in summary["rejected_unreported"]:
        assert summary["rejected"][role] == {}


def test_the_recorder_allocates_for_the_samples_it_received_not_the_run(ros_context):
    from dosc_ros.ros.messages import applied_fields, internals_fields, make_array_message
    from dosc_ros.ros.recorder import Recorder

    steps = 86_400_000                    # a 24 h run at 1 ms (preallocated: 18.7 GB)
    recorder = Recorder(3, steps, context=ros_context, node_name="chunk_recorder")
    try:
        assert recorder.x.nbytes == recorder.applied.nbytes == 0
        applied = make_array_message(applied_fields(3))
        internals = make_array_message(internals_fields(3))
        for k in (0, 1, 5_000_000):       # two chunks: rows 0-4095 and the one of 5e6
            applied.data = [float(k), k * 0.001] + [0.5] * (len(applied_fields(3)) - 2)
            internals.data = [float(k), k * 0.001] + [0.25] * (len(internals_fields(3)) - 2)
            recorder.on_applied(applied)
            recorder.on_internals(internals)
        chunk = 4096 * 8
        assert recorder.x.nbytes == 2 * chunk * 3 and recorder.applied.nbytes == 2 * chunk
        assert recorder.truth.nbytes == 0   # no truth_of given: the truth stays absent
        assert recorder.internals.nbytes == 2 * chunk * len(internals_fields(3))
        assert recorder.complete_rows(2) and not recorder.complete_rows(3)
        traj, _ = recorder.trajectory(2, 0.001)
        assert traj.data[:, 1].tolist() == [0.5, 0.5] and len(traj) == 2
    finally:
        recorder.destroy_node()
