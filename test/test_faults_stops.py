"""Issue 22: how runs stop and what they say: an early Ctrl-C, a real-time stall,
``record`` after its suite was stopped by the user."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from dosc_ros.commands.run_summary import missed_quality
from dosc_ros.ros import processes
from run_process import node_pids, read_until, run_with_a_stall

pytestmark = pytest.mark.ros

#: Seconds the actuator is stopped in the stall test.
STALL = 2.0
SLEEPER = [sys.executable, "-c", "import time; time.sleep(120)"]


def test_stop_signals_every_child_at_once_and_terminates_those_still_ignoring_sigint(
        tmp_path, monkeypatch):
    """The children ignore SIGINT until their node installs its handler (as while they
    import): each used to be waited on for the whole grace in turn."""
    monkeypatch.setattr(processes, "node_command", lambda *args, **kw: SLEEPER)
    nodes = processes.NodeProcesses(tmp_path / "p.yaml", "/dosc", tmp_path / "logs")
    nodes.start()
    try:
        deadline = time.monotonic() + 10.0
        while not all(processes.ignores_sigint(pid) for pid in nodes.pids.values()):
            assert time.monotonic() < deadline, "children never ignored SIGINT"
            time.sleep(0.01)
        began = time.monotonic()
        codes = nodes.stop(grace=5.0)
        took = time.monotonic() - began
    finally:
        for pid in nodes.pids.values():
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    assert codes == {role: -signal.SIGTERM for role in processes.ROLES}
    assert took < 5.0, f"stop waited {took:.1f} s: a grace period was spent on a child"


@pytest.mark.slow
def test_an_early_ctrl_c_ends_run_and_its_nodes_within_seconds(ros_domain, tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "dosc_ros.cli", "run", "--example", "1",
                             "--duration", "30", "--no-figures", "--no-bag", "--out",
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        said = read_until(proc, "pids", 60.0)
        pids = set(node_pids(said).values())
        assert len(pids) == 3, said
        began = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=60)
        took = time.monotonic() - began
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=30)
    print(f"early Ctrl-C: run exited {proc.returncode} after {took:.2f} s")
    assert proc.returncode == 130, said + rest
    assert "Traceback" not in rest, rest
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    # Before: 12-18 s (5 s per child in turn); the stop itself now waits no grace period.
    assert took < 6.0, f"{took:.1f} s"


@pytest.mark.serial
@pytest.mark.slow
def test_a_real_time_stall_of_the_actuator_warns_and_is_not_clean(ros_domain, tmp_path):
    """Issue 22 item 12: the actuator stopped (SIGSTOP) for STALL s of a real-time run: the
    plant integrates those samples with the held torque (within silence_timeout: no node
    is reported silent). Whether the loop then recovers (finished, exit 0, as measured in
    the issue) or diverges (exit 3, as measured here under load) the missed samples are
    said in a warning and summary.json's quality is degraded."""
    out = tmp_path / "run"
    returncode, said = run_with_a_stall(out, duration=8, stall=STALL, options=["--no-bag"])
    summary = json.loads((out / "summary.json").read_text())
    print(f"stall: outcome {summary['outcome']}, missed {summary['missed']}, quality "
          f"{summary['quality']}, exit {returncode}")
    assert (summary["outcome"], returncode) in (("finished", 0), ("diverged", 3)), said
    assert summary["missed"] > 0.001 * summary["steps"], summary["missed"]
    assert summary["quality"] == "degraded"
    (note,) = summary["quality_notes"]
    assert f"{summary['missed']} of {summary['steps']} samples missed their torque" in note
    assert f"dosc-ros run: warning: {note}" in said, said


def test_missed_samples_within_the_tolerance_are_clean():
    params = {"missed_tolerance": 0.001}
    assert missed_quality(params, 0, 8000) == ("clean", None)
    assert missed_quality(params, 8, 8000) == ("clean", None)
    quality, note = missed_quality(params, 9, 8000, 120)
    assert quality == "degraded" and note.startswith("9 of 8000 samples missed their torque")
    assert "the first at sample 120" in note and "missed_tolerance 0.001" in note


@pytest.mark.slow
def test_nodes_still_reading_a_large_configuration_are_named_as_starting_up(
        ros_domain, tmp_path):
    """Issue 22 item 13: 200 000 RBF centres take the nodes long to read (rcl parses the
    params file in each node): the run says they are still starting, not that discovery
    failed."""
    config = tmp_path / "centres.yaml"
    # Written as JSON (a YAML document too, as a user's flow-style file): PyYAML's dumper
    # took 2 CPU-s over these numbers.
    config.write_text(json.dumps({"/**": {"ros__parameters": {"rbf": {
        "centres": [j / 1000 for j in range(200_000)]}}}}))
    proc = subprocess.run([sys.executable, "-m", "dosc_ros.cli", "run", "--example", "1",
                           "--tau", "0.1", "--config", str(config), "--duration", "0.05",
                           "--no-figures", "--no-bag", "--discovery-timeout", "3",
                           "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    (line,) = [line for line in proc.stderr.splitlines() if "error" in line]
    assert "start-up incomplete after 3 s: not on the ROS graph yet" in line, line
    assert "controller" in line and "--discovery-timeout" in line
    assert "discovery incomplete" not in proc.stderr


@pytest.mark.slow
def test_record_says_its_suite_was_stopped_not_that_a_node_went_silent(
        ros_context, ros_executor, tmp_path):
    """Issue 22 item 13: the suite (started by hand) stopped by its user mid-run."""
    import rclpy
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Empty, String

    from conftest import spin_until
    from dosc_ros.core.config import example_config_path, load_suite_params
    from dosc_ros.ros.messages import TOPICS
    from dosc_ros.ros.processes import NodeProcesses, write_params_file
    from dosc_ros.ros.qos import status_qos

    plant_status = {}
    watch = rclpy.create_node("stop_watch", namespace="/dosc", context=ros_context)
    watch.create_subscription(String, TOPICS["plant_status"],
                              lambda m: plant_status.update(json.loads(m.data)), status_qos())
    ros_executor.add_node(watch)

    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1,
                                                        "duration": 300.0})
    params_file = write_params_file(tmp_path / "params.yaml", params)
    out = tmp_path / "record"
    record = None
    nodes = NodeProcesses(params_file, "/dosc", tmp_path / "logs")
    try:
        nodes.start()
        record = subprocess.Popen([sys.executable, "-m", "dosc_ros.cli", "record",
                                   "--no-figures", "--out", str(out), "--timeout", "60"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        said = read_until(record, "recording /dosc", 90.0)
        assert "recording /dosc" in said, said
        start = watch.create_publisher(Empty, "/dosc/plant/start", QoSProfile(depth=10))
        # As test_bag's record test: start once the recorder is on the graph.
        assert spin_until(ros_executor, lambda: start.get_subscription_count() >= 1
                          and watch.count_subscribers("/dosc/controller/internals") >= 1, 60.0)
        start.publish(Empty())
        # The user's Ctrl-C on the suite, once the loop runs (the plant's status says so).
        assert spin_until(ros_executor, lambda: plant_status.get("state") == "running"
                          and plant_status.get("k", -1) > 0, 90.0), plant_status
        nodes.stop()
        _, rest = record.communicate(timeout=120)
    finally:
        nodes.stop()
        ros_executor.remove_node(watch)
        watch.destroy_node()
        if record is not None and record.poll() is None:
            record.kill()
            record.communicate(timeout=30)
    print(f"record after a user stop: exit {record.returncode}: "
          + " | ".join(line for line in rest.splitlines() if "error" in line))
    assert record.returncode == 1, said + rest
    assert "the suite was stopped outside dosc-ros record" in rest, rest
    assert "node silent" not in rest
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "stopped"


def test_config_naming_a_folder_says_it_is_a_folder(tmp_path):
    for command in ("simulate", "sweep"):
        proc = subprocess.run([sys.executable, "-m", "dosc_ros.cli", command, "--example", "1",
                               "--config", str(tmp_path), "--out", str(tmp_path / "out")],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, proc.stderr
        assert f"--config: cannot read {str(tmp_path)!r}: is a folder, not a params file" \
            in proc.stderr, proc.stderr
