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
