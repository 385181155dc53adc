"""Run the controller offline (the pure-numpy core, one process).

Writes trajectory.csv, summary.json, the figures and the bag to --out (a folder holding
another run's files is refused unless --overwrite, one in use by another command always);
the record is kept on disk there while it grows, so memory does not grow with --duration.
Ctrl-C or SIGTERM stops the simulation at the next sample and the files of the samples so
far are written whole (a second signal while writing is deferred). Exit status:
0 finished, 3 diverged (the data up to the divergence is kept), 2 bad input
or an output folder that cannot take the files, 130 interrupted.
"""

from __future__ import annotations

import sys
import time

from ..errors import EXIT_DIVERGED, EXIT_INTERRUPTED, EXIT_OK, CommandLineError
from .common import add_run_arguments, params_from_args
from .outputs import (SignalGuard, check_memory, claim_out_dir, csv_size_estimate,
                      disk_needs, output_errors, working_set_bytes, write_run_outputs)
from .progress import SimTimeProgress


def add_arguments(parser) -> None:
    add_run_arguments(parser, default_out="results/simulate")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--no-bag", action="store_true",
                        help="skip the ROS 2 bag (<out>/bag, rosbag2 with MCAP storage)")


def write_outputs(out_dir, trajectory, summary: dict, figures: bool = True,
                  params: dict | None = None) -> list[str]:
    """trajectory.csv, summary.json and (optionally) the figures of a run, each whole
    (:func:`dosc_ros.commands.outputs.write_run_outputs`; ``params`` mark the dead-zone and
    the delay on the figures)."""
    return write_run_outputs(out_dir, trajectory, summary, figures=figures, params=params)


def serving_node(params: dict) -> str | None:
    """The node of this package that serves ``params``' plant over JointState (a MuJoCo
    model's: ``mujoco_plant_node``), or None (a plant the suite has no such node for)."""
    from ..core.plant_registry import PlantReferenceError, nominal_plant
    try:
        return getattr(nominal_plant(params["plant"]), "joint_state_node", None)
    except PlantReferenceError:
        return None


def check_simulated_plant(params: dict) -> None:
    """``plant_interface: joint_state`` is simulated only for a plant model this package
    serves over JointState (a MuJoCo model: the controller gets what the messages would
    give it, scaled); for any other plant it is the user's own node, and refused."""
    if params.get("plant_interface") == "joint_state" and serving_node(params) is None:
        raise CommandLineError(
            f"plant_interface: joint_state with plant {params['plant']!r} is your own plant "
            "node, which simulate has no model of: run it with dosc-ros run --nodes "
            "actuator,controller (docs/own-plant.md), or name a simulated plant that serves "
            "JointState (a MuJoCo model, docs/mujoco.md)")


def report_line(summary: dict) -> str:
    if summary["finished"]:
        return (f"finished: {summary['steps']} samples, rms error {summary['rms_error']:.4g}, "
                f"last 10 s {summary['rms_error_last10s']:.4g}, max |v| "
                f"{summary['max_abs_v']:.4g}, {summary['realtime_factor']:.1f}x real time")
    if summary.get("outcome") == "interrupted":
        return f"interrupted: {summary['diagnosis']}, {summary['steps']} samples kept"
    return f"diverged: {summary['diagnosis']}"


def main(args) -> int:
    from ..core.recording import trajectory_columns
    from ..core.simulator import sample_count, simulate, summarise

    params = params_from_args(args)
    check_simulated_plant(params)
    steps = sample_count(params["duration"], params["dt"])
    width = len(trajectory_columns(params["n"]))
    check_memory(working_set_bytes(width, figures=not args.no_figures),
                 f"duration {params['duration']:g} s at dt {params['dt']:g} s")
    out_dir = claim_out_dir(args.out, args.overwrite, csv_size_estimate(steps, params["n"]),
                            say=lambda line: print(line, file=sys.stderr),
                            other_bytes=disk_needs(steps, params["n"], bag=not args.no_bag),
                            figures=not args.no_figures)
    progress = SimTimeProgress(f"simulate {args.config or f'example {args.example}'}",
                               params["duration"], params["dt"])
    with SignalGuard("dosc-ros simulate",
                     "stopping at the next sample and writing the outputs") as guard:
        # The record goes to disk in the output folder as it grows (an unnamed file, freed
        # when the command ends): memory stays flat however long the run.
        with output_errors(out_dir, "the record of the simulation"):
            wall_start = time.time_ns()   # the bag's stamps: this plus simulated time
            result = simulate(params, progress=progress, stop=guard.requested, spill=out_dir)
        progress(result.steps, result.steps)   # where it ended: the end, or the divergence
        progress.close()
        interrupted = result.extras.get("interrupted", False)
        outcome = ("finished" if result.finished else
                   "interrupted" if interrupted else "diverged")
        summary = summarise(result, params, example=args.example, mode="offline",
                            outcome=outcome)
        write_outputs(out_dir, result.trajectory, summary, figures=not args.no_figures,
                      params=params)
        if not args.no_bag:
            from ..ros.bag import write_run_bag
            bag = write_run_bag(out_dir, result.trajectory, params, wall_start_ns=wall_start)
            print(f"wrote {bag} (rosbag2, MCAP)")
        result.trajectory.close()
    print(report_line(summary), file=sys.stdout if result.finished else sys.stderr)
    print(f"wrote {out_dir}/trajectory.csv, summary.json"
          + ("" if args.no_figures else " and figures"))
    if guard.requested():
        return EXIT_INTERRUPTED
    return EXIT_OK if result.finished else EXIT_DIVERGED
