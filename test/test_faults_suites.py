"""Suites side by side and stops, with real processes (`dosc-ros run` and single nodes).

- A second `dosc-ros run` on the domain and namespace of a running one is refused at
  start-up (exit 2, one line naming ``ROS_DOMAIN_ID`` and ``--namespace``), and the
  first one is not disturbed.
- Two started at the same moment are never mixed: each is refused or equals its own
  ``simulate`` run (the two use different delays, so one sample of the other shows).
- A node stopped by SIGINT or SIGTERM exits 0 with no traceback in its log; a `run`
  killed by SIGKILL leaves no node running, and no node log with a traceback.
- The same for the composed suite (`run --composed`, one process ``suite_node``): stopped
  by SIGINT or SIGTERM it exits 0 with a clean log, directly and under `run`; after `run`
  is killed by SIGKILL it is gone.

Every wait is bounded and every process is killed in ``finally``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from std_msgs.msg import String  # noqa: E402

from conftest import spin_until  # noqa: E402
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.recording import read_csv  # noqa: E402
from dosc_ros.core.simulator import simulate  # noqa: E402
from dosc_ros.ros.messages import TOPICS  # noqa: E402
from dosc_ros.ros.processes import node_command, write_params_file  # noqa: E402
from dosc_ros.ros.qos import status_qos  # noqa: E402
from test_faults_processes import ROLES, Probe, Run, assert_clean_logs  # noqa: E402

pytestmark = pytest.mark.ros
REFUSAL = "another suite runs on ROS_DOMAIN_ID="


def equals_simulate(out_dir, tau: float, duration: float) -> bool:
    params = load_suite_params(example_config_path(1), {"tau.offset": tau,
                                                        "duration": duration})
    want = simulate(params).trajectory.data
    _, got = read_csv(out_dir / "trajectory.csv")
    return got.shape == want.shape and bool(np.array_equal(got, want))


def assert_refused(run: Run, code: int) -> None:
    assert code == 2, run.err
    lines = [line for line in run.err.splitlines() if "error" in line]
    assert len(lines) == 1 and REFUSAL in lines[0], run.err
    assert "ROS_DOMAIN_ID" in lines[0] and "--namespace" in lines[0], lines[0]
    assert "Traceback" not in run.err


@pytest.mark.slow      # the host's suite lock refuses the second at once: no timing here
def test_a_second_suite_on_the_same_domain_and_namespace_is_refused(
        ros_context, ros_executor, tmp_path):
    # 300 s: it must still run when the second one starts (a 30 s run ends in about 12 s)
    first = Run("--example", "1", "--tau", "0.1", "--duration", "300",
                "--out", str(tmp_path / "first"))
    second = None
    try:
        first.wait_pids()
        watch = StatusWatch(ros_context, ros_executor, "plant")   # outside /dosc
        assert spin_until(ros_executor, lambda: (watch.status or {}).get("state")
                          == "running", 60.0), first.report(tmp_path / "first")
        second = Run("--example", "1", "--tau", "0.05", "--duration", "0.3",
                     "--out", str(tmp_path / "second"))
        started = time.monotonic()
        code = second.finish(60)
        refused_after = time.monotonic() - started
        assert_refused(second, code)
        assert not (tmp_path / "second" / "logs").exists() \
            or not any((tmp_path / "second" / "logs").iterdir()), \
            f"nodes were started before the refusal: " \
            f"{sorted(p.name for p in (tmp_path / 'second' / 'logs').iterdir())} {second.err}"
        first.proc.send_signal(signal.SIGINT)
        assert first.finish() == 130, first.err
    finally:
        first.cleanup()
        if second is not None:
            second.cleanup()
    summary = json.loads((tmp_path / "first" / "summary.json").read_text())
    assert summary["steps"] > 0
    assert all(not counters.get("foreign") for counters in summary["rejected"].values()), \
        summary["rejected"]
    _, data = read_csv(tmp_path / "first" / "trajectory.csv")
    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 30})
    want = simulate({**params, "duration": data.shape[0] * 0.001}).trajectory.data
    # Stopped mid-run, it keeps its last samples received from one node only (empty
    # columns of the other: partial_rows); every value present is simulate's.
    whole = (summary["partial_rows"] or {}).get("from", data.shape[0])
    present = ~np.isnan(data)
    assert present[:whole].all()
    assert np.array_equal(data[present], want[:data.shape[0]][present])
    print(f"second suite refused after {refused_after:.2f} s: {second.err.strip()}")


@pytest.mark.slow
def test_two_suites_started_at_once_are_never_mixed(ros_domain, tmp_path):
    runs = {name: (tau, Run("--example", "1", "--tau", str(tau), "--duration", "0.3",
                            "--out", str(tmp_path / name)))
            for name, tau in (("a", 0.1), ("b", 0.05))}
    try:
        codes = {name: run.finish(120) for name, (_, run) in runs.items()}
    finally:
        for _, run in runs.values():
            run.cleanup()
    outcomes = {}
    for name, (tau, run) in runs.items():
        if codes[name] == 2:
            assert_refused(run, 2)
            outcomes[name] = "refused"
        else:
            assert codes[name] == 0, run.err
            assert equals_simulate(tmp_path / name, tau, 0.3), name
            outcomes[name] = "finished = simulate"
    print(f"two suites at once: {outcomes}")


class StatusWatch:
    def __init__(self, context, executor, role):
        self.node = rclpy.create_node("stop_watch", namespace="/probe", context=context)
        executor.add_node(self.node)
        self.status = None
        self.node.create_subscription(
            String, f"/dosc/{TOPICS[role + '_status']}",
            lambda m: setattr(self, "status", json.loads(m.data)), status_qos())


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("role", ROLES)
def test_a_node_stopped_by_a_signal_exits_0_without_traceback(
        role, signum, ros_context, ros_executor, tmp_path):
    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 1.0})
    params_file = write_params_file(tmp_path / "params.yaml", {**params,
                                                               "run_id": "00112233"})
    log_path = tmp_path / f"{role}.log"
    watch = StatusWatch(ros_context, ros_executor, role)
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(node_command(role, params_file, "/dosc"), stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
    try:
        assert spin_until(ros_executor, lambda: watch.status is not None, 30.0), \
            log_path.read_text()
        proc.send_signal(signum)
        code = proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    text = log_path.read_text()
    assert code == 0, text
    assert "Traceback" not in text and "RCLError" not in text and "fatal" not in text, text


def gone(pid: int) -> bool:
    """Whether ``pid`` has ended (a zombie waiting for a reaper counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


@pytest.mark.slow
def test_a_run_killed_by_sigkill_leaves_no_node_and_no_traceback(
        ros_context, ros_executor, tmp_path):
    out = tmp_path / "run"
    run = Run("--example", "1", "--tau", "0.1", "--duration", "300", "--out", str(out))
    try:
        pids = run.wait_pids()
        probe = Probe(ros_context, ros_executor, namespace="/dosc")
        probe.wait_sample(50, run)
        run.proc.kill()
        run.proc.wait(timeout=10)
        killed_at = time.monotonic()
        deadline = killed_at + 15.0
        while not all(gone(pid) for pid in pids.values()) and time.monotonic() < deadline:
            spin_until(ros_executor, lambda: False, 0.1)
        ended_after = time.monotonic() - killed_at
        assert all(gone(pid) for pid in pids.values()), \
            {role: gone(pid) for role, pid in pids.items()}
    finally:
        run.cleanup()
    assert_clean_logs(out)
    print(f"every node ended {ended_after:.2f} s after the parent's SIGKILL")


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_the_composed_suite_stopped_by_a_signal_exits_0_without_traceback(
        signum, ros_context, ros_executor, tmp_path):
    """Stopped mid-run (the plant has published samples), not merely idle."""
    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 30.0})
    params_file = write_params_file(tmp_path / "params.yaml", {**params,
                                                               "run_id": "00112233"})
    log_path = tmp_path / "suite.log"
    watch = StatusWatch(ros_context, ros_executor, "plant")
    command = node_command("suite", params_file, "/dosc")
    command[command.index("autostart:=false")] = "autostart:=true"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        assert spin_until(ros_executor, lambda: (watch.status or {}).get("k", -1) >= 50,
                          60.0), (watch.status, log_path.read_text())
        proc.send_signal(signum)
        code = proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    text = log_path.read_text()
    assert code == 0, text
    for sign in ("Traceback", "RCLError", "RuntimeError", "fatal"):
        assert sign not in text, text


def composed_run_past_sample_50(ros_context, ros_executor, out):
    """A `run --composed` whose plant is past sample 50: (the run, its pids); the run is
    cleaned up here if it does not get there."""
    # 300 s: the composed loop does 30 s in about 5 s; the signal must come before the end
    run = Run("--composed", "--example", "1", "--tau", "0.1", "--duration", "300",
              "--out", str(out))
    try:
        pids = run.wait_pids()
        assert list(pids) == ["suite"], pids
        Probe(ros_context, ros_executor, namespace="/dosc").wait_sample(50, run)
    except BaseException:
        run.cleanup()
        raise
    return run, pids


@pytest.mark.slow
def test_a_composed_run_stopped_by_sigterm_ends_its_process_with_0_and_a_clean_log(
        ros_context, ros_executor, tmp_path):
    out = tmp_path / "run"
    run, pids = composed_run_past_sample_50(ros_context, ros_executor, out)
    try:
        run.proc.send_signal(signal.SIGTERM)
        code = run.finish()
    finally:
        run.cleanup()
    assert code == 130, run.err
    assert gone(pids["suite"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "interrupted", summary
    assert summary["node_exit_codes"] == {"suite": 0}, run.err
    assert_clean_logs(out, roles=("suite",))


@pytest.mark.slow
def test_a_composed_run_killed_by_sigkill_leaves_no_node_and_no_traceback(
        ros_context, ros_executor, tmp_path):
    out = tmp_path / "run"
    run, pids = composed_run_past_sample_50(ros_context, ros_executor, out)
    try:
        run.proc.kill()
        run.proc.wait(timeout=10)
        killed_at = time.monotonic()
        deadline = killed_at + 15.0
        while not gone(pids["suite"]) and time.monotonic() < deadline:
            spin_until(ros_executor, lambda: False, 0.1)
        ended_after = time.monotonic() - killed_at
        assert gone(pids["suite"])
    finally:
        run.cleanup()
    assert_clean_logs(out, roles=("suite",))
    print(f"the composed suite ended {ended_after:.2f} s after the parent's SIGKILL")


def test_the_wheels_fast_dds_has_no_dds_security(ros_domain, tmp_path):
    """Evidence for docs/faults.md ("Security"): with ROS_SECURITY_ENABLE=true and an enclave
    directory, rmw_fastrtps refuses to create a participant because the Kilted wheels' Fast
    DDS was built without -DSECURITY=ON. If a later build has it, this fails: then offer an
    SROS2 enclave mode instead."""
    import sys

    enclave = tmp_path / "keystore" / "enclaves" / "dosc"
    enclave.mkdir(parents=True)
    for name in ("identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem",
                 "governance.p7s", "permissions.p7s"):
        (enclave / name).write_text("not a certificate: the participant fails before it "
                                    "reads one\n")
    script = ("import rclpy\n"
              "rclpy.init(args=['--ros-args', '--enclave', '/dosc'])\n"
              "rclpy.create_node('secure_probe')\n")
    env = {**os.environ, "ROS_SECURITY_ENABLE": "true", "ROS_SECURITY_STRATEGY": "Enforce",
           "ROS_SECURITY_KEYSTORE": str(tmp_path / "keystore")}
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode != 0
    assert "This Fast DDS version doesn't have the security libraries" in done.stderr, \
        done.stderr
