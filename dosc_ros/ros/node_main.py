"""``main()`` of a suite node process: usage, start, spin, stop (:func:`run_node`).

The plant, actuator and controller executables and the composed suite (``suite_node``)
each call :func:`run_node` with their node class(es).
"""

from __future__ import annotations

import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from ..core.parameters import ConfigError, node_parameters
from ..errors import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from .executors import make_executor
from .parameters import descriptor
from .scheduling import tune_process

#: Seconds a node's spin waits at most, so a stop request is seen within this time.
STOP_LATENCY = 0.25


def role_of(node_class) -> str:
    """The role of a suite node class: ``PlantNode`` -> ``"plant"``."""
    return node_class.__name__.removesuffix("Node").lower()


def node_usage(node_classes, process: str | None = None) -> str:
    """The ``--help`` text of a node executable: how to start it, and its parameters.

    ``node_classes``: one node class, or several started in one process (named
    ``process``, e.g. ``"suite"``); a parameter several of them declare is listed once,
    with the nodes that take it.
    """
    classes = node_class_tuple(node_classes)
    roles = [role_of(cls) for cls in classes]
    process = process or roles[0]
    if len(classes) == 1:
        summary = (sys.modules[classes[0].__module__].__doc__ or roles[0]).strip().splitlines()[0]
        starts = "Starts one node of the suite"
    else:
        summary = f"The {', '.join(roles)} nodes in one process, on one executor."
        starts = f"Starts the {', '.join(roles)} nodes"
    lines = [f"usage: {process}_node [-h] [--ros-args [-p NAME:=VALUE]... [--params-file FILE]"
             " [-r __ns:=/NAMESPACE]]", "", summary,
             "", f"{starts} (default namespace /dosc) and spins until Ctrl-C or SIGTERM.",
             "The parameter file `dosc-ros run` writes (<out>/ros_params.yaml) holds every "
             "node's values.", "", "parameters (ros2 param describe shows the same):"]
    specs = {}
    for role in roles:
        for spec in node_parameters(role):
            specs.setdefault(spec.name, (spec, []))[1].append(role)
    for spec, takers in specs.values():
        live = "" if spec.live else ", read-only while running"
        nodes = f", nodes: {', '.join(takers)}" if len(classes) > 1 else ""
        lines.append(f"  {spec.name} ({spec.kind}{live}{nodes}, default {spec.default!r}): "
                     f"{descriptor(spec).description}")
    return "\n".join(lines)


def node_class_tuple(node_classes) -> tuple:
    """``node_classes`` as a tuple: one class, or a sequence of them."""
    return tuple(node_classes) if isinstance(node_classes, (tuple, list)) else (node_classes,)


def wants_help(argv) -> bool:
    """Whether ``-h`` / ``--help`` comes before any ``--ros-args`` in ``argv[1:]``."""
    for arg in list(argv)[1:]:
        if arg == "--ros-args":
            return False
        if arg in ("-h", "--help"):
            return True
    return False


def run_node(node_classes, argv=None, process: str | None = None) -> int:
    """``main()`` of a node process: init, build, spin until SIGINT / SIGTERM, clean up; exit 0.

    ``node_classes``: one node class, or several spun in one process on one executor
    (the composed suite, ``process="suite"``); ``process`` names the process in its
    usage, its errors and its scheduling (default: the one node's role).

    The signals only note the request (rclpy's own handlers are off): raising
    ``KeyboardInterrupt`` inside an executor callback came out as ``RuntimeError: Unable
    to convert call argument`` and exit 1, and rclpy shutting the context down under a
    running timer as ``RCLError: publisher's context is invalid``. The loop ends at the
    next spin (at most ``STOP_LATENCY`` s), then the nodes are destroyed and the context
    shut down in order.

    ``-h`` / ``--help`` (before ``--ros-args``) prints the usage and returns 0 without
    starting a node. Every node's run over ``linger_after_run`` s ago (>= 0) also ends
    the loop, with 0; so does every node finalized (``ros2 lifecycle set <node>
    shutdown``), with 0, or one finalized by an error in a transition, with 1 and the
    reason. At the end each node not finalized yet is shut down (a safe stop if active).
    With ``managed`` true a node waits, unconfigured, for a manager's transitions; a
    configure that fails then leaves it unconfigured and the process running (the manager
    reads the reason from the status), as a lifecycle node does.
    """
    classes = node_class_tuple(node_classes)
    process = process or role_of(classes[0])
    argv = argv if argv is not None else sys.argv
    if wants_help(argv):
        print(node_usage(classes, process))
        return EXIT_OK

    stop_requests = []

    def request_stop(signum, _frame):
        stop_requests.append(signum)

    previous = {signum: signal.signal(signum, request_stop)
                for signum in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=argv,
               signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    executor = None
    try:
        for node_class in classes:
            try:
                nodes.append(node_class())
            except ConfigError as exc:
                print(f"{node_class.__name__}: configuration error: {exc}", file=sys.stderr)
                return EXIT_USAGE
        for line in tune_process(process):
            nodes[0].get_logger().info(line)
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        # spin_once in a loop: EventsExecutor.spin() (Kilted) busy-waits and ignores SIGINT here.
        # A node started on its own ends linger_after_run s after its run (dosc-ros run
        # sets < 0: it stops its nodes itself, once the recorder has every row).
        while rclpy.ok() and not stop_requests \
                and not all(node.health.run_over() for node in nodes) \
                and not all(node.lifecycle == "finalized" for node in nodes):
            executor.spin_once(timeout_sec=STOP_LATENCY)
            failed = [node for node in nodes if node.errored]
            if failed:
                for node in failed:
                    print(f"{type(node).__name__}: finalized: {node.lifecycle_error}",
                          file=sys.stderr)
                return EXIT_FAILED
        return EXIT_OK
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_OK
    except Exception as exc:  # noqa: BLE001 - a node must say why it stops
        if stop_requests or not rclpy.ok():
            return EXIT_OK   # raised by the stop itself (a context shut down under a callback)
        name = classes[0].__name__ if len(classes) == 1 else f"{process}_node"
        print(f"{name}: fatal: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        for node in nodes:
            if rclpy.ok():
                try:
                    node.finish()   # deactivate (safe stop) and shut down
                except Exception as exc:  # noqa: BLE001 - the node ends all the same
                    print(f"{type(node).__name__}: shutdown: {type(exc).__name__}: {exc}",
                          file=sys.stderr)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
