"""The suite's parameters: one flat, ROS-style namespace, its schema and its rules.

The same names are used in the YAML files under ``config/`` (ROS 2
``ros__parameters`` blocks), by the offline simulator and by the ROS nodes,
which declare them with descriptors built from this schema and validate
every change with :func:`validate`. Nested YAML keys become dotted names
(``deadzone: {m: 1}`` is ``deadzone.m``), as ROS 2 does.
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


def _gain(name, default, what, length="n"):
    return ParamSpec(name, "double_array", default, what, _C, positive=True, length=length,
                     live=True)


#: The controller methods the schema accepts (name -> method). The registry above the
#: schema, :mod:`dosc_ros.core.methods`, hands itself over when it is imported, which
#: importing anything of ``dosc_ros.core`` does (its ``__init__`` imports it).
_METHODS: dict = {}


def use_method_registry(registry: dict) -> None:
    """Check ``method`` against ``registry`` (name -> an object with ``needs_positive_delay``)."""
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
    _gain("k", [20.0, 30.0, 40.0], "surface gains k_i > 0"),
    _gain("h", [2.0, 4.0, 3.0], "auxiliary-system gains h_i > 0"),
    ParamSpec("g", "double_array", [1.0, 1.0], "auxiliary-system couplings g_1..g_{n-1}", _C,
              length="n-1", live=True),
    _gain("Lambda", [0.01, 0.02, 0.01], "weight-adaptation gains Lambda_i > 0 (times I)"),
    _gain("sigma", [5.0, 8.0, 15.0], "sigma-modification leak sigma_i > 0"),
    _gain("p", [8.0, 10.0, 15.0], "observer gains p_i > 0"),
    _gain("l", [20.0, 20.0, 50.0], "observer gains l_i > 0"),
    _gain("eps", [0.015, 0.01], "DSC filter time constants eps_2..eps_n > 0", length="n-1"),
    ParamSpec("W0", "double", 0.1, "initial value of every RBF weight", _C),
    ParamSpec("rbf.centres", "double_array", [float(c) for c in range(-5, 6)],
              "RBF centres c_j (node j at c_j (1,...,1))", _C),
    ParamSpec("rbf.width", "double", 1.0, "RBF width eta > 0", _C, positive=True),
    ParamSpec("sigma_placement", "string", "outside",
              "[reading] weight law: outside = Lambda z Phi - sigma W; "
              "inside = Lambda (z Phi - sigma W)", _C, choices=("outside", "inside")),
    ParamSpec("omega_init", "string", "zero",
              "[reading] DSC filter initial value: zero (the paper's simulation) or "
              "alpha (omega_i(0) = alpha_{i-1}(0), eq. 11)", _C, choices=("zero", "alpha")),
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
    # --- the predictor method (docs/predictor.md; dosc_ros/core/predictor.py) ---
    ParamSpec("predictor.k", "double_array", [3.0, 3.0, 3.0],
              "predictor: DSC surface gains k_i > 0", _C, positive=True, length="n", live=True),
    ParamSpec("predictor.eps", "double_array", [0.02, 0.02],
              "predictor: DSC filter time constants eps_2..eps_n > 0 (s, arrival time)", _C,
              positive=True, length="n-1", live=True),
    ParamSpec("predictor.b", "double", 1.0,
              "predictor: the plant's input gain b (known to the controller), nonzero", _C,
              live=True),
    ParamSpec("predictor.observer_gain", "double", 20.0,
              "predictor: gain l of the lumped-term observer and regressor filter (1/s)", _C,
              positive=True, live=True),
    ParamSpec("predictor.observer_startup_gain", "double", 0.0,
              "predictor: gain of the lumped-term observer over its first "
              "observer_startup_time seconds (1/s), then observer_gain; 0: observer_gain "
              "throughout", _C, minimum=0.0),
    ParamSpec("predictor.observer_startup_time", "double", 0.0,
              "predictor: how long (s, from the first sample) the observer runs at "
              "observer_startup_gain", _C, minimum=0.0),
    ParamSpec("predictor.rls_gamma", "double", 1.0,
              "predictor: least-squares adaptation gain gamma > 0", _C, positive=True,
              live=True),
    ParamSpec("predictor.rls_forgetting", "double", 0.2,
              "predictor: least-squares forgetting factor beta >= 0 (1/s)", _C, minimum=0.0,
              live=True),
    ParamSpec("predictor.rls_initial_covariance", "double", 100.0,
              "predictor: initial covariance Gamma_i(0) = g0 I, g0 > 0", _C, positive=True),
    ParamSpec("predictor.max_step", "double", 0.005,
              "predictor: largest RK4 step of the prediction (s), 0 < max_step <= 0.005", _C,
              positive=True, live=True),
    ParamSpec("predictor.identification", "bool", False,
              "predictor: run the open-loop identification phase first (refused unless "
              "predictor.plant_open_loop_stable)", _C),
    ParamSpec("predictor.identification_time", "double", 6.0,
              "predictor: length of the identification phase (s)", _C, minimum=0.0),
    ParamSpec("predictor.identification_amplitude", "double", 2.0,
              "predictor: identification input u_c = A sum_j sin(w_j t): A", _C, minimum=0.0),
    ParamSpec("predictor.identification_frequencies", "double_array", [1.1, 2.3, 3.7],
              "predictor: identification input frequencies w_j (rad/s)", _C),
    ParamSpec("predictor.applied_input", "string", "measured",
              "predictor: the torque that drives its lumped-term observer: measured (what the "
              "plant reports it applied over the last sample, on plant/state) or committed "
              "(its own record of what the actuator releases; a late or missed torque in real "
              "time makes the two differ)", _C, choices=("measured", "committed")),
    ParamSpec("predictor.plant_open_loop_stable", "bool", False,
              "predictor: the configuration declares the plant stable with u = 0 (required "
              "by the identification phase)", _C),
    # The predictor's disturbance forecaster (dosc_ros/core/forecaster.py).
    ParamSpec("predictor.disturbance_model", "string", "hold",
              "predictor: the residual r = F_hat - f_hat(x) over the horizon: hold (constant) "
              "or ar (forecast by an AR model where its back-test beats the hold) or harmonic "
              "(a declared sum of sinusoids of known frequencies fitted online)", _C,
              choices=("hold", "ar", "harmonic")),
    ParamSpec("predictor.ar_order", "integer", 6, "predictor: AR order p >= 1 of the "
              "forecaster", _C, minimum=1),
    ParamSpec("predictor.ar_window", "double", 10.0,
              "predictor: the forecaster's fitting window (s)", _C, positive=True),
    ParamSpec("predictor.ar_sample_period", "double", 0.1,
              "predictor: the forecaster's sampling period of r (s)", _C, positive=True),
    ParamSpec("predictor.ar_refit_period", "double", 0.1,
              "predictor: time between the forecaster's fits (s), >= ar_sample_period", _C,
              positive=True),
    ParamSpec("predictor.ar_ridge", "double", 1e-8,
              "predictor: the forecaster's ridge weight (relative to the lagged samples' mean "
              "square), >= 0", _C, minimum=0.0),
    ParamSpec("predictor.ar_backtest_origins", "integer", 20,
              "predictor: forecast origins over which the AR forecast's and the hold's squared "
              "errors are compared (per channel) before the forecast is used", _C, minimum=1),
    ParamSpec("predictor.ar_lag_correction", "bool", True,
              "predictor: advance the forecast by the observer's lag 1/l", _C),
    ParamSpec("predictor.regressor_mask", "double_array", [-1.0],
              "predictor: a user-given basis for the least squares, n (n + 1) entries 0 or 1: "
              "row i (constant, x_1..x_n) says which regressors F_i's model uses, within the "
              "strict-feedback pattern; [-1] (the default): the whole pattern 1, x_1..x_i", _C),
    ParamSpec("predictor.basis", "string", "generic",
              "predictor: the least squares' regressors: generic (1, x_1..x_i, with "
              "regressor_mask) or declared (the plant's own regressor functions 1, phi_i(x); "
              "dosc_ros/core/plants.py)", _C, choices=("generic", "declared")),
    ParamSpec("predictor.model_input_clamp", "bool", False,
              "predictor: with basis: declared, evaluate the learned model at the state clipped "
              "to the box of the states seen so far", _C),
    ParamSpec("predictor.recovery_time", "double", 0.0,
              "predictor: time constant T (s) of a recovery reference that starts at the "
              "predicted output and rate and reaches y_d smoothly; 0: off", _C, minimum=0.0),
    ParamSpec("predictor.prediction_integrator", "string", "rk4",
              "predictor: integrator of a nonlinear model's prediction (the oracle's true f, "
              "basis: declared): rk4 or rosenbrock (ROS2, L-stable, for a stiff model)", _C,
              choices=("rk4", "rosenbrock")),
    ParamSpec("predictor.recovery_torque_bound", "double", 0.0,
              "predictor: U > 0 turns on the recovery mode (a cascade that aims the predicted "
              "x_n at the level that stops the chain, its torque bounded by U) while the "
              "prediction is outside recovery_region; 0: off", _C, minimum=0.0),
    ParamSpec("predictor.recovery_region", "double", 1.0,
              "predictor: r > 0: the recovery mode is active while |P_i - a_{i-1}| > r for "
              "some i < n (its cascade's targets) and hands back to the DSC inside", _C,
              positive=True),
    ParamSpec("predictor.oracle_disturbance", "string", "estimate",
              "predictor-true-f only: the disturbance over the horizon: estimate (the "
              "observer's residual, held or forecast) or plant (the plant's own d(t): a "
              "perfect prediction, a further oracle)", _C, choices=("estimate", "plant")),
    # The harmonic forecaster (dosc_ros/core/harmonic.py): its declared frequencies as
    # terms, as the plant's disturbance.* (defaults: Example 1's, the paper's).
    ParamSpec("predictor.harmonic_frequencies", "double_array", [1.0, 0.5, 0.2, 0.1],
              "predictor: disturbance_model harmonic: the declared frequencies w_k (rad/s, "
              ">= 0; 0 a constant) of the residual's model, a cos w t + b sin w t each", _C),
    ParamSpec("predictor.harmonic_channels", "double_array", [1.0, 2.0, 3.0, 3.0],
              "predictor: disturbance_model harmonic: the channel i (1..n) of each declared "
              "frequency; a channel with none is held", _C),
    ParamSpec("predictor.harmonic_forgetting_time", "double", 10.0,
              "predictor: time constant (s) of the harmonic fit's exponential forgetting", _C,
              positive=True),
    ParamSpec("predictor.harmonic_ridge", "double", 1e-9,
              "predictor: the harmonic fit's ridge weight (relative to its Gram matrix's mean "
              "diagonal), >= 0", _C, minimum=0.0),
    ParamSpec("predictor.harmonic_gate", "double", 0.1,
              "predictor: a residual sample off the harmonic fit by more than this (after "
              "harmonic_warmup) is left out of the fit and counted; 0: no gate", _C,
              minimum=0.0),
    ParamSpec("predictor.harmonic_warmup", "double", 0.1,
              "predictor: seconds from the first sample before the harmonic fit's gate "
              "applies", _C, minimum=0.0),
    ParamSpec("predictor.model_filter", "string", "euler",
              "predictor: how the known model's f(x) (predictor-true-f) or phi(x) (basis: "
              "declared) steps through the observer's filter: euler (its value at the step's "
              "start) or trapezoid (the mean of the step's two ends, as the observer's estimate "
              "moves)", _C, choices=("euler", "trapezoid")),
    ParamSpec("predictor.ar_blend_time", "double", 0.0,
              "predictor: seconds over which a channel blends between hold and forecast when "
              "its back-test's verdict changes (0: switch at once)", _C, minimum=0.0),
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
    # --- the Padé comparator (docs/pade.md; dosc_ros/core/pade.py): the gains the paper
    # prints for [53] in Example 1, mapped onto this design; k_last, beta_last it does not print.
    ParamSpec("pade.k", "double_array", [20.0, 30.0, 40.0],
              "pade: surface gains k_1..k_n > 0 (the paper's k_i for [53])", _C, positive=True,
              length="n", live=True),
    ParamSpec("pade.k_last", "double", 40.0,
              "pade: gain k_{n+1} > 0 of the extra (Padé-state) step; not printed by the paper "
              "(default: k_n)", _C, positive=True, live=True),
    ParamSpec("pade.Lambda", "double_array", [0.01, 0.02, 0.01],
              "pade: RBF weight-adaptation gains lambda_i > 0", _C, positive=True, length="n",
              live=True),
    ParamSpec("pade.sigma", "double_array", [5.0, 8.0, 15.0],
              "pade: sigma-modification leaks sigma_i > 0", _C, positive=True, length="n",
              live=True),
    ParamSpec("pade.c", "double_array", [8.0, 10.0, 15.0],
              "pade: disturbance-observer gains c_i > 0 (the paper's c_i for [53])", _C,
              positive=True, length="n", live=True),
    ParamSpec("pade.l", "double_array", [20.0, 20.0, 50.0],
              "pade: disturbance-observer gains l_i > 0", _C, positive=True, length="n",
              live=True),
    ParamSpec("pade.beta", "double_array", [0.015, 0.01],
              "pade: DSC filter time constants eps_2..eps_n > 0 (the paper's beta_1, beta_2)",
              _C, positive=True, length="n-1", live=True),
    ParamSpec("pade.form", "string", "direct",
              "pade: how step n takes the Padé state: direct (the family's construction: "
              "alpha_n asked of x_{n+1}, all of -m v left to a Young inequality) or half "
              "(x_n' = f_n + x_{n+1}/2 - (tau/4) x_{n+1}': alpha_n asked of x_{n+1}/2)", _C,
              choices=("direct", "half")),
    ParamSpec("pade.beta_last", "double", 0.01,
              "pade: time constant eps_{n+1} > 0 of the filter of alpha_n; not printed by the "
              "paper (default: beta_{n-1})", _C, positive=True, live=True),
    # --- a real-time run's quality (issue 22; dosc_ros/commands/run.py)
    ParamSpec("missed_tolerance", "double", 0.001,
              "real time: share of the samples (0..1) that may miss their torque (integrated "
              "with the held one) in a run summary.json still calls clean; above it the run "
              "warns and its quality is degraded", ("plant",), minimum=0.0),
)

SPEC_BY_NAME = {spec.name: spec for spec in SCHEMA}


def defaults() -> dict:
    """Every parameter's default value."""
    return {s.name: (list(s.default) if isinstance(s.default, list) else s.default)
            for s in SCHEMA}


def node_parameters(node: str) -> tuple[ParamSpec, ...]:
    """The specs a node declares."""
    return tuple(s for s in SCHEMA if node in s.nodes)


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


#: Which family of n-sized arrays each method reads (the paper's k, h, g, Lambda, sigma, p,
#: l, eps; ``predictor.*``; ``pade.*``). Another method's array left at its (n = 3) default
#: is not read, so it need not fit n: a user of order n != 3 gives the arrays of the method
#: they run. Every array given is checked; a method not listed has every array checked.
_METHOD_ARRAYS = {"paper": "paper", "no-compensation": "paper", "no-observer": "paper",
                  "predictor": "predictor", "predictor-true-f": "predictor", "pade": "pade"}
_PAPER_ARRAYS = ("k", "h", "g", "Lambda", "sigma", "p", "l", "eps")


def _array_family(name: str) -> str | None:
    if name in _PAPER_ARRAYS:
        return "paper"
    prefix = name.split(".", 1)[0]
    return prefix if prefix in ("predictor", "pade") and "." in name else None


def _sized_for_method(name: str, p: dict) -> bool:
    """Whether ``name``'s length is checked against n for the method of ``p`` (False only
    for another method's array at its default)."""
    family, wanted = _array_family(name), _METHOD_ARRAYS.get(p.get("method"))
    value = p.get(name)
    return family is None or wanted is None or family == wanted or \
        not isinstance(value, (list, tuple)) or list(value) != SPEC_BY_NAME[name].default


#: Cross-parameter rules: (parameters involved, check(params) -> message or None).
def _rule_bl(p):
    if "deadzone.b_l" in p and p["deadzone.b_l"] >= 0:
        return "deadzone.b_l", f"must be < 0, got {p['deadzone.b_l']!r}"
    return None


def _rule_duration(p):
    if "duration" in p and "dt" in p and p["duration"] < p["dt"]:
        return "duration", f"must be >= dt ({p['dt']}), got {p['duration']!r}"
    return None


def _rule_design(p):
    """The paper's conditions on the auxiliary gains h and g."""
    if "h" not in p or "g" not in p:
        return None
    h, g = list(p["h"]), list(p["g"])
    n = len(h)
    if len(g) != n - 1 or n < 2:
        return None
    for i in range(n):
        if i == 0:
            bound = abs(1 - g[0]) / 2
            text = "|1 - g_1|/2"
        elif i == n - 1:
            bound = abs(1 - g[n - 2]) / 2
            text = f"|1 - g_{n - 1}|/2"
        else:
            bound = (abs(1 - g[i]) + abs(1 - g[i - 1])) / 2
            text = f"(|1 - g_{i + 1}| + |1 - g_{i}|)/2"
        if not h[i] > bound:
            return "h", (f"design condition h_{i + 1} > {text} = {bound:g} fails "
                         f"(h_{i + 1} = {h[i]:g})")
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
        error = _channel_error(j, channel, n)
        if error is not None:
            return "disturbance.channels", error
    return None


def _channel_error(j: int, channel, n: int) -> str | None:
    """Why term ``j``'s channel (a ROS 2 double) is not an integer in ``1..n``, or None."""
    if channel == int(channel) and 1 <= channel <= n:
        return None
    return f"entry {j} must be an integer in 1..n = {n}, got {channel!r}"


def _rule_harmonic(p):
    """The harmonic forecaster's terms: equal lengths, channels 1..n, frequencies >= 0,
    none repeated within a channel (two equal columns: the fit could not tell them apart)."""
    names = ("predictor.harmonic_frequencies", "predictor.harmonic_channels")
    if not all(name in p for name in names):
        return None
    frequencies, channels = list(p[names[0]]), list(p[names[1]])
    if len(channels) != len(frequencies):
        return names[1], (f"must have as many entries as predictor.harmonic_frequencies "
                          f"({len(frequencies)}), got {len(channels)}")
    n = p.get("n", 3)
    unread = _array_family(names[1]) != _METHOD_ARRAYS.get(p.get("method"), "predictor") or \
        p.get("predictor.disturbance_model", "harmonic") != "harmonic"
    if unread and channels == SPEC_BY_NAME[names[1]].default:
        n = math.inf   # the unread default terms (n = 3): they need not fit another n
    seen = set()
    for j, (w, channel) in enumerate(zip(frequencies, channels)):
        if not (math.isfinite(w) and w >= 0):
            return names[0], f"entry {j} must be finite and >= 0 (rad/s), got {w!r}"
        error = _channel_error(j, channel, n)
        if error is not None:
            return names[1], error
        if (w, channel) in seen:
            return names[0], (f"entry {j} repeats frequency {w!r} in channel {int(channel)}")
        seen.add((w, channel))
    return None


def _rule_choices(p):
    if "method" in p and p["method"] not in method_names():
        return "method", f"unknown method {p['method']!r}; known: {list(method_names())}"
    return _rule_plant_order(p)


def _plant_of(p):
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
    values, plant = p.get("plant_coefficients"), _plant_of(p)
    if not values or plant is None:
        return None
    try:
        check_coefficients(plant.coefficients, values, p["plant"])
    except ValueError as exc:
        return "plant_coefficients", str(exc).split(": ", 1)[1]
    return None


def _rule_predictor(p):
    """The predictor's step bound, input gain, Euler-step and identification rules."""
    step = p.get("predictor.max_step")
    if step is not None and step > 0.005:
        return "predictor.max_step", (f"must be <= 0.005 s (a coarser prediction step "
                                      f"destabilised the loop), got {step!r}")
    if p.get("predictor.b", 1.0) == 0:
        return "predictor.b", "must be nonzero, got 0"
    dt = p.get("dt")
    for name in ("predictor.observer_gain", "predictor.observer_startup_gain"):
        gain = p.get(name)
        if gain is not None and dt is not None and gain * dt >= 1:
            return name, (f"l * dt = {gain * dt:g} must be < 1 (forward Euler of the observer "
                          "over one sample)")
    startup = p.get("predictor.observer_startup_gain")
    if startup and not p.get("predictor.observer_startup_time"):
        return "predictor.observer_startup_time", (
            f"must be > 0 with observer_startup_gain = {startup:g} (it would never be used)")
    gamma, g0 = p.get("predictor.rls_gamma"), p.get("predictor.rls_initial_covariance")
    beta = p.get("predictor.rls_forgetting", 0.0)
    learns = p.get("method") == "predictor"     # the oracle has no least squares
    if learns and None not in (gamma, g0, dt) and dt * gamma * g0 >= 1 + dt * beta:
        # Gamma+ = (1 + dt beta) Gamma - dt gamma (Gamma phi)(Gamma phi)^T stays positive
        # definite only while dt gamma phi^T Gamma phi < 1 + dt beta; at the first sample
        # phi^T Gamma phi >= g0 in a row with the constant regressor: this much is needed.
        return "predictor.rls_initial_covariance", (
            f"dt * rls_gamma * rls_initial_covariance = {dt * gamma * g0:g} must be < 1 + dt * "
            f"rls_forgetting = {1 + dt * beta:g} (forward Euler of the least squares' "
            f"covariance over one sample; at dt = {dt:g} s take rls_initial_covariance < "
            f"{(1 + dt * beta) / (dt * gamma):g})")
    mask, n = p.get("predictor.regressor_mask"), p.get("n")
    if mask is not None and n is not None and list(mask) != [-1.0]:
        values = list(mask)
        if len(values) != n * (n + 1) or any(v not in (0.0, 1.0) for v in values):
            return "predictor.regressor_mask", (f"must be n (n + 1) = {n * (n + 1)} entries "
                                                f"0 or 1, got {values!r}")
        for j, value in enumerate(values):
            row, column = divmod(j, n + 1)
            if value and column > row + 1:
                return "predictor.regressor_mask", (
                    f"entry {j} (row {row + 1}, x_{column}) must be 0: F_{row + 1}'s model may "
                    f"use only the constant and x_1..x_{row + 1} (strict feedback)")
    if p.get("predictor.basis") == "declared":
        if mask is not None and list(mask) != [-1.0]:
            return "predictor.regressor_mask", ("applies to the generic basis only "
                                                "(predictor.basis: declared takes the plant's "
                                                "own regressors); set it to [-1]")
        if _plant_of(p) is not None and _plant_of(p).basis is None:
            return "predictor.basis", (f"declared: plant {p['plant']!r} declares no regressor "
                                       "functions")
    if p.get("predictor.disturbance_model") == "ar" and all(
            name in p for name in ("predictor.ar_order", "predictor.ar_window",
                                   "predictor.ar_sample_period", "predictor.ar_refit_period")):
        period = p["predictor.ar_sample_period"]
        if p["predictor.ar_refit_period"] < period * (1 - 1e-9):
            return "predictor.ar_refit_period", (f"must be >= predictor.ar_sample_period "
                                                 f"({period}), got "
                                                 f"{p['predictor.ar_refit_period']!r}")
        forecasts = p.get("method") in ("predictor", "predictor-true-f")
        if forecasts and dt is not None and (round(period / dt) < 1 or abs(
                period / dt - round(period / dt)) > 1e-6 * period / dt):
            return "predictor.ar_sample_period", (
                f"must be a whole number of samples of dt = {dt:g} s (the AR model assumes "
                f"equally spaced samples), got {period!r}")
        if round(p["predictor.ar_window"] / period) < p["predictor.ar_order"] + 2:
            return "predictor.ar_window", (f"must hold at least ar_order + 2 = "
                                           f"{p['predictor.ar_order'] + 2} samples of "
                                           f"{period} s, got {p['predictor.ar_window']!r} s")
    if p.get("predictor.identification") and \
            p.get("predictor.plant_open_loop_stable") is False:
        return "predictor.identification", (
            "the identification phase drives the plant open loop and is refused: set "
            "predictor.plant_open_loop_stable: true only for a plant that is stable with u = 0")
    return None


#: The most samples a run may have (duration / dt): 1e9 is 11.6 days at dt = 1 ms. A run
#: also has to fit in memory and on the disk; the commands check that before they start.
MAX_SAMPLES = 10 ** 9
#: The smallest RBF width: the Gaussians use 1 / width**2, which must be a finite number.
MIN_RBF_WIDTH = 1e-150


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


def _rule_rbf(p):
    if "rbf.centres" in p and len(list(p["rbf.centres"])) == 0:
        return "rbf.centres", "must have at least one centre, got []"
    width = p.get("rbf.width")
    if width is not None and 0 < width < MIN_RBF_WIDTH:
        return "rbf.width", (f"must be >= {MIN_RBF_WIDTH:g} (1 / width**2 must be a finite "
                             f"number), got {width!r}")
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
    """Refuse a parameter whose implied work (steps a sample, centres, terms, memory) is
    beyond what a run can do, naming what it implies and the limit."""
    step, offset = p.get("predictor.max_step"), p.get("tau.offset")
    if step is not None and step > 0 and offset is not None:
        horizon = offset + abs(p.get("tau.amplitude", 0.0))
        steps = horizon / step
        if steps > MAX_PREDICTION_STEPS:
            return "predictor.max_step", (
                f"the prediction over the delay (up to {horizon:g} s) would take "
                f"{horizon:g} / {step:g} = {steps:.3g} RK4 steps every sample, more than the "
                f"limit of {MAX_PREDICTION_STEPS:.0e}: raise max_step to >= "
                f"{horizon / MAX_PREDICTION_STEPS:.3g}")
    bounded = (("plant_substeps", p.get("plant_substeps"), MAX_PLANT_SUBSTEPS,
                "RK4 steps of the plant every sample"),
               ("state_queue_depth", p.get("state_queue_depth"), MAX_STATE_QUEUE,
                "plant states queued in memory"),
               ("predictor.ar_order", p.get("predictor.ar_order"), MAX_AR_ORDER,
                "AR coefficients fitted (a p x p solve every fit)"),
               ("predictor.ar_backtest_origins", p.get("predictor.ar_backtest_origins"),
                MAX_AR_BACKTEST, "back-test forecasts kept"))
    for name, value, limit, what in bounded:
        if isinstance(value, int) and value > limit:
            return name, f"{value} {what}, more than the limit of {limit:.0e}"
    centres = p.get("rbf.centres")
    if centres is not None and len(list(centres)) > MAX_RBF_CENTRES:
        return "rbf.centres", (f"{len(list(centres))} centres (n x centres Gaussians four "
                               f"times a sample), more than the limit of {MAX_RBF_CENTRES:.0e}")
    for name, limit in MAX_TERMS.items():
        if p.get(name) is not None and len(list(p[name])) > limit:
            return name, (f"{len(list(p[name]))} terms evaluated every sample, more than the "
                          f"limit of {limit:.0e}")
    if p.get("missed_tolerance", 0.0) > 1:
        return "missed_tolerance", (f"must be a share of the samples, <= 1, got "
                                    f"{p['missed_tolerance']!r}")
    window, period = p.get("predictor.ar_window"), p.get("predictor.ar_sample_period")
    if window is not None and period is not None and period > 0 \
            and window / period > MAX_AR_WINDOW_SAMPLES:
        return "predictor.ar_window", (f"ar_window / ar_sample_period = {window / period:.3g} "
                                       f"samples held for the fit, more than the limit of "
                                       f"{MAX_AR_WINDOW_SAMPLES:.0e}")
    return None


RULES: tuple[Callable[[dict], tuple | None], ...] = (
    _rule_bl, _rule_duration, _rule_design, _rule_tau, _rule_reference, _rule_choices,
    _rule_predictor, _rule_disturbance, _rule_harmonic, _rule_positive_delay, _rule_run_id,
    _rule_plant_coefficients, _rule_samples, _rule_rbf, _rule_x0, _rule_work_bounds,
    _rule_plant_interface)


def validate(params: dict, extra_rules=()) -> dict:
    """Check a (partial) parameter set; return it with numbers normalised.

    Parameters
    ----------
    params : dict
        Parameter name to value; names not in the schema are refused.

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
    for rule in RULES + tuple(extra_rules):
        broken = rule(out)
        if broken:
            raise ConfigError(*broken)
    return out
