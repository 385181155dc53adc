"""The controller node: the DSC, the observers and the auxiliary system over ROS 2.

Takes ``plant/state`` (k, t, x), answers with ``controller/command`` (k, t,
v), then publishes ``controller/estimates`` (D_hat; only while it has a reader) and
``controller/internals`` (z, mu, ||W||, the virtual controls and the
method's extras). In lock-step the controller integrates its own states
right after publishing the command (the same ``command`` / ``advance`` order
as the offline simulator, while the actuator and plant work); a repeated
state is answered from the cache and a state for any sample but the next is
refused. In real time it acts on the newest state: the states are
integrated over the time since the last command just before the next one.
A controller that takes the applied torque (``wants_applied_input``: the
predictor with ``applied_input: measured``) is integrated just before the
next command in lock-step too, with the torque that state reports the plant
applied (the simulator gives it the same value); in a real-time gap of
several samples that torque (the last sample's) stands for the whole gap.

External plant (``plant_interface: joint_state``): the state comes from
``sensor_msgs/JointState`` on ``joint_states`` (the joint ``joint_state.joint``, its
``joint_state.fields`` times ``joint_state.scales``; ``dosc_ros/ros/joint_state.py``), the
sample index from its stamp (lock-step: ``k dt`` exactly; real time: samples of dt since
the first state). A message without the joint, with arrays of the wrong length or a
non-finite value is refused and counted (``joint_state``), naming what was wrong. In
lock-step a stamp that is not ``k dt`` or a state that skips a sample means the plant does
not step on the suite's commands: the controller says so in one line (status ``refused``)
and answers no more. The state it took goes out on ``controller/state`` (k, t, x) and, with
``record_dir``, to its record, for the run's trajectory (the plant has no record of ours).

Live tuning: the gains (``live`` in the schema) may be set through the
standard parameter services; a change is validated as a whole parameter set
and tried on a copy of the controller in the on-set callback (refused with
the reason otherwise) and applied at the next sample boundary.
"""

from __future__ import annotations

import copy
import math
import sys

from rcl_interfaces.msg import SetParametersResult
from std_msgs.msg import Float64MultiArray

from ..core.builders import make_controller_from_params
from ..core.parameters import SPEC_BY_NAME, ConfigError, validate
from ..core.simulator import sample_count, sample_time
from ..ros.base import FINAL_STATES, SuiteNode
from ..ros.node_main import run_node
from ..ros.joint_state import JOINT_STATE_TOPICS, JointStateMap, StampSampler, stamp_ns
from ..ros.messages import (COMMAND_FIELDS, RESEND_WINDOW, TOPICS, MessageError, doubles,
                            estimate_fields, flatten_extras, internals_fields, numbered,
                            state_fields)
from ..ros.parameters import suite_changes
from ..ros.records import (BAG_BATCH, COMMAND_RECORD, ESTIMATES_RECORD, INTERNALS_RECORD,
                           SEEN_STATE_RECORD, RecordWriter)


class ControllerNode(SuiteNode):
    """The controller node (see the module docstring).

    Parameters
    ----------
    params : dict, optional
        Injected parameter values.
    controller : object, optional
        A controller object replacing ``make_controller_from_params(params)``.
    **kwargs
        See :class:`dosc_ros.ros.base.SuiteNode`.

    Lifecycle (:mod:`dosc_ros.ros.managed`): configure builds the controller and the topics;
    activate answers states (status ``running``); deactivate stops commanding (status
    ``stopped``: a state that comes is refused, ``after_end``).
    """

    RECORDS = ("record", "seen_record", "command_record", "estimates_record")

    def __init__(self, params: dict | None = None, controller=None, **kwargs):
        self._given_controller = controller
        super().__init__("controller", params, **kwargs)

    def configure(self) -> None:
        p = self.params
        self.controller = self._given_controller if self._given_controller is not None \
            else make_controller_from_params(p)
        self.n = p["n"]
        self.dt = p["dt"]
        self.last_k = -1
        self.last_sample = sample_count(p["duration"], self.dt) - 1   # then "finished"
        self.applied_changes = []   # (k, {name: value}) of live changes, in order
        self._pending = None
        self._deferred_advance = False
        self._state_size = len(state_fields(self.n))
        # It takes the torque the plant reports it applied (plant/state's last field).
        self._measured = bool(getattr(self.controller, "wants_applied_input", False))
        self._command_msg = self.array_message(COMMAND_FIELDS)
        self._command_encoder = self.array_encoder(COMMAND_FIELDS)
        self._sent_commands = {}   # lock-step: k -> the command sent, the last RESEND_WINDOW
        self._estimates_msg = self.array_message(estimate_fields(self.n))
        self._internals_msg = None
        self._internals_encoder = None
        self._internals_keys = None
        self.command_pub = self.create_publisher(Float64MultiArray, TOPICS["command"],
                                                 self.profile("command"))
        self.estimates_pub = self.create_publisher(Float64MultiArray, TOPICS["estimates"],
                                                   self.profile("record"))
        self.internals_pub = self.create_publisher(Float64MultiArray, TOPICS["internals"],
                                                   self.profile("record"))
        # The record goes to run's recorder through a file (ros/records.py), not over DDS;
        # opened at the first sample, whose extras fix the layout.
        self.record = RecordWriter(p["record_dir"], INTERNALS_RECORD) \
            if p["record_dir"] else None
        # What went out on command and estimates, for the run's bag (ros/records.py).
        self.command_record = self.estimates_record = None
        if p["record_dir"]:
            self.command_record = RecordWriter(p["record_dir"], COMMAND_RECORD, BAG_BATCH)
            self.command_record.open(COMMAND_FIELDS)
            self.estimates_record = RecordWriter(p["record_dir"], ESTIMATES_RECORD, BAG_BATCH)
            self.estimates_record.open(estimate_fields(self.n))
        state_qos = self.profile("loop")
        if self.mode == "realtime" and "loop" not in self.qos_overrides:
            state_qos.depth = p["state_queue_depth"]   # a reader-side queue (best effort)
        self.external = p["plant_interface"] == "joint_state"
        self.seen_record = None
        if self.external:
            self._init_joint_state(p, state_qos)
        else:
            self.state_sub = self.array_subscription(TOPICS["state"], self.on_state,
                                                     state_qos)
        self.add_on_set_parameters_callback(self.check_parameters)
        self.add_post_set_parameters_callback(self.accept_parameters)

    def release(self) -> None:
        self.remove_on_set_parameters_callback(self.check_parameters)
        self.remove_post_set_parameters_callback(self.accept_parameters)

    def activate(self) -> None:
        # A run that ended (deactivated, refused) does not start again: cleanup, configure.
        if self.state == "ready":
            self.publish_status("running", k=-1)

    def deactivate(self) -> None:
        if self.state not in FINAL_STATES:
            self.get_logger().warning(f"deactivated (lifecycle) after sample {self.last_k}: "
                                      "no more commands")
            self.state = "stopped"

    def _init_joint_state(self, p: dict, state_qos) -> None:
        """``plant_interface: joint_state``: the state from ``sensor_msgs/JointState``."""
        from sensor_msgs.msg import JointState

        if self._measured:
            raise ConfigError("predictor.applied_input", "measured takes the torque the "
                              "suite's plant reports on plant/state; with plant_interface: "
                              "joint_state set it to committed")
        self.joint_map = JointStateMap(p["joint_state.joint"], p["joint_state.fields"],
                                       p["joint_state.scales"])
        self.sampler = StampSampler(self.dt, self.mode)
        self.refusal = None   # lock-step: why the plant does not step on command
        self._extra = None    # the newest joint_states/extra values
        self.state_sub = self.create_subscription(
            JointState, JOINT_STATE_TOPICS["joint_states"], self.on_joint_state, state_qos)
        self.extra_sub = None
        if self.joint_map.needs_extra:
            self.extra_sub = self.create_subscription(
                Float64MultiArray, JOINT_STATE_TOPICS["extra"], self.on_extra, state_qos)
        seen = ["k", "t"] + numbered("x", self.n)
        self._seen_encoder = self.array_encoder(seen)
        self.seen_pub = self.create_publisher(Float64MultiArray,
                                              JOINT_STATE_TOPICS["seen_state"],
                                              self.profile("record"))
        if p["record_dir"]:
            self.seen_record = RecordWriter(p["record_dir"], SEEN_STATE_RECORD)
            self.seen_record.open(seen)

    def own_links(self) -> list:
        links = [(self.state_sub, 1), (self.command_pub, 1)]
        return links + ([(self.extra_sub, 1)] if getattr(self, "extra_sub", None) else [])

    def unmatched_links(self) -> list[str]:
        """As :meth:`SuiteNode.unmatched_links`; an external plant's topic says what it
        waits for (``waiting for sensor_msgs/JointState on /dosc/joint_states (joint
        'arm')``)."""
        missing = super().unmatched_links()
        if self.external and self.state_sub.get_publisher_count() < 1:
            missing = [line for line in missing
                       if not line.startswith(self.state_sub.topic_name + " ")]
            missing.insert(0, self.awaiting())
        return missing

    def awaiting(self) -> str:
        """What an external plant's controller waits for, in words."""
        return (f"waiting for sensor_msgs/JointState on {self.state_sub.topic_name} "
                f"({self.joint_map.describe()})")

    def status_figures(self) -> dict:
        if not self.external:
            return {}
        return {"state_topic": self.state_sub.topic_name, "awaiting": self.awaiting()}

    def progress(self) -> int:
        """The newest state answered (-1 before the first)."""
        return self.last_k

    # -- live parameters ----------------------------------------------------------
    def check_parameters(self, parameters) -> SetParametersResult:
        """On-set: refuse a change that breaks a rule or that the controller cannot apply."""
        changes = suite_changes(parameters)
        if not changes:
            return SetParametersResult(successful=True)   # rclpy's own (use_sim_time)
        for name in changes:
            spec = SPEC_BY_NAME.get(name)
            if spec is not None and not spec.live:
                return SetParametersResult(successful=False,
                                           reason=f"{name}: cannot change while running")
        candidate = {**self.params, **(self._pending or {}), **changes}
        try:
            candidate = validate(candidate)
            copy.deepcopy(self.controller).set_parameters(candidate)
        except (ConfigError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def accept_parameters(self, parameters) -> None:
        """Post-set: queue the accepted change for the next sample boundary."""
        changes = suite_changes(parameters)
        if changes:
            self._pending = {**(self._pending or {}), **changes}

    def _apply_pending(self, k: int) -> None:
        changes, self._pending = self._pending, None
        self.params = validate({**self.params, **changes})
        self.controller.set_parameters(self.params)
        self.applied_changes.append((k, changes))
        self.get_logger().info(f"applied {sorted(changes)} from sample {k}")
        self.publish_status("running", k=k, live_changes=[
            {"k": at, "changes": change} for at, change in self.applied_changes])

    # -- the loop -----------------------------------------------------------------
    def on_state(self, msg) -> None:
        data = msg.data
        k = self.read_sample(data, self._state_size, TOPICS["state"], msg)
        if k is None or not self._in_run(k):
            return
        if not self.stamped_at_sample(k, data[1], "state") or not self.next_in_sequence(
                k, "state", self._publish_command, self._answer_older):
            return
        self._answer(k, data[2:-1], data[-1])

    def _in_run(self, k: int) -> bool:
        """Whether state k may be answered: a sample of the run (0..N-1) while running."""
        if k > self.last_sample:
            self.reject("index", f"state for sample {k}, outside the run "
                                 f"(0..{self.last_sample})")
            if self.mode == "realtime" and self.state == "running" and self.last_k >= 0:
                # The plant's clock is past the run (its last sample fell between two
                # answered states): the run is over.
                self.publish_status("finished", **{**self._status_fields, "k": self.last_k})
            return False
        if self.lifecycle != "active" or self.state not in ("running", "finished"):
            # (a repeat of the last is answered once finished, while active)
            self.reject_not_running(f"state for sample {k} while {self.state} "
                                    f"({self.lifecycle})")
            return False
        return True

    # -- an external plant (plant_interface: joint_state) --------------------------
    def on_extra(self, msg) -> None:
        """``joint_states/extra``: the higher states of the next JointState."""
        self._extra = list(msg.data)

    def on_joint_state(self, msg) -> None:
        topic = self.state_sub.topic_name
        if self.lifecycle != "active":
            self.reject_not_running(f"{topic}: a state while {self.lifecycle}")
            return
        if self.refusal is not None:
            self.reject("after_end", f"{topic}: state refused: {self.refusal}")
            return
        try:
            x = self.joint_map.read(msg, topic, self._extra)
            k = self.sampler.sample(stamp_ns(msg))
            self.health.sample_seen(k)
        except MessageError as exc:
            if self.mode != "realtime" and "sample time" in str(exc):
                self._refuse_lockstep(f"the state's {exc}")
            else:
                self.reject("joint_state", exc)
            return
        if not self._in_run(k):
            return
        if self.mode != "realtime" and k > self.last_k + 1:
            self._refuse_lockstep(f"state k = {k} came after state {self.last_k} with no "
                                  f"command in between for sample {self.last_k + 1}")
            return
        if not self.next_in_sequence(k, "state", self._publish_command):
            return
        row = doubles([k, sample_time(k, self.dt), *x])
        self.seen_pub.publish(self._seen_encoder.encode(row))
        if self.seen_record is not None:
            self.seen_record.write(row)
        self._answer(k, x, None)

    def _refuse_lockstep(self, why: str) -> None:
        """Lock-step with a plant that does not step on command: say it once, answer no more."""
        self.refusal = (f"lock-step needs a plant that steps on command (stamp k * dt, one "
                        f"state per command): {why}; run --mode realtime, or see "
                        "docs/own-plant.md")
        self.diagnosis = self.refusal
        self.get_logger().error(self.refusal)
        self.publish_status("refused", k=self.last_k, diagnosis=self.refusal)

    def _answer(self, k: int, x, applied) -> None:
        """Command sample k from state x (``applied``: the torque the plant reports)."""
        data_applied = applied
        t = sample_time(k, self.dt)
        controller = self.controller
        if self._deferred_advance:
            if self._measured:
                controller.advance((k - self.last_k) * self.dt, applied_input=data_applied)
            else:
                controller.advance((k - self.last_k) * self.dt)
            self._deferred_advance = False
        if self._pending:
            self._apply_pending(k)
        try:
            out = controller.command(t, x)
            failure = None
        except ArithmeticError as exc:   # as the simulator: an overflow is a divergence
            out, failure = None, f"controller computation overflowed at t = {t:g} ({exc})"
        if failure is None and not (math.isfinite(out.v) and controller.state_is_finite()):
            failure = f"controller command v is not finite at t = {t:g}"
        if failure is not None:
            self.diagnosis = failure
            self.get_logger().error(self.diagnosis)
            self.publish_status("diverged", k=k, diverged_at=t, diagnosis=self.diagnosis)
            return
        self.last_k = k
        cmd = self._command_msg.data
        cmd[0] = k
        cmd[1] = t
        cmd[2] = out.v
        raw = self._command_encoder.encode(cmd)
        self._send_command(raw, cmd)
        if self.mode != "realtime":   # kept to answer the plant's re-sent states
            self._sent_commands[k] = (raw, doubles((k, t, out.v)))
            self._sent_commands.pop(k - RESEND_WINDOW, None)
        if self.mode == "realtime" or self._measured:
            self._deferred_advance = True
        else:
            controller.advance(self.dt)
        self._publish_signals(k, t, out)
        if k >= self.last_sample:
            self.publish_status("finished", **{**self._status_fields, "k": k})

    def _answer_older(self, k: int) -> None:
        """Lock-step: an older state again (the plant's retry): its command from the cache
        (the actuator takes it if it lost it, else counts it)."""
        sent = self._sent_commands.get(k)
        if sent is not None:
            self._send_command(*sent)

    def _publish_command(self) -> None:
        """Publish the command message as it stands (also a repeat's answer, from the cache)."""
        self._send_command(self._command_encoder.encode(self._command_msg.data),
                           self._command_msg.data)

    def _send_command(self, raw: bytes, row) -> None:
        """Publish a serialized command and record the row as sent (the run's bag)."""
        self.command_pub.publish(raw)
        if self.command_record is not None:
            self.command_record.write(row)

    def _publish_signals(self, k: int, t: float, out) -> None:
        # Nobody reads the estimates during most runs (run's recorder reads a file):
        # a publish to no reader still costs ~30 us of CPU, a reader count ~7 us.
        if self.estimates_pub.get_subscription_count():
            est = self._estimates_msg
            est.data[0] = k
            est.data[1] = t
            est.data[2:] = doubles(out.d_hat)
            self.estimates_pub.publish(est)
            if self.estimates_record is not None:
                self.estimates_record.write(est.data)
        extras = out.extras or {}
        if self._internals_keys != tuple(extras):
            self._internals_keys = tuple(extras)
            fields = internals_fields(self.n, extras)
            self._internals_msg = self.array_message(fields)
            self._internals_encoder = self.array_encoder(fields)
            if self.record is not None and self.record.labels is None:
                self.record.open(fields)
        yd = self.controller.reference(t)
        values = [k, t, out.v, yd, out.u_delayed, *out.z, *out.mu, *out.d_hat, *out.w_norm,
                  *out.alpha]
        if extras:
            values += flatten_extras(extras)
        row = doubles(values)
        if self.record is not None:
            self.record.write(row)
        # Always published (as serialized bytes, ~3 us): a TRANSIENT_LOCAL reader that
        # matches late (a bag, a test probe) gets the writer's history, first sample on.
        self._internals_msg.data = row
        self.internals_pub.publish(self._internals_encoder.encode(row))


def main(argv=None) -> int:
    """``controller_node [--ros-args ...]``."""
    return run_node(ControllerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
