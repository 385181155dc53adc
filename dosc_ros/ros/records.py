"""Each node's record of a run, streamed to a file of its own: the hand-over to ``run``.

A lock-step sample used to cost two more DDS messages (the plant's applied record and
the controller's internals) to a fourth process, the recorder, on the same two cores as
the loop. Instead, with the node parameter ``record_dir`` set (``dosc-ros run`` sets it),
the plant and the controller append each row they would publish, as raw float64, to
``<record_dir>/<name>.f64`` with one ``os.write`` (a few microseconds, no wake-up of
another process); the row's field names go first to ``<name>.json``, written atomically
(a temporary file renamed), so a reader never sees half a header. The entry script's
recorder reads the new complete rows every 50 ms (:class:`RecordReader`), so a node
that is killed keeps every row it wrote: the operating system holds what a process
wrote after the process is gone. A torn last row (a kill in the middle of a write) is
never read: only whole rows count.

The topics themselves (``plant/applied``, ``controller/internals``) are still
published every sample, as serialized bytes, for any other reader (``ros2 topic echo``,
a bag, a test probe; TRANSIENT_LOCAL, so a late one gets the history).

Each record holds exactly the rows its node published on the topic it mirrors (a
lock-step repeat included), and beside each row the wall time of that publish: a row is
its float64 values then one int64, ``time.time_ns()`` taken at the write next to the
publish call (both in one ``os.write``). The run's bag is written from these files
(:mod:`dosc_ros.ros.wire_bag`): what was on the wire, when it went out. ``command``
(the controller's commands), ``estimates`` (only when published: they have a reader)
and ``torque_sent`` (every torque the actuator published) exist for the bag alone; their
rows are written :data:`BAG_BATCH` at a time (and the rest when the node closes them), so
a node killed outright (SIGKILL) leaves up to that many of its last rows out of the bag.
"""

from __future__ import annotations

import json
import os
import struct
import time
from pathlib import Path

import numpy as np

from ..core.parameters import ConfigError

#: Record names: the topic each one mirrors.
APPLIED_RECORD = "applied"
INTERNALS_RECORD = "internals"
#: The plant's states as it publishes them: run reads only the newest sample from it (the
#: state k + 1 goes out before the applied row of sample k is written).
STATE_RECORD = "state"
#: An external plant (``plant_interface: joint_state``) keeps no record of ours: the
#: controller records the state it took (k, t, x) and the actuator each torque it sent to
#: the plant (k, t, u); the run's trajectory joins them with the internals.
SEEN_STATE_RECORD = "controller_state"
TORQUE_RECORD = "torque"
#: Kept for the bag only: every message published on controller/command,
#: controller/estimates and actuator/torque, as sent.
COMMAND_RECORD = "command"
ESTIMATES_RECORD = "estimates"
SENT_TORQUE_RECORD = "torque_sent"
#: Rows the bag-only records hold before a write.
BAG_BATCH = 64
#: The wall time (ns since the epoch) after each row's values.
STAMP = struct.Struct("=q")


def record_paths(directory, name: str) -> tuple[Path, Path]:
    """``(<name>.json, <name>.f64)`` in ``directory``."""
    directory = Path(directory)
    return directory / f"{name}.json", directory / f"{name}.f64"


class RecordWriter:
    """Appends fixed-width float64 rows to ``<directory>/<name>.f64``.

    Parameters
    ----------
    directory : str or Path
        Must exist (``dosc-ros run`` creates it).
    name : str
        ``applied``, ``internals``, ``state``, ``controller_state``, ``torque``,
        ``command``, ``estimates`` or ``torque_sent``.
    """

    def __init__(self, directory, name: str, batch: int = 1):
        self.labels_path, self.data_path = record_paths(directory, name)
        self.labels = None
        self.width = None
        self.refused = 0      # rows of another width than the header's (never written)
        self._fd = None
        # Rows held before one os.write (the bag-only records: a write a sample less on
        # the loop's cores); close() writes the rest. 1: each row at once (a killed node
        # keeps every row it wrote), as the records the trajectory is made from need.
        self.batch = max(1, int(batch))
        self._held = []

    def open(self, labels: list[str]) -> None:
        """Write the header atomically and open (truncate) the data file.

        Raises
        ------
        ConfigError
            ``record_dir`` when the directory cannot be written (named, with the reason).
        """
        tmp = self.labels_path.with_suffix(".json.tmp")
        try:
            tmp.write_text(json.dumps({"labels": list(labels)}), encoding="utf-8")
            os.replace(tmp, self.labels_path)
            self._fd = os.open(self.data_path,
                               os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        except OSError as exc:
            raise ConfigError("record_dir", f"cannot write the record in "
                                            f"{str(self.labels_path.parent)!r}: "
                                            f"{exc.strerror or exc}") from exc
        self.labels = list(labels)
        self.width = len(labels)

    def write(self, row) -> bool:
        """Append one row (an ``array('d')`` or any buffer of float64) of the header's width.

        Returns whether it was written (a row of another width is refused and counted:
        it would break the file's framing). The wall time of the write follows the row.
        """
        if self._fd is None or len(row) != self.width:
            self.refused += 1
            return False
        if self.batch == 1:
            os.write(self._fd, bytes(row) + STAMP.pack(time.time_ns()))
            return True
        held = self._held
        held.append(bytes(row) + STAMP.pack(time.time_ns()))
        if len(held) >= self.batch:
            self.flush()
        return True

    def flush(self) -> None:
        """Write the rows held (``batch``)."""
        if self._held and self._fd is not None:
            os.write(self._fd, b"".join(self._held))
        self._held = []

    def close(self) -> None:
        if self._fd is not None:
            self.flush()
            os.close(self._fd)
            self._fd = None


class RecordReader:
    """Reads the complete rows appended to a :class:`RecordWriter`'s file since the last call."""

    def __init__(self, directory, name: str):
        self.labels_path, self.data_path = record_paths(directory, name)
        self.labels = None
        self.stamps = np.zeros(0, dtype=np.int64)   # the wall times of the last poll's rows
        self._stream = None
        self._rest = b""

    def poll(self) -> np.ndarray | None:
        """The new complete rows (rows x width, without their wall times: those are in
        ``stamps``), or None while the header is not written."""
        if self.labels is None:
            try:
                self.labels = json.loads(self.labels_path.read_text(encoding="utf-8"))["labels"]
            except FileNotFoundError:
                return None
        if self._stream is None:
            try:
                self._stream = open(self.data_path, "rb")
            except FileNotFoundError:
                return None
        chunk = self._rest + self._stream.read()
        width = len(self.labels)
        row_bytes = 8 * (width + 1)
        whole = len(chunk) - len(chunk) % row_bytes
        self._rest = chunk[whole:]
        rows = np.frombuffer(chunk[:whole], dtype=np.float64).reshape(-1, width + 1)
        self.stamps = rows.view(np.int64)[:, width]
        return rows[:, :width]

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None


def open_record(directory, name: str):
    """``(labels, rows, stamps)`` of a whole record, memory-mapped (read as it is used):
    ``rows`` (rows x width float64), ``stamps`` (int64 wall ns of each row); None when
    the node kept no such record. A torn last row is left out."""
    labels_path, data_path = record_paths(directory, name)
    try:
        labels = json.loads(labels_path.read_text(encoding="utf-8"))["labels"]
        size = data_path.stat().st_size
    except FileNotFoundError:
        return None
    width = len(labels)
    count = size // (8 * (width + 1))
    if count == 0:
        empty = np.zeros((0, width + 1))
        return labels, empty[:, :width], empty.view(np.int64)[:, width]
    whole = np.memmap(data_path, dtype=np.float64, mode="r", shape=(count, width + 1))
    return labels, whole[:, :width], whole.view(np.int64)[:, width]
