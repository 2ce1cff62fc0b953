import control as ct
import numpy as np
import pytest

import underact as ua
from underact.analysis.finite_time import decade_times, lemma1_bound
from underact.controllers.baselines import BRYSON_X_MAX, LQRController, Saturated
from underact.controllers.registry import CONTROLLER_NAMES, make_controller
from underact.plants import RotaryPendulum
from underact.scenarios import run_scenario
from underact.simulation.reference import closed_loop_reference


def test_lqr_gain_equals_python_control(qube):
    c = LQRController(qube)
    A, B = RotaryPendulum(qube).linearize()
    Q = np.diag(1 / np.square(BRYSON_X_MAX))
    R = np.array([[1 / 0.05**2]])
    K, _, _ = ct.lqr(A, B, Q, R)
    np.testing.assert_allclose(c.K, np.asarray(K).ravel(), rtol=1e-12)
    assert np.all(np.linalg.eigvals(A - B @ c.K[None, :]).real < 0)


def test_tau_zero_controller_is_linear_in_w(qube):
    """backstepping (tau = 0): u = -sign(b4) beta_4 g e_4, with e linear in the scaled z."""
    c = make_controller("backstepping", "qube-servo-2", qube)
    rng = np.random.default_rng(5)
    x = rng.uniform(-0.3, 0.3, size=(40, 4))
    z = ua.to_normal(x, qube) * c.law.scale
    b = c.law.beta
    e = z[:, 0]
    for k in range(1, 4):
        e = z[:, k] + b[k - 1] * e
    u_lin = -c.law.phi_n_sign * b[3] * c.law.g_beta * e
    np.testing.assert_allclose(c.control(0, x, np.zeros(82)), u_lin, rtol=1e-12)


@pytest.mark.parametrize("name", ["lqr", "sliding-mode"])
def test_compiled_baselines_match_numpy(qube, qube_true, name):
    ctrl = make_controller(name, "qube-servo-2", qube)
    x0 = [0.0, 0.0, 0.2, 0.0]
    res = ua.simulate(qube_true, ctrl, x0, t_final=0.2, save_every=1)
    _, X = closed_loop_reference(qube_true, ctrl, x0, t_final=0.2, dt=1e-4)
    np.testing.assert_allclose(res.x, X[:, :4], rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(res.u, ctrl.control(0, X[:, :4]), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_every_controller_runs_through_the_registry(qube, name):
    c = make_controller(name, "qube-servo-2", qube)
    assert c.name == name
    u = c.control(0, np.array([0.01, 0.0, 0.02, 0.0]), c.initial_state())
    assert np.isfinite(u)


@pytest.mark.parametrize("name", ["lqr", "backstepping", "sliding-mode", "tuned"])
def test_baselines_settle_near_upright(name):
    m = run_scenario("near-upright", controller=name).metrics
    assert m.settled and not m.diverged, m


def test_saturation_wrapper(qube):
    res = run_scenario("near-upright", controller="tuned", u_max=0.05)
    m = res.metrics
    assert np.max(np.abs(res.u)) <= 0.05 + 1e-15
    assert m.peak_abs_u <= 0.05 + 1e-15
    assert 0 < m.saturated_fraction < 0.5
    free = run_scenario("near-upright", controller="tuned").metrics
    assert free.saturated_fraction == 0.0 and free.peak_abs_u > 0.05
    s = Saturated(make_controller("lqr", "qube-servo-2", qube), 0.01)
    assert abs(s.control(0, np.array([0.0, 0.0, 0.3, 0.0]))) == pytest.approx(0.01)
    with pytest.raises(ValueError, match="u_max"):
        Saturated(s.inner, -1.0)


@pytest.fixture(scope="module")
def decades():
    """Durations of the decades 1e-2 -> 1e-3 -> ... -> 1e-6 of the envelope of ||(theta, phi)||
    (its running max from the future, so oscillations do not count), from the near-upright
    start on the nominal plant, and the floor (max over the last 2 s)."""
    nom = ua.plant_params("qube-servo-2")
    out = {}
    for name in ("tuned", "backstepping", "lqr"):
        r = ua.simulate(nom, make_controller(name, "qube-servo-2", nom), [0, 0, 0.2, 0],
                        t_final=8.0, save_every=1)
        n = np.linalg.norm(r.x[:, [0, 2]], axis=1)
        env = np.maximum.accumulate(n[::-1])[::-1]
        d = np.diff(decade_times(r.t, env, (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)))
        floor = float(np.max(n[r.t >= r.t[-1] - 2.0]))
        out[name] = (d, floor)
    return out


def test_finite_time_signature(decades):
    """Criterion: exponential decay spends the same time on every decade; the finite-time
    law (homogeneous of degree tau < 0) spends ever less. Asserted: the finite-time decades
    shrink monotonically and the last (1e-5 -> 1e-6) takes under 0.6 of the first
    (1e-2 -> 1e-3); backstepping (tau = 0, same gains) stays within 2 % on every decade.
    LQR's poles are complex, so its envelope advances in uneven steps: its last two decades
    together take within 25 % of its first two.
    All levels lie above the floor the step sets (measured, asserted below 1e-8)."""
    d_ft, floor = decades["tuned"]
    assert floor < 1e-8
    assert np.all(np.diff(d_ft) < 0)
    assert d_ft[-1] < 0.6 * d_ft[0]
    d_bs, _ = decades["backstepping"]
    assert np.max(np.abs(d_bs / d_bs[0] - 1)) < 0.02
    d_lqr, _ = decades["lqr"]
    assert abs((d_lqr[2] + d_lqr[3]) / (d_lqr[0] + d_lqr[1]) - 1) < 0.25


def test_lemma1_bound_reports(qube):
    tuned = make_controller("tuned", "qube-servo-2", qube)
    res = run_scenario("near-upright", controller=tuned)
    b = lemma1_bound(res, tuned)
    assert b.applicable
    assert b.alpha == pytest.approx(2 * (15 / 17) / (1 + 15 / 17))
    if not b.vacuous:
        assert b.bound_s > 0
    else:
        assert "V grows" in b.reason
    lin = make_controller("backstepping", "qube-servo-2", qube)
    assert not lemma1_bound(run_scenario("near-upright", controller=lin), lin).applicable
    lqr = make_controller("lqr", "qube-servo-2", qube)
    assert "not a finite-time" in lemma1_bound(run_scenario("near-upright", controller=lqr),
                                               lqr).reason
