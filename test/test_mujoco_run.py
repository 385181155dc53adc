"""docs/own-plant.md, section 3, run as written: a MuJoCo model through ``simulate`` and
through ``run`` (``mujoco_plant_node`` in the plant node's place, JointState interface).

``dosc-ros`` becomes this interpreter, ``--out`` a temporary folder, ``--duration`` shorter.
Lock-step ``run`` must equal ``simulate`` bit for bit (the same adapter, the same scales:
the controller is fed the same floats); a real-time run must finish.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("sensor_msgs.msg")
pytest.importorskip("mujoco")

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "own-plant.md"


def section_three() -> str:
    text = DOC.read_text(encoding="utf-8")
    start = text.index("## 3. A MuJoCo model")
    end = text.find("\n## ", start + 1)
    return text[start:] if end < 0 else text[start:end]


def doc_commands() -> dict[str, list[str]]:
    """``{"simulate": argv, "run": argv}`` of section 3's ``sh`` block."""
    block = re.search(r"```sh\n(.*?)```", section_three(), re.S).group(1)
    found = {}
    for line in (line for line in block.splitlines() if line.strip()):
        words = shlex.split(line)
        assert words[0] == "dosc-ros" and words[1] in ("simulate", "run"), line
        found[words[1]] = [sys.executable, "-m", "dosc_ros.cli", *words[1:]]
    assert set(found) == {"simulate", "run"}
    return found


def as_test(argv: list[str], out: Path, *extra: str) -> list[str]:
    argv = list(argv)
    argv[argv.index("--out") + 1] = str(out)
    return argv + ["--duration", "2", "--no-figures", "--no-bag", *extra]


def run(argv: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=300,
                          env=os.environ.copy())


def test_lockstep_run_equals_simulate_bit_for_bit(tmp_path, ros_domain):
    commands = doc_commands()
    sim = run(as_test(commands["simulate"], tmp_path / "sim"))
    assert sim.returncode == 0, sim.stderr[-2000:]
    done = run(as_test(commands["run"], tmp_path / "run"))
    assert done.returncode == 0, done.stderr[-2000:]
    offline = (tmp_path / "sim" / "trajectory.csv").read_bytes()
    over_ros = (tmp_path / "run" / "trajectory.csv").read_bytes()
    assert over_ros.count(b"\n") == 2001
    assert over_ros == offline          # every column, every digit
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["outcome"] == "finished" and summary["mode"] == "lockstep"
    assert summary["plant_interface"] == "joint_state"
    assert summary["truth"]["available"] is False and "MuJoCo" in summary["truth"]["reason"]
    assert summary["node_exit_codes"]["plant"] == 0     # it ended by itself, after its run
    log = (tmp_path / "run" / "logs" / "plant.log").read_text(errors="replace")
    assert "MuJoCo model" in log and "finished: 2000 samples" in log


@pytest.mark.serial
def test_realtime_run_finishes(tmp_path, ros_domain):
    # At tau = 0.01 s, not the docs' 0.02: in real time the plant applies each torque late
    # by the held command's age (median 4, max 14 samples in a quiet run), and the paper's
    # method diverges on this arm at a delay of 0.04 s (offline); at 0.02 s a VM stall that
    # ages the command past ~20 samples diverged a clean-clone CI run. This test is about
    # the node's real-time stepping and ending, not the controller's delay margin.
    done = run(as_test(doc_commands()["run"], tmp_path / "rt", "--mode", "realtime",
                       "--tau", "0.01"))
    plant_log = tmp_path / "rt" / "logs" / "plant.log"
    assert done.returncode == 0, (done.stderr[-2000:], plant_log.exists()
                                  and plant_log.read_text(errors="replace")[-1500:])
    summary = json.loads((tmp_path / "rt" / "summary.json").read_text())
    assert summary["outcome"] == "finished" and summary["mode"] == "realtime"
    assert summary["steps"] == 2000 and summary["truth"]["available"] is False
    # The node stepped all N samples in its own time (stamps k dt) and ended by itself once
    # its last state was answered; how it kept the wall clock is in its finish line.
    assert summary["node_exit_codes"]["plant"] == 0
    log = (tmp_path / "rt" / "logs" / "plant.log").read_text(errors="replace")
    assert re.search(r"finished: 2000 samples in [0-9.]+ s of wall time \(real-time factor "
                     r"[0-9.]+; \d+ timer periods missed", log), log[-2000:]


def test_other_nodes_choices_and_a_plant_without_a_node_are_refused(tmp_path, ros_domain):
    """With a MuJoCo plant, ``--nodes`` other than all three and ``--composed`` are refused; a
    joint_state params file whose plant has no node of ours keeps h2's refusal."""
    config = REPO / "config" / "mujoco_arm.yaml"
    done = run([sys.executable, "-m", "dosc_ros.cli", "run", "--config", str(config),
                "--nodes", "plant,controller", "--out", str(tmp_path / "x")])
    assert done.returncode == 2 and "--nodes actuator,controller" in done.stderr
    done = run([sys.executable, "-m", "dosc_ros.cli", "run", "--config", str(config),
                "--composed", "--out", str(tmp_path / "z")])
    assert done.returncode == 2 and "--composed runs the suite's own plant node" in done.stderr
    arm = REPO / "config" / "joint_state_arm.yaml"
    done = run([sys.executable, "-m", "dosc_ros.cli", "run", "--config", str(arm),
                "--out", str(tmp_path / "y")])
    assert done.returncode == 2 and "start it yourself" in done.stderr


def test_a_divergence_stops_both_at_the_same_sample(tmp_path, ros_domain):
    """At tau = 0.06 s the paper's method diverges on the arm (|x3| past divergence_bound):
    the MuJoCo node stops there (exit 3), run says diverged (exit 3) with the same rows as
    simulate, bit for bit."""
    commands = doc_commands()
    sim = run(as_test(commands["simulate"], tmp_path / "sim", "--tau", "0.06"))
    assert sim.returncode == 3, sim.stderr[-2000:]
    done = run(as_test(commands["run"], tmp_path / "run", "--tau", "0.06"))
    assert done.returncode == 3, done.stderr[-2000:]
    assert "diverged: the plant node stopped on a divergence" in done.stderr
    offline = (tmp_path / "sim" / "trajectory.csv").read_bytes()
    assert (tmp_path / "run" / "trajectory.csv").read_bytes() == offline
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    want = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["outcome"] == "diverged" and summary["diverged_at"] == want["diverged_at"]


class _GraphAfterTheRun:
    """What a loaded host's recorder sees once a short external run is over: the plant node
    of ours exited, so the controller and the actuator report its links unmatched."""

    foreign_runs = set()

    def __init__(self, controller_state: str):
        gone = ["/dosc/joint_states matched to 0 of 1 publishers"]
        self.status = {"plant": None, "actuator": {"state": controller_state, "unmatched": gone},
                       "controller": {"state": controller_state, "unmatched": gone}}

    def get_namespace(self):
        return "/dosc"

    def get_node_names_and_namespaces(self):
        return [("actuator", "/dosc"), ("controller", "/dosc")]

    def count_subscribers(self, _name):
        return 1

    count_publishers = count_subscribers


@pytest.mark.parametrize("controller_state", ["finished", "running"])
def test_a_run_over_before_discovery_ended_is_over_not_a_start_up_failure(ros_executor,
                                                                         controller_state):
    """A short real-time run can end (and mujoco_plant_node exit) before a loaded host's
    discovery looked: with the controller finished it is over; while the controller still
    runs, links without their plant remain a discovery failure naming them."""
    from dosc_ros.core.config import load_suite_params
    from dosc_ros.ros.supervisor import SuiteError, Supervisor
    params = load_suite_params(REPO / "config" / "mujoco_arm.yaml", {"mode": "realtime"})
    supervisor = Supervisor(_GraphAfterTheRun(controller_state), ros_executor, params)
    if controller_state == "finished":
        supervisor.wait_for_discovery(0.3)
    else:
        with pytest.raises(SuiteError, match="discovery incomplete.*joint_states matched to 0"):
            supervisor.wait_for_discovery(0.3)
