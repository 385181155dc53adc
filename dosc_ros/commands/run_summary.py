"""summary.json of a run of the nodes, and the lines `run` and `record` say about it.

The fields beside :func:`~dosc_ros.core.simulator.summarise`'s: how the run ended, the
nodes' exit codes, the messages each node and the recorder refused (another run's among
them), and for a real-time run its latency and whether the loop stalled
(:func:`missed_quality`).
"""

from __future__ import annotations

from .external_plant import external_truth_reason


def missed_quality(params: dict, missed, steps: int, first_missed=None) -> tuple:
    """``(quality, note)`` of a real-time run: ``clean`` while the samples that missed their
    torque are within ``missed_tolerance`` of the run's, else ``degraded`` and one line."""
    tolerance = params.get("missed_tolerance", 0.001)
    if not missed or missed <= tolerance * steps:
        return "clean", None
    return "degraded", (f"{missed} of {steps} samples missed their torque (integrated with "
                        f"the held one; the first at sample {first_missed}), more than "
                        f"missed_tolerance {tolerance:g} of the samples "
                        f"({int(tolerance * steps)}): a stall of the loop")


def foreign_line(summary: dict) -> str | None:
    """One line on the messages and publishers of another run this run saw, else None."""
    counts = {role: (c or {}).get("foreign", 0) for role, c in summary["rejected"].items()}
    named = sorted({name for names in summary["foreign_publishers"].values()
                    for name in names or ()})
    parts = []
    if any(counts.values()):
        parts.append("refused messages of another run (" + ", ".join(
            f"{role} {n}" for role, n in counts.items() if n) + ")")
    seen = (summary.get("foreign_seen") or {}).get("total")
    if seen:
        parts.append(f"{seen} message(s) of another run on the loop topics, kept out of the "
                     "nodes' queues by the run-id filter")
    if named:
        parts.append(f"publishers not of this run: {'; '.join(named[:3])}"
                     + (f" and {len(named) - 3} more" if len(named) > 3 else ""))
    return "; ".join(parts) or None


def run_summary(outcome, params, example, namespace, env, codes, run_id=None) -> dict:
    """summary.json of a run that ended with ``outcome`` (the supervisor's), the node
    processes' exit ``codes``, ``env`` the nodes' environment (its ``ROS_DOMAIN_ID``)."""
    from ..core.simulator import summarise

    plant = outcome.plant_status or {}
    fields = {
        "example": example,
        "mode": params["mode"],
        "namespace": namespace,
        "ros_domain_id": int(env.get("ROS_DOMAIN_ID", "0") or 0),
        "outcome": outcome.state,
        "fault": outcome.fault,
        "node_exit_codes": codes,
        # A node whose status never came (an early Ctrl-C) has no counts to report: an
        # empty mapping, and the node listed under rejected_unreported (never a null).
        "rejected": {role: dict((status or {}).get("counters") or {})
                     for role, status in outcome.recorder_status.items()},
        "rejected_unreported": [role for role, status in outcome.recorder_status.items()
                                if not (status or {}).get("counters")],
        "run_id": run_id,
        "foreign_publishers": {role: (status or {}).get("foreign_publishers") or []
                               for role, status in outcome.recorder_status.items()},
    }
    if params.get("plant_interface") == "joint_state":   # the plant is the user's own
        for key in ("rejected", "foreign_publishers"):
            fields[key].pop("plant", None)
        fields["rejected_unreported"] = [r for r in fields["rejected_unreported"]
                                         if r != "plant"]
    fields["rejected"]["recorder"] = outcome.recorder_counters
    # Another run's loop messages DDS kept out of the nodes' queues (ros/run_filter.py).
    fields["foreign_seen"] = outcome.result.extras.get("foreign_seen")
    # A lock-step run cut short: its last samples received from one node only (NaN columns).
    fields["partial_rows"] = outcome.result.extras.get("partial_rows")
    fields["foreign_publishers"]["recorder"] = outcome.recorder_foreign_publishers
    controller = (outcome.recorder_status or {}).get("controller") or {}
    fields["live_changes"] = controller.get("live_changes", [])
    if params["mode"] == "realtime":
        for key in ("latency_median_s", "latency_p99_s", "latency_samples", "late", "missed",
                    "slip_windows", "slip_windows_dropped",
                    "loop_start_monotonic"):
            fields[key] = plant.get(key)
        fields["quality"], note = missed_quality(params, plant.get("missed"),
                                                 outcome.result.steps, plant.get("first_missed"))
        fields["quality_notes"] = [note] if note else []
        fields["controller_gaps"] = outcome.result.extras.get("controller_gaps")
        actuator = (outcome.recorder_status or {}).get("actuator") or {}
        for key in ("released_ahead", "late_commands"):   # as of its last status
            fields[key] = actuator.get(key)
    else:
        fields["repeats"] = plant.get("repeats")
    if params.get("plant_interface") == "joint_state":
        fields["plant_interface"] = "joint_state"
        fields["truth"] = {"available": False, "reason": external_truth_reason(params)}
    return summarise(outcome.result, params, **fields)
