"""The RBF's weighted sum and the rates of its weights in one pass (rbf_weighted_nb, what the
finite-time law calls): against the features of eq. (13) evaluated directly in numpy, on a
grid (factored Gaussians) and on general centres, with and without the leak; and the floor
of the Gaussians' exponent far from every centre."""

import math

import numpy as np
import pytest

from underact.networks.rbf import GAUSS_FLOOR, RBFNetwork, grid_scratch_size, rbf_features_nb, rbf_weighted_nb


def rbf_case(grid: bool):
    """A network of uneven levels, sigma != 1 and unequal input scales (a grid, or the
    same centres as a general list), its packed parameters and its number of levels."""
    net = RBFNetwork.grid(4, levels=(-1.5, 0.0, 0.4, 2.0), sigma=0.6,
                          input_scale=(0.5, 4.0, 1.5, 8.0))
    if not grid:
        net = RBFNetwork(centers=net.centers, sigma=net.sigma, input_scale=net.input_scale)
    levels = np.asarray(net.levels if grid else (), float)
    centers = np.zeros(0) if grid else net.centers_array().ravel()
    p = np.concatenate([1.0 / np.asarray(net.input_scale), levels, centers])
    return net, p, len(levels)


@pytest.mark.parametrize("grid", [True, False], ids=["grid", "centres"])
@pytest.mark.parametrize("c_w", [0.0, -0.3], ids=["no-leak", "leak"])
def test_weighted_sum_and_rates_match_eq12_and_eq55(grid, c_w):
    """Theta^T varpi_bar(z) and c_f varpi_bar + c_w Theta, the features from numpy's
    eq. (13): to round-off (a Gaussian far out, exp(-45), is relative-sensitive to the last
    bit of its exponent, hence 1e-12 as for the features themselves)."""
    net, p, nlev = rbf_case(grid)
    rng = np.random.default_rng(11)
    s = np.empty(grid_scratch_size(4, nlev) + 1)
    for zi in rng.normal(size=(20, 4)) * np.array(net.input_scale):
        w = rng.normal(size=net.n_weights)
        dw = np.full(net.n_weights, np.nan)
        c_f = rng.uniform(0.1, 3.0)
        th = rbf_weighted_nb(zi, p, 0, 4, nlev, 4 + nlev, net.n_nodes, 1.0 / net.sigma**2,
                             s, 0, w, c_f, c_w, dw)
        phi = net.features(zi)
        assert th == pytest.approx(float(w @ phi), rel=1e-13, abs=1e-13 * np.abs(w).sum())
        np.testing.assert_allclose(dw, c_f * phi + c_w * w, rtol=1e-12, atol=1e-300)


def test_far_from_every_centre_the_features_sit_at_the_floor():
    """Far from every centre a Gaussian's exponent is below GAUSS_FLOOR: the feature is
    exp(GAUSS_FLOOR) (about 3.3e-308, a normal double), the sum is the bias weight's, and
    nothing is inf or nan."""
    for grid in (True, False):
        net, p, nlev = rbf_case(grid)
        z = np.array([40.0, -400.0, 60.0, 900.0])
        s = np.empty(net.n_weights + grid_scratch_size(4, nlev))
        m = rbf_features_nb(z, p, 0, 4, nlev, 4 + nlev, net.n_nodes, 1.0 / net.sigma**2, s,
                            net.n_weights)
        feats = s[:m]
        assert np.all(np.isfinite(feats)) and s[m] == 1.0
        assert np.all(feats <= math.exp(GAUSS_FLOOR)) and np.all(feats >= 0.0)
        if not grid:  # each feature one exponential of a clamped exponent
            np.testing.assert_array_equal(feats, math.exp(GAUSS_FLOOR))
        w = np.ones(net.n_weights)
        dw = np.empty(net.n_weights)
        th = rbf_weighted_nb(z, p, 0, 4, nlev, 4 + nlev, net.n_nodes, 1.0 / net.sigma**2,
                             s, 0, w, 1.0, 0.0, dw)
        assert th == 1.0 and dw[-1] == 1.0
