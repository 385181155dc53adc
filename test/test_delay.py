"""Input delays and the delay line: interpolation, the zero before the first command, and
the rule for a release time ``t - tau(t)`` that would run backwards (``dtau/dt >= 1``).

The recorded signals below are linear in t, so linear interpolation is exact and each
expected value is a hand-derived formula; the tolerance 1e-12 only covers rounding.
"""

import math

import pytest

from dosc_ros.core.delay import (CallableDelay, ConstantDelay, DelayLine, SinusoidalDelay,
                                 make_delay)

DT = 0.01


def _record_linear(line, slope, intercept, until):
    """Record u(t_k) = slope t_k + intercept at t_k = k DT, k = 0..until/DT; after each record
    release at t_k, as the actuator does; return {t_k: released value}."""
    released = {}
    for k in range(int(round(until / DT)) + 1):
        t = k * DT
        line.record(t, slope * t + intercept)
        released[t] = line.release(t)
    return released


def test_constant_delay_interpolates_between_samples():
    line = DelayLine(ConstantDelay(0.25))
    line.record(0.0, 0.0)
    line.record(0.1, 1.0)
    line.record(0.2, 4.0)
    # release(0.3) reads s = 0.05: halfway between u(0) = 0 and u(0.1) = 1.
    assert line.release(0.3) == pytest.approx(0.5, abs=1e-12)
    # s = 0.175: three quarters of the way from u(0.1) = 1 to u(0.2) = 4.
    assert line.release(0.425) == pytest.approx(3.25, abs=1e-12)
    # past the newest sample the newest value is held.
    assert line.release(0.5) == 4.0


def test_zero_before_the_first_command():
    line = DelayLine(ConstantDelay(0.5))
    assert line.release(0.0) == 0.0               # nothing recorded yet
    line.record(0.0, 7.0)
    for t in (0.1, 0.2, 0.49):                    # s = t - 0.5 < 0: before the first sample
        assert line.release(t) == 0.0
    assert line.release(0.5) == 7.0               # s = 0 is the first sample itself


def test_zero_delay_releases_the_sample_just_recorded():
    line = DelayLine(ConstantDelay(0.0))
    for k, value in enumerate((3.0, -1.0, 2.5)):
        line.record(k * DT, value)
        assert line.release(k * DT) == value


def test_constant_delay_on_a_linear_record():
    tau = 0.137        # not a multiple of DT: every release interpolates
    released = _record_linear(DelayLine(ConstantDelay(tau)), 3.0, 1.0, until=2.0)
    for t, value in released.items():
        expected = 0.0 if t < tau else 3.0 * (t - tau) + 1.0
        assert value == pytest.approx(expected, abs=1e-12), t


def test_sinusoidal_delay_on_a_linear_record():
    # tau(t) = 0.5 + 0.2 sin t: |amplitude| frequency = 0.2 < 1, so t - tau(t) increases.
    delay = SinusoidalDelay(0.5, 0.2, 1.0)
    assert delay(math.pi / 2) == pytest.approx(0.7, abs=1e-15)
    assert delay.max_value == pytest.approx(0.7)
    released = _record_linear(DelayLine(delay), -2.0, 0.5, until=4.0)
    for t, value in released.items():
        s = t - (0.5 + 0.2 * math.sin(t))
        expected = 0.0 if s < 0 else -2.0 * s + 0.5
        assert value == pytest.approx(expected, abs=1e-12), t
    assert released[2.0] == pytest.approx(-2.0 * (1.5 - 0.2 * math.sin(2.0)) + 0.5, abs=1e-12)


def test_time_varying_delay_released_in_a_running_loop():
    # The actuator's order of operations: record at t_k, then release at t_k.
    delay = SinusoidalDelay(0.3, 0.1, 2.0)
    line = DelayLine(delay)
    for k in range(300):
        t = k * DT
        line.record(t, 5.0 * t)
        s = t - delay(t)
        expected = 0.0 if s < 0 else 5.0 * s
        assert line.release(t) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("amplitude, frequency", [(1.5, 1.0), (1.0, 1.0), (0.5, 2.0),
                                                  (-0.6, 2.0)])
def test_sinusoid_with_dtau_dt_reaching_one_is_refused_at_construction(amplitude, frequency):
    # max dtau/dt = |amplitude| frequency >= 1: the release time would stop or run backwards.
    with pytest.raises(ValueError, match="backwards"):
        SinusoidalDelay(2.0, amplitude, frequency)


def test_sinusoid_that_goes_negative_is_refused():
    with pytest.raises(ValueError, match="negative"):
        SinusoidalDelay(0.1, 0.2, 1.0)


def test_callable_delay_running_backwards_is_refused_by_release():
    # tau(t) = 0.5 + 0.6 sin 2t has dtau/dt = 1.2 cos 2t, >= 1 near t = 0 (mod pi): the
    # release time t - tau(t) decreases there. The line must serve every release up to the
    # first decrease and refuse exactly that one.
    def tau(t):
        return 0.5 + 0.6 * math.sin(2.0 * t)

    line = DelayLine(CallableDelay(tau, max_value=1.1, name="0.5+0.6*sin(2t)"))
    times = [k * DT for k in range(400)]
    release_times = [t - tau(t) for t in times]
    first_back = next(k for k in range(1, len(times))
                      if release_times[k] < max(release_times[:k]) - 1e-12)
    for k in range(first_back):
        line.record(times[k], 1.0)
        line.release(times[k])
    line.record(times[first_back], 1.0)
    with pytest.raises(ValueError, match="dtau/dt >= 1"):
        line.release(times[first_back])


def test_callable_delay_steeper_than_one_everywhere_is_refused():
    line = DelayLine(CallableDelay(lambda t: 1.5 * t, max_value=10.0))
    line.record(0.0, 1.0)
    line.release(0.0)
    line.record(0.1, 1.0)
    with pytest.raises(ValueError, match="earlier than the previous"):
        line.release(0.1)                        # s = -0.05 < 0 = the previous release


def test_record_times_must_increase():
    line = DelayLine(ConstantDelay(0.1))
    line.record(0.0, 1.0)
    with pytest.raises(ValueError, match="not after"):
        line.record(0.0, 2.0)


def test_memory_stays_bounded_in_a_long_run():
    line = DelayLine(ConstantDelay(0.1), keep=0.2)
    released = _record_linear(line, 1.0, 0.0, until=100.0)          # 10001 samples
    # Only samples within tau + keep = 0.3 s of the newest one are kept; a few spare.
    assert len(line) <= int(0.3 / DT) + 3
    assert released[100.0] == pytest.approx(99.9, abs=1e-9)


def test_make_delay_and_describe():
    assert make_delay(0.4) == ConstantDelay(0.4)
    assert make_delay(0.4).describe() == 0.4
    sin = make_delay({"offset": 0.8, "amplitude": 0.5, "frequency": 1.0})
    assert sin == SinusoidalDelay(0.8, 0.5, 1.0)
    assert sin.describe() == "0.8+0.5*sin(1*t)"
    assert sin.rate(0.0) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="unknown keys"):
        make_delay({"offset": 1.0, "phase": 0.0})
    with pytest.raises(ValueError):
        make_delay(True)
    with pytest.raises(ValueError, match=">= 0"):
        ConstantDelay(-0.1)
    with pytest.raises(ValueError):
        ConstantDelay(math.nan)


def test_actuator_releases_a_torque_only_once_no_command_to_come_can_change_it():
    """``release_if_known``: covered by a recorded command, or before every future one."""
    from dosc_ros.core.actuator import Actuator

    actuator = Actuator(lambda v: v, SinusoidalDelay(0.3, 0.2, 1.0))
    # Nothing recorded: 0 is final for a release time before the next command's time.
    assert actuator.release_if_known(0.2, next_command_time=0.0) == 0.0   # s = -0.14
    assert actuator.release_if_known(0.6, next_command_time=0.0) is None  # s = 0.19
    for k in range(5):
        actuator.record(0.1 * k, 1.0 + k)      # commands up to t = 0.4
    t = 0.6
    s = t - (0.3 + 0.2 * math.sin(t))          # 0.187: between 0.1 and 0.2
    assert actuator.release_if_known(t, next_command_time=0.5) == pytest.approx(
        2.0 + (s - 0.1) / 0.1, abs=1e-12)
    t_late = 0.8                                # s = 0.357: covered by the command at 0.4
    assert actuator.release_if_known(t_late, 0.5) == pytest.approx(
        4.0 + (t_late - 0.3 - 0.2 * math.sin(t_late) - 0.3) / 0.1, abs=1e-12)
    assert actuator.release_if_known(1.0, 0.5) is None   # s = 0.53 > 0.4: command 0.5 decides
