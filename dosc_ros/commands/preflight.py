"""What `run` looks at on the ROS graph around its nodes' start.

Before it starts them: another suite on the same domain and namespace (which would hear
this one), and on a host without the plant the run id its plant's status announces. When
they did not find each other: the stale Fast DDS files that can stop a domain's discovery.
"""

from __future__ import annotations

from ..ros.shared_memory import stale_files

#: Seconds `run` watches the graph for another suite before it starts its nodes.
PREFLIGHT_SECONDS = 1.0

#: Plant states whose run id a host without the plant may take: the plant waits for
#: its suite (a running plant's loop is another suite's, whose nodes are all matched).
ADOPTABLE_STATES = ("ready", "waiting")


def preflight(context, executor, namespace: str, run_id: str) -> list[str]:
    """What of another suite a node outside ``namespace`` sees there within
    ``PREFLIGHT_SECONDS`` (nodes, publishers on the suite's topics); empty if nothing."""
    from rclpy.node import Node

    from ..ros.executors import spin_until
    from ..ros.supervisor import suite_on_graph

    look = Node(f"dosc_run_preflight_{run_id}", namespace="/", context=context)
    executor.add_node(look)
    try:
        spin_until(executor, lambda: bool(suite_on_graph(look, namespace)), PREFLIGHT_SECONDS,
                   check_every=0.1)
        return suite_on_graph(look, namespace)
    finally:
        executor.remove_node(look)
        look.destroy_node()


def announced_run_id(context, executor, namespace: str, timeout: float,
                     check=lambda: None) -> tuple[str, str | None]:
    """``(run_id, problem)``: the run id in the status of a plant node on ``namespace``
    that waits for its suite, within ``timeout`` s; ``problem`` says why there is none
    (no such plant, or two of them)."""
    import json
    import secrets

    from rclpy.node import Node
    from std_msgs.msg import String

    from ..core.parameters import ConfigError, validate
    from ..ros.executors import spin_until
    from ..ros.qos import status_qos

    seen = {}

    def on_status(message):
        try:
            body = json.loads(message.data)
            if body.get("state") in ADOPTABLE_STATES and body.get("run_id"):
                validate({"run_id": body["run_id"]})
                seen[body["run_id"]] = body["state"]
        except (ValueError, AttributeError, ConfigError):
            pass       # not a status of a plant of a run: not this host's concern

    look = Node(f"dosc_run_id_look_{secrets.token_hex(4)}", namespace="/", context=context)
    look.create_subscription(String, f"{namespace.rstrip('/')}/plant/status", on_status,
                             status_qos())
    executor.add_node(look)
    try:
        def found():
            check()                     # a stop request ends the wait
            return bool(seen)
        spin_until(executor, found, timeout, check_every=0.1)
    finally:
        executor.remove_node(look)
        look.destroy_node()
    if len(seen) == 1:
        return next(iter(seen)), None
    if seen:
        return "", (f"two plant nodes wait under {namespace} (run ids {', '.join(sorted(seen))}"
                    "): give this host the run id of its suite (--run-id)")
    return "", (f"no plant node waiting for its suite under {namespace} within {timeout:g} s "
                "(none announced a run id): start the plant's host too, or give --run-id")


def stale_shared_memory_hint(error: str) -> str:
    """For a discovery that did not complete: a hint when killed processes left Fast DDS
    files in ``/dev/shm`` (a stale port file has stopped one domain's nodes hearing each
    other; see docs/faults.md), else ""."""
    if not error.startswith("discovery incomplete"):
        return ""
    stale = stale_files()
    if not stale.paths:
        return ""
    return (f" ({len(stale.paths)} stale Fast DDS shared-memory files in /dev/shm, "
            f"{stale.size / 2**20:.0f} MiB, left by killed processes: `dosc-ros clean-shm` "
            "removes them)")
