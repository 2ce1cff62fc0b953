import json

import numpy as np
import pytest

import underact as ua
from tests.conftest import run1
from underact.disturbances.sine import SineDisturbance
from underact.elements.zero_order_hold import ZeroOrderHold
from underact.plants import RotaryPendulum
from underact.scenarios import get_scenario, run_scenario, simulate_from_config
from underact.simulation.reference import closed_loop_reference

PAPER_X0 = get_scenario("paper-1").x0
NEAR_X0 = get_scenario("near-upright").x0


@pytest.fixture(scope="module")
def paper1_tuned():
    return run_scenario("paper-1", controller="tuned")


@pytest.fixture(scope="module")
def paper1_paper():
    return run_scenario("paper-1", controller="paper")


@pytest.fixture(scope="module")
def near_tuned():
    return run_scenario("near-upright", controller="tuned")


@pytest.fixture(scope="module")
def paper2_tuned():
    return run_scenario("paper-2", controller="tuned")


def _one_step_compiled(plant, ctrl, X, dt):
    """One RK4 step of the kernel from a whole joint state X = [x, Theta_hat]."""

    class Start(type(ctrl)):
        hooks = type(ctrl).hooks

        def initial_state(self):
            return np.asarray(X[4:], float)

    c = Start.__new__(Start)
    c.__dict__.update(ctrl.__dict__)
    r = run1(plant, c, X[:4], t_final=dt, dt=dt, save_every=1)
    assert not r.metrics.diverged
    return np.concatenate([r.x[-1], r.theta_hat[-1]])


def test_compiled_step_matches_numpy_reference_along_trajectory(qube_true, tuned, paper1_tuned):
    """One RK4 step of the compiled kernel against the numpy reference, from states all along
    the paper-1 trajectory (adaptive weights included): agreement to round-off."""
    r = paper1_tuned
    idx = np.unique(np.concatenate([np.arange(0, 400, 23), np.linspace(0, len(r.t) - 1, 25)
                                    .astype(int)]))
    for i in idx:
        X = np.concatenate([r.x[i], r.theta_hat[i]])
        _, ref, _ = closed_loop_reference(qube_true, tuned, r.x[i], t_final=1e-4, dt=1e-4, X0=X)
        got = _one_step_compiled(qube_true, tuned, X, 1e-4)
        np.testing.assert_allclose(got, ref[1], rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("start,t_final", [("near-upright", 0.25), ("paper-1", 0.05)])
def test_compiled_matches_numpy_reference(qube_true, tuned, start, t_final):
    """Compiled kernel against the independent float64 numpy closed loop over a trajectory.

    The horizons stop before the closed loop's fastest eigenvalue leaves RK4's stability
    interval at dt = 1e-4 (lambda dt ~ -4.2 at t = 0.306 s from near-upright, where round-off
    is amplified a millionfold within a millisecond; examples/rk4_stiffness.py). Beyond them
    the runs are compared by outcomes (test below)."""
    x0 = get_scenario(start).x0
    dt = 1e-4
    res = run1(qube_true, tuned, x0, t_final=t_final, dt=dt, save_every=1)
    t, X, u_ref = closed_loop_reference(qube_true, tuned, x0, t_final=t_final, dt=dt)
    scale = np.max(np.abs(X), axis=0)
    err_x = np.max(np.abs(res.x - X[:, :4]) / scale[:4])
    err_th = np.max(np.abs(res.theta_hat - X[:, 4:])) / max(1.0, np.max(np.abs(X[:, 4:])))
    assert err_x < 1e-9 and err_th < 1e-9
    assert np.max(np.abs(res.u - u_ref)) <= 1e-9 * np.max(np.abs(u_ref))


def test_outcomes_converge_in_dt():
    """Beyond the round-off horizon compare outcomes: halving dt changes the settling time by
    under 1 ms and the peak torque and ||Theta_hat|| by under 0.1 %."""
    a = run_scenario("paper-1", dt=1e-4)
    b = run_scenario("paper-1", dt=5e-5)
    assert abs(a.metrics.settling_time_s - b.metrics.settling_time_s) < 1e-3
    assert a.metrics.peak_abs_u == pytest.approx(b.metrics.peak_abs_u, rel=1e-3)
    assert a.metrics.final_theta_hat_norm == pytest.approx(b.metrics.final_theta_hat_norm,
                                                           rel=1e-3)


def test_tuned_settles_paper1(paper1_tuned):
    m = paper1_tuned.metrics
    assert m.settled and not m.diverged
    assert 0 < m.settling_time_s < 3.0
    tail = paper1_tuned.t >= m.settling_time_s
    assert np.all(np.abs(paper1_tuned.x[tail][:, [0, 2]]) < 1e-3)


def test_tuned_settles_near_upright(near_tuned):
    m = near_tuned.metrics
    assert m.settled and 0 < m.settling_time_s < 3.0
    assert m.peak_abs_u < 0.5


def test_paper_design_diverges_and_says_why(paper1_paper):
    m = paper1_paper.metrics
    assert m.diverged and not m.settled
    assert m.divergence_reason == "Theta_hat overflow"
    assert m.divergence_time_s < 0.1
    r = paper1_paper
    assert np.all(np.isfinite(r.x)) and np.all(np.isfinite(r.u))
    assert np.all(np.isfinite(r.theta_hat))
    assert r.t[-1] < m.divergence_time_s
    # what a diverged run did not measure is missing, never 0
    for key in ("control_energy", "ise_theta", "ise_phi", "residual_theta",
                "final_theta_hat_norm", "settling_time_s"):
        assert m[key] is None, key
    assert m.peak_abs_u > 1e3  # measured up to the divergence


def test_paper_gains_diverge_without_rbf(qube, qube_entry, qube_true):
    """Cause 1 of the printed design's failure alone: Gamma = 0 still diverges, and the
    reason names the normal form's domain."""
    d = ua.preset_design("paper", qube_entry).with_(gamma=0.0)
    with pytest.warns(UserWarning):
        ctrl = ua.FiniteTimeController(d, qube)
    res = run1(qube_true, ctrl, NEAR_X0, t_final=2.0)
    assert res.metrics.diverged
    assert res.metrics.divergence_reason.startswith("|phi| reached pi/2")


def test_paper2_bounded(paper2_tuned):
    r = paper2_tuned
    assert not r.metrics.diverged
    last = r.t >= r.t[-1] - 2.0
    assert np.max(np.abs(r.x[last, 2])) < 0.5
    assert r.metrics.residual_phi == pytest.approx(np.max(np.abs(r.x[last, 2])), rel=0.01)
    assert not r.metrics.settled  # an unmatched disturbance cannot be rejected to zero


def test_theta_hat_nondecreasing(paper1_tuned, paper2_tuned):
    for r in (paper1_tuned, paper2_tuned):
        m = ua.preset_design("tuned", ua.plant_entry("qube-servo-2")).rbf.n_weights
        th = r.theta_hat[:, :m]  # Theta_hat; the estimator of a follows
        d = np.diff(th, axis=0)
        assert np.all(d >= -1e-12 * np.max(np.abs(th)))
        assert r.metrics.final_theta_hat_norm > 0


def test_metrics_consistent_with_trajectory(paper1_tuned):
    r = paper1_tuned
    m = r.metrics
    assert m.peak_abs_u >= np.max(np.abs(r.u))
    energy = np.trapezoid(r.u**2, r.t)
    assert m.control_energy == pytest.approx(energy, rel=0.05)
    n_w = ua.preset_design("tuned", ua.plant_entry("qube-servo-2")).rbf.n_weights
    assert m.final_theta_hat_norm == pytest.approx(np.linalg.norm(r.theta_hat[-1, :n_w]))
    assert r.t[-1] == pytest.approx(10.0)
    assert r.z.shape == r.x.shape


def test_segmented_run_is_bit_identical(qube_true, tuned):
    """The progress bar runs the kernel in segments; results must not change."""
    a = run1(qube_true, tuned, PAPER_X0, t_final=1.0, save_every=10)
    b = run1(qube_true, tuned, PAPER_X0, t_final=1.0, save_every=10, progress=True)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.theta_hat, b.theta_hat)
    assert a.metrics == b.metrics


def test_rerun_from_saved_config(tmp_path, near_tuned):
    near_tuned.save(tmp_path, "near")
    cfg = json.loads((tmp_path / "near.json").read_text())["config"]
    again = simulate_from_config(cfg)
    np.testing.assert_array_equal(again.x, near_tuned.x)
    assert again.metrics == near_tuned.metrics
    data = np.load(tmp_path / "near.npz")
    np.testing.assert_array_equal(data["x"], near_tuned.x)


def test_rerun_from_config_keeps_elements_and_disturbance(tmp_path):
    res = run_scenario("paper-2", controller="lqr", u_max=0.5, t_final=0.5,
                       elements=(ZeroOrderHold(2e-3),))
    again = simulate_from_config(json.loads(json.dumps(res.config)))
    assert [e["kind"] for e in again.config["elements"]] == ["saturation", "zero-order-hold"]
    assert again.config["disturbance"]["amplitude"] > 0
    np.testing.assert_array_equal(again.u, res.u)


def test_bad_inputs(qube, tuned):
    with pytest.raises(ua.NormalFormError, match=r"x0: the pendulum angle \|phi\| = 1.7"):
        ua.simulate(qube, tuned, [0, 0, 1.7, 0])
    with pytest.raises(ua.ConfigError, match="^dt: must be finite and > 0"):
        ua.simulate(qube, tuned, [0, 0, 0.1, 0], dt=-1e-4)
    with pytest.raises(ua.ConfigError, match="^t_final"):
        ua.simulate(qube, tuned, [0, 0, 0.1, 0], t_final=float("nan"))
    with pytest.raises(ua.ConfigError, match="^x0: must be finite"):
        ua.simulate(qube, tuned, [0, np.nan, 0.1, 0])
    with pytest.raises(ua.ConfigError, match=r"^x0: expected 4 values \[theta, theta_dot"):
        ua.simulate(qube, tuned, [0, 0.1])
    with pytest.raises(ua.ConfigError, match="^save_every"):
        ua.simulate(qube, tuned, [0, 0, 0.1, 0], save_every=0)
    with pytest.raises(ua.ConfigError, match="^scenario: unknown"):
        run_scenario("paper-3")
    with pytest.raises(ua.ConfigError, match="^plant: expected a plant"):
        ua.simulate("qube-servo-2", tuned, [0, 0, 0.1, 0])


def test_open_loop_falls_and_energy_is_constant(qube):
    """Without control the upright pendulum falls (past pi/2: a plant-only run has no
    normal-form domain); energy stays constant."""
    res = run1(qube, None, [0, 0, 0.2, 0], t_final=1.0, save_every=100)
    assert np.max(np.abs(res.x[:, 2])) > 1.0
    E = RotaryPendulum(qube).energy(res.x)
    assert np.ptp(E) < 1e-8 * abs(E[0])


def test_disturbance_enters_the_pendulum_equation(qube):
    """F_d = A sin(wt) acts on the pendulum: the compiled run against the reference."""
    dist = SineDisturbance(0.003, 5.0)
    r = run1(qube, None, [0, 0, 0.1, 0], disturbance=dist, t_final=0.3, save_every=1)
    _, X, _ = closed_loop_reference(qube, None, [0, 0, 0.1, 0], t_final=0.3, dt=1e-4,
                                    disturbance=dist)
    np.testing.assert_allclose(r.x, X, rtol=1e-10, atol=1e-13)
    free = run1(qube, None, [0, 0, 0.1, 0], t_final=0.3, save_every=1)
    assert np.max(np.abs(free.x - r.x)) > 1e-4


def test_rk4_error_falls_as_dt_to_the_fourth(qube, qube_true):
    """The kernel is classical RK4. Under LQR (a smooth law, so the order shows) its error
    after 1 s against solve_ivp (DOP853, rtol 1e-13) falls as dt^4; on the unforced plant it
    equals a textbook RK4 in numpy to round-off at every step size. (There the global error
    happens to fall faster than dt^4 over 1 s, for the numpy RK4 as for the kernel.)"""
    from scipy.integrate import solve_ivp

    from underact.controllers import LQRController
    from underact.simulation.reference import rk4

    x0 = np.array([0.1, 0.5, 0.3, -0.4])
    lqr = LQRController(qube)
    model = RotaryPendulum(qube_true)

    def f(t, x):
        return model.dynamics(t, x, float(-(x @ lqr.K)))

    ref = solve_ivp(f, (0, 1.0), x0, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
    dts = np.array([2e-3, 1e-3, 5e-4, 2.5e-4])
    errs = [np.max(np.abs(run1(qube_true, lqr, x0, t_final=1.0, dt=dt).x[-1] - ref))
            for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 3.7 < slope < 4.4, (slope, errs)
    for dt in (4e-3, 1e-3):
        x = run1(qube_true, None, x0, t_final=1.0, dt=dt, save_every=1).x
        textbook = rk4(lambda t, x: model.dynamics(t, x, 0.0), x0, dt, int(round(1 / dt)))
        np.testing.assert_allclose(x, textbook, rtol=1e-11, atol=1e-12)
