"""Executors and bounded waits shared by the nodes, the entry script, the tests and benches."""

from __future__ import annotations

import time


def make_executor(context=None):
    """``rclpy.experimental.EventsExecutor`` (the fastest here), else a SingleThreadedExecutor."""
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    except (ImportError, AttributeError, RuntimeError):  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)


def spin_for(executor, seconds: float) -> None:
    """Spin ``executor`` for about ``seconds`` (callbacks run as they come)."""
    deadline = time.monotonic() + seconds
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return
        executor.spin_once(timeout_sec=remaining)


def spin_until(executor, predicate, timeout: float, check_every: float = 0.01) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` seconds pass.

    The predicate is evaluated every ``check_every`` seconds, not after every
    callback, so an expensive one does not slow a stream of messages.

    Returns
    -------
    bool
        Whether the predicate came true (the wait never overruns the deadline by more
        than ``check_every``).
    """
    deadline = time.monotonic() + timeout
    while not predicate():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return bool(predicate())
        spin_for(executor, min(check_every, remaining))
    return True
