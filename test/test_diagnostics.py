"""Health where ROS tools look for it (issue 25, item 4).

- each node publishes ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics``: level from
  its state and counts, its status fields as values, the final word at the run's end;
- node processes started on their own log a line on start, on the run's start and on its
  end, and exit 0 ``linger_after_run`` s after the run;
- ``dosc-ros echo`` of a topic without a publisher says so after a few seconds.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402

from conftest import spin_until  # noqa: E402
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.ros.diagnostics import key_values, level_of  # noqa: E402

pytestmark = pytest.mark.ros
ROLES = ("plant", "actuator", "controller")


def test_level_follows_state_and_counts():
    ok = {"state": "running", "counters": {"length": 0}, "unmatched": [], "k": 5}
    assert level_of(ok) == (DiagnosticStatus.OK, "running")
    level, message = level_of({**ok, "counters": {"length": 2, "foreign": 1}})
    assert level == DiagnosticStatus.WARN and "foreign 1" in message and "length 2" in message
    assert level_of({**ok, "late": 3})[0] == DiagnosticStatus.WARN
    assert level_of({**ok, "unmatched": ["controller/command matched to 0 of 1"]})[0] \
        == DiagnosticStatus.WARN
    assert level_of({**ok, "state": "waiting", "unmatched": ["x"]})[0] == DiagnosticStatus.OK
    level, message = level_of({**ok, "state": "diverged", "diagnosis": "|x| > 1e6"})
    assert level == DiagnosticStatus.ERROR and message == "diverged: |x| > 1e6"
    assert level_of({**ok, "state": "stalled"})[0] == DiagnosticStatus.ERROR
    values = {kv.key: kv.value for kv in key_values({**ok, "counters": {"late": 4}})}
    assert values["rejected.late"] == "4" and values["k"] == "5" and values["state"] == "running"


def test_each_node_publishes_its_health_on_diagnostics(ros_context, ros_executor):
    from dosc_ros.nodes.inprocess import run_in_process

    arrays = []
    probe = rclpy.create_node("diagnostics_watch", context=ros_context)
    probe.create_subscription(DiagnosticArray, "/diagnostics", arrays.append,
                              QoSProfile(depth=100))   # a default-QoS reader
    ros_executor.add_node(probe)
    try:
        params = load_suite_params(example_config_path(1), {"tau.offset": 0.1,
                                                            "duration": 0.5})
        outcome = run_in_process(params, ros_context, executor=ros_executor,
                                 run_id="0123abcd0123abcd")
        assert outcome.state == "finished"
        names = {f"/dosc/{role}" for role in ROLES}

        def final():
            last = {}
            for array in arrays:
                for status in array.status:
                    last[status.name] = status
            return last

        assert spin_until(ros_executor, lambda: names <= {
            name for name, status in final().items() if status.message == "finished"}, 5.0)
        steps = round(0.5 / params["dt"])
        for name in names:
            status = final()[name]
            values = {kv.key: kv.value for kv in status.values}
            assert status.level == DiagnosticStatus.OK, (name, status.message)
            assert status.hardware_id == "dosc_ros"
            assert values["state"] == "finished" and values["run_id"] == "0123abcd0123abcd"
            assert int(values["k"]) in (steps - 1, steps), (name, values["k"])
            assert {"rejected.foreign", "rejected.length", "rejected.stale"} <= set(values)
            assert all(values[key] == "0" for key in values if key.startswith("rejected."))
        assert all(array.header.stamp.sec > 0 for array in arrays)
    finally:
        ros_executor.remove_node(probe)
        probe.destroy_node()


@pytest.mark.slow
def test_node_processes_log_each_stage_and_exit_after_their_run(ros_domain, tmp_path):
    from dosc_ros.core.config import node_params
    from dosc_ros.ros.processes import write_params_file

    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 0.3,
                                                        "linger_after_run": 1.0})
    params_file = write_params_file(tmp_path / "params.yaml", params)
    assert node_params(params, "plant")["linger_after_run"] == 1.0
    env = {**os.environ, "RCUTILS_LOGGING_BUFFERED_STREAM": "0"}
    procs = {role: subprocess.Popen(
        [sys.executable, "-m", f"dosc_ros.nodes.{role}_node", "--ros-args",
         "--params-file", str(params_file), "-r", "__ns:=/lingering"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        for role in ROLES}
    try:
        for role, proc in procs.items():
            output, _ = proc.communicate(timeout=90)
            assert proc.returncode == 0, (role, output)
            lines = output.splitlines()
            started = [line for line in lines if f"started: {role} node /lingering/{role}"
                       in line]
            run_start = [line for line in lines if "run started (sample " in line]
            run_end = [line for line in lines if "run ended: finished at sample" in line]
            assert len(started) == len(run_start) == len(run_end) == 1, (role, output)
            assert "exits in 1 s" in run_end[0]
            assert lines.index(started[0]) < lines.index(run_start[0]) \
                < lines.index(run_end[0])
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.communicate()


def test_echo_without_publisher_says_so_and_keeps_waiting(ros_domain):
    proc = subprocess.Popen([sys.executable, "-m", "dosc_ros.cli", "echo", "/dosc/nobody/here",
                             "--no-publisher-wait", "1.0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            proc.communicate(timeout=8)   # it keeps waiting for a publisher
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    said = [line for line in err.splitlines() if "no publisher" in line]
    assert len(said) == 1, err
    assert "/dosc/nobody/here" in said[0] and f"ROS_DOMAIN_ID={ros_domain}" in said[0]
