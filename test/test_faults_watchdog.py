"""The actuator's watchdog (a safe stop) and a restarted controller, in real time.

The plant and the actuator run in this process on the test's private context
and the controller as its own process (SIGKILLed, then started again), in real
time at dt = 10 ms (100 Hz keeps the loop on time on a loaded two-core
machine), on Example 2 with tau = 0: Example 2 is open-loop stable, so a
zero torque is a safe stop for it, and tau = 0 keeps the loop from diverging
at this sample period. What the
plant applied is read from ``plant/applied``, which carries the torque u the
plant integrated at each sample.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from std_msgs.msg import Empty, Float64MultiArray, String  # noqa: E402

from conftest import spin_until  # noqa: E402
from dosc_ros.core.builders import make_controller_from_params  # noqa: E402
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.ros.messages import TOPICS  # noqa: E402
from dosc_ros.ros.qos import record_qos, start_qos, status_qos  # noqa: E402

pytestmark = pytest.mark.ros
WATCHDOG = 0.2


@pytest.fixture
def params():
    return load_suite_params(example_config_path(2), {
        "tau.offset": 0.0, "tau.amplitude": 0.0, "dt": 0.01, "duration": 60.0,
        "mode": "realtime", "watchdog_timeout": WATCHDOG, "autostart": False,
        # The restart transient meets this loaded machine's scheduling jitter (a torque
        # held over several 10 ms samples): max |x| over the first 20 samples after the
        # restart measured 66 to 2.9e4 in runs here, against 146 offline (the same
        # restart without jitter); the run's stop bound is raised so that the test
        # checks the pick-up, and the peak is printed (docs/faults.md).
        "divergence_bound": 1e5})


def controller_env() -> dict:
    """A controller process's environment: the scheduling ``dosc-ros run`` gives its nodes
    (``fifo``, applied by the node once built; see :func:`suite_scheduling`)."""
    from dosc_ros.ros.scheduling import SCHEDULING_ENV
    return {**os.environ, SCHEDULING_ENV: "fifo"}


def start_controller(params_file, log_path, *extra):
    """The controller node as its own process (as ``dosc-ros run`` starts it)."""
    from dosc_ros.ros.processes import node_command
    from dosc_ros.ros.scheduling import default_class

    log = open(log_path, "ab")
    try:
        return subprocess.Popen(node_command("controller", params_file, "/dosc", extra),
                                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True, env=controller_env(),
                                preexec_fn=default_class)
    finally:
        log.close()


#: The controller executable, its imports (interpreter, numpy, rclpy, the suite: 1-3 s on
#: a loaded two-core machine) done ahead: on a line on stdin it runs the executable's
#: ``main`` (rclpy.init, the node, discovery), as ``python -m dosc_ros.nodes.controller_node``.
ARMED_CONTROLLER = """
import sys
from dosc_ros.nodes import controller_node
import rclpy.executors, rclpy.signals
import dosc_ros.ros.executors, dosc_ros.ros.scheduling
print("armed", flush=True)
sys.stdin.readline()
sys.exit(controller_node.main(sys.argv))
"""


def arm_controller(params_file, log_path, *extra):
    """A replacement controller process that waits, imported, for :func:`release`."""
    from dosc_ros.ros.processes import node_command
    from dosc_ros.ros.scheduling import default_class

    command = node_command("controller", params_file, "/dosc", extra)
    module = command.index("-m")
    command[module:module + 2] = ["-c", ARMED_CONTROLLER]
    log = open(log_path, "ab")
    try:
        return subprocess.Popen(command, stdin=subprocess.PIPE, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                env=controller_env(), preexec_fn=default_class)
    finally:
        log.close()


def release(proc) -> None:
    proc.stdin.write(b"\n")
    proc.stdin.flush()


@pytest.fixture
def suite_scheduling():
    """This process's threads (the in-process plant and actuator, their middleware) under
    the scheduling ``dosc-ros run`` gives its node processes by default: ``SCHED_FIFO``
    where permitted (else the line saying why, printed). On this shared machine other
    suites' nodes run ``SCHED_FIFO``: a loop in the default class beside them stalls for
    tenths of a second, which a real-time loop cannot absorb; ``run``'s loop is not in
    the default class. Undone afterwards."""
    from dosc_ros.ros.scheduling import reset_fifo, tune_process

    print("; ".join(tune_process("plant", ("fifo",))))
    try:
        yield
    finally:
        reset_fifo()


def kill(proc) -> None:
    if proc is not None and proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    if proc is not None and proc.stdin is not None:
        proc.stdin.close()


@pytest.mark.serial
@pytest.mark.slow
def test_watchdog_releases_zero_torque_and_a_restarted_controller_picks_up(
        ros_context, ros_executor, params, tmp_path, suite_scheduling):
    """The plant and actuator here, the controller a real process: SIGKILL it, restart it."""
    from dosc_ros.nodes.actuator_node import ActuatorNode
    from dosc_ros.nodes.plant_node import PlantNode
    from dosc_ros.ros.processes import write_params_file

    params_file = write_params_file(tmp_path / "params.yaml", params)
    log_path = tmp_path / "controller.log"
    nodes, procs = [], []

    def add(node):
        nodes.append(node)
        ros_executor.add_node(node)
        return node

    try:
        plant = add(PlantNode(params, context=ros_context))
        actuator = add(ActuatorNode(params, context=ros_context))
        probe = add(rclpy.create_node("watchdog_probe", namespace="/dosc",
                                      context=ros_context))
        applied = []      # (k, u) the plant integrated
        internals = []
        actuator_status = []
        probe.create_subscription(Float64MultiArray, TOPICS["applied"],
                                  lambda m: applied.append((int(m.data[0]), m.data[-1])),
                                  record_qos())
        probe.create_subscription(Float64MultiArray, TOPICS["internals"],
                                  lambda m: internals.append(list(m.data)), record_qos())
        probe.create_subscription(String, TOPICS["actuator_status"],
                                  lambda m: actuator_status.append(json.loads(m.data)),
                                  status_qos())
        controller_status = []
        probe.create_subscription(String, TOPICS["controller_status"],
                                  lambda m: controller_status.append(json.loads(m.data)),
                                  status_qos())
        start = probe.create_publisher(Empty, TOPICS["start"], start_qos())
        procs.append(start_controller(params_file, log_path))

        def loop_matched():
            # Every node's own side (the controller reports its own in its status): a
            # graph-level match can precede the data path, and a controller that misses
            # the first states starts late, far from its initial state.
            return (plant.links_ready() and not actuator.unmatched_links()
                    and controller_status and controller_status[-1]["unmatched"] == []
                    and start.get_subscription_count() >= 1)

        assert spin_until(ros_executor, loop_matched, 30.0), \
            (controller_status[-1:], log_path.read_text(errors="replace"))
        start.publish(Empty())

        # 1. The loop runs: the plant applies the controller's commands.
        assert spin_until(ros_executor, lambda: len(internals) >= 30, 20.0)
        assert any(u != 0.0 for _, u in applied)
        w_before = internals[-1]
        # The replacement process is started now and waits with its imports done: their
        # CPU (0.6-1.6 s at load 7-10) is spent before the kill, not beside the loop while
        # the new controller takes over, and the zero-torque window holds the node's own
        # start and discovery only. Both times are measured and printed.
        replacement_log = tmp_path / "replacement.log"
        armed_from = time.monotonic()
        procs.append(arm_controller(params_file, replacement_log, "-p", "omega_init:=alpha"))
        assert spin_until(ros_executor, lambda: "armed" in replacement_log.read_text(
            errors="replace") or procs[-1].poll() is not None, 60.0)
        assert procs[-1].poll() is None, replacement_log.read_text(errors="replace")
        imports_took = time.monotonic() - armed_from
        # On a loaded machine a live controller can itself be late by more than the
        # timeout (a trip that the next command ends): count the trips before the kill.
        trips_before = actuator.safe_stops
        kill(procs[0])
        killed_at = time.monotonic()
        k_killed = int(internals[-1][0])

        # 2. No command: after the timeout the actuator stops safely, and the plant
        #    integrates zero torque (not the last command, which it would hold otherwise).
        assert spin_until(ros_executor, lambda: actuator.safe_stopped, 5.0)
        assert actuator.safe_stops == trips_before + 1
        # The timeout runs from the last command the actuator took, which on a loaded
        # machine can precede the kill by tens of ms: measure the trip from there. (A
        # command the controller sent just before it died is taken at the next spin,
        # after the kill returned: 0.3 ms after it once.)
        assert actuator.last_command_at - killed_at < WATCHDOG
        assert actuator.tripped_silence > WATCHDOG, "tripped before its timeout"
        assert spin_until(ros_executor, lambda: actuator_status[-1]["state"] == "safe_stop")
        k_safe = plant.k
        assert spin_until(ros_executor, lambda: plant.k >= k_safe + 20, 5.0)
        zero_run = [(k, u) for k, u in applied if k >= k_safe]
        assert zero_run and all(u == 0.0 for _, u in zero_run)
        assert plant.state == "running", "the plant keeps running through a safe stop"

        # 3. A new controller process (fresh state) picks up; plant and actuator go on.
        n_before = len(internals)
        peak = [0.0]

        def picked_up():
            peak[0] = max(peak[0], *(abs(value) for value in plant.x))
            return not actuator.safe_stopped and len(internals) >= n_before + 20

        released_at = time.monotonic()
        statuses_before = len(controller_status)
        release(procs[-1])
        new_commands, node_up = [], []

        def picked_up_timed():
            # Where the window goes: the new node's first status (it exists, its own links
            # matched or not), then its first command (the plant's writer matched it too).
            if not node_up and len(controller_status) > statuses_before:
                node_up.append(time.monotonic())
            if not new_commands and len(internals) > n_before:
                new_commands.append(time.monotonic())
            return picked_up()

        # On a failure, say why (docs/faults.md): the plant's state and the loop's latency.
        assert spin_until(ros_executor, picked_up_timed, 30.0), \
            (plant.state, plant.diagnosis, f"x when the wait ended: {plant.x}",
             plant.realtime_figures(), replacement_log.read_text(errors="replace"))
        assert spin_until(ros_executor, lambda: actuator_status[-1]["state"] == "running")
        first = internals[n_before]
        assert first[0] > k_killed, "the restarted controller acts on the newest state"
        # Re-initialised: its first sample's weight norms are those of a fresh controller,
        # not those the old one had adapted to.
        n = params["n"]
        wnorm = slice(5 + 3 * n, 5 + 4 * n)
        restart = {**params, "omega_init": "alpha"}
        fresh = make_controller_from_params(restart).command(first[1], [0.0] * n).w_norm
        assert first[wnorm] == list(fresh)
        assert w_before[wnorm] != list(fresh)
        k_resumed = int(first[0])
        assert spin_until(ros_executor, lambda: any(k > k_resumed and u != 0.0
                                                    for k, u in applied), 5.0)
        assert spin_until(ros_executor, lambda: plant.k >= k_resumed + 100 or
                          plant.state != "running", 10.0)
        up = f"{node_up[0] - released_at:.2f} s" if node_up else "not seen"
        print(f"restart: imports {imports_took:.2f} s ahead; the new node's first status "
              f"{up} after the release, its first command "
              f"{new_commands[0] - released_at:.2f} s after the release, "
              f"{new_commands[0] - killed_at:.2f} s after the kill; max |x| {peak[0]:.4g} "
              f"over the first 20 samples; watchdog trips {trips_before} before the kill, "
              f"{actuator.safe_stops} in all; load {os.getloadavg()[0]:.1f}")
        assert plant.state == "running", plant.diagnosis
    finally:
        for proc in procs:
            kill(proc)
        for node in list(nodes):
            ros_executor.remove_node(node)
            node.destroy_node()


def test_lockstep_actuator_has_no_watchdog_subscription(ros_context, params):
    """Lock-step: the plant waits for its torque, so the actuator must never invent one."""
    from dosc_ros.nodes.actuator_node import ActuatorNode

    actuator = ActuatorNode({**params, "mode": "lockstep"}, context=ros_context)
    try:
        assert actuator.state_sub is None
    finally:
        actuator.destroy_node()


def restart_run(omega_init: str, killed: float = 0.3, stopped: float = 0.5,
                restarted: float = 0.89, horizon: float = 3.0) -> tuple:
    """The real-time case above offline: (first |v| of the new controller, max |x| after).

    The controller runs from t = 0, dies at ``killed`` (the plant holds its last
    torque), the watchdog stops at ``stopped`` (zero torque), a fresh controller
    with ``omega_init`` starts at ``restarted``.
    """
    import numpy as np

    from dosc_ros.core.builders import make_deadzone_from_params, make_plant_from_params

    base = load_suite_params(example_config_path(2), {
        "tau.offset": 0.0, "tau.amplitude": 0.0, "dt": 0.01, "duration": horizon})
    dt = base["dt"]
    deadzone = make_deadzone_from_params(base)
    plant = make_plant_from_params(base)
    controller = make_controller_from_params(base)
    x, held, first_v, peak = list(plant.x0), 0.0, None, 0.0
    for k in range(round(horizon / dt)):
        t = k * dt
        if killed <= t < stopped:
            u = held
        elif stopped <= t < restarted - dt / 2:
            u = 0.0
        else:
            if first_v is None and t >= restarted - dt / 2:
                controller = make_controller_from_params({**base, "omega_init": omega_init})
            out = controller.command(t, x)
            controller.advance(dt)
            if t >= restarted - dt / 2 and first_v is None:
                first_v = abs(out.v)
            u = held = deadzone(out.v)
        x = plant.step(t, x, u, dt)
        if first_v is not None:
            peak = max(peak, float(np.max(np.abs(x))))
        if peak > base["divergence_bound"]:
            break
    return first_v, peak


def test_restart_needs_the_filters_started_at_the_virtual_controls():
    """Why the restart recipe sets ``omega_init:=alpha`` (see docs/faults.md).

    A fresh controller with the DSC filters at zero (the paper's simulation
    start) meets a state far from its own initial one: the surface errors
    z_i = x_i - omega_i are large, so its first command peaks (8.1e4 here) and
    the plant passes the divergence bound (1000) on the next sample. With
    omega_i(0) = alpha_{i-1}(0) (eq. 11) the first command is ~3e3 and the
    state stays below 150. Bounds: an order of magnitude either side.
    """
    v_zero, peak_zero = restart_run("zero")
    v_alpha, peak_alpha = restart_run("alpha")
    assert v_zero > 1e4 and peak_zero > 1000.0
    assert v_alpha < 1e4 and peak_alpha < 1000.0


@pytest.mark.serial
def test_real_time_plant_applies_zero_torque_once_the_actuator_is_silent(
        ros_context, ros_executor, params):
    """A probe plays the actuator for 30 samples (u = 1.5), then falls silent."""
    import array

    from dosc_ros.nodes.plant_node import PlantNode
    from dosc_ros.ros.qos import loop_qos

    silence = 0.3
    plant = PlantNode({**params, "silence_timeout": silence}, context=ros_context)
    probe = rclpy.create_node("actuator_stand_in", namespace="/dosc", context=ros_context)
    nodes = [plant, probe]
    for node in nodes:
        ros_executor.add_node(node)
    try:
        applied, statuses = [], []
        answering = [True]
        torque = probe.create_publisher(Float64MultiArray, TOPICS["torque"],
                                        loop_qos("realtime"))

        def answer(msg):
            if answering[0]:
                k, t = msg.data[0], msg.data[1]
                torque.publish(Float64MultiArray(data=array.array("d", [k, t, 1.5])))

        probe.create_subscription(Float64MultiArray, TOPICS["state"], answer,
                                  loop_qos("realtime"))
        probe.create_subscription(Float64MultiArray, TOPICS["applied"],
                                  lambda m: applied.append((int(m.data[0]), m.data[-1])),
                                  record_qos())
        probe.create_subscription(String, TOPICS["plant_status"],
                                  lambda m: statuses.append(json.loads(m.data)), status_qos())
        start = probe.create_publisher(Empty, TOPICS["start"], start_qos())
        assert spin_until(ros_executor, lambda: start.get_subscription_count() >= 1
                          and torque.get_subscription_count() >= 1
                          and plant.state_pub.get_subscription_count() >= 1, 10.0)
        start.publish(Empty())
        assert spin_until(ros_executor, lambda: sum(u == 1.5 for _, u in applied) >= 30, 10.0)
        answering[0] = False
        silent_from = plant.k
        assert spin_until(ros_executor, lambda: plant.torque_lost, 5.0)
        assert spin_until(ros_executor, lambda: statuses
                          and statuses[-1].get("torque_lost_at") is not None)
        lost_at = statuses[-1]["torque_lost_at"]   # the first sample integrated with zero
        # Until the timeout the plant holds the last torque (real time's documented hold);
        # its timeout is wall time, so at least silence / dt - 2 samples went by held.
        assert lost_at - silent_from >= silence / params["dt"] - 2
        assert spin_until(ros_executor, lambda: any(k > lost_at + 10 for k, _ in applied))
        held = [u for k, u in applied if silent_from <= k < lost_at]
        after = [u for k, u in applied if k >= lost_at]
        assert held and all(u == 1.5 for u in held)
        assert after and all(u == 0.0 for u in after)
        assert plant.state == "running"
    finally:
        for node in nodes:
            ros_executor.remove_node(node)
            node.destroy_node()
