"""The dead-zone D(v) (paper eqs. 2-4) against hand-derived values.

With m = 2, b_r = 1.5, b_l = -0.5:
    right piece  v >= 1.5:       D(v) = 2 (v - 1.5)   e.g. D(3)    = 3
    dead band    -0.5 < v < 1.5: D(v) = 0
    left piece   v <= -0.5:      D(v) = 2 (v + 0.5)   e.g. D(-2)   = -3
Every value below is exact in binary floating point, so equality is the right check.
"""

import math

import pytest

from dosc_ros.core.deadzone import DeadZone, NoDeadZone, identity_deadzone

DZ = DeadZone(m=2.0, b_r=1.5, b_l=-0.5)


@pytest.mark.parametrize("v, expected", [
    (3.0, 3.0), (1.75, 0.5), (100.0, 197.0),          # right piece m (v - b_r)
    (1.0, 0.0), (0.0, 0.0), (-0.25, 0.0),             # dead band
    (-2.0, -3.0), (-0.75, -0.5), (-100.0, -199.0),    # left piece m (v - b_l)
])
def test_three_pieces(v, expected):
    assert DZ(v) == expected


def test_boundaries_are_zero_and_continuous():
    # At the break points both neighbouring pieces give 0: D is continuous there.
    assert DZ(1.5) == 0.0 and DZ(-0.5) == 0.0
    eps = 1e-9
    assert DZ(1.5 + eps) == pytest.approx(2 * eps, abs=1e-15)
    assert DZ(1.5 - eps) == 0.0
    assert DZ(-0.5 - eps) == pytest.approx(-2 * eps, abs=1e-15)
    assert DZ(-0.5 + eps) == 0.0


@pytest.mark.parametrize("v", [-7.0, -0.5, -0.1, 0.0, 0.9, 1.5, 2.0, 9.0])
def test_split_into_linear_part_and_bounded_residual(v):
    # D(v) = m v + d(v) with |d(v)| <= m max(b_r, -b_l) = 3.
    assert DZ.linear_part(v) == 2.0 * v
    assert DZ.linear_part(v) + DZ.residual(v) == pytest.approx(DZ(v), abs=1e-12)
    assert abs(DZ.residual(v)) <= DZ.residual_bound + 1e-12
    assert DZ.residual_bound == 3.0


def test_residual_hand_values():
    # Outside the band d(v) is the constant -m b_r (right) or -m b_l (left).
    assert DZ.residual(5.0) == -3.0
    assert DZ.residual(-5.0) == 1.0
    assert DZ.residual(1.0) == -2.0      # inside the band d(v) = -m v


@pytest.mark.parametrize("u", [-3.0, -0.5, 0.0, 0.5, 4.0])
def test_inverse_is_a_right_inverse(u):
    v = DZ.inverse(u)
    assert DZ(v) == pytest.approx(u, abs=1e-12)
    if u > 0:
        assert v >= DZ.b_r
    elif u < 0:
        assert v <= DZ.b_l


@pytest.mark.parametrize("kwargs, name", [
    ({"m": 0.0, "b_r": 1.0, "b_l": -1.0}, "m"),
    ({"m": -1.0, "b_r": 1.0, "b_l": -1.0}, "m"),
    ({"m": 1.0, "b_r": 0.0, "b_l": -1.0}, "b_r"),
    ({"m": 1.0, "b_r": 1.0, "b_l": 0.0}, "b_l"),
    ({"m": 1.0, "b_r": 1.0, "b_l": 0.5}, "b_l"),
    ({"m": math.nan, "b_r": 1.0, "b_l": -1.0}, "m"),
    ({"m": 1.0, "b_r": math.inf, "b_l": -1.0}, "b_r"),
])
def test_bad_parameters_refused_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        DeadZone(**kwargs)


def test_no_deadzone_is_identity():
    ideal = identity_deadzone()
    assert isinstance(ideal, NoDeadZone)
    for v in (-3.0, -0.1, 0.0, 0.2, 5.0):
        assert ideal(v) == v and ideal.residual(v) == 0.0 and ideal.inverse(v) == v
    assert ideal.m == 1.0 and ideal.residual_bound == 0.0
