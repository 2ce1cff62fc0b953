import numpy as np
import pytest

import underact as ua
from underact.networks import RBFNetwork
from underact.scenarios import SCENARIOS
from underact.simulation import random_plants, simulate_batch


@pytest.fixture(scope="module")
def setup():
    nom = ua.plant_params("qube-servo-2")
    ctrl = ua.FiniteTimeController(ua.preset_design("tuned"), nom)
    plants = random_plants(nom, 5, seed=7)
    rng = np.random.default_rng(2)
    x0 = np.column_stack([rng.uniform(-0.3, 0.3, 5), np.zeros(5), rng.uniform(-0.3, 0.3, 5),
                          np.zeros(5)])
    x0[0] = SCENARIOS["paper-1"].x0  # one run from the paper's 60 degree start
    amp = np.array([0.0, 0.001, 0.0, 0.003, 0.0])
    return nom, ctrl, plants, x0, amp


def test_batch_equals_loop_of_single_runs_bit_for_bit(setup):
    nom, ctrl, plants, x0, amp = setup
    batch = simulate_batch(plants, ctrl, x0, t_final=1.5, disturbance_amplitude=amp,
                           save_every=50)
    for i in range(len(plants)):
        single = ua.simulate(plants[i], ctrl, x0[i], t_final=1.5,
                             disturbance=ua.Disturbance(amp[i], 2.0), save_every=50)
        n = batch.n_saved[i]
        np.testing.assert_array_equal(batch.x[i, :n], single.x)
        np.testing.assert_array_equal(batch.theta_hat[i, :n], single.theta_hat)
        np.testing.assert_array_equal(batch.u[i, :n], single.u)
        assert batch.run(i) == single.metrics


def test_per_run_designs(setup):
    nom, _, plants, x0, _ = setup
    designs = [ua.preset_design("tuned").with_(beta=tuple(ua.gains_from_poles(p)))
               for p in ([-4.6, -11.4, -51, -125], [-5, -12, -40, -100], [-3, -9, -30, -90],
                         [-4, -16, -40, -160], [-6, -12, -50, -110])]
    ctrls = [ua.FiniteTimeController(d, nom) for d in designs]
    batch = simulate_batch(plants, ctrls, x0, t_final=0.5)
    for i, c in enumerate(ctrls):
        single = ua.simulate(plants[i], c, x0[i], t_final=0.5)
        assert batch.run(i) == single.metrics
    assert len(set(batch.peak_abs_u.tolist())) == 5


def test_no_trajectories_by_default(setup):
    nom, ctrl, plants, x0, _ = setup
    b = simulate_batch(plants, ctrl, x0, t_final=0.2)
    assert b.x is None and b.t is None and len(b) == 5
    assert np.all(np.isfinite(b.peak_abs_u))


def test_early_exit_on_settling(setup):
    nom, ctrl, plants, _, _ = setup
    x0 = np.array([[0.0, 0.0, 0.1, 0.0]] * 2)
    full = simulate_batch(plants[:2], ctrl, x0, t_final=6.0)
    early = simulate_batch(plants[:2], ctrl, x0, t_final=6.0, stop_on_settle=True,
                           settle_hold=0.5)
    assert np.all(full.settled) and np.all(early.settled)
    np.testing.assert_array_equal(early.settling_time_s, full.settling_time_s)
    np.testing.assert_allclose(early.t_reached, full.settling_time_s + 0.5, atol=1e-9)
    assert np.all(np.isnan(early.residual_theta))


def test_divergence_in_a_batch_stops_only_that_run(setup):
    nom, ctrl, plants, x0, _ = setup
    paper = ua.FiniteTimeController(ua.preset_design("paper"), nom, warn=False)
    tuned = ctrl
    with pytest.raises(ua.ConfigError, match="same RBF"):
        simulate_batch(plants[:2], [tuned, ua.FiniteTimeController(
            ua.preset_design("tuned").with_(rbf=RBFNetwork.grid(4, levels=(-2.0, 0.0, 2.0))),
            nom)],
            x0[:2], t_final=0.1)
    b = simulate_batch(plants[:2], [paper, tuned], x0[:2], t_final=1.0)
    assert b.diverged.tolist() == [True, False]
    assert b.divergence_reason[0] and b.divergence_reason[1] is None
    assert b.t_reached[1] == pytest.approx(1.0)


def test_random_plants_reproducible_and_independent_of_batch_size():
    nom = ua.plant_params("rotpen")
    a = random_plants(nom, 3, seed=11)
    b = random_plants(nom, 10, seed=11)
    assert a == b[:3]
    assert a != random_plants(nom, 3, seed=12)
    for p in b:
        for f in ("m", "l", "J", "L", "I"):
            assert 0.8 <= getattr(p, f) / getattr(nom, f) <= 1.2


def test_general_centres_path_matches_grid_path(setup):
    """The separable grid evaluation equals the direct one (same centres) to round-off."""
    nom, ctrl, plants, x0, _ = setup
    grid = ctrl.design.rbf
    general = RBFNetwork(centers=grid.centers, sigma=grid.sigma, input_scale=grid.input_scale)
    c2 = ua.FiniteTimeController(ctrl.design.with_(rbf=general), nom)
    a = simulate_batch(plants[1:3], ctrl, x0[1:3], t_final=0.2, save_every=10)
    b = simulate_batch(plants[1:3], c2, x0[1:3], t_final=0.2, save_every=10)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.theta_hat, b.theta_hat, rtol=1e-10, atol=1e-12)


def test_batch_bad_input(setup):
    nom, ctrl, plants, x0, _ = setup
    with pytest.raises(ua.ConfigError, match="x0"):
        simulate_batch(nom, ctrl, np.zeros((3, 2)))
    with pytest.raises(ua.ConfigError, match="plants"):
        simulate_batch(plants[:2], ctrl, x0)
    with pytest.raises(ua.ConfigError, match="disturbance_amplitude"):
        simulate_batch(nom, ctrl, x0, disturbance_amplitude=[1.0, 2.0])
    with pytest.raises(ua.ConfigError, match=r"\|phi\| < pi/2"):
        simulate_batch(nom, ctrl, [0, 0, 2.0, 0])
