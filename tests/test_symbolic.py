"""A user's system from SymPy: the rotary pendulum, the cart-pole and the inertia wheel
entered only as Lagrangians against the hand-written plants, the tabulated z1 against
quadrature, the conditions' errors, and the derivation cache."""

import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import quad

import underact as ua
from underact.controllers.finite_time import FiniteTimeController
from underact.controllers.presets import preset_design
from underact.errors import ConfigError
from underact.normal_forms.shape_variable import chain_coefficients, input_gain
from underact.registry import Scenario, plant_entry, plant_for
from underact.symbolic import TabulatedIntegral, system_from_lagrangian, system_from_matrices


def rotary_system():
    th, ph, thd, phd = sp.symbols("theta phi theta_dot phi_dot")
    m, l, J, L, I, g = sp.symbols("m l J L I g", positive=True)
    K = m * l**2  # the paper's reduced model, eq. (61)
    T = ((I + m * L**2 + K * sp.sin(ph) ** 2) * thd**2 / 2 + m * l * L * sp.cos(ph) * thd * phd
         + (J + m * l**2) * phd**2 / 2)
    V = m * g * l * sp.cos(ph)
    nom = ua.plant_params("qube-servo-2")
    return system_from_lagrangian(
        T, V, [th, ph], [thd, phd], actuated=th, name="rotary-from-lagrangian",
        params={m: nom.m, l: nom.l, J: nom.J, L: nom.L, I: nom.I, g: nom.g},
        uncertain=(m, l, J, L, I), lqr_x_max=(0.25, 5.0, 0.05, 2.0), u_rated=nom.u_rated), nom


def cart_system():
    x, th, xd, thd = sp.symbols("x theta x_dot theta_dot")
    M_c, m, l, J, g = sp.symbols("M_c m l J g", positive=True)
    T = (M_c + m) * xd**2 / 2 + m * l * sp.cos(th) * xd * thd + (J + m * l**2) * thd**2 / 2
    V = m * g * l * sp.cos(th)
    nom = ua.plant_params("cart-pole")
    return system_from_lagrangian(
        T, V, [x, th], [xd, thd], actuated=x, name="cart-from-lagrangian",
        params={M_c: nom.M_c, m: nom.m, l: nom.l, J: nom.J, g: nom.g}, uncertain=(M_c, m, l, J),
        state_units=("m", "m/s", "rad", "rad/s"), input_unit="N"), nom


def wheel_system():
    qw, qp, qwd, qpd = sp.symbols("q_w q_p q_w_dot q_p_dot")
    J, Jw, m, l, g = sp.symbols("J J_w m l g", positive=True)
    T = (J - Jw) * qpd**2 / 2 + Jw * (qpd + qwd) ** 2 / 2  # the wheel turns at q_p' + q_w'
    V = m * g * l * sp.cos(qp)
    nom = ua.plant_params("inertia-wheel")
    return system_from_lagrangian(
        T, V, [qw, qp], [qwd, qpd], actuated=qw, name="wheel-from-lagrangian",
        params={J: nom.J, Jw: nom.J_w, m: nom.m, l: nom.l, g: nom.g}), nom


BUILDERS = {"rotary": rotary_system, "cart": cart_system, "wheel": wheel_system}


def states(rng, n=200):
    return rng.uniform(-1, 1, size=(n, 4)) * np.array([3.0, 10.0, 1.4, 10.0])


@pytest.mark.parametrize("which", list(BUILDERS))
def test_lagrangian_plants_equal_the_hand_written_ones(which, rng):
    system, nom = BUILDERS[which]()
    ours, theirs = system.plant(), plant_for(nom)
    x = states(rng)
    u, fd = rng.normal(size=200) * 0.05, rng.normal(size=200) * 0.01
    a, b = ours.dynamics(0.0, x, u, fd), theirs.dynamics(0.0, x, u, fd)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    np.testing.assert_allclose(ours.mass_matrix(x), theirs.mass_matrix(x), rtol=1e-13)
    np.testing.assert_allclose(ours.energy(x), theirs.energy(x), rtol=1e-12, atol=1e-15)
    M = ours.mass_matrix(x)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    # the compiled plant: trajectories to round-off
    x0 = np.array([0.3, -0.5, 1.0, 2.0])
    ra = ua.simulate([system.params()], None, x0, t_final=2.0).run(0)
    rb = ua.simulate([nom], None, x0, t_final=2.0).run(0)
    np.testing.assert_allclose(ra.x, rb.x, rtol=0, atol=1e-9 * (1 + np.abs(rb.x).max()))


@pytest.mark.parametrize("which", list(BUILDERS))
def test_their_normal_forms_equal_the_hand_written_ones(which, rng):
    system, nom = BUILDERS[which]()
    ours, theirs = system.plant(), plant_for(nom)
    nf, nfb = ours.normal_form(), theirs.normal_form()
    assert nf.domain_limit == pytest.approx(math.pi / 2, abs=1e-9)
    # the rotary pendulum and the cart-pole have m_uu/m_au = a / cos: the library's own map
    assert system.a_over_cos == (which != "wheel")
    assert type(nf) is type(nfb) or which == "wheel"
    x = states(rng)
    np.testing.assert_allclose(nf.to_normal(x), nfb.to_normal(x), rtol=1e-10, atol=1e-11)
    np.testing.assert_allclose(nf.from_normal(nf.to_normal(x)), x, rtol=1e-9, atol=1e-9)
    z = np.empty(4)
    nf.hooks["to_normal"](np.ascontiguousarray(x[5]), nf.packed(), z)
    np.testing.assert_allclose(z, nf.to_normal(x[5]), rtol=1e-13, atol=1e-14)
    # eq. (8): u enters z4' only, on the nominal plant
    d1 = nf.normal_derivative(x, ours.dynamics(0.0, x, 1.0))
    d0 = nf.normal_derivative(x, ours.dynamics(0.0, x, 0.0))
    np.testing.assert_allclose((d1 - d0)[:, :3], 0.0, atol=1e-8 * np.abs(d1 - d0).max())
    np.testing.assert_allclose(chain_coefficients(ours, nf), chain_coefficients(theirs, nfb),
                               rtol=1e-6)
    np.testing.assert_allclose(input_gain(ours, nf, x), input_gain(theirs, nfb, x), rtol=1e-9)


@pytest.mark.parametrize("preset", ["tuned", "tuned-nominal"])
def test_a_closed_loop_on_the_lagrangian_rotary_pendulum_is_the_built_in_one(preset):
    """The default design (which adapts a) and tuned-nominal from paper-1 on the scenario's
    perturbed plant: the same settling time and the same trajectory to round-off."""
    system, nom = rotary_system()
    assert system.closed_integral and system.a_over_cos
    design = preset_design(preset, plant_entry("qube-servo-2"))
    f = dict(m=1.25, l=0.8, J=1.3, L=1.2, I=0.75)
    x0 = np.array([-math.pi / 4, 0.0, math.pi / 3, 0.0])
    ours = ua.simulate([system.params().perturbed(**f)],
                       FiniteTimeController(design, system.params(), warn=False), x0)
    theirs = ua.simulate([nom.perturbed(**f)], FiniteTimeController(design, nom, warn=False), x0)
    assert ours.row(0)["settled"]
    assert ours.row(0)["settling_time_s"] == theirs.row(0)["settling_time_s"]
    np.testing.assert_allclose(ours.run(0).x, theirs.run(0).x, atol=1e-10)


def test_the_tabulated_integral_against_quadrature():
    """A pole whose inertia grows with sin^2: m_uu/m_au mixes the parameters with the angle,
    so z1 is tabulated; against adaptive quadrature it is within 1e-9 on |theta| <= 1.4."""
    x, th, xd, thd = sp.symbols("x theta x_dot theta_dot")
    M_c, m, l, J, k, g = sp.symbols("M_c m l J k g", positive=True)
    M = sp.Matrix([[M_c + m, m * l * sp.cos(th)],
                   [m * l * sp.cos(th), J + m * l**2 + k * sp.sin(th) ** 2]])
    v = sp.Matrix([xd, thd])
    T = (v.T * M * v)[0] / 2
    system = system_from_lagrangian(T, m * g * l * sp.cos(th), [x, th], [xd, thd], actuated=x,
                                    params={M_c: 1.07, m: 0.23, l: 0.33, J: 7.9e-3, k: 0.01,
                                            g: 9.81}, name="stiffening-pole")
    assert not system.closed_integral
    nf = system.plant().normal_form()
    vals = system.params().as_array()
    ratio = system.module.nf_ratio
    for q in np.linspace(-1.4, 1.4, 29):
        ref = quad(lambda s: float(ratio(s, *vals)), 0.0, q, epsabs=1e-14, epsrel=1e-13)[0]
        assert abs(nf.to_normal(np.array([0.0, 0.0, q, 0.0]))[0] - ref) < 1e-9
    # the same table by the compiled hook
    z = np.empty(4)
    xq = np.array([0.1, 0.0, 0.9, 0.0])
    nf.hooks["to_normal"](xq, nf.packed(), z)
    assert z[0] == pytest.approx(nf.to_normal(xq)[0], rel=1e-14)
    # Hermite interpolation is exact on a cubic
    t = TabulatedIntegral.build(lambda s: 3 * s**2, 1.0, n=11)
    assert t(np.array([0.37]))[0] == pytest.approx(0.37**3, rel=1e-12)


def test_from_matrices_equals_from_the_lagrangian(rng):
    system, nom = cart_system()
    x, th, xd, thd = sp.symbols("x theta x_dot theta_dot")
    M_c, m, l, J, g = sp.symbols("M_c m l J g", positive=True)
    M = [[M_c + m, m * l * sp.cos(th)], [m * l * sp.cos(th), J + m * l**2]]
    h = [-m * l * sp.sin(th) * thd**2, -m * g * l * sp.sin(th)]
    other = system_from_matrices(M, h, m * g * l * sp.cos(th), [x, th], [xd, thd], actuated=x,
                                 params={M_c: nom.M_c, m: nom.m, l: nom.l, J: nom.J, g: nom.g},
                                 name="cart-from-matrices")
    xs = states(rng)
    np.testing.assert_allclose(other.plant().dynamics(0.0, xs, 0.3),
                               system.plant().dynamics(0.0, xs, 0.3), rtol=1e-12, atol=1e-12)
    # the same as Python callables of the coordinates
    third = system_from_matrices(
        lambda x_, t_: [[M_c + m, m * l * sp.cos(t_)], [m * l * sp.cos(t_), J + m * l**2]],
        lambda x_, t_, xd_, td_: [-m * l * sp.sin(t_) * td_**2, -m * g * l * sp.sin(t_)],
        lambda x_, t_: m * g * l * sp.cos(t_), [x, th], [xd, thd], actuated=x,
        params={M_c: nom.M_c, m: nom.m, l: nom.l, J: nom.J, g: nom.g}, name="cart-callables")
    np.testing.assert_allclose(third.plant().dynamics(0.0, xs, 0.3),
                               system.plant().dynamics(0.0, xs, 0.3), rtol=1e-12, atol=1e-12)
    with pytest.raises(ConfigError, match="SymPy-compatible"):
        system_from_matrices(lambda a_, b_: np.cos(b_), h, 0, [x, th], [xd, thd], actuated=x,
                             params={})
    # python-control interop works on a user's plant like on the built-in ones
    A = other.plant().to_nlsys().linearize(np.zeros(4), [0, 0]).A
    np.testing.assert_allclose(A, plant_for(nom).linearize()[0], rtol=1e-6, atol=1e-8)


def test_conditions_that_fail_are_named():
    a, b, ad, bd = sp.symbols("a b a_dot b_dot")
    c = sp.Symbol("c", positive=True)
    with pytest.raises(ConfigError, match="depends on the actuated coordinate"):
        system_from_lagrangian((1 + sp.cos(a) ** 2) * ad**2 / 2 + ad * bd + bd**2, -c * sp.cos(b),
                               [a, b], [ad, bd], actuated=a, params={c: 1.0})
    with pytest.raises(ConfigError, match="m_au"):  # no coupling at upright
        system_from_lagrangian(ad**2 + sp.sin(b) * ad * bd + bd**2, c * sp.cos(b), [a, b],
                               [ad, bd], actuated=a, params={c: 1.0}).plant().normal_form()
    with pytest.raises(ConfigError, match="quadratic"):
        system_from_lagrangian(ad**4 + bd**2, c * sp.cos(b), [a, b], [ad, bd], actuated=a,
                               params={c: 1.0})
    with pytest.raises(ConfigError, match="no value for the symbol"):
        system_from_lagrangian(ad**2 + sp.cos(b) * ad * bd + bd**2, c * sp.cos(b), [a, b],
                               [ad, bd], actuated=a, params={})
    with pytest.raises(ConfigError, match="actuated"):
        system_from_lagrangian(ad**2 + bd**2, c * sp.cos(b), [a, b], [ad, bd], actuated=c,
                               params={c: 1.0})
    system, _ = cart_system()
    with pytest.raises(ConfigError, match="M_c"):
        system.params(M_c=float("nan"))


def test_the_second_derivation_is_read_from_the_cache(tmp_path, monkeypatch):
    """The SymPy work is done once: a second derivation of the same system (as a second
    process would make it) loads the generated module named by the inputs' digest."""
    import underact.symbolic as sym

    monkeypatch.setenv("UNDERACT_CACHE_DIR", str(tmp_path))
    calls = []
    real = sym._derive
    monkeypatch.setattr(sym, "_derive", lambda *a, **k: calls.append(1) or real(*a, **k))
    cart_system()
    cart_system()
    assert calls == [1]
    assert len(list((tmp_path / "kernels").glob("sysmeta_*.json"))) == 1


def test_a_registered_system_runs_like_a_built_in_plant():
    """Registered by name: its scenarios, the presets and LQR, and a Monte Carlo batch."""
    system, nom = cart_system()
    entry = system.register(
        "my-cart-pole", scenarios=[Scenario("near-upright", "0.2 rad", (0.0, 0.0, 0.2, 0.0))],
        tuned_poles=[-1.3 * 2.75**k for k in (3, 2, 1, 0)], tuned_gamma=1e-3,
        rbf_input_scale=(1.0, 5.0, 1.0, 10.0))
    from underact.controllers.files import make_controller

    for name in ("tuned", "backstepping", "lqr"):
        ctrl = make_controller(name, "my-cart-pole") if name != "lqr" else \
            ua.LQRController(entry.params(), u_ref=17.2)
        res = ua.run_scenario("near-upright", plant="my-cart-pole", controller=ctrl)
        assert res.metrics.settled, name
    # a Monte Carlo batch: the same outcomes as the built-in cart-pole's tuned-nominal (the
    # same gains, a fixed: a user's normal form has no estimator of a) on the same draws
    x0 = np.array([0.0, 0.0, 0.2, 0.0])
    ours = ua.simulate(ua.random_plants(entry.params(), 20, spread=0.2, seed=3),
                       make_controller("tuned", "my-cart-pole"), x0, t_final=10.0,
                       save_every=100)
    theirs = ua.simulate(ua.random_plants(nom, 20, spread=0.2, seed=3),
                         make_controller("tuned-nominal", "cart-pole"), x0, t_final=10.0,
                         save_every=100)
    a, b = ours.to_pandas(), theirs.to_pandas()
    assert list(a.settled) == list(b.settled) and a.settled.sum() >= 15
    for i in range(20):  # the trajectories agree until the law reaches its chattering floor,
        # where the non-Lipschitz law amplifies round-off (the two kernels' differ)
        early = ours.run(i).t <= 2.0
        np.testing.assert_allclose(ours.run(i).x[early], theirs.run(i).x[early], atol=1e-8)
    # the time of the last exit from the 1e-3 band: runs with a fixed a hover near the band,
    # so two compiled kernels' round-off can move it by a few ms
    np.testing.assert_allclose(a.settling_time_s, b.settling_time_s, atol=0.05)


def test_the_usage_page_example_runs_as_written():
    import runpy
    from pathlib import Path

    root = Path(__file__).parents[1]
    example = (root / "examples" / "bring_your_own_system.py").read_text()
    body = example.split('"""', 2)[2].strip()
    assert f"```python\n{body}\n```" in (root / "docs" / "usage.md").read_text()  # no drift
    out = runpy.run_path(str(root / "examples" / "bring_your_own_system.py"),
                         run_name="__main__")
    assert out["system"].case == "shape-variable" and out["system"].closed_integral


def test_the_command_line_loads_a_users_plant(capsys, tmp_path):
    """``underact --load FILE``: the plugin's plant is a --plant choice of every command."""
    from pathlib import Path

    from underact.cli import main

    plugin = str(Path(__file__).parents[1] / "examples" / "my_system_plugin.py")
    assert main(["--load", plugin, "list"]) == 0
    assert "my-cart-pole" in capsys.readouterr().out
    assert main(["--load", plugin, "run", "near-upright", "--plant", "my-cart-pole",
                 "--no-progress", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "near-upright" in out and "yes" in out
    assert main(["--load", str(tmp_path / "missing.py"), "list"]) == 2
    assert "--load" in capsys.readouterr().err
