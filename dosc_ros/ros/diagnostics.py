"""A suite node's health where ROS tools look for it: ``/diagnostics`` and its log.

Each node publishes a ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` (absolute,
as ``ros2_control`` and most drivers do; the default profile) every ``PERIOD`` s beside its
JSON ``<role>/status``: one ``DiagnosticStatus`` named after the node (``/dosc/plant``),
``hardware_id`` ``dosc_ros``, whose level follows the node's state and counts (ERROR:
diverged, stalled, a safe stop; WARN: a rejected message, a foreign publisher, a late or
missed sample, or a loop link without its peer while running; OK otherwise) and whose
values are the status' fields (state, sample ``k``, each rejection count, the real-time
figures: latency, late, missed).

It also logs one line when the node starts, when its run starts (the plant leaves
``waiting``; the controller and actuator answer their first sample) and when the run ends
(a final state), and says when a node started on its own stops after its run
(``linger_after_run``, see :func:`run_over`).
"""

from __future__ import annotations

import json
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

from .qos import default_qos

TOPIC = "/diagnostics"
#: Seconds between two diagnostic arrays (ROS' diagnostic_updater defaults to 1 Hz too).
PERIOD = 1.0
HARDWARE_ID = "dosc_ros"
ERROR_STATES = ("diverged", "stalled", "safe_stop")
#: Status figures (real time) that count samples gone wrong: any > 0 is a warning.
FAULT_FIGURES = ("late", "missed", "late_commands")
#: States that end a run (base.FINAL_STATES; repeated here to keep this module a leaf).
END_STATES = ("finished", "diverged", "stalled")


def level_of(body: dict) -> tuple[bytes, str]:
    """``(level, message)`` of a status body (the JSON of ``<role>/status``)."""
    state = body.get("state", "")
    rejected = {k: v for k, v in (body.get("counters") or {}).items() if v}
    faults = {k: body[k] for k in FAULT_FIGURES if isinstance(body.get(k), (int, float))
              and not isinstance(body.get(k), bool) and body[k] > 0}
    if state in ERROR_STATES:
        diagnosis = body.get("diagnosis")
        return DiagnosticStatus.ERROR, f"{state}" + (f": {diagnosis}" if diagnosis else "")
    warnings = []
    if rejected:
        warnings.append("rejected " + ", ".join(f"{k} {v}" for k, v in sorted(rejected.items())))
    if body.get("foreign_publishers"):
        warnings.append(f"{len(body['foreign_publishers'])} foreign publisher(s)")
    if faults:
        warnings.append(", ".join(f"{k} {v}" for k, v in faults.items()))
    if state == "running" and body.get("unmatched"):
        warnings.append("unmatched: " + "; ".join(body["unmatched"]))
    if warnings:
        return DiagnosticStatus.WARN, f"{state}; " + "; ".join(warnings)
    return DiagnosticStatus.OK, state


def key_values(body: dict) -> list[KeyValue]:
    """The status' fields as ``KeyValue`` strings: counters as ``rejected.<reason>``,
    lists as their count and JSON, nested mappings as JSON."""
    values = []
    for key in sorted(body):
        value = body[key]
        if key == "counters" and isinstance(value, dict):
            values += [KeyValue(key=f"rejected.{reason}", value=str(count))
                       for reason, count in sorted(value.items())]
        elif isinstance(value, (dict, list)):
            values.append(KeyValue(key=key, value=json.dumps(value, sort_keys=True)))
        else:
            values.append(KeyValue(key=key, value="" if value is None else str(value)))
    return values


def diagnostic_array(node, body: dict) -> DiagnosticArray:
    """The ``DiagnosticArray`` of ``node`` (a SuiteNode) for its status ``body``."""
    level, message = level_of(body)
    status = DiagnosticStatus(level=level, name=node.get_fully_qualified_name(),
                              message=message, hardware_id=HARDWARE_ID,
                              values=key_values(body))
    array = DiagnosticArray(status=[status])
    array.header.stamp = node.get_clock().now().to_msg()
    return array


class NodeHealth:
    """``/diagnostics`` and the start / run-start / run-end log lines of one SuiteNode.

    Built by :class:`dosc_ros.ros.base.SuiteNode`; :meth:`observe` is told each status the
    node publishes.
    """

    def __init__(self, node, period: float = PERIOD):
        self.node = node
        self.publisher = node.create_publisher(DiagnosticArray, TOPIC, default_qos())
        self.timer = node.create_timer(period, self.publish,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.run_started = False
        self.ended_at = None     # time.monotonic() of the run's end
        p = node.params
        steps = round(p["duration"] / p["dt"]) if p.get("duration") and p.get("dt") else "?"
        node.get_logger().info(
            f"started: {node.role} node {node.get_fully_qualified_name()}, {node.mode}, "
            f"{steps} samples of dt = {p.get('dt')} s, run id {node.run_id or '(none)'}; "
            f"health on {TOPIC} every {period:g} s")

    def body(self) -> dict:
        """The node's last status, with its current sample."""
        body = dict(self.node.last_status or {"node": self.node.role,
                                               "state": self.node.state})
        progress = self.node.current_progress()
        if body.get("state") not in END_STATES and progress is not None:
            body["k"] = progress
        return body

    def publish(self) -> None:
        self.publisher.publish(diagnostic_array(self.node, self.body()))

    def sample_seen(self, k: int) -> None:
        """Log the run's start at the first sample of it the node takes (a short run may
        end before the node publishes a status while running)."""
        if not self.run_started:
            self.run_started = True
            self.node.get_logger().info(f"run started (sample {k} as first seen)")

    def observe(self, body: dict) -> None:
        """Log the run's start and end, once each, from a status the node publishes."""
        state, k = body.get("state"), body.get("k")
        if not self.run_started and state == "running" and isinstance(k, int) and k >= 0:
            self.sample_seen(k)
        if self.ended_at is None and state in END_STATES:
            self.ended_at = time.monotonic()
            rejected = sum((body.get("counters") or {}).values())
            linger = self.node.params.get("linger_after_run", -1.0)
            after = (f"exits in {linger:g} s (linger_after_run)" if linger >= 0
                     else "stays until stopped (linger_after_run < 0)")
            self.node.get_logger().info(
                f"run ended: {state} at sample {k}, {rejected} message(s) rejected; {after}")
            self.publish()   # the final word on /diagnostics at once

    def run_over(self) -> bool:
        """Whether the run ended ``linger_after_run`` s ago (never if that is < 0)."""
        linger = self.node.params.get("linger_after_run", -1.0)
        return self.ended_at is not None and linger >= 0 \
            and time.monotonic() - self.ended_at >= linger
