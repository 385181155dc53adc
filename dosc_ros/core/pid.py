"""A PID baseline: the discrete PID of ros2_control's ``control_toolbox``, on y_d - y.

What a ROS 2 user would put in front of a plant by default. The law is that of
``control_toolbox::Pid::compute_command`` (ros-controls/control_toolbox,
``control_toolbox/src/pid.cpp`` and ``include/control_toolbox/pid.hpp``, read
at the commit of its ``Add lyrical workflows`` change), written here for numpy
floats, not copied. At sample ``k`` with error ``e_k = y_d(t_k) - x_1(t_k)`` and
``dt_k = t_k - t_{k-1}``:

1. the error passes an exponential filter (``control_toolbox``'s
   ``filters::exponentialSmoothing``): ``ef_k = a e_k + (1 - a) ef_{k-1}``,
   ``ef_{-1} = 0``; ``a = 1`` (the default) is no filter, the Pid's own law;
2. the derivative is the backward difference of the filtered error,
   ``de_k = (ef_k - ef_{k-1}) / dt_k`` (the Pid's ``(error - p_error_last) / dt``,
   whose last error starts at 0 after a reset);
3. ``u_unsat = p e_k + I_k + d de_k`` with the integral term ``I_k`` of the
   samples before; ``u = clamp(u_unsat, u_min, u_max)``;
4. unless ``|e_k| <= error_deadband``, the integral term integrates by forward
   Euler, by the anti-windup strategy:

   - ``none``: ``I += dt_k i e_k``;
   - ``back_calculation``: ``I += dt_k (i e_k + (u - u_unsat) / T_t)``, with
     ``T_t = sqrt(d / i)`` when 0 is given and ``d != 0``, else ``p / i`` (the
     Pid's defaults); nothing when ``i = 0``;
   - ``conditional_integration``: ``I += dt_k i e_k`` unless the command is
     saturated and ``e_k u_unsat > 0``;

5. ``I = clamp(I, i_min, i_max)`` (``i_min <= 0 <= i_max``, as the Pid requires).

Beyond the Pid, optional and off by default: a feed-forward ``ff dy_d/dt(t_k)``
added to the command after the clamp of step 3 is not (the command sent is
``u + ff dy_d/dt``; with ff = 0 it is the Pid's ``u``). The first sample takes
``dt_0`` = the nominal sample period. The PID keeps no model of the delay or the
dead-zone: it sees them only through the plant (its ``u_delayed``, the controller's
record of ``D(v(t - tau))`` in the other methods, is 0; ``z_1 = -e``, the other signals 0,
its terms in ``extras``).

In the sampled-data interface of the suite, :meth:`PidController.command`
computes the sample's command and the states it leads to, and
:meth:`PidController.advance` commits them (the command itself is a pure
function of the states and ``(t, x)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .controller import ControlOutput
from .param_spec import MethodParameters, ParamSpec

#: Anti-windup strategies of ``control_toolbox::AntiWindupStrategy`` (lower case).
ANTIWINDUP_STRATEGIES = ("none", "back_calculation", "conditional_integration")
#: ``control_toolbox``'s default error deadband: the double epsilon.
DEFAULT_ERROR_DEADBAND = 2.220446049250313e-16


@dataclass(frozen=True)
class PidGains:
    """Gains and options of the PID.

    Attributes
    ----------
    p, i, d : float
        Proportional, integral and derivative gains.
    i_min, i_max : float
        Clamp of the integral term, ``i_min <= 0 <= i_max`` (infinite: none).
    u_min, u_max : float
        Clamp of the command, ``u_min < u_max`` (infinite: none).
    antiwindup : str
        One of :data:`ANTIWINDUP_STRATEGIES`.
    tracking_time_constant : float
        ``T_t >= 0`` of ``back_calculation`` (0: the Pid's default from the gains).
    error_deadband : float
        No integration while ``|e| <= error_deadband`` (>= 0).
    derivative_filter : float
        The filter coefficient ``a`` in (0, 1] of the error the derivative takes.
    feedforward : float
        Gain of ``dy_d/dt`` added to the command.
    """

    p: float
    i: float = 0.0
    d: float = 0.0
    i_min: float = -math.inf
    i_max: float = math.inf
    u_min: float = -math.inf
    u_max: float = math.inf
    antiwindup: str = "none"
    tracking_time_constant: float = 0.0
    error_deadband: float = DEFAULT_ERROR_DEADBAND
    derivative_filter: float = 1.0
    feedforward: float = 0.0

    def __post_init__(self):
        for name in ("p", "i", "d", "feedforward"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"pid.{name} must be finite, got {getattr(self, name)!r}")
        if self.antiwindup not in ANTIWINDUP_STRATEGIES:
            raise ValueError(f"pid.antiwindup must be one of {ANTIWINDUP_STRATEGIES}, "
                             f"got {self.antiwindup!r}")
        if not (self.i_min <= 0.0 <= self.i_max):
            raise ValueError(f"pid: the integral clamp needs i_min <= 0 <= i_max, got "
                             f"[{self.i_min!r}, {self.i_max!r}]")
        if not self.u_min < self.u_max:
            raise ValueError(f"pid: u_min ({self.u_min!r}) must be < u_max ({self.u_max!r})")
        if not (self.tracking_time_constant >= 0 and math.isfinite(self.tracking_time_constant)):
            raise ValueError(f"pid.tracking_time_constant must be finite and >= 0, got "
                             f"{self.tracking_time_constant!r}")
        if not self.error_deadband >= 0:
            raise ValueError(f"pid.error_deadband must be >= 0, got {self.error_deadband!r}")
        if not 0.0 < self.derivative_filter <= 1.0:
            raise ValueError(f"pid.derivative_filter must be in (0, 1], got "
                             f"{self.derivative_filter!r}")
        if self.antiwindup == "back_calculation" and self.i != 0.0 \
                and not self.effective_tracking_time_constant > 0:
            raise ValueError("pid.tracking_time_constant: back_calculation needs T_t > 0; the "
                             f"default from the gains is {self.effective_tracking_time_constant!r}"
                             " (give one)")

    @property
    def effective_tracking_time_constant(self) -> float:
        """``T_t`` as the Pid uses it: the given one, or its default from the gains."""
        if self.tracking_time_constant != 0.0 or self.i == 0.0:
            return self.tracking_time_constant
        if self.d != 0.0:
            return math.sqrt(self.d / self.i) if self.d / self.i > 0 else 0.0
        return self.p / self.i


@dataclass(frozen=True)
class PidState:
    """The PID's states: integral term, last filtered error, last sample time."""

    i_term: float = 0.0
    error_filtered: float = 0.0
    last_time: float | None = None


def pid_step(gains: PidGains, state: PidState, error: float, dt: float,
             yd_dot: float = 0.0) -> tuple[float, PidState, dict]:
    """One sample of the PID law (module docstring): the command and the next states.

    Parameters
    ----------
    gains : PidGains
    state : PidState
    error : float
        ``y_d - y`` at the sample.
    dt : float
        ``dt_k > 0``: the time since the previous sample.
    yd_dot : float
        ``dy_d/dt`` at the sample (for the feed-forward).

    Returns
    -------
    command : float
    next_state : PidState
    terms : dict
        ``p_term``, ``i_term`` (the one used), ``d_term``, ``error_filtered``,
        ``u_unsaturated``, ``saturated`` (1.0 or 0.0).
    """
    if not dt > 0:
        raise ValueError(f"pid: dt must be > 0, got {dt!r}")
    a = gains.derivative_filter
    filtered = a * error + (1.0 - a) * state.error_filtered
    d_error = (filtered - state.error_filtered) / dt
    p_term = gains.p * error
    d_term = gains.d * d_error
    i_term = state.i_term
    unsat = p_term + i_term + d_term
    command = min(max(unsat, gains.u_min), gains.u_max)
    saturated = command != unsat
    if not abs(error) <= gains.error_deadband:
        if gains.antiwindup == "back_calculation":
            if gains.i != 0.0:
                t_t = gains.effective_tracking_time_constant
                i_term += dt * (gains.i * error + (command - unsat) / t_t)
        elif gains.antiwindup == "conditional_integration":
            if not (saturated and error * unsat > 0):
                i_term += dt * gains.i * error
        else:
            i_term += dt * gains.i * error
    i_term = min(max(i_term, gains.i_min), gains.i_max)
    terms = {"p_term": p_term, "i_term": state.i_term, "d_term": d_term,
             "error_filtered": filtered, "u_unsaturated": unsat,
             "saturated": 1.0 if saturated else 0.0}
    return (command + gains.feedforward * yd_dot, replace(state, i_term=i_term,
                                                           error_filtered=filtered), terms)


class PidController:
    """The PID on ``y_d - x_1`` in the suite's controller interface.

    Parameters
    ----------
    gains : PidGains
    reference : reference object
        ``y_d(t)`` with ``derivative(t)``.
    n : int
        The plant's order (the state's length).
    period : float
        The nominal sample period: ``dt_0`` of the first sample.
    """

    def __init__(self, gains: PidGains, reference, n: int, period: float):
        if n < 1:
            raise ValueError(f"pid: the order n must be >= 1, got {n}")
        if not period > 0:
            raise ValueError(f"pid: the sample period must be > 0, got {period!r}")
        self.gains = gains
        self.reference = reference
        self.n = n
        self.period = float(period)
        self.reset()

    def reset(self) -> None:
        """The Pid's reset: integral term, last error and time back to zero / none."""
        self.pid_state = PidState()
        self._pending = None

    def set_gains(self, gains: PidGains) -> None:
        """Replace the gains between samples; the states are kept."""
        self.gains = gains

    def set_parameters(self, params: dict) -> None:
        """Apply a (validated) flat parameter dict's ``pid.*`` between samples."""
        self.set_gains(pid_gains_from_params(params))

    def command(self, t: float, x) -> ControlOutput:
        """The command at sample time ``t`` from the plant state ``x``."""
        x = list(map(float, x))
        if len(x) != self.n:
            raise ValueError(f"pid: state has {len(x)} entries, expected {self.n}")
        last = self.pid_state.last_time
        dt = self.period if last is None else t - last
        if not dt > 0:
            raise ValueError(f"pid: sample time {t!r} is not after the last one {last!r}")
        yd = self.reference(t)
        error = yd - x[0]
        v, next_state, terms = pid_step(self.gains, self.pid_state, error, dt,
                                        self.reference.derivative(t))
        self._pending = replace(next_state, last_time=float(t))
        zeros = [0.0] * self.n
        return ControlOutput(v=v, z=[-error] + [0.0] * (self.n - 1), mu=zeros, d_hat=zeros,
                             w_norm=zeros, alpha=[0.0] * (self.n - 1), u_delayed=0.0,
                             extras=terms)

    def advance(self, dt: float) -> None:
        """Commit the states the last :meth:`command` computed (the PID has no flow)."""
        if self._pending is None:
            raise RuntimeError("pid: advance() called before command()")
        if not dt > 0:
            raise ValueError(f"pid: dt must be > 0, got {dt!r}")
        self.pid_state, self._pending = self._pending, None

    def update(self, t: float, x, dt: float) -> ControlOutput:
        """``command(t, x)`` then ``advance(dt)``; returns the command's output."""
        out = self.command(t, x)
        self.advance(dt)
        return out

    def state_is_finite(self) -> bool:
        """Whether the integral term and the filtered error are finite."""
        return math.isfinite(self.pid_state.i_term) and \
            math.isfinite(self.pid_state.error_filtered)


def pid_gains_from_params(params: dict) -> PidGains:
    """The PID's gains from a (validated) flat parameter dict (``pid.*``)."""
    return PidGains(
        p=params["pid.p"], i=params["pid.i"], d=params["pid.d"],
        i_min=params["pid.i_min"], i_max=params["pid.i_max"],
        u_min=params["pid.u_min"], u_max=params["pid.u_max"],
        antiwindup=params["pid.antiwindup"],
        tracking_time_constant=params["pid.tracking_time_constant"],
        error_deadband=params["pid.error_deadband"],
        derivative_filter=params["pid.derivative_filter"],
        feedforward=params["pid.feedforward"])


# --- the PID baseline's parameters (control_toolbox's discrete Pid on y_d - y) -----------
# 1e300 stands for the Pid's infinite clamps (the schema's doubles are finite).
_C = ("controller",)
PID_NO_CLAMP = 1e300
PID_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("pid.p", "double", 10.0, "pid: proportional gain", _C, live=True),
    ParamSpec("pid.i", "double", 0.0, "pid: integral gain", _C, live=True),
    ParamSpec("pid.d", "double", 0.0, "pid: derivative gain (on the filtered error)", _C,
              live=True),
    ParamSpec("pid.i_min", "double", -PID_NO_CLAMP, "pid: lower clamp of the integral term "
              "(<= 0; -1e300: none)", _C, live=True),
    ParamSpec("pid.i_max", "double", PID_NO_CLAMP, "pid: upper clamp of the integral term "
              "(>= 0; 1e300: none)", _C, live=True),
    ParamSpec("pid.u_min", "double", -PID_NO_CLAMP, "pid: lower clamp of the command "
              "(-1e300: none)", _C, live=True),
    ParamSpec("pid.u_max", "double", PID_NO_CLAMP, "pid: upper clamp of the command "
              "(> u_min; 1e300: none)", _C, live=True),
    ParamSpec("pid.antiwindup", "string", "none",
              "pid: anti-windup strategy: none, back_calculation (tracking time constant) or "
              "conditional_integration (control_toolbox's)", _C,
              choices=("none", "back_calculation", "conditional_integration"), live=True),
    ParamSpec("pid.tracking_time_constant", "double", 0.0,
              "pid: back_calculation's T_t >= 0 (0: sqrt(d / i), or p / i when d = 0)", _C,
              minimum=0.0, live=True),
    ParamSpec("pid.error_deadband", "double", 2.220446049250313e-16,
              "pid: no integration while |e| <= this (>= 0)", _C, minimum=0.0, live=True),
    ParamSpec("pid.derivative_filter", "double", 1.0,
              "pid: exponential filter coefficient a in (0, 1] of the error the derivative "
              "takes (1: none)", _C, positive=True, live=True),
    ParamSpec("pid.feedforward", "double", 0.0,
              "pid: gain of the feed-forward of dy_d/dt added to the command (0: none)", _C,
              live=True),
)


def _rule_pid(p):
    """The Pid's own rules on its clamps, filter and back-calculation time constant."""
    low, high = p.get("pid.i_min"), p.get("pid.i_max")
    if low is not None and low > 0:
        return "pid.i_min", f"must be <= 0, got {low!r}"
    if high is not None and high < 0:
        return "pid.i_max", f"must be >= 0, got {high!r}"
    low, high = p.get("pid.u_min"), p.get("pid.u_max")
    if low is not None and high is not None and not low < high:
        return "pid.u_max", f"must be > pid.u_min ({low!r}), got {high!r}"
    a = p.get("pid.derivative_filter")
    if a is not None and a > 1:
        return "pid.derivative_filter", f"must be in (0, 1], got {a!r}"
    if p.get("pid.antiwindup") == "back_calculation" and p.get("pid.i", 0.0) != 0.0 \
            and p.get("pid.tracking_time_constant", 0.0) == 0.0:
        i, d, gain = p.get("pid.i", 0.0), p.get("pid.d", 0.0), p.get("pid.p", 0.0)
        default = (d / i if d / i > 0 else 0.0) if d != 0.0 else gain / i
        if not default > 0:
            return "pid.tracking_time_constant", (
                f"back_calculation needs T_t > 0 and its default from the gains is not (d = "
                f"{d:g}, i = {i:g}, p = {gain:g}): give one")
    return None


PID_GROUP = MethodParameters("pid", "the PID baseline (method pid)", PID_SPECS,
                                  rules=(_rule_pid,))
