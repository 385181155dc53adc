"""Node-level tests: each node in-process on a private context, fed hand-made messages.

Every wait is bounded (``spin_until`` with a timeout); equalities on floats are
exact because a node must do precisely the core's arithmetic on the values it
receives (the lock-step suite's bit-identity with ``simulate`` rests on it).
"""

from __future__ import annotations


import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Empty  # noqa: E402

from conftest import LiveTuning, TopicProbe, spin_until  # noqa: E402
from dosc_ros.core.actuator import Actuator  # noqa: E402
from dosc_ros.core.builders import (make_controller_from_params,  # noqa: E402
                                    make_deadzone_from_params, make_delay_from_params,
                                    make_plant_from_params)
from dosc_ros.core.config import example_config_path, load_suite_params  # noqa: E402
from dosc_ros.ros.messages import applied_fields, labels, state_fields  # noqa: E402
from dosc_ros.ros.qos import command_qos, loop_qos, record_qos, start_qos  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture
def params():
    return load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 0.05})


def test_plant_integrates_exactly_the_torque_of_its_sample(ros_context, ros_executor, params):
    from dosc_ros.nodes.plant_node import PlantNode

    plant = PlantNode({**params, "autostart": False, "retry_period": 30.0},
                      context=ros_context)
    ros_executor.add_node(plant)
    probe = TopicProbe(ros_context, ros_executor)
    probe.listen("state", loop_qos())
    probe.listen("applied", record_qos())
    torque = probe.publisher("torque", loop_qos())
    start = probe.publisher("start", start_qos(), Empty)
    assert probe.matched(torque) and probe.matched(start)
    assert spin_until(ros_executor, lambda: plant.state_pub.get_subscription_count() >= 1, 10)
    start.publish(Empty())
    assert spin_until(ros_executor, lambda: len(probe.got["state"]) == 1)
    first = probe.got["state"][0]
    assert labels(first) == state_fields(3)
    assert list(first.data) == [0.0, 0.0, 0.5, 0.0, 0.0, 0.0]   # x0 and u = 0 (no sample yet)

    probe.send(torque, [1, 0.001, 0.7])          # a torque for a future sample
    probe.send(torque, [0, 0.0, 0.7, 9.0])       # wrong length
    probe.send(torque, [0, 0.0, float("nan")])   # non-finite
    probe.send(torque, [0, 0.0015, 0.7])         # not sample 0's time
    probe.send(torque, [0, 0.0, 0.7])            # the right one
    assert spin_until(ros_executor, lambda: len(probe.got["state"]) == 2)
    probe.send(torque, [0, 0.0, 0.7])            # the same again: already applied
    assert spin_until(ros_executor, lambda: plant.counters["duplicate"] == 1)

    core = make_plant_from_params(params)
    expected_x = core.step(0.0, core.x0, 0.7, 0.001)
    assert list(probe.got["state"][1].data) == [1.0, 0.001, *expected_x, 0.7]
    assert len(probe.got["state"]) == 2, "a rejected or repeated torque must not advance"
    assert probe.wait("applied", 1)
    applied = probe.got["applied"][0]   # the plant's record of sample 0: x_0 and u_0
    assert labels(applied) == applied_fields(3)
    assert list(applied.data) == [0.0, 0.0, *core.x0, 0.7]
    assert plant.counters["future"] == 1
    assert plant.counters["length"] == 1
    assert plant.counters["non_finite"] == 1
    assert plant.counters["time"] == 1


def test_lockstep_plant_steps_on_torques_ahead_and_records_each_sample(
        ros_context, ros_executor, params):
    """Release ahead in lock-step: torques 0..2 come before any later command, so the plant
    steps three times on them; it records x_k and u_k of each sample (the truth is the
    recorder's business) and says ``finished`` once the last sample is integrated."""
    from dosc_ros.nodes.plant_node import PlantNode

    short = {**params, "duration": 0.004}   # samples 0..3
    plant = PlantNode({**short, "autostart": False, "retry_period": 30.0},
                      context=ros_context)
    ros_executor.add_node(plant)
    probe = TopicProbe(ros_context, ros_executor, wait_for_match=True)
    try:
        probe.listen("state", loop_qos())
        probe.listen("applied", record_qos())
        torque = probe.publisher("torque", loop_qos())
        start = probe.publisher("start", start_qos(), Empty)
        assert spin_until(ros_executor, lambda: not plant.unmatched_links(), 10)
        start.publish(Empty())
        assert probe.wait("state", 1)
        u = [0.7, -0.2, 0.4, 1.1]
        for k in range(3):   # command 0 fixed torques 0, 1 and 2: back to back
            probe.send(torque, [k, k * 0.001, u[k]])
        assert probe.wait("state", 4) and probe.wait("applied", 3)
        assert plant.state == "running"
        probe.send(torque, [3, 0.003, u[3]])
        assert probe.wait("applied", 4)
        assert spin_until(ros_executor, lambda: plant.state == "finished", 5)
        core = make_plant_from_params(short)
        x = list(core.x0)
        for k in range(4):
            assert list(probe.got["applied"][k].data) == [k, k * 0.001, *x, u[k]]
            x = core.step(k * 0.001, x, u[k], 0.001)
        assert plant.k == 4 and len(probe.got["state"]) == 4   # no state after the last
        assert plant.counters == {**plant.counters, "duplicate": 0, "stale": 0, "future": 0}
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_actuator_applies_deadzone_and_delay_by_time_stamp(ros_context, ros_executor, params):
    """Lock-step with tau = 0.1 s (100 samples): command j fixes every torque up to sample
    j + 100, so the actuator releases ahead up to ``LOCKSTEP_WINDOW`` samples past the
    newest command: 0..W on command 0, then one a command; past the last sample a command
    releases nothing; a repeat of the last command releases again every torque since it.
    Every u is the one ``Actuator.apply`` gives command by command
    (``simulate``'s)."""
    from dosc_ros.nodes.actuator_node import ActuatorNode
    from dosc_ros.ros.messages import LOCKSTEP_WINDOW as W

    long_run = {**params, "duration": 0.15}   # samples 0..149
    actuator = ActuatorNode(long_run, context=ros_context)
    ros_executor.add_node(actuator)
    probe = TopicProbe(ros_context, ros_executor)
    probe.listen("torque", loop_qos())
    command = probe.publisher("command", command_qos())
    assert probe.matched(command)
    assert spin_until(ros_executor, lambda: actuator.torque_pub.get_subscription_count() >= 1,
                      10)
    assert actuator.window == W
    commands = [3.0 + 0.01 * k for k in range(150)]   # 0.15 s of commands, tau = 0.1 s
    for j, v in enumerate(commands):   # one in flight at a time, as in lock-step
        probe.send(command, [j, j * 0.001, v])
        if j == 10:
            probe.send(command, [3, 0.003, 9.0])             # stale: refused
            probe.send(command, [11, 0.0115, 9.0])           # wrong time stamp: refused
            # A repeat: torques 10..10 + W again, every one released since command 10
            # (the plant takes the one it lost, if it lost one, and counts the others).
            probe.send(command, [10, 0.010, 9.0])
            assert probe.wait("torque", W + 11 + W + 1)
        assert spin_until(ros_executor, lambda: len(probe.got["torque"]) == min(
            W + j + 1, 150) + (W + 1) * (j >= 10))
    assert spin_until(ros_executor, lambda: actuator.state == "finished")
    reference = Actuator(make_deadzone_from_params(params), make_delay_from_params(params))
    u = [reference.apply(k * 0.001, v) for k, v in enumerate(commands)]
    got = [list(m.data) for m in probe.got["torque"]]
    repeat = got[W + 11:W + 11 + W + 1]
    del got[W + 11:W + 11 + W + 1]
    assert repeat == [[k, k * 0.001, u[k]] for k in range(10, 10 + W + 1)]
    assert got == [[k, k * 0.001, u[k]] for k in range(150)]
    assert u[50] == 0.0, "nothing released before t = tau"
    assert u[149] > 0.0
    assert actuator.counters["stale"] == 1 and actuator.counters["time"] == 1
    assert actuator.counters["duplicate"] == 1


def test_lockstep_actuator_with_a_delay_below_a_sample_answers_each_command(
        ros_context, ros_executor, params):
    """tau = 0: no torque is fixed before its own command, so the loop is the ring: one
    torque a command, for its own sample, ``Actuator.apply``'s value."""
    from dosc_ros.nodes.actuator_node import ActuatorNode

    ring = {**params, "tau.offset": 0.0}
    actuator = ActuatorNode(ring, context=ros_context)
    ros_executor.add_node(actuator)
    probe = TopicProbe(ros_context, ros_executor, wait_for_match=True)
    try:
        probe.listen("torque", loop_qos())
        command = probe.publisher("command", command_qos())
        assert spin_until(ros_executor, lambda: not actuator.unmatched_links(), 10)
        reference = Actuator(make_deadzone_from_params(ring), make_delay_from_params(ring))
        for k in range(20):
            v = 3.0 - 0.4 * k
            probe.send(command, [k, k * 0.001, v])
            assert probe.wait("torque", k + 1)
            assert list(probe.got["torque"][k].data) == [
                k, k * 0.001, reference.apply(k * 0.001, v)]
        spin_until(ros_executor, lambda: False, 0.2)
        assert len(probe.got["torque"]) == 20
    finally:
        ros_executor.remove_node(actuator)
        actuator.destroy_node()


def test_real_time_actuator_releases_a_covered_torque_on_the_state_before_its_command(
        ros_context, ros_executor, params):
    """Release ahead: with tau = 0.05 s at dt = 0.01 s the torque of sample k needs only
    the commands up to t_k - tau, so it goes out on state k, with sample k + 1's; command
    k then sends nothing more (its torque is out); an uncovered sample waits; a command
    for a sample the plant is past is only recorded."""
    from dosc_ros.nodes.actuator_node import ActuatorNode

    rt = {**params, "mode": "realtime", "dt": 0.01, "duration": 1.0, "tau.offset": 0.05,
          "watchdog_timeout": 30.0}
    actuator = ActuatorNode(rt, context=ros_context)
    ros_executor.add_node(actuator)
    probe = TopicProbe(ros_context, ros_executor, wait_for_match=True)
    try:
        torque_qos = loop_qos("realtime")
        torque_qos.depth = 10    # as the plant's: two torques can come back to back
        probe.listen("torque", torque_qos)
        command = probe.publisher("command", command_qos("realtime"))
        state = probe.publisher("state", loop_qos("realtime"))
        assert spin_until(ros_executor, lambda: not actuator.unmatched_links(), 10)
        reference = Actuator(make_deadzone_from_params(rt), make_delay_from_params(rt))
        deadzone = make_deadzone_from_params(rt)

        def v_of(k):
            return 3.0 + 0.1 * k

        for k in range(10):   # commands up to t = 0.09 s
            probe.send(command, [k, k * 0.01, v_of(k)])
            assert probe.wait("torque", k + 1)
            reference.apply(k * 0.01, v_of(k))
        probe.send(state, [12, 0.12, 0.0, 0.0, 0.0, 0.0])   # t - tau = 0.07 (and 0.08 for 13)
        assert probe.wait("torque", 12)
        assert [list(m.data) for m in probe.got["torque"][10:12]] == [
            [12, 0.12, reference.line.value_at(0.12 - 0.05)],
            [13, 0.13, reference.line.value_at(0.13 - 0.05)]]
        probe.send(state, [15, 0.15, 0.0, 0.0, 0.0, 0.0])   # t - tau = 0.10: not yet covered
        probe.send(command, [10, 0.10, v_of(10)])      # the plant is past 10: recorded only
        assert spin_until(ros_executor, lambda: actuator.late_commands == 1, 5)
        probe.send(state, [15, 0.15, 0.0, 0.0, 0.0, 0.0])   # 15 now covered, 16 (0.11) not
        assert probe.wait("torque", 13)
        reference.line.record(0.10, deadzone(v_of(10)))
        assert list(probe.got["torque"][12].data) == [
            15, 0.15, reference.line.value_at(0.15 - 0.05)]
        probe.send(command, [15, 0.15, v_of(15)])      # in time: its torque is out already
        probe.send(command, [16, 0.16, v_of(16)])      # 16 (t - tau = 0.11) is not: it goes
        assert probe.wait("torque", 14)
        reference.line.record(0.15, deadzone(v_of(15)))
        reference.line.record(0.16, deadzone(v_of(16)))
        assert list(probe.got["torque"][13].data) == [
            16, 0.16, reference.line.value_at(0.16 - 0.05)]
        assert actuator.released_ahead == 3 and len(probe.got["torque"]) == 14
    finally:
        ros_executor.remove_node(actuator)
        actuator.destroy_node()


def test_controller_answers_each_state_and_repeats_from_cache(ros_context, ros_executor,
                                                              params):
    from dosc_ros.nodes.controller_node import ControllerNode

    controller = ControllerNode(params, context=ros_context)
    ros_executor.add_node(controller)
    probe = TopicProbe(ros_context, ros_executor)
    for key in ("command",):
        probe.listen(key, command_qos())
    for key in ("estimates", "internals"):
        probe.listen(key, record_qos())
    state = probe.publisher("state", loop_qos())
    assert probe.matched(state)
    assert spin_until(ros_executor, lambda: controller.command_pub.get_subscription_count() >= 1
                      and controller.internals_pub.get_subscription_count() >= 1, 10)
    core = make_controller_from_params(params)
    x = [[0.5, 0.0, 0.0], [0.49, 0.02, -0.1], [0.48, 0.03, -0.3]]
    for k, xk in enumerate(x):
        probe.send(state, [k, k * 0.001, *xk, 0.0])
        if k == 1:
            probe.send(state, [1, 0.001, *xk, 0.0])               # a repeat: answered from cache
            probe.send(state, [5, 0.005, *xk, 0.0])               # a gap in lock-step: refused
            probe.send(state, [2, 0.002, float("inf"), 0.0, 0.0, 0.0])   # non-finite: refused
    assert spin_until(ros_executor, lambda: len(probe.got["command"]) == 4
                      and len(probe.got["internals"]) == 3)
    expected = [core.update(k * 0.001, xk, 0.001) for k, xk in enumerate(x)]
    commands = [list(m.data) for m in probe.got["command"]]
    assert commands == [[0, 0.0, expected[0].v], [1, 0.001, expected[1].v],
                        [1, 0.001, expected[1].v], [2, 0.002, expected[2].v]]
    assert list(probe.got["estimates"][2].data) == [2, 0.002, *expected[2].d_hat]
    internals = probe.got["internals"][2]
    fields = labels(internals)
    row = dict(zip(fields, internals.data))
    assert row["z1"] == expected[2].z[0] and row["Wnorm3"] == expected[2].w_norm[2]
    assert row["alpha2"] == expected[2].alpha[1] and row["mu3"] == expected[2].mu[2]
    assert controller.counters == {**controller.counters, "duplicate": 1, "future": 1,
                                   "non_finite": 1}


def test_parameters_are_declared_with_descriptors_and_read_from_the_params_file(
        ros_context):
    from dosc_ros.nodes.controller_node import ControllerNode
    from dosc_ros.nodes.plant_node import PlantNode

    path = str(example_config_path(2))
    controller = ControllerNode(context=ros_context,
                                cli_args=["--ros-args", "--params-file", path])
    plant = PlantNode(context=ros_context, cli_args=["--ros-args", "--params-file", path])
    suite = load_suite_params(path)
    try:
        for name in ("k", "h", "Lambda", "tau.offset", "deadzone.b_r", "method"):
            assert controller.params[name] == suite[name], name
        assert plant.params["plant"] == "example2" and plant.params["x0"] == suite["x0"]
        k = controller.describe_parameter("k")
        assert not k.read_only and "surface gains" in k.description
        dt = controller.describe_parameter("dt")
        assert dt.read_only and dt.floating_point_range[0].from_value == 0.0
        n = plant.describe_parameter("n")
        assert n.integer_range[0].from_value == 2
        assert controller.get_fully_qualified_name() == "/dosc/controller"
    finally:
        controller.destroy_node()
        plant.destroy_node()


def test_a_bad_params_file_value_is_refused_naming_the_parameter(ros_context, tmp_path):
    from dosc_ros.core.parameters import ConfigError
    from dosc_ros.nodes.controller_node import ControllerNode

    bad = tmp_path / "bad.yaml"
    bad.write_text("/**/controller:\n  ros__parameters:\n    h: [2.0, 4.0, -3.0]\n")
    with pytest.raises(ConfigError, match="^h: every entry must be > 0"):
        ControllerNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(bad)])


def test_live_gain_change_is_applied_between_samples_and_a_bad_one_refused(
        ros_context, ros_executor, params):
    """Through the standard parameter services (an AsyncParameterClient)."""
    live = LiveTuning(params, ros_context, ros_executor)
    good = live.set([Parameter("k", Parameter.Type.DOUBLE_ARRAY, [25.0, 30.0, 40.0])])
    assert good[0].successful, good[0].reason
    negative = live.set([Parameter("k", Parameter.Type.DOUBLE_ARRAY, [-1.0, 30.0, 40.0])])
    assert not negative[0].successful
    assert negative[0].reason == "k: every entry must be > 0, got -1.0 at index 0"
    design = live.set([Parameter("h", Parameter.Type.DOUBLE_ARRAY, [2.0, 4.0, 0.0])])
    assert not design[0].successful and design[0].reason.startswith("h:")
    short = live.set([Parameter("k", Parameter.Type.DOUBLE_ARRAY, [25.0, 30.0])])
    assert not short[0].successful and "must have 3 entries" in short[0].reason
    frozen = live.set([Parameter("dt", Parameter.Type.DOUBLE, 0.002)])
    assert not frozen[0].successful
    controller = live.controller
    assert controller.get_parameter("k").value.tolist() == [25.0, 30.0, 40.0]
    assert controller.get_parameter("dt").value == 0.001

    node_v, core_v = live.second_commands({"k": [25.0, 30.0, 40.0]})
    assert controller.applied_changes == [(1, {"k": [25.0, 30.0, 40.0]})]
    assert controller.controller.gains.k == (25.0, 30.0, 40.0)
    assert node_v == core_v


def test_each_node_reports_its_own_unmatched_links_until_its_peers_match(
        ros_context, ros_executor, params):
    """The status names the node's own links still unmatched, and is republished when
    they match: the supervisor starts the loop only when every node's list is empty."""
    from std_msgs.msg import String

    from dosc_ros.nodes.controller_node import ControllerNode
    from dosc_ros.ros.qos import status_qos

    controller = ControllerNode(params, context=ros_context)
    ros_executor.add_node(controller)
    probe = TopicProbe(ros_context, ros_executor)
    try:
        probe.listen("controller_status", status_qos(), kind=String)
        assert probe.wait("controller_status", 1)
        first = probe.last_status("controller_status")
        assert first["unmatched"] == ["/dosc/plant/state matched to 0 of 1 publishers",
                                      "/dosc/controller/command matched to 0 of 1 subscribers"]
        state = probe.publisher("state", loop_qos())
        assert spin_until(ros_executor, lambda: controller.unmatched_links()
                          == ["/dosc/controller/command matched to 0 of 1 subscribers"], 10)
        probe.listen("command", command_qos())
        assert spin_until(ros_executor, lambda: probe.last_status("controller_status")
                          .get("unmatched") == [], 10)
        assert state.get_subscription_count() == 1
    finally:
        ros_executor.remove_node(controller)
        controller.destroy_node()


def test_real_time_controller_queues_states_while_busy_and_answers_each_in_order(
        ros_context, ros_executor, params):
    """``state_queue_depth``: ten states published while the controller is not spinning
    (busy) are all answered, in order, once it runs; with the default 1 it keeps only the
    newest (the reader's history depth)."""
    from dosc_ros.nodes.controller_node import ControllerNode

    rt = {**params, "mode": "realtime", "dt": 0.01, "duration": 1.0}
    newest_only = ControllerNode(rt, context=ros_context)
    assert newest_only.state_sub.qos_profile.depth == 1
    newest_only.destroy_node()
    controller = ControllerNode({**rt, "state_queue_depth": 20}, context=ros_context)
    assert controller.state_sub.qos_profile.depth == 20
    ros_executor.add_node(controller)
    probe = TopicProbe(ros_context, ros_executor, wait_for_match=True)
    try:
        probe.listen("command", command_qos("realtime"))
        state = probe.publisher("state", loop_qos("realtime"))
        assert spin_until(ros_executor, lambda: not controller.unmatched_links(), 10)
        for k in range(10):   # no spinning in between: the controller is "busy"
            probe.send(state, [k, k * 0.01, 0.5, 0.0, 0.0, 0.0])
        assert probe.wait("command", 10)
        assert [int(m.data[0]) for m in probe.got["command"]] == list(range(10))
    finally:
        ros_executor.remove_node(controller)
        controller.destroy_node()
