"""The common schema: the parameters every run shares, and their rules.

:data:`SCHEMA` holds what every run shares (order, sampling, delay, dead-zone, reference,
plant, node and run parameters); :data:`RULES` are the cross-parameter rules on them,
each ``rule(params) -> (name, message) or None`` over a (partial) parameter dict. The
methods' own parameters are their groups (:mod:`.param_registry`); the validator
(:func:`dosc_ros.core.parameters.validate`) checks both.
"""

from __future__ import annotations

import math
import re
from typing import Callable

from .param_registry import method_names, registered_method
from .param_spec import ParamSpec
from .plant_registry import PlantReferenceError, known_names, nominal_plant
from .plants import check_coefficients
from .work_limits import MAX_PLANT_SUBSTEPS, MAX_SAMPLES, MAX_STATE_QUEUE, over_limit

_ALL = ("plant", "actuator", "controller")
_PC = ("plant", "controller")
_AC = ("actuator", "controller")
_C = ("controller",)


def plant_names() -> tuple:
    """The plant names known without ``:`` (built-in and installed entry points); any
    ``module:attribute`` is a plant name too (:mod:`.plant_registry`)."""
    return tuple(known_names())


# --- an external plant over ROS 2's standard interfaces (docs/own-plant.md) ---
#: The ``sensor_msgs/JointState`` fields a state may come from (``extra1..extraM``: the
#: entries of the further ``joint_states/extra`` topic, for a plant with more states).
JOINT_STATE_FIELDS = ("position", "velocity", "effort")
_PLANT_INTERFACE = (
    ParamSpec("plant_interface", "string", "suite",
              "suite: the plant speaks the suite's plant/state and actuator/torque "
              "(Float64MultiArray); joint_state: an external plant publishes "
              "sensor_msgs/JointState on joint_states and takes the torque as a forward "
              "command (std_msgs/Float64MultiArray data = [u]) on effort_controller/commands",
              _ALL, choices=("suite", "joint_state")),
    ParamSpec("joint_state.joint", "string", "",
              "joint_state: the joint whose entries are read (empty: the message must hold "
              "exactly one joint)", ("plant", "controller")),
    ParamSpec("joint_state.fields", "string_array", list(JOINT_STATE_FIELDS),
              "joint_state: the field that gives x_i, n entries among position, velocity, "
              "effort and extra1..extraM (entry m of joint_states/extra)", _C),
    ParamSpec("joint_state.scales", "double_array", [1.0, 1.0, 1.0],
              "joint_state: x_i = scale_i times its field (e.g. effort / inertia), n entries",
              _C),
)


def _rule_plant_interface(p):
    """With ``plant_interface: joint_state``: n fields, each a JointState field or an
    ``extra<m>`` (m >= 1) and none twice, n finite nonzero scales."""
    if p.get("plant_interface") != "joint_state":
        return None
    n = p.get("n", 3)
    fields = p.get("joint_state.fields")
    if fields is not None:
        fields = list(fields)
        if len(fields) != n:
            return "joint_state.fields", f"must have n = {n} entries, got {len(fields)}"
        for j, field in enumerate(fields):
            if field not in JOINT_STATE_FIELDS and not re.fullmatch(r"extra[1-9][0-9]*", field):
                return "joint_state.fields", (
                    f"entry {j} must be one of {', '.join(JOINT_STATE_FIELDS)} or extra1, "
                    f"extra2, ..., got {field!r}")
            if fields.index(field) != j:
                return "joint_state.fields", f"entry {j} repeats {field!r}"
    scales = p.get("joint_state.scales")
    if scales is not None:
        if len(list(scales)) != n:
            return "joint_state.scales", f"must have n = {n} entries, got {len(list(scales))}"
        for j, scale in enumerate(scales):
            if scale == 0:
                return "joint_state.scales", f"entry {j} must be nonzero, got {scale!r}"
    # No applied torque comes back over JointState: offline as over ROS (simulate = run).
    if p.get("method") == "predictor" and p.get("predictor.applied_input") == "measured":
        return "predictor.applied_input", ("measured takes the torque the suite's plant "
                                           "reports on plant/state; with plant_interface: "
                                           "joint_state set it to committed")
    return None


SCHEMA: tuple[ParamSpec, ...] = (
    ParamSpec("n", "integer", 3, "system order n >= 2", _ALL, minimum=2),
    ParamSpec("dt", "double", 0.001, "sample period (s)", _ALL, positive=True),
    ParamSpec("duration", "double", 30.0, "simulated time of a run (s)", _ALL, positive=True),
    ParamSpec("tau.offset", "double", 1.0,
              "input delay tau(t) = offset + amplitude sin(frequency t) (s)", _AC, minimum=0.0),
    ParamSpec("tau.amplitude", "double", 0.0, "amplitude of the delay's sinusoid (s)", _AC),
    ParamSpec("tau.frequency", "double", 1.0, "frequency of the delay's sinusoid (rad/s)", _AC),
    # The plant declares the dead-zone too: its observer ground truth contains D(v) - m v.
    ParamSpec("deadzone.m", "double", 1.0, "dead-zone slope m > 0", _ALL, positive=True),
    ParamSpec("deadzone.b_r", "double", 2.0, "dead-zone right break point b_r > 0", _ALL,
              positive=True),
    ParamSpec("deadzone.b_l", "double", -2.0, "dead-zone left break point b_l < 0", _ALL),
    ParamSpec("reference.amplitudes", "double_array", [0.5, 0.5],
              "y_d(t) = sum a_k sin(w_k t + phi_k): amplitudes a_k", _C),
    ParamSpec("reference.frequencies", "double_array", [1.0, 0.5], "frequencies w_k (rad/s)", _C),
    ParamSpec("reference.phases", "double_array", [0.0, math.pi / 2], "phases phi_k (rad)", _C),
    # The controller declares the plant's name only for the oracle bound
    # (predictor-true-f), which is given the true f; admissible methods ignore it.
    ParamSpec("plant", "string", "example1",
              "the plant: a built-in name (example1, example2, example2-shifted-disturbance), "
              "module:attribute (a factory returning a StrictFeedbackPlant, or one), or the "
              "name of an installed entry point of the group dosc_ros.plants; its order must "
              "be n", ("plant", "controller"), choices=None),
    ParamSpec("plant_coefficients", "double_array", [],
              "the coefficients the plant declares, in its own order (Example 1: a1..a7 of f; "
              "Example 2: D, B, M, K_m, H, N, each > 0); empty: the plant's nominal values",
              ("plant", "controller")),
    ParamSpec("x0", "double_array", [0.5, 0.0, 0.0], "initial plant state", ("plant",),
              length="n"),
    ParamSpec("plant_substeps", "integer", 1,
              "RK4 steps of the simulated plant per sample (a fidelity option of the plant, "
              "for a plant driven where it is stiff; 1: one step of dt)", ("plant",),
              minimum=1),
    ParamSpec("divergence_bound", "double", 1000.0,
              "a run stops as diverged when any |x_i| exceeds this", ("plant",), positive=True),
    # The plant's disturbances d_i(t) as configuration (the controller never reads them).
    # Defaults: Example 1's (the paper's; the default plant), as four sinusoid terms.
    ParamSpec("disturbance.source", "string", "plant",
              "plant: the registered plant's own d(t) (the paper's for example1/example2); "
              "parameters: d_i(t) = sum of a_k sin(w_k t + phi_k) over the disturbance.* "
              "terms whose channel is i", ("plant",), choices=("plant", "parameters")),
    ParamSpec("disturbance.amplitudes", "double_array", [0.5, 1.0, 1.0, 0.5],
              "disturbance terms: amplitudes a_k", ("plant",)),
    ParamSpec("disturbance.frequencies", "double_array", [1.0, 0.5, 0.2, 0.1],
              "disturbance terms: frequencies w_k (rad/s)", ("plant",)),
    ParamSpec("disturbance.phases", "double_array", [math.pi / 2, 0.0, 0.0, math.pi / 2],
              "disturbance terms: phases phi_k (rad; pi/2 makes a cosine)", ("plant",)),
    ParamSpec("disturbance.channels", "double_array", [1.0, 2.0, 3.0, 3.0],
              "disturbance terms: the channel i (1..n) of d_i each term adds to", ("plant",)),
    ParamSpec("method", "string", "paper", "controller method", _C),
    # -- node-only parameters (the ROS node suite; the offline simulator ignores them) --
    ParamSpec("mode", "string", "lockstep",
              "lockstep: the plant advances a sample only when its torque has come; "
              "realtime: the plant integrates on a wall-clock timer", _ALL,
              choices=("lockstep", "realtime")),
    ParamSpec("silence_timeout", "double", 5.0,
              "seconds a node waits for its expected input before reporting the upstream "
              "node silent", _ALL, positive=True),
    ParamSpec("retry_period", "double", 0.5,
              "lock-step: seconds after which the plant re-publishes state k when torque k "
              "has not come (the other nodes answer a repeat from their cache)", ("plant",),
              positive=True),
    ParamSpec("autostart", "bool", True,
              "start the loop once the plant's links are matched (false: wait for a "
              "message on plant/start)", ("plant",)),
    ParamSpec("record_dir", "string", "",
              "directory where the node streams its record (plant: disturbance truth, "
              "controller: internals, actuator: the torques sent to an external plant) for "
              "`dosc-ros run`; empty: none (the topics are published while something reads "
              "them)", _ALL),
    ParamSpec("publish_clock", "bool", True,
              "publish the simulated time on /clock (rosgraph_msgs/Clock)", ("plant",)),
    # Issue 25: what a node started on its own does once its run has ended.
    ParamSpec("linger_after_run", "double", 10.0,
              "seconds a node process stays up after its run ended (finished, diverged, "
              "stalled), for late readers of its status and diagnostics, then exits 0; "
              "< 0: until stopped (`dosc-ros run` sets -1 and stops its nodes itself)",
              ("plant", "actuator", "controller")),
    # The nodes are lifecycle (managed) nodes (docs/ros.md).
    ParamSpec("managed", "bool", False,
              "false: the node configures and activates itself at start-up (a node started "
              "by hand); true: it waits, unconfigured, for a lifecycle manager (`dosc-ros "
              "run` sets true and drives it; `ros2 lifecycle set`) to configure and "
              "activate it", ("plant", "actuator", "controller")),
    ParamSpec("release_ahead", "bool", True,
              "lock-step: release each torque once the recorded commands fix it, up to 32 "
              "samples ahead of the newest command (false: each torque waits for its own "
              "command, a ring); `dosc-ros run --nodes` sets false, since across hosts the "
              "records go over DDS to a recorder that must keep up with the loop",
              ("actuator",)),
    ParamSpec("watchdog_timeout", "double", 0.5,
              "real time: seconds without a controller command (once the plant runs) after "
              "which the actuator releases zero torque for each new plant state, a safe stop, "
              "until commands resume (lock-step needs none: the plant waits for its torque)",
              ("actuator",), positive=True),
    ParamSpec("state_queue_depth", "integer", 1,
              "real time: plant states the controller queues while it is busy; 1 acts on the "
              "newest state only (skipping those that came meanwhile: right when the delay is "
              "shorter than the loop's latency); N > 1 answers every state in order, up to N "
              "behind, so that with a long delay, whose commands are released much later, a "
              "stall skips no sample", _C, minimum=1),
    ParamSpec("run_id", "string", "",
              "the run this node belongs to (set by `dosc-ros run`: 8 to 32 lowercase hex "
              "digits); loop and record messages carry it and a node takes only its own run's; "
              "empty: no run identity (a standalone node takes any message)", _ALL),
    *_PLANT_INTERFACE,
    # --- a MuJoCo model as the plant (dosc_ros/mujoco_plant; docs/mujoco.md) ---
    ParamSpec("mujoco.model", "string", "",
              "the MJCF file of a MuJoCo plant (mujoco_plant_node, dosc_ros.mujoco_plant); a "
              "relative path is looked up in the current directory, then in the package's "
              "folder (config/models/); empty: the shipped config/models/one_link_arm.xml",
              _PC),
    ParamSpec("mujoco.joint", "string", "",
              "the MuJoCo model's joint served (hinge or slide, driven by one actuator); "
              "empty: the model's only actuated joint", _PC),
    ParamSpec("mujoco.substeps", "integer", 1,
              "MuJoCo steps per sample (the model's timestep is set to dt / substeps)",
              ("plant",), minimum=1),
    # --- a real-time run's quality (issue 22; dosc_ros/commands/run.py)
    ParamSpec("missed_tolerance", "double", 0.001,
              "real time: share of the samples (0..1) that may miss their torque (integrated "
              "with the held one) in a run summary.json still calls clean; above it the run "
              "warns and its quality is degraded", ("plant",), minimum=0.0),
)

#: The common schema's specs by name.
_BY_NAME = {spec.name: spec for spec in SCHEMA}


#: Cross-parameter rules: (parameters involved, check(params) -> message or None).
def _rule_bl(p):
    if "deadzone.b_l" in p and p["deadzone.b_l"] >= 0:
        return "deadzone.b_l", f"must be < 0, got {p['deadzone.b_l']!r}"
    return None


def _rule_duration(p):
    if "duration" in p and "dt" in p and p["duration"] < p["dt"]:
        return "duration", f"must be >= dt ({p['dt']}), got {p['duration']!r}"
    return None


def _rule_tau(p):
    if "tau.offset" not in p:
        return None
    a, w = p.get("tau.amplitude", 0.0), p.get("tau.frequency", 1.0)
    if p["tau.offset"] - abs(a) < 0:
        return "tau.amplitude", (f"tau(t) would go negative: need tau.offset >= |tau.amplitude| "
                                 f"({p['tau.offset']} < {abs(a)})")
    if abs(a * w) >= 1:
        return "tau.amplitude", (f"|tau.amplitude * tau.frequency| = {abs(a * w):g} >= 1: "
                                 "the release time t - tau(t) would run backwards")
    return None


def _rule_reference(p):
    names = ("reference.amplitudes", "reference.frequencies", "reference.phases")
    if all(name in p for name in names):
        lengths = [len(list(p[name])) for name in names]
        if len(set(lengths)) != 1:
            return "reference.phases", (f"reference amplitudes, frequencies and phases must "
                                        f"have equal lengths, got {lengths}")
    return None


def _rule_disturbance(p):
    """Equal lengths, at least one term, channels integers in 1..n."""
    names = ("disturbance.amplitudes", "disturbance.frequencies", "disturbance.phases",
             "disturbance.channels")
    if not all(name in p for name in names):
        return None
    lengths = [len(list(p[name])) for name in names]
    for name, length in zip(names[1:], lengths[1:]):
        if length != lengths[0]:
            return name, (f"must have as many entries as disturbance.amplitudes "
                          f"({lengths[0]}), got {length}")
    if lengths[0] == 0:
        return "disturbance.amplitudes", "must have at least one term (amplitude 0 for none)"
    n = p.get("n", 3)
    if p.get("disturbance.source") == "plant" and \
            list(p["disturbance.channels"]) == _BY_NAME["disturbance.channels"].default:
        return None    # the unread default terms (n = 3): they need not fit another n
    for j, channel in enumerate(p["disturbance.channels"]):
        error = channel_error(j, channel, n)
        if error is not None:
            return "disturbance.channels", error
    return None


def channel_error(j: int, channel, n: int) -> str | None:
    """Why term ``j``'s channel (a ROS 2 double) is not an integer in ``1..n``, or None."""
    if channel == int(channel) and 1 <= channel <= n:
        return None
    return f"entry {j} must be an integer in 1..n = {n}, got {channel!r}"


def _rule_choices(p):
    if "method" in p and p["method"] not in method_names():
        return "method", f"unknown method {p['method']!r}; known: {list(method_names())}"
    return rule_plant_order(p)


def plant_of(p):
    """The nominal plant ``p["plant"]`` names (cached), or None when unset or unresolved."""
    if "plant" not in p:
        return None
    try:
        return nominal_plant(p["plant"])
    except PlantReferenceError:
        return None


def rule_plant_order(p):
    """``plant`` resolves to a plant, and its order is ``n``."""
    if "plant" not in p:
        return None
    try:
        plant = nominal_plant(p["plant"])
    except PlantReferenceError as exc:
        return "plant", exc.reason
    if "n" in p and p["n"] != plant.n:
        return "n", (f"plant {p['plant']!r} has order {plant.n}, got n = {p['n']} "
                     f"(set n: {plant.n})")
    return None


def _rule_plant_coefficients(p):
    """The coefficients' number and range the plant declares (empty: its nominal ones)."""
    values, plant = p.get("plant_coefficients"), plant_of(p)
    if not values or plant is None:
        return None
    try:
        check_coefficients(plant.coefficients, values, p["plant"])
    except ValueError as exc:
        return "plant_coefficients", str(exc).split(": ", 1)[1]
    return None


def _rule_samples(p):
    dt, duration = p.get("dt"), p.get("duration")
    if dt is None or duration is None or not dt > 0:
        return None
    samples = duration / dt
    if samples > MAX_SAMPLES:
        return "duration", (f"duration / dt = {duration:g} / {dt:g} = {samples:.3g} samples, "
                            f"more than the limit of {MAX_SAMPLES:.0e}: shorten duration or "
                            "raise dt")
    return None


def _rule_x0(p):
    bound, x0 = p.get("divergence_bound"), p.get("x0")
    if bound is None or x0 is None:
        return None
    for i, value in enumerate(x0):
        if abs(value) > bound:
            return "x0", (f"|x0[{i}]| = {abs(value):g} exceeds divergence_bound {bound:g}: "
                          "the run would stop as diverged before its first sample")
    return None


def _rule_run_id(p):
    run_id = p.get("run_id")
    if run_id and not re.fullmatch(r"[0-9a-f]{8,32}", run_id):
        return "run_id", f"expected 8 to 32 lowercase hex digits (or empty), got {run_id!r}"
    return None


def _rule_positive_delay(p):
    """A method that needs tau(t) > 0 at every t (the Padé approximation of e^(-tau s))."""
    method = registered_method(p.get("method"))
    if method is not None and method.needs_positive_delay and "tau.offset" in p:
        lowest = p["tau.offset"] - abs(p.get("tau.amplitude", 0.0))
        if not lowest > 0:
            return "tau.offset", (f"method {method.name} needs tau(t) > 0, got "
                                  f"min tau(t) = {lowest:g}")
    return None


def _rule_work_bounds(p):
    """Refuse a common parameter whose implied work (steps a sample, terms, memory) is
    beyond what a run can do, naming what it implies and the limit (the methods' groups
    bound their own: the prediction's steps, the RBF centres, the AR forecaster)."""
    bounded = (("plant_substeps", p.get("plant_substeps"), MAX_PLANT_SUBSTEPS,
                "RK4 steps of the plant every sample"),
               ("state_queue_depth", p.get("state_queue_depth"), MAX_STATE_QUEUE,
                "plant states queued in memory"))
    broken = over_limit(p, bounded, ("reference.amplitudes", "disturbance.amplitudes"))
    if broken:
        return broken
    if p.get("missed_tolerance", 0.0) > 1:
        return "missed_tolerance", (f"must be a share of the samples, <= 1, got "
                                    f"{p['missed_tolerance']!r}")
    return None


#: The common rules; each method group brings its own
#: (:class:`~dosc_ros.core.param_spec.MethodParameters`).
RULES: tuple[Callable[[dict], tuple | None], ...] = (
    _rule_bl, _rule_duration, _rule_tau, _rule_reference, _rule_choices,
    _rule_disturbance, _rule_positive_delay, _rule_run_id,
    _rule_plant_coefficients, _rule_samples, _rule_x0, _rule_work_bounds,
    _rule_plant_interface)


