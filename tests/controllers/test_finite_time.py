import numpy as np
import pytest

import underact as ua
from underact.controllers import FiniteTimeDesign, FiniteTimeLaw, gains_from_poles
from underact.networks import RBFNetwork
from underact.simulation.reference import rk4


def chain_law(n, poles, tau=None, gamma=0.0):
    d = FiniteTimeDesign(name="chain", beta=tuple(gains_from_poles(poles)), gamma=gamma,
                         rbf=RBFNetwork.grid(n, levels=(0.0,)), tau=tau)
    return FiniteTimeLaw(d, np.ones(n - 1), 1.0, 1.0)


def run_chain(law, z0, t_final, dt=1e-3):
    n = law.n

    def f(t, X):
        z, th = X[:n], X[n:]
        dz = np.empty(n)
        dz[:-1] = z[1:]
        dz[-1] = law.control(z, th)
        return np.concatenate([dz, law.theta_hat_rate(z, th)])

    X0 = np.concatenate([z0, np.zeros(law.n_weights)])
    return rk4(f, X0, dt, int(round(t_final / dt)))


@pytest.mark.parametrize("n,poles", [(2, (-2.0, -3.0)), (4, (-2.0, -3.0, -4.0, -6.0)),
                                     (6, (-2.0, -3.0, -4.0, -6.0, -8.0, -12.0))])
def test_finite_time_on_integrator_chains(n, poles):
    """The fractional law drives an integrator chain of length n to the origin, with the
    error falling faster than the slowest linear-analog mode would allow."""
    law = chain_law(n, poles)
    z0 = np.linspace(0.5, -0.5, n)
    X = run_chain(law, z0, 10.0, dt=1e-3)
    norms = np.linalg.norm(X[:, :n], axis=1)
    assert norms[-1] < 1e-8 * norms[0]
    # linear analog with the same gains: exponential decay is slower over the same time
    lin = chain_law(n, poles, tau=0.0)
    XL = run_chain(lin, z0, 10.0, dt=1e-3)
    assert norms[-1] < 0.1 * np.linalg.norm(XL[-1, :n])


def test_tau_zero_is_linear_backstepping():
    """tau = 0 gives u = -beta_n e_n with e linear in z."""
    law = chain_law(4, (-1.0, -2.0, -4.0, -8.0), tau=0.0)
    rng = np.random.default_rng(1)
    z = rng.normal(size=(50, 4))
    b = law.beta
    e = z[:, 0]
    for k in range(1, 4):
        e = z[:, k] + b[k - 1] * e
    np.testing.assert_allclose(law.control(z, np.zeros(law.n_weights)), -b[3] * e, rtol=1e-13)


def test_errors_recursion_matches_spec(qube):
    c = ua.FiniteTimeController(ua.preset_design("tuned"), qube)
    law = c.law
    rng = np.random.default_rng(3)
    z = rng.normal(size=(20, 4))
    w = z * law.scale
    q = law.q
    # e_k = spow(z_k, 1/q_k) - spow(z_kd, 1/q_k), z_{k+1,d} = -beta_k spow(e_k, q_{k+1})
    e = [w[:, 0]]
    for k in range(1, 4):
        zkd = -law.beta[k - 1] * np.sign(e[-1]) * np.abs(e[-1]) ** q[k]
        e.append(np.sign(w[:, k]) * np.abs(w[:, k]) ** (1 / q[k])
                 - np.sign(zkd) * np.abs(zkd) ** (1 / q[k]))
    np.testing.assert_allclose(law.errors(z), np.stack(e, axis=1), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(law.scale, [1, 1, qube.g / qube.L, qube.g / qube.L], rtol=1e-7)


def test_adaptive_law_nonnegative_and_literal(qube):
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, size=(100, 4)) * [1, 5, 1, 5]
    c = ua.FiniteTimeController(ua.preset_design("tuned"), qube)
    th = c.initial_state()
    assert th.shape == (82,) and np.all(th == 0)
    assert np.all(c.state_derivative(0, x, th) >= 0)
    lit = ua.FiniteTimeController(ua.preset_design("tuned").with_(adaptive_law="literal"), qube)
    rates = lit.state_derivative(0, x, th)
    assert np.any(rates < 0) and np.any(rates > 0)
    leak = ua.FiniteTimeController(ua.preset_design("tuned").with_(leak=2.0), qube)
    big = np.full(82, 1e3)
    zero_state = np.zeros(4)
    np.testing.assert_allclose(leak.state_derivative(0, zero_state, big), -1e-4 * 2.0 * big)


def test_control_at_origin_is_zero(qube):
    c = ua.FiniteTimeController(ua.preset_design("tuned"), qube)
    assert c.control(0, np.zeros(4), np.ones(82)) == 0.0


def test_design_validation():
    with pytest.raises(ValueError, match="gamma"):
        FiniteTimeDesign(name="x", beta=(1, 2, 3, 4), gamma=-1.0)
    with pytest.raises(ValueError, match="adaptive_law"):
        FiniteTimeDesign(name="x", beta=(1, 2, 3, 4), gamma=1.0, adaptive_law="sq")
    with pytest.raises(ValueError, match="tau"):
        FiniteTimeDesign(name="x", beta=(1, 2, 3, 4), gamma=1.0, tau=-0.3)
    with pytest.raises(ValueError, match="rbf"):
        FiniteTimeDesign(name="x", beta=(1, 2), gamma=1.0)
    with pytest.raises(ValueError, match="beta"):
        FiniteTimeDesign(name="x", beta=(1, 0, 3, 4), gamma=1.0)
    with pytest.raises(ValueError, match="controller: unknown preset"):
        ua.preset_design("fancy")


def test_design_round_trips_through_dict():
    d = ua.preset_design("tuned", "rotpen").with_(leak=0.1, adaptive_law="literal")
    assert FiniteTimeDesign.from_dict(d.to_dict()) == d
