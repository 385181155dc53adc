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
import time

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
mcap_reader = pytest.importorskip("mcap.reader")
ros2_decoder = pytest.importorskip("mcap_ros2.decoder")

from dosc_ros.core.recording import read_csv  # noqa: E402
from run_process import run_with_a_stall  # noqa: E402

TOPICS = ["plant/state", "plant/applied", "plant/disturbance_truth", "controller/command",
          "controller/estimates", "controller/internals", "actuator/torque"]


ARRAY = "std_msgs/msg/Float64MultiArray"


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


def custom_data(out):
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    return meta["rosbag2_bagfile_information"]["custom_data"]


def one_per_sample(got, topic):
    """The messages of ``got`` one per sample index: a lock-step repeat (a resend) must be
    equal to the first, and is dropped."""
    first = {}
    for stamp, message, name in got:
        k = int(message.data[0])
        if k in first:
            assert list(first[k][1].data) == list(message.data), (topic, k)
        else:
            first[k] = (stamp, message, name)
    return [first[k] for k in sorted(first)]


def check_bag_against_csv(out, n, deadzone, wire=False):
    """Every array topic against trajectory.csv, each stamp wall_start + t (ns since the
    epoch, wall_start in the metadata). ``wire``: a local run's bag, of what the nodes
    published (a repeat once, the live internals' recorded fields, no estimates or /clock:
    nobody read them)."""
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
    recorded = ["k", "t", "v", "yd"] + [f"{stem}{i}" for stem in ("z", "mu", "Dhat", "Wnorm")
                                        for i in range(1, n + 1)]
    meta = custom_data(out)
    wall_start = int(meta["dosc_ros.wall_start_ns"])
    assert meta["dosc_ros.stamps"].startswith("wall_start + t")
    assert meta["dosc_ros.source"].startswith("wire" if wire else "record")
    assert "disturbance_truth: derived, not received" in meta["dosc_ros.derived"]
    assert abs(wall_start / 1e9 - time.time()) < 600   # the calendar, not 1970
    bag = read_bag(out / "bag")
    for topic in TOPICS:
        got = bag.get(f"/dosc/{topic}", [])
        if wire and topic == "controller/estimates":
            assert not got   # published only to a reader: a run has none
            continue
        assert [stamp for stamp, _, _ in got] == [wall_start + round(m.data[1] * 1e9)
                                                  for _, m, _ in got], topic
        if wire:
            got = one_per_sample(got, topic)
        assert len(got) == rows, topic
        assert {name for _, _, name in got} == {"std_msgs/msg/Float64MultiArray"}
        values = np.array([list(m.data) for _, m, _ in got])
        labels = got[0][1].layout.dim[0].label.split("|run=")[0].split(",")
        if topic == "controller/internals":
            values = values[:, [labels.index(name) for name in recorded]]
            labels = recorded
        assert np.array_equal(values, expected[topic]), topic   # every sample, exactly
        assert len(labels) == values.shape[1] and labels[:2] == ["k", "t"]
    if wire:
        assert "/clock" not in bag   # published only to a reader: a run has none
    else:
        clock = bag["/clock"]
        assert len(clock) == rows
        last = clock[-1][1].clock
        assert last.sec * 10 ** 9 + last.nanosec == round(rows * (t[1] - t[0]) * 1e9)
    # One start: a plain Empty (simulate, a suite without a run id), or run's, naming its run.
    starts = bag.get("/dosc/plant/start", []) + bag.get("/dosc/plant/start_run", [])
    assert len(starts) == 1, sorted(bag)
    assert starts[0][0] == wall_start
    return bag, rows


def check_metadata(out, rows, mode, wire=False):
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    meta = meta["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    topics = {entry["topic_metadata"]["name"]: entry
              for entry in meta["topics_with_message_count"]}
    bag = read_bag(out / "bag")
    for topic in TOPICS:
        if wire and topic == "controller/estimates":
            continue
        entry = topics[f"/dosc/{topic}"]
        assert entry["message_count"] == len(bag[f"/dosc/{topic}"])
        assert entry["message_count"] == rows or wire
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
def test_a_lockstep_run_bags_what_its_nodes_published_at_wall_start_plus_t(ros_domain,
                                                                          tmp_path):
    """Issue 25 item 3, lock-step: the bag holds what the nodes published (labels with the
    run id, bytes as each node serialises them), stamped wall start + t, the wall start
    (when run sent the start) in metadata.yaml; its data is simulate's."""
    from array import array

    from dosc_ros.cli import main
    from dosc_ros.core.builders import make_deadzone_from_params
    from dosc_ros.core.config import example_config_path, load_suite_params
    from dosc_ros.ros.messages import ArrayEncoder

    args = ["--example", "1", "--tau", "0.1", "--duration", "0.3", "--no-figures"]
    before = time.time_ns()
    done = subprocess.run([sys.executable, "-m", "dosc_ros.cli", "run", *args,
                           "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=180)
    after = time.time_ns()
    assert done.returncode == 0, done.stderr
    assert main(["simulate", *args, "--out", str(tmp_path / "sim")]) == 0
    deadzone = make_deadzone_from_params(load_suite_params(example_config_path(1), {}))
    run_bag, rows = check_bag_against_csv(tmp_path / "run", 3, deadzone, wire=True)
    meta = custom_data(tmp_path / "run")
    assert before < int(meta["dosc_ros.wall_start_ns"]) < after
    run_id = json.loads((tmp_path / "run" / "summary.json").read_text())["run_id"]
    assert meta["dosc_ros.run_id"] == run_id
    ((_, start, kind),) = run_bag["/dosc/plant/start_run"]
    assert kind == "std_msgs/msg/String" and start.data == run_id
    sim_bag = read_bag(tmp_path / "sim" / "bag")
    for topic in set(TOPICS) - {"controller/estimates", "controller/internals"}:
        run_values = [list(m.data) for _, m, _ in
                      one_per_sample(run_bag[f"/dosc/{topic}"], topic)]
        assert run_values == [list(m.data) for _, m, _ in sim_bag[f"/dosc/{topic}"]], topic
    for role in ("plant", "actuator", "controller"):
        (status,) = run_bag[f"/dosc/{role}/status"]
        assert '"state": "finished"' in status[1].data
    check_metadata(tmp_path / "run", rows, "lockstep", wire=True)
    for topic in ("controller/internals", "actuator/torque", "plant/state"):
        for _, msg, _ in run_bag[f"/dosc/{topic}"][:20]:
            label = msg.layout.dim[0].label
            assert label.endswith(f"|run={run_id}"), (topic, label)
            fields = label.split("|run=")[0].split(",")
            assert len(fields) == len(msg.data)
    # Each message is the message its node publishes (rclpy's serialization, label and run
    # id; decoded, as CDR's alignment padding bytes are unspecified).
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_KILTED)
    raw = _raw_messages(tmp_path / "run" / "bag", "/dosc/controller/internals")
    for (_, msg, _), data in zip(run_bag["/dosc/controller/internals"], raw):
        fields = msg.layout.dim[0].label.split("|run=")[0].split(",")
        sent = ArrayEncoder(fields, run_id).encode(array("d", msg.data))
        ours, theirs = (store.deserialize_cdr(bytes(b), ARRAY) for b in (data, sent))
        assert len(data) == len(sent) and ours.layout == theirs.layout
        assert ours.data.tobytes() == theirs.data.tobytes()


def _raw_messages(bag_dir, topic):
    (path,) = sorted(bag_dir.glob("*.mcap"))
    with open(path, "rb") as stream:
        return [bytes(message.data) for _, _, message in
                mcap_reader.make_reader(stream).iter_messages(topics=[topic])]


@pytest.mark.serial
@pytest.mark.slow
@pytest.mark.ros
def test_a_real_time_bag_shows_the_missed_samples_and_the_gaps(ros_domain, tmp_path):
    """Issue 25 item 3, real time: the actuator stopped (SIGSTOP) for 0.3 s makes missed
    samples; the bag holds only what was published: one controller/command and
    controller/internals per sample the controller answered (steps - controller_gaps of
    summary.json), no torque before the plant's deadline for a sample it reports missed
    (a torque stamped after the plant's next state is one of its missed samples), each
    on-time sample's applied torque one the actuator sent; stamps are publish times in
    the run's wall window."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    out = tmp_path / "run"
    before = time.time_ns()
    # 0.5 s into the run, the actuator stopped for 0.3 s.
    _, said = run_with_a_stall(out, duration=3, stall=0.3, after=0.5)
    after = time.time_ns()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] in ("finished", "diverged"), said
    steps, missed, gaps = summary["steps"], summary["missed"], summary["controller_gaps"]
    assert missed > 0 and summary["slip_windows_dropped"] == 0, summary
    missed_set = {k for k0, k1 in summary["slip_windows"] for k in range(k0, k1 + 1)}
    assert len(missed_set) == missed
    bag = read_bag(out / "bag")
    meta = custom_data(out)
    assert meta["dosc_ros.stamps"].startswith("publish")
    run_id = summary["run_id"]
    for topic in TOPICS:
        for stamp, msg, _ in bag.get(f"/dosc/{topic}", []):
            assert before < stamp < after, topic
            assert msg.layout.dim[0].label.endswith(f"|run={run_id}"), topic
    answered = {int(m.data[0]) for _, m, _ in bag["/dosc/controller/internals"]}
    commands = {int(m.data[0]) for _, m, _ in bag["/dosc/controller/command"]}
    assert len(answered) == len(bag["/dosc/controller/internals"]) == steps - gaps
    assert commands == answered
    # The plant's state k + 1 goes out right after it integrated sample k (stamped after
    # the publish; a torque before it): a torque of k stamped later came too late for k.
    state_at = {}
    for stamp, msg, _ in bag["/dosc/plant/state"]:
        state_at.setdefault(int(msg.data[0]), stamp)
    torques = {}
    for stamp, msg, _ in bag["/dosc/actuator/torque"]:
        torques.setdefault(int(msg.data[0]), []).append((stamp, msg.data[2]))
    too_late = {k for k in range(steps - 1)
                if all(stamp > state_at.get(k + 1, float("inf"))
                       for stamp, _ in torques.get(k, []))}
    assert too_late and too_late <= missed_set, (sorted(too_late)[:10], missed)
    assert len(bag["/dosc/actuator/torque"]) != steps or too_late   # not a perfect series
    applied = {int(m.data[0]): m.data[-1] for _, m, _ in bag["/dosc/plant/applied"]}
    assert len(applied) == steps
    for k, u in applied.items():
        if k not in missed_set:
            assert u in [sent for _, sent in torques[k]], k   # the torque as sent
    header, data = read_csv(out / "trajectory.csv")
    assert np.array_equal(np.array([applied[k] for k in range(steps)]),
                          data[:, header.index("u")])
    # rosbags reads it too (the mcap library above).
    store = get_typestore(Stores.ROS2_KILTED)
    with Reader(out / "bag") as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        first = next(reader.messages())
        store.deserialize_cdr(first[2], first[0].msgtype)
    assert counts["/dosc/controller/command"] == len(bag["/dosc/controller/command"])
    print(f"real-time bag: {steps} samples, missed {missed}, controller gaps {gaps}; "
          f"messages {counts}")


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


def _bag_bytes(out):
    return {name: (out / "bag" / name).read_bytes() for name in ("bag.mcap", "metadata.yaml")}


def test_a_bag_written_in_frames_is_the_bag_rosbags_writes_message_by_message(tmp_path,
                                                                               monkeypatch):
    # write_frames hands rosbags' MCAP writer a block's records at once: the files must be
    # those of one Writer.write per message (the chunks, their indexes, the metadata), over
    # a run of several chunks with statuses written after the samples (as run's are).
    from rosbags.rosbag2 import Writer

    from dosc_ros.core.config import example_config_path, load_suite_params
    from dosc_ros.core.simulator import simulate
    from dosc_ros.ros import mcap_frames
    from dosc_ros.ros.bag import write_run_bag

    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1, "duration": 2.5})
    trajectory = simulate(params).trajectory
    statuses = {"plant": {"state": "finished", "k": 2500}, "actuator": None}
    calls = []
    real_write = Writer.write
    monkeypatch.setattr(Writer, "write", lambda self, *a: calls.append(1) or real_write(self, *a))
    written = {}
    for how in ("frames", "one by one"):
        if how == "one by one":
            monkeypatch.setattr(mcap_frames, "_storage", lambda bag: None)
        calls.clear()
        out = tmp_path / how.replace(" ", "_")
        write_run_bag(out, trajectory, params, statuses, run_id="r1",
                      wall_start_ns=1_766_000_000_123_456_789)
        written[how] = (_bag_bytes(out), len(calls))
    (frames, frame_calls), (single, single_calls) = written["frames"], written["one by one"]
    assert single_calls == 8 * 2500 + 2 and frame_calls == 2    # the start and a status
    assert len(single["bag.mcap"]) > 2 * 2 ** 20                 # three chunks at least
    assert frames == single


def test_frames_cross_chunks_and_mix_with_single_writes_as_rosbags_writes_them(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from dosc_ros.ros.mcap_frames import payloads, write_frames

    store = get_typestore(Stores.ROS2_KILTED)
    rng = np.random.default_rng(7)
    big = rng.normal(size=(700, 613))               # 4.9 kB a message: chunks end mid-frame
    small = rng.normal(size=(700, 3))
    stamps = np.sort(rng.integers(10**9, 2 * 10**9, size=700))
    heads = (b"\x00\x01\x00\x00", b"\x00\x01\x00\x00\x07\x00\x00\x00abcdefg\x00")
    files = []
    for batched in (True, False):
        path = tmp_path / ("frames" if batched else "single") / "bag"   # the same name
        with Writer(path, version=Writer.VERSION_LATEST,
                    storage_plugin=StoragePlugin.MCAP) as bag:
            a = bag.add_connection("/a", ARRAY, typestore=store)
            b = bag.add_connection("/b", ARRAY, typestore=store)
            for part in (slice(0, 250), slice(250, 700)):
                slots = [(a, stamps[part], payloads(heads[0], big[part])),
                         (b, stamps[part] + 5, payloads(heads[1], small[part]))]
                if batched:
                    write_frames(bag, slots)
                else:
                    for i in range(len(stamps[part])):
                        for connection, times, data in slots:
                            bag.write(connection, int(times[i]), data[i].tobytes())
                bag.write(b, int(stamps[part][-1]) + 9, b"\x00\x01\x00\x00" + bytes(12))
        files.append((path / "bag.mcap").read_bytes() + (path / "metadata.yaml").read_bytes())
    assert len(files[0]) > 3 * 2 ** 20
    assert files[0] == files[1]


def test_the_bags_own_typestore_is_rosbags_kilted_for_its_types(tmp_path, monkeypatch):
    # The bag's typestore holds only its own types (made in milliseconds): each must be
    # the Kilted store's, and a bag written with the whole Kilted store the same file.
    from rosbags.typesys import Stores, get_typestore

    from dosc_ros.core.config import example_config_path, load_suite_params
    from dosc_ros.core.simulator import simulate
    from dosc_ros.ros import bag as bag_module

    kilted, small = get_typestore(Stores.ROS2_KILTED), bag_module.bag_typestore()
    for name in bag_module.BAG_TYPES:
        assert small.fielddefs[name] == kilted.fielddefs[name], name
        assert small.generate_msgdef(name) == kilted.generate_msgdef(name), name
        assert small.hash_rihs01(name) == kilted.hash_rihs01(name), name
    params = load_suite_params(example_config_path(2), {"duration": 0.3})
    trajectory = simulate(params).trajectory
    written = []
    for store in (None, kilted):
        if store is not None:
            monkeypatch.setattr(bag_module, "bag_typestore", lambda: store)
        out = tmp_path / ("kilted" if store else "own")
        bag_module.write_run_bag(out, trajectory, params, {"controller": {"state": "done"}},
                                 wall_start_ns=1_766_000_000_000_000_001)
        written.append(_bag_bytes(out))
    assert written[0] == written[1]
