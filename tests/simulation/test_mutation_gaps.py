"""Gaps found by mutation testing of the compiled parts: each test below fails on a mutant the
rest of the suite let through, and asserts a definition or a physical law (never a number
taken from our own output)."""

import math

import numba
import numpy as np
import pytest

import underact as ua
from tests.conftest import run1
from underact.controllers import LQRController, Saturated
from underact.controllers.files import make_controller
from underact.elements.saturation import Saturation
from underact.networks import RBFNetwork
from underact.networks.rbf import grid_scratch_size, rbf_features_nb
from underact.parts import FASTMATH, Hooks
from underact.plants import RotaryPendulum
from underact.scenarios import get_scenario
from underact.simulation.reference import reference_law

from ..networks.test_rbf_weighted import rbf_case

NEAR_X0 = get_scenario("near-upright").x0


@pytest.mark.parametrize("model", ["reduced", "rigid"])
def test_compiled_rotary_rhs_power_balance_with_unequal_damping(model, rng):
    """dE/dt along the compiled vector field = theta' u + phi' F_d - Dr theta'^2 - Dp phi'^2,
    with Dr != Dp (so the arm's and the pendulum's damping cannot be exchanged)."""
    p = ua.plant_params("qube-servo-2", damping=True, model=model).perturbed(Dr=3.0)
    assert p.Dr != p.Dp
    plant = RotaryPendulum(p)
    rhs = RotaryPendulum.hooks["rhs"]
    x = rng.uniform(-1, 1, size=(40, 4)) * np.array([3.0, 20.0, 3.0, 20.0])
    u = rng.normal(size=40) * 0.1
    fd = rng.normal(size=40) * 0.01
    f = np.empty_like(x)
    for i in range(len(x)):
        rhs(0.0, np.ascontiguousarray(x[i]), float(u[i]), float(fd[i]), p.as_array(), f[i])
    h = 1e-6
    dE = (plant.energy(x + h * f) - plant.energy(x - h * f)) / (2 * h)
    expected = x[:, 1] * u + x[:, 3] * fd - p.Dr * x[:, 1] ** 2 - p.Dp * x[:, 3] ** 2
    np.testing.assert_allclose(dE, expected, rtol=1e-6, atol=1e-8)


def test_sliding_mode_inside_the_boundary_layer(qube):
    """Inside the boundary layer |s| < Phi the switching term is eta s / Phi (no clip): the
    compiled law against the numpy oracle at states placed on both sides of the surface,
    inside and outside the layer."""
    ctrl = make_controller("sliding-mode", "qube-servo-2", qube)
    nf, c, phi = ctrl.normal_form, ctrl.c, ctrl.design.phi
    rng = np.random.default_rng(21)
    w = rng.uniform(-1, 1, size=(40, 4)) * np.array([0.05, 0.5, 2.0, 0.0])
    s_target = np.concatenate([rng.uniform(-0.9, 0.9, 30), rng.uniform(1.5, 3.0, 10)
                               * rng.choice([-1.0, 1.0], 10)]) * phi
    w[:, 3] = s_target - w[:, :3] @ c
    x = nf.from_normal(w / ctrl.scale)
    np.testing.assert_allclose(ctrl.surface(x), s_target, rtol=1e-9, atol=1e-12)
    u, _ = ctrl.evaluate(0.0, x)
    u_ref, _ = reference_law(ctrl)(0.0, x, np.zeros((len(x), 0)))
    np.testing.assert_allclose(u, u_ref, rtol=1e-10, atol=1e-15 * np.max(np.abs(u_ref)))


@pytest.mark.parametrize("grid", [True, False])
def test_compiled_rbf_features_match_eq13(grid):
    """varpi_bar(z) of eq. (13), exp(-|z/s - c_i|^2 / sigma^2) and the bias 1, for sigma != 1,
    uneven levels and input scales: the compiled features (grid and general centres) against
    the direct numpy evaluation."""
    net, p, _ = rbf_case(grid)
    levels = np.asarray(net.levels if grid else (), float)
    rng = np.random.default_rng(5)
    z = rng.normal(size=(25, 4)) * np.array(net.input_scale)
    s = np.empty(net.n_weights + grid_scratch_size(4, len(levels)))
    for zi in z:
        n = rbf_features_nb(zi, p, 0, 4, len(levels), 4 + len(levels), net.n_nodes,
                            1.0 / net.sigma**2, s, net.n_weights)
        assert n == net.n_nodes
        np.testing.assert_allclose(s[:net.n_weights], net.features(zi), rtol=1e-12,
                                   atol=1e-300)


def test_saturation_clips_and_flags_both_signs():
    """clip(u, -u_max, u_max) with flag 1 exactly when |u| > u_max, on either side (at
    |u| = u_max nothing is clipped)."""
    apply = Saturation.hooks["apply"]
    p = Saturation(0.5).packed(dt=1e-4)
    x, c, d, dc = np.zeros(4), np.zeros(0), np.zeros(0), np.zeros(0)
    for u, want in ((0.7, (0.5, 1.0)), (-0.7, (-0.5, 1.0)), (0.3, (0.3, 0.0)),
                    (-0.3, (-0.3, 0.0)), (0.5, (0.5, 0.0)), (-0.5, (-0.5, 0.0))):
        assert apply(0.0, u, x, c, d, p, dc) == want


def test_saturated_fraction_counts_both_signs(qube, qube_true):
    """The plant and the LQR law are odd (f(-x, -u) = -f(x, u)), so the run from -x0 is the
    mirror of the run from x0 and clips on the other side for the same time. Each fraction is
    the time |u_cmd| > u_max (left Riemann sum) over the run."""
    lqr = make_controller("lqr", "qube-servo-2", qube)
    u_max = 0.02
    x0 = np.array([[0.0, 0.0, 0.1, 0.0], [0.0, 0.0, -0.1, 0.0]])
    table = ua.simulate(qube_true, Saturated(lqr, u_max), x0, t_final=1.0, save_every=1)
    a, b = table.run(0), table.run(1)
    np.testing.assert_allclose(b.x, -a.x, rtol=1e-12, atol=1e-15)
    u_b = lqr.control(0.0, b.x)
    assert np.any(u_b < -u_max)
    for r in (a, b):
        flags = np.abs(lqr.control(0.0, r.x)) > u_max
        assert r.metrics.saturated_fraction == pytest.approx(
            1e-4 * np.sum(flags[:-1]) / r.t[-1], rel=1e-9)
    assert b.metrics.saturated_fraction == pytest.approx(a.metrics.saturated_fraction, rel=1e-9)
    assert a.metrics.saturated_fraction > 0


def _linear_chain_controller():
    from tests.chain_parts import ChainParams
    from underact.controllers import FiniteTimeDesign, gains_from_poles

    d = FiniteTimeDesign(name="chain", beta=tuple(gains_from_poles((-2.0, -3.0))), gamma=0.0,
                         rbf=RBFNetwork.grid(2, levels=(0.0,)), tau=0.0)
    return ua.FiniteTimeController(d, ChainParams(2))


def test_settling_and_residual_boundaries_are_inclusive():
    """On z'' = u with poles (-2, -3) from z(0) = (tol, -tol), z1 = tol (2 e^-2t - e^-3t) falls
    monotonically from exactly tol. |z1| = tol is not settled (settling needs |q| < tol), so
    settling starts at the next sample, t = dt; the residual is the max over the closed last
    window [T - window, T], attained at its first sample (dt = 2^-10 makes the times exact)."""
    ctrl = _linear_chain_controller()
    tol, dt, window = 2.0**-10, 2.0**-10, 1.0
    r = run1(ctrl.nominal_plant, ctrl, [tol, -tol], t_final=4.0, dt=dt, save_every=1,
             settle_tol=tol, settle_hold=0.5, residual_window=window)
    z1 = r.x[:, 0]
    assert z1[0] == tol and np.all(np.diff(z1) < 0) and np.all(z1 > 0)
    m = r.metrics
    assert m.settled and m.settling_time_s == dt
    late = r.t >= r.t[-1] - window
    assert r.t[late][0] == r.t[-1] - window
    assert m.residual_z1 == np.max(np.abs(z1[late])) == z1[late][0]


def test_saturated_fraction_of_a_run_stopped_early(qube, qube_true, tuned):
    """The fraction is over [0, t_reached]: a run stopped once settled measures the time its
    input was clipped over the time it ran, not over the requested horizon."""
    u_max = 0.08
    r = run1(qube_true, Saturated(tuned, u_max), [0.0, 0.0, 0.2, 0.0], t_final=6.0,
             save_every=1, stop_on_settle=True, settle_tol=2e-3, settle_hold=0.5)
    m = r.metrics
    assert m.settled and r.t[-1] < 5.0
    flags = np.abs(tuned.control(0.0, r.x, r.theta_hat)) > u_max
    assert m.saturated_fraction == pytest.approx(1e-4 * np.sum(flags[:-1]) / r.t[-1], rel=1e-9)


def test_settling_judged_on_the_time_a_stopped_run_reached(qube, qube_true, tuned):
    """A run stopped by one observer (settled for 0.5 s) has not shown a 1 s hold: a second
    Settling observer with hold = 1 s must judge it on [0, t_reached], not on the horizon."""
    from underact.observers.standard import Settling

    r = run1(qube_true, tuned, [0.0, 0.0, 0.2, 0.0], t_final=8.0,
             observers=(Settling(2e-3, 0.5, stop_early=True), Settling(2e-3, 1.0)))
    assert r.t[-1] < 7.0  # stopped early
    assert not r.metrics.settled and r.metrics.settling_time_s is None


# --- the loop's divergence handling --------------------------------------------------------------
@numba.njit(cache=True, fastmath=FASTMATH)
def _law_inf_at(t, x, z, w, p, dw, scratch):
    """u = -K x, except a non-finite u at exactly t = p[n] (a step boundary; never a stage)."""
    n = x.shape[0]
    if t == p[n]:
        return math.inf
    u = 0.0
    for i in range(n):
        u -= p[i] * x[i]
    return u


class _LQRInfAt(LQRController):
    """LQR whose output is non-finite at one instant T (at the step boundary t = T only)."""

    hooks = Hooks("controller", {"law": _law_inf_at, "check": LQRController.hooks["check"]})

    def __init__(self, nominal, T):
        super().__init__(nominal)
        self.T = T

    def packed(self):
        return np.concatenate([self.K, [self.T]])


@pytest.mark.parametrize("k_bad", [0, 8])
def test_nonfinite_input_stops_the_run_at_that_instant(qube, qube_true, k_bad):
    """A non-finite input with a finite state ends the run at that instant as "non-finite
    state"; no inf reaches the trajectory or the metrics, and the last sample is the last good
    one (dt = 2^-10 makes t = k dt exact)."""
    dt = 2.0**-10
    T = k_bad * dt
    ctrl = _LQRInfAt(qube, T)
    r = run1(qube_true, ctrl, [0.0, 0.0, 0.1, 0.0], t_final=0.05, dt=dt, save_every=1)
    m = r.metrics
    assert m.diverged and m.divergence_reason == "non-finite state"
    assert m.divergence_time_s == T
    assert np.all(np.isfinite(r.u)) and np.all(np.isfinite(r.x)) and np.isfinite(m.peak_abs_u)
    if k_bad:
        assert r.t[-1] == T - dt
        np.testing.assert_allclose(r.u, -(r.x @ ctrl.K), rtol=1e-12, atol=1e-15)


def test_nonfinite_state_stops_the_run_and_keeps_the_last_finite_state(qube):
    """theta' = 1e200 makes the centrifugal term K s c theta'^2 overflow within the first step:
    the run stops at t = dt as "non-finite state" and its last sample is the finite x(0)."""
    x0 = [0.0, 1e200, 0.1, 0.0]
    r = run1(qube, None, x0, t_final=0.01, save_every=1)
    m = r.metrics
    assert m.diverged and m.divergence_reason == "non-finite state"
    assert m.divergence_time_s == pytest.approx(1e-4, abs=1e-15)
    assert np.all(np.isfinite(r.x))
    np.testing.assert_array_equal(r.t, [0.0])
    np.testing.assert_array_equal(r.x[-1], x0)


def test_domain_exit_keeps_the_last_good_sample(qube, qube_entry, qube_true):
    """A run that leaves the normal form's domain keeps, as its last sample, the last state
    inside it: the state a run stopped at that time reaches, with the law's input there."""
    d = ua.preset_design("paper", qube_entry).with_(gamma=0.0)
    ctrl = ua.FiniteTimeController(d, qube, warn=False)
    r = run1(qube_true, ctrl, NEAR_X0, t_final=2.0)  # samples: t = 0 and the last good one
    m = r.metrics
    assert m.diverged and m.divergence_reason.startswith("|phi| reached pi/2")
    assert len(r.t) == 2 and r.t[-1] == pytest.approx(m.divergence_time_s - 1e-4, abs=1e-12)
    assert abs(r.x[-1, 2]) < np.pi / 2
    again = run1(qube_true, ctrl, NEAR_X0, t_final=r.t[-1])
    assert not again.metrics.diverged
    np.testing.assert_array_equal(again.x[-1], r.x[-1])
    u_law = ctrl.control(0.0, r.x[-1], r.theta_hat[-1])
    assert r.u[-1] == pytest.approx(float(u_law), rel=1e-12)


def test_last_sample_input_is_the_plants_input(qube_true, tuned):
    """The input kept with the final sample (not a save step) is the plant's, after the clip."""
    u_max = 0.01
    r = run1(qube_true, Saturated(tuned, u_max), NEAR_X0, t_final=0.01)
    assert len(r.t) == 2
    u_cmd = float(tuned.control(0.0, r.x[-1], r.theta_hat[-1]))
    assert abs(u_cmd) > u_max
    assert r.u[-1] == np.clip(u_cmd, -u_max, u_max)
