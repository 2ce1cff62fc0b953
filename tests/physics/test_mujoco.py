"""Our plants against MuJoCo, an independent physics engine, built from the same parameters.

The tolerance of a trajectory comes from MuJoCo's own step: its RK4 error at dt is
estimated by running it again at dt/2 (Richardson: err(dt) ~ 16/15 |x_dt - x_dt/2|), and
MuJoCo at dt must agree with the exact solution (SciPy's DOP853 at rtol = atol = 1e-12 on
our equations) within twice that estimate plus 1e-9 (the eps inertias and round-off).
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import underact as ua
from underact.errors import ConfigError
from underact.registry import plant_for

mujoco = pytest.importorskip("mujoco")
from underact.physics.mujoco import mass_matrix, simulate_mujoco  # noqa: E402


def rigid(name):
    p = ua.plant_params(name)
    return dataclasses.replace(p, model="rigid") if hasattr(p, "model") else p


PLANTS = ["qube-servo-2", "rotpen", "cart-pole", "inertia-wheel"]


@pytest.mark.parametrize("name", PLANTS)
def test_mass_matrix_matches_mj_fullM(name):
    p = rigid(name)
    model = plant_for(p)
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform([-3, -1.5], [3, 1.5])
        ours = model.mass_matrix(np.array([q[0], 0.0, q[1], 0.0]))
        np.testing.assert_allclose(mass_matrix(p, q), ours, rtol=1e-10,
                                   atol=1e-10 * np.abs(ours).max())


def exact(model, x0, t_final, u_of_t, fd=0.0, pieces=1):
    """DOP853 at 1e-12 on our equations, with u constant on each of ``pieces`` pieces."""
    x = np.asarray(x0, float)
    edges = np.linspace(0.0, t_final, pieces + 1)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        uk = u_of_t(a)
        sol = solve_ivp(lambda t, y, uk=uk: model.dynamics(t, y, uk, fd), (a, b), x,
                        method="DOP853",
                        rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
    return x


@pytest.mark.parametrize("name", PLANTS)
@pytest.mark.parametrize("case", ["unforced", "input"])
def test_open_loop_agrees_within_mujocos_step_error(name, case):
    p = rigid(name)
    model = plant_for(p)
    dt, tf, pieces = 1e-3, 2.0, 20
    scale = p.disturbance_scale
    if case == "unforced":
        def u(t):
            return 0.0
    else:  # a staircase input: constant over 0.1 s pieces, on step boundaries
        def u(t):
            k = int(round(t / (tf / pieces), 6))
            return 0.3 * scale * math.sin(1.7 * k)
    for x0 in ([0.0, 0.0, 0.4, 0.0], [0.5, -1.0, 2.8, 1.5], [-0.2, 0.3, -1.0, -2.0]):
        ref = exact(model, x0, tf, u, pieces=pieces if case == "input" else 1)
        a = simulate_mujoco(p, x0, t_final=tf, dt=dt, u=u).x[-1]
        b = simulate_mujoco(p, x0, t_final=tf, dt=dt / 2, u=u).x[-1]
        est = 16 / 15 * np.abs(a - b)
        err = np.abs(a - ref)
        assert np.all(err <= 2 * est + 1e-9 * (1 + np.abs(ref))), (x0, err, est)
        # and the engine is not trivially close: the trajectory moved
        assert np.abs(ref - np.asarray(x0)).max() > 0.1


def test_unforced_energy_is_conserved_on_mujoco():
    p = rigid("qube-servo-2")
    model = plant_for(p)
    run = simulate_mujoco(p, [0.0, 0.0, 2.5, 0.0], t_final=2.0, dt=1e-3, save_every=50)
    e = model.energy(run.x)
    assert np.ptp(e) < 1e-8 * abs(e[0]) + 1e-12


def test_reduced_model_and_missing_engine_errors():
    with pytest.raises(ConfigError, match="model"):
        simulate_mujoco(ua.plant_params("qube-servo-2"), [0, 0, 0.1, 0], t_final=0.1)
    with pytest.raises(ConfigError, match="x0"):
        simulate_mujoco(rigid("qube-servo-2"), [0, 0, 0.1], t_final=0.1)


def test_tuned_holds_the_qube_near_upright_on_mujoco():
    """The default controller, built on the nominal (reduced) model, balances the rigid QUBE
    on MuJoCo from 0.2 rad: the law held over each 1e-4 s step."""
    from underact.controllers.files import make_controller

    nom = ua.plant_params("qube-servo-2")
    ctrl = make_controller("tuned", "qube-servo-2", nom)
    run = simulate_mujoco(rigid("qube-servo-2"), [0.0, 0.0, 0.2, 0.0], t_final=4.0, dt=1e-4,
                          controller=ctrl, save_every=100)
    assert not run.diverged
    assert np.abs(run.x[-10:, [0, 2]]).max() < 1e-3


@pytest.mark.parametrize("name", ["lqr", "tuned"])
def test_a_scenario_on_mujoco_gives_our_metrics(name):
    """The same compiled observers on the MuJoCo loop: from paper-1's 60 degrees (tuned) and
    near upright (LQR) on the rigid QUBE, MuJoCo (the law held over each 1e-4 s step) and
    our RK4 loop give the same outcome and settling time within 5 ms, peak |u| and the
    control energy within 2 %."""
    import dataclasses

    from underact.controllers.files import make_controller
    from underact.disturbances.sine import SineDisturbance

    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params(model="rigid")
    sc = entry.scenario("paper-1" if name == "tuned" else "near-upright")
    true = sc.true_params(nom)
    ctrl = make_controller(name, "qube-servo-2", nom)
    x0 = np.asarray(sc.x0, float)
    ours = ua.simulate([true], ctrl, x0, t_final=4.0).run(0).metrics
    mj = simulate_mujoco(true, x0, t_final=4.0, controller=ctrl,
                         disturbance=SineDisturbance(0.0), save_every=1000).metrics
    assert dataclasses.is_dataclass(nom)
    assert mj["settled"] == ours["settled"] is True
    assert mj["settling_time_s"] == pytest.approx(ours["settling_time_s"], abs=5e-3)
    for k in ("peak_abs_u", "control_energy"):
        assert mj[k] == pytest.approx(ours[k], rel=0.02), k
    if name == "tuned":
        assert mj["final_a_hat_ratio"] == pytest.approx(ours["final_a_hat_ratio"], rel=1e-3)


def test_cli_run_on_mujoco(capsys):
    from underact.cli import main

    assert main(["run", "near-upright", "--controller", "lqr", "--model", "rigid", "--physics",
                 "mujoco", "--t-final", "3"]) == 0
    out = capsys.readouterr().out
    assert "physics: mujoco" in out and "near-upright" in out
    assert main(["run", "near-upright", "--physics", "mujoco"]) == 2
    assert "--model rigid" in capsys.readouterr().err
