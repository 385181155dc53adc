"""Predictor feedback for long input delays (beyond the paper; ``docs/predictor.md``).

At each sample ``t`` the controller

1. estimates the lumped terms ``F_i = f_i + d_i`` with an observer driven by
   the applied (delayed) torque (:mod:`dosc_ros.core.lumped_observer`);
2. models them as ``M_i(x) + r_i(t)``: a state model ``M`` (:mod:`.lumped_models`: least
   squares on the generic state-linear basis or the plant's declared one, or the
   oracle's true ``f``) and the residual ``delta = F_hat - M`` over the horizon
   (:mod:`.residual_models`: held, forecast by an AR or a harmonic model, or the
   oracle's true ``d``);
3. finds the arrival time ``sigma(t)`` of the command it is about to issue
   (:mod:`dosc_ros.core.arrival`);
4. predicts ``P = x(sigma)`` by integrating the model from ``x(t)`` over
   ``[t, sigma]`` with the torques already committed (:mod:`.prediction`: RK4, equal
   steps of at most ``max_step``, the torque averaged exactly over each step);
5. runs dynamic surface control on ``P`` in arrival time and inverts the
   dead-zone, so that the torque that arrives at ``sigma`` is ``u_c``.

Its settings are :class:`~dosc_ros.core.predictor_settings.PredictorSettings` (the
parameters' specs: :mod:`.predictor_params`). An optional identification phase
(open-loop multisine, for plants declared open-loop stable only) excites the plant
before the feedback starts.

The oracle variant is given the plant's true ``f``: ``M_i = f_i``. It is not an
admissible controller, and not a bound on what a predictor can do (a predictor that
forecasts the residual, or whose model absorbs a disturbance that shares the
reference's period, does better than the oracle that holds it).

No stability proof comes with this method. The controller's own states are
integrated by forward Euler over each sample (as in the doc).
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np

from .arrival import CommittedInput, arrival_rate, arrival_time
from .components import (make_deadzone_from_params, make_delay_from_params,
                         make_plant_from_params, make_reference_from_params)
from .controller import ControlOutput
from .lumped_models import make_state_model
from .lumped_observer import LumpedObserver
from .model_errors import ModelDomainError
from .parameters import ConfigError
from .plant_registry import PlantReferenceError, nominal_plant
from .prediction import prediction_steps
from .predictor_settings import LIVE_SETTINGS, PredictorSettings, predictor_settings_from_params
from .residual_models import make_residual


# --- the controller ------------------------------------------------------------

class PredictorController:
    """Predictor-feedback DSC for a strict-feedback plant of order ``n >= 2``.

    Parameters
    ----------
    settings : PredictorSettings
    deadzone : DeadZone
        The actuator's dead-zone (known).
    delay : delay object
        ``tau(t)`` (known, evaluated ahead up to the arrival time).
    reference : reference object
        ``y_d(t)`` with ``derivative(t)``.
    dt : float
        The actuator's sample period (its zero-order hold grid), > 0.
    true_f : callable, optional
        The plant's true ``f(x) -> n floats``: the oracle variant (a bound, not
        an admissible controller). Without it the model is learned.
    regressor_basis : RegressorBasis, optional
        The plant's declared regressors, required by ``basis: declared``.
    true_d : callable, optional
        With ``true_f``: the plant's true ``d(t)``, used over the horizon instead of the
        observer's residual (``predictor.oracle_disturbance: plant``): a perfect
        prediction, a further oracle that isolates the feedback law from the
        prediction's error.
    """

    def __init__(self, settings: PredictorSettings, deadzone, delay, reference, dt: float,
                 true_f=None, regressor_basis=None, true_d=None):
        settings.check()
        self.settings = settings
        self.n = settings.n
        self.deadzone = deadzone
        self.delay = delay
        self.reference = reference
        self.dt = float(dt)
        self.oracle = true_f is not None
        if true_d is not None and not self.oracle:
            raise ValueError("predictor: the true d is for the oracle (given the true f) only")
        self.observer = LumpedObserver(self.n, settings.observer_gain, settings.b)
        # The lumped terms F = M(x) + r(t): the state model and the residual's over the
        # horizon (one class per kind each; the control law below calls them only).
        self.model = make_state_model(settings, true_f, regressor_basis)
        self.residual = make_residual(settings, true_d)
        self.committed = CommittedInput(delay, dt)
        self.reset()

    # -- configuration --------------------------------------------------------
    def set_settings(self, settings: PredictorSettings) -> None:
        """Replace the live settings between samples; states are kept.

        Raises
        ------
        ValueError
            If ``n`` or a setting outside :data:`LIVE_SETTINGS` would change.
        """
        settings.check()
        if settings.n != self.n:
            raise ValueError(f"predictor: n cannot change while running ({self.n} -> "
                             f"{settings.n})")
        for item in fields(PredictorSettings):
            name = item.name
            if name not in LIVE_SETTINGS and getattr(settings, name) != getattr(self.settings,
                                                                                name):
                raise ValueError(f"predictor.{name} cannot change while running")
        self.settings = settings
        self.observer.set_gains(settings.observer_gain, settings.b)
        self.model.set_gains(settings.rls_gamma, settings.rls_forgetting)

    def set_parameters(self, params: dict) -> None:
        """Apply a validated flat parameter dict's ``predictor.*`` settings (live ones only)."""
        new = predictor_settings_from_params(params)
        self.set_settings(replace(new, fast_prediction=self.settings.fast_prediction))

    @property
    def wants_applied_input(self) -> bool:
        """Whether :meth:`advance` should be given the torque the plant applied."""
        return self.settings.applied_input == "measured"

    # -- state ----------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial values; the first sample re-initialises ``xi``, ``omega``."""
        self.observer.reset()
        self.model.reset()
        self.residual.reset()
        self.committed.reset()
        self.omega = None              # omega_2..omega_n
        self._recovery = None          # recovery_time: (s0, a, b) of the recovery reference
        self.recovering = False        # recovery_torque_bound: the last sample's mode
        self._held = None
        self.time = None
        self.start_time = None         # the first sample's time (observer_startup_time)

    def state_is_finite(self) -> bool:
        """Whether every controller state is finite."""
        parts = list(self.model.states())
        for extra in (self.observer.xi, self.observer.x_filtered, self.omega):
            if extra is not None:
                parts.append(np.asarray(extra))
        return all(bool(np.isfinite(p).all()) for p in parts)

    # -- one sample -------------------------------------------------------------
    def predict(self, t: float, x: np.ndarray, delta, sigma=None):
        """``(P, sigma, H, steps)``: the state predicted at the arrival time of a command at t.

        The state model's prediction with the residual ``delta`` held, or, where the
        residual's model forecasts it (a forecaster whose back-test passes on some
        channel, the oracle's true d), with its value at each step's midpoint instead.
        """
        s = self.settings
        if sigma is None:
            sigma = arrival_time(self.delay, t)
        horizon = sigma - t
        steps = prediction_steps(horizon, s.max_step)
        if steps == 0:
            return x.copy(), sigma, horizon, 0
        h = horizon / steps
        u_steps = self.committed.step_averages(t, horizon, steps)
        forcing = self.residual.forcing(t, t + h * (np.arange(steps) + 0.5), delta)
        P = self.model.predict(x, s.b, h, u_steps, delta, forcing)
        return P, sigma, horizon, steps

    def command(self, t: float, x) -> ControlOutput:
        """The command ``v_k`` at sample time ``t`` from the plant state ``x``; records it."""
        s = self.settings
        n = self.n
        x = np.array([float(v) for v in x])
        if x.size != n:
            raise ValueError(f"controller: state has {x.size} entries, expected {n}")
        f_hat = self.observer.estimate(x)
        self._schedule_observer_gain(t)
        model = self.model
        delta = model.observe(x, f_hat, self.observer)
        sigma = arrival_time(self.delay, t)
        identifying = s.identification and t < s.identification_time
        if not identifying:
            # A forecaster starts with the closed loop: the residual under the open-loop
            # multisine says little about the closed loop's, and a forecast in use when the
            # loop closes would be dropped at once, a jump in the prediction (a command spike).
            self.residual.observe(t, delta, sigma - t, self.observer.gain)
        try:
            P, sigma, horizon, steps = self.predict(t, x, delta, sigma)
            residual = self.residual.at(t, sigma, delta)
            m_p = model.lumped(P, residual)
        except np.linalg.LinAlgError as exc:
            # The Rosenbrock step's matrix on a non-finite Jacobian (a diverging prediction).
            raise ArithmeticError(f"the prediction diverged ({exc})") from exc
        except ModelDomainError as exc:
            # A nonlinear model on a diverging prediction: cos(inf) is a domain error where
            # exp overflows; both are the controller diverging (an ArithmeticError).
            raise ArithmeticError(f"the prediction left the model's domain ({exc})") from exc
        rate = arrival_rate(self.delay, sigma)
        z, alpha, u_c = self._surfaces(P, m_p, sigma)
        recovering = False
        if s.recovery_torque_bound > 0 and not identifying:
            def lumped(zeta):
                return model.lumped(zeta, residual)
            recovering, u_recovery = self._recovery_command(P, m_p, sigma, lumped)
            if recovering:
                u_c = u_recovery
        self.recovering = recovering
        if identifying:
            u_c = s.identification_amplitude * sum(
                math.sin(w * t) for w in s.identification_frequencies)
        v = self.deadzone.inverse(u_c)
        self.committed.record(t, self.deadzone(v))
        u_applied = self.committed.released(t)
        self._held = (x, f_hat, u_applied, alpha, rate, identifying or recovering)
        self.time = t
        theta = model.theta
        row_norms = np.sqrt(np.einsum("ij,ij->i", theta, theta))
        extras = {
            "P": P.tolist(), "sigma": float(sigma), "H": float(horizon),
            "prediction_steps": float(steps), "theta": theta[model.mask].tolist(),
            "F_hat": f_hat.tolist(), "delta_hat": np.asarray(delta).tolist(),
            "u_c": float(u_c), "identifying": float(identifying), "oracle": float(self.oracle),
        }
        if s.recovery_torque_bound > 0:
            extras["recovering"] = float(recovering)
        extras.update(self.residual.extras(residual))
        return ControlOutput(v=float(v), z=z, mu=[0.0] * n, d_hat=f_hat.tolist(),
                             w_norm=row_norms.tolist(), alpha=alpha, u_delayed=u_applied,
                             extras=extras)

    def _schedule_observer_gain(self, t: float) -> None:
        """``observer_startup_gain`` over the first ``observer_startup_time`` seconds, then
        ``observer_gain``; set after this sample's estimate, which the observer keeps."""
        s = self.settings
        if self.start_time is None:
            self.start_time = t
        gain = s.observer_gain
        if s.observer_startup_gain > 0 and t - self.start_time < s.observer_startup_time:
            gain = s.observer_startup_gain
        if gain != self.observer.gain:
            self.observer.set_gains(gain, s.b)

    def _surfaces(self, P, m_p, sigma):
        """DSC on the prediction in arrival time: ``(z, alpha_1..alpha_{n-1}, u_c)``."""
        s = self.settings
        n = self.n
        k, eps = s.k, s.eps
        P = P.tolist()
        m_p = [float(v) for v in m_p]
        yd, yd_rate = self.reference(sigma), self.reference.derivative(sigma)
        if s.recovery_time > 0:
            yd, yd_rate = self._recovery_reference(P, m_p, sigma, yd, yd_rate)
        if self.omega is None:
            # omega_i(0) = alpha_{i-1}(0), filled in order i = 2..n.
            self.omega = [0.0] * (n - 1)
            for i in range(1, n):
                self.omega[i - 1] = self._chain(P, m_p, yd, yd_rate, k, eps, upto=i)[1][i - 1]
        z, alpha, u_c = self._chain(P, m_p, yd, yd_rate, k, eps, upto=n)
        return z, alpha, u_c

    def _recovery_command(self, P, m_p, sigma, lumped):
        """``(active, u)``: the recovery mode's torque on the prediction, if it is active.

        A cascade aims each predicted state at the level that makes the one before it
        converge: ``a_0 = y_d``, ``a_1 = -k_1 (P_1 - y_d) - M_1(P) + y_d'``,
        ``a_i = -k_i (P_i - a_{i-1}) - M_i(P)`` for ``1 < i < n`` (the target of
        ``x_{i+1}``). It becomes active when ``|P_i - a_{i-1}| > r`` for some ``i < n``
        (``r = recovery_region``) and stays active until every one is within ``r / 2``.
        The torque holds ``x_n`` at its target ``xi``: the model's ``M_n`` is evaluated
        at the target, not at the predicted ``x_n``,
        ``u = (-M_n(P_1..P_{n-1}, xi) + k_n (xi - P_n)) / b``. ``xi = a_{n-1}`` if that
        torque is within ``U = recovery_torque_bound``; otherwise ``xi`` is moved from
        ``a_{n-1}`` towards ``P_n`` (bisection, 40 halvings) to the last level whose
        torque is within ``U`` (a model value that overflows counts as beyond it). The
        torque is then clipped to ``[-U, U]``. On Example 1 this keeps the commands from
        following ``exp(-x3)`` of a predicted ``x3`` that overshoots far below the level
        that stops ``x2``.
        """
        s = self.settings
        n, k, bound = self.n, s.k, s.recovery_torque_bound
        yd = self.reference(sigma)
        targets = [yd, -k[0] * (P[0] - yd) - m_p[0] + self.reference.derivative(sigma)]
        for i in range(1, n - 1):
            targets.append(-k[i] * (P[i] - targets[i]) - m_p[i])
        # Hysteresis: it enters outside r and leaves inside r / 2 (no switching every sample
        # on the region's edge).
        region = s.recovery_region * (0.5 if self.recovering else 1.0)
        if all(abs(P[i] - targets[i]) <= region for i in range(n - 1)):
            return False, math.nan

        def torque(level):
            zeta = list(P[:-1]) + [level]
            try:
                value = (-float(lumped(zeta)[-1]) + k[-1] * (level - P[-1])) / s.b
            except (ArithmeticError, ValueError):
                return math.inf
            return value if math.isfinite(value) else math.inf

        aim = targets[-1]
        u = torque(aim)
        if abs(u) > bound:
            inside, outside = float(P[-1]), aim
            u_inside = torque(inside)
            if abs(u_inside) <= bound:
                for _ in range(40):
                    middle = 0.5 * (inside + outside)
                    u_middle = torque(middle)
                    if abs(u_middle) <= bound:
                        inside, u_inside = middle, u_middle
                    else:
                        outside = middle
            u = u_inside
        if not math.isfinite(u):
            at_p = float(lumped(list(P))[-1])
            u = math.copysign(bound, -at_p) if math.isfinite(at_p) else -bound
        return True, min(bound, max(-bound, u))

    def _recovery_reference(self, P, m_p, sigma, yd, yd_rate):
        """``y_d + w`` and its rate at ``sigma`` (``recovery_time``; set up at sample one)."""
        T = self.settings.recovery_time
        if self._recovery is None:
            start, rate = P[0] - yd, P[1] + m_p[0] - yd_rate
            self._recovery = (sigma, start, rate + start / T)
        s0, a, b = self._recovery
        r = sigma - s0
        decay = math.exp(-r / T)
        return yd + (a + b * r) * decay, yd_rate + (b - (a + b * r) / T) * decay

    def _chain(self, P, m_p, yd, yd_rate, k, eps, upto):
        n = self.n
        omega = self.omega
        z = [P[0] - yd]
        alpha = [-k[0] * z[0] - m_p[0] + yd_rate]
        u_c = math.nan
        for i in range(1, upto):
            z.append(P[i] - omega[i - 1])
            filt = (alpha[i - 1] - omega[i - 1]) / eps[i - 1]
            value = -z[i - 1] - k[i] * z[i] - m_p[i] + filt
            if i < n - 1:
                alpha.append(value)
            else:
                u_c = value / self.settings.b
        return z, alpha, u_c

    def advance(self, dt: float, applied_input: float | None = None) -> None:
        """Integrate the controller's states over ``dt`` (forward Euler, inputs held).

        A ``dt`` longer than the sample period (a real-time gap) is split into
        equal sub-steps no longer than it, so that the Euler steps stay stable.
        ``applied_input`` is the torque the plant applied since the last
        command; with ``applied_input: measured`` it drives the observer in place
        of the committed record's value (ignored with ``committed`` or None).
        """
        if self._held is None:
            raise RuntimeError("controller: advance() called before command()")
        if not dt > 0:
            raise ValueError(f"controller: dt must be > 0, got {dt!r}")
        x, f_hat, u_applied, alpha, rate, identifying = self._held
        if applied_input is not None and self.wants_applied_input:
            u_applied = float(applied_input)
        steps = max(1, int(math.ceil(dt / self.dt - 1e-9)))
        h = dt / steps
        gain = self.observer.gain     # observer_gain, or the start-up gain
        for step in range(steps):
            if step:
                f_hat = self.observer.held_estimate(x)
                self.model.sub_step(self.observer)
            self.observer.advance(x, f_hat, u_applied, h)
            self.model.advance(f_hat, h, gain)
            if identifying:
                self.omega = list(alpha)  # held equal to alpha: no filter transient at the switch
            else:
                self.omega = [w + h * rate * (a - w) / e
                              for w, a, e in zip(self.omega, alpha, self.settings.eps)]
        self._held = None

    def update(self, t: float, x, dt: float) -> ControlOutput:
        """``command(t, x)`` then ``advance(dt)``; returns the command's output."""
        out = self.command(t, x)
        self.advance(dt)
        return out



# --- from the flat parameter namespace -------------------------------------------

def check_identification_allowed(params: dict) -> None:
    """Refuse the identification phase unless the plant is declared (and registered) stable.

    Raises
    ------
    ConfigError
        Naming ``predictor.identification`` when the configuration does not
        declare ``predictor.plant_open_loop_stable``, or when the registered
        plant named by ``plant`` is not open-loop stable.
    """
    if not params.get("predictor.identification", False):
        return
    if not params.get("predictor.plant_open_loop_stable", False):
        raise ConfigError("predictor.identification",
                          "the identification phase drives the plant open loop and is refused: "
                          "set predictor.plant_open_loop_stable: true only for a plant that is "
                          "stable with u = 0")
    name = params.get("plant")
    try:
        declared_stable = name is None or nominal_plant(name).open_loop_stable
    except PlantReferenceError:
        declared_stable = True     # the plant rule reports the reference itself
    if not declared_stable:
        raise ConfigError("predictor.identification",
                          f"plant {name!r} is registered as not open-loop stable, so the "
                          "identification phase is refused (the configuration's "
                          "predictor.plant_open_loop_stable: true contradicts it)")


def build_predictor(params: dict, oracle: bool = False) -> PredictorController:
    """The predictor controller (or, with ``oracle``, the true-f bound) for ``params``."""
    check_identification_allowed(params)
    true_f = regressor_basis = true_d = None
    if params.get("predictor.oracle_disturbance", "estimate") == "plant" and not oracle:
        raise ConfigError("predictor.oracle_disturbance",
                          "plant (the plant's own d over the horizon) is for the oracle "
                          "predictor-true-f only")
    declared = params["predictor.basis"] == "declared"
    # The true f and d (the oracle) and the declared regressors come from the one plant.
    plant = make_plant_from_params(params) if "plant" in params and (oracle or declared) \
        else None
    if oracle:
        if plant is None:
            raise ConfigError("plant", "predictor-true-f is given the true f of the plant this "
                                       "parameter names, and it is not set for the controller")
        true_f = plant.f
        if params.get("predictor.oracle_disturbance", "estimate") == "plant":
            # The registered plant's own d (the controller node does not declare the
            # disturbance.* terms, so it could not follow them).
            if params.get("disturbance.source", "plant") != "plant":
                raise ConfigError("predictor.oracle_disturbance",
                                  "plant takes the registered plant's own d(t); it is refused "
                                  "with disturbance.source: parameters")
            true_d = plant.d
    if declared:
        if plant is None:
            raise ConfigError("predictor.basis", "declared takes the regressors of the plant "
                                                 "that plant names, and it is not set for the "
                                                 "controller")
        regressor_basis = plant.basis
    return PredictorController(predictor_settings_from_params(params),
                               make_deadzone_from_params(params), make_delay_from_params(params),
                               make_reference_from_params(params), params["dt"], true_f=true_f,
                               true_d=true_d,
                               regressor_basis=regressor_basis)
