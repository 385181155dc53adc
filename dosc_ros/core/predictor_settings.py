"""The predictor's settings: one frozen dataclass and its checks (``docs/predictor.md``).

The parameters are declared in :mod:`.predictor_params` (one spec ``predictor.<name>``
per field of the same name, with its type, range and description);
:func:`predictor_settings_from_params` reads them into :class:`PredictorSettings`, whose
:meth:`~PredictorSettings.check` refuses a value out of range for a controller built
without the flat parameters (a test, a benchmark).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .forecaster import ARForecaster
from .harmonic import HarmonicForecaster, frequencies_by_channel
from .predictor_params import PREDICTOR_SPECS

#: Settings that may change on a running controller (the others need a new run).
LIVE_SETTINGS = ("k", "eps", "b", "observer_gain", "rls_gamma", "rls_forgetting", "max_step")


@dataclass(frozen=True)
class PredictorSettings:
    """Gains and options of the predictor controller for order ``n = len(k)``.

    Attributes
    ----------
    k : tuple of float, length n
        Surface gains ``k_i > 0``.
    eps : tuple of float, length n - 1
        DSC filter time constants ``eps_2..eps_n > 0`` (s, in arrival time).
    b : float
        The plant's input gain (known to the controller), nonzero.
    observer_gain : float
        ``l > 0`` of the lumped-term observer and the regressor filter (1/s).
    observer_startup_gain, observer_startup_time : float
        A gain ``>= 0`` (1/s) the observer and filters use over the first
        ``observer_startup_time >= 0`` seconds from the first sample instead of
        ``observer_gain`` (0: off). A plant that escapes open loop needs its first
        commands on a converged estimate: ``l = 20`` lags by 50 ms.
    rls_gamma, rls_forgetting, rls_initial_covariance : float
        ``gamma > 0``, ``beta >= 0`` (1/s), ``Gamma_i(0) = g0 I`` with ``g0 > 0``.
    max_step : float
        Largest RK4 step of the prediction (s), > 0.
    identification : bool
        Run the open-loop identification phase first.
    identification_time : float
        Its length (s).
    identification_amplitude : float
        ``A`` in ``u_c = A sum_j sin(w_j t)``.
    identification_frequencies : tuple of float
        The ``w_j`` (rad/s).
    plant_open_loop_stable : bool
        The configuration's declaration that the plant is stable with ``u = 0``;
        the identification phase is refused without it.
    applied_input : str
        ``measured``: the lumped-term observer is driven by the torque the plant
        reports it applied (``advance(dt, applied_input=u)``); ``committed``: by
        the controller's own record of what the actuator releases. The two are
        the same value when every torque arrives in time.
    fast_prediction : bool
        Use the closed-form composition of the affine RK4 steps (same numbers as
        the step loop to round-off) instead of the loop.
    disturbance_model : str
        ``hold``: the residual ``r = F_hat - f_hat`` is held constant over the
        horizon; ``ar``: it is forecast by :class:`~dosc_ros.core.forecaster.ARForecaster`
        (per channel, where its back-test beats the hold).
    ar_order, ar_window, ar_sample_period, ar_refit_period, ar_ridge, ar_backtest_origins
        The forecaster's AR order ``p >= 1``, fitting window (s), sampling and
        refit periods (s), relative ridge weight ``>= 0`` and back-test length.
    ar_lag_correction : bool
        Advance the forecast by the observer's lag ``1 / l``.
    ar_blend_time : float
        Time (s) over which a channel blends between hold and forecast when its
        back-test's verdict changes (0: at once).
    regressor_mask : tuple of float
        A user-given basis for the least squares: ``n (n + 1)`` entries 0 or 1, row
        ``i`` (constant, ``x_1..x_n``) saying which regressors ``F_i``'s model uses
        (within the strict-feedback pattern); empty: every one of ``1, x_1..x_i``.
    basis : str
        ``generic``: the state-linear regressors ``1, x_1..x_i`` (with ``regressor_mask``);
        ``declared``: the plant's declared regressor functions ``1, phi_i(x)``
        (:class:`~dosc_ros.core.basis.RegressorBasis`), filtered by the observer's filter,
        and the prediction integrates that nonlinear model.
    model_input_clamp : bool
        With ``basis: declared``: the model is evaluated at the state clipped to the box
        of the states seen so far (the fit says nothing beyond it; ``exp(-x3)`` on
        Example 1 extrapolates to overflow).
    recovery_time : float
        ``T > 0``: the DSC tracks a recovery reference ``y_d + w`` instead of ``y_d``, with
        ``w(s) = (a + b (s - s0)) exp(-(s - s0) / T)`` in arrival time from the first
        sample's ``s0 = sigma``, ``a``, ``b`` chosen so that ``y_d + w`` starts at the
        predicted output and its predicted rate (``P_1``, ``P_2 + M_1(P)``): the surfaces
        start at 0 and the reference reaches ``y_d`` smoothly. 0: off.
    prediction_integrator : str
        ``rk4`` (the step loop, or its closed form for the affine model) or ``rosenbrock``:
        the two-stage L-stable linearly implicit method ROS2 with a finite-difference
        Jacobian (:func:`~dosc_ros.core.prediction.predict_rosenbrock`), for a nonlinear
        model (the oracle's true f, ``basis: declared``) predicted where it is stiff.
    recovery_torque_bound : float
        ``U > 0``: the recovery mode
        (:meth:`~dosc_ros.core.predictor.PredictorController._recovery_command`) replaces
        the DSC while the predicted state is outside the region, with its torque bounded by
        ``U``; 0: off.
    recovery_region : float
        ``r > 0``: the recovery mode is active while ``|P_i - a_{i-1}| > r`` for some
        ``i < n`` (``a_0 = y_d``, ``a_i`` its cascade's targets), and hands back to the DSC
        once the prediction is inside ``r / 2`` (hysteresis).
    """

    k: tuple = (3.0, 3.0, 3.0)
    eps: tuple = (0.02, 0.02)
    b: float = 1.0
    observer_gain: float = 20.0
    observer_startup_gain: float = 0.0
    observer_startup_time: float = 0.0
    rls_gamma: float = 1.0
    rls_forgetting: float = 0.2
    rls_initial_covariance: float = 100.0
    max_step: float = 0.005
    identification: bool = False
    identification_time: float = 6.0
    identification_amplitude: float = 2.0
    identification_frequencies: tuple = (1.1, 2.3, 3.7)
    plant_open_loop_stable: bool = False
    applied_input: str = "measured"
    fast_prediction: bool = True
    disturbance_model: str = "hold"
    ar_order: int = 6
    ar_window: float = 10.0
    ar_sample_period: float = 0.1
    ar_refit_period: float = 0.1
    ar_ridge: float = 1e-8
    ar_backtest_origins: int = 20
    ar_lag_correction: bool = True
    ar_blend_time: float = 0.0
    harmonic_frequencies: tuple = ()
    harmonic_forgetting_time: float = 10.0
    harmonic_ridge: float = 1e-9
    harmonic_gate: float = 0.1
    harmonic_warmup: float = 0.1
    model_filter: str = "euler"
    regressor_mask: tuple = ()
    basis: str = "generic"
    model_input_clamp: bool = False
    recovery_time: float = 0.0
    prediction_integrator: str = "rk4"
    recovery_torque_bound: float = 0.0
    recovery_region: float = 1.0

    @property
    def n(self) -> int:
        return len(self.k)

    def mask(self):
        """The least squares' regressor mask ``(n, n + 1)``, or None for the full pattern."""
        if not self.regressor_mask:
            return None
        n = self.n
        values = np.asarray(self.regressor_mask, dtype=float)
        if values.size != n * (n + 1) or not np.isin(values, (0.0, 1.0)).all():
            raise ValueError(f"must be {n * (n + 1)} entries 0 or 1, got "
                             f"{list(self.regressor_mask)!r}")
        mask = values.reshape(n, n + 1).astype(bool)
        if (mask & ~np.tri(n, n + 1, k=1, dtype=bool)).any():
            raise ValueError("row i may use only the constant and x_1..x_i (strict feedback)")
        return mask

    def make_forecaster(self) -> ARForecaster | HarmonicForecaster | None:
        """The disturbance forecaster these settings ask for (None for ``hold``)."""
        if self.disturbance_model == "harmonic":
            return HarmonicForecaster(self.harmonic_frequencies,
                                      forgetting_time=self.harmonic_forgetting_time,
                                      ridge=self.harmonic_ridge,
                                      gate=self.harmonic_gate or math.inf,
                                      warmup=self.harmonic_warmup)
        if self.disturbance_model != "ar":
            return None
        return ARForecaster(self.n, order=self.ar_order, window=self.ar_window,
                            sample_period=self.ar_sample_period,
                            refit_period=self.ar_refit_period, ridge=self.ar_ridge,
                            backtest_origins=self.ar_backtest_origins,
                            lag=1.0 / self.observer_gain if self.ar_lag_correction else 0.0,
                            blend_time=self.ar_blend_time)

    def check(self) -> None:
        """Raise ValueError naming the first setting that is out of range."""
        n = self.n
        if n < 2:
            raise ValueError(f"predictor: k must have n >= 2 entries, got {len(self.k)}")
        if len(self.eps) != n - 1:
            raise ValueError(f"predictor: eps must have n - 1 = {n - 1} entries, "
                             f"got {len(self.eps)}")
        for name in ("k", "eps"):
            for j, value in enumerate(getattr(self, name)):
                if not (math.isfinite(value) and value > 0):
                    raise ValueError(f"predictor: {name}[{j}] must be > 0, got {value!r}")
        for name in ("observer_gain", "rls_gamma", "rls_initial_covariance", "max_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"predictor: {name} must be > 0, got {value!r}")
        for name in ("rls_forgetting", "identification_time", "identification_amplitude",
                     "recovery_time", "recovery_torque_bound", "observer_startup_gain",
                     "observer_startup_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"predictor: {name} must be >= 0, got {value!r}")
        if self.applied_input not in ("measured", "committed"):
            raise ValueError(f"predictor: applied_input must be 'measured' or 'committed', "
                             f"got {self.applied_input!r}")
        if not (math.isfinite(self.b) and self.b != 0):
            raise ValueError(f"predictor: b must be finite and nonzero, got {self.b!r}")
        if self.regressor_mask:
            try:
                self.mask()
            except ValueError as exc:
                raise ValueError(f"predictor: regressor_mask: {exc}") from None
        if self.basis not in ("generic", "declared"):
            raise ValueError(f"predictor: basis must be 'generic' or 'declared', "
                             f"got {self.basis!r}")
        if self.basis == "declared" and self.regressor_mask:
            raise ValueError("predictor: regressor_mask applies to the generic basis only "
                             "(basis: declared takes the plant's own regressors)")
        if not (math.isfinite(self.recovery_region) and self.recovery_region > 0):
            raise ValueError(f"predictor: recovery_region must be > 0, "
                             f"got {self.recovery_region!r}")
        if self.prediction_integrator not in ("rk4", "rosenbrock"):
            raise ValueError(f"predictor: prediction_integrator must be 'rk4' or "
                             f"'rosenbrock', got {self.prediction_integrator!r}")
        if self.model_filter not in ("euler", "trapezoid"):
            raise ValueError(f"predictor: model_filter must be 'euler' or 'trapezoid', "
                             f"got {self.model_filter!r}")
        if self.disturbance_model not in ("hold", "ar", "harmonic"):
            raise ValueError(f"predictor: disturbance_model must be 'hold', 'ar' or "
                             f"'harmonic', got {self.disturbance_model!r}")
        if self.disturbance_model == "ar":
            try:
                self.make_forecaster()
            except ValueError as exc:
                raise ValueError(f"predictor: {exc}".replace("ARForecaster: ", "ar_")) \
                    from None
        if self.disturbance_model == "harmonic":
            if len(self.harmonic_frequencies) != n:
                raise ValueError(f"predictor: harmonic_frequencies must have one sequence per "
                                 f"channel (n = {n}), got {len(self.harmonic_frequencies)}")
            try:
                self.make_forecaster()
            except ValueError as exc:
                raise ValueError(f"predictor: {exc}".replace("HarmonicForecaster: ",
                                                             "harmonic_")) from None
        if self.identification and not self.plant_open_loop_stable:
            raise ValueError("predictor: the identification phase runs the plant open loop and "
                             "is refused unless the plant is declared open-loop stable")


#: The settings' field names (what :func:`predictor_settings_from_params` fills from specs).
_SETTINGS_FIELDS = frozenset(f.name for f in fields(PredictorSettings))

# --- from the flat parameter namespace -------------------------------------------

def predictor_settings_from_params(params: dict) -> PredictorSettings:
    """The ``predictor.*`` block of a (validated) parameter dict.

    Derived from the specs (:data:`~dosc_ros.core.predictor_params.PREDICTOR_SPECS`): each
    spec ``predictor.<name>`` whose name is a settings field gives that field (arrays as
    tuples). Two fields are read in their own way: ``harmonic_frequencies`` (by channel,
    with ``harmonic_channels``) and ``regressor_mask`` (``[-1]``: none).
    """
    values = {}
    for spec in PREDICTOR_SPECS:
        name = spec.name[len("predictor."):]
        if name in _SETTINGS_FIELDS:
            value = params[spec.name]
            values[name] = tuple(value) if isinstance(value, (list, tuple)) else value
    p = "predictor."
    values["harmonic_frequencies"] = frequencies_by_channel(
        params[p + "harmonic_frequencies"], params[p + "harmonic_channels"],
        len(params[p + "k"])) if params[p + "disturbance_model"] == "harmonic" else ()
    values["regressor_mask"] = () if list(params[p + "regressor_mask"]) == [-1.0] \
        else tuple(params[p + "regressor_mask"])
    return PredictorSettings(**values)

