"""The RBF's weighted sum and the rates of its weights in one pass (rbf_weighted_nb, what the
finite-time law calls): against the features of eq. (13) evaluated directly in numpy, on a
grid (factored Gaussians) and on general centres, with and without the leak; and the floor
of the Gaussians' exponent far from every centre."""

import math

import numba
import numpy as np
import pytest

from underact.networks.rbf import (
    GAUSS_FLOOR,
    RBFNetwork,
    grid_scratch_size,
    grid_step,
    rbf_features_nb,
    rbf_weighted_nb,
)
from underact.simulation.lanes import lane_ops, lane_support
from underact.simulation.vectorize import LaneModule

UNEVEN = (-1.5, 0.0, 0.4, 2.0)  # one exponential per level
EVEN = (-1.2, -0.4, 0.4, 1.2)  # equally spaced: two exponentials per coordinate


def rbf_case(grid: bool, levels=UNEVEN):
    """A network of the given levels, sigma != 1 and unequal input scales (a grid, or the
    same centres as a general list), its packed parameters and its number of levels."""
    net = RBFNetwork.grid(4, levels=levels, sigma=0.6, input_scale=(0.5, 4.0, 1.5, 8.0))
    if not grid:
        net = RBFNetwork(centers=net.centers, sigma=net.sigma, input_scale=net.input_scale)
    centers = np.zeros(0) if grid else net.centers_array().ravel()
    p = np.concatenate([1.0 / np.asarray(net.input_scale), net.packed_levels(), centers])
    return net, p, len(levels) if grid else 0


CASES = [pytest.param(True, UNEVEN, id="grid-uneven"), pytest.param(True, EVEN, id="grid-even"),
         pytest.param(False, UNEVEN, id="centres")]


@pytest.mark.parametrize(("grid", "levels"), CASES)
@pytest.mark.parametrize("c_w", [0.0, -0.3], ids=["no-leak", "leak"])
def test_weighted_sum_and_rates_match_eq12_and_eq55(grid, levels, c_w):
    """Theta^T varpi_bar(z) and c_f varpi_bar + c_w Theta, the features from numpy's
    eq. (13): to round-off (a Gaussian far out, exp(-45), is relative-sensitive to the last
    bit of its exponent, hence 1e-12 as for the features themselves)."""
    net, p, nlev = rbf_case(grid, levels)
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
    for grid, levels in ((True, UNEVEN), (True, EVEN), (False, UNEVEN)):
        net, p, nlev = rbf_case(grid, levels)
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


def test_equal_levels_factor_and_fall_back_per_coordinate():
    """Equally spaced levels: the packed step is theirs (uneven ones pack 0), and each
    coordinate's Gaussians, two exponentials and a product per level, match numpy's
    exp(-(z/s - l)^2/sigma^2) level by level; also where the first or the last level is
    so far that its exponent is below GAUSS_FLOOR (that coordinate takes the floored
    exponential of each level, the others still factor)."""
    assert grid_step(UNEVEN) == 0.0 and grid_step((0.1, 0.2, 0.3)) == pytest.approx(0.1)
    assert grid_step((2.0,)) == 0.0 and grid_step((1.0, 1.0)) == 0.0
    net, p, nlev = rbf_case(True, EVEN)
    assert p[4 + nlev] == pytest.approx(0.8) and p[5 + nlev] == pytest.approx(
        math.exp(-2 * 0.8**2 / 0.36))
    scale = np.asarray(net.input_scale)
    lv = np.asarray(EVEN)
    s = np.empty(net.n_weights + grid_scratch_size(4, nlev))
    rng = np.random.default_rng(3)
    # the last two rows: coordinate 0 at 16 scaled units (its first level's exponent
    # is -(16 + 1.2)^2 / 0.36 < -708: floored), coordinate 3 at -17
    for zs in [*rng.normal(scale=1.5, size=(15, 4)), np.array([16.0, 0.2, -0.3, 0.9]),
               np.array([0.1, -0.5, 0.7, -17.0])]:
        rbf_features_nb(zs * scale, p, 0, 4, nlev, 4 + nlev, net.n_nodes, 1 / 0.36, s,
                        net.n_weights)
        g = s[net.n_weights:net.n_weights + 4 * nlev].reshape(4, nlev)
        want = np.exp(np.maximum(-(zs[:, None] - lv) ** 2 / 0.36, GAUSS_FLOOR))
        np.testing.assert_allclose(g, want, rtol=1e-12, atol=0)


@pytest.mark.engine_path
@pytest.mark.parametrize("width", [pytest.param(w, id=f"lanes{w}")
                                   for w in lane_support().widths] or
                         [pytest.param(0, marks=pytest.mark.skip(
                             reason=f"no lane path here: {lane_support().reason}"))])
@pytest.mark.parametrize("levels", [UNEVEN, EVEN], ids=["uneven", "even"])
def test_lane_features_equal_the_scalar_hook_lane_by_lane(width, levels):
    """The lane version of the features (what the lane kernel runs) against the scalar hook
    run lane by lane, with blocks where some lanes' coordinates are far enough out to take
    the floored exponentials and the others factor (a branch split by lane), within the
    vector math's few ulp."""
    mod = LaneModule(width)
    name, _ = mod.function(rbf_features_nb, ("a", "a", "ui", "ui", "ui", "ui", "ui", "v", "a",
                                             "ui"))
    fn, mbc = mod.globals[name], lane_ops(width)["mbc"]

    @numba.njit
    def run(z, p, nlev, m_nodes, inv, s, o_g, nu):
        return fn(z, p, 0, 4, nlev, 4 + nlev, m_nodes, inv, s, o_g, mbc(True), nu)

    net, p, nlev = rbf_case(True, levels)
    rng = np.random.default_rng(8)
    o_g = net.n_weights
    scale = np.asarray(net.input_scale)
    for block in range(12):
        zs = rng.normal(scale=1.5, size=(width, 4))
        if block % 2:  # one lane's coordinates far out (its rows floored), the others near
            zs[block % width] = [16.0, -17.0, 0.3, 25.0]
        z = np.ascontiguousarray((zs * scale).T)
        s = np.zeros((o_g + grid_scratch_size(4, nlev), width))
        nu = np.zeros(1)
        assert run(z, np.ascontiguousarray(np.repeat(p[:, None], width, 1)), nlev,
                   net.n_nodes, 1 / net.sigma**2, s, o_g, nu) == net.n_nodes
        assert nu[0] == 0.0
        for lane in range(width):
            want = np.empty(o_g + grid_scratch_size(4, nlev))
            rbf_features_nb(z[:, lane].copy(), p, 0, 4, nlev, 4 + nlev, net.n_nodes,
                            1 / net.sigma**2, want, o_g)
            np.testing.assert_allclose(s[:o_g, lane], want[:o_g], rtol=1e-13, atol=0)
