"""An external plant over ROS 2's standard interfaces (``plant_interface: joint_state``).

The plant publishes ``sensor_msgs/JointState`` on ``joint_states`` (what ros2_control's
``joint_state_broadcaster`` and the MuJoCo / Gazebo bridges publish) and takes the torque
as a forward command, ``std_msgs/Float64MultiArray`` ``data = [u]`` on
``effort_controller/commands`` (the ``forward_command_controller`` convention
``<controller>/commands``). The controller maps the message onto x (:class:`JointStateMap`)
and takes the sample index from its stamp (:class:`StampSampler`); the actuator labels each
forward command with the sample it is for (``k=<k>``), which a ros2_control plant ignores
and a lock-step plant may use. ``docs/own-plant.md`` is the user's side of it.
"""

from __future__ import annotations

import math

from .messages import MessageError

#: Topic names (relative: in the suite's namespace; ``--ros-args -r from:=to`` remaps them).
JOINT_STATE_TOPICS = {
    "joint_states": "joint_states",
    "extra": "joint_states/extra",
    "forward_command": "effort_controller/commands",
    # The state the controller took (k, t, x1..xn): labelled, for the record and a bag.
    "seen_state": "controller/state",
}

#: What a forward command's layout label says: the sample its torque is for.
COMMAND_LABEL = "k={k}"


def stamp_ns(msg) -> int:
    """A message's ``header.stamp`` in integer nanoseconds."""
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class JointStateMap:
    """Maps a ``sensor_msgs/JointState`` (and its extras) onto the plant state x.

    Parameters
    ----------
    joint : str
        The joint whose entries are read; empty: the message must hold exactly one.
    fields : sequence of str
        Per state x_i: ``position``, ``velocity``, ``effort`` or ``extra<m>``
        (entry m, from 1, of the ``joint_states/extra`` message).
    scales : sequence of float
        x_i = scale_i * field_i.
    """

    def __init__(self, joint: str, fields, scales):
        self.joint = joint
        self.fields = list(fields)
        self.scales = [float(s) for s in scales]
        if len(self.fields) != len(self.scales):
            raise ValueError(f"{len(self.fields)} fields but {len(self.scales)} scales")
        self.extras = [int(f[5:]) - 1 if f.startswith("extra") else None for f in self.fields]
        self.needs_extra = any(m is not None for m in self.extras)

    def describe(self) -> str:
        """``joint 'arm'`` (or ``its only joint``), for the lines that name what is awaited."""
        return f"joint {self.joint!r}" if self.joint else "its only joint"

    def joint_index(self, msg, topic: str) -> int:
        """The index of the joint in ``msg.name``.

        Raises
        ------
        MessageError
            The joint is not in the message (or, without a joint name, it holds not
            exactly one joint).
        """
        names = list(msg.name)
        if not self.joint:
            if len(names) != 1:
                raise MessageError(f"{topic}: holds {len(names)} joints {names[:4]}, expected "
                                   "exactly one (set joint_state.joint to choose)")
            return 0
        try:
            return names.index(self.joint)
        except ValueError:
            raise MessageError(f"{topic}: no joint {self.joint!r} in name {names[:6]}") from None

    def read(self, msg, topic: str, extra=None) -> list[float]:
        """x from ``msg`` (and ``extra``, the values of ``joint_states/extra``).

        Raises
        ------
        MessageError
            Naming the topic and the fault: a missing joint, an array of the wrong length
            (``position``, ``velocity`` and ``effort`` must be empty or as long as
            ``name``), a field the state needs that is empty, a non-finite value.
        """
        index = self.joint_index(msg, topic)
        joints = len(msg.name)
        arrays = {}
        for field in ("position", "velocity", "effort"):
            values = getattr(msg, field)
            if len(values) not in (0, joints):
                raise MessageError(f"{topic}: {field} has {len(values)} entries for {joints} "
                                   "joints")
            arrays[field] = values
        x = []
        for field, scale, m in zip(self.fields, self.scales, self.extras):
            if m is None:
                values = arrays[field]
                if not len(values):
                    raise MessageError(f"{topic}: {field} is empty (joint_state.fields reads it)")
                value = float(values[index])
            else:
                if extra is None or m >= len(extra):
                    raise MessageError(f"{topic}: no {field} in {JOINT_STATE_TOPICS['extra']} "
                                       f"({0 if extra is None else len(extra)} values)")
                value = float(extra[m])
            if not math.isfinite(value):
                raise MessageError(f"{topic}: non-finite {field} {value!r} of "
                                   f"{self.describe()}")
            x.append(scale * value)
        return x


class StampSampler:
    """The sample index of a state from its stamp.

    Lock-step: the plant's time is simulated from 0, so the stamp is ``k dt`` to the
    nanosecond (a stamp between two samples is refused: the plant does not step on the
    suite's clock). Real time: k counts samples of ``dt`` from the first state's stamp
    (the plant's clock: its ``/clock`` under ``use_sim_time``, or the wall clock), rounded
    to the nearest.
    """

    def __init__(self, dt: float, mode: str):
        self.dt_ns = dt * 1e9
        self.lockstep = mode != "realtime"
        self.origin = None

    def sample(self, ns: int) -> int:
        """k of a stamp of ``ns`` nanoseconds.

        Raises
        ------
        MessageError
            Lock-step: a stamp that is not ``k dt`` (one nanosecond of rounding allowed);
            real time: a stamp before the first state's.
        """
        if self.lockstep:
            k = round(ns / self.dt_ns)
            if abs(ns - round(k * self.dt_ns)) > 1:
                raise MessageError(f"stamp {ns * 1e-9:.9f} s is not a sample time k * dt "
                                   f"(dt = {self.dt_ns * 1e-9:g} s)")
            return k
        if self.origin is None:
            self.origin = ns
        if ns < self.origin:
            raise MessageError(f"stamp {ns * 1e-9:.9f} s is before the first state's "
                               f"({self.origin * 1e-9:.9f} s)")
        return round((ns - self.origin) / self.dt_ns)
