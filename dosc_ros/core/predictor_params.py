"""The predictor's parameters (methods predictor and predictor-true-f): specs and rules.

Every ``predictor.*`` parameter is declared here, once, with its type, range and
description, beside the rules that tie it to the others; :mod:`.predictor_settings` reads
them into its :class:`~dosc_ros.core.predictor_settings.PredictorSettings` (a field of the
same name each), the method registry hands :data:`PREDICTOR_GROUP` to the validator, a
predictor controller node declares them, and ``docs/configuration.md``'s predictor table
is made from them (:mod:`.parameter_docs`). A new option is a spec here, a settings
field (and its check) in :mod:`.predictor_settings`, its use in the part it belongs to
(the state or residual model, the prediction, the control law), and a test
(``docs/predictor.md``).
"""

from __future__ import annotations

import math

from .common_params import channel_error, plant_of
from .param_registry import reads_group
from .param_spec import MethodParameters, ParamSpec
from .work_limits import (MAX_AR_BACKTEST, MAX_AR_ORDER, MAX_AR_WINDOW_SAMPLES,
                          MAX_PREDICTION_STEPS, over_limit)

_C = ("controller",)

PREDICTOR_SPECS: tuple[ParamSpec, ...] = (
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
)
_DEFAULT_HARMONIC_CHANNELS = next(spec.default for spec in PREDICTOR_SPECS
                                  if spec.name == "predictor.harmonic_channels")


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
        if plant_of(p) is not None and plant_of(p).basis is None:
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
    unread = not reads_group(p, "predictor") or \
        p.get("predictor.disturbance_model", "harmonic") != "harmonic"
    if unread and channels == _DEFAULT_HARMONIC_CHANNELS:
        n = math.inf   # the unread default terms (n = 3): they need not fit another n
    seen = set()
    for j, (w, channel) in enumerate(zip(frequencies, channels)):
        if not (math.isfinite(w) and w >= 0):
            return names[0], f"entry {j} must be finite and >= 0 (rad/s), got {w!r}"
        error = channel_error(j, channel, n)
        if error is not None:
            return names[1], error
        if (w, channel) in seen:
            return names[0], (f"entry {j} repeats frequency {w!r} in channel {int(channel)}")
        seen.add((w, channel))
    return None


def _rule_predictor_work_bounds(p):
    """Refuse a predictor parameter whose implied work (RK4 steps a sample, AR fits, terms)
    is beyond what a run can do, naming what it implies and the limit."""
    step, offset = p.get("predictor.max_step"), p.get("tau.offset")
    if step is not None and step > 0 and offset is not None:
        horizon = offset + abs(p.get("tau.amplitude", 0.0))
        steps = horizon / step
        if steps > MAX_PREDICTION_STEPS:
            return "predictor.max_step", (
                f"the prediction over the delay (up to {horizon:g} s) would take "
                f"{horizon:g} / {step:g} = {steps:.3g} RK4 steps every sample, more than "
                f"the limit of {MAX_PREDICTION_STEPS:.0e}: raise max_step to >= "
                f"{horizon / MAX_PREDICTION_STEPS:.3g}")
    bounded = (("predictor.ar_order", p.get("predictor.ar_order"), MAX_AR_ORDER,
                "AR coefficients fitted (a p x p solve every fit)"),
               ("predictor.ar_backtest_origins", p.get("predictor.ar_backtest_origins"),
                MAX_AR_BACKTEST, "back-test forecasts kept"))
    broken = over_limit(p, bounded, ("predictor.identification_frequencies",
                                     "predictor.harmonic_frequencies"))
    if broken:
        return broken
    window, period = p.get("predictor.ar_window"), p.get("predictor.ar_sample_period")
    if window is not None and period is not None and period > 0 \
            and window / period > MAX_AR_WINDOW_SAMPLES:
        return "predictor.ar_window", (f"ar_window / ar_sample_period = {window / period:.3g} "
                                       f"samples held for the fit, more than the limit of "
                                       f"{MAX_AR_WINDOW_SAMPLES:.0e}")
    return None


#: The predictor's group, read by predictor and predictor-true-f.
PREDICTOR_GROUP = MethodParameters(
    "predictor", "the predictor (methods predictor, predictor-true-f; docs/predictor.md)",
    PREDICTOR_SPECS, rules=(_rule_predictor, _rule_harmonic, _rule_predictor_work_bounds))
