"""The suite's QoS profiles, chosen per topic role (see ``docs/ros.md``).

- **loop** (state, command, torque in lock-step): RELIABLE, VOLATILE, KEEP_LAST
  ``LOOP_DEPTH``. Lock-step has at most a release-ahead window (``LOCKSTEP_WINDOW``,
  32) of the run's messages in flight per link, so the depth holds them with room to
  spare, and reliability means no sample is lost on the wire; VOLATILE because a late
  joiner must not replay old samples into a run. Other messages could still take places
  in a queue (a KEEP_LAST reader drops its oldest sample when full): with a run id each
  loop reader is content-filtered on it (``ros/run_filter.py``), so another run's
  messages from another DDS participant never enter it, however many; and a sample
  lost anyway (a flood from within the node's own participant, an rmw without content
  filters) is made good by the plant's retry after ``retry_period``
  (``RESEND_WINDOW`` in ``ros/messages.py``), each node taking each sample once.
- **realtime loop** (state, torque in real time): BEST_EFFORT, KEEP_LAST 1 for
  the state (the controller acts on the newest state; a stale one is
  worthless); the command keeps RELIABLE depth 10 since the actuator releases
  every command by its time stamp.
- **record** (estimates, internals, the plant's record
  ``plant/applied``): RELIABLE, TRANSIENT_LOCAL,
  KEEP_LAST ``RECORD_DEPTH`` (20 s at 1 kHz): a recorder that falls behind on a loaded
  machine still gets every sample (a reliable writer drops samples a slow reader has not
  acknowledged once its own history is full, so the writer's depth is what counts), and
  TRANSIENT_LOCAL because discovery is not symmetric: the recorder can see a
  writer before that writer has matched the recorder, and samples published in
  between would be lost to a volatile reader (seen on a loaded machine as a run
  whose first internals never reached the recorder). Volatile readers
  (``ros2 topic echo``, ``dosc-ros echo``, the loop's own subscriptions) get no
  replay of old samples; TRANSIENT_LOCAL ones get at most the writer's history.
  The plant's state writer had this profile while ``run``'s recorder read the state over
  DDS; it reads it from the plant's record file now (``ros/records.py``), so the state is
  a loop topic like the others, VOLATILE as the loop's reason above says.
- **status** (``*/status``): RELIABLE, TRANSIENT_LOCAL, KEEP_LAST 1, so a
  monitor that joins late still reads the last word of each node.
- **start** (``plant/start``, ``plant/start_run``): the default profile (RELIABLE, VOLATILE,
  KEEP_LAST 10), so ``ros2 topic pub --once /dosc/plant/start std_msgs/msg/Empty "{}"``
  starts a plant without a run id (a TRANSIENT_LOCAL reader refused that volatile writer).
  The supervisor sends its start (``plant/start_run``, the run id) only once the plant's
  reader is matched, and again while the plant still waits.

Every writer of the suite is compatible with a default-QoS reader (``ros2 topic echo``)
and every reader of the three nodes with a default-QoS writer (``ros2 topic pub``):
:func:`offered` makes the real-time loop's writers RELIABLE (a best-effort reader gets
best-effort delivery from them, so the loop is unchanged). The recorder's readers
(the plant's record, internals, statuses) are TRANSIENT_LOCAL by design (above): they take only
transient-local writers, as the nodes' are. ``test/test_qos_compatibility.py`` checks
all of it through rclpy's matching. :func:`writer_profiles` is the table of what every
writer offers (``docs/ros.md``, "QoS on the wire"); ``test/test_qos_table.py`` checks it
against the doc and against ``get_publishers_info_by_topic`` on a live suite.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

LOOP_DEPTH = 100
RECORD_DEPTH = 20000


class Policies(NamedTuple):
    """A QoS profile's policies as plain values (the rmw names, as ``ros2 topic info -v``
    prints them): what each role's profile is made of (:func:`as_profile`), and what a
    bag's metadata records without importing rclpy (the import loads the rcl libraries)."""

    history: str
    depth: int
    reliability: str
    durability: str


def loop_policies(mode: str = "lockstep") -> Policies:
    """State / torque links (:func:`loop_qos`)."""
    if mode == "realtime":
        return Policies("KEEP_LAST", 1, "BEST_EFFORT", "VOLATILE")
    return Policies("KEEP_LAST", LOOP_DEPTH, "RELIABLE", "VOLATILE")


def command_policies(mode: str = "lockstep") -> Policies:
    """The controller-to-actuator link: every command matters in both modes."""
    return Policies("KEEP_LAST", 10 if mode == "realtime" else LOOP_DEPTH, "RELIABLE",
                    "VOLATILE")


def record_policies() -> Policies:
    """Estimates, internals, the plant's record (and the recorder's loop subscriptions)."""
    return Policies("KEEP_LAST", RECORD_DEPTH, "RELIABLE", "TRANSIENT_LOCAL")


def status_policies() -> Policies:
    """Each node's last status word, kept for late joiners."""
    return Policies("KEEP_LAST", 1, "RELIABLE", "TRANSIENT_LOCAL")


def start_policies() -> Policies:
    """``plant/start``: the default profile (reader and writer)."""
    return Policies("KEEP_LAST", 10, "RELIABLE", "VOLATILE")


def default_policies() -> Policies:
    """The default profile (RELIABLE, VOLATILE, KEEP_LAST 10): ``/clock``, ``/diagnostics``."""
    return Policies("KEEP_LAST", 10, "RELIABLE", "VOLATILE")


def offered_policies(policies: Policies) -> Policies:
    """The writer's side of ``policies``: the same, but RELIABLE (:func:`offered`)."""
    return policies._replace(reliability="RELIABLE")


def as_profile(policies: Policies) -> QoSProfile:
    """The rclpy ``QoSProfile`` of ``policies``."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy[policies.history], depth=policies.depth,
                      reliability=ReliabilityPolicy[policies.reliability],
                      durability=DurabilityPolicy[policies.durability])


def loop_qos(mode: str = "lockstep") -> QoSProfile:
    """State / torque links."""
    return as_profile(loop_policies(mode))


def command_qos(mode: str = "lockstep") -> QoSProfile:
    """The controller-to-actuator link: every command matters in both modes."""
    return as_profile(command_policies(mode))


def record_qos() -> QoSProfile:
    """Estimates, internals, the plant's record (and the recorder's loop subscriptions)."""
    return as_profile(record_policies())


def status_qos() -> QoSProfile:
    """Each node's last status word, kept for late joiners."""
    return as_profile(status_policies())


def start_qos() -> QoSProfile:
    """``plant/start``: the default profile (reader and writer)."""
    return as_profile(start_policies())


def offered(profile: QoSProfile) -> QoSProfile:
    """The writer's side of ``profile``: the same, but RELIABLE.

    A reliable writer matches reliable and best-effort readers alike; to a
    best-effort reader it delivers best effort (it never waits for that reader).
    """
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return QoSProfile(history=profile.history, depth=profile.depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=profile.durability)


def default_qos() -> QoSProfile:
    """The default profile (RELIABLE, VOLATILE, KEEP_LAST 10): ``/clock``, ``/diagnostics``."""
    return as_profile(default_policies())


#: Writer of each topic (relative to the suite's namespace unless absolute) and its role.
WRITERS = {
    "plant/state": ("plant", "loop"),
    "plant/applied": ("plant", "record"),
    "/clock": ("plant", "default"),
    "controller/command": ("controller", "command"),
    "controller/estimates": ("controller", "record"),
    "controller/internals": ("controller", "record"),
    "actuator/torque": ("actuator", "loop"),
    "plant/status": ("plant", "status"),
    "actuator/status": ("actuator", "status"),
    "controller/status": ("controller", "status"),
    "plant/start": ("a user; `run`'s recorder without a run id", "start"),
    "plant/start_run": ("`run`'s recorder", "start"),
    "/diagnostics": ("plant, actuator, controller", "default"),
}

#: The writers of ``plant_interface: joint_state`` only (an external plant's suite).
JOINT_STATE_WRITERS = {
    "effort_controller/commands": ("actuator (joint_state)", "command"),
    "controller/state": ("controller (joint_state)", "record"),
}


def writer_profiles(mode: str = "lockstep", writers=None) -> dict[str, QoSProfile]:
    """Topic (as in :data:`WRITERS`, or ``writers``) -> the QoS its writer offers in
    ``mode``."""
    by_role = {"loop": offered(loop_qos(mode)), "command": command_qos(mode),
               "record": record_qos(), "status": status_qos(), "start": start_qos(),
               "default": default_qos()}
    return {topic: by_role[role]
            for topic, (_, role) in (WRITERS if writers is None else writers).items()}


def describe(profile: QoSProfile) -> str:
    """``RELIABLE, VOLATILE, KEEP_LAST 100`` (as ``ros2 topic info -v`` names them)."""
    return (f"{profile.reliability.name}, {profile.durability.name}, "
            f"{profile.history.name} {profile.depth}")


def qos_table() -> str:
    """The markdown table of every writer's QoS in both modes (``docs/ros.md``)."""
    every = {**WRITERS, **JOINT_STATE_WRITERS}
    lockstep, realtime = writer_profiles("lockstep", every), writer_profiles("realtime", every)
    lines = ["| topic | writer | role | lock-step | real time |", "|---|---|---|---|---|"]
    for topic, (writer, role) in every.items():
        lines.append(f"| `{topic}` | {writer} | {role} | {describe(lockstep[topic])} | "
                     f"{describe(realtime[topic])} |")
    return "\n".join(lines)
