"""The first-order actuator lag: its hook, and the loop converging as tau shrinks."""

import numpy as np
import pytest

import underact as ua
from underact.controllers.files import make_controller
from underact.controllers.wrapped import Wrapped
from underact.elements.first_order_lag import FirstOrderLag, _apply
from underact.errors import ConfigError


def test_hook_outputs_its_state_and_relaxes_towards_the_command():
    lag = FirstOrderLag(0.02)
    c, dc = np.array([0.3]), np.zeros(1)
    u, flag = _apply(0.0, 1.0, np.zeros(4), c, np.zeros(0), lag.packed(dt=1e-4), dc)
    assert u == 0.3 and flag == 0.0
    assert dc[0] == pytest.approx((1.0 - 0.3) / 0.02)
    with pytest.raises(ConfigError, match="tau"):
        FirstOrderLag(0.0)


def test_the_loop_converges_to_the_ideal_one_as_tau_shrinks():
    nom = ua.plant_params("qube-servo-2")
    ctrl = make_controller("lqr", "qube-servo-2", nom)
    x0 = np.array([0.0, 0.0, 0.2, 0.0])
    ref = ua.simulate([nom], ctrl, x0, t_final=3.0, save_every=10).run(0)
    errs = [np.abs(ua.simulate([nom], Wrapped(ctrl, FirstOrderLag(tau)), x0, t_final=3.0,
                               save_every=10).run(0).x - ref.x)[:, [0, 2]].max()
            for tau in (2e-3, 2e-4)]
    # the positions' error is first order in tau (measured 6.8e-3 and 6.2e-4 rad)
    assert errs[0] / errs[1] == pytest.approx(10, rel=0.3)
    # a lag the RK4 step cannot integrate stably is refused, not run
    with pytest.raises(ConfigError, match="tau"):
        ua.simulate([nom], Wrapped(ctrl, FirstOrderLag(2e-5)), x0, t_final=0.1)
