"""Benchmarks that print their figures: `bench core`, `ros`, `predictor`, `soak`, `machine`, ...

Targets are printed beside the measured figures; a benchmark never fails on a missed target.
"""

from __future__ import annotations

from .subcommands import add_module_subcommands

#: Suite name -> module with ``add_arguments(parser)`` and ``main(args) -> int``.
SUITES = {
    "core": "dosc_ros.benchmarks.core_bench",
    "ros": "dosc_ros.benchmarks.ros_bench",
    "predictor": "dosc_ros.benchmarks.predictor_bench",
    "soak": "dosc_ros.benchmarks.soak_bench",
    "study": "dosc_ros.benchmarks.study_bench",
    "tune": "dosc_ros.benchmarks.tune_bench",
    "machine": "dosc_ros.benchmarks.machine",
    "mujoco": "dosc_ros.benchmarks.mujoco_bench",
    "startup": "dosc_ros.benchmarks.startup_bench",
    "records": "dosc_ros.benchmarks.records_bench",
    "flood": "dosc_ros.benchmarks.flood_bench",
    "integrator": "dosc_ros.benchmarks.integrator_bench",
}


#: ``add_arguments`` takes the words after ``bench`` (only the suite named gets its arguments).
SUBCOMMAND_WORDS = True


def add_arguments(parser, argv=None) -> None:
    sub = parser.add_subparsers(dest="suite", required=True, parser_class=type(parser))
    add_module_subcommands(sub, SUITES, "bench", argv)


def main(args) -> int:
    return int(args.bench(args) or 0)
