"""The predictor's residual over the horizon, ``r(t)`` (``docs/predictor.md``).

The predictor models the lumped terms as ``M(x) + r(t)`` (:mod:`.lumped_models` for
``M``); ``delta = F_hat - M`` is the residual now, and each class here is a
:class:`ResidualModel` that says what it is over ``[t, sigma]``:

* :class:`HoldResidual`: ``delta`` held (``disturbance_model: hold``);
* :class:`ARResidual`: forecast by an autoregressive model, per channel where its
  back-test beats the hold (``ar``; :class:`~dosc_ros.core.forecaster.ARForecaster`);
* :class:`HarmonicResidual`: a declared sum of sinusoids fitted online (``harmonic``;
  :class:`~dosc_ros.core.harmonic.HarmonicForecaster`);
* :class:`TrueDResidual`: the plant's own ``d(t)`` (``oracle_disturbance: plant``, for
  the oracle only: a perfect prediction).

:func:`make_residual` picks the one the settings and the given plant terms ask for.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class ResidualModel(Protocol):
    """What the control law asks of the residual's model over the horizon."""

    def reset(self) -> None:
        """Back to the initial state (nothing observed)."""

    def observe(self, t: float, delta: np.ndarray, horizon: float, gain: float) -> None:
        """Take the residual ``delta`` at sample time ``t`` (``horizon = sigma - t``,
        ``gain`` the observer's now); called from the closed loop's first sample on."""

    def forcing(self, t: float, times: np.ndarray, delta) -> np.ndarray | None:
        """The residual at each of ``times`` (the prediction steps' midpoints), shape
        ``(len(times), n)``, or None where ``delta`` is held over the whole horizon."""

    def at(self, t: float, when: float, delta) -> np.ndarray:
        """The residual the model uses at time ``when`` (the arrival time)."""

    def extras(self, at_sigma: np.ndarray) -> dict:
        """What it records each sample (``at_sigma``: :meth:`at` at the arrival time)."""


class HoldResidual:
    """``r = delta``, held over the horizon."""

    def reset(self) -> None:
        """Nothing is kept."""

    def observe(self, t, delta, horizon, gain) -> None:
        """Nothing is kept."""

    def forcing(self, t, times, delta):
        return None

    def at(self, t, when, delta) -> np.ndarray:
        return np.asarray(delta, dtype=float)

    def extras(self, at_sigma) -> dict:
        return {}


class ARResidual:
    """``r`` forecast by ``forecaster`` (its per-channel blend of forecast and hold).

    Parameters
    ----------
    forecaster : ARForecaster
        Or any forecaster with ``reset``, ``observe(t, values, horizon, gain)``,
        ``any_active``, ``forecast(t, times, current)`` and ``weight``.
    """

    def __init__(self, forecaster):
        self.forecaster = forecaster

    def reset(self) -> None:
        self.forecaster.reset()

    def observe(self, t, delta, horizon, gain) -> None:
        self.forecaster.observe(t, delta, horizon, gain=gain)

    def forcing(self, t, times, delta):
        if not self.forecaster.any_active:
            return None
        return self.forecaster.forecast(t, times, delta)

    def at(self, t, when, delta) -> np.ndarray:
        if not self.forecaster.any_active:
            return np.asarray(delta, dtype=float)
        return self.forecaster.forecast(t, [when], delta)[0]

    def extras(self, at_sigma) -> dict:
        return {"forecast_weight": self.forecaster.weight.tolist(),
                "r_at_sigma": at_sigma.tolist()}


class HarmonicResidual(ARResidual):
    """``r`` as a declared sum of sinusoids fitted online (a
    :class:`~dosc_ros.core.harmonic.HarmonicForecaster`); records the samples its gate
    left out, per channel."""

    def extras(self, at_sigma) -> dict:
        return {**super().extras(at_sigma),
                "harmonic_rejected": [float(c) for c in self.forecaster.rejected]}


class TrueDResidual:
    """The plant's own ``d(t)`` over the horizon (the oracle's ``oracle_disturbance:
    plant``); ``inner``, the residual model the settings ask for, still observes and
    records (its forecast is not used)."""

    def __init__(self, true_d, inner: ResidualModel):
        self.true_d = true_d
        self.inner = inner

    def reset(self) -> None:
        self.inner.reset()

    def observe(self, t, delta, horizon, gain) -> None:
        self.inner.observe(t, delta, horizon, gain)

    def forcing(self, t, times, delta) -> np.ndarray:
        d = self.true_d
        return np.array([d(float(m)) for m in times])

    def at(self, t, when, delta) -> np.ndarray:
        return np.asarray(self.true_d(when), dtype=float)

    def extras(self, at_sigma) -> dict:
        return self.inner.extras(at_sigma)


def make_residual(settings, true_d=None) -> ResidualModel:
    """The residual model ``settings.disturbance_model`` asks for, wrapped in the plant's
    true ``d`` when it is given (the oracle's ``oracle_disturbance: plant``)."""
    forecaster = settings.make_forecaster()
    if forecaster is None:
        inner = HoldResidual()
    elif settings.disturbance_model == "harmonic":
        inner = HarmonicResidual(forecaster)
    else:
        inner = ARResidual(forecaster)
    return inner if true_d is None else TrueDResidual(true_d, inner)
