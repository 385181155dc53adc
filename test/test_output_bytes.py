"""The output writers' fast paths write the bytes the plain ways would."""

import csv
import io

import numpy as np

from dosc_ros.core.recording import _csv_lines, read_csv, write_csv


def _csv_writer_bytes(block: np.ndarray) -> str:
    """What ``csv.writer`` writes for the rows: ``repr`` of each value, NaN an empty cell."""
    stream = io.StringIO(newline="")
    csv.writer(stream).writerows([repr(v) if v == v else "" for v in row]
                                 for row in block.tolist())
    return stream.getvalue()


def test_csv_lines_are_the_csv_writers_bytes():
    rng = np.random.default_rng(23)
    block = rng.standard_normal((500, 23)) * np.exp(rng.uniform(-300, 300, (500, 23)))
    block[3, 5] = np.nan                 # one empty cell
    block[7, :] = np.nan                 # a row never written
    block[9, 2], block[11, 4], block[12, 1] = np.inf, -np.inf, -0.0
    block[13, 0], block[14, 0] = 5e-324, 1e300
    block[15, :] = np.arange(23.0)       # integral values: "1.0"
    assert _csv_lines(block) == _csv_writer_bytes(block)
    assert _csv_lines(block[:1]) == _csv_writer_bytes(block[:1])
    assert _csv_lines(block[:0]) == "" == _csv_writer_bytes(block[:0])


def test_write_csv_round_trips_blocks(tmp_path):
    rows = np.array([[0.0, 1.5, np.nan], [0.001, -2.25e-17, 3.0], [0.002, np.inf, 0.1]])
    path = tmp_path / "t.csv"
    write_csv(path, ["t", "a", "b"], [(0, rows[:2]), (2, rows[2:])])
    assert path.read_bytes() == (b"t,a,b\r\n0.0,1.5,\r\n0.001,-2.25e-17,3.0\r\n"
                                 b"0.002,inf,0.1\r\n")
    header, back = read_csv(path)
    assert header == ["t", "a", "b"]
    np.testing.assert_array_equal(back, rows)


def test_the_bags_qos_entries_are_the_nodes_profiles():
    """The bag records each writer's QoS from plain policies (no rclpy import): the same
    rmw values as the rclpy profiles the nodes create from them."""
    from rosbags.rosbag2.metadata import (Qos, QosDurability, QosHistory, QosLiveliness,
                                          QosReliability, QosTime)

    from dosc_ros.ros import qos
    from dosc_ros.ros.bag import bag_qos, topic_qos

    zero = QosTime(0, 0)
    for mode in ("lockstep", "realtime"):
        for key, policies in topic_qos(mode).items():
            profile = qos.as_profile(policies)
            assert bag_qos(policies) == Qos(
                QosHistory(int(profile.history)), profile.depth,
                QosReliability(int(profile.reliability)),
                QosDurability(int(profile.durability)), zero, zero, QosLiveliness.AUTOMATIC,
                zero, False), key
        assert qos.offered(qos.loop_qos(mode)) == qos.as_profile(
            qos.offered_policies(qos.loop_policies(mode)))
    assert qos.writer_profiles("lockstep")["plant/state"] == qos.as_profile(
        topic_qos("lockstep")["state"])
