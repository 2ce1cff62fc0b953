"""Every compiled part against an independent numpy oracle, over all of its options.

The oracle (underact.simulation.reference) is written apart from the compiled hooks:
vectorised numpy, the paper's form of eq. (14) (e_k from the virtual controls), the direct
RBF of eq. (13). A sign or constant changed in any compiled branch makes one of these fail.
"""

import itertools

import numpy as np
import pytest

import underact as ua
from tests.conftest import run1
from underact.controllers import FiniteTimeController, Saturated
from underact.controllers.files import make_controller
from underact.controllers.finite_time import STATUS_THETA_OVERFLOW
from underact.disturbances.sine import SineDisturbance
from underact.elements.saturation import Saturation
from underact.elements.zero_order_hold import ZeroOrderHold
from underact.networks import RBFNetwork
from underact.observers.standard import Residual, Settling
from underact.scenarios import get_scenario
from underact.simulation.reference import ReferenceFiniteTime, closed_loop_reference, reference_law

PAPER_X0 = get_scenario("paper-1").x0
NEAR_X0 = get_scenario("near-upright").x0


def states(rng, n=60):
    return rng.uniform(-1, 1, size=(n, 4)) * np.array([1.0, 8.0, 1.2, 8.0])


def reachable_estimator_state(w, m, rng) -> None:
    """Estimator states (after the m RBF weights) that integration can reach, in place:
    exp(-lam t) in [0, 1], R = prior I + a Gram matrix, b small."""
    for i in range(len(w)):
        g = rng.normal(size=(4, 4))
        w[i, m + 5] = rng.uniform(0.0, 1.0)  # exp(-lam t)
        w[i, m + 6:m + 22] = (np.eye(4) + g @ g.T).ravel()
        w[i, m + 22:] = rng.normal(size=4) * 0.3


FT_OPTIONS = list(itertools.product(("abs-2s", "literal"), (0.0, 0.7), (True, False),
                                    ("grid", "general"), (None, 0.0)))


@pytest.mark.parametrize("law,leak,scaling,centres,tau", FT_OPTIONS)
def test_finite_time_law_matches_oracle(qube, qube_entry, law, leak, scaling, centres, tau):
    """u (eq. 51) and Theta_hat' (eq. 55) of the compiled law at random states and weights,
    for both readings of (55), leakage on and off, chain scaling on and off, grid and
    general centres, the paper's tau and tau = 0."""
    base = ua.preset_design("tuned", qube_entry)
    rbf = base.rbf if centres == "grid" else RBFNetwork(
        centers=base.rbf.centers, sigma=0.8, input_scale=(1.0, 5.0, 0.5, 10.0))
    # half the cases adapt a (the default's estimator), half do not
    d = base.with_(adaptive_law=law, leak=leak, chain_scaling=scaling, rbf=rbf, tau=tau,
                   gamma=3e-3, a_estimator=50.0 if (leak == 0.0) == scaling else 0.0)
    ctrl = FiniteTimeController(d, qube, warn=False)
    rng = np.random.default_rng(hash((law, leak, scaling, centres, tau)) % 2**32)
    x = states(rng)
    w = rng.normal(size=(len(x), ctrl.n_states)) * 5.0
    if ctrl.adapts_a:
        reachable_estimator_state(w, d.rbf.n_weights, rng)
    u, dw = ctrl.evaluate(0.0, x, w)
    u_ref, dw_ref = ReferenceFiniteTime.of(ctrl).law(ctrl.normal_form.to_normal(x), w)
    np.testing.assert_allclose(u, u_ref, rtol=1e-11, atol=1e-300)
    np.testing.assert_allclose(dw, dw_ref, rtol=1e-11, atol=1e-14 * np.max(np.abs(dw_ref)))


def test_finite_time_check_hook(tuned):
    check = type(tuned).hooks["check"]
    p = tuned.packed()
    w = np.zeros(tuned.n_states)
    w[3] = 0.99e12
    assert check(w, p) == 0
    w[5] = 0.2e12  # norm just above theta_hat_max = 1e12
    assert check(w, p) == STATUS_THETA_OVERFLOW
    assert tuned.check_reasons()[STATUS_THETA_OVERFLOW] == "Theta_hat overflow"


@pytest.mark.parametrize("name", ["lqr", "sliding-mode"])
def test_baseline_laws_match_oracle(qube, name, rng):
    ctrl = make_controller(name, "qube-servo-2", qube)
    x = states(rng)
    u, _ = ctrl.evaluate(0.0, x)
    u_ref, _ = reference_law(ctrl)(0.0, x, np.zeros((len(x), 0)))
    np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", ["tuned", "paper", "lqr", "backstepping", "sliding-mode"])
def test_closed_loop_matches_oracle_with_disturbance(qube, qube_true, name):
    """Every controller through the kernel against the numpy closed loop, F_d on, 50 ms from
    the paper's start (the paper design until its divergence)."""
    ctrl = make_controller(name, "qube-servo-2", qube)
    dist = SineDisturbance(0.2 * qube.mgl, 2.0)
    res = run1(qube_true, ctrl, PAPER_X0, disturbance=dist, t_final=0.05, save_every=1)
    if name == "paper":  # diverges within the first step: its first torque is the oracle's
        u0, _ = reference_law(ctrl)(0.0, np.asarray(PAPER_X0), ctrl.initial_state())
        assert res.metrics.diverged and res.metrics.divergence_time_s == pytest.approx(1e-4)
        assert res.metrics.peak_abs_u == pytest.approx(abs(u0), rel=1e-12)
        return
    t, X, u = closed_loop_reference(qube_true, ctrl, PAPER_X0, t_final=0.05, dt=1e-4,
                                    disturbance=dist)
    scale = np.maximum(np.max(np.abs(X), axis=0), 1.0)
    assert np.max(np.abs(np.column_stack([res.x, res.theta_hat]) - X) / scale) < 1e-9
    assert np.max(np.abs(res.u - u)) <= 1e-9 * max(1.0, np.max(np.abs(u)))


@pytest.mark.parametrize("elements,horizon", [((Saturation(0.05),), 0.25),
                                              ((ZeroOrderHold(1e-3),), 0.2),
                                              ((ZeroOrderHold(2e-3), Saturation(0.03)), 0.1)])
def test_elements_match_oracle(qube, qube_true, tuned, elements, horizon):
    """Saturation and the zero-order hold (alone and chained) against the numpy loop. The
    horizons end where the sampled, clipped loop starts to amplify round-off (by 1e9 within
    the next 50 ms with the hold; a clip that flips sign on a 1e-14 difference with both)."""
    res = run1(qube_true, tuned, NEAR_X0, elements=elements, t_final=horizon, save_every=1)
    t, X, u = closed_loop_reference(qube_true, tuned, NEAR_X0, t_final=horizon, dt=1e-4,
                                    elements=elements)
    assert np.max(np.abs(res.x - X[:, :4]) / np.max(np.abs(X[:, :4]), axis=0)) < 1e-9
    assert np.max(np.abs(res.u - u)) <= 1e-9 * np.max(np.abs(u))
    if any(isinstance(e, ZeroOrderHold) for e in elements):
        steps = elements[0].steps_per_sample(1e-4)
        held = res.u[: 40 * steps].reshape(40, steps)
        assert np.all(held == held[:, :1])  # piecewise constant over each sample period
        assert np.any(np.diff(held[:, 0]) != 0)


def test_zero_order_hold_period_must_be_whole_steps(qube, tuned):
    with pytest.raises(ua.ConfigError, match="zero-order-hold period: must be a whole number"):
        ua.simulate(qube, tuned, NEAR_X0, elements=(ZeroOrderHold(1.5e-4),), t_final=0.01)
    with pytest.raises(ua.ConfigError, match="period: must be finite and > 0"):
        ZeroOrderHold(-1.0)


def test_observers_match_independent_sums(qube, qube_true, tuned):
    """Each streaming metric against its definition evaluated on the full trajectory."""
    u_max = 0.08
    window = 0.7
    r = run1(qube_true, Saturated(tuned, u_max), NEAR_X0, t_final=3.0, save_every=1,
             residual_window=window, settle_tol=2e-3, settle_hold=0.5)
    m, t, x, u = r.metrics, r.t, r.x, r.u
    dt = 1e-4
    assert m.peak_abs_u == np.max(np.abs(u))
    assert m.control_energy == pytest.approx(np.trapezoid(u**2, t), rel=1e-12)
    assert m.ise_theta == pytest.approx(dt * np.sum(x[1:, 0] ** 2), rel=1e-12)
    assert m.ise_phi == pytest.approx(dt * np.sum(x[1:, 2] ** 2), rel=1e-12)
    late = t >= t[-1] - window - 1e-12
    assert m.residual_theta == np.max(np.abs(x[late & (t > 0), 0]))
    assert m.residual_phi == np.max(np.abs(x[late & (t > 0), 2]))
    exceed = np.flatnonzero(np.max(np.abs(x[:, [0, 2]]), axis=1) >= 2e-3)
    assert m.settled and m.settling_time_s == pytest.approx(t[exceed[-1]] + dt, abs=1e-12)
    u_cmd = tuned.control(0.0, x, r.theta_hat)
    flags = np.abs(u_cmd) > u_max
    assert m.saturated_fraction == pytest.approx(dt * np.sum(flags[:-1]) / t[-1], rel=1e-9)
    assert 0 < m.saturated_fraction < 0.5


def test_settling_observer_not_settled_when_hold_too_short(qube_true, tuned):
    r = run1(qube_true, tuned, NEAR_X0, t_final=1.2, observers=(Settling(1e-3, 1.0),
                                                                 Residual(0.5)))
    assert not r.metrics.settled and r.metrics.settling_time_s is None
    assert set(r.metrics) >= {"settled", "residual_theta", "residual_phi"}
    assert "control_energy" not in r.metrics  # only the observers asked for


def test_saturation_hook_clips_both_sides_and_flags_them():
    """The element's compiled apply against its definition, on both sides of the limit."""
    apply = Saturation.hooks["apply"]
    p = Saturation(1.5).packed(dt=1e-4)
    x = c = d = np.zeros(0)
    for u, out, flag in ((-4.0, -1.5, 1.0), (-1.5, -1.5, 0.0), (-0.3, -0.3, 0.0),
                         (0.0, 0.0, 0.0), (1.2, 1.2, 0.0), (1.5, 1.5, 0.0), (7.0, 1.5, 1.0)):
        assert apply(0.0, u, x, c, d, p, c) == (out, flag), u


def test_estimator_forgetting_matches_oracle(qube, qube_entry):
    """The estimator's forgetting (R' = phi phi^T - f (R - prior I), b' = phi r - f (b -
    b(0))) in the compiled law against the numpy oracle, a_factor 1.3 so that b(0) != 0."""
    d = ua.preset_design("tuned", qube_entry).with_(a_factor=1.3, a_forgetting=0.7)
    ctrl = FiniteTimeController(d, qube, warn=False)
    rng = np.random.default_rng(11)
    x = states(rng)
    w = rng.normal(size=(len(x), ctrl.n_states)) * 5.0
    m = d.rbf.n_weights
    reachable_estimator_state(w, m, rng)
    u, dw = ctrl.evaluate(0.0, x, w)
    u_ref, dw_ref = ReferenceFiniteTime.of(ctrl).law(ctrl.normal_form.to_normal(x), w)
    np.testing.assert_allclose(u, u_ref, rtol=1e-11, atol=1e-300)
    np.testing.assert_allclose(dw, dw_ref, rtol=1e-11, atol=1e-14 * np.max(np.abs(dw_ref)))
    # and the term is there: without forgetting the estimator's derivatives differ
    _, dw0 = FiniteTimeController(d.with_(a_forgetting=0.0), qube, warn=False).evaluate(0.0, x, w)
    assert np.max(np.abs(dw0[:, m + 6:] - dw[:, m + 6:])) > 1e-3
