"""Gaussian RBF networks (paper eqs. 5-6) against hand-derived values.

s_j(Z) = exp(-||Z - c_j 1||^2 / eta^2); Phi_i uses Z_i = (x_1..x_i). Values are compared at
1e-15 relative: exp is correctly rounded to within an ulp or so.
"""

import math

import numpy as np
import pytest

from dosc_ros.core.rbf import RBFBasis

PAPER_CENTRES = np.arange(-5.0, 6.0)


def test_paper_basis_size_and_values_at_the_origin():
    basis = RBFBasis()
    assert basis.size == 11
    phi = basis.cascade([0.0, 0.0, 0.0])
    # ||0 - c 1||^2 = i c^2 for Z_i = (0, .., 0) in R^i.
    for i in range(3):
        expected = [math.exp(-(i + 1) * c * c) for c in PAPER_CENTRES]
        np.testing.assert_allclose(phi[i], expected, rtol=1e-15, atol=0)
    assert phi[0, 5] == 1.0                        # the node at c = 0


def test_hand_values_off_the_origin():
    basis = RBFBasis()
    phi = basis.cascade([1.0, 2.0])
    j = {c: k for k, c in enumerate(PAPER_CENTRES)}
    assert phi[0, j[1.0]] == 1.0                   # x1 = 1 sits on the node c = 1
    assert phi[0, j[0.0]] == pytest.approx(math.exp(-1.0), rel=1e-15)
    # Z_2 = (1, 2): distance^2 to (1, 1) is 1, to (2, 2) is 1, to (0, 0) is 5.
    assert phi[1, j[1.0]] == pytest.approx(math.exp(-1.0), rel=1e-15)
    assert phi[1, j[2.0]] == pytest.approx(math.exp(-1.0), rel=1e-15)
    assert phi[1, j[0.0]] == pytest.approx(math.exp(-5.0), rel=1e-15)
    assert phi[1, j[-5.0]] == pytest.approx(math.exp(-(36.0 + 49.0)), rel=1e-15)


def test_width_scales_the_distance():
    basis = RBFBasis(centres=[0.0, 1.0], width=2.0)
    phi = basis.cascade([1.0, -1.0])
    np.testing.assert_allclose(phi, [[math.exp(-1 / 4), 1.0],
                                     [math.exp(-2 / 4), math.exp(-4 / 4)]], rtol=1e-15)


def test_cascade_rows_equal_single_network_evaluations():
    basis = RBFBasis(centres=[-1.0, 0.5, 3.0], width=1.3)
    x = np.array([0.3, -1.2, 2.0, 0.7])
    phi = basis.cascade(x)
    assert phi.shape == (4, 3)
    for i in range(4):
        np.testing.assert_allclose(phi[i], basis(x[:i + 1]), rtol=1e-14)


def test_cascade_writes_into_out():
    basis = RBFBasis()
    out = np.empty((3, 11))
    result = basis.cascade([0.1, 0.2, 0.3], out=out)
    assert result is out
    np.testing.assert_array_equal(out, basis.cascade([0.1, 0.2, 0.3]))


def test_values_lie_in_zero_one_and_decay_far_away():
    phi = RBFBasis().cascade([40.0, -40.0, 40.0])
    assert np.all(phi >= 0) and np.all(phi <= 1)
    assert phi.max() < 1e-300


@pytest.mark.parametrize("kwargs, match", [
    ({"centres": []}, "non-empty"),
    ({"centres": [[0.0, 1.0]]}, "1-D"),
    ({"centres": [0.0, math.nan]}, "finite"),
    ({"width": 0.0}, "width"),
    ({"width": -1.0}, "width"),
    ({"width": math.inf}, "width"),
])
def test_bad_arguments_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RBFBasis(**kwargs)
