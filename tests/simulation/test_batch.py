"""simulate over a batch: broadcasting, per-run designs, the table, the part checks."""

import numpy as np
import pytest

import underact as ua
from tests.conftest import ENGINE_PATHS, run1
from underact.controllers import FiniteTimeController, LQRController
from underact.disturbances.sine import SineDisturbance
from underact.networks import RBFNetwork
from underact.registry import random_plants
from underact.scenarios import get_scenario


@pytest.fixture(scope="module")
def setup(qube, tuned):
    plants = random_plants(qube, 5, seed=7)
    rng = np.random.default_rng(2)
    x0 = np.column_stack([rng.uniform(-0.3, 0.3, 5), np.zeros(5), rng.uniform(-0.3, 0.3, 5),
                          np.zeros(5)])
    x0[0] = get_scenario("paper-1").x0  # one run from the paper's 60 degree start
    amp = [0.0, 0.001, 0.0, 0.003, 0.0]
    return qube, tuned, plants, x0, amp


@pytest.mark.engine_path
@pytest.mark.parametrize("lanes", ENGINE_PATHS)
def test_batch_equals_loop_of_single_runs_bit_for_bit(setup, lanes):
    """On one path a batch is a loop of single runs, bit for bit: on a lane path each run
    alone fills a block with copies of itself."""
    nom, ctrl, plants, x0, amp = setup
    dists = [SineDisturbance(a, 2.0) for a in amp]
    batch = ua.simulate(plants, ctrl, x0, t_final=1.5, disturbance=dists, save_every=50,
                        lanes=lanes)
    assert batch.info["lanes"] == lanes
    for i in range(len(plants)):
        single = run1(plants[i], ctrl, x0[i], t_final=1.5, disturbance=dists[i], save_every=50,
                      lanes=lanes)
        b = batch.run(i)
        np.testing.assert_array_equal(b.x, single.x)
        np.testing.assert_array_equal(b.theta_hat, single.theta_hat)
        np.testing.assert_array_equal(b.u, single.u)
        m = dict(b.metrics)
        s = dict(single.metrics)
        m.pop("run_id"), s.pop("run_id")
        assert ua.simulation.Metrics(m) == s


def test_one_x0_serves_300_plants(qube, tuned):
    plants = random_plants(qube, 300, seed=1)
    table = ua.simulate(plants, tuned, [0.0, 0.0, 0.05, 0.0], t_final=0.01)
    assert len(table) == 300
    assert table["run_id"].tolist() == list(range(300))
    assert len(set(table["control_energy"].tolist())) > 250  # the plants differ
    assert table.configs[7]["plant"]["m"] == plants[7].m
    with pytest.raises(ua.ConfigError, match="x0: expected one or 300 values, got 2"):
        ua.simulate(plants, tuned, np.zeros((2, 4)), t_final=0.01)


@pytest.mark.engine_path
@pytest.mark.parametrize("lanes", ENGINE_PATHS)
def test_per_run_designs_and_centres(setup, qube_entry, lanes):
    nom, _, plants, x0, _ = setup
    base = ua.preset_design("tuned", qube_entry)
    designs = [base.with_(beta=tuple(ua.gains_from_poles(p)))
               for p in ([-4.6, -11.4, -51, -125], [-5, -12, -40, -100], [-3, -9, -30, -90],
                         [-4, -16, -40, -160])]
    # the same number of centres, other values: allowed in one batch
    designs.append(base.with_(rbf=RBFNetwork.grid(4, levels=(-2.0, 0.0, 2.0))))
    ctrls = [FiniteTimeController(d, nom) for d in designs]
    batch = ua.simulate(plants, ctrls, x0, t_final=0.5, lanes=lanes)
    for i, c in enumerate(ctrls):
        single = run1(plants[i], c, x0[i], t_final=0.5, lanes=lanes)
        assert batch["peak_abs_u"][i] == single.metrics.peak_abs_u
    assert len(set(batch["peak_abs_u"].tolist())) == 5
    with pytest.raises(ua.ConfigError, match="same state size"):
        ua.simulate(plants[:2], [ctrls[0], FiniteTimeController(
            base.with_(rbf=RBFNetwork.grid(4, levels=(-1.0, 1.0))), nom)], x0[:2], t_final=0.1)


def test_mixing_controller_types_is_refused(setup):
    nom, ctrl, plants, x0, _ = setup
    with pytest.raises(ua.ConfigError, match="controller: every run of a batch must use the "
                                             "same type"):
        ua.simulate(plants[:2], [ctrl, LQRController(nom)], x0[:2], t_final=0.01)


def test_table_columns_and_pandas(setup):
    nom, _, plants, x0, _ = setup
    entry = ua.plant_entry("qube-servo-2")
    paper = FiniteTimeController(ua.preset_design("paper", entry), nom, warn=False)
    # a batch's controllers share one state size: the paper's and the earlier default's
    ctrl = FiniteTimeController(ua.preset_design("tuned-nominal", entry), nom, warn=False)
    table = ua.simulate(plants[:2], [paper, ctrl], x0[:2], t_final=1.0, seeds=[11, 12],
                        labels={"study": "demo"})
    df = table.to_pandas()
    assert list(df["run_id"]) == [0, 1] and list(df["seed"]) == [11, 12]
    assert list(df["study"]) == ["demo", "demo"]
    assert df["diverged"].tolist() == [True, False]
    assert np.isnan(df["control_energy"][0]) and df["control_energy"][1] > 0
    assert np.isnan(df["settling_time_s"][0]) and np.isnan(df["final_theta_hat_norm"][0])
    assert df["divergence_reason"][0] == "Theta_hat overflow"
    assert df["divergence_reason"].isna()[1]
    assert '"kind": "finite-time"' in df["controller_config"][0]
    assert df["x0"][1] == pytest.approx(list(x0[1]))
    assert table.records()[0]["control_energy"] is None  # NaN is null in JSON
    assert table["t_reached"][1] == pytest.approx(1.0)


def test_early_exit_on_settling(setup):
    nom, ctrl, plants, _, _ = setup
    x0 = np.array([[0.0, 0.0, 0.1, 0.0]] * 2)
    full = ua.simulate(plants[:2], ctrl, x0, t_final=6.0)
    early = ua.simulate(plants[:2], ctrl, x0, t_final=6.0, stop_on_settle=True, settle_hold=0.5)
    assert np.all(full["settled"]) and np.all(early["settled"])
    np.testing.assert_array_equal(early["settling_time_s"], full["settling_time_s"])
    np.testing.assert_allclose(early["t_reached"], full["settling_time_s"] + 0.5, atol=1e-9)
    assert np.all(np.isnan(early["residual_theta"]))
    assert not np.any(early["diverged"])


def test_initial_state_is_respected(qube, qube_true, tuned):
    """A controller's initial_state() is where its state starts, in a batch as alone."""

    class Warm(FiniteTimeController):
        hooks = FiniteTimeController.hooks

        def initial_state(self):
            w = super().initial_state()
            w[:self.design.rbf.n_weights] = 0.5  # Theta_hat; the estimator's prior as it is
            return w

    warm = Warm(tuned.design, qube)
    single = run1(qube_true, warm, [0, 0, 0.1, 0], t_final=0.2, save_every=1)
    batch = ua.simulate([qube_true] * 2, warm, [0, 0, 0.1, 0], t_final=0.2, save_every=1)
    np.testing.assert_array_equal(single.theta_hat[0], warm.initial_state())
    np.testing.assert_array_equal(batch.run(1).x, single.x)
    cold = run1(qube_true, tuned, [0, 0, 0.1, 0], t_final=0.2, save_every=1)
    assert np.max(np.abs(cold.u - single.u)) > 1e-6


def test_override_without_compiled_hooks_is_refused(qube, tuned):
    class Sneaky(LQRController):
        def control(self, t, x, w=None):
            return 0.0 * super().control(t, x, w)

    with pytest.raises(ua.ConfigError, match="overrides control\\(\\) but inherits the compiled"):
        ua.simulate(qube, Sneaky(qube), [0, 0, 0.1, 0], t_final=0.01)


def test_random_plants_reproducible_and_independent_of_batch_size():
    nom = ua.plant_params("rotpen")
    a = random_plants(nom, 3, seed=11)
    b = random_plants(nom, 10, seed=11)
    assert a == b[:3]
    assert a != random_plants(nom, 3, seed=12)
    for p in b:
        for f in ("m", "l", "J", "L", "I"):
            assert 0.8 <= getattr(p, f) / getattr(nom, f) <= 1.2
    with pytest.raises(ua.ConfigError, match="spread"):
        random_plants(nom, 3, spread=1.0)


def test_general_centres_path_matches_grid_path(setup):
    """The separable grid evaluation equals the direct one (same centres) to round-off."""
    nom, ctrl, plants, x0, _ = setup
    grid = ctrl.design.rbf
    general = RBFNetwork(centers=grid.centers, sigma=grid.sigma, input_scale=grid.input_scale)
    c2 = FiniteTimeController(ctrl.design.with_(rbf=general), nom)
    a = ua.simulate(plants[1:3], ctrl, x0[1:3], t_final=0.2, save_every=10)
    b = ua.simulate(plants[1:3], c2, x0[1:3], t_final=0.2, save_every=10)
    for i in range(2):
        np.testing.assert_allclose(a.run(i).x, b.run(i).x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(a.run(i).theta_hat, b.run(i).theta_hat, rtol=1e-10,
                                   atol=1e-12)


def test_batch_bad_input(setup):
    nom, ctrl, plants, x0, _ = setup
    with pytest.raises(ua.ConfigError, match="x0"):
        ua.simulate(nom, ctrl, np.zeros((3, 2)))
    with pytest.raises(ua.ConfigError, match="plant: expected one or 5 values, got 2"):
        ua.simulate(plants[:2], ctrl, x0)
    with pytest.raises(ua.NormalFormError, match=r"x0: the pendulum angle \|phi\| = 2"):
        ua.simulate(nom, ctrl, [0, 0, 2.0, 0])
    with pytest.raises(ua.ConfigError, match="disturbance amplitude"):
        SineDisturbance(float("nan"))
