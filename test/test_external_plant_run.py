"""``dosc-ros run --nodes actuator,controller`` against the user's own plant node.

The commands are taken from ``docs/own-plant.md``, section 2, as written (``python`` and
``dosc-ros`` become this interpreter; ``--out`` a temporary folder; a shorter
``--duration``): ``examples/joint_state_plant.py`` in JointState / forward-command
convention, in lock-step (compared with the same loop computed here without ROS), in real
time with both topics remapped to the root namespace, and refused in lock-step when the
plant steps on its own clock.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("sensor_msgs.msg")

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "own-plant.md"
DURATION = "2"


def section_two() -> str:
    """Section 2 of the page (your own ROS 2 plant node)."""
    text = DOC.read_text(encoding="utf-8")
    start = text.index("## 2. Your own ROS 2 plant node")
    end = text.find("\n## ", start + 1)
    return text[start:] if end < 0 else text[start:end]


def doc_commands() -> list[tuple[list[str], list[str]]]:
    """``(plant, run)`` argument lists of each bash block of section 2, in order."""
    blocks = re.findall(r"```bash\n(.*?)```", section_two(), re.S)
    pairs = []
    for block in blocks:
        lines = [line for line in block.splitlines() if line.strip()]
        plant = shlex.split(lines[0].removesuffix("&"))
        run = shlex.split(lines[1])
        assert plant[0] == "python" and run[:2] == ["dosc-ros", "run"], block
        pairs.append(([sys.executable, *plant[1:]], [sys.executable, "-m", "dosc_ros.cli",
                                                     *run[1:]]))
    return pairs


def with_out(run: list[str], out: Path, *extra) -> list[str]:
    """``run`` writing to ``out`` for ``DURATION`` s, without figures (``extra`` before any
    ``--ros-args``)."""
    run = list(run)
    run[run.index("--out") + 1] = str(out)
    at = run.index("--ros-args") if "--ros-args" in run else len(run)
    return run[:at] + ["--duration", DURATION, "--no-figures", "--no-bag", *extra] + run[at:]


def run_beside(plant: list[str], run: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    """Start the plant, run the suite against it (bounded), stop the plant (by its pid)."""
    log = open(tmp_path / "plant.log", "wb")
    proc = subprocess.Popen(plant, cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                            env=os.environ.copy(), start_new_session=True)
    try:
        return subprocess.run(run, cwd=REPO, capture_output=True, text=True, timeout=240,
                              env=os.environ.copy())
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
        log.close()


def read_trajectory(path: Path) -> dict[str, list[float]]:
    """Columns of trajectory.csv (an empty cell or ``nan``: NaN)."""
    with open(path, newline="", encoding="utf-8") as stream:
        rows = list(csv.reader(stream))
    return {name: [float(row[j]) if row[j] not in ("", "nan") else math.nan
                   for row in rows[1:]] for j, name in enumerate(rows[0])}


def check_recorded(out: Path, rows: int) -> tuple[dict, dict]:
    columns = read_trajectory(out / "trajectory.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert len(columns["t"]) == rows
    for i in (1, 2, 3):
        dhat = columns[f"Dhat{i}"]
        assert all(math.isfinite(v) for v in dhat) and any(v != 0.0 for v in dhat), i
        assert all(math.isnan(v) for v in columns[f"Dtrue{i}"]), "no truth, never zeros"
    assert summary["truth"]["available"] is False and summary["truth"]["reason"]
    assert summary["plant_interface"] == "joint_state" and "plant" not in summary["rejected"]
    return columns, summary


def offline_loop(steps: int) -> dict[str, list[float]]:
    """The lock-step loop without ROS: the example's plant, the core controller, actuator."""
    sys.path.insert(0, str(REPO / "examples"))
    try:
        from joint_state_plant import rk4
    finally:
        sys.path.pop(0)
    from dosc_ros.core.actuator import Actuator
    from dosc_ros.core.builders import (make_controller_from_params,
                                        make_deadzone_from_params, make_delay_from_params)
    from dosc_ros.core.config import load_suite_params

    p = load_suite_params(REPO / "config" / "joint_state_arm.yaml",
                          {"duration": float(DURATION)})
    controller = make_controller_from_params(p)
    actuator = Actuator(make_deadzone_from_params(p), make_delay_from_params(p))
    dt, x = p["dt"], [0.5, 0.0, 0.0]
    got = {"x1": [], "x3": [], "v": [], "u": [], "Dhat3": []}
    for k in range(steps):
        t = k * dt
        state = [x[0], x[1], 2.0 * x[2]]
        out = controller.command(t, state)
        controller.advance(dt)
        u = actuator.apply(t, out.v)
        for name, value in (("x1", state[0]), ("x3", state[2]), ("v", out.v), ("u", u),
                            ("Dhat3", out.d_hat[2])):
            got[name].append(value)
        x = rk4(x, u, dt)
    return got


def test_lockstep_with_the_example_plant_is_the_loop_computed_without_ros(tmp_path,
                                                                          ros_domain):
    (_, _), (plant, run) = doc_commands()
    out = tmp_path / "out"
    done = run_beside(plant, with_out(run, out), tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "waiting for sensor_msgs/JointState on /dosc/joint_states (joint 'arm')" \
        in done.stderr
    columns, summary = check_recorded(out, 200)
    assert summary["outcome"] == "finished" and summary["mode"] == "lockstep"
    refused = dict(summary["rejected"]["controller"])
    refused.pop("duplicate")   # the plant's repeat of a state (after 0.5 s) is answered
    # The plant runs before the suite: its states before the controller was activated are
    # refused as such (and repeated by the plant until answered).
    if refused.pop("inactive"):
        log = (out / "logs" / "controller.log").read_text(errors="replace")
        assert "rejected (inactive" in log and "a state while" in log, log[-2000:]
    if refused.pop("index"):   # its state 200 after the last command: refused (issue 22)
        log = (out / "logs" / "controller.log").read_text(errors="replace")
        assert "state for sample 200, outside the run (0..199)" in log
    assert not any(refused.values()), refused
    want = offline_loop(200)
    for name, values in want.items():
        assert columns[name] == values, name   # exactly: the nodes do the core's arithmetic


@pytest.mark.serial
def test_realtime_with_both_topics_remapped_to_the_root_namespace(tmp_path, ros_domain):
    (plant, run), _ = doc_commands()
    assert "joint_states:=/joint_states" in plant and "joint_states:=/joint_states" in run
    out = tmp_path / "out"
    done = run_beside(plant, with_out(run, out), tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "on /joint_states (joint 'arm')" in done.stderr   # the remapped name
    _, summary = check_recorded(out, 200)
    assert summary["outcome"] == "finished" and summary["mode"] == "realtime"


def test_lockstep_refuses_a_plant_on_its_own_clock_in_one_line(tmp_path, ros_domain):
    (plant, realtime_run), (_, lockstep_run) = doc_commands()
    remaps = realtime_run[realtime_run.index("--ros-args"):]
    out = tmp_path / "out"
    done = run_beside(plant, with_out(lockstep_run, out) + remaps, tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    errors = [line for line in done.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and "lock-step needs a plant that steps on command" in errors[0]
    assert "is not a sample time k * dt" in errors[0]


def test_without_the_plant_the_run_says_what_it_waits_for_and_gives_up(tmp_path, ros_domain):
    _, (_, run) = doc_commands()
    done = subprocess.run(with_out(run, tmp_path / "out", "--discovery-timeout", "4"),
                          cwd=REPO, capture_output=True, text=True, timeout=120,
                          env=os.environ.copy())
    assert done.returncode == 1, done.stderr[-2000:]
    waiting = "waiting for sensor_msgs/JointState on /dosc/joint_states (joint 'arm')"
    lines = done.stderr.splitlines()
    assert any(waiting in line and "error" not in line for line in lines)   # while waiting
    assert any(line.startswith("dosc-ros run: error: discovery incomplete after 4 s")
               and waiting in line for line in lines)
