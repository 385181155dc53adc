"""A command's ROS 2 session as resources that one ``contextlib.ExitStack`` closes.

`run` and `record` hold a private rclpy context, its executor, their own nodes on it and,
while their loops run, signal handlers that only note a signal. Each is a context manager
here: the command enters it once on its stack, and the stack closes them in the reverse
order however the command ends (its return, an error, Ctrl-C / SIGTERM / SIGHUP).
"""

from __future__ import annotations

import contextlib
import signal

#: The signals a command notes while its loops run.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Terminated(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP to the entry script."""


class StopRequest:
    """SIGINT / SIGTERM / SIGHUP handler that only notes the signal.

    Raising from the handler itself could land inside an executor callback (C++
    calling Python), which leaves the executor unusable for the final drain; the
    supervisor's loops poll :meth:`check` between spins instead, where raising is safe.
    """

    def __init__(self):
        self.signum = None

    def __call__(self, signum, frame):
        self.signum = signum

    def check(self):
        if self.signum is not None:
            raise Terminated()


@contextlib.contextmanager
def signals_noted(handler, signals=STOP_SIGNALS):
    """``handler`` for ``signals`` within ``with``; the previous handlers back on exit."""
    previous = {signum: signal.signal(signum, handler) for signum in signals}
    try:
        yield handler
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


@contextlib.contextmanager
def ros_context():
    """A private rclpy context (rclpy's own signal handlers off: the command's note them),
    shut down on exit."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@contextlib.contextmanager
def executor_of(context):
    """The command's executor on ``context`` (:func:`~dosc_ros.ros.executors.make_executor`),
    shut down on exit."""
    from ..ros.executors import make_executor

    executor = make_executor(context)
    try:
        yield executor
    finally:
        executor.shutdown(timeout_sec=1.0)


@contextlib.contextmanager
def node_on(executor, node, close=()):
    """``node`` added to ``executor``; on exit taken off it, each of ``close`` called (a
    recorder's files), and the node destroyed."""
    executor.add_node(node)
    try:
        yield node
    finally:
        try:
            executor.remove_node(node)
            for step in close:
                step()
        finally:
            node.destroy_node()
