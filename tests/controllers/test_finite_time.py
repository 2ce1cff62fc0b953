import numpy as np
import pytest

import underact as ua
from tests.chain_parts import ChainParams
from underact.controllers import FiniteTimeDesign, gains_from_poles
from underact.networks import RBFNetwork
from underact.simulation.reference import ReferenceFiniteTime


def chain_controller(n, poles, tau=None, gamma=0.0):
    d = FiniteTimeDesign(name="chain", beta=tuple(gains_from_poles(poles)), gamma=gamma,
                         rbf=RBFNetwork.grid(n, levels=(0.0,)), tau=tau)
    return ua.FiniteTimeController(d, ChainParams(n))


def run_chain(ctrl, z0, t_final, dt=1e-3):
    table = ua.simulate(ctrl.nominal_plant, ctrl, z0, t_final=t_final, dt=dt,
                        save_every=1)
    return table.run(0)


@pytest.mark.parametrize("n,poles", [(2, (-2.0, -3.0)), (4, (-2.0, -3.0, -4.0, -6.0)),
                                     (6, (-2.0, -3.0, -4.0, -6.0, -8.0, -12.0))])
def test_finite_time_on_integrator_chains(n, poles):
    """The compiled law drives an integrator chain of length n to the origin (through the
    generic kernel, with a plant defined outside the package), the error falling faster
    than the linear analog with the same gains."""
    ctrl = chain_controller(n, poles)
    assert ctrl.gains.phi_n_sign == 1.0 and np.allclose(ctrl.gains.scale, 1.0)
    z0 = np.linspace(0.5, -0.5, n)
    r = run_chain(ctrl, z0, 10.0)
    norms = np.linalg.norm(r.x, axis=1)
    assert norms[-1] < 1e-8 * norms[0]
    lin = run_chain(chain_controller(n, poles, tau=0.0), z0, 10.0)
    assert norms[-1] < 0.1 * np.linalg.norm(lin.x[-1])


def test_compiled_chain_law_matches_reference_for_n6():
    ctrl = chain_controller(6, (-2.0, -3.0, -4.0, -6.0, -8.0, -12.0), gamma=0.3)
    ref = ReferenceFiniteTime.of(ctrl)
    rng = np.random.default_rng(8)
    z = rng.normal(size=(30, 6))
    w = rng.normal(size=(30, 2))
    u, dw = ctrl.evaluate(0.0, z, w)
    u_ref, dw_ref = ref.law(z, w)
    np.testing.assert_allclose(u, u_ref, rtol=1e-12)
    np.testing.assert_allclose(dw, dw_ref, rtol=1e-12, atol=1e-300)


def test_tau_zero_is_linear_backstepping():
    """tau = 0 gives u = -beta_n e_n with e linear in z (compiled law)."""
    ctrl = chain_controller(4, (-1.0, -2.0, -4.0, -8.0), tau=0.0)
    rng = np.random.default_rng(1)
    z = rng.normal(size=(50, 4))
    b = ctrl.gains.beta
    e = z[:, 0]
    for k in range(1, 4):
        e = z[:, k] + b[k - 1] * e
    np.testing.assert_allclose(ctrl.control(0, z, np.zeros(ctrl.n_states)), -b[3] * e,
                               rtol=1e-12)


def test_errors_recursion_matches_spec(qube, qube_entry):
    # the design on the nominal normal form (a_factor 1), whose chain scaling is g/L
    law = ReferenceFiniteTime.of(ua.FiniteTimeController(
        ua.preset_design("tuned-nominal", qube_entry), qube))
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


def test_adaptive_law_nonnegative_and_literal(qube, qube_entry):
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, size=(100, 4)) * [1, 5, 1, 5]
    d = ua.preset_design("tuned-nominal", qube_entry)  # eq. (55) alone, a not adapted
    c = ua.FiniteTimeController(d, qube)
    th = c.initial_state()
    assert th.shape == (82,) and np.all(th == 0)
    assert np.all(c.state_derivative(0, x, th) >= 0)
    lit = ua.FiniteTimeController(d.with_(adaptive_law="literal"), qube)
    rates = lit.state_derivative(0, x, th)
    assert np.any(rates < 0) and np.any(rates > 0)
    leak = ua.FiniteTimeController(d.with_(leak=2.0), qube)
    big = np.full(82, 1e3)
    zero_state = np.zeros(4)
    np.testing.assert_allclose(leak.state_derivative(0, zero_state, big), -1e-4 * 2.0 * big)


def test_control_at_origin_is_zero(tuned):
    w = tuned.initial_state()
    w[:82] = 1.0
    assert tuned.control(0, np.zeros(4), w) == 0.0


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
        ua.preset_design("fancy", ua.plant_entry("qube-servo-2"))
    with pytest.raises(ValueError, match="beta: the plant's chain has n = 4"):
        ua.FiniteTimeController(FiniteTimeDesign(name="x", beta=(1, 2), gamma=1.0,
                                                 rbf=RBFNetwork.grid(2)),
                                ua.plant_params("qube-servo-2"))


def test_design_round_trips_through_dict():
    d = ua.preset_design("tuned", ua.plant_entry("rotpen")).with_(leak=0.1,
                                                                  adaptive_law="literal")
    assert FiniteTimeDesign.from_dict(d.to_dict()) == d
