"""The recorder: subscribes to the suite's topics and assembles ``trajectory.csv`` rows.

Rows are stored by sample index in chunked records
(:class:`dosc_ros.core.chunked_rows.ChunkedRows`: memory follows the samples
received, not the run's length; a callback does one row copy), so a late or
repeated message lands in its own row and nothing is double counted. Row k of the trajectory joins
``plant/applied`` k (x_k and the torque u the plant applied over sample k) and
``controller/internals`` k (v, y_d, z, mu, D_hat, ||W||). The disturbance
truth of sample k (what D_hat should follow) is computed here, once both rows
of k are in, with the plant's declared model (``truth_of``, the same
``observer_truth(t_k, x_k, v_k, u_k, deadzone)`` as ``simulate``): no loop
message carries a field that exists only for the record.
The recorder stays off the loop's links (state, command, torque): every
reader on them is work on the critical path; a silent node is told from the
plant's own watchdog status and the newest sample each recorded topic reached.

Every message is checked before it touches a row (never a crash, never a
wrong row): another run's (``foreign``: the run id in its layout or status),
the wrong length, a non-finite value, an index that is not a sample of the run
(``index``), ``t != k dt`` (``time``), a second copy of a row in lock-step
(``duplicate``: the first is kept), a status that breaks
:data:`~dosc_ros.ros.messages.STATUS_SCHEMA` (``status``). Each is counted in
``counters`` and logged, throttled.

With ``record_dir`` (what ``dosc-ros run`` and :func:`~dosc_ros.nodes.inprocess.run_in_process`
use) the two records come instead from the files the plant and the controller stream
there (:mod:`dosc_ros.ros.records`), read by :meth:`Recorder.poll`: no DDS message per
sample reaches this process. Without it the recorder subscribes to the two topics.

An external plant (``external``, ``plant_interface: joint_state``) keeps no record of ours
and knows no disturbance truth: x comes from the state the controller took (its
``controller_state`` record), u from the torques the actuator sent to the plant (its
``torque`` record), and the truth columns are NaN (absent), never zeros.
"""

from __future__ import annotations

import array
import time

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Empty, Float64MultiArray, String

from ..core.chunked_rows import ChunkedRows
from ..core.recording import BlockTrajectory
from ..core.simulator import sample_time
from .base import MAX_NAMED_PUBLISHERS, count_and_log, name_foreign_publishers
from .messages import (TOPICS, ForeignMessage, MessageError, applied_fields, from_run,
                       internals_fields, labels, message_run, parse_status, run_tag)
from .qos import record_qos, start_qos, status_qos
from .records import (APPLIED_RECORD, INTERNALS_RECORD, SEEN_STATE_RECORD, STATE_RECORD,
                      TORQUE_RECORD, RecordReader)
from .run_filter import ForeignWatch

ROLES = ("plant", "actuator", "controller")
#: What the recorder refuses, by reason.
RECORDER_REASONS = ("foreign", "length", "non_finite", "index", "time", "duplicate", "status")


class _Row:
    """A record row in the shape of the message it mirrors (``data``; its labels apart)."""

    __slots__ = ("data",)

    def __init__(self, data):
        self.data = data


class Recorder(Node):
    """Records a run of ``steps`` samples of an order-``n`` suite.

    Parameters
    ----------
    n, steps : int
    mode : str
        ``lockstep`` or ``realtime`` (the recorded topics are the same; real time takes a
        second copy of a row: the plant's truth corrections).
    dt : float, optional
        The sample period; when given, a message's ``t`` must be ``k dt``.
    run_id : str
        The run's id: messages of any other run are refused (``foreign``); empty: any.
    context, namespace, node_name :
        As for ``rclpy.node.Node``.
    record_dir : str or Path, optional
        Read the nodes' records from the files they stream there (:meth:`poll`) instead
        of subscribing to ``plant/disturbance_truth`` and ``controller/internals``.
    spill : str or Path, optional
        Keep the record's tables on disk in this folder, a few chunks of each in memory
        (:class:`~dosc_ros.core.chunked_rows.ChunkedRows`): the recorder's memory then stays
        flat however long the run (``dosc-ros run``).
    external : bool
        An external plant (``plant_interface: joint_state``; needs ``record_dir``): the
        controller's and the actuator's records instead of the plant's, no truth.
    truth_of : callable, optional
        ``truth_of(t, x, v, u) -> [D_true_1..n]`` (:func:`plant_truth`); without it (or
        without ``dt``) the truth columns stay NaN (absent).
    """

    def __init__(self, n: int, steps: int, mode: str = "lockstep", *, dt: float | None = None,
                 run_id: str = "", context=None, namespace: str = "/dosc",
                 node_name: str = "recorder", record_dir=None, spill=None,
                 external: bool = False, truth_of=None):
        super().__init__(node_name, namespace=namespace, context=context)
        self.n, self.steps, self.mode, self.dt = n, steps, mode, dt
        self.run_id, self.run_tag = run_id, run_tag(run_id)
        self.counters = {reason: 0 for reason in RECORDER_REASONS}
        self.foreign_runs = set()    # run ids of other suites heard on this namespace
        self.foreign_publishers = []  # "topic: node (gid ...)" not of this run
        self.own_publishers = {}      # recorded topic -> GIDs of this run's publishers
        self._seen_foreign = {}       # recorded topic -> GIDs of the others named
        self._last_log = {}
        # Chunked records: memory follows the samples received, not the run's length (with
        # ``spill``, a constant: the chunks go to disk).
        self.spill = spill
        self.x = ChunkedRows(n, spill=spill)
        self.applied = ChunkedRows(1, spill=spill)   # u_k, the torque over sample k
        self.truth = ChunkedRows(n, spill=spill)     # Dtrue1..n (NaN: absent)
        self.external = external
        self.truth_of = truth_of if dt is not None and not external else None
        self._v_column = None        # the internals' column of v (from its layout)
        self.internals = None        # a ChunkedRows as wide as the first message's layout
        self.internal_labels = None
        self.last_k = {"truth": -1, "internals": -1}
        self.newest_state = -1       # the plant's newest published state (its state record)
        self.received = {"truth": 0, "internals": 0}
        self.status = {role: None for role in ROLES}
        # For the bag: each node's last status as received (its text, the wall ns it came)
        # and the wall ns of the first start sent (the run's wall start).
        self.status_received = {role: None for role in ROLES}
        self.start_sent_ns = None
        self.first_gap = None        # the first row trajectory() filled (real time)
        self._applied_size = len(applied_fields(n))
        self.readers = {}
        self.subs = {}
        self._state_reader = None
        if external:
            if record_dir is None:
                raise ValueError("an external plant's run is recorded from record_dir")
            self.readers = {"torque": RecordReader(record_dir, TORQUE_RECORD),
                            "seen_state": RecordReader(record_dir, SEEN_STATE_RECORD),
                            "internals": RecordReader(record_dir, INTERNALS_RECORD)}
        elif record_dir is not None:
            self.readers = {"applied": RecordReader(record_dir, APPLIED_RECORD),
                            "internals": RecordReader(record_dir, INTERNALS_RECORD)}
            self._state_reader = RecordReader(record_dir, STATE_RECORD)
        else:
            self.subs = {
                "applied": self.create_subscription(
                    Float64MultiArray, TOPICS["applied"], self.on_applied, record_qos()),
                "internals": self.create_subscription(
                    Float64MultiArray, TOPICS["internals"], self.on_internals, record_qos()),
            }
        for role in ROLES:
            self.subs[f"{role}_status"] = self.create_subscription(
                String, TOPICS[f"{role}_status"],
                lambda msg, role=role: self.on_status(role, msg), status_qos())
        self.foreign_watch = None    # start_foreign_watch()
        # A run's plant takes only a start naming its run (plant/start_run); a plant
        # without a run id the plain Empty.
        self.start_pub = (self.create_publisher(String, TOPICS["start_run"], start_qos())
                          if run_id else
                          self.create_publisher(Empty, TOPICS["start"], start_qos()))

    def start_foreign_watch(self) -> None:
        """Count another run's loop messages, which DDS keeps out of the nodes' queues
        (:class:`~dosc_ros.ros.run_filter.ForeignWatch`). Made as the loop starts, not
        before: a reader of the loop topics would count as a matched peer of the nodes'
        writers while their own readers may not be matched yet."""
        if self.foreign_watch is None and self.run_id and not self.external:
            self.foreign_watch = ForeignWatch(self, self.run_id)

    def stop_foreign_watch(self) -> None:
        """Destroy the watch's readers once the loop is over (its counts stay): the nodes'
        writers then count only their peers again (a node's ``unmatched`` links)."""
        if self.foreign_watch is not None:
            self.foreign_watch.close(self)

    def send_start(self) -> None:
        """Start this run's plant (it ignores a start once it runs)."""
        if self.start_sent_ns is None:
            self.start_sent_ns = time.time_ns()
        self.start_pub.publish(String(data=self.run_id) if self.run_id else Empty())

    # -- callbacks (kept small: checks, then one copy into a row of a chunk) -------------
    def reject(self, reason: str, error, period: float = 2.0) -> None:
        """Count a refused message under ``reason``; log it at most once per ``period``."""
        count_and_log(self, self.counters, self._last_log, reason, error, period)

    def _foreign(self, msg, topic: str) -> bool:
        """Whether ``msg`` is another run's (then counted and its run noted); a row of the
        run's own record files (:meth:`poll`) is this run's."""
        if isinstance(msg, _Row) or from_run(msg, self.run_tag):
            return False
        other = message_run(msg)
        self._note_run(other)
        self.reject("foreign", f"{topic}: a message of run {other and other[:40]!r}, this "
                               f"run is {self.run_id!r}")
        self.check_publishers(topic)   # name its publisher at its first message
        return True

    def _note_run(self, other) -> None:
        if other and len(self.foreign_runs) < MAX_NAMED_PUBLISHERS:
            self.foreign_runs.add(other[:40])

    def _row(self, msg, size: int, topic: str, table):
        """``(k, values)`` of a message fit for row k of ``table``, else None (counted)."""
        if self._foreign(msg, topic):
            return None
        data = msg.data
        row = np.frombuffer(data, dtype=np.float64) if isinstance(data, array.array) \
            else np.asarray(data, dtype=np.float64)
        if row.shape != (size,):
            self.reject("length", f"{topic}: expected {size} values, got {row.size}")
            return None
        if not np.isfinite(row).all():
            self.reject("non_finite", f"{topic}: a non-finite value in {row.tolist()[:4]}...")
            return None
        value = row[0]
        if value != np.floor(value) or not 0 <= value < self.steps:
            self.reject("index", f"{topic}: k = {value!r} is not a sample of this run "
                                 f"(0..{self.steps - 1})")
            return None
        k = int(value)
        if self.dt is not None and row[1] != sample_time(k, self.dt):
            self.reject("time", f"{topic}: k = {k} carries t = {row[1]!r}, expected "
                                f"{sample_time(k, self.dt)!r}")
            return None
        # A second DDS message for a row in lock-step is refused (the first is kept); in
        # the run's own record files a later row replaces an earlier one, as in real time.
        if self.mode != "realtime" and not isinstance(msg, _Row) and not np.isnan(table.row(k)[0]):
            self.reject("duplicate", f"{topic}: sample {k} recorded already")
            return None
        return k, row

    def _received(self, key: str, k: int) -> None:
        self.received[key] += 1
        if k > self.last_k[key]:
            self.last_k[key] = k

    def on_applied(self, msg) -> None:
        """The plant's record of sample k: x_k and the torque u_k it applied."""
        got = self._row(msg, self._applied_size, TOPICS["applied"], self.x)
        if got is not None:
            k, row = got
            n = self.n
            self.x.put(k, row[2:2 + n])
            self.applied.put(k, row[2 + n:])
            self._received("truth", k)
            self._truth_of_sample(k)

    def _truth_of_sample(self, k: int) -> None:
        """Sample k's disturbance truth, once its plant record and its internals are in:
        ``truth_of(t_k, x_k, v_k, u_k)`` on plain floats, as ``simulate`` computes it."""
        if self.truth_of is None or self.internals is None or self._v_column is None:
            return
        v, u = self.internals.row(k)[self._v_column], self.applied.row(k)[0]
        if np.isnan(v) or np.isnan(u):
            return
        self.truth.put(k, self.truth_of(sample_time(k, self.dt), self.x.row(k).tolist(),
                                        float(v), float(u)))

    def on_torque_row(self, msg) -> None:
        """An external plant: the torque (k, t, u) the actuator sent it; no truth."""
        got = self._row(msg, 3, TORQUE_RECORD, self.applied)
        if got is not None:
            k, row = got
            self.applied.put(k, row[2:])
            self._received("truth", k)

    def on_seen_state_row(self, msg) -> None:
        """An external plant: the state (k, t, x) the controller took."""
        got = self._row(msg, 2 + self.n, SEEN_STATE_RECORD, self.x)
        if got is not None:
            k, row = got
            self.x.put(k, row[2:])
            self.newest_state = max(self.newest_state, k)

    def on_internals(self, msg) -> None:
        if self.internals is None:
            if self._foreign(msg, TOPICS["internals"]):
                return
            # The record file's header (poll), else the message's layout.
            names = self.internal_labels or labels(msg) or internals_fields(self.n)
            needed = internals_fields(self.n)
            if names[:2] != ["k", "t"] or len(names) != len(msg.data) \
                    or len(set(names)) != len(names) or not set(needed) <= set(names):
                self.reject("length", f"{TOPICS['internals']}: layout {names[:6]}... of "
                                      f"{len(msg.data)} values lacks the fields of an "
                                      f"order-{self.n} controller ({', '.join(needed[:4])}, "
                                      "...)")
                return
            self.internal_labels = names
            self._v_column = names.index("v")
            self.internals = ChunkedRows(len(names), spill=self.spill)
        got = self._row(msg, self.internals.width, TOPICS["internals"], self.internals)
        if got is not None:
            k, row = got
            self.internals.put(k, row)
            self._received("internals", k)
            self._truth_of_sample(k)

    def poll(self) -> int:
        """Take the rows the nodes appended to their record files since the last call.

        Returns how many truth and internals rows came (0 without ``record_dir``). Each
        row is taken as the message it mirrors would be, so a later row for a sample
        replaces an earlier one (a real-time truth correction) exactly as a later message
        does. The plant's state record only moves ``newest_state``.
        """
        if self._state_reader is not None:
            states = self._state_reader.poll()
            if states is not None and len(states):
                self.newest_state = max(self.newest_state, int(states[:, 0].max()))
        taken = 0
        handlers = {"applied": self.on_applied, "internals": self.on_internals,
                    "torque": self.on_torque_row, "seen_state": self.on_seen_state_row}
        for key, reader in self.readers.items():
            rows = reader.poll()
            if rows is None:
                continue
            if key == "internals" and self.internal_labels is None:
                self.internal_labels = list(reader.labels)
            for row in rows:
                handlers[key](_Row(row))
            if key != "seen_state":
                taken += len(rows)
        return taken

    def close_records(self) -> None:
        """Close the nodes' record files (the tables stay: the trajectory reads them)."""
        for reader in [*self.readers.values(), self._state_reader]:
            if reader is not None:
                reader.close()

    def close_tables(self) -> None:
        """Free the tables (their spill files with them): the trajectory is read no more."""
        for table in (self.x, self.applied, self.truth, self.internals):
            if table is not None:
                table.close()

    def on_status(self, role: str, msg) -> None:
        try:
            self.status[role] = parse_status(msg.data, role, self.run_id)
            self.status_received[role] = (msg.data, time.time_ns())
        except ForeignMessage as exc:
            self._note_run(exc.run_id)
            self.reject("foreign", exc)
            self.check_publishers(TOPICS[f"{role}_status"])
        except MessageError as exc:
            self.reject("status", exc)

    # -- publishers ----------------------------------------------------------------
    def _recorded_topics(self):
        """``(topic, node that should publish it)`` of every topic the recorder reads."""
        pairs = [(TOPICS["applied"], "plant"), (TOPICS["internals"], "controller")]
        pairs = pairs if "applied" in self.subs else []   # (else read from the record files)
        return pairs + [(TOPICS[f"{role}_status"], role) for role in ROLES]

    def note_own_publishers(self) -> None:
        """Take the publishers now on the recorded topics, of the node that should publish
        each in this namespace, as this run's (called when the loop starts)."""
        ns = self.get_namespace()
        self.own_publishers = {
            topic: {bytes(info.endpoint_gid) for info in self.get_publishers_info_by_topic(topic)
                    if (info.node_name, info.node_namespace) == (role, ns)}
            for topic, role in self._recorded_topics()}

    def check_publishers(self, topic: str | None = None) -> None:
        """Name (log once, ``foreign_publishers``) any other publisher on a recorded topic
        (or on ``topic``)."""
        name_foreign_publishers(self, self.own_publishers, self._seen_foreign,
                                self.foreign_publishers, "recorded", topic)

    # -- the record --------------------------------------------------------------
    def complete_rows(self, rows: int) -> bool:
        """Whether rows ``0..rows-1`` have their state, torque and internals (a row is put
        whole and finite, or not at all)."""
        if rows <= 0:
            return True
        if self.internals is None:
            return False
        return all(table.present(rows) == rows for table in (self.x, self.applied,
                                                              self.internals))

    def filled_rows(self, rows: int) -> int:
        """How many of the plant's and internals rows ``0..rows-1`` have arrived (both
        summed)."""
        internals = 0 if self.internals is None else self.internals.present(rows)
        return self.applied.present(rows) + internals

    def _tables(self, rows: int):
        """``(start, x, applied, internals, truth)`` blocks of rows ``0..rows-1``, one chunk
        each (a row is complete with the first three; the truth may be absent)."""
        for (start, x), (_, applied), (_, internals), (_, truth) in zip(
                self.x.blocks(rows), self.applied.blocks(rows), self.internals.blocks(rows),
                self.truth.blocks(rows)):
            yield start, x, applied, internals, truth

    def _joined(self, start: int, x, applied, internals, truth, dt: float) -> np.ndarray:
        """Trajectory rows ``start..`` of one block of the three tables, in
        :func:`~dosc_ros.core.recording.trajectory_columns` order."""
        n = self.n
        col = {name: i for i, name in enumerate(self.internal_labels)}

        def part(stem):
            return internals[:, [col[f"{stem}{i}"] for i in range(1, n + 1)]]

        yd = internals[:, col["yd"]]
        t = np.arange(start, start + len(x)) * dt
        return np.column_stack([t, x, yd, x[:, 0] - yd, internals[:, col["v"]], applied[:, 0],
                                part("mu"), part("z"), part("Dhat"), truth, part("Wnorm")])

    def trajectory(self, rows: int, dt: float, fill_gaps: bool = False) -> tuple:
        """The first ``rows`` rows as a trajectory, and the count of filled gaps.

        The trajectory (:class:`~dosc_ros.core.recording.BlockTrajectory`) joins the
        tables block by block each time it is read: no copy of the run is held.
        With ``fill_gaps`` (real time), a sample the controller skipped takes the
        previous sample's controller signals (the command the actuator held), and
        samples before the first complete one that sample's; otherwise every row
        must be complete. ``first_gap`` is set to the first filled row (None without
        one).
        """
        n = self.n
        self.first_gap = None
        if rows == 0:
            return BlockTrajectory(n, 0, None), 0
        if self.internals is None:
            raise RuntimeError("recorder: no controller internals were received")
        if not fill_gaps:
            return BlockTrajectory(n, rows, lambda: (
                (start, self._joined(start, *tables, dt))
                for start, *tables in self._tables(rows))), 0
        # Real time: a sample some topic lost (best effort) or the controller skipped
        # takes the previous sample's values (what the loop held); counted.
        gaps = 0
        first = [None, None, None]       # each table's first row that arrived
        for start, *tables in self._tables(rows):
            present = [~np.isnan(table[:, 0]) for table in tables[:3]]   # not the truth
            missing = ~(present[0] & present[1] & present[2])
            gaps += int(missing.sum())
            if self.first_gap is None and missing.any():
                self.first_gap = start + int(np.argmax(missing))
            for i, mask in enumerate(present):
                if first[i] is None and mask.any():
                    first[i] = start + int(np.argmax(mask))
        if any(f is None for f in first):
            return BlockTrajectory(n, 0, None), gaps
        lead = max(first)       # rows before it take its values (the first complete sample)
        return BlockTrajectory(n, rows, lambda: self._filled_blocks(rows, lead, dt)), gaps

    def _filled_blocks(self, rows: int, lead: int, dt: float):
        """The trajectory's blocks with gaps filled forward (:meth:`trajectory`; the truth
        of a sample the controller skipped is the previous sample's, as its v is)."""
        carry = [None, None, None, None]
        for start, *tables in self._tables(rows):
            filled = []
            for i, table in enumerate(tables):
                index = np.where(~np.isnan(table[:, 0]), np.arange(len(table)), -1)
                np.maximum.accumulate(index, out=index)
                block = table[np.maximum(index, 0)]
                if carry[i] is not None:
                    block[index < 0] = carry[i]
                else:
                    block[index < 0] = np.nan
                carry[i] = block[-1].copy()
                filled.append(block)
            stop = start + len(filled[0])
            if stop <= lead:
                continue
            if start <= lead:
                at = lead - start
                first_row = [table[at] for table in filled]
                for head in range(0, lead, self.x.chunk_rows):   # rows before ``lead``
                    size = min(self.x.chunk_rows, lead - head)
                    yield head, self._joined(head, *(np.tile(row, (size, 1))
                                                     for row in first_row), dt)
                filled = [table[at:] for table in filled]
                start = lead
            yield start, self._joined(start, *filled, dt)


def plant_truth(params: dict):
    """``truth_of(t, x, v, u)`` of the suite's own plant of ``params``: its declared
    ``observer_truth`` with the run's dead-zone (what :class:`Recorder` computes)."""
    from ..core.builders import make_deadzone_from_params, make_plant_from_params

    plant, deadzone = make_plant_from_params(params), make_deadzone_from_params(params)

    def truth_of(t, x, v, u):
        return plant.observer_truth(t, x, v, u, deadzone)
    return truth_of
