"""The harmonic disturbance forecaster (core/harmonic.py) and its parameters."""

import math

import numpy as np
import pytest

from dosc_ros.core.harmonic import HarmonicForecaster, frequencies_by_channel
from dosc_ros.core.parameters import ConfigError, defaults, validate
from dosc_ros.core.plants import make_plant
from dosc_ros.core.predictor_settings import PredictorSettings

EXAMPLE1_FREQUENCIES = ((1.0,), (0.5,), (0.2, 0.1))


def through_the_observer(signal, mismatch, until, dt=0.001, startup=(500.0, 0.05),
                         gain=20.0):
    """Feed a forecaster-like consumer with ``signal`` as the observer sees it.

    Yields ``(t, residual, gain)`` per sample: ``signal`` through the observer's
    Euler filter (its estimate moves by ``l dt`` towards the step-averaged
    signal, taken at the step's midpoint), started at 0, minus ``mismatch`` times
    the filter's decay (the observer's residual starts at ``-f(x0)``), with the
    start-up gain over the first ``startup[1]`` seconds.
    """
    estimate, decay = np.zeros(len(mismatch)), 1.0
    for k in range(int(round(until / dt)) + 1):
        t = k * dt
        l_now = startup[0] if t < startup[1] else gain
        yield t, estimate - mismatch * decay, l_now
        estimate = estimate + dt * l_now * (signal(t + 0.5 * dt) - estimate)
        decay *= 1.0 - dt * l_now


def test_example1s_disturbance_is_forecast_over_the_horizon_from_20_ms_of_residual():
    # The residual is d lagged by the observer (start-up gain 500, then 20) and offset by
    # the observer's initial mismatch; the fit through the same filter forecasts d itself.
    d = make_plant("example1").d
    forecaster = HarmonicForecaster(EXAMPLE1_FREQUENCIES)
    mismatch = np.array([0.3, -1.0, 2.0])
    worst = {}
    for t, residual, gain in through_the_observer(d, mismatch, 0.4):
        forecaster.observe(t, residual, 1.5, gain=gain)
        k = int(round(t / 0.001))
        if k in (20, 400):
            times = t + np.linspace(0.0, 1.5, 31)
            got = forecaster.forecast(t, times, residual)
            want = np.array([d(s) for s in times])
            worst[k] = np.abs(got - want).max(axis=0)
            hold = np.abs(want - residual).max(axis=0)
    # After 20 ms: d1 and d2 to 1e-4; d3's two low frequencies are nearly collinear over
    # 20 ms (the ridge splits them), 1e-2 over 1.5 s. After 0.4 s every channel to 1e-3.
    assert (worst[20] <= [1e-4, 1e-4, 1e-2]).all(), worst[20]
    assert (worst[400] <= 1e-3).all(), worst[400]
    # The hold of the residual at 0.4 s is off by more than 0.2 on every channel.
    assert (hold > 0.2).all(), hold


@pytest.mark.parametrize("gate", [0.1, math.inf])
def test_the_gate_leaves_a_burst_of_stiff_samples_out_of_the_fit(gate):
    # At 0.3 s, 20 samples of channel 3's residual are off by 10^3 (as where the plant
    # moves faster than a sample resolves); gated, they are counted and the forecast
    # keeps its accuracy; taken, they ruin it.
    d = make_plant("example1").d
    forecaster = HarmonicForecaster(EXAMPLE1_FREQUENCIES, gate=gate, warmup=0.1)
    for t, residual, gain in through_the_observer(d, np.zeros(3), 0.4):
        if 0.3 <= t < 0.32:
            residual = residual + np.array([0.0, 0.0, 1e3])
        forecaster.observe(t, residual, 1.5, gain=gain)
    times = t + np.linspace(0.0, 1.5, 31)
    error = np.abs(forecaster.forecast(t, times, residual)
                   - np.array([d(s) for s in times])).max(axis=0)
    if math.isfinite(gate):
        assert forecaster.rejected.tolist() == [0, 0, 20]
        assert (error <= 1e-2).all(), error
    else:
        assert forecaster.rejected.tolist() == [0, 0, 0]
        assert error[2] > 1.0, error


def test_a_constant_term_fits_a_bias_and_an_unmodelled_channel_holds():
    signal = lambda t: np.array([0.7 + 0.2 * math.sin(2.0 * t), math.sin(t)])  # noqa: E731
    forecaster = HarmonicForecaster([[0.0, 2.0], []])
    for t, residual, gain in through_the_observer(signal, np.zeros(2), 2.0):
        forecaster.observe(t, residual, 1.0, gain=gain)
    times = t + np.array([0.0, 0.5, 1.0])
    got = forecaster.forecast(t, times, [9.0, 9.0])
    want = np.array([signal(s) for s in times])
    assert np.abs(got[:, 0] - want[:, 0]).max() <= 1e-4
    assert (got[:, 1] == 9.0).all()               # held at the current value
    assert forecaster.weight.tolist() == [1.0, 0.0]


def test_before_any_sample_every_channel_holds():
    forecaster = HarmonicForecaster(EXAMPLE1_FREQUENCIES)
    assert not forecaster.any_active
    got = forecaster.forecast(0.0, [0.0, 1.0], [1.0, 2.0, 3.0])
    assert got.tolist() == [[1.0, 2.0, 3.0]] * 2


def test_a_non_finite_residual_is_left_out_and_counted_even_without_the_gate():
    forecaster = HarmonicForecaster([[1.0], [2.0]])
    forecaster.observe(0.0, [0.1, 0.2], 1.0, gain=20.0)
    forecaster.observe(0.001, [math.nan, 0.2], 1.0, gain=20.0)
    assert forecaster.rejected.tolist() == [1, 0]
    assert all(np.isfinite(c).all() for c in forecaster.coefficients)
    assert np.isfinite(forecaster.forecast(0.001, [0.5], [0.0, 0.0])).all()


def test_reset_forgets_the_fit():
    d = make_plant("example1").d
    forecaster = HarmonicForecaster(EXAMPLE1_FREQUENCIES)
    for t, residual, gain in through_the_observer(d, np.zeros(3), 0.1):
        forecaster.observe(t, residual, 1.5, gain=gain)
    assert forecaster.any_active
    forecaster.reset()
    assert not forecaster.any_active
    assert all((c == 0).all() for c in forecaster.coefficients)


@pytest.mark.parametrize("kwargs, words", [
    ({"frequencies": [[-1.0]]}, "frequencies of channel 1"),
    ({"frequencies": [[1.0], [math.nan]]}, "frequencies of channel 2"),
    ({"frequencies": [[1.0, 1.0]]}, "repeat"),
    ({"frequencies": []}, "one entry per channel"),
    ({"frequencies": 3.0}, "one sequence of frequencies per channel"),
    ({"frequencies": [[1.0]], "forgetting_time": 0.0}, "forgetting_time"),
    ({"frequencies": [[1.0]], "ridge": -1.0}, "ridge"),
    ({"frequencies": [[1.0]], "gate": 0.0}, "gate"),
    ({"frequencies": [[1.0]], "warmup": -0.1}, "warmup")])
def test_forecaster_arguments_out_of_range_are_refused_by_name(kwargs, words):
    with pytest.raises(ValueError, match=words):
        HarmonicForecaster(**kwargs)


def test_observe_refuses_bad_samples_by_name():
    forecaster = HarmonicForecaster([[1.0], [2.0]])
    with pytest.raises(ValueError, match="2 entries"):
        forecaster.observe(0.0, [1.0], 1.0, gain=20.0)
    with pytest.raises(ValueError, match="gain"):
        forecaster.observe(0.0, [1.0, 2.0], 1.0)
    forecaster.observe(0.0, [1.0, 2.0], 1.0, gain=20.0)
    with pytest.raises(ValueError, match="forward in time"):
        forecaster.observe(0.0, [1.0, 2.0], 1.0, gain=20.0)


def test_terms_become_per_channel_frequencies():
    assert frequencies_by_channel([1.0, 0.5, 0.2, 0.1], [1.0, 2.0, 3.0, 3.0], 3) == \
        EXAMPLE1_FREQUENCIES
    assert frequencies_by_channel([2.0], [2.0], 3) == ((), (2.0,), ())
    with pytest.raises(ValueError, match="channel 4.0"):
        frequencies_by_channel([1.0], [4.0], 3)
    with pytest.raises(ValueError, match="2 frequencies but 1 channels"):
        frequencies_by_channel([1.0, 2.0], [1.0], 3)


@pytest.mark.parametrize("override, name", [
    ({"predictor.harmonic_frequencies": [1.0, -0.5, 0.2, 0.1]},
     "predictor.harmonic_frequencies"),
    ({"predictor.harmonic_frequencies": [1.0, 1.0, 0.2, 0.1],
      "predictor.harmonic_channels": [1.0, 1.0, 3.0, 3.0]}, "predictor.harmonic_frequencies"),
    ({"predictor.harmonic_channels": [1.0, 2.0, 3.0]}, "predictor.harmonic_channels"),
    ({"predictor.harmonic_channels": [1.0, 2.0, 3.0, 4.0]}, "predictor.harmonic_channels"),
    ({"predictor.harmonic_channels": [1.0, 2.0, 3.0, 2.5]}, "predictor.harmonic_channels"),
    ({"predictor.harmonic_forgetting_time": 0.0}, "predictor.harmonic_forgetting_time"),
    ({"predictor.harmonic_ridge": -1e-3}, "predictor.harmonic_ridge"),
    ({"predictor.harmonic_gate": -1.0}, "predictor.harmonic_gate"),
    ({"predictor.harmonic_warmup": -1.0}, "predictor.harmonic_warmup"),
    ({"predictor.disturbance_model": "fourier"}, "predictor.disturbance_model")])
def test_bad_harmonic_parameters_are_refused_naming_them(override, name):
    with pytest.raises(ConfigError) as info:
        validate({**defaults(), **override})
    assert info.value.name == name


def test_settings_make_the_harmonic_forecaster_and_check_its_frequencies():
    settings = PredictorSettings(disturbance_model="harmonic",
                                 harmonic_frequencies=EXAMPLE1_FREQUENCIES)
    settings.check()
    forecaster = settings.make_forecaster()
    assert isinstance(forecaster, HarmonicForecaster)
    assert forecaster.frequencies == [list(ch) for ch in EXAMPLE1_FREQUENCIES]
    with pytest.raises(ValueError, match="harmonic_frequencies must have one sequence per"):
        PredictorSettings(disturbance_model="harmonic",
                          harmonic_frequencies=((1.0,), (0.5,))).check()
    with pytest.raises(ValueError, match="harmonic_forgetting_time"):
        PredictorSettings(disturbance_model="harmonic", harmonic_forgetting_time=-1.0,
                          harmonic_frequencies=EXAMPLE1_FREQUENCIES).check()
