from fractions import Fraction

import numpy as np
import pytest

from underact.powers import apow, homogeneous_exponents, rational_power, spow, spow_nb


def test_paper_exponents_n4():
    q = homogeneous_exponents(4)
    np.testing.assert_allclose(q, [1, 15 / 17, 13 / 17, 11 / 17, 9 / 17], rtol=0, atol=1e-15)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6, 8])
def test_paper_exponents_formula(n):
    q = homogeneous_exponents(n)
    k = np.arange(2, n + 2)
    np.testing.assert_allclose(q[1:], (4 * n + 3 - 2 * k) / (4 * n + 1), atol=1e-15)
    assert q[0] == 1.0 and np.all(np.diff(q) < 0) and q[-1] > 0


def test_tau_zero_is_linear():
    np.testing.assert_array_equal(homogeneous_exponents(4, 0.0), np.ones(5))


@pytest.mark.parametrize("tau", [-0.25, -0.3, 0.1, float("nan")])
def test_tau_out_of_range(tau):
    with pytest.raises(ValueError, match="tau"):
        homogeneous_exponents(4, tau)


def test_odd_over_odd_keeps_sign():
    x = np.array([-8.0, -1.0, 0.0, 1.0, 8.0])
    np.testing.assert_allclose(rational_power(x, (1, 3)), [-2, -1, 0, 1, 2])
    np.testing.assert_allclose(spow(x, 1 / 3), [-2, -1, 0, 1, 2])
    assert rational_power(-2.0, Fraction(15, 17)) < 0


def test_even_over_odd_is_abs():
    x = np.array([-8.0, 8.0])
    np.testing.assert_allclose(rational_power(x, (2, 3)), [4, 4])
    np.testing.assert_allclose(apow(x, 2 / 3), [4, 4])
    assert np.all(np.isfinite(rational_power(np.array([-3.0]), Fraction(30, 17))))


def test_even_denominator_rejected():
    with pytest.raises(ValueError, match="denominator"):
        rational_power(-1.0, (1, 2))


@pytest.mark.parametrize("p", [0.3, 0.77, 1.0, 1.4])
def test_compiled_spow_matches_spow_on_both_signs_and_zero(p):
    """The compiled power is exp(p log|x|): within (1 + |p log|x||) units in the last place
    of numpy's power (the rounding of p log|x|, its documented price), odd, 0 at 0."""
    xs = np.array([-2.5, -1e-9, 0.0, 1e-9, 0.7, 3.0, -1e-300, 1e12])
    got = np.array([spow_nb(float(x), p) for x in xs])
    want = spow(xs, p)
    nz = xs != 0.0
    bound = 2.0 * np.finfo(float).eps * (1.0 + np.abs(p * np.log(np.abs(xs[nz]))))
    assert np.all(np.abs(got[nz] - want[nz]) <= bound * np.abs(want[nz]))
    assert got[2] == 0.0 and got[0] < 0.0 < got[-1]
    assert np.all(np.signbit(got[nz]) == np.signbit(xs[nz]))  # odd, also where it underflows
