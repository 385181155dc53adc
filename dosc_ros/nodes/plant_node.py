"""The plant node: integrates the plant, publishes its state, takes the applied torque.

Lock-step (default): the plant owns time (``t_k = k dt``). It publishes
``plant/state`` for sample k and waits for ``actuator/torque`` for the same k;
with exactly that torque it integrates one RK4 step, publishes the state k+1
(with that torque, as a measurement of what was applied over sample k) and
``/clock``, then its record of sample k, ``plant/applied`` (x_k and u_k, so a
recorder needs no reader on the state topic; the recorder computes the
disturbance truth from it and the controller's command, off the loop). With a
release ahead the actuator sends torques up to ``LOCKSTEP_WINDOW`` samples
before their command; they come in order. A torque for another sample is
refused (counted), so no step is lost or applied twice; a state whose torque
does not come within ``retry_period`` is published again with the states
before it (``RESEND_WINDOW``: the other nodes answer each from their caches,
so one lost state, command or torque is made good), and after
``silence_timeout`` the plant stops and reports itself stalled.

Real time: a wall-clock timer at ``dt``; at each tick the plant integrates
the past sample with the torque that answered it if it came in time (else
the last torque, counted as missed) and publishes the new state. Torques
may come ahead of their sample (the actuator releases those its commands
already fix, up to ``TORQUE_LOOKAHEAD`` samples ahead): they are kept until
their tick. A second torque for a sample replaces the first before the tick
and is not late (after the tick of an on-time one it changes nothing). It reports
the state-to-torque latency and the late/missed counts in its status. When
no torque at all has come for ``silence_timeout`` (a dead actuator), it logs
an error, reports ``torque_lost_at`` in its status and applies zero torque
(what a dead actuator delivers) instead of holding the last one, until
torques come again.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from std_msgs.msg import Empty, Float64MultiArray, String

from ..core.builders import make_plant_from_params
from ..core.simulator import divergence_check, sample_count, sample_time
from ..ros.base import SuiteNode
from ..ros.node_main import run_node
from ..ros.messages import (RESEND_WINDOW, TOPICS, TORQUE_FIELDS, TORQUE_LOOKAHEAD,
                            applied_fields, doubles, start_is_for, state_fields)
from ..ros.records import APPLIED_RECORD, STATE_RECORD, RecordWriter

try:  # rosgraph_msgs ships with the Kilted wheels; without it /clock is not published.
    from rosgraph_msgs.msg import Clock as ClockMsg
except ImportError:  # pragma: no cover
    ClockMsg = None


#: Runs of missed samples kept for the status (a benchmark sets them against machine
#: stalls); a run that misses more often only counts the rest.
MAX_SLIP_WINDOWS = 200


class PlantNode(SuiteNode):
    """The plant simulator node (see the module docstring).

    Lifecycle (:mod:`dosc_ros.ros.managed`): configure builds the plant and its topics;
    activate makes it wait for its start (status ``waiting``; with ``autostart`` it starts
    once its links are matched); deactivate stops the integration (status ``stopped``).
    """

    RECORDS = ("record", "state_record")

    def __init__(self, params: dict | None = None, **kwargs):
        super().__init__("plant", params, **kwargs)

    def configure(self) -> None:
        p = self.params
        self.plant = make_plant_from_params(p)
        self.n = self.plant.n
        self.dt = p["dt"]
        self.steps = sample_count(p["duration"], self.dt)
        self.bound = p["divergence_bound"]
        self.k = 0
        self.x = list(self.plant.x0)
        self.u_held = 0.0
        self.u_applied = 0.0   # the torque integrated over the last sample (on plant/state)
        self.diverged_at = None
        self.diagnosis = None
        self._state_msg = self.array_message(state_fields(self.n))
        self._state_encoder = self.array_encoder(state_fields(self.n))
        self._applied_msg = self.array_message(applied_fields(self.n))
        self._applied_encoder = self.array_encoder(applied_fields(self.n))
        self._torque_size = len(TORQUE_FIELDS)
        # A loop topic (VOLATILE): run's recorder reads the state from state.f64, not DDS.
        self.state_pub = self.create_publisher(Float64MultiArray, TOPICS["state"],
                                               self.writer_profile("loop"))
        self.applied_pub = self.create_publisher(Float64MultiArray, TOPICS["applied"],
                                                 self.profile("record"))
        # The record goes to run's recorder through a file (ros/records.py), not over DDS.
        self.record = self.state_record = None
        if p["record_dir"]:
            self.record = RecordWriter(p["record_dir"], APPLIED_RECORD)
            self.record.open(applied_fields(self.n))
            self.state_record = RecordWriter(p["record_dir"], STATE_RECORD)
            self.state_record.open(state_fields(self.n))
        self.clock_pub = None
        if p["publish_clock"] and ClockMsg is not None:
            self.clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
            self._clock_msg = ClockMsg()
        torque_qos = self.profile("loop")
        if self.mode == "realtime" and "loop" not in self.qos_overrides:
            # The actuator may send several samples' torques back to back (and resend one
            # with v_k): a reader queue of one would drop all but the last.
            torque_qos.depth = 2 * (TORQUE_LOOKAHEAD + 1)
        self.torque_sub = self.array_subscription(TOPICS["torque"], self.on_torque,
                                                  torque_qos)
        # Two starts (docs/ros.md): a user's plain Empty for a plant without a run id, and
        # the run id on start_run from a run's supervisor; each plant takes only its own.
        self.start_sub = self.create_subscription(Empty, TOPICS["start"], self.on_start,
                                                  self.profile("start"))
        self.start_run_sub = self.create_subscription(String, TOPICS["start_run"],
                                                      self.on_start_run, self.profile("start"))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_progress = time.monotonic()
        self._last_publish = time.monotonic()
        self.repeats = 0
        self._sent_states = {}   # lock-step: k -> the state sent, the last RESEND_WINDOW
        # Real-time bookkeeping: publish time of each state, arrival latency of each torque.
        self._published_at = np.full(self.steps + 1, math.nan)
        self.latency = np.full(self.steps + 1, math.nan)
        self._on_time = np.zeros(self.steps + 1, dtype=bool)   # a torque for k came in time
        self.late = 0
        self.missed = 0
        self.first_missed = None   # the first sample integrated with a held torque
        self.slip_windows = []     # [k0, k1]: runs of samples integrated with a held torque
        self.slip_windows_dropped = 0   # runs past MAX_SLIP_WINDOWS (counted, not kept)
        self._last_torque_at = None   # real time: monotonic time of the newest torque
        self.torque_lost = False      # real time: no torque for silence_timeout
        self._pending = {}    # real time: k -> the torque for sample k, if it has come
        self._t0 = None
        self._tick_timer = None
        self.watch_timer = self.create_timer(0.05, self.on_watch, clock=self._steady)

    def activate(self) -> None:
        # A run that ended (deactivated) does not start again: cleanup, configure.
        if self.state == "ready":
            self._last_progress = time.monotonic()
            self.publish_status("waiting", k=0, steps=self.steps)

    def deactivate(self) -> None:
        """Safe stop: no more integration (a torque that comes is refused, ``after_end``)."""
        if self.state in ("waiting", "running"):
            self.diagnosis = f"deactivated at sample {self.k} (lifecycle)"
            self.get_logger().warning(self.diagnosis)
            self._stop("stopped")

    # -- start ------------------------------------------------------------------
    def own_links(self) -> list:
        # In real time the actuator reads the state too (its watchdog).
        readers = 2 if self.mode == "realtime" else 1
        return [(self.state_pub, readers), (self.torque_sub, 1)]

    def progress(self) -> int:
        """The sample being integrated (its state is out; ``steps`` once finished)."""
        return self.k

    def links_ready(self) -> bool:
        """Whether the plant's own links are matched and the command link exists.

        (The controller's and the actuator's own sides are in their status
        ``unmatched``; :class:`~dosc_ros.ros.supervisor.Supervisor` waits for all.)
        """
        return (not self.unmatched_links()
                and self.count_publishers(self._resolve(TOPICS["command"])) >= 1
                and self.count_subscribers(self._resolve(TOPICS["command"])) >= 1)

    def _resolve(self, relative: str) -> str:
        ns = self.get_namespace().rstrip("/")
        return f"{ns}/{relative}"

    def on_start(self, _msg=None) -> None:
        """``plant/start`` (``std_msgs/Empty``): starts a plant without a run id."""
        self._take_start(None, TOPICS["start"])

    def on_start_run(self, msg) -> None:
        """``plant/start_run`` (``std_msgs/String``): starts the plant of the run it names."""
        self._take_start(msg.data, TOPICS["start_run"])

    def _take_start(self, start_run, topic: str) -> None:
        """Start the loop on a start meant for this plant; count another's ``foreign``."""
        if not start_is_for(self.run_id, start_run):
            said = "no run id" if start_run is None else f"run id {start_run[:40]!r}"
            wanted = (f"the start of run {self.run_id!r} on {TOPICS['start_run']}"
                      if self.run_id else f"a std_msgs/Empty on {TOPICS['start']}")
            self.reject("foreign", f"{topic}: a start with {said} is not this plant's "
                                   f"(it takes {wanted})")
            return
        self._begin()

    def _begin(self) -> None:
        """Publish the first state (and, in real time, start the tick) once."""
        if self.state != "waiting":
            return
        self.publish_status("running", k=0, steps=self.steps)
        self._last_progress = time.monotonic()
        if self.mode == "realtime":
            self._t0 = time.monotonic()
            self._publish_state()
            self._tick_timer = self.create_timer(self.dt, self.on_tick, clock=self._steady)
        else:
            self._publish_state()

    def on_watch(self) -> None:
        """Start-up (autostart), lock-step repeats and the silence watchdog."""
        now = time.monotonic()
        if self.state == "waiting":
            if self.params["autostart"] and self.links_ready():
                self._begin()
            return
        if self.state != "running" or self.mode == "realtime":
            return
        if now - self._last_progress > self.params["silence_timeout"]:
            self.diagnosis = (f"no torque for sample {self.k} within "
                              f"{self.params['silence_timeout']:g} s (controller or actuator "
                              "silent)")
            self.get_logger().error(self.diagnosis)
            self._stop("stalled")
        elif now - self._last_publish > self.params["retry_period"]:
            self.repeats += 1
            self._resend_states()

    # -- the loop ---------------------------------------------------------------
    def _publish_state(self) -> None:
        k = self.k
        msg = self._state_msg
        msg.data[0] = k
        msg.data[1] = sample_time(k, self.dt)
        msg.data[2:] = self._state_values()
        self._last_publish = time.monotonic()
        self._published_at[k] = self._last_publish
        if k in self._pending and math.isnan(self.latency[k]):
            self.latency[k] = 0.0   # its torque came before its state (released ahead)
        raw = self._state_encoder.encode(msg.data)
        self.state_pub.publish(raw)
        if self.mode != "realtime":   # kept for a retry
            self._sent_states[k] = raw
            self._sent_states.pop(k - RESEND_WINDOW, None)
        if self.state_record is not None:
            self.state_record.write(msg.data)

    def _resend_states(self) -> None:
        """Lock-step, no torque for ``retry_period``: send the last ``RESEND_WINDOW`` states
        again, oldest first (``RESEND_WINDOW`` in ``ros/messages.py``: whichever state,
        command or torque was lost, the others answer from their caches by sample index)."""
        self._last_publish = time.monotonic()
        for k in sorted(self._sent_states):
            self.state_pub.publish(self._sent_states[k])

    def _state_values(self):
        """``x_k`` and the torque integrated over sample k - 1 (a torque measurement)."""
        return doubles([*self.x, self.u_applied])

    def _parse_torque(self, msg):
        """``(k, u)`` of a valid torque message, or None (rejected and counted)."""
        data = msg.data
        k = self.read_sample(data, self._torque_size, TOPICS["torque"], msg)
        if k is not None and k >= self.steps:
            self.reject("index", f"torque for sample {k}, outside the run "
                                 f"(0..{self.steps - 1})")
            return None
        if k is None or not self.stamped_at_sample(k, data[1], "torque"):
            return None
        return k, data[2]

    def on_torque(self, msg) -> None:
        parsed = self._parse_torque(msg)
        if parsed is None:
            return
        k, u = parsed
        if self.state != "running":
            self.reject_not_running(f"torque for sample {k} while {self.state}")
            return
        if self.mode == "realtime":
            self._realtime_torque(k, u)
        elif k == self.k:   # lock-step: exactly the torque of the next sample
            self._integrate(u)
        else:
            self._reject_torque(k)

    def _reject_torque(self, k: int) -> None:
        """Count a lock-step torque that brings neither the next sample nor a new command."""
        if k == self.k - 1:
            self.reject("duplicate", f"torque for sample {k} already applied (now at {self.k})")
            return
        if k < self.k:
            self.reject("stale", f"torque for sample {k} is older than the last applied one "
                                 f"({self.k - 1})")
            return
        self.reject("future", f"torque for sample {k} while waiting for {self.k}")

    def _integrate(self, u: float) -> None:
        """Apply ``u`` over sample ``self.k`` (the simulator's order), advance k, publish.

        The next state goes out first (it is on the loop's critical path); the record of
        sample k (x_k, u) and the clock follow while the controller works.
        """
        k = self.k
        t = sample_time(k, self.dt)
        x_k = self.x
        failure = None
        try:
            self.x = self.plant.step(t, self.x, u, self.dt)
        except ArithmeticError as exc:
            # As the simulator: a plant function overflowing inside the step (Example 1's
            # exp(-x3)) or out of its domain (ModelDomainError) is a divergence, reported
            # like one; any other exception is a bug.
            failure = (f"the plant could not be integrated from x = "
                       f"{[float(f'{v:.6g}') for v in self.x]} ({exc})")
        self.k = k + 1
        self.u_applied = u
        self._last_progress = time.monotonic()
        t_next = sample_time(self.k, self.dt)
        reason = failure or divergence_check(self.x, self.bound)
        if reason is None and self.k < self.steps:
            self._publish_state()
        # The record of sample k (x_k, as before the step): after the state, off the
        # loop's critical path.
        self._publish_applied(k, t, x_k, u)
        if reason is not None:
            self.diverged_at = t_next
            self.diagnosis = f"diverged at t = {t_next:g} s: {reason}"
            self.get_logger().error(self.diagnosis)
            self._stop("diverged")
            return
        # A publish to no reader still costs CPU the loop needs; VOLATILE, so a reader
        # that joins later misses nothing it would have received.
        if self.clock_pub is not None and self.clock_pub.get_subscription_count():
            seconds = math.floor(t_next)
            self._clock_msg.clock.sec = int(seconds)
            self._clock_msg.clock.nanosec = min(int(round((t_next - seconds) * 1e9)),
                                                999_999_999)
            self.clock_pub.publish(self._clock_msg)
        if self.k >= self.steps:
            self._stop("finished")

    def _publish_applied(self, k: int, t: float, x_k, u: float) -> None:
        msg = self._applied_msg
        msg.data[0] = k
        msg.data[1] = t
        msg.data[2:] = doubles([*x_k, u])
        if self.record is not None:
            self.record.write(msg.data)
        # Always published (as serialized bytes, ~3 us): a TRANSIENT_LOCAL reader that
        # matches late (a bag, a test probe) gets the writer's history, first sample on.
        self.applied_pub.publish(self._applied_encoder.encode(msg.data))

    def _stop(self, state: str) -> None:
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        self.publish_status(state, k=self.k, steps=self.steps, diverged_at=self.diverged_at,
                            diagnosis=self.diagnosis, repeats=self.repeats,
                            **self.realtime_figures())

    # -- real time ----------------------------------------------------------------
    def _realtime_torque(self, k: int, u: float) -> None:
        now = time.monotonic()
        self._last_torque_at = now
        if self.torque_lost:
            self.torque_lost = False
            self.get_logger().warning(f"torques resumed at sample {self.k}")
        if k <= self.steps and not math.isnan(self._published_at[k]) \
                and math.isnan(self.latency[k]):
            self.latency[k] = now - self._published_at[k]
        if self.k <= k <= min(self.k + TORQUE_LOOKAHEAD, self.steps):
            self._pending[k] = u   # a second torque for k wins
            self._on_time[k] = True
        elif k < self.k and not self._on_time[k]:
            self.late += 1  # it came after its sample's deadline: the plant held the last one

    def on_tick(self) -> None:
        """Integrate every sample whose deadline has passed, then publish the newest state."""
        if self.state != "running":
            return
        now = time.monotonic()
        due = int((now - self._t0) / self.dt)
        if due <= self.k:
            return
        since = self._t0 if self._last_torque_at is None else self._last_torque_at
        if not self.torque_lost and now - since > self.params["silence_timeout"]:
            # A dead actuator delivers nothing: stop holding its last torque.
            self.torque_lost = True
            self.u_held = 0.0
            self.get_logger().error(
                f"no torque for {now - since:.3g} s (silence_timeout "
                f"{self.params['silence_timeout']:g} s) at sample {self.k}: actuator silent, "
                "applying zero torque")
            self.publish_status("running", k=self.k, steps=self.steps, torque_lost_at=self.k)
        while self.k < due and self.state == "running":
            got = self._pending.pop(self.k, None)
            if got is not None:
                self.u_held = got
            else:
                self._count_missed(self.k)
            self._integrate(self.u_held)   # publishes each new state

    def _count_missed(self, k: int) -> None:
        """Sample k is integrated with the held torque: count it, extend its run of misses."""
        self.missed += 1
        if self.first_missed is None:
            self.first_missed = k
        if self.slip_windows and self.slip_windows[-1][1] == k - 1:
            self.slip_windows[-1][1] = k
        elif len(self.slip_windows) < MAX_SLIP_WINDOWS:
            self.slip_windows.append([k, k])
        else:
            self.slip_windows_dropped += 1

    def realtime_figures(self) -> dict:
        """Latency median / p99 (s) and late / missed counts (real time only)."""
        if self.mode != "realtime":
            return {}
        got = self.latency[~np.isnan(self.latency)]
        return {
            "latency_median_s": float(np.median(got)) if got.size else None,
            "latency_p99_s": float(np.percentile(got, 99)) if got.size else None,
            "latency_samples": int(got.size),
            "late": self.late,
            "missed": self.missed,
            "first_missed": self.first_missed,
            "slip_windows": self.slip_windows,
            "slip_windows_dropped": self.slip_windows_dropped,
            "loop_start_monotonic": self._t0,
        }


def main(argv=None) -> int:
    """``plant_node [--ros-args ...]``."""
    return run_node(PlantNode, argv)


if __name__ == "__main__":
    sys.exit(main())
