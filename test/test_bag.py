"""Every run is also a ROS 2 bag (rosbag2, MCAP storage) in ``<out>/bag``.

Written with ``rosbags``, read back here with the ``mcap`` library and its ROS 2
decoder (``mcap-ros2-support``: an independent CDR implementation), and every sample
of every array topic compared with ``trajectory.csv``; the metadata (storage, topics,
offered QoS, message counts) is read as the YAML file ``ros2 bag info`` reads.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
mcap_reader = pytest.importorskip("mcap.reader")
ros2_decoder = pytest.importorskip("mcap_ros2.decoder")

from dosc_ros.core.recording import read_csv  # noqa: E402

TOPICS = ["plant/state", "plant/applied", "plant/disturbance_truth", "controller/command",
          "controller/estimates", "controller/internals", "actuator/torque"]


def read_bag(bag_dir):
    """Topic -> list of (log time ns, decoded message), in file order, via ``mcap``."""
    (path,) = sorted(bag_dir.glob("*.mcap"))
    messages = {}
    with open(path, "rb") as stream:
        reader = mcap_reader.make_reader(stream,
                                         decoder_factories=[ros2_decoder.DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            messages.setdefault(channel.topic, []).append((message.log_time, decoded,
                                                           schema.name))
    return messages


def columns_of(header, data, n):
    col = {name: i for i, name in enumerate(header)}

    def block(stem):
        return data[:, [col[f"{stem}{i}"] for i in range(1, n + 1)]]
    return col, block


def check_bag_against_csv(out, n, deadzone):
    header, data = read_csv(out / "trajectory.csv")
    rows = len(data)
    col, block = columns_of(header, data, n)
    k = np.arange(rows, dtype=float)
    t, v, u = data[:, col["t"]], data[:, col["v"]], data[:, col["u"]]
    expected = {
        "plant/state": np.column_stack([k, t, block("x"), np.r_[0.0, u[:-1]]]),
        "plant/applied": np.column_stack([k, t, block("x"), u]),
        "plant/disturbance_truth": np.column_stack([k, t, block("x"), block("Dtrue"), u, v]),
        "controller/command": np.column_stack([k, t, v]),
        "controller/estimates": np.column_stack([k, t, block("Dhat")]),
        "controller/internals": np.column_stack([k, t, v, data[:, col["yd"]], block("z"),
                                                 block("mu"), block("Dhat"), block("Wnorm")]),
        "actuator/torque": np.column_stack([k, t, u]),
    }
    bag = read_bag(out / "bag")
    for topic in TOPICS:
        got = bag[f"/dosc/{topic}"]
        assert len(got) == rows, topic
        assert {name for _, _, name in got} == {"std_msgs/msg/Float64MultiArray"}
        values = np.array([list(m.data) for _, m, _ in got])
        assert np.array_equal(values, expected[topic]), topic   # every sample, exactly
        labels = got[0][1].layout.dim[0].label.split(",")
        assert len(labels) == values.shape[1] and labels[:2] == ["k", "t"]
        assert [stamp for stamp, _, _ in got] == [round(x * 1e9) for x in t]
    clock = bag["/clock"]
    assert len(clock) == rows
    last = clock[-1][1].clock
    assert last.sec * 10 ** 9 + last.nanosec == round(rows * (t[1] - t[0]) * 1e9)
    # One start: a plain Empty (simulate, a suite without a run id), or run's, naming its run.
    starts = bag.get("/dosc/plant/start", []) + bag.get("/dosc/plant/start_run", [])
    assert len(starts) == 1, sorted(bag)
    return bag, rows


def check_metadata(out, rows, mode):
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    meta = meta["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    topics = {entry["topic_metadata"]["name"]: entry
              for entry in meta["topics_with_message_count"]}
    for topic in TOPICS:
        entry = topics[f"/dosc/{topic}"]
        assert entry["message_count"] == rows
        qos = entry["topic_metadata"]["offered_qos_profiles"]
        assert qos, topic
    state_qos = topics["/dosc/plant/state"]["topic_metadata"]["offered_qos_profiles"]
    text = yaml.safe_dump(state_qos)
    # The plant's state writer: volatile and reliable in both modes (a loop link, issue 25).
    assert "durability: volatile" in text and "reliability: reliable" in text, text
    return topics


def test_simulate_writes_a_bag_equal_to_its_trajectory(tmp_path):
    from dosc_ros.cli import main
    from dosc_ros.core.builders import make_deadzone_from_params
    from dosc_ros.core.config import example_config_path, load_suite_params

    out = tmp_path / "sim"
    assert main(["simulate", "--example", "2", "--duration", "0.5", "--no-figures",
                 "--out", str(out)]) == 0
    deadzone = make_deadzone_from_params(load_suite_params(example_config_path(2), {}))
    bag, rows = check_bag_against_csv(out, 3, deadzone)
    assert rows == 500
    check_metadata(out, rows, "lockstep")
    assert not any(topic.endswith("/status") for topic in bag)   # simulate has no nodes


@pytest.mark.slow
@pytest.mark.ros
def test_run_writes_the_same_bag_as_simulate_with_the_statuses(ros_domain, tmp_path):
    from dosc_ros.cli import main
    from dosc_ros.core.builders import make_deadzone_from_params
    from dosc_ros.core.config import example_config_path, load_suite_params

    args = ["--example", "1", "--tau", "0.1", "--duration", "0.3", "--no-figures"]
    done = subprocess.run([sys.executable, "-m", "dosc_ros.cli", "run", *args,
                           "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert main(["simulate", *args, "--out", str(tmp_path / "sim")]) == 0
    deadzone = make_deadzone_from_params(load_suite_params(example_config_path(1), {}))
    run_bag, rows = check_bag_against_csv(tmp_path / "run", 3, deadzone)
    run_id = json.loads((tmp_path / "run" / "summary.json").read_text())["run_id"]
    ((_, start, kind),) = run_bag["/dosc/plant/start_run"]
    assert kind == "std_msgs/msg/String" and start.data == run_id
    sim_bag = read_bag(tmp_path / "sim" / "bag")
    for topic in TOPICS:
        run_values = [list(m.data) for _, m, _ in run_bag[f"/dosc/{topic}"]]
        assert run_values == [list(m.data) for _, m, _ in sim_bag[f"/dosc/{topic}"]], topic
    for role in ("plant", "actuator", "controller"):
        (status,) = run_bag[f"/dosc/{role}/status"]
        assert '"state": "finished"' in status[1].data
    check_metadata(tmp_path / "run", rows, "lockstep")


@pytest.mark.slow
@pytest.mark.ros
def test_record_takes_a_suite_started_elsewhere(ros_context, ros_executor, tmp_path):
    """The three node processes started as `ros2 run` would, `dosc-ros record` beside them,
    the plant started by a default-QoS `plant/start` (as `ros2 topic pub --once`)."""
    import rclpy
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Empty

    from conftest import spin_until
    from dosc_ros.core.config import example_config_path, load_suite_params
    from dosc_ros.core.simulator import simulate
    from dosc_ros.ros.processes import NodeProcesses, write_params_file

    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 0.3})
    params_file = write_params_file(tmp_path / "params.yaml", params)
    out = tmp_path / "record"
    probe = rclpy.create_node("starter", context=ros_context)
    ros_executor.add_node(probe)
    record = None
    try:
        with NodeProcesses(params_file, "/dosc", tmp_path / "logs"):
            record = subprocess.Popen([sys.executable, "-m", "dosc_ros.cli", "record",
                                       "--no-figures", "--out", str(out), "--timeout", "60"],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True)
            start = probe.create_publisher(Empty, "/dosc/plant/start", QoSProfile(depth=10))
            # Record reads the parameters first: start once its recorder is on the graph.
            assert spin_until(ros_executor, lambda: start.get_subscription_count() >= 1
                              and probe.count_subscribers("/dosc/controller/internals") >= 1,
                              60.0)
            start.publish(Empty())
            stdout, stderr = record.communicate(timeout=120)
        assert record.returncode == 0, stderr
        header, data = read_csv(out / "trajectory.csv")
        assert np.array_equal(data, simulate(params).trajectory.data)   # lock-step, exact
        (out_bag,) = [out / "bag"]
        assert (out_bag / "metadata.yaml").is_file()
        assert len(read_bag(out_bag)["/dosc/plant/state"]) == 300
    finally:
        if record is not None and record.poll() is None:
            record.kill()
            record.wait(timeout=10)
        ros_executor.remove_node(probe)
        probe.destroy_node()


def test_every_message_is_the_bytes_rosbags_serialises_for_it(tmp_path):
    # The writer builds each array message from its topic's CDR head and the row's
    # doubles, and each clock from a packed body: each must be what rosbags' own
    # serializer gives for the message it decodes to, byte for byte.
    from rosbags.typesys import Stores, get_typestore

    from dosc_ros.cli import main

    out = tmp_path / "sim"
    assert main(["simulate", "--example", "1", "--tau", "0.1", "--duration", "0.2",
                 "--no-figures", "--out", str(out)]) == 0
    store = get_typestore(Stores.ROS2_KILTED)
    (path,) = sorted((out / "bag").glob("*.mcap"))
    seen = {}
    with open(path, "rb") as stream:
        for schema, channel, message in mcap_reader.make_reader(stream).iter_messages():
            raw = bytes(message.data)
            again = bytes(store.serialize_cdr(store.deserialize_cdr(raw, schema.name),
                                              schema.name))
            assert raw == again, (channel.topic, message.log_time)
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
    assert seen["/clock"] == 200 and seen["/dosc/controller/internals"] == 200, seen
