"""Small stand-ins for ``ros2 topic echo`` and ``ros2 param get/set`` (the wheels have no CLI).

Usage (with the suite's ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE``)::

    python -m dosc_ros.ros.tools echo /dosc/controller/estimates [--every 100] [--count N]
    python -m dosc_ros.ros.tools param get /dosc/controller k
    python -m dosc_ros.ros.tools param set /dosc/controller k "[25.0, 30.0, 40.0]"

``echo`` prints each ``Float64MultiArray`` with its layout's field names;
``param set`` goes through the node's standard ``set_parameters`` service and
prints the node's answer (a refusal comes with the reason). With a full ROS 2
installation the same is ``ros2 topic echo /dosc/controller/estimates`` and
``ros2 param set /dosc/controller k "[25.0, 30.0, 40.0]"``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import yaml

from ..core.config import load_yaml
from .executors import make_executor, spin_until
from .messages import labels


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m dosc_ros.ros.tools",
                                     description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="tool", required=True)
    echo = sub.add_parser("echo", help="print a Float64MultiArray topic with its field names")
    echo.add_argument("topic")
    echo.add_argument("--every", type=int, default=1, help="print every N-th message")
    echo.add_argument("--count", type=int, default=0, help="stop after N printed (0: never)")
    param = sub.add_parser("param", help="get or set a node's parameter")
    param.add_argument("action", choices=("get", "set"))
    param.add_argument("node", help="fully qualified node name, e.g. /dosc/controller")
    param.add_argument("name")
    param.add_argument("value", nargs="?", help="YAML value for set, e.g. \"[25, 30, 40]\"")
    param.add_argument("--timeout", type=float, default=10.0)
    return parser


def parse_value(text: str):
    """A ``param set`` value read as the suite's parameter files are
    (:func:`dosc_ros.core.config.load_yaml`); ``ValueError`` with one line if it is not YAML."""

    try:
        return load_yaml(text)
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ValueError(f"value {text!r} is not valid YAML: {problem}") from None


#: Seconds ``echo`` waits for a publisher of its topic before it says there is none.
NO_PUBLISHER_WAIT = 3.0


def no_publisher_line(topic: str) -> str:
    """What ``echo`` says (once, on stderr) when ``topic`` has no publisher after a while."""
    domain = os.environ.get("ROS_DOMAIN_ID", "0 (unset)")
    return (f"echo: no publisher on {topic} (ROS_DOMAIN_ID={domain}, "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')}"
            "); still waiting (Ctrl-C to stop)")


def echo(topic: str, every: int, count: int, no_publisher_wait: float = NO_PUBLISHER_WAIT
         ) -> int:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray


    rclpy.init()
    node = rclpy.create_node("dosc_echo")
    seen = [0, 0]

    def show(msg):
        seen[0] += 1
        if (seen[0] - 1) % every:
            return
        fields = labels(msg) or [f"[{i}]" for i in range(len(msg.data))]
        print("  ".join(f"{name}={value:.6g}" for name, value in zip(fields, msg.data)),
              flush=True)
        seen[1] += 1
        if count and seen[1] >= count:
            rclpy.shutdown()

    # Best effort matches both reliable and best-effort publishers.
    node.create_subscription(Float64MultiArray, topic, show,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    executor = make_executor()
    executor.add_node(node)
    said_at = time.monotonic() + no_publisher_wait
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.5)
            if said_at is not None and time.monotonic() >= said_at:
                said_at = None
                if not seen[0] and not node.count_publishers(topic):
                    print(no_publisher_line(topic), file=sys.stderr, flush=True)
    except (KeyboardInterrupt, Exception):  # noqa: BLE001 - shutdown ends the spin
        pass
    finally:
        rclpy.try_shutdown()
    return 0


def param(action: str, node_name: str, name: str, value_text: str | None,
          timeout: float) -> int:
    import rclpy
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import Parameter, parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient


    if action == "set":
        if value_text is None:
            print("param set needs a value", file=sys.stderr)
            return 2
        try:
            value = parse_value(value_text)     # before any ROS call: a typo costs nothing
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    rclpy.init()
    node = rclpy.create_node("dosc_param")
    executor = make_executor()
    executor.add_node(node)
    client = AsyncParameterClient(node, node_name)
    try:
        if not spin_until(executor, client.services_are_ready, timeout):
            print(f"no parameter services of {node_name} within {timeout:g} s",
                  file=sys.stderr)
            return 1

        def wait(future):
            if not spin_until(executor, future.done, timeout):
                raise TimeoutError(f"{node_name} did not answer within {timeout:g} s")
            return future.result()

        described = wait(client.describe_parameters([name])).descriptors[0]
        if described.type == ParameterType.PARAMETER_NOT_SET:
            print(f"{node_name} has no parameter {name!r}", file=sys.stderr)
            return 1
        if action == "get":
            values = wait(client.get_parameters([name])).values
            print(f"{name} = {parameter_value_to_python(values[0])}")
            return 0
        kind = Parameter.Type(described.type)
        if kind == Parameter.Type.DOUBLE_ARRAY and isinstance(value, list):
            value = [float(v) for v in value]
        elif kind == Parameter.Type.DOUBLE and isinstance(value, int):
            value = float(value)
        result = wait(client.set_parameters([Parameter(name, kind, value)])).results[0]
        if result.successful:
            print(f"set {name} = {value} on {node_name}")
            return 0
        print(f"refused: {result.reason}", file=sys.stderr)
        return 1
    except (TypeError, ValueError, TimeoutError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.tool == "echo":
        return echo(args.topic, max(1, args.every), args.count)
    return param(args.action, args.node, args.name, args.value, args.timeout)


if __name__ == "__main__":
    sys.exit(main())
