"""Benchmarks that print their figures: `bench core` (the numerical core), `bench ros` (the nodes).

Targets are printed beside the measured figures; a benchmark never fails on a missed target.
"""

from __future__ import annotations

import importlib

#: Suite name -> module with ``add_arguments(parser)`` and ``main(args) -> int``.
SUITES = {
    "core": "dosc_ros.benchmarks.core_bench",
    "ros": "dosc_ros.benchmarks.ros_bench",
    "predictor": "dosc_ros.benchmarks.predictor_bench",
}


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="suite", required=True, parser_class=type(parser))
    for name, module_name in SUITES.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        suite = sub.add_parser(name, help=module.__doc__.splitlines()[0],
                               description=module.__doc__)
        module.add_arguments(suite)
        suite.set_defaults(bench=module.main)


def main(args) -> int:
    return int(args.bench(args) or 0)
