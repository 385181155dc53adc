"""A run as a ROS 2 bag rebuilt from its record: rosbag2 with MCAP storage.

``dosc-ros simulate`` (no wire: nothing is published), ``dosc-ros record`` and a ``run``
across hosts (``--nodes``: the nodes' record files are on their hosts) write
``<out>/bag/`` (``metadata.yaml`` and ``bag.mcap``) with this; a local ``dosc-ros run``
writes what was on the wire instead (:mod:`dosc_ros.ros.wire_bag`). ``ros2 bag info`` /
``ros2 bag play``, Foxglove and PlotJuggler open both. This one holds the suite's topics
as the nodes publish them, one message per sample, stamped with the wall start given
plus the simulated time t_k (ns since the epoch; ``metadata.yaml``'s ``custom_data``
says so: :func:`~dosc_ros.ros.wire_bag.stamp_metadata`), each topic with the QoS its
writer offers (:mod:`dosc_ros.ros.qos`) and each ``Float64MultiArray`` with its field
labels in ``layout.dim[0].label`` (:mod:`dosc_ros.ros.messages`):

- ``plant/state`` (k, t, x1..xn, u: the torque applied over sample k - 1);
- ``plant/applied`` (k, t, x, u: the plant's record of sample k) and
  ``plant/disturbance_truth`` (k, t, x, Dtrue, u, v: what D_hat should follow, computed
  from the record; no node publishes it live);
- ``controller/command`` (k, t, v) and ``controller/estimates`` (k, t, Dhat);
- ``controller/internals`` with the recorded fields (k, t, v, yd, z, mu, Dhat, Wnorm:
  what ``trajectory.csv`` holds; the live topic also carries u_delayed, alpha and a
  method's extras, which the record does not keep);
- ``actuator/torque`` (k, t, u), each sample's torque;
- ``/clock`` (t_{k+1} after sample k), the start at t = 0 (``plant/start``, an Empty, for
  ``simulate``; ``plant/start_run`` with the run id for ``run``, as its supervisor sent it)
  and, for ``run``, each node's last ``<role>/status``.

Written from the same record as ``trajectory.csv``, a lock-step run's bag holds the same
numbers as ``simulate``'s. The writer is ``rosbags``; the tests read the bag back with
the ``mcap`` library's ROS 2 decoder (an independent implementation).
"""

from __future__ import annotations

import json
import shutil
import struct
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import (Qos, QosDurability, QosHistory, QosLiveliness,
                                      QosReliability, QosTime)
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_typestore

from ..core.components import make_deadzone_from_params

from .mcap_frames import payloads, write_frames
from .messages import (COMMAND_FIELDS, TOPICS, TORQUE_FIELDS, applied_fields, estimate_fields,
                       state_fields, truth_fields)
from .qos import (Policies, command_policies, loop_policies, offered_policies,
                  record_policies, start_policies, status_policies)

BAG_DIR = "bag"
ARRAY = "std_msgs/msg/Float64MultiArray"

_BASE, _NAME, _SEQUENCE = Nodetype.BASE, Nodetype.NAME, Nodetype.SEQUENCE
#: The message types this bag holds, as rosbags' ROS 2 Kilted store defines them (its field
#: definitions, copied): a typestore of these alone is made in a few milliseconds, where
#: ``get_typestore(Stores.ROS2_KILTED)`` imports every older distribution's store too
#: (about 70 ms). ``test_bag.py`` checks them against the Kilted store.
BAG_TYPES = {
    "builtin_interfaces/msg/Time": ([], [("sec", (_BASE, ("int32", 0))),
                                         ("nanosec", (_BASE, ("uint32", 0)))]),
    "rosgraph_msgs/msg/Clock": ([], [("clock", (_NAME, "builtin_interfaces/msg/Time"))]),
    "std_msgs/msg/MultiArrayDimension": ([], [("label", (_BASE, ("string", 0))),
                                              ("size", (_BASE, ("uint32", 0))),
                                              ("stride", (_BASE, ("uint32", 0)))]),
    "std_msgs/msg/MultiArrayLayout": ([], [
        ("dim", (_SEQUENCE, ((_NAME, "std_msgs/msg/MultiArrayDimension"), 0))),
        ("data_offset", (_BASE, ("uint32", 0)))]),
    ARRAY: ([], [("layout", (_NAME, "std_msgs/msg/MultiArrayLayout")),
                 ("data", (_SEQUENCE, ((_BASE, ("float64", 0)), 0)))]),
    "std_msgs/msg/String": ([], [("data", (_BASE, ("string", 0)))]),
    "std_msgs/msg/Empty": ([], [("structure_needs_at_least_one_member", (_BASE, ("uint8", 0)))]),
}


def bag_typestore():
    """A rosbags typestore of :data:`BAG_TYPES` (the Kilted definitions of the bag's types)."""
    store = get_typestore(Stores.EMPTY)
    store.register(BAG_TYPES)
    return store


def recorded_internals_fields(n: int) -> list[str]:
    """The ``controller/internals`` fields a record keeps (see the module docstring)."""
    fields = ["k", "t", "v", "yd"]
    for stem in ("z", "mu", "Dhat", "Wnorm"):
        fields += [f"{stem}{i}" for i in range(1, n + 1)]
    return fields


def bag_qos(policies: Policies) -> Qos:
    """A profile's :class:`~dosc_ros.ros.qos.Policies` as rosbag2's offered-QoS entry (the
    rmw enum values, by name: rosbags' enums are rmw's)."""
    zero = QosTime(0, 0)
    return Qos(QosHistory[policies.history], int(policies.depth),
               QosReliability[policies.reliability], QosDurability[policies.durability],
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


def topic_qos(mode: str) -> dict:
    """Topic key -> the QoS policies its writer offers in ``mode`` (as the nodes create
    them; no rclpy import: ``simulate`` writes its bag without it)."""
    return {"state": offered_policies(loop_policies(mode)), "applied": record_policies(),
            "disturbance_truth": record_policies(),
            "command": command_policies(mode),
            "estimates": record_policies(), "internals": record_policies(),
            "torque": offered_policies(loop_policies(mode)), "start": start_policies(),
            "plant_status": status_policies(), "actuator_status": status_policies(),
            "controller_status": status_policies()}


def array_topic_fields(n: int) -> dict:
    """Topic key -> the fields of every array topic of the bag, in the bag's order."""
    return {"state": state_fields(n), "applied": applied_fields(n),
            "disturbance_truth": truth_fields(n),
            "command": COMMAND_FIELDS, "estimates": estimate_fields(n),
            "internals": recorded_internals_fields(n), "torque": TORQUE_FIELDS}


def sample_tables(columns: list[str], n: int, start: int, block: np.ndarray,
                  u_before: float, deadzone) -> dict:
    """Topic key -> rows of every array topic (:func:`array_topic_fields`) for trajectory
    rows ``start..start+len(block)-1``; ``u_before`` is the torque of the row before
    ``start`` (0 before the first sample)."""
    col = {name: i for i, name in enumerate(columns)}

    def part(stem):
        return block[:, [col[f"{stem}{i}"] for i in range(1, n + 1)]]

    rows = len(block)
    k = np.arange(start, start + rows, dtype=float)
    t = block[:, col["t"]]
    x, v, u = part("x"), block[:, col["v"]], block[:, col["u"]]
    u_held = np.concatenate([[u_before], u[:-1]])[:rows]   # the torque over sample k - 1
    tables = {
        "state": np.column_stack([k, t, x, u_held]),
        "applied": np.column_stack([k, t, x, u]),
        "disturbance_truth": np.column_stack([k, t, x, part("Dtrue"), u, v]),
        "command": np.column_stack([k, t, v]),
        "estimates": np.column_stack([k, t, part("Dhat")]),
        "internals": np.column_stack([k, t, v, block[:, col["yd"]], part("z"), part("mu"),
                                      part("Dhat"), part("Wnorm")]),
        "torque": np.column_stack([k, t, u]),
    }
    return {key: np.ascontiguousarray(table, dtype=np.float64)
            for key, table in tables.items()}


def array_cdr_head(store, layout, width: int) -> bytes:
    """The CDR bytes of a ``Float64MultiArray`` with ``layout`` that come before its
    ``width`` values: the same for every message of a topic.

    Taken from rosbags' own serialization of a message of zeros, so a message is
    ``head + values.tobytes()`` (float64 in the machine's order, as rosbags writes them):
    the bytes rosbags gives, without a serializer call per message (it was most of the
    bag's cost).
    """
    zeros = np.zeros(width)
    probe = bytes(store.serialize_cdr(store.types[ARRAY](layout=layout, data=zeros), ARRAY))
    head, values = probe[:-zeros.nbytes], probe[-zeros.nbytes:]
    if values != zeros.tobytes():
        raise RuntimeError(f"{ARRAY}: the values are not the end of the CDR message")
    return head


#: ``rosgraph_msgs/Clock`` after its CDR header: int32 sec, uint32 nanosec (machine order).
CLOCK_BODY = struct.Struct("=iI")
#: The same as a numpy record (the bag's clock bodies a block at a time).
CLOCK_DTYPE = np.dtype([("sec", "=i4"), ("nanosec", "=u4")])


def clock_cdr_head(store) -> bytes:
    """The CDR header of a ``rosgraph_msgs/Clock`` (rosbags' own); a message is this head
    and :data:`CLOCK_BODY` packed."""
    types = store.types
    probe = bytes(store.serialize_cdr(types["rosgraph_msgs/msg/Clock"](
        clock=types["builtin_interfaces/msg/Time"](sec=7, nanosec=9)), "rosgraph_msgs/msg/Clock"))
    head, body = probe[:-CLOCK_BODY.size], probe[-CLOCK_BODY.size:]
    if body != CLOCK_BODY.pack(7, 9):
        raise RuntimeError("rosgraph_msgs/msg/Clock: unexpected CDR layout")
    return head


def stamp_metadata(mode: str, wall_start_ns: int, source: str) -> dict:
    """The ``custom_data`` entries (str -> str) that say what a bag's log times are."""
    start = datetime.fromtimestamp(wall_start_ns / 1e9, tz=timezone.utc)
    stamps = ("publish: the publishing node's wall clock at each publish (ns since the "
              "epoch); a status when the recorder received it" if mode == "realtime" else
              "wall_start + t: the run's wall start plus the simulated time t of each "
              "message's sample (ns since the epoch); the statuses at wall_start + duration")
    return {"dosc_ros.source": source, "dosc_ros.stamps": stamps,
            "dosc_ros.wall_start_ns": str(wall_start_ns),
            "dosc_ros.wall_start": start.isoformat(timespec="microseconds")}


DERIVED_TRUTH = ("{ns}/plant/disturbance_truth: derived, not received (the recorder computes "
                 "it from plant/applied and the controller's v_k; no node publishes it)")


def write_run_bag(out_dir, trajectory, params: dict, statuses: dict | None = None,
                  namespace: str = "/dosc", run_id: str = "", *,
                  wall_start_ns: int | None = None,
                  source: str = "record: rebuilt from the run's record, one message per "
                                "topic and sample (simulate: no wire)") -> Path:
    """Write ``<out_dir>/bag`` (rosbag2, MCAP) from ``trajectory``; return its path.

    Parameters
    ----------
    out_dir : path
        The run's output folder; an older ``bag`` there is replaced.
    trajectory : dosc_ros.core.recording.TrajectoryRows
        Read block by block: the bag's memory does not grow with the run.
    params : dict
        The run's validated parameters (``dt``, ``mode``, the dead-zone).
    statuses : dict, optional
        Role -> the node's last status (``run``), written on ``<role>/status``.
    run_id : str
        ``run``'s id: the start is its ``plant/start_run``; empty: a ``plant/start``.
    wall_start_ns : int, optional
        The run's wall start (ns since the epoch): each message is stamped with it plus
        its sample's t; None: the time of this call.
    source : str
        What the bag was made from, for its metadata (``dosc_ros.source``).
    """
    wall_start_ns = time.time_ns() if wall_start_ns is None else int(wall_start_ns)

    out_dir = Path(out_dir)
    final = out_dir / BAG_DIR
    staging = out_dir / f".{BAG_DIR}.writing"   # the bag appears whole, or not at all
    for path in (staging, final):
        if path.is_symlink():
            path.unlink()          # a planted link: removed, its target never written
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    tmp = staging / BAG_DIR                      # rosbags names the file bag.mcap
    store = bag_typestore()
    types = store.types
    qos = topic_qos(params["mode"])
    ns = "/" + namespace.strip("/")
    dt = params["dt"]
    deadzone = make_deadzone_from_params(params)
    n = trajectory.n
    with Writer(tmp, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP) as bag:
        def connect(topic, msgtype, profile):
            return bag.add_connection(topic, msgtype, typestore=store,
                                      offered_qos_profiles=[bag_qos(profile)])

        start_topic, start_type, start_msg = (
            ("start_run", "std_msgs/msg/String", types["std_msgs/msg/String"](data=run_id))
            if run_id else ("start", "std_msgs/msg/Empty", types["std_msgs/msg/Empty"]()))
        # Lock-step stamps in this bag whatever the mode: its rows carry no wall times.
        for key, value in stamp_metadata("lockstep", wall_start_ns, source).items():
            bag.set_custom_data(key, value)
        bag.set_custom_data("dosc_ros.run_id", run_id)
        bag.set_custom_data("dosc_ros.derived", DERIVED_TRUTH.format(ns=ns))
        start = connect(f"{ns}/{TOPICS[start_topic]}", start_type, qos["start"])
        bag.write(start, wall_start_ns, store.serialize_cdr(start_msg, start_type))
        layout_type = types["std_msgs/msg/MultiArrayLayout"]
        dim_type = types["std_msgs/msg/MultiArrayDimension"]
        clock = connect("/clock", "rosgraph_msgs/msg/Clock", start_policies())
        clock_head = clock_cdr_head(store)
        streams = []
        for key, fields in array_topic_fields(n).items():
            layout = layout_type(dim=[dim_type(label=",".join(fields), size=len(fields),
                                               stride=len(fields))], data_offset=0)
            streams.append((key, connect(f"{ns}/{TOPICS[key]}", ARRAY, qos[key]),
                            array_cdr_head(store, layout, len(fields))))
        u_column = trajectory.columns.index("u")
        u_before = 0.0
        for first, block in trajectory.blocks():   # a block at a time: memory stays flat
            tables = sample_tables(trajectory.columns, n, first, block, u_before, deadzone)
            u_before = float(block[-1, u_column])
            # Stamps as round() gives them for each sample (np.rint: also half to even).
            stamps = wall_start_ns + np.rint(tables["state"][:, 1] * 1e9).astype(np.int64)
            samples = np.arange(first + 1, first + len(block) + 1, dtype=np.float64)
            ticks = np.rint(samples * dt * 1e9).astype(np.int64)   # /clock: simulated time
            clock_body = np.empty(len(block), dtype=CLOCK_DTYPE)
            clock_body["sec"], clock_body["nanosec"] = divmod(ticks, 1_000_000_000)
            # In time order: sample k's messages, then its clock.
            write_frames(bag, [(connection, stamps, payloads(head, tables[key]))
                               for key, connection, head in streams]
                         + [(clock, wall_start_ns + ticks, payloads(clock_head, clock_body))])
        end = wall_start_ns + round(len(trajectory) * dt * 1e9)
        for role, status in (statuses or {}).items():
            if status is None:
                continue
            connection = connect(f"{ns}/{TOPICS[f'{role}_status']}", "std_msgs/msg/String",
                                 qos[f"{role}_status"])
            text = types["std_msgs/msg/String"](data=json.dumps(status, sort_keys=True))
            bag.write(connection, end, store.serialize_cdr(text, "std_msgs/msg/String"))
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    staging.rmdir()
    return final
