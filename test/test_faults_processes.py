"""Faults of a whole suite: `dosc-ros run` with three real node processes.

Each test starts the entry script as a child process on the test's own
``ROS_DOMAIN_ID`` and watches the run from a probe node on the same domain
(``plant/state`` tells how far it got), then injects the fault: SIGKILL to one
node process, SIGINT / SIGTERM to the entry script, bad messages on the
suite's topics, a second suite next to it, a delay beyond the controller's
margin. Every wait has a deadline and every process is killed in ``finally``.
Lock-step data kept after a fault is compared with ``simulate`` to 1e-9 (the
suite's lock-step runs are bit-identical to it; values round-trip exactly
through the CSV), so "the data is kept" means the right numbers, not just a file.
"""

from __future__ import annotations

import array
import ast
import json
import os
import re
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String  # noqa: E402

from conftest import claim_domain_id, spin_until  # noqa: E402
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.recording import read_csv  # noqa: E402
from dosc_ros.core.simulator import simulate  # noqa: E402
from dosc_ros.ros.messages import TOPICS, run_tag  # noqa: E402
from dosc_ros.ros.qos import loop_qos, status_qos  # noqa: E402

pytestmark = pytest.mark.ros
TOLERANCE = 1e-9
ROLES = ("plant", "actuator", "controller")


class Run:
    """One ``dosc-ros run`` child process with its stderr read as it comes."""

    def __init__(self, *args, env=None):
        command = [sys.executable, "-m", "dosc_ros.cli", "run", "--no-figures", *args]
        self.proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=env)
        self.err = ""
        self.out = ""
        self.pids = {}

    def wait_pids(self, timeout: float = 60.0) -> dict:
        """The node pids the entry script prints once it has started them."""
        selector = selectors.DefaultSelector()
        selector.register(self.proc.stderr, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout
        while "pids" not in self.err and time.monotonic() < deadline \
                and self.proc.poll() is None:
            if selector.select(timeout=0.5):
                self.err += self.proc.stderr.readline()
        selector.close()
        match = re.search(r"pids (\{.*?\})", self.err)
        assert match, self.err
        self.pids = ast.literal_eval(match.group(1))
        return self.pids

    def finish(self, timeout: float = 90.0) -> int:
        out, rest = self.proc.communicate(timeout=timeout)
        self.out += out
        self.err += rest
        return self.proc.returncode

    def report(self, out_dir=None) -> str:
        """What the run said, for a failing assertion: it is stopped (SIGINT), its whole
        stderr taken, and the last lines of its node logs in ``out_dir``/logs added."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.finish(timeout=30)
        except subprocess.TimeoutExpired:
            self.cleanup()
        text = self.err
        for log in sorted(Path(out_dir).glob("logs/*.log")) if out_dir is not None else ():
            lines = log.read_text(errors="replace").splitlines()[-15:]
            text += f"\n--- {log.name}\n" + "\n".join(lines)
        return text

    def cleanup(self) -> None:
        """Kill whatever is left (the entry script and, failing it, its nodes)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate(timeout=30)
        for pid in self.pids.values():
            try:
                os.killpg(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


def assert_gone(pids: dict) -> None:
    for role, pid in pids.items():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)   # the entry script reaped every child


class Probe:
    """Watches ``<namespace>/plant/state`` and the status topics of one suite."""

    def __init__(self, context, executor, namespace="/dosc", mode="lockstep"):
        self.node = rclpy.create_node("fault_watch", namespace=namespace, context=context)
        executor.add_node(self.node)
        self.executor = executor
        self.k = -1
        self.status = {}
        # A volatile reader, like any monitor: it must also match the test's own
        # (volatile) publishers of bad states, which a TRANSIENT_LOCAL reader would not.
        self.node.create_subscription(Float64MultiArray, TOPICS["state"], self._on_state,
                                      loop_qos(mode))
        for role in ROLES:
            self.node.create_subscription(
                String, TOPICS[f"{role}_status"],
                lambda m, role=role: self.status.__setitem__(role, json.loads(m.data)),
                status_qos())

    def _on_state(self, msg):
        if len(msg.data) >= 1:
            self.k = max(self.k, int(msg.data[0]))

    def wait_sample(self, k: int, run: Run, timeout: float = 60.0) -> None:
        ok = spin_until(self.executor, lambda: self.k >= k or run.proc.poll() is not None,
                        timeout)
        if run.proc.poll() is not None:
            run.finish()   # it ended: its whole stderr says why
        assert ok and run.proc.poll() is None, (self.k, run.err)

    def counters(self, role):
        return (self.status.get(role) or {}).get("counters") or {}


def reference(tau: float, duration: float = 1.0, example: int = 1):
    params = load_suite_params(example_config_path(example),
                               {"tau.offset": tau, "duration": duration})
    return simulate(params).trajectory


def assert_prefix_of_simulate(out_dir, tau: float, at_least: int) -> int:
    """The recorded rows are the first rows of ``simulate``'s run; return their count."""
    header, data = read_csv(out_dir / "trajectory.csv")
    ref = reference(tau)
    assert header == ref.columns
    rows = data.shape[0]
    assert rows >= at_least
    rows_compared = min(rows, ref.data.shape[0])
    # A run cut short keeps its last samples received from one node only (summary.json's
    # partial_rows): the columns of the other are NaN, every value present is simulate's.
    got, want = data[:rows_compared], ref.data[:rows_compared]
    present = ~np.isnan(got)
    assert np.max(np.abs(got[present] - want[present])) <= TOLERANCE
    partial = json.loads((out_dir / "summary.json").read_text()).get("partial_rows")
    whole = rows if partial is None else partial["from"]
    assert present[:whole].all() and (partial is None or whole + partial["count"] == rows)
    assert not present[whole:].all(axis=1).any(), "a partial row lacks some columns"
    return rows


def kill_mid_run(ros_context, ros_executor, args, role: str, at_sample: int,
                 mode: str = "lockstep"):
    """Start `dosc-ros run` with ``args``, SIGKILL ``role`` once the plant reached
    ``at_sample``; return the finished run, the node pids, the exit status, the seconds
    from the kill to the exit, and the sample and time `run` reported the death at."""
    run = Run(*args)
    try:
        pids = run.wait_pids()
        probe = Probe(ros_context, ros_executor, mode=mode)
        probe.wait_sample(at_sample, run)
        os.kill(pids[role], signal.SIGKILL)
        killed_at = time.monotonic()
        code = run.finish()
        ended_after = time.monotonic() - killed_at
    finally:
        run.cleanup()
    line = re.search(rf"error: {role} node died at sample (\d+) \(t = ([0-9.e-]+) s\): "
                     r"killed by signal 9", run.err)
    assert line, run.err
    return run, pids, code, ended_after, int(line.group(1)), float(line.group(2))


# Serial: the death is named at the sample the loop had reached when it was seen; on a
# machine loaded by parallel tests the plant still integrates the torques released to it
# (up to LOCKSTEP_WINDOW) after that, and the rows then end past the named sample.
@pytest.mark.slow
@pytest.mark.serial
@pytest.mark.parametrize("role", ROLES)
def test_a_killed_node_is_named_the_run_exits_1_and_the_data_is_kept(
        role, ros_context, ros_executor, tmp_path):
    out = tmp_path / "run"
    run, pids, code, _, k_died, t_died = kill_mid_run(
        ros_context, ros_executor,
        ("--example", "1", "--tau", "0.1", "--duration", "300", "--no-bag", "--out", str(out)),
        role, 150)
    assert code == 1, run.err
    assert k_died >= 150 and t_died == pytest.approx(k_died * 0.001)
    assert_gone(pids)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "died" and summary["finished"] is False
    assert summary["fault"].startswith(f"{role} node died at sample {k_died}")
    assert summary["node_exit_codes"][role] == -signal.SIGKILL
    # Every sample recorded before the death is kept, and it is simulate's. With the
    # release ahead the plant is up to LOCKSTEP_WINDOW samples ahead of the controller:
    # those last samples are kept too, without the controller's columns (issue 22 item 11;
    # before, the rows ended up to LOCKSTEP_WINDOW + 1 samples back).
    rows = assert_prefix_of_simulate(out, 0.1, at_least=90)
    assert k_died - 1 <= rows <= k_died + 1, (rows, k_died, summary.get("partial_rows"))


@pytest.mark.serial
@pytest.mark.slow
def test_a_controller_killed_in_real_time_is_named_and_the_data_is_kept(
        ros_context, ros_executor, tmp_path):
    """The real-time counterpart through `dosc-ros run` (Example 2, tau = 0, 100 Hz, as the
    watchdog test): the run names the dead controller, exits 1 and keeps every row."""
    out = tmp_path / "run"
    run, pids, code, ended_after, k_died, _ = kill_mid_run(
        ros_context, ros_executor,
        ("--example", "2", "--tau", "0", "--dt", "0.01", "--duration", "30",
         "--mode", "realtime", "--out", str(out)), "controller", 50, mode="realtime")
    assert code == 1, run.err
    # The plant outlives the controller in real time; the run must not wait for it to
    # finish its 30 s (it did, draining the plant's newer samples: 17 s after a kill).
    assert ended_after < 15.0, ended_after
    assert k_died >= 50
    assert_gone(pids)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "died" and summary["mode"] == "realtime"
    assert summary["node_exit_codes"]["controller"] == -signal.SIGKILL
    header, data = read_csv(out / "trajectory.csv")
    assert 40 <= data.shape[0] == summary["steps"] <= k_died + 1
    assert np.isfinite(data[:, header.index("x1"):header.index("x3") + 1]).all()


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_mid_run_ends_every_child_and_keeps_counts_and_data(
        signum, ros_context, ros_executor, tmp_path):
    """Also: bad messages injected mid-run are counted, published, and in summary.json."""
    out = tmp_path / "run"
    # 300 s: the signal must come before the end, and a 30 s run ends in about 12 s now
    run = Run("--example", "1", "--tau", "0.1", "--duration", "300", "--out", str(out))
    try:
        pids = run.wait_pids()
        probe = Probe(ros_context, ros_executor)
        probe.wait_sample(50, run)
        state = probe.node.create_publisher(Float64MultiArray, TOPICS["state"], loop_qos())
        torque = probe.node.create_publisher(Float64MultiArray, TOPICS["torque"], loop_qos())
        # plant/state's readers: the probe's own, the controller's and the actuator's (with
        # two, the controller's content-filtered reader may not be matched yet, and the bad
        # states below would miss it).
        assert spin_until(ros_executor, lambda: state.get_subscription_count() >= 3
                          and torque.get_subscription_count() >= 1, 10.0)
        # Stamped with the run's id (read off a status), so they are judged as the run's
        # own; one torque of another run id is kept out of the plant's queue by the
        # run-id filter and counted by the recorder's watch (foreign_seen).
        assert spin_until(ros_executor, lambda: "run_id" in probe.status.get("plant", {}),
                          10.0), probe.status
        own = run_tag(probe.status["plant"]["run_id"])
        bad_state = Float64MultiArray(data=array.array("d", [1.0, 0.001, 0.5]))
        bad_state.layout.dim = [MultiArrayDimension(label="k,t,x1" + own, size=3, stride=3)]
        bad_torque = Float64MultiArray(data=array.array("d", [1.0, 0.001, float("nan")]))
        bad_torque.layout.dim = [MultiArrayDimension(label="k,t,u" + own, size=3, stride=3)]
        for _ in range(3):
            state.publish(bad_state)
        torque.publish(bad_torque)
        other = Float64MultiArray(data=array.array("d", [probe.k, probe.k * 0.001, 1e300]))
        other.layout.dim = [MultiArrayDimension(label="k,t,u" + run_tag("0" * 16), size=3,
                                                stride=3)]
        torque.publish(other)
        # Until every bad message is counted and the plant has named the probe's publisher:
        # its node's name can reach the graph after its endpoint (the plant then waits for
        # it, up to NODE_NAME_WAIT).
        assert spin_until(ros_executor, lambda: probe.counters("controller").get("length") == 3
                          and probe.counters("plant").get("non_finite") == 1
                          and probe.status.get("plant", {}).get("foreign_publishers"), 10.0), \
            probe.status
        k_signal = probe.k
        run.proc.send_signal(signum)
        code = run.finish()
    finally:
        run.cleanup()
    assert code == 130, run.err
    assert_gone(pids)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "interrupted" and summary["finished"] is False
    assert summary["rejected"]["controller"]["length"] == 3
    assert summary["rejected"]["plant"]["non_finite"] == 1
    assert summary["rejected"]["plant"]["foreign"] == 0, "the filter kept it out"
    assert summary["foreign_seen"]["filtered"] is True, summary["foreign_seen"]
    assert summary["foreign_seen"]["by_topic"]["actuator/torque"] == 1, summary["foreign_seen"]
    assert "1 message(s) of another run on the loop topics" in run.err, run.err
    assert any(line.startswith("actuator/torque: /dosc/fault_watch (gid ")
               for line in summary["foreign_publishers"]["plant"]), summary["foreign_publishers"]
    # A clean stop is clean: every node ends with 0 and no traceback in its log.
    assert summary["node_exit_codes"] == {role: 0 for role in ROLES}, run.err
    assert_clean_logs(out)
    assert_prefix_of_simulate(out, 0.1, at_least=min(k_signal, 50))


def assert_clean_logs(out_dir, roles=ROLES) -> None:
    """No node's log holds a traceback or an rclpy error (``roles``: the logs' names)."""
    for role in roles:
        text = (out_dir / "logs" / f"{role}.log").read_text()
        for sign in ("Traceback", "RCLError", "RuntimeError", "fatal"):
            assert sign not in text, (role, text[-2000:])


@pytest.mark.slow
def test_two_suites_on_different_domains_do_not_hear_each_other(ros_domain, tmp_path):
    other, handle = claim_domain_id()
    try:
        runs = {}
        for name, tau, domain in (("a", 0.1, ros_domain), ("b", 0.05, other)):
            env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
            runs[name] = (tau, domain, Run("--example", "1", "--tau", str(tau), "--duration",
                                           "0.3", "--out", str(tmp_path / name), env=env))
        try:
            codes = {name: run.finish(120) for name, (_, _, run) in runs.items()}
        finally:
            for _, _, run in runs.values():
                run.cleanup()
    finally:
        import fcntl
        fcntl.flock(handle, fcntl.LOCK_UN)
        handle.close()
    for name, (tau, domain, run) in runs.items():
        assert codes[name] == 0, run.err
        check_isolated(tmp_path / name, tau)
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert summary["ros_domain_id"] == domain


@pytest.mark.slow
def test_two_suites_on_one_domain_under_different_namespaces_do_not_hear_each_other(
        ros_domain, tmp_path):
    runs = {}
    for name, tau in (("a", 0.1), ("b", 0.05)):
        runs[name] = (tau, Run("--example", "1", "--tau", str(tau), "--duration", "0.3",
                               "--namespace", f"/suite_{name}", "--out", str(tmp_path / name)))
    try:
        codes = {name: run.finish(120) for name, (_, run) in runs.items()}
    finally:
        for _, run in runs.values():
            run.cleanup()
    for name, (tau, run) in runs.items():
        assert codes[name] == 0, run.err
        check_isolated(tmp_path / name, tau)
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert summary["namespace"] == f"/suite_{name}"
        assert summary["ros_domain_id"] == ros_domain


def check_isolated(out_dir, tau: float) -> None:
    """Each suite's record is exactly its own simulate run and no node refused a message.

    The two suites run different delays, so one sample of the other suite taken by a
    node would change the numbers (or be refused and counted).
    """
    header, data = read_csv(out_dir / "trajectory.csv")
    ref = reference(tau, duration=0.3)
    assert data.shape == ref.data.shape
    assert np.max(np.abs(data - ref.data)) <= TOLERANCE
    summary = json.loads((out_dir / "summary.json").read_text())
    for role, counters in summary["rejected"].items():
        assert counters is not None and not any(counters.values()), (role, counters)


@pytest.mark.serial
@pytest.mark.slow
def test_a_real_time_run_that_diverges_ends_cleanly_with_data_and_diagnosis(
        ros_domain, tmp_path):
    """Example 1 at the paper's tau = 1 s diverges (t = 1.85 s offline, lock-step identical:
    test_run.py); in real time it must also end with exit 3, its data and one line."""
    out = tmp_path / "run"
    run = Run("--example", "1", "--tau", "1.0", "--duration", "4", "--mode", "realtime",
              "--out", str(out))
    try:
        code = run.finish(120)
    finally:
        run.cleanup()
    assert code == 3, run.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "diverged" and summary["mode"] == "realtime"
    diagnosis = summary["diagnosis"]
    assert "\n" not in diagnosis
    assert re.fullmatch(r"diverged at t = [0-9.]+ s: \|x\d\| = \S+ exceeds the divergence "
                        r"bound 1000", diagnosis), diagnosis
    assert 0.0 < summary["diverged_at"] < 4.0
    assert diagnosis in run.err
    header, data = read_csv(out / "trajectory.csv")
    assert data.shape[0] == summary["steps"] > 0
    assert data[-1, 0] < summary["diverged_at"]
    assert np.isfinite(data[:, header.index("x1")]).all()
    print(f"real-time divergence at t = {summary['diverged_at']} s ({summary['steps']} "
          f"samples; missed {summary.get('missed')}, late {summary.get('late')})")
