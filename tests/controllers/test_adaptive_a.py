"""Adapting a: the least-squares estimator of the normal form's constant (docs/robustness.md).

Checked against the plants' own physics: the unactuated row's coefficients from the
parameter formulas, and a_hat against each simulated plant's true a.
"""

import numpy as np
import pytest

import underact as ua
from tests.chain_parts import ChainParams, IntegratorChain
from tests.conftest import run1
from underact.analysis.finite_time import decade_times
from underact.controllers.finite_time import FiniteTimeController, unactuated_row
from underact.controllers.presets import preset_design
from underact.errors import ConfigError
from underact.registry import plant_for


@pytest.mark.parametrize("model", ["reduced", "rigid"])
def test_unactuated_row_rotary(model):
    """c theta'' + a phi'' - (g/L) s - (K/(m l L)) s c theta'^2 + (Dp/(m l L)) phi' = 0."""
    p = ua.plant_params("qube-servo-2", model=model, damping=True)
    plant = plant_for(p)
    a, g, k, d = unactuated_row(plant, plant.normal_form())
    mlL = p.m * p.l * p.L
    K = p.m * p.l**2 if model == "reduced" else p.J + p.m * p.l**2
    assert a == pytest.approx((p.J + p.m * p.l**2) / mlL, rel=1e-9)
    assert g == pytest.approx(p.g / p.L, rel=1e-9)
    assert k == pytest.approx(K / mlL, rel=1e-9)
    assert d == pytest.approx(p.Dp / mlL, rel=1e-9)


def test_unactuated_row_cart_pole():
    """c x'' + a theta'' - g s + (B_p/(m l)) theta' = 0: no centrifugal term."""
    p = ua.plant_params("cart-pole", damping=True)
    plant = plant_for(p)
    a, g, k, d = unactuated_row(plant, plant.normal_form())
    assert a == pytest.approx((p.J + p.m * p.l**2) / (p.m * p.l), rel=1e-9)
    assert g == pytest.approx(p.g, rel=1e-9)
    assert abs(k) < 1e-9
    assert d == pytest.approx(p.B_p / (p.m * p.l), rel=1e-9)


def test_estimator_fields_and_refusals(qube_entry, qube):
    d = preset_design("tuned-nominal", qube_entry)
    for bad in ({"a_estimator": -1.0}, {"a_estimator_prior": 0.0},
                {"a_bounds": (2.0, 1.0)}, {"a_bounds": (0.5,)}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            d.with_(**bad)
    c = FiniteTimeController(d.with_(a_estimator=50.0, a_factor=1.25), qube, warn=False)
    assert c.n_states == d.rbf.n_weights + 26
    # the initial state holds the prior: a_hat(0) = a_factor a_nom
    assert c.a_hat(c.initial_state()) == pytest.approx(1.25 * qube.a, rel=1e-12)
    plain = FiniteTimeController(d, qube, warn=False)
    with pytest.raises(ConfigError, match="does not adapt"):
        plain.a_hat(plain.initial_state())
    chain = ChainParams(n=4)
    with pytest.raises(ConfigError, match="a_estimator"):
        FiniteTimeController(d.with_(a_estimator=50.0), IntegratorChain(chain), warn=False)


@pytest.mark.parametrize("x0, rtol", [([0.0, 0.0, 0.2, 0.0], 2e-3),
                                      ([-np.pi / 4, 0.0, np.pi / 3, 0.0], 1e-4)])
def test_a_hat_converges_to_each_plants_a(qube_entry, qube, x0, rtol):
    """a_hat after 3 s against each of 12 draws' own a at +-20 %, starting 25 % off
    (a_factor 1.25); from the paper's 60 degree start the larger motion excites every term of
    the row (the centrifugal and the s q_u' q_a' terms included), so the bound is tighter."""
    draws = ua.random_plants(qube, 12, spread=0.2, seed=3)
    c = FiniteTimeController(preset_design("tuned-nominal", qube_entry).with_(
        a_estimator=50.0, a_factor=1.25), qube, warn=False)
    t = ua.simulate(draws, c, np.tile(x0, (12, 1)), t_final=3.0)
    true = np.array([p.a / qube.a for p in draws])
    est = np.asarray(t["final_a_hat_ratio"])
    assert np.all(t["settled"])
    np.testing.assert_allclose(est, true, rtol=rtol)
    assert np.max(np.abs(true - 1.25)) > 0.1


def test_adapting_a_restores_the_finite_time_signature(qube_entry, qube):
    """On a plant with a_true = 1.12 a_nom: the design tuned on the nominal plant, given the
    fixed a_factor 1.29 (the leak's sign made safe), loses the ever-faster decay below 1e-4
    (its decades grow); adapting a brings it back (every decade shorter than the last)."""
    true = ua.random_plants(qube, 2, spread=0.2, seed=1)[1]
    assert true.a / qube.a == pytest.approx(1.121, abs=1e-3)
    base = preset_design("tuned-nominal", qube_entry)
    levels = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7)

    def decades(design):
        r = run1(true, FiniteTimeController(design, qube, warn=False), [0, 0, 0.2, 0],
                 t_final=6.0, save_every=1)
        n = np.linalg.norm(r.x[:, [0, 2]], axis=1)
        env = np.maximum.accumulate(n[::-1])[::-1]
        return np.diff(decade_times(r.t, env, levels))

    fixed = decades(base.with_(a_factor=1.29))
    adapt = decades(base.with_(a_estimator=50.0))
    assert np.all(np.diff(adapt) < 0), adapt
    assert adapt[-1] < 0.5 * adapt[0]
    assert fixed[-1] > 2.0 * fixed[0], fixed


def test_law_uses_z_of_a_hat(qube_entry, qube):
    """With a_hat held at 1.1 a_nom in the controller state and the normal form built on
    1.25 a_nom, the compiled law equals the numpy reference law (same gains) evaluated on
    z of eq. (7) computed with a = a_hat, at states up to 70 degrees."""
    from underact.simulation.reference import ReferenceFiniteTime

    base = preset_design("tuned-nominal", qube_entry).with_(a_factor=1.25)
    adapt = FiniteTimeController(base.with_(a_estimator=50.0), qube, warn=False)
    fixed = FiniteTimeController(base, qube, warn=False)
    w = adapt.state_with_a_hat(1.1 * qube.a)
    o = base.rbf.n_weights
    assert adapt.a_hat(w) == pytest.approx(1.1 * qube.a, rel=1e-12)
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(-1, 1, 20), rng.uniform(-3, 3, 20),
                         rng.uniform(-1.2, 1.2, 20), rng.uniform(-3, 3, 20)])
    u = adapt.control(0.0, X, w)
    nf = fixed.normal_form.with_a_factor(1.1 / 1.25)
    assert nf.a == pytest.approx(1.1 * qube.a)
    ref_u, _ = ReferenceFiniteTime.of(fixed).law(nf.to_normal(X), np.zeros((20, o)))
    np.testing.assert_allclose(u, ref_u, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(u - fixed.control(0.0, X))) > 1e-3 * np.max(np.abs(u))


def test_a_start_that_moves_is_not_biased(qube_entry, qube):
    """From phi'(0) != 0 the filters start off their signals; that start is an unknown of the
    fit, so a_hat still ends at the plant's own a (0.771 a_nom here; without the start's
    term it ended at 0.68 and the loop in a 1e-3 rad limit cycle), and the run settles."""
    true = qube_entry.scenario("near-upright").true_params(qube)
    c = FiniteTimeController(preset_design("tuned", qube_entry), qube, warn=False)
    x0 = np.array([[0.0, 0.0, 0.3, -2.4], [0.0, 0.0, 0.5, -4.0], [0.0, 1.0, -0.5, 4.0]])
    t = ua.simulate([true] * 3, c, x0, t_final=6.0)
    np.testing.assert_allclose(np.asarray(t["final_a_hat_ratio"]), true.a / qube.a,
                               rtol=5e-3)
    assert np.all(t["settled"])


def test_forgetting_lets_a_pulse_fade(qube_entry, qube):
    """A push on the pendulum (the robustness suite's pulse) biases the unlimited-memory fit
    of a (1.77 a_nom here); with forgetting at 3 1/s the estimate returns to its start once
    at rest (on the nominal plant, its own a: 1.000)."""
    from underact.disturbances.pulses import GaussianPulses

    d = preset_design("tuned", qube_entry)
    push = GaussianPulses(((2.0 * qube.disturbance_scale, 1.0, 0.08),))
    x0 = np.array([0.0, 0.0, 0.2, 0.0])
    ratios = []
    for f in (0.0, 3.0):
        c = FiniteTimeController(d.with_(a_forgetting=f), qube, warn=False)
        t = ua.simulate([qube], c, x0, disturbance=[push], t_final=12.0)
        ratios.append(float(np.asarray(t["final_a_hat_ratio"])[0]))
    assert abs(ratios[0] - 1.0) > 0.2  # the push is kept
    assert abs(ratios[1] - 1.0) < 1e-3
    # a start away from a_nom (a_factor 1.2): forgetting returns the estimate to that start,
    # b -> b(0) = prior (a_factor - 1), not to a_nom
    c = FiniteTimeController(d.with_(a_forgetting=3.0, a_factor=1.2), qube, warn=False)
    t = ua.simulate([qube], c, x0, disturbance=[push], t_final=12.0)
    assert abs(float(np.asarray(t["final_a_hat_ratio"])[0]) - 1.2) < 1e-3
