"""Issue 22 item 1: a suite split over two "hosts" (two `run --nodes` on one machine, one
domain) whose params files disagree is refused before the loop starts, naming each
differing parameter and both values; an agreeing one records every node's parameters."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

pytest.importorskip("rclpy")

from dosc_ros.core.config import (agreeing_params, example_config_path,  # noqa: E402
                                  load_suite_params, params_fingerprint)

pytestmark = [pytest.mark.ros, pytest.mark.slow]
RUN_ID = "22a0c0ffee000001"


def start(roles: str, out, *extra):
    return subprocess.Popen([sys.executable, "-m", "dosc_ros.cli", "run", "--example", "1",
                             "--tau", "0.1", "--duration", "0.3", "--nodes", roles,
                             "--run-id", RUN_ID, "--no-figures", "--no-bag", "--out",
                             str(out), *map(str, extra)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc, timeout=180):
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            out, err = proc.communicate(timeout=30)
    return proc.returncode, out + err


def test_a_fingerprint_changes_with_a_parameter_that_must_agree_only():
    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1})
    base = params_fingerprint(params, "controller")
    assert params_fingerprint({**params, "k": [25.0, 30.0, 40.0]}, "controller") != base
    assert params_fingerprint({**params, "record_dir": "/tmp/x", "silence_timeout": 9.0},
                              "controller") == base
    # Integers given for doubles are the same values.
    assert params_fingerprint({**params, "k": [20, 30, 40]}, "controller") == base
    assert "k" not in agreeing_params(params, "plant")      # the plant declares no gains


def test_hosts_with_other_gains_are_refused_naming_them(ros_domain, tmp_path):
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"k": [25.0, 30.0, 40.0]}}}))
    host_a = start("plant,actuator", tmp_path / "a")
    host_b = start("controller", tmp_path / "b", "--config", other, "--discovery-timeout", 30)
    code_a, said_a = finish(host_a)
    code_b, said_b = finish(host_b)
    print(f"host a: exit {code_a}: {said_a.strip().splitlines()[-1]}")
    print(f"host b: exit {code_b}: {said_b.strip().splitlines()[-1]}")
    assert code_a == 2, said_a
    assert "the controller node's parameters differ from this host's" in said_a
    assert "k: [20.0, 30.0, 40.0] here, [25.0, 30.0, 40.0] on the controller node" in said_a
    assert "tau" not in said_a.split("differ from this host's")[1]   # only what differs
    assert not (tmp_path / "a" / "trajectory.csv").exists()
    assert code_b != 0 and not (tmp_path / "b" / "trajectory.csv").exists(), said_b


# Serial: each host reads the other's nodes' parameters through their services within
# 10 s; under the parallel pass's load a read ran out of it (recorded as None).
@pytest.mark.serial
def test_agreeing_hosts_record_every_nodes_parameters(ros_domain, tmp_path):
    host_a = start("plant,actuator", tmp_path / "a")
    host_b = start("controller", tmp_path / "b")
    code_a, said_a = finish(host_a)
    code_b, said_b = finish(host_b)
    assert code_a == 0, said_a
    assert code_b == 0, said_b
    for host in ("a", "b"):
        summary = json.loads((tmp_path / host / "summary.json").read_text())
        nodes = summary["node_parameters"]
        assert set(nodes) == {"plant", "actuator", "controller"}
        assert nodes["controller"]["k"] == [20.0, 30.0, 40.0]
        assert nodes["actuator"]["tau.offset"] == 0.1 and nodes["plant"]["dt"] == 0.001


def test_a_host_without_the_plant_takes_the_run_id_the_plant_announces(ros_domain, tmp_path):
    """Issue 22 item 8: the two-host commands of the docs give no --run-id."""
    def start_plain(roles, out):
        return subprocess.Popen([sys.executable, "-m", "dosc_ros.cli", "run", "--example",
                                 "1", "--tau", "0.1", "--duration", "0.3", "--nodes", roles,
                                 "--no-figures", "--no-bag", "--out", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    host_a = start_plain("plant,actuator", tmp_path / "a")
    host_b = start_plain("controller", tmp_path / "b")
    code_a, said_a = finish(host_a)
    code_b, said_b = finish(host_b)
    assert code_a == 0, said_a
    assert code_b == 0, said_b
    run_ids = {json.loads((tmp_path / h / "summary.json").read_text())["run_id"]
               for h in "ab"}
    assert len(run_ids) == 1, run_ids
    assert f"run id {run_ids.pop()}: announced by the plant node (on another host)" in said_b
