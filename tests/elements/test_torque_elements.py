"""The DFKI benchmark's torque criteria as elements, hook by hook against their formulas,
and in a closed loop against the recursion on the saved plant input (scalar path)."""

import numpy as np
import pytest

from underact.controllers.files import make_controller
from underact.elements.torque_noise import TorqueNoise
from underact.elements.torque_noise import _apply as noise_apply
from underact.elements.torque_noise import _sample as noise_sample
from underact.elements.torque_response import TorqueResponse
from underact.elements.torque_response import _apply as resp_apply
from underact.elements.torque_response import _sample as resp_sample
from underact.errors import ConfigError
from underact.registry import plant_params
from underact.sensors.lab import normal_draw
from underact.simulation.simulate import simulate

X, C, DC = np.zeros(4), np.zeros(0), np.zeros(0)


@pytest.mark.parametrize("k_resp", [0.1, 0.5, 1.0, 1.5, 2.0])
def test_the_response_follows_its_recursion_at_every_sample(k_resp):
    el = TorqueResponse(period=3e-4, k=k_resp)
    p, d = el.packed(dt=1e-4), el.initial_discrete()
    rng = np.random.default_rng(1)
    cmd = rng.normal(size=12)
    tau, want, got = 0.0, [], []
    for k in range(12):
        resp_sample(k, k * 1e-4, cmd[k], X, C, d, p)
        got.append(resp_apply(k * 1e-4, cmd[k], X, C, d, p, DC)[0])
        if k % 3 == 0:  # a sample instant: tau_k = tau_{k-1} + k (tau_des - tau_{k-1})
            tau = tau + k_resp * (cmd[k] - tau)
        want.append(tau)
    assert got == pytest.approx(want, rel=1e-15, abs=1e-15)


def test_k_two_never_shrinks_the_error_and_k_one_is_a_hold():
    for k_resp, ratio in ((2.0, -1.0), (1.0, 0.0), (0.5, 0.5)):
        el = TorqueResponse(period=1e-4, k=k_resp)
        p, d = el.packed(dt=1e-4), el.initial_discrete()
        err = []
        for k in range(4):  # a constant command of 1: the error (tau - 1) times (1 - k)
            resp_sample(k, k * 1e-4, 1.0, X, C, d, p)
            err.append(resp_apply(0.0, 1.0, X, C, d, p, DC)[0] - 1.0)
        assert err[1:] == pytest.approx([ratio * e for e in err[:-1]], abs=1e-15)


def test_the_noise_is_the_seeded_normal_held_over_each_sample():
    el = TorqueNoise(period=2e-4, std=0.3, seed=17)
    p, d = el.packed(dt=1e-4), el.initial_discrete()
    for k in range(8):
        noise_sample(k, k * 1e-4, 0.7, X, C, d, p)
        u, flag = noise_apply(k * 1e-4, 0.7, X, C, d, p, DC)
        assert u == pytest.approx(0.7 + 0.3 * normal_draw(17, k // 2, 0), rel=1e-14)
        assert flag == 0.0
    draws = np.array([normal_draw(17, j, 0) for j in range(4000)])
    assert abs(draws.mean()) < 0.06 and abs(draws.std() - 1.0) < 0.04


def test_bad_values_name_their_field():
    with pytest.raises(ConfigError, match="torque-response k"):
        TorqueResponse(period=2e-3, k=2.5)
    with pytest.raises(ConfigError, match="torque-noise std"):
        TorqueNoise(period=2e-3, std=-1.0)
    with pytest.raises(ConfigError, match="torque-noise seed"):
        TorqueNoise(period=2e-3, std=1.0, seed=-3)
    with pytest.raises(ConfigError, match="torque-response period"):
        TorqueResponse(period=2.5e-4, k=1.0).packed(dt=1e-4)
    for el in (TorqueResponse(2e-3, 0.4), TorqueNoise(2e-3, 0.1, 5)):
        assert type(el).from_dict(el.to_dict()) == el


@pytest.mark.slow  # a kernel of its own on the scalar path (in .ci/run)
@pytest.mark.engine_path
def test_in_a_loop_the_plant_gets_the_responded_command():
    """With k = 1 the response is a 2 ms hold, so the plant input is piecewise constant;
    with k = 0.5 each held value is halfway from the last to the command (scalar path)."""
    nom = plant_params("qube-servo-2")
    ctrl = make_controller("lqr", "qube-servo-2", nom)
    x0 = [0.0, 0.0, 0.1, 0.0]
    kw = {"t_final": 0.05, "dt": 1e-4, "save_every": 1, "lanes": 1}
    hold = simulate(nom, ctrl, x0, elements=(TorqueResponse(2e-3, 1.0),), **kw).run(0)
    half = simulate(nom, ctrl, x0, elements=(TorqueResponse(2e-3, 0.5),), **kw).run(0)
    u = hold.u
    blocks = u[: (u.size // 20) * 20].reshape(-1, 20)  # samples at steps 0, 20, 40, ...
    assert np.all(blocks == blocks[:, :1])  # held over each 2 ms sample
    assert not np.all(blocks[1:, 0] == blocks[:-1, 0])
    assert not np.allclose(half.u, hold.u)
    assert hold.u[0] != 0.0
    assert half.u[0] == pytest.approx(0.5 * hold.u[0], rel=1e-12)  # the first sample
