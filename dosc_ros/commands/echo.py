"""Print a suite topic with its field names (a stand-in for `ros2 topic echo`).

Use the running suite's ROS_DOMAIN_ID (printed by `dosc-ros run`) and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
"""

from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("topic", help="e.g. /dosc/controller/estimates")
    parser.add_argument("--every", type=int, default=1, help="print every N-th message")
    parser.add_argument("--count", type=int, default=0, help="stop after N printed (0: never)")
    parser.add_argument("--no-publisher-wait", type=float, default=3.0, metavar="S",
                        help="say so (once, on stderr) if the topic has no publisher after S "
                             "seconds, and keep waiting (default 3)")


def main(args) -> int:
    from ..errors import CommandLineError
    from ..ros.tools import echo
    from .common import ros_name

    ros_name("topic", args.topic, kind="topic")
    if args.every < 1:
        raise CommandLineError(f"--every: expected an integer >= 1, got {args.every}")
    if args.count < 0:
        raise CommandLineError(f"--count: expected an integer >= 0, got {args.count}")
    if not args.no_publisher_wait > 0:
        raise CommandLineError(f"--no-publisher-wait: expected seconds > 0, got "
                               f"{args.no_publisher_wait}")
    return echo(args.topic, args.every, args.count, args.no_publisher_wait)
