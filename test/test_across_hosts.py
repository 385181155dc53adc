"""The nodes on two hosts: plant and actuator in one network namespace, the controller in
another, joined by a veth pair (a private /30 made for this test, traffic only between
the two namespaces), over DDS on UDP only (no shared memory: the link is the network).

Lock-step across the link equals ``simulate`` bit for bit, on both hosts' records; cutting
the link mid-run (``ip link set ... down``) ends the plant side's run naming the silent
controller, with every row up to the cut kept. Needs root and ``ip netns``: skipped,
with the reason printed, where that is not permitted.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rclpy")

from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.core.recording import read_csv  # noqa: E402
from dosc_ros.core.simulator import simulate  # noqa: E402

pytestmark = pytest.mark.ros
#: Both hosts' runs are one run: the same identity (each refuses another run's messages).
RUN_ID = "13a1b2c3d4e5f607"
#: The lock-step run's length across the link (seconds, as given on the command line).
DURATION = "0.3"
RUN_ARGS = ["--example", "1", "--tau", "0.1", "--no-figures", "--no-bag",
            "--discovery-timeout", "60", "--run-id", RUN_ID]


def ip(*args, netns=None):
    command = ["ip", *(["netns", "exec", netns, "ip"] if netns else []), *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=30)


@pytest.fixture
def two_hosts():
    """``{"a": (netns, address, veth), "b": ...}``: two namespaces joined by a veth pair."""
    if shutil.which("ip") is None:
        print("SKIP reason: no `ip` command")
        pytest.skip("no `ip` command")
    tag = f"{os.getpid() % 100000}"
    names = {"a": (f"dosc13a{tag}", "10.213.13.1", f"v13a{tag}"),
             "b": (f"dosc13b{tag}", "10.213.13.2", f"v13b{tag}")}
    made = []
    try:
        for side in names.values():
            done = ip("netns", "add", side[0])
            if done.returncode != 0:
                reason = f"`ip netns add` not permitted here: {done.stderr.strip()}"
                print(f"SKIP reason: {reason}")
                pytest.skip(reason)
            made.append(side[0])
        steps = [ip("link", "add", names["a"][2], "type", "veth", "peer", "name",
                    names["b"][2])]
        for netns, address, veth in names.values():
            steps += [ip("link", "set", veth, "netns", netns),
                      ip("addr", "add", f"{address}/30", "dev", veth, netns=netns),
                      ip("link", "set", veth, "up", netns=netns),
                      ip("link", "set", "lo", "up", netns=netns),
                      ip("route", "add", "224.0.0.0/4", "dev", veth, netns=netns)]
        failed = [s for s in steps if s.returncode != 0]
        assert not failed, [(s.args, s.stderr) for s in failed]
        yield names
    finally:
        for netns in made:
            ip("netns", "del", netns)


def host_env(names, side):
    # Every host of the suite, this one too: its own nodes then find each other by
    # unicast as well, not only by multicast on the link.
    peers = ";".join(address for _, address, _ in names.values())
    return {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
            "ROS_STATIC_PEERS": peers,
            "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}   # no shared memory across the "hosts"


def start_on(names, side, args, out=None, **popen):
    netns = names[side][0]
    return subprocess.Popen(["ip", "netns", "exec", netns, sys.executable, "-m",
                             "dosc_ros.cli", *args, *(["--out", str(out)] if out else [])],
                            env=host_env(names, side), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **popen)


def stop(proc):
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate(timeout=10)


@pytest.mark.slow
def test_lockstep_across_two_hosts_equals_simulate(ros_domain, two_hosts, tmp_path):
    procs = {}
    try:
        # A short loop may end before host b's supervisor has seen every link matched: b
        # takes the plant's status as the start (test/test_host_without_plant.py).
        procs["a"] = start_on(two_hosts, "a", ["run", *RUN_ARGS, "--duration", DURATION,
                                               "--nodes", "plant,actuator"], tmp_path / "a")
        procs["b"] = start_on(two_hosts, "b", ["run", *RUN_ARGS, "--duration", DURATION,
                                               "--nodes", "controller"], tmp_path / "b")
        outputs = {side: proc.communicate(timeout=240) for side, proc in procs.items()}
        for side, proc in procs.items():
            assert proc.returncode == 0, (side, outputs)
        assert "started plant, actuator (pids" in outputs["a"][1]
        assert "started controller (pids" in outputs["b"][1]
        params = load_suite_params(example_config_path(1), {"tau.offset": 0.1,
                                                            "duration": float(DURATION)})
        reference = simulate(params).trajectory.data
        for side in ("a", "b"):   # each host recorded the whole loop
            header, data = read_csv(tmp_path / side / "trajectory.csv")
            assert np.array_equal(data, reference), side
    finally:
        for proc in procs.values():
            stop(proc)


@pytest.mark.slow
def test_cutting_the_link_names_the_silent_controller_and_keeps_the_data(
        ros_domain, two_hosts, tmp_path):
    procs = {}
    netns_a, _, veth_a = two_hosts["a"]
    try:
        common = [*RUN_ARGS, "--duration", "30", "--silence-timeout", "1.5"]
        procs["a"] = start_on(two_hosts, "a", ["run", *common, "--nodes", "plant,actuator"],
                              tmp_path / "a")
        procs["b"] = start_on(two_hosts, "b", ["run", *common, "--nodes", "controller"],
                              tmp_path / "b")
        # A probe on host a: returns once the loop has run 500 samples across the link.
        probe = start_on(two_hosts, "a", ["echo", "/dosc/plant/applied", "--every",
                                          "500", "--count", "2"])
        seen, errors = probe.communicate(timeout=240)
        assert probe.returncode == 0 and seen.count("k=") == 2, errors
        assert procs["a"].poll() is None, procs["a"].communicate()[1]
        cut = ip("link", "set", veth_a, "down", netns=netns_a)
        assert cut.returncode == 0, cut.stderr
        _, stderr = procs["a"].communicate(timeout=120)
        assert procs["a"].returncode == 1, stderr
        assert "controller node silent" in stderr, stderr
        summary = json.loads((tmp_path / "a" / "summary.json").read_text())
        assert summary["outcome"] == "stalled" and "controller" in summary["fault"]
        header, data = read_csv(tmp_path / "a" / "trajectory.csv")
        assert 500 <= len(data) < 30000
        params = load_suite_params(example_config_path(1), {"tau.offset": 0.1,
                                                            "duration": 30.0})
        # simulate's run of the rows kept (its first rows are those of the 30 s run).
        reference = simulate({**params, "duration": len(data) * 0.001}).trajectory.data
        # Every row up to the cut, exact; the last rows may lack the columns of the node
        # cut off (empty cells: never received, summary.json's partial_rows), never others.
        expected = reference[:len(data)]
        missing = np.isnan(data)
        complete = ~missing.any(axis=1)
        first_partial = len(data) if complete.all() else int(np.argmin(complete))
        assert complete[:first_partial].all() and not complete[first_partial:].any()
        assert np.array_equal(data[~missing], expected[~missing])
        if first_partial < len(data):
            assert summary["partial_rows"]["from"] == first_partial, summary["partial_rows"]
        print(f"link cut after {len(data)} samples; a: {stderr.strip().splitlines()[-1]}")
    finally:
        for proc in procs.values():
            stop(proc)


@pytest.mark.serial
@pytest.mark.slow
def test_a_real_time_run_across_the_link_reports_its_latency(ros_domain, two_hosts, tmp_path):
    """Example 2, tau = 0, 100 Hz (as the real-time fault tests): the latency over the link."""
    procs = {}
    common = ["--example", "2", "--tau", "0", "--dt", "0.01", "--duration", "3", "--mode",
              "realtime", "--no-figures", "--no-bag", "--discovery-timeout", "60",
              "--run-id", RUN_ID]
    try:
        procs["a"] = start_on(two_hosts, "a", ["run", *common, "--nodes", "plant,actuator"],
                              tmp_path / "a")
        procs["b"] = start_on(two_hosts, "b", ["run", *common, "--nodes", "controller"],
                              tmp_path / "b")
        outputs = {side: proc.communicate(timeout=240) for side, proc in procs.items()}
        assert procs["a"].returncode == 0, outputs
        summary = json.loads((tmp_path / "a" / "summary.json").read_text())
        assert summary["mode"] == "realtime" and summary["finished"]
        assert summary["latency_samples"] > 0 and summary["latency_median_s"] is not None
        print(f"real time across the link: state-to-torque latency median "
              f"{summary['latency_median_s'] * 1e3:.2f} ms, p99 "
              f"{summary['latency_p99_s'] * 1e3:.2f} ms over {summary['latency_samples']} "
              f"samples; late {summary['late']}, missed {summary['missed']}; load "
              f"{os.getloadavg()[0]:.1f}")
    finally:
        for proc in procs.values():
            stop(proc)
