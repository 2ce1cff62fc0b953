"""The inertia-wheel pendulum: its physics by invariants and against SciPy, its flat-output
normal form against hand-derived identities, and its controllers on its scenarios."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import underact as ua
from underact.controllers.files import make_controller
from underact.errors import NormalFormError
from underact.normal_forms.shape_variable import chain_coefficients, input_gain
from underact.plants.inertia_wheel import INERTIA_WHEEL_PERTURBATION, InertiaWheelParams, InertiaWheelPendulum
from underact.registry import plant_entry


@pytest.fixture(scope="module")
def nominal():
    return plant_entry("inertia-wheel").params()


def random_states(rng, n=200, qp_max=3.0):
    return rng.uniform(-1, 1, size=(n, 4)) * np.array([50.0, 300.0, qp_max, 10.0])


def test_parameter_set_and_refusals(nominal):
    assert (nominal.J, nominal.J_w, nominal.m, nominal.l) == (4.572e-3, 2.495e-5, 0.3014, 0.12)
    assert nominal.mgl == pytest.approx(0.3014 * 9.81 * 0.12)
    # the parts of the source (pendulum + rotor) give the same first mass moment m l
    assert 0.2164 * 0.1173 + 0.0850 * 0.1270 == pytest.approx(nominal.m * nominal.l, rel=1e-3)
    with pytest.raises(ValueError, match="J: must exceed J_w"):
        InertiaWheelParams(J=1e-5, J_w=2e-5, m=0.3, l=0.1)
    with pytest.raises(ValueError, match="m"):
        InertiaWheelParams(J=1e-3, J_w=2e-5, m=-0.3, l=0.1)
    with pytest.raises(ValueError, match="l"):
        InertiaWheelParams(J=1e-3, J_w=2e-5, m=0.3, l=float("nan"))
    with pytest.raises(ValueError, match="damping"):
        plant_entry("inertia-wheel").params(damping=True)


@pytest.mark.parametrize("perturbed", [False, True])
def test_mass_matrix_symmetric_positive_definite(nominal, perturbed, rng):
    p = nominal.perturbed(**INERTIA_WHEEL_PERTURBATION) if perturbed else nominal
    M = InertiaWheelPendulum(p).mass_matrix(random_states(rng))
    np.testing.assert_array_equal(M, np.swapaxes(M, -1, -2))
    assert np.all(np.linalg.eigvalsh(M) > 0)
    np.testing.assert_allclose(np.linalg.det(M), p.J_w * (p.J - p.J_w), rtol=1e-12)


def test_dynamics_solve_the_manipulator_form(nominal, rng):
    """M q'' + h = B u + E F_d at random states, inputs and disturbances."""
    p = InertiaWheelParams(J=nominal.J, J_w=nominal.J_w, m=nominal.m, l=nominal.l, b_w=2e-5,
                           b_p=3e-4)
    plant = InertiaWheelPendulum(p)
    x = random_states(rng)
    u, fd = rng.normal(size=200) * 0.1, rng.normal(size=200) * 0.05
    qdd = plant.dynamics(0.0, x, u, fd)[..., [1, 3]]
    lhs = np.einsum("...ij,...j->...i", plant.mass_matrix(x), qdd) + plant.bias(x)
    rhs = np.stack([u, fd], axis=-1)
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)


def test_unforced_energy_is_conserved_and_damping_dissipates(nominal):
    x0 = np.array([0.0, 40.0, 2.5, -1.0])
    t = ua.simulate([nominal], None, x0, t_final=5.0, dt=1e-4, save_every=100)
    plant = InertiaWheelPendulum(nominal)
    E = plant.energy(t.run(0).x)
    assert np.ptp(E) < 1e-9 * abs(E[0])
    assert np.abs(t.run(0).x[:, 2]).max() > math.pi / 2  # it swung past the horizontal
    damped = InertiaWheelParams(J=nominal.J, J_w=nominal.J_w, m=nominal.m, l=nominal.l,
                                b_w=1e-5, b_p=1e-4)
    t = ua.simulate([damped], None, x0, t_final=5.0, dt=1e-4, save_every=100)
    E = InertiaWheelPendulum(damped).energy(t.run(0).x)
    assert np.all(np.diff(E) <= 1e-12) and E[-1] < E[0] - 1e-3


def test_power_balance_with_input_and_damping(nominal, rng):
    """dE/dt = q_w' u + q_p' F_d - b_w q_w'^2 - b_p q_p'^2 along the compiled vector field."""
    p = InertiaWheelParams(J=nominal.J, J_w=nominal.J_w, m=nominal.m, l=nominal.l, b_w=2e-5,
                           b_p=3e-4)
    plant = InertiaWheelPendulum(p)
    rhs = InertiaWheelPendulum.hooks["rhs"]
    x = random_states(rng, n=40)
    u, fd = rng.normal(size=40) * 0.1, rng.normal(size=40) * 0.05
    f = np.empty_like(x)
    for i in range(len(x)):
        rhs(0.0, np.ascontiguousarray(x[i]), float(u[i]), float(fd[i]), p.as_array(), f[i])
    np.testing.assert_allclose(f, plant.dynamics(0.0, x, u, fd), rtol=1e-13, atol=1e-12)
    h = 1e-7
    dE = (plant.energy(x + h * f) - plant.energy(x - h * f)) / (2 * h)
    expected = x[:, 1] * u + x[:, 3] * fd - p.b_w * x[:, 1] ** 2 - p.b_p * x[:, 3] ** 2
    np.testing.assert_allclose(dE, expected, rtol=1e-6, atol=1e-6)


def test_compiled_plant_matches_solve_ivp(nominal):
    x0 = np.array([0.3, -20.0, 1.0, 2.0])
    res = ua.simulate([nominal], None, x0, t_final=2.0, dt=1e-4, save_every=50).run(0)
    model = InertiaWheelPendulum(nominal)
    ref = solve_ivp(lambda t, x: model.dynamics(t, x, 0.0), (0, 2.0), x0, method="DOP853",
                    rtol=1e-11, atol=1e-12, t_eval=res.t)
    assert ref.success
    np.testing.assert_allclose(res.x, ref.y.T, atol=1e-7)


def test_linearization_against_hand_derived(nominal):
    """At upright: q_p'' = (m g l q_p - u)/(J - J_w), q_w'' = u/J_w - q_p''."""
    p = nominal
    A, B = InertiaWheelPendulum(p).linearize()
    d = p.J - p.J_w
    A_hand = np.zeros((4, 4))
    A_hand[0, 1] = A_hand[2, 3] = 1.0
    A_hand[3, 2] = p.mgl / d
    A_hand[1, 2] = -p.mgl / d
    B_hand = np.array([[0.0], [1 / p.J_w + 1 / d], [0.0], [-1 / d]])
    np.testing.assert_allclose(A, A_hand, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(B, B_hand, rtol=1e-7)


def test_normal_form_is_an_exact_chain_on_the_nominal_plant(nominal, rng):
    """z1' = z2, z2' = z3, z3' = z4 with no u in them, and z4' = phi_n u + f4 with
    phi_n = -m g l cos(q_p)/(J (J - J_w))."""
    plant = InertiaWheelPendulum(nominal)
    nf = plant.normal_form()
    x = random_states(rng, qp_max=1.5)
    for u in (0.0, 0.37, -2.0):
        dz = nf.normal_derivative(x, plant.dynamics(0.0, x, u))
        z = nf.to_normal(x)
        np.testing.assert_allclose(dz[:, :3], z[:, 1:], rtol=1e-12, atol=1e-9)
    g = input_gain(plant, nf, x)
    p = nominal
    np.testing.assert_allclose(g, -p.mgl * np.cos(x[:, 2]) / (p.J * (p.J - p.J_w)), rtol=1e-9)
    np.testing.assert_allclose(chain_coefficients(plant, nf), [1.0, 1.0, 1.0], rtol=1e-6)
    # the inverse, and the compiled map against numpy
    np.testing.assert_allclose(nf.from_normal(z), x, rtol=1e-10, atol=1e-9)
    to_normal = nf.hooks["to_normal"]
    zc = np.empty(4)
    to_normal(np.ascontiguousarray(x[3]), nf.packed(), zc)
    np.testing.assert_allclose(zc, z[3], rtol=1e-14)


def test_normal_form_on_the_true_plant(nominal, rng):
    """On the perturbed plant u enters z1' and z3' nowhere (they are kinematic), z2' with
    the mismatch of r = J_w/J, -1/d + r_nom (1/J_w + 1/d) (d = J - J_w, true values; zero
    when r_nom is the true r), and z4' with the sign of phi_n."""
    tp = nominal.perturbed(**INERTIA_WHEEL_PERTURBATION)
    true = InertiaWheelPendulum(tp)
    nf = InertiaWheelPendulum(nominal).normal_form()
    x = random_states(rng, qp_max=1.5)
    g = (nf.normal_derivative(x, true.dynamics(0.0, x, 1.0))
         - nf.normal_derivative(x, true.dynamics(0.0, x, 0.0)))
    np.testing.assert_allclose(g[:, [0, 2]], 0.0, atol=1e-9)
    d = tp.J - tp.J_w
    np.testing.assert_allclose(g[:, 1], -1 / d + nominal.r * (1 / tp.J_w + 1 / d), rtol=1e-9)
    assert abs(g[0, 1]) > 1.0  # the mismatch is there (r changes by 0.8/1.2)
    assert np.all(g[:, 3] < 0)
    same = InertiaWheelPendulum(tp).normal_form()  # built on the true plant: no mismatch
    g0 = (same.normal_derivative(x, true.dynamics(0.0, x, 1.0))
          - same.normal_derivative(x, true.dynamics(0.0, x, 0.0)))
    np.testing.assert_allclose(g0[:, :3], 0.0, atol=1e-8)


def test_normal_form_domain(nominal):
    nf = InertiaWheelPendulum(nominal).normal_form()
    with pytest.raises(NormalFormError, match="q_p"):
        nf.to_normal(np.array([0.0, 0.0, 1.6, 0.0]))
    assert not nf.hooks["in_domain"](np.array([0.0, 0.0, -1.6, 0.0]), nf.packed())
    assert nf.hooks["in_domain"](np.array([0.0, 0.0, 1.5, 0.0]), nf.packed())


@pytest.mark.parametrize("name", ["tuned", "lqr", "backstepping"])
@pytest.mark.parametrize("scenario", ["near-upright", "large-angle"])
def test_controllers_settle_the_scenarios(nominal, name, scenario):
    """On the scenario's perturbed plant: the tuned design, LQR and backstepping settle
    (every position within 1e-3, the wheel's angle included)."""
    s = plant_entry("inertia-wheel").scenario(scenario)
    ctrl = make_controller(name, "inertia-wheel", nominal)
    r = ua.simulate([s.true_params(nominal)], ctrl, np.array(s.x0), t_final=s.t_final).row(0)
    assert r["settled"] and not r["diverged"], r


def test_the_printed_design_diverges(nominal):
    s = plant_entry("inertia-wheel").scenario("near-upright")
    ctrl = make_controller("paper", "inertia-wheel", nominal)
    r = ua.simulate([s.true_params(nominal)], ctrl, np.array(s.x0), t_final=1.0).row(0)
    assert r["diverged"]
