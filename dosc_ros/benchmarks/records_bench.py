"""``dosc-ros bench records``: what recording the wire costs a lock-step sample.

A local ``run``'s bag is written from the nodes' record files
(:mod:`dosc_ros.ros.records`): each row carries the wall time of its publish, and the
controller's commands and the actuator's torques are recorded too. Per sample that is
five stamped record rows (state, applied, internals, command, torque; the last two
written in batches) where the loop used to make three plain ``os.write`` calls (state,
applied, internals). This times both,
paired (alternating blocks in one process, files in a temporary folder), and prints the
median microseconds per sample of each and their difference; set it against the
lock-step step time ``dosc-ros bench ros`` prints. With ``--bag-duration S`` it also times
writing the bag of an Example 1 run of S seconds (records made from ``simulate``'s
trajectory, as the nodes would write them): the wire bag (:mod:`dosc_ros.ros.wire_bag`)
in both modes' stamps and the bag rebuilt from the record (:mod:`dosc_ros.ros.bag`).
"""

from __future__ import annotations

import array
import os
import statistics
import tempfile
import time


#: The records kept for the bag alone (written in batches, as the nodes do).
BAG_ONLY = ("command", "torque_sent")


def add_arguments(parser) -> None:
    parser.add_argument("--samples", type=int, default=20000,
                        help="samples per timed block (default 20000)")
    parser.add_argument("--repeats", type=int, default=7,
                        help="pairs of blocks (the medians are printed; default 7)")
    parser.add_argument("--n", type=int, default=3, help="the plant's order (default 3)")
    parser.add_argument("--bag-duration", type=float, default=0.0,
                        help="also time writing the bags of an Example 1 run of this many "
                             "seconds (default 0: not)")


def _rows(n: int) -> dict:
    from ..ros.messages import (COMMAND_FIELDS, TORQUE_FIELDS, applied_fields,
                                internals_fields, state_fields)

    widths = {"state": len(state_fields(n)), "applied": len(applied_fields(n)),
              "internals": len(internals_fields(n)), "command": len(COMMAND_FIELDS),
              "torque_sent": len(TORQUE_FIELDS)}
    return {name: array.array("d", [float(i) for i in range(width)])
            for name, width in widths.items()}


def main(args) -> int:
    from ..ros.records import BAG_BATCH, RecordWriter
    from .machine import load_average

    if args.samples < 1 or args.repeats < 1 or args.n < 1:
        print("dosc-ros bench records: error: --samples, --repeats and --n must be >= 1")
        return 2
    rows = _rows(args.n)
    before_names = ("state", "applied", "internals")
    with tempfile.TemporaryDirectory(prefix="dosc_ros_records_bench_") as folder:
        plain = {name: os.open(os.path.join(folder, f"plain_{name}.f64"),
                               os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
                 for name in before_names}
        writers = {}
        for name, row in rows.items():
            writers[name] = RecordWriter(folder, name, BAG_BATCH if name in BAG_ONLY else 1)
            writers[name].open([f"f{i}" for i in range(len(row))])
        plain_calls = [(plain[name], rows[name]) for name in before_names]
        stamped_calls = [(writers[name].write, rows[name]) for name in rows]

        def before():
            for fd, row in plain_calls:
                os.write(fd, row)

        def now():
            for write, row in stamped_calls:
                write(row)

        figures = {"before": [], "now": []}
        print(f"load average (1 min) at start: {load_average()} "
              f"(other work on the machine slows every figure)")
        for _ in range(args.repeats):
            for name, sample in (("before", before), ("now", now)):
                start = time.perf_counter()
                for _ in range(args.samples):
                    sample()
                figures[name].append((time.perf_counter() - start) / args.samples * 1e6)
                for fd in plain.values():   # keep the files small: truncate between blocks
                    os.ftruncate(fd, 0)
                for writer in writers.values():
                    writer.flush()
                    os.ftruncate(writer._fd, 0)
        for fd in plain.values():
            os.close(fd)
        for writer in writers.values():
            writer.close()
    old, new = (statistics.median(figures[name]) for name in ("before", "now"))
    print(f"record writes per lock-step sample, median of {args.repeats} blocks of "
          f"{args.samples} samples (order {args.n}):")
    print(f"  before (3 plain rows: state, applied, internals): {old:.1f} us")
    print(f"  now (5 rows with their wall time: + command, torque, in batches): {new:.1f} us")
    print(f"  added: {new - old:.1f} us a sample")
    if args.bag_duration > 0:
        time_bags(args.bag_duration)
    return 0


def _write_records(folder, trajectory) -> None:
    """The records a lock-step run's nodes write, from ``trajectory``'s rows."""
    from ..ros.bag import recorded_internals_fields
    from ..ros.messages import COMMAND_FIELDS, TORQUE_FIELDS, applied_fields, state_fields
    from ..ros.records import RecordWriter

    n = trajectory.n
    fields = {"state": state_fields(n), "applied": applied_fields(n),
              "internals": recorded_internals_fields(n), "command": COMMAND_FIELDS,
              "torque_sent": TORQUE_FIELDS}
    writers = {}
    for name, names in fields.items():
        writers[name] = RecordWriter(folder, name, 64)
        writers[name].open(names)
    col = {name: i for i, name in enumerate(trajectory.columns)}
    x_cols = [col[f"x{i}"] for i in range(1, n + 1)]
    internal_cols = [col["v"], col["yd"]] + [col[f"{stem}{i}"] for stem in
                                             ("z", "mu", "Dhat", "Wnorm")
                                             for i in range(1, n + 1)]
    u_before = 0.0
    for first, block in trajectory.blocks():
        for offset, row in enumerate(block):
            k, t, u = first + offset, row[col["t"]], row[col["u"]]
            x = row[x_cols].tolist()
            writers["state"].write(array.array("d", [k, t, *x, u_before]))
            writers["applied"].write(array.array("d", [k, t, *x, u]))
            writers["internals"].write(array.array("d", [k, t, *row[internal_cols]]))
            writers["command"].write(array.array("d", [k, t, row[col["v"]]]))
            writers["torque_sent"].write(array.array("d", [k, t, u]))
            u_before = u
    for writer in writers.values():
        writer.close()


def time_bags(duration: float) -> None:
    """Print how long writing the wire bag and the rebuilt bag of ``duration`` s takes."""
    from pathlib import Path

    from ..core.config import example_config_path, load_suite_params
    from ..core.simulator import simulate
    from ..ros.bag import write_run_bag
    from ..ros.wire_bag import write_wire_bag

    params = load_suite_params(example_config_path(1), {"tau.offset": 0.1,
                                                         "duration": duration})
    with tempfile.TemporaryDirectory(prefix="dosc_ros_records_bench_") as folder:
        folder = Path(folder)
        result = simulate(params, spill=folder)
        trajectory = result.trajectory
        _write_records(folder, trajectory)
        for label, write in (
                ("wire bag, lock-step stamps", lambda out: write_wire_bag(
                    out, folder, trajectory, {**params, "mode": "lockstep"},
                    wall_start_ns=time.time_ns(), run_id="bench")),
                ("wire bag, real-time stamps", lambda out: write_wire_bag(
                    out, folder, trajectory, {**params, "mode": "realtime"},
                    wall_start_ns=time.time_ns(), run_id="bench")),
                ("bag rebuilt from the record (simulate's)", lambda out: write_run_bag(
                    out, trajectory, params, wall_start_ns=time.time_ns()))):
            out = folder / label.split(",")[0].replace(" ", "_")
            start = time.perf_counter()
            bag = write(out)
            seconds = time.perf_counter() - start
            print(f"{label}: {len(trajectory)} samples in {seconds:.1f} s, "
                  f"{(bag / 'bag.mcap').stat().st_size / 1e6:.1f} MB")
        trajectory.close()
