"""The recorder: subscribes to the suite's topics and assembles ``trajectory.csv`` rows.

Rows are stored by sample index in chunked records
(:class:`dosc_ros.core.recording.ChunkedRows`: memory follows the samples
received, not the run's length; a callback does one row copy), so a late or
repeated message lands in its own row and nothing is double counted. Row k of the trajectory joins
``plant/disturbance_truth`` k (x_k, D_true and the torque u the plant
applied) and ``controller/internals`` k (v, y_d, z, mu, D_hat, ||W||).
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

With ``record_dir`` (what ``dosc-ros run`` and :func:`~dosc_ros.ros.inprocess.run_in_process`
use) the two records come instead from the files the plant and the controller stream
there (:mod:`dosc_ros.ros.records`), read by :meth:`Recorder.poll`: no DDS message per
sample reaches this process. Without it the recorder subscribes to the two topics.
"""

from __future__ import annotations

import array

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Empty, Float64MultiArray, String

from ..core.recording import ChunkedRows, Trajectory
from ..core.simulator import sample_time
from .base import MAX_NAMED_PUBLISHERS, count_and_log, name_foreign_publishers
from .messages import (TOPICS, ForeignMessage, MessageError, from_run, internals_fields,
                       labels, message_run, parse_status, run_tag, truth_fields)
from .qos import record_qos, start_qos, status_qos
from .records import INTERNALS_RECORD, STATE_RECORD, TRUTH_RECORD, RecordReader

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
    """

    def __init__(self, n: int, steps: int, mode: str = "lockstep", *, dt: float | None = None,
                 run_id: str = "", context=None, namespace: str = "/dosc",
                 node_name: str = "recorder", record_dir=None):
        super().__init__(node_name, namespace=namespace, context=context)
        self.n, self.steps, self.mode, self.dt = n, steps, mode, dt
        self.run_id, self.run_tag = run_id, run_tag(run_id)
        self.counters = {reason: 0 for reason in RECORDER_REASONS}
        self.foreign_runs = set()    # run ids of other suites heard on this namespace
        self.foreign_publishers = []  # "topic: node (gid ...)" not of this run
        self.own_publishers = {}      # recorded topic -> GIDs of this run's publishers
        self._seen_foreign = {}       # recorded topic -> GIDs of the others named
        self._last_log = {}
        # Chunked records: memory follows the samples received, not the run's length.
        self.x = ChunkedRows(n)
        self.truth = ChunkedRows(n + 2)
        self.internals = None        # a ChunkedRows as wide as the first message's layout
        self.internal_labels = None
        self.last_k = {"truth": -1, "internals": -1}
        self.newest_state = -1       # the plant's newest published state (its state record)
        self.received = {"truth": 0, "internals": 0}
        self.status = {role: None for role in ROLES}
        self.first_gap = None        # the first row trajectory() filled (real time)
        self._truth_size = len(truth_fields(n))
        self.readers = {}
        self.subs = {}
        self._state_reader = None
        if record_dir is not None:
            self.readers = {"truth": RecordReader(record_dir, TRUTH_RECORD),
                            "internals": RecordReader(record_dir, INTERNALS_RECORD)}
            self._state_reader = RecordReader(record_dir, STATE_RECORD)
        else:
            self.subs = {
                "truth": self.create_subscription(
                    Float64MultiArray, TOPICS["disturbance_truth"], self.on_truth,
                    record_qos()),
                "internals": self.create_subscription(
                    Float64MultiArray, TOPICS["internals"], self.on_internals, record_qos()),
            }
        for role in ROLES:
            self.subs[f"{role}_status"] = self.create_subscription(
                String, TOPICS[f"{role}_status"],
                lambda msg, role=role: self.on_status(role, msg), status_qos())
        self.start_pub = self.create_publisher(Empty, TOPICS["start"], start_qos())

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

    def on_truth(self, msg) -> None:
        got = self._row(msg, self._truth_size, TOPICS["disturbance_truth"], self.x)
        if got is not None:
            k, row = got
            n = self.n
            self.x.put(k, row[2:2 + n])
            self.truth.put(k, row[2 + n:])
            self._received("truth", k)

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
            self.internals = ChunkedRows(len(names))
        got = self._row(msg, self.internals.width, TOPICS["internals"], self.internals)
        if got is not None:
            k, row = got
            self.internals.put(k, row)
            self._received("internals", k)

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
        handlers = {"truth": self.on_truth, "internals": self.on_internals}
        for key, reader in self.readers.items():
            rows = reader.poll()
            if rows is None:
                continue
            if key == "internals" and self.internal_labels is None:
                self.internal_labels = list(reader.labels)
            for row in rows:
                handlers[key](_Row(row))
            taken += len(rows)
        return taken

    def close_records(self) -> None:
        for reader in [*self.readers.values(), self._state_reader]:
            if reader is not None:
                reader.close()

    def on_status(self, role: str, msg) -> None:
        try:
            self.status[role] = parse_status(msg.data, role, self.run_id)
        except ForeignMessage as exc:
            self._note_run(exc.run_id)
            self.reject("foreign", exc)
            self.check_publishers(TOPICS[f"{role}_status"])
        except MessageError as exc:
            self.reject("status", exc)

    # -- publishers ----------------------------------------------------------------
    def _recorded_topics(self):
        """``(topic, node that should publish it)`` of every topic the recorder reads."""
        pairs = [(TOPICS["disturbance_truth"], "plant"), (TOPICS["internals"], "controller")]
        pairs = pairs if "truth" in self.subs else []   # (else read from the record files)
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
        """Whether rows ``0..rows-1`` have their state, truth and internals."""
        if rows <= 0:
            return True
        if self.internals is None:
            return False
        return bool(all(np.isfinite(block).all() for _, block in self.x.blocks(rows))
                    and all(np.isfinite(block).all() for _, block in self.truth.blocks(rows))
                    and not np.isnan(self.internals.column(0, rows)).any())

    def filled_rows(self, rows: int) -> int:
        """How many of the truth and internals rows ``0..rows-1`` have arrived (both summed)."""
        truth = int(np.isfinite(self.truth.column(0, rows)).sum())
        internals = 0 if self.internals is None \
            else int((~np.isnan(self.internals.column(0, rows))).sum())
        return truth + internals

    def trajectory(self, rows: int, dt: float, fill_gaps: bool = False) -> tuple:
        """The first ``rows`` rows as a :class:`Trajectory`, and the count of filled gaps.

        With ``fill_gaps`` (real time), a sample the controller skipped takes the
        previous sample's controller signals (the command the actuator held);
        otherwise every row must be complete. ``first_gap`` is set to the first
        filled row (None without one).
        """
        n = self.n
        traj = Trajectory(n)
        if rows == 0:
            return traj, 0
        if self.internals is None:
            raise RuntimeError("recorder: no controller internals were received")
        col = {name: i for i, name in enumerate(self.internal_labels)}
        internals = self.internals.to_array(rows)
        x = self.x.to_array(rows)
        truth = self.truth.to_array(rows)
        gaps = 0
        self.first_gap = None
        if fill_gaps:
            # Real time: a sample some topic lost (best effort) or the controller skipped
            # takes the previous sample's values (what the loop held); counted.
            for k in range(rows):
                missing = False
                for table in (x, truth, internals):
                    if np.isnan(table[k]).any():
                        missing = True
                        if k > 0:
                            table[k] = table[k - 1]
                gaps += missing
                if missing and self.first_gap is None:
                    self.first_gap = k
            first = [np.flatnonzero(~np.isnan(t).any(axis=1)) for t in (x, truth, internals)]
            if any(f.size == 0 for f in first):
                return traj, gaps
            start = max(int(f[0]) for f in first)
            for table in (x, truth, internals):   # leading gaps: the first complete sample
                table[:start] = table[start]
        def block(stem):
            return internals[:, [col[f"{stem}{i}"] for i in range(1, n + 1)]]
        z, mu, d_hat, w_norm = block("z"), block("mu"), block("Dhat"), block("Wnorm")
        v, yd = internals[:, col["v"]], internals[:, col["yd"]]
        for k in range(rows):
            traj.append(k * dt, x[k], yd[k], v[k], truth[k, n], mu[k], z[k], d_hat[k],
                        truth[k, :n], w_norm[k])
        return traj, gaps
