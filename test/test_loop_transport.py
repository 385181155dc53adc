"""The loop's fast paths: records streamed to files, loop messages as serialized bytes,
the nodes' scheduling settings (issue 11)."""

from __future__ import annotations

import array
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from rclpy.serialization import serialize_message  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

from dosc_ros.core.parameters import ConfigError  # noqa: E402
from dosc_ros.ros.messages import (COMMAND_FIELDS, TORQUE_FIELDS, ArrayEncoder,  # noqa: E402
                                   MessageError, decode_array, make_array_message,
                                   applied_fields, state_fields, truth_fields)
from dosc_ros.ros.records import (STAMP, RecordReader, RecordWriter,  # noqa: E402
                                  open_record)
from dosc_ros.ros.scheduling import (default_scheduling, parse_scheduling,  # noqa: E402
                                     tune_process)


@pytest.mark.parametrize("fields", [state_fields(3), state_fields(2), COMMAND_FIELDS,
                                    TORQUE_FIELDS, ["k"]], ids=lambda f: ",".join(f))
def test_encoded_bytes_are_rclpys_message_and_decode_back_exactly(fields):
    values = array.array("d", [math.pi * (i + 1) / 7.0 for i in range(len(fields))])
    msg = make_array_message(fields)
    msg.data = values
    encoded = ArrayEncoder(fields).encode(values)
    # The same message rclpy would send: it deserializes to the same layout and values.
    from rclpy.serialization import deserialize_message
    back = deserialize_message(encoded, Float64MultiArray)
    assert back.layout.dim[0].label == ",".join(fields)
    assert back.data.tobytes() == values.tobytes()
    assert decode_array(encoded, "t").tobytes() == values.tobytes()
    assert decode_array(serialize_message(msg), "t").tobytes() == values.tobytes()


def test_decode_takes_any_layout_a_foreign_publisher_sends():
    plain = Float64MultiArray(data=[1.0, -2.5, 3.25])
    assert list(decode_array(serialize_message(plain), "t")) == [1.0, -2.5, 3.25]
    assert list(decode_array(serialize_message(Float64MultiArray()), "t")) == []
    odd = Float64MultiArray(data=[7.0])
    odd.layout.dim = [MultiArrayDimension(label="ab", size=1, stride=1),
                      MultiArrayDimension(label="", size=2, stride=3)]
    odd.layout.data_offset = 5
    assert list(decode_array(serialize_message(odd), "t")) == [7.0]


@pytest.mark.parametrize("raw", [b"", b"\x00\x01\x00\x00", b"\x00\x01\x00\x00\xff\xff\xff\x7f"])
def test_malformed_bytes_are_refused_naming_the_topic(raw):
    with pytest.raises(MessageError, match="plant/state"):
        decode_array(raw, "plant/state")


def test_truncated_message_is_refused():
    raw = serialize_message(Float64MultiArray(data=[1.0, 2.0]))
    with pytest.raises(MessageError, match="truncated"):
        decode_array(raw[:-3], "t")


def test_record_rows_stream_to_the_reader_and_a_torn_row_is_never_read(tmp_path):
    fields = truth_fields(3)
    writer = RecordWriter(tmp_path, "disturbance_truth")
    reader = RecordReader(tmp_path, "disturbance_truth")
    assert reader.poll() is None          # nothing written yet
    writer.open(fields)
    rows = [array.array("d", [k, k * 1e-3] + [k + i / 10 for i in range(len(fields) - 2)])
            for k in range(3)]
    before = time.time_ns()
    for row in rows[:2]:
        assert writer.write(row)
    got = reader.poll()
    assert reader.labels == fields and got.shape == (2, len(fields))
    assert got.tobytes() == rows[0].tobytes() + rows[1].tobytes()
    # Each row's wall time of the write follows it (the bag's publish times).
    assert before <= reader.stamps[0] <= reader.stamps[1] <= time.time_ns()
    # Half a row (a writer killed mid-write) waits; the rest of it completes the row.
    whole = rows[2].tobytes() + STAMP.pack(1234)
    with open(writer.data_path, "ab") as stream:
        stream.write(whole[:20])
    assert reader.poll().shape == (0, len(fields))
    with open(writer.data_path, "ab") as stream:
        stream.write(whole[20:])
    assert reader.poll().tobytes() == rows[2].tobytes() and list(reader.stamps) == [1234]
    labels, whole_rows, stamps = open_record(tmp_path, "disturbance_truth")
    assert labels == fields and whole_rows.shape == (3, len(fields))
    assert list(stamps)[2] == 1234 and np.array_equal(whole_rows[2], rows[2])
    # A row of another width would break the framing: refused and counted, not written.
    assert not writer.write(array.array("d", [1.0, 2.0]))
    assert writer.refused == 1 and reader.poll().shape == (0, len(fields))
    writer.close()
    reader.close()


def test_an_unwritable_record_dir_is_a_config_error_naming_it(tmp_path):
    with pytest.raises(ConfigError, match="record_dir: cannot write the record"):
        RecordWriter(tmp_path / "missing", "internals").open(["k", "t"])


def test_recorder_takes_the_files_rows_as_messages(tmp_path, ros_context):
    from dosc_ros.ros.recorder import Recorder

    n, steps = 3, 4
    truth = RecordWriter(tmp_path, "applied")
    truth.open(applied_fields(n))
    internals = RecordWriter(tmp_path, "internals")
    labels = ["k", "t", "v", "yd", "u_delayed", "z1", "z2", "z3", "mu1", "mu2", "mu3",
              "Dhat1", "Dhat2", "Dhat3", "Wnorm1", "Wnorm2", "Wnorm3", "alpha1", "alpha2"]
    internals.open(labels)
    recorder = Recorder(n, steps, context=ros_context, namespace="/rec_test",
                        record_dir=tmp_path)
    try:
        for k in range(steps):
            truth.write(array.array("d", [k, k * 0.001]
                                    + [float(k)] * (len(applied_fields(n)) - 2)))
            internals.write(array.array("d", [k, k * 0.001] + [0.5 * k] * (len(labels) - 2)))
        # A later row for a sample replaces the earlier one, as a later message does.
        truth.write(array.array("d", [1, 0.001] + [9.0] * (len(applied_fields(n)) - 2)))
        assert recorder.poll() == 2 * steps + 1
        assert recorder.complete_rows(steps)
        assert recorder.last_k == {"truth": steps - 1, "internals": steps - 1}
        assert np.all(recorder.x[1] == 9.0) and np.all(recorder.x[2] == 2.0)
        traj, gaps = recorder.trajectory(steps, 0.001)
        assert gaps == 0 and traj.data.shape[0] == steps
    finally:
        recorder.close_records()
        recorder.destroy_node()
        truth.close()
        internals.close()


def test_scheduling_settings_are_checked():
    assert parse_scheduling("fifo,affinity") == ("fifo", "affinity")
    assert parse_scheduling("none") == () and parse_scheduling("") == ()
    with pytest.raises(ValueError, match="scheduling: unknown setting 'realtime'"):
        parse_scheduling("fifo,realtime")
    assert tune_process("plant", ()) == []


def test_lockstep_runs_in_the_default_class_and_real_time_asks_for_fifo():
    # Lock-step keeps both cores busy: under SCHED_FIFO it would starve the machine.
    assert "fifo" not in parse_scheduling(default_scheduling("lockstep"))
    assert parse_scheduling(default_scheduling("realtime")) == ("fifo", "affinity", "gc")
    with pytest.raises(ValueError, match="mode: expected one of lockstep, realtime"):
        default_scheduling("fast")


def test_affinity_is_not_set_when_fifo_is_refused():
    # In a child (a refused or granted class must not touch this test process).
    code = ("import os, sys\n"
            "from dosc_ros.ros import scheduling\n"
            "def refuse(*a):\n"
            "    raise PermissionError(1, 'Operation not permitted')\n"
            "os.sched_setscheduler = refuse\n"
            "before = os.sched_getaffinity(0)\n"
            "lines = scheduling.tune_process('controller', ('fifo', 'affinity'))\n"
            "print('|'.join(lines))\n"
            "sys.exit(0 if os.sched_getaffinity(0) == before else 1)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, env={**os.environ})
    assert done.returncode == 0, done.stderr
    assert "SCHED_FIFO not permitted (Operation not permitted); default class kept" \
        in done.stdout
    assert "affinity: not set (only with SCHED_FIFO)" in done.stdout


def test_run_refuses_an_unknown_scheduling_setting_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, "-m", "dosc_ros.cli", "run", "--example", "1",
                           "--duration", "0.01", "--scheduling", "fast",
                           "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--scheduling: unknown setting 'fast'" in lines[0], done.stderr
