"""A run's bag as ``ros2 bag record`` would make it: the messages that were on the wire.

``dosc-ros run`` (every node on this host) writes ``<out>/bag`` from the nodes' record
files (:mod:`dosc_ros.ros.records`): each holds exactly the rows its node published, a
lock-step repeat included, and the wall time of each publish. So in real time a sample
whose torque never went out has no ``actuator/torque``, a sample the controller skipped
no ``controller/command`` or ``controller/internals``, and the counts per topic differ;
each array message is the bytes its node published (its labels with ``|run=<id>``, the
live ``controller/internals`` with every field the node sends).

Log times, ns since the epoch, stated in the bag's ``metadata.yaml`` (rosbag2's
``custom_data``, keys ``dosc_ros.*``):

- real time: the publishing node's wall clock at each publish (the nodes share this
  host's clock); a status at the wall time the recorder received it;
- lock-step: the run's wall start (the wall time the start was sent) plus the simulated
  time t of the message's sample, so the bag's time line is the simulated one, placed on
  the calendar; the statuses at the wall start plus the run's duration.

``plant/disturbance_truth`` is in the bag, but no node publishes it: the recorder derives
it (one row per sample whose plant record and internals both came), stamped like the
plant's record of that sample; the metadata says so. ``/clock`` and
``controller/estimates`` are published only to a reader: a run without one has neither,
and its bag neither.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from .bag import (ARRAY, BAG_DIR, DERIVED_TRUTH, array_cdr_head, bag_qos,
                  stamp_metadata, topic_qos)
from .messages import TOPICS, run_tag, truth_fields
from .records import (APPLIED_RECORD, COMMAND_RECORD, ESTIMATES_RECORD, INTERNALS_RECORD,
                      SENT_TORQUE_RECORD, STATE_RECORD, open_record, record_paths)

#: Topic key -> the record file that holds what went out on it, in the bag's order.
WIRE_RECORDS = {"state": STATE_RECORD, "applied": APPLIED_RECORD,
                "disturbance_truth": "disturbance_truth", "command": COMMAND_RECORD,
                "estimates": ESTIMATES_RECORD, "internals": INTERNALS_RECORD,
                "torque": SENT_TORQUE_RECORD}
#: Messages written per pass of the time-ordered merge (bounds the writer's memory).
MERGE_WINDOW = 50_000


def _write_truth(record_dir, trajectory, applied, internals, n: int) -> None:
    """The derived truth as a record file (rows ``k,t,x,Dtrue,u,v``, each stamped like the
    plant's record of its sample): one row per sample with its applied row and internals."""
    steps = len(trajectory)
    stamp_of = np.full(steps, -1, dtype=np.int64)
    k_applied = applied[1][:, 0].astype(np.int64)
    inside = (k_applied >= 0) & (k_applied < steps)
    stamp_of[k_applied[inside]] = applied[2][inside]
    published = np.zeros(steps, dtype=bool)
    k_internals = internals[1][:, 0].astype(np.int64)
    published[k_internals[(k_internals >= 0) & (k_internals < steps)]] = True
    fields = truth_fields(n)
    labels_path, data_path = record_paths(record_dir, "disturbance_truth")
    labels_path.write_text(json.dumps({"labels": fields}), encoding="utf-8")
    col = {name: i for i, name in enumerate(trajectory.columns)}
    with open(data_path, "wb") as out:
        for first, block in trajectory.blocks():
            def part(stem, block=block):
                return block[:, [col[f"{stem}{i}"] for i in range(1, n + 1)]]
            k = np.arange(first, first + len(block))
            dtrue = part("Dtrue")
            keep = published[k] & (stamp_of[k] >= 0) & np.isfinite(dtrue).all(axis=1)
            rows = np.column_stack([k, block[:, col["t"]], part("x"), dtrue, block[:, col["u"]],
                                    block[:, col["v"]], stamp_of[k].view(np.float64)])[keep]
            out.write(np.ascontiguousarray(rows, dtype=np.float64).tobytes())


def _merged(streams):
    """``(stream index, stamp, message bytes)`` of every stream's messages in stamp order
    (ties in stream order), a window of about :data:`MERGE_WINDOW` messages at a time."""
    ordered = []
    for rows, stamps in streams:
        stamps = np.asarray(stamps)
        order = None if len(stamps) < 2 or (np.diff(stamps) >= 0).all() \
            else np.argsort(stamps, kind="stable")
        ordered.append((rows, stamps if order is None else stamps[order], order))
    sizes = np.array([8 * rows.shape[1] for rows, _, _ in ordered])
    sizes_list = sizes.tolist()
    total = sum(len(s) for _, s, _ in ordered)
    if total == 0:
        return
    low = min(int(s[0]) for _, s, _ in ordered if len(s))
    high = max(int(s[-1]) for _, s, _ in ordered if len(s)) + 1
    edges = np.linspace(low, high, max(2, total // MERGE_WINDOW + 2)).astype(np.int64)
    edges[-1] = high
    starts = [0] * len(ordered)
    for hi in edges[1:]:
        stamps_in, streams_in, raws, offsets = [], [], [], []
        for i, (rows, stamps, order) in enumerate(ordered):
            stop = int(np.searchsorted(stamps, hi, side="left"))
            index = np.arange(starts[i], stop) if order is None else order[starts[i]:stop]
            if len(index):
                raws.append(np.ascontiguousarray(rows[index], dtype=np.float64).tobytes())
                stamps_in.append(stamps[starts[i]:stop])
                streams_in.append(np.full(len(index), i))
                offsets.append(np.arange(len(index)))
            else:
                raws.append(b"")
            starts[i] = stop
        if not stamps_in:
            continue
        which = np.concatenate(streams_in)
        stamp = np.concatenate(stamps_in)
        place = np.concatenate(offsets)
        order = np.argsort(stamp, kind="stable")
        at = (place * sizes[which])[order].tolist()
        for i, stamp_j, start in zip(which[order].tolist(), stamp[order].tolist(), at):
            yield i, stamp_j, raws[i][start:start + sizes_list[i]]


def write_wire_bag(out_dir, record_dir, trajectory, params: dict, *, wall_start_ns: int,
                   statuses: dict | None = None, namespace: str = "/dosc",
                   run_id: str = "") -> Path:
    """Write ``<out_dir>/bag`` (rosbag2, MCAP) from the records in ``record_dir``.

    Parameters
    ----------
    out_dir : path
        The run's output folder; an older ``bag`` there is replaced.
    record_dir : path
        The nodes' record files (``record_dir`` of the run's nodes).
    trajectory : dosc_ros.core.recording.TrajectoryRows
        The run's trajectory: the derived truth comes from it.
    params : dict
        The run's validated parameters (``dt``, ``duration``, ``mode``, ``n``).
    wall_start_ns : int
        The run's wall start (ns since the epoch): lock-step stamps are it plus t.
    statuses : dict, optional
        Role -> ``(text, received wall ns)`` of each node's last status, or None.
    run_id : str
        The run's id (its start message; the labels carry it as the nodes sent them).
    """
    out_dir = Path(out_dir)
    final = out_dir / BAG_DIR
    staging = out_dir / f".{BAG_DIR}.writing"   # the bag appears whole, or not at all
    for path in (staging, final):
        if path.is_symlink():
            path.unlink()
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    tmp = staging / BAG_DIR
    store = get_typestore(Stores.ROS2_KILTED)
    types = store.types
    qos = topic_qos(params["mode"])
    ns = "/" + namespace.strip("/")
    lockstep = params["mode"] != "realtime"
    n = trajectory.n
    records = {key: open_record(record_dir, name) for key, name in WIRE_RECORDS.items()
               if key != "disturbance_truth"}
    if records.get("applied") and records.get("internals") and len(trajectory):
        _write_truth(record_dir, trajectory, records["applied"], records["internals"], n)
        records["disturbance_truth"] = open_record(record_dir, "disturbance_truth")
    # A record of no rows (estimates nobody read): no topic, as ros2 bag record.
    records = {key: records[key] for key in WIRE_RECORDS
               if records.get(key) and len(records[key][1])}
    tag = run_tag(run_id)
    with Writer(tmp, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP) as bag:
        def connect(topic, msgtype, profile):
            return bag.add_connection(topic, msgtype, typestore=store,
                                      offered_qos_profiles=[bag_qos(profile)])

        for key, value in stamp_metadata(params["mode"], wall_start_ns,
                                         "wire: the messages each node published, read from "
                                         "its record").items():
            bag.set_custom_data(key, value)
        bag.set_custom_data("dosc_ros.run_id", run_id)
        if "disturbance_truth" in records:
            bag.set_custom_data("dosc_ros.derived", DERIVED_TRUTH.format(ns=ns))
        string = "std_msgs/msg/String"
        start = connect(f"{ns}/{TOPICS['start_run' if run_id else 'start']}",
                        string if run_id else "std_msgs/msg/Empty", qos["start"])
        start_msg = types[string](data=run_id) if run_id else types["std_msgs/msg/Empty"]()
        bag.write(start, wall_start_ns,
                  store.serialize_cdr(start_msg, string if run_id else "std_msgs/msg/Empty"))
        layout_type = types["std_msgs/msg/MultiArrayLayout"]
        dim_type = types["std_msgs/msg/MultiArrayDimension"]
        streams, heads = [], []
        for key, (labels, rows, stamps) in records.items():
            layout = layout_type(dim=[dim_type(label=",".join(labels) + tag, size=len(labels),
                                               stride=len(labels))], data_offset=0)
            heads.append((connect(f"{ns}/{TOPICS[key]}", ARRAY, qos[key]),
                          array_cdr_head(store, layout, len(labels))))
            if lockstep:
                stamps = wall_start_ns + np.round(np.asarray(rows[:, 1]) * 1e9).astype(np.int64)
            streams.append((rows, stamps))
        write = bag.write
        for i, stamp, raw in _merged(streams):
            connection, head = heads[i]
            write(connection, stamp, head + raw)
        end = wall_start_ns + round(len(trajectory) * params["dt"] * 1e9)
        for role, got in (statuses or {}).items():
            if got is None:
                continue
            text, received = got
            connection = connect(f"{ns}/{TOPICS[f'{role}_status']}", string,
                                 qos[f"{role}_status"])
            bag.write(connection, end if lockstep else received,
                      store.serialize_cdr(types[string](data=text), string))
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    staging.rmdir()
    return final
