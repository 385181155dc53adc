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

Real time (``mode: realtime``): the plant owns time too, ``t_k = k dt`` with k the steps it
has taken: each state is stamped ``k dt`` (and ``/clock`` says the same), so the
controller numbers the states by the plant's own steps, never by the wall clock. It
publishes state 0 (again every ``retry_period`` s, and at once when a new reader matches)
until a command comes while its readers are there (the suite answered state 0: the loop is
closed; the readers: the controller's and the actuator's in a ``dosc-ros run``, whose
``run_id`` it has, else one). Then a wall-clock timer at ``dt`` steps the model once per
tick with the newest command (zero-order hold) and publishes each state. A loaded machine
wakes the timer late: the plant then falls behind the wall clock instead of jumping
ahead, and counts it: ``missed`` (timer periods that passed without a step), ``lag_s``
(how far its time is behind the wall clock), ``realtime_factor`` (its time over the wall
time since the first step) and the age of the command it held (samples since the state a
labelled command answers: the loop's latency in the plant's time), on ``/diagnostics``
every second (WARN once a period was missed) and in its finish line. It is finished after
N steps.

Its process takes the scheduling ``dosc-ros run`` asks its nodes for
(``DOSC_ROS_SCHEDULING``, :mod:`dosc_ros.ros.scheduling`), as the suite's plant node.

A command that is not one finite number is refused, counted and logged (one line naming the
topic). A model it cannot serve is refused at start with one line naming the parameter.
"""

from __future__ import annotations

import math
import signal
import sys

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core.parameters import ConfigError
from ..core.simulator import divergence_check, sample_count, sample_time
from ..mujoco_plant.adapter import from_params
from ..ros.diagnostics import PERIOD as DIAGNOSTICS_PERIOD
from ..ros.diagnostics import TOPIC as DIAGNOSTICS_TOPIC
from ..ros.diagnostics import diagnostic_array
from ..ros.parameters import declare_node_parameters
from ..ros.qos import default_qos
from ..ros.scheduling import tune_process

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
        self.stepping = False   # real time: set by the first command (the loop is closed)
        self.repeats = 0
        # Real time: lateness against the wall clock (see the module docstring).
        self.missed = 0
        self.lag_s = 0.0
        self.realtime_factor = None
        self._dt_ns = self.dt * 1e9
        self._started_ns = None    # steady time of the first command
        self._stepped_ns = None    # steady time of the newest step
        self._readers = 0          # matched readers of joint_states when state 0 last went out
        self._held_label = None    # the sample the held command is labelled for (k=<j>)
        self.command_ages = []     # per step: k - that label (the loop's latency, samples)
        # Readers a real-time run waits for: in a dosc-ros run (its run id) the controller and
        # the actuator both read joint_states; a controller that joined late would number the
        # states from the first it saw, not from state 0.
        self.readers_needed = 2 if p["run_id"] else 1
        self._offered_all = False  # state 0 went out with readers_needed readers matched
        self._last_state = None    # the newest JointState published
        self._finished_ns = None   # real time: steady time of the last step
        self.silence_timeout = p["silence_timeout"]
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.state_pub = self.create_publisher(JointState, STATE_TOPIC, qos)
        # Real time it holds the newest command: a best-effort reader, so that a reliable
        # writer never waits for its acknowledgements (a loaded machine made the actuator's
        # publish fail: "cannot publish data").
        command_qos = qos if self.mode == "lockstep" else QoSProfile(
            depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
            history=HistoryPolicy.KEEP_LAST)
        self.clock_pub = None
        if p["publish_clock"] and ClockMsg is not None:
            self.clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
        self.command_sub = self.create_subscription(Float64MultiArray, COMMAND_TOPIC,
                                                    self.on_command, command_qos)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                     default_qos())
        self.diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD,
                                                   self.publish_diagnostics, clock=self._steady)
        self.retry_period = p["retry_period"]
        if self.mode == "lockstep":
            self.retry_timer = self.create_timer(self.retry_period / 4, self.on_retry,
                                                 clock=self._steady)
            self.publish_state()
        else:   # state 0 goes out once its readers are there (offer_first_state)
            self._published_at = 0
            self.step_timer = self.create_timer(self.dt, self.on_tick, clock=self._steady)
        self.get_logger().info(f"MuJoCo model {self.plant.model_path}: joint "
                               f"{self.joint!r}, n = {self.plant.n}, {self.mode}, "
                               f"{self.steps} samples of {self.dt:g} s")

    # -- publishing -----------------------------------------------------------
    def publish_state(self) -> None:
        """JointState of the current sample, stamped with the plant's time ``k dt``."""
        position, velocity, effort = self.sim.joint_state()
        msg = JointState()
        msg.name = [self.joint]
        msg.position, msg.velocity, msg.effort = [position], [velocity], [effort]
        stamp = _time_msg(sample_time(self.k, self.dt))
        msg.header.stamp = stamp
        self.state_pub.publish(msg)
        self._last_state = msg
        if self.clock_pub is not None:
            clock = ClockMsg()
            clock.clock = stamp
            self.clock_pub.publish(clock)
        self._published_at = self._steady.now().nanoseconds

    def status(self) -> dict:
        """What ``/diagnostics`` says of the node: its state, sample, refusals and, in real
        time, its lateness against the wall clock."""
        if self.diverged is not None:
            state = "diverged"
        elif self.finished:
            state = "finished"
        else:
            state = "running" if self.mode == "lockstep" or self.stepping else "waiting"
        body = {"node": "plant", "state": state, "mode": self.mode, "k": self.k,
                "steps": self.steps, "commands": self.commands, "counters": dict(self.refused)}
        if self.mode == "realtime":
            body.update(missed=self.missed, lag_s=round(self.lag_s, 6),
                        realtime_factor=self.realtime_factor, **self.age_figures())
        return body

    def age_figures(self) -> dict:
        """Median, 99th percentile and maximum of the held command's age (samples)."""
        if not self.command_ages:
            return {}
        ages = sorted(self.command_ages)
        return {"command_age_median": ages[len(ages) // 2],
                "command_age_p99": ages[min(len(ages) - 1, int(0.99 * len(ages)))],
                "command_age_max": ages[-1]}

    def publish_diagnostics(self) -> None:
        self.diagnostics_pub.publish(diagnostic_array(self, self.status()))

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
            self._held_label = command_sample(msg)
            if not self.stepping and not self.finished and self._offered_all:
                # The suite answered a state: the loop is closed, the plant's time starts.
                # (Before state 0 went to all its readers the command may be the actuator's
                # watchdog answering state 0 with zero torque while no controller runs.)
                self.stepping = True
                self._started_ns = self._stepped_ns = self._steady.now().nanoseconds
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
        if self.mode == "realtime":
            self._finished_ns = self._steady.now().nanoseconds
        if reason is not None:
            self.diverged = sample_time(self.k, self.dt)
            self.get_logger().error(f"the MuJoCo model diverged by t = {self.diverged:g} s "
                                    f"({reason}); stopped")
            self.finished = True
        elif self.k >= self.steps:
            self.finished = True
            self.get_logger().info(f"finished: {self.k} samples{self.lateness()}")
        if self.finished:
            self.publish_diagnostics()

    def lateness(self) -> str:
        """Real time: how the plant kept the wall clock, in words (empty in lock-step)."""
        if self.mode != "realtime" or self.realtime_factor is None:
            return ""
        wall = (self._stepped_ns - self._started_ns) * 1e-9
        ages = self.age_figures()
        age = (f"; held command's age median {ages['command_age_median']}, p99 "
               f"{ages['command_age_p99']}, max {ages['command_age_max']} samples"
               if ages else "")
        return (f" in {wall:.3f} s of wall time (real-time factor {self.realtime_factor:.3f}; "
                f"{self.missed} timer periods missed, its time {self.lag_s:.3f} s behind the "
                f"wall clock{age})")

    def on_retry(self) -> None:
        if self.finished:
            return
        waited = (self._steady.now().nanoseconds - self._published_at) * 1e-9
        if waited >= self.retry_period:
            self.repeats += 1
            self.publish_state()

    @property
    def done(self) -> bool:
        """Whether the node may exit: lock-step or a divergence once finished; real time once
        its last state (N - 1) was answered (a command labelled ``k=N-1``; unlabelled
        commands cannot say so), or ``silence_timeout`` s after its last step."""
        if not self.finished:
            return False
        if self.mode == "lockstep" or self.diverged is not None or self._held_label is None:
            return True
        if self._held_label >= self.steps - 1:
            return True
        return (self._steady.now().nanoseconds - self._finished_ns) * 1e-9 \
            >= self.silence_timeout

    def on_tick(self) -> None:
        """Real time: one step per tick (a late tick is counted, never made up by a jump)."""
        if self.finished:
            # Until its last state is answered: it again every retry_period (a loaded reader
            # may have lost it, and the process must not exit with it undelivered).
            now = self._steady.now().nanoseconds
            if not self.done and self._last_state is not None \
                    and (now - self._published_at) * 1e-9 >= self.retry_period:
                self.repeats += 1
                self.state_pub.publish(self._last_state)
                self._published_at = now
            return
        now = self._steady.now().nanoseconds
        if not self.stepping:
            self.offer_first_state(now)
            return
        periods = round((now - self._stepped_ns) / self._dt_ns)
        self.missed += max(0, periods - 1)
        self._stepped_ns = now
        elapsed = (now - self._started_ns) * 1e-9
        if self._held_label is not None:
            self.command_ages.append(self.k - self._held_label)
        self.advance(self.u_held)
        self.lag_s = max(0.0, elapsed - self.k * self.dt)
        self.realtime_factor = self.k * self.dt / elapsed if elapsed > 0 else None
        if not self.finished:
            self.publish_state()

    def offer_first_state(self, now: int) -> None:
        """Real time, before the first command: state 0 again, once its readers are all
        there, when a new reader matches and every ``retry_period`` s (steps taken before
        the suite answers would be a run nobody drives, and a reader must see state 0 to
        number the states from it)."""
        readers = self.state_pub.get_subscription_count()
        # Not before all its readers are there: the actuator's watchdog counts from the first
        # state it sees, and would stop the run safe while no controller can answer yet.
        if readers >= self.readers_needed and (
                readers > self._readers or
                (now - self._published_at) * 1e-9 >= self.retry_period):
            self.repeats += 1
            self.publish_state()
            self._offered_all = True
        self._readers = readers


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
        for line in tune_process("plant"):   # what dosc-ros run asks of its nodes
            node.get_logger().info(line)
        while rclpy.ok() and not stop and not node.done:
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
