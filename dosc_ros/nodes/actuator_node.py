"""The actuator node: the dead-zone and the input delay between controller and plant.

Takes ``controller/command`` (k, t, v), records ``D(v)`` at the command's
time stamp ``t_k`` and releases ``D(v(t_k - tau(t_k)))`` on
``actuator/torque`` as (k, t, u): the plant needs nothing else (the observer's
ground truth is computed from the record, off the loop). In lock-step a
repeat of the last command is answered with the torques released since it, from
the cache (the plant's retry makes a lost torque good that way), and a
command for any other sample but the next is refused; in real time any newer
command is taken (release by time stamp).

Release ahead (lock-step): command j fixes the torque of every sample whose
release time lies before t_j, so the actuator releases those up to sample
j + ``window`` (``LOCKSTEP_WINDOW``, 32) at once; the plant steps on them
without waiting for the controller. With tau < dt no torque is fixed before
its command: one torque a command (the ring).

Release ahead (real time): a torque whose release time ``t_k - tau(t_k)``
is already covered by the recorded commands cannot change any more, so the
actuator releases it without waiting for command k: on ``plant/state`` k it
releases the torques of samples k .. k + ``TORQUE_LOOKAHEAD`` (64) that are
covered. With a delay
longer than the loop's latency the plant then holds its next torque before
it publishes the next state, so its deadline waits neither for the
controller nor for a hop through this node. A command for a sample whose
torque is out already is recorded for later torques (``late_commands``: one
for a sample the plant is already past). With a delay shorter than the
latency (tau = 0) each torque still waits for its command.

Watchdog (real time): the actuator also listens to ``plant/state``. When no
command has come for ``watchdog_timeout`` seconds (wall clock, counted from
the later of the last command and the first state), it enters a safe stop:
it logs it, publishes the status ``safe_stop`` and answers each new state k
with a zero torque for k (the plant would otherwise hold the last torque
for ever). The first command newer than the last accepted one ends the
safe stop (status ``running``), even for a sample already answered with zero
(the plant takes the newer torque for its current sample): a restarted
controller picks up without restarting the actuator. The delay line is
re-initialised then, so nothing commanded before the stop is ever released
after it (the restarted controller's own delay record starts empty too).
Lock-step
needs no watchdog: the plant does not advance without its torque, and its
own silence watchdog reports the stall.

External plant (``plant_interface: joint_state``): each torque also goes to the plant as
a forward command, ``std_msgs/Float64MultiArray`` ``data = [u]`` on
``effort_controller/commands``, labelled ``k=<k>`` (``dosc_ros/ros/joint_state.py``), once
per sample; ``actuator/torque`` still carries it for the record, and with ``record_dir``
the actuator records (k, t, u). No torque is released ahead (a ros2_control plant applies
the newest command it gets): in lock-step each torque waits for its command (the ring),
in real time each state is answered through its command. The actuator reads
``joint_states`` too: in real time for the watchdog; in lock-step to check that the plant
steps on command: a state k + 1 before the torque of sample k went out means it does not,
and the actuator says so in one line (status ``refused``).
"""

from __future__ import annotations

import sys
import time

from std_msgs.msg import Float64MultiArray

from ..core.actuator import Actuator
from ..core.builders import make_deadzone_from_params, make_delay_from_params
from ..core.simulator import sample_count, sample_time
from ..ros.base import FINAL_STATES, SuiteNode
from ..ros.node_main import run_node
from ..ros.joint_state import COMMAND_LABEL, JOINT_STATE_TOPICS, StampSampler, stamp_ns
from ..ros.messages import (COMMAND_FIELDS, LOCKSTEP_WINDOW, TOPICS, TORQUE_FIELDS,
                            TORQUE_LOOKAHEAD, MessageError, doubles, sample_index)
from ..ros.records import BAG_BATCH, SENT_TORQUE_RECORD, TORQUE_RECORD, RecordWriter


class ActuatorNode(SuiteNode):
    """The actuator node (see the module docstring).

    Lifecycle (:mod:`dosc_ros.ros.managed`): configure builds the dead-zone, the delay line
    and the topics; activate answers commands (status ``running``); deactivate is a safe
    stop: a zero torque for the plant's next sample (real time: for each sample from the
    plant's newest state through those released ahead; an external plant gets it as its
    forward command too), then no more torques (status ``stopped``).
    """

    RECORDS = ("record", "sent_record")

    def __init__(self, params: dict | None = None, **kwargs):
        super().__init__("actuator", params, **kwargs)

    def configure(self) -> None:
        p = self.params
        self.deadzone = make_deadzone_from_params(p)
        self.actuator = Actuator(self.deadzone, make_delay_from_params(p))
        self.dt = p["dt"]
        self.last_k = -1
        self.last_sample = sample_count(p["duration"], self.dt) - 1   # then "finished"
        self.last_command_at = None   # monotonic time of the last accepted command (watchdog)
        self.watchdog_timeout = p["watchdog_timeout"]
        self.first_state_at = None    # monotonic time of the first plant state (watchdog)
        self.safe_stopped = False
        self.safe_stops = 0           # how many times the watchdog tripped
        self.tripped_silence = None   # seconds without a command the last trip saw
        self.zero_torques = 0         # zero torques released in safe stops
        self.zero_k = -1              # the newest sample answered with a zero torque
        self.released_k = -1          # the newest sample whose torque was published
        self._released_u = {}         # k -> u of the recent torques released ahead
        self.state_k = -1             # real time: the newest plant state seen
        self.last_v = 0.0             # the newest accepted command
        self.released_ahead = 0       # real time: torques released before their command
        self.late_commands = 0        # real time: commands for a sample the plant is past
        self._torque_msg = self.array_message(TORQUE_FIELDS)
        self._torque_encoder = self.array_encoder(TORQUE_FIELDS)
        self._command_size = len(COMMAND_FIELDS)
        self.torque_pub = self.create_publisher(Float64MultiArray, TOPICS["torque"],
                                                self.writer_profile("loop"))
        # Every torque as published, for the run's bag (ros/records.py).
        self.sent_record = None
        if p["record_dir"]:
            self.sent_record = RecordWriter(p["record_dir"], SENT_TORQUE_RECORD, BAG_BATCH)
            self.sent_record.open(TORQUE_FIELDS)
        self.command_sub = self.array_subscription(TOPICS["command"], self.on_command,
                                                   self.profile("command"))
        # Lock-step: how far ahead of the newest command a torque may go (the reader queues
        # must hold a window's messages: half their depth at most).
        depth = min(self.profile("loop").depth, self.profile("command").depth)
        self.external = p["plant_interface"] == "joint_state"
        self.window = 0 if self.mode == "realtime" or not p["release_ahead"] \
            or self.external else max(0, min(LOCKSTEP_WINDOW, depth // 2 - 1))
        self.state_sub = None
        self.record = None
        if self.external:
            self._init_forward_command(p)
        elif self.mode == "realtime":
            self.state_sub = self.array_subscription(TOPICS["state"], self.on_state,
                                                     self.profile("loop"))

    def activate(self) -> None:
        # A run that ended (deactivated, refused) does not start again: cleanup, configure.
        if self.state == "ready":
            self.publish_status("running", k=-1)

    def deactivate(self) -> None:
        """Safe stop: zero torque for the samples the plant may still apply, then none."""
        if self.state in FINAL_STATES:
            return
        started = max(self.progress(), self.state_k) >= 0
        if started:
            first = self.state_k if self.mode == "realtime" and self.state_k >= 0 \
                else self.progress() + 1
            last = min(max(first, self.released_k), self.last_sample)
            out = self._torque_msg.data
            for k in range(first, last + 1):
                out[0] = k
                out[1] = sample_time(k, self.dt)
                out[2] = 0.0
                self.zero_torques += 1
                self._publish_torque_message()
            self.get_logger().warning(
                f"deactivated (lifecycle): safe stop, zero torque for samples {first}.."
                f"{last}, no torque after")
        self.publish_status("stopped", k=self.progress(), zero_torques=self.zero_torques)

    def _init_forward_command(self, p: dict) -> None:
        """``plant_interface: joint_state``: the forward command to the plant, its states."""
        from sensor_msgs.msg import JointState
        from std_msgs.msg import MultiArrayDimension

        self.forwarded_k = -1   # the newest sample whose forward command went out
        self.refusal = None     # lock-step: why the plant does not step on command
        self.sampler = StampSampler(self.dt, self.mode)
        self._forward_msg = Float64MultiArray()
        self._forward_dim = MultiArrayDimension(label="", size=1, stride=1)
        self._forward_msg.layout.dim = [self._forward_dim]
        self.forward_pub = self.create_publisher(
            Float64MultiArray, JOINT_STATE_TOPICS["forward_command"],
            self.writer_profile("command"))
        state_qos = self.profile("loop")
        self.state_sub = self.create_subscription(
            JointState, JOINT_STATE_TOPICS["joint_states"], self.on_joint_state, state_qos)
        if p["record_dir"]:
            self.record = RecordWriter(p["record_dir"], TORQUE_RECORD)
            self.record.open(["k", "t", "u"])

    def own_links(self) -> list:
        if self.external:   # actuator/torque is for the record only: no reader needed
            return [(self.command_sub, 1), (self.forward_pub, 1), (self.state_sub, 1)]
        links = [(self.command_sub, 1), (self.torque_pub, 1)]
        return links + ([(self.state_sub, 1)] if self.state_sub is not None else [])

    def progress(self) -> int:
        """The newest sample answered with a torque (-1 before the first)."""
        return max(self.last_k, self.zero_k, self.released_k)

    def status_figures(self) -> dict:
        if self.mode != "realtime":
            return {}
        return {"released_ahead": self.released_ahead, "late_commands": self.late_commands}

    def on_command(self, msg) -> None:
        if self.lifecycle != "active":
            self.reject_not_running(f"{TOPICS['command']}: a command while {self.lifecycle}")
            return
        data = msg.data
        k = self.read_sample(data, self._command_size, TOPICS["command"], msg)
        if k is not None and k > self.last_sample:
            self.reject("index", f"command for sample {k}, outside the run "
                                 f"(0..{self.last_sample})")
            return
        if k is None or not self.stamped_at_sample(k, data[1], "command") \
                or not self.next_in_sequence(k, "command", self._answer_repeat):
            return
        t = sample_time(k, self.dt)
        v = data[2]
        if self.safe_stopped:
            self.safe_stopped = False
            self.get_logger().warning(f"commands resumed at sample {k}: safe stop ended")
            self.actuator.reset()
            self.released_k = -1   # the plant takes the newer torque for its current sample
            self._released_u.clear()
            self.publish_status("running", k=k, safe_stops=self.safe_stops)
        self.last_k = k
        self.last_v = v
        self.last_command_at = time.monotonic()
        if self.mode != "realtime":
            self._lockstep_release(k, t, v)
            return
        if k <= self.released_k:
            # Real time, its torque is out already (released ahead): keep the command for
            # later releases.
            self.actuator.record(t, v)
            if k < self.state_k:
                self.late_commands += 1   # the plant is past it
            self._say_finished(k)
            return
        self._publish_torque(k, t, self.actuator.apply(t, v))

    def _lockstep_release(self, j: int, t_j: float, v: float) -> None:
        """Lock-step, command j: record it, then release every torque it fixes, up to
        sample j + ``window`` (in order; torque j is always fixed by now).

        The values are ``simulate``'s: a torque released ahead is one no later command
        can change (:meth:`~dosc_ros.core.actuator.Actuator.release_if_known`). A
        command that fixes no new torque (its own went out ahead) sends nothing.
        """
        self.actuator.record(t_j, v)
        released = self._released_u
        for old in [k for k in released if k < j]:
            del released[old]   # a repeat of command j asks for torques j.. only
        next_time = sample_time(j + 1, self.dt)
        for k in range(self.released_k + 1, min(j + self.window, self.last_sample) + 1):
            t = sample_time(k, self.dt)
            u = self.actuator.release(t) if k == j else self.actuator.release_if_known(
                t, next_time)
            if u is None:
                break   # a later sample's release time is later still
            released[k] = u
            self._publish_torque(k, t, u)
        self._say_finished(j)

    def _answer_repeat(self) -> None:
        """A repeat of the last command: lock-step resends the torques released since it,
        its own sample's first (from the cache: the plant may have lost any of them and
        takes each sample's once); real time the torque message as it stands."""
        k = self.last_k
        if self.mode != "realtime" and k in self._released_u:
            for j in sorted(self._released_u):
                self._publish_torque(j, sample_time(j, self.dt), self._released_u[j])
        else:
            self._publish_torque_message()

    def _publish_torque(self, k: int, t: float, u: float) -> None:
        out = self._torque_msg.data
        out[0] = k
        out[1] = t
        out[2] = u
        self.released_k = max(self.released_k, k)
        self._publish_torque_message()
        if self.mode == "realtime":
            self._say_finished(k)

    def _say_finished(self, done: int) -> None:
        """``finished`` once sample ``done`` is the last (lock-step: the last command passed
        on; real time: the last torque out)."""
        if done >= self.last_sample and self.state == "running":
            self.publish_status("finished", **{**self._status_fields, "k": done})

    def _publish_torque_message(self) -> None:
        """Publish the torque message as it stands (also a repeat's answer, from the cache)."""
        if self.sent_record is not None:   # stamped just before it goes out
            self.sent_record.write(self._torque_msg.data)
        self.torque_pub.publish(self._torque_encoder.encode(self._torque_msg.data))
        if self.external:
            self._forward()

    def _forward(self) -> None:
        """An external plant: the torque message's u as a forward command, labelled with its
        sample; recorded once per sample (a repeat's answer goes again, from the cache)."""
        data = self._torque_msg.data
        k = int(data[0])
        self._forward_dim.label = COMMAND_LABEL.format(k=k)
        self._forward_msg.data = doubles([data[2]])
        self.forward_pub.publish(self._forward_msg)
        if k > self.forwarded_k:
            self.forwarded_k = k
            if self.record is not None:
                self.record.write(doubles([data[0], data[1], data[2]]))

    def on_joint_state(self, msg) -> None:
        """An external plant's state: lock-step, check that it steps on command; real
        time, the watchdog (a state the stamp does not place is left to the controller,
        which counts it)."""
        if self.refusal is not None or self.lifecycle != "active":
            return
        try:
            k = self.sampler.sample(stamp_ns(msg))
            self.health.sample_seen(k)
        except MessageError:
            return   # the controller refuses it and says why
        if k > self.last_sample:
            self.reject("index", f"{self.state_sub.topic_name}: state for sample {k}, outside "
                                 f"the run (0..{self.last_sample})")
            return
        if self.mode != "realtime":
            if k > self.forwarded_k + 1:
                self.refusal = (
                    f"lock-step needs a plant that steps on command: state k = {k} came "
                    f"before the command for sample {k - 1} (the newest sent was "
                    f"{self.forwarded_k}); run --mode realtime, or see "
                    "docs/own-plant.md")
                self.get_logger().error(self.refusal)
                self.publish_status("refused", k=self.forwarded_k, diagnosis=self.refusal)
            return
        self._watch(k)

    def _release_ahead(self, k: int) -> bool:
        """Real time: publish sample k's torque now if no command to come can change it.

        Returns whether sample k's torque is out (now or before).
        """
        if k <= self.released_k:
            return True
        t = sample_time(k, self.dt)
        u = self.actuator.release_if_known(t, sample_time(self.last_k + 1, self.dt))
        if u is None:
            return False
        self.released_ahead += 1
        released = self._released_u
        released[k] = u
        for old in [j for j in released if j < k - 2 * TORQUE_LOOKAHEAD]:
            del released[old]
        self._publish_torque(k, t, u)
        return True

    # -- the watchdog (real time) ---------------------------------------------------
    def on_state(self, msg) -> None:
        """Check the command watchdog; in a safe stop answer a new state with zero torque."""
        data = msg.data
        if self.lifecycle != "active" or not self.of_own_run(msg, TOPICS["state"]):
            return   # not active, or another run's state (counted foreign)
        if len(data) < 2:
            return   # the controller counts malformed states; the watchdog only needs k
        try:
            k = sample_index(data[0], TOPICS["state"])
        except MessageError:
            return
        if k > self.last_sample:
            self.reject("index", f"state for sample {k}, outside the run "
                                 f"(0..{self.last_sample})")
            return
        self._watch(k)

    def _watch(self, k: int) -> None:
        """Plant state k (real time): the watchdog, and the torques it lets out ahead."""
        now = time.monotonic()
        self.state_k = max(self.state_k, k)
        if self.first_state_at is None:
            self.first_state_at = now
        if not self.safe_stopped:
            since = max(self.first_state_at, self.last_command_at or self.first_state_at)
            if now - since <= self.watchdog_timeout:
                if self.external:
                    return   # it applies the newest command it has: no torque goes ahead
                for ahead in range(k, min(k + TORQUE_LOOKAHEAD, self.last_sample) + 1):
                    if not self._release_ahead(ahead):
                        break   # a later sample's release time is later still
                return
            self.safe_stopped = True
            self.safe_stops += 1
            self.tripped_silence = now - since
            self.get_logger().error(
                f"no command for {now - since:.3g} s (watchdog_timeout "
                f"{self.watchdog_timeout:g} s) at sample {k}: safe stop, releasing zero torque")
            self.publish_status("safe_stop", k=k, safe_stops=self.safe_stops)
        if k <= max(self.last_k, self.zero_k):
            return   # answered already (or older than a released torque)
        t = sample_time(k, self.dt)
        self.zero_k = k
        self.zero_torques += 1
        out = self._torque_msg.data
        out[0] = k
        out[1] = t
        out[2] = 0.0
        self._publish_torque_message()


def main(argv=None) -> int:
    """``actuator_node [--ros-args ...]``."""
    return run_node(ActuatorNode, argv)


if __name__ == "__main__":
    sys.exit(main())
