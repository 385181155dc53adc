"""A plant node of order 3 in ROS 2's JointState / forward-command convention.

A one-link arm driven by a first-order motor: q' = w, w' = (tau - B w - MGL sin q) / J,
tau' = (u - tau) / T. It publishes sensor_msgs/JointState on joint_states (joint 'arm':
position q, velocity w, effort tau) and applies the torque command u of
effort_controller/commands (std_msgs/Float64MultiArray, data = [u]); docs/own-plant.md.
Real time (default): a step of dt on its own clock, holding the newest command.
-p lockstep:=true: state k is stamped k * dt (simulated time from 0); it steps once on the
command labelled k=<k> and says its newest state again every 0.5 s until that command comes.
"""
import math
import signal
import time

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

J, B, MGL, T = 0.5, 0.5, 1.0, 2.0   # so that x = (q, w, tau / J) is in strict-feedback form


def rates(x, u):
    q, w, tau = x
    return [w, (tau - B * w - MGL * math.sin(q)) / J, (u - tau) / T]


def rk4(x, u, dt):
    k1 = rates(x, u)
    k2 = rates([a + dt / 2 * b for a, b in zip(x, k1)], u)
    k3 = rates([a + dt / 2 * b for a, b in zip(x, k2)], u)
    k4 = rates([a + dt * b for a, b in zip(x, k3)], u)
    return [a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]


class JointStatePlant(Node):
    def __init__(self):
        super().__init__("joint_state_plant")
        self.dt = self.declare_parameter("dt", 0.001).value
        self.lockstep = self.declare_parameter("lockstep", False).value
        self.x, self.u, self.k, self.said = [0.5, 0.0, 0.0], 0.0, 0, 0.0
        self.pub = self.create_publisher(JointState, "joint_states", 10)
        self.create_subscription(Float64MultiArray, "effort_controller/commands",
                                 self.on_command, 10)
        self.create_timer(0.1 if self.lockstep else self.dt, self.on_timer)

    def publish(self):
        msg = JointState(name=["arm"], position=[self.x[0]], velocity=[self.x[1]],
                         effort=[self.x[2]])
        if self.lockstep:   # simulated time: t_k = k dt, to the nanosecond
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(round(self.k * self.dt * 1e9),
                                                                     10 ** 9)
        else:
            msg.header.stamp = self.get_clock().now().to_msg()
        self.pub.publish(msg)
        self.said = time.monotonic()

    def on_command(self, msg):
        if len(msg.data) != 1:
            return
        if not self.lockstep:
            self.u = msg.data[0]   # applied from now on (zero-order hold)
        elif msg.layout.dim and msg.layout.dim[0].label == f"k={self.k}":
            self.x = rk4(self.x, msg.data[0], self.dt)   # over [t_k, t_k + dt]
            self.k += 1
            self.publish()

    def on_timer(self):
        if not self.lockstep:
            self.x = rk4(self.x, self.u, self.dt)
            self.publish()
        elif time.monotonic() - self.said >= 0.5:
            self.publish()   # no command for state k yet: say it again


def main():
    stop = []   # Ctrl-C or SIGTERM: end between two callbacks, never inside one
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.append(True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = JointStatePlant()
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
