"""The suite's parameters: one flat, ROS-style namespace, its schema and its rules.

The same names are used in the YAML files under ``config/`` (ROS 2
``ros__parameters`` blocks), by the offline simulator and by the ROS nodes,
which declare them with descriptors built from this schema and validate
every change with :func:`validate`. Nested YAML keys become dotted names
(``deadzone: {m: 1}`` is ``deadzone.m``), as ROS 2 does.

:data:`SCHEMA` holds what every run shares (order, sampling, delay, dead-zone, reference,
plant, node and run parameters). Each controller method owns its parameters: its module
defines a :class:`MethodParameters` group (specs and rules, next to the code that reads
them) and the method registry (:mod:`.methods`, above this module) hands the groups over
with :func:`register_method_parameters`. A controller node declares the common
parameters and its method's groups only (:func:`node_parameters`); :func:`validate`
checks every registered group, so a params file may keep another method's parameters
(``--method`` switches methods on the same file): they are checked by their own method's
specs and rules and not read.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from .plant_registry import PlantReferenceError, known_names, nominal_plant
from .plants import check_coefficients


class ConfigError(ValueError):
    """A configuration value that breaks a rule; the message names the parameter."""

    def __init__(self, name: str, message: str):
        super().__init__(f"{name}: {message}")
        self.name = name


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    Attributes
    ----------
    name : str
    kind : str
        ``double``, ``integer``, ``string``, ``bool``, ``double_array`` or
        ``string_array``.
    default : Any
    description : str
    nodes : tuple of str
        The nodes that declare it (``plant``, ``actuator``, ``controller``).
    positive : bool
        Every value must be > 0 (a ``ParameterDescriptor`` range for scalars).
    choices : tuple or None
        Allowed strings.
    length : str or None
        For arrays: ``n`` or ``n-1`` (checked against the parameter ``n``).
    live : bool
        May change while a run is going.
    """

    name: str
    kind: str
    default: Any
    description: str
    nodes: tuple
    positive: bool = False
    choices: tuple | None = None
    length: str | None = None
    live: bool = False
    minimum: float | None = None


_ALL = ("plant", "actuator", "controller")
_PC = ("plant", "controller")
_AC = ("actuator", "controller")
_C = ("controller",)


@dataclass(frozen=True)
class MethodParameters:
    """The parameters one or more methods own: their specs and cross-parameter rules.

    Attributes
    ----------
    group : str
        A short name (``paper``, ``rbf``, ``predictor``, ``pade``, ``pid``).
    title : str
        What the group is, for the docs' table heading.
    specs : tuple of ParamSpec
    rules : tuple of callables
        ``rule(params) -> (name, message) or None``, as :data:`RULES`; each sees the whole
        (partial) parameter dict and checks only what it finds.
    """

    group: str
    title: str
    specs: tuple
    rules: tuple = ()


#: The registered groups (group name -> MethodParameters), filled by the method registry.
_GROUPS: dict = {}


def register_method_parameters(group: MethodParameters) -> None:
    """Add a method's parameter group to the specs :func:`validate` knows (idempotent).

    Raises
    ------
    ValueError
        A spec whose name is taken by the common schema or by another group.
    """
    if _GROUPS.get(group.group) is group:
        return
    for spec in group.specs:
        owner = SPEC_BY_NAME.get(spec.name)
        if owner is not None and owner is not spec:
            raise ValueError(f"parameter group {group.group!r}: {spec.name} is already a "
                             "parameter of another group or of the common schema")
    _GROUPS[group.group] = group
    SPEC_BY_NAME.update({spec.name: spec for spec in group.specs})


def method_groups(method: str | None) -> tuple | None:
    """The names of the parameter groups ``method`` reads, or None for an unknown method."""
    entry = _METHODS.get(method) if isinstance(method, str) else None
    if entry is None:
        return None
    return tuple(group.group for group in entry.parameters)


def group_of(name: str) -> str | None:
    """The group that owns parameter ``name`` (None: the common schema or unknown)."""
    for group in _GROUPS.values():
        if any(spec.name == name for spec in group.specs):
            return group.group
    return None


def parameter_groups() -> tuple:
    """The registered :class:`MethodParameters`, in registration order."""
    return tuple(_GROUPS.values())


#: The controller methods the schema accepts (name -> method). The registry above the
#: schema, :mod:`dosc_ros.core.methods`, hands itself over when it is imported, which
#: importing anything of ``dosc_ros.core`` does (its ``__init__`` imports it).
_METHODS: dict = {}


def use_method_registry(registry: dict) -> None:
    """Check ``method`` against ``registry`` (name -> an object with ``needs_positive_delay``
    and ``parameters``, its tuple of :class:`MethodParameters`)."""
    global _METHODS
    _METHODS = registry


def method_names() -> tuple:
    """The registered method names."""
    return tuple(_METHODS)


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
    # Issue 23 item 4: the nodes are lifecycle (managed) nodes (docs/ros.md).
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

#: Every known spec by name: the common schema's, then each registered group's (kept up to
#: date in place by :func:`register_method_parameters`).
SPEC_BY_NAME = {spec.name: spec for spec in SCHEMA}


def all_specs() -> tuple[ParamSpec, ...]:
    """The common schema's specs, then every registered method group's."""
    return SCHEMA + tuple(spec for group in _GROUPS.values() for spec in group.specs)


def defaults() -> dict:
    """Every parameter's default value (the common ones and every method's)."""
    return {s.name: (list(s.default) if isinstance(s.default, list) else s.default)
            for s in all_specs()}


def node_parameters(node: str, method: str | None = None) -> tuple[ParamSpec, ...]:
    """The specs a node declares.

    With ``method``, the common specs of ``node`` and those of the method's groups (what a
    controller running ``method`` declares; an unknown method: the common ones only);
    without, the common specs and every group's (everything a node of that role may take).
    """
    if method is None:
        specs = all_specs()
    else:
        wanted = method_groups(method) or ()
        specs = SCHEMA + tuple(spec for name in wanted for spec in _GROUPS[name].specs)
    return tuple(s for s in specs if node in s.nodes)


def _finite(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(name, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(name, f"must be finite, got {value!r}")


def _check_one(spec: ParamSpec, value, n: int | None):
    name = spec.name
    if spec.kind == "double":
        _finite(name, value)
        if spec.positive and value <= 0:
            raise ConfigError(name, f"must be > 0, got {value!r}")
        if spec.minimum is not None and value < spec.minimum:
            raise ConfigError(name, f"must be >= {spec.minimum}, got {value!r}")
    elif spec.kind == "integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(name, f"must be an integer, got {value!r}")
        if spec.minimum is not None and value < spec.minimum:
            raise ConfigError(name, f"must be >= {int(spec.minimum)}, got {value!r}")
    elif spec.kind == "string":
        if not isinstance(value, str):
            raise ConfigError(name, f"must be a string, got {value!r}")
        if spec.choices is not None and value not in spec.choices:
            raise ConfigError(name, f"unknown option {value!r}; known: {list(spec.choices)}")
    elif spec.kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(name, f"must be true or false, got {value!r}")
    elif spec.kind == "double_array":
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
            raise ConfigError(name, f"must be a list of numbers, got {value!r}")
        values = list(value)
        for j, item in enumerate(values):
            _finite(f"{name}[{j}]", item)
            if spec.positive and item <= 0:
                raise ConfigError(name, f"every entry must be > 0, got {item!r} at index {j}")
        if spec.length is not None and n is not None:
            want = n if spec.length == "n" else n - 1
            if len(values) != want:
                raise ConfigError(name, f"must have {want} entries ({spec.length} with n = {n}), "
                                        f"got {len(values)}")
    elif spec.kind == "string_array":
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable) \
                or not all(isinstance(item, str) for item in value):
            raise ConfigError(name, f"must be a list of strings, got {value!r}")
    else:  # pragma: no cover - schema error
        raise AssertionError(spec.kind)


def _sized_for_method(name: str, p: dict) -> bool:
    """Whether ``name``'s length is checked against n for the method of ``p``.

    Another method's array left at its (n = 3) default is not read, so it need not fit n:
    a user of order n != 3 gives the arrays of the method they run. Every array given is
    checked; with no known method every array is checked.
    """
    group, wanted = group_of(name), method_groups(p.get("method"))
    value = p.get(name)
    return group is None or wanted is None or group in wanted or \
        not isinstance(value, (list, tuple)) or list(value) != SPEC_BY_NAME[name].default


def reads_group(p: dict, group: str) -> bool:
    """Whether the method of ``p`` reads ``group`` (True when no known method is named)."""
    wanted = method_groups(p.get("method"))
    return wanted is None or group in wanted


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
            list(p["disturbance.channels"]) == SPEC_BY_NAME["disturbance.channels"].default:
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
    return _rule_plant_order(p)


def plant_of(p):
    """The nominal plant ``p["plant"]`` names (cached), or None when unset or unresolved."""
    if "plant" not in p:
        return None
    try:
        return nominal_plant(p["plant"])
    except PlantReferenceError:
        return None


def _rule_plant_order(p):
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




#: The most samples a run may have (duration / dt): 1e9 is 11.6 days at dt = 1 ms. A run
#: also has to fit in memory and on the disk; the commands check that before they start.
MAX_SAMPLES = 10 ** 9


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
    method = _METHODS.get(p.get("method"))
    if method is not None and method.needs_positive_delay and "tau.offset" in p:
        lowest = p["tau.offset"] - abs(p.get("tau.amplitude", 0.0))
        if not lowest > 0:
            return "tau.offset", (f"method {method.name} needs tau(t) > 0, got "
                                  f"min tau(t) = {lowest:g}")
    return None


# --- bounds on the work a parameter implies (issue 22 item 5) ----------------------------
#: RK4 steps one sample's prediction may take: (tau.offset + |tau.amplitude|) / max_step.
#: Measured: 2e4 steps took 11 ms a sample (Example 1, predictor); 1e6 is about half a
#: second a sample and 8 MB per array of step inputs (predictor.max_step 1e-300 asked for
#: 1e300 and died with "Maximum allowed size exceeded").
MAX_PREDICTION_STEPS = 10 ** 6
#: RK4 steps of the plant per sample (plant_substeps): 1e5 is about 2 s a sample.
MAX_PLANT_SUBSTEPS = 10 ** 5
#: RBF centres (rbf.centres): n x centres Gaussians four times a sample; measured 55 ms a
#: sample at 1e5 (Example 1), so 1e6 is about half a second a sample and 24 MB a weight set.
MAX_RBF_CENTRES = 10 ** 6
#: States the controller may queue (state_queue_depth), each held in memory.
MAX_STATE_QUEUE = 10 ** 6
#: Terms evaluated every sample: reference sinusoids, disturbance terms, identification
#: frequencies, harmonic frequencies (whose fit is a 2K x 2K system updated every sample).
MAX_TERMS = {"reference.amplitudes": 10 ** 4, "disturbance.amplitudes": 10 ** 4,
             "predictor.identification_frequencies": 10 ** 4,
             "predictor.harmonic_frequencies": 10 ** 3}
#: The AR forecaster: its order (a p x p solve per fit), the samples of its window and the
#: back-test origins it keeps (each a forecast over the horizon).
MAX_AR_ORDER, MAX_AR_WINDOW_SAMPLES, MAX_AR_BACKTEST = 10 ** 3, 10 ** 6, 10 ** 5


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


def over_limit(p: dict, bounded, terms=()) -> tuple | None:
    """``(name, message)`` for the first count of ``bounded`` (``(name, value, limit,
    what)``) above its limit, else the first of ``terms`` with too many terms, else None."""
    for name, value, limit, what in bounded:
        if isinstance(value, int) and value > limit:
            return name, f"{value} {what}, more than the limit of {limit:.0e}"
    for name in terms:
        broken = too_many_terms(p, name)
        if broken:
            return broken
    return None


def too_many_terms(p: dict, name: str) -> tuple | None:
    """``(name, message)`` when ``p[name]`` has more terms than :data:`MAX_TERMS` allows."""
    limit = MAX_TERMS[name]
    if p.get(name) is not None and len(list(p[name])) > limit:
        return name, (f"{len(list(p[name]))} terms evaluated every sample, more than the "
                      f"limit of {limit:.0e}")
    return None


#: The common rules; each method group brings its own (:class:`MethodParameters`).
RULES: tuple[Callable[[dict], tuple | None], ...] = (
    _rule_bl, _rule_duration, _rule_tau, _rule_reference, _rule_choices,
    _rule_disturbance, _rule_positive_delay, _rule_run_id,
    _rule_plant_coefficients, _rule_samples, _rule_x0, _rule_work_bounds,
    _rule_plant_interface)




def validate(params: dict, extra_rules=()) -> dict:
    """Check a (partial) parameter set; return it with numbers normalised.

    Parameters
    ----------
    params : dict
        Parameter name to value; names neither in the common schema nor in a registered
        method's group are refused. Every method's parameters are checked by their own
        specs and rules, whichever method ``params`` runs.

    Raises
    ------
    ConfigError
        Naming the first parameter that breaks a rule, and the rule.
    """
    out = {}
    for name, value in params.items():
        spec = SPEC_BY_NAME.get(name)
        if spec is None:
            known = ", ".join(sorted(SPEC_BY_NAME))
            label = name if str(name).strip(". ") else f"parameter {name!r}"
            raise ConfigError(label, f"unknown parameter (known: {known})")
        if spec.kind == "double" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if spec.kind == "double_array" and isinstance(value, (list, tuple)):
            value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                     for v in value]
        out[name] = value
    n = out.get("n")
    if n is not None:
        _check_one(SPEC_BY_NAME["n"], n, None)
        if "plant" in out:
            # n and the plant agree before the arrays are sized by n.
            _check_one(SPEC_BY_NAME["plant"], out["plant"], None)
            broken = _rule_plant_order(out)
            if broken:
                raise ConfigError(*broken)
    for name, value in out.items():
        _check_one(SPEC_BY_NAME[name], value, n if _sized_for_method(name, out) else None)
    group_rules = tuple(rule for group in _GROUPS.values() for rule in group.rules)
    for rule in RULES + group_rules + tuple(extra_rules):
        broken = rule(out)
        if broken:
            raise ConfigError(*broken)
    return out
