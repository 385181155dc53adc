"""The MuJoCo plant node: a MuJoCo model over ROS 2's standard interfaces (CONTRACT part A).

It serves the MuJoCo plant ``plant`` names (``dosc_ros.mujoco_plant:one_link_arm``, or
one's own :func:`~dosc_ros.mujoco_plant.mujoco_plant`; else the MJCF ``mujoco.model``
names), built as the offline simulator builds it, publishes ``joint_states``
(``sensor_msgs/JointState``: the served joint's position, velocity and effort, the
actuator's force on the joint; ``header.stamp`` the plant's time of the sample) and takes
``effort_controller/commands`` (``std_msgs/Float64MultiArray``, ``data = [u]``: the
actuator's control from now on). The ``disturbance.*`` terms (``disturbance.source:
parameters``) are applied as a generalized force (channel 2) and on the control
(channel 3).

Lock-step (``mode: lockstep``): the plant owns time, ``t_k = k dt``. It publishes state k
(stamp ``k dt``, and ``/clock`` with the same time), waits for the command, applies it over
``[t_k, t_k + dt]``, steps once and publishes state k + 1; it re-publishes its newest state
(same stamp) every ``retry_period`` s while no command for it has come. A command labelled
``k=<j>`` (``layout.dim[0].label``) for another sample is ignored and counted; an unlabelled
one is for the current sample. After the command of sample N - 1 (``N = round(duration /
dt)``) it steps to state N, which it keeps (a state with k >= N is not the run's), and is
finished.

Real time (``mode: realtime``): it publishes state 0, then, once a reader of
``joint_states`` and a writer of the commands are matched, a wall-clock timer at ``dt`` steps
the model with the newest command (zero-order hold; 0 before the first) and publishes a
JointState per step (stamp: the node's clock, ``/clock`` with ``use_sim_time``); it is
finished after N steps.

A command that is not one finite number is refused, counted and logged (one line naming the
topic). A model it cannot serve is refused at start with one line naming the parameter.
"""

from __future__ import annotations

import math
import signal
import sys

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core.parameters import ConfigError
from ..core.simulator import divergence_check, sample_count, sample_time
from ..mujoco_plant.adapter import from_params
from ..ros.parameters import declare_node_parameters

try:
    from rosgraph_msgs.msg import Clock as ClockMsg
except ImportError:  # pragma: no cover
    ClockMsg = None

STATE_TOPIC = "joint_states"
COMMAND_TOPIC = "effort_controller/commands"


def command_sample(msg) -> int | None:
    """The sample ``k`` a command's ``layout.dim[0].label`` (``"k=<k>"``) names, or None."""
    dims = msg.layout.dim
    if not dims or not dims[0].label.startswith("k="):
        return None
    try:
        return int(dims[0].label[2:])
    except ValueError:
        return None


class MujocoPlantNode(Node):
    """The MuJoCo plant node (see the module docstring).

    Parameters
    ----------
    params : dict, optional
        Parameter values replacing the schema's defaults (``--ros-args`` still win).
    context : rclpy.Context, optional
    namespace : str
        Default ``/dosc`` (the suite's).
    """

    def __init__(self, params: dict | None = None, *, context=None, namespace: str = "/dosc",
                 node_name: str = "plant", **node_kwargs):
        super().__init__(node_name, namespace=namespace, context=context, **node_kwargs)
        self.params = p = declare_node_parameters(self, "plant", params)
        self.plant = from_params(p)
        self.sim = self.plant.sim
        self.joint = self.plant.description.joint
        self.mode = p["mode"]
        self.dt = p["dt"]
        self.bound = p["divergence_bound"]
        self.steps = sample_count(p["duration"], self.dt)
        self.k = 0
        self.u_held = 0.0
        self.finished = False
        self.diverged = None
        self.refused = {"length": 0, "not_finite": 0, "other_sample": 0}
        self.commands = 0
        self.stepping = False   # real time: set once its peers are matched (on_tick)
        self.repeats = 0
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.state_pub = self.create_publisher(JointState, STATE_TOPIC, qos)
        self.clock_pub = None
        if self.mode == "lockstep" and p["publish_clock"] and ClockMsg is not None:
            self.clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
        self.command_sub = self.create_subscription(Float64MultiArray, COMMAND_TOPIC,
                                                    self.on_command, qos)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.mode == "lockstep":
            self.retry_period = p["retry_period"]
            self.retry_timer = self.create_timer(self.retry_period / 4, self.on_retry,
                                                 clock=self._steady)
            self.publish_state()
        else:
            self.step_timer = self.create_timer(self.dt, self.on_tick, clock=self._steady)
            self.publish_state()
        self.get_logger().info(f"MuJoCo model {self.plant.model_path}: joint "
                               f"{self.joint!r}, n = {self.plant.n}, {self.mode}, "
                               f"{self.steps} samples of {self.dt:g} s")

    # -- publishing -----------------------------------------------------------
    def publish_state(self) -> None:
        """JointState of the current sample (lock-step stamp ``k dt``; real time the clock)."""
        position, velocity, effort = self.sim.joint_state()
        msg = JointState()
        msg.name = [self.joint]
        msg.position, msg.velocity, msg.effort = [position], [velocity], [effort]
        if self.mode == "lockstep":
            stamp = _time_msg(sample_time(self.k, self.dt))
        else:
            stamp = self.get_clock().now().to_msg()
        msg.header.stamp = stamp
        self.state_pub.publish(msg)
        if self.clock_pub is not None:
            clock = ClockMsg()
            clock.clock = stamp
            self.clock_pub.publish(clock)
        self._published_at = self._steady.now().nanoseconds

    # -- commands -------------------------------------------------------------
    def refuse(self, reason: str, detail: str) -> None:
        self.refused[reason] += 1
        self.get_logger().warning(f"{COMMAND_TOPIC}: refused ({detail}); {reason} refusals "
                                  f"so far: {self.refused[reason]}",
                                  throttle_duration_sec=2.0)

    def on_command(self, msg) -> None:
        data = list(msg.data)
        if len(data) != 1:
            self.refuse("length", f"expected data = [u], got {len(data)} values")
            return
        u = float(data[0])
        if not math.isfinite(u):
            self.refuse("not_finite", f"the effort is not finite ({u})")
            return
        self.commands += 1
        if self.mode == "realtime":
            self.u_held = u
            return
        if self.finished:
            return
        k = command_sample(msg)
        if k is not None and k != self.k:
            self.refuse("other_sample", f"labelled k={k}, the plant is at sample {self.k}")
            return
        self.advance(u)
        if not self.finished:
            self.publish_state()

    def advance(self, u: float) -> None:
        """Step sample ``k`` with ``u`` held; finished after sample N - 1 or a divergence."""
        try:
            self.sim.step(sample_time(self.k, self.dt), u)
            reason = None if self.sim.is_finite() else "its state is not finite"
            if reason is None:    # the offline simulator's bound, on the same state
                reason = divergence_check(self.sim.state(), self.bound)
        except ArithmeticError as exc:
            reason = str(exc)
        self.k += 1
        if reason is not None:
            self.diverged = sample_time(self.k, self.dt)
            self.get_logger().error(f"the MuJoCo model diverged by t = {self.diverged:g} s "
                                    f"({reason}); stopped")
            self.finished = True
        elif self.k >= self.steps:
            self.finished = True
            self.get_logger().info(f"finished: {self.k} samples")

    def on_retry(self) -> None:
        if self.finished:
            return
        waited = (self._steady.now().nanoseconds - self._published_at) * 1e-9
        if waited >= self.retry_period:
            self.repeats += 1
            self.publish_state()

    def on_tick(self) -> None:
        if self.finished:
            return
        if not self.stepping:
            # Its clock starts once a reader of its state and a writer of its commands are
            # matched: steps taken before the suite is there would be a run nobody drives.
            if self.state_pub.get_subscription_count() < 1 or \
                    self.command_sub.get_publisher_count() < 1:
                return
            self.stepping = True
        self.advance(self.u_held)
        if not self.finished:
            self.publish_state()


def _time_msg(t: float):
    from builtin_interfaces.msg import Time
    nanoseconds = round(t * 1e9)
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def main(argv=None) -> int:
    """Start the node, spin until it is finished, Ctrl-C or SIGTERM; exit 0 (3: the model
    diverged, 2: bad input)."""
    argv = argv if argv is not None else sys.argv
    stop = []
    previous = {s: signal.signal(s, lambda signum, _f: stop.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        try:
            node = MujocoPlantNode()
        except ConfigError as exc:
            print(f"mujoco_plant_node: configuration error: {exc}", file=sys.stderr)
            return 2
        while rclpy.ok() and not stop and not node.finished:
            rclpy.spin_once(node, timeout_sec=0.1)
        return 3 if node.diverged is not None else 0   # 3: dosc-ros's exit for a divergence
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)


if __name__ == "__main__":
    sys.exit(main())
