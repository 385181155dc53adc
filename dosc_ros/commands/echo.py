"""Print a suite topic with its field names (a stand-in for `ros2 topic echo`).

Use the running suite's ROS_DOMAIN_ID (printed by `dosc-ros run`) and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
"""

from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("topic", help="e.g. /dosc/controller/estimates")
    parser.add_argument("--every", type=int, default=1, help="print every N-th message")
    parser.add_argument("--count", type=int, default=0, help="stop after N printed (0: never)")


def main(args) -> int:
    from ..ros.tools import echo
    return echo(args.topic, max(1, args.every), args.count)
