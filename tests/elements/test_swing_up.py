"""The energy swing-up and catch: its hook, the controller resting while it is in charge,
and a swing-up from hanging on the realistic ROTPEN loop, on our plant and on MuJoCo."""

import math

import numpy as np
import pytest

import underact as ua
from underact.controllers.files import make_controller
from underact.elements.swing_up import SwingUpCatch, _apply, _sample, swing_up_for
from underact.errors import ConfigError


def test_hysteresis_and_the_switch_log():
    sw = SwingUpCatch(J_p=1e-4, mgl=0.015, k_e=10.0, u_max=0.05, catch_in=0.3,
                      catch_out=0.6)
    p, d = sw.packed(dt=1e-4), sw.initial_discrete()
    c = np.zeros(0)
    for k, q in enumerate([3.0, 1.0, 0.35, 0.29, 0.5, 0.59, 0.61, 0.2]):
        _sample(k, 0.1 * k, 0.0, np.array([0.0, 0.0, q, 0.0]), c, d, p)
    cols = sw.columns(d)
    # caught at 0.29 (k = 3), kept through 0.5 and 0.59, lost at 0.61 (k = 6), caught at 0.2
    assert cols["switches"] == 3 and cols["switch_times_s"] == pytest.approx([0.3, 0.6, 0.7])
    assert cols["catch_time_s"] == pytest.approx(0.3) and cols["balancing_at_end"]
    with pytest.raises(ConfigError, match="catch_out"):
        SwingUpCatch(J_p=1e-4, mgl=0.015, k_e=10.0, u_max=0.05, catch_in=0.5, catch_out=0.4)


def test_the_energy_law_by_hand():
    sw = SwingUpCatch(J_p=2e-4, mgl=0.015, k_e=2.0, u_max=0.05)
    p, d, c = sw.packed(dt=1e-4), sw.initial_discrete(), np.zeros(0)
    x = np.array([0.0, 0.0, 2.5, 1.2])  # below the upright energy, moving
    e = 0.5 * 2e-4 * 1.2**2 + 0.015 * (math.cos(2.5) - 1.0)
    u, _ = _apply(0.0, 0.0, x, c, d, p, c)
    assert u == pytest.approx(max(-0.05, min(0.05, 2.0 * e * math.copysign(1, 1.2 * math.cos(2.5)))))
    assert sw.energy(x) == pytest.approx(e)
    u0, _ = _apply(0.0, 0.0, np.array([0.0, 0.0, math.pi, 0.0]), c, d, p, c)
    assert u0 == 0.05  # at rest: a push
    d[0] = 1.0  # balancing: the controller's u passes through
    assert _apply(0.0, 0.123, x, c, d, p, c)[0] == 0.123


def test_the_controller_rests_while_the_swing_up_is_in_charge():
    """From hanging, before the catch: the run goes on past |phi| = pi/2, and the finite-time
    controller's state (Theta_hat, the estimator of a) is held at its start."""
    entry = ua.plant_entry("rotpen")
    nom = entry.params()
    ctrl = make_controller("tuned", "rotpen", nom)
    sw = swing_up_for(nom, u_max=entry.motor.stall)
    t = ua.simulate([nom], ctrl, np.array([0.0, 0.0, math.pi, 0.0]), elements=(sw,),
                    t_final=1.0, save_every=100)
    r = t.run(0)
    assert not r.metrics["diverged"] and np.abs(r.x[:, 2]).min() > math.pi / 2
    assert r.metrics["final_theta_hat_norm"] == 0.0
    assert r.metrics["final_a_hat_ratio"] == pytest.approx(ctrl.design.a_factor)
    assert np.isnan(t.to_pandas()["catch_time_s"].iloc[0])
    # the energy grew: the law pumps
    assert sw.energy(r.x[-1]) > sw.energy(r.x[0]) + 0.5 * sw.mgl


def test_rotpen_swings_up_and_balances_on_both_physics():
    """Hanging at rest, the realistic loop (500 Hz, encoders, filters, the SRV02 motor and
    its 10 V amplifier, damping): the swing-up and the `hardware` design balance ROTPEN
    within 10 s on our plant and on MuJoCo."""
    pytest.importorskip("mujoco")
    from underact.analysis.hardware import hardware_check

    rows = hardware_check("rotpen", ["hardware"], ["swing-up"],
                          physics=("underact", "mujoco"), t_final=10.0)
    for r in rows:
        assert r["balanced"], r
        assert r["peak_abs_volts"] <= 10.0 + 1e-9


def test_qube_swings_up_and_balances_on_both_physics():
    """Hanging at rest, the realistic QUBE loop (500 Hz, 2048-count encoders, Quanser's
    filters, the motor and its 10 V amplifier, the identified damping): the swing-up and the
    `hardware` design balance it within 10 s on our plant and on MuJoCo."""
    pytest.importorskip("mujoco")
    from underact.analysis.hardware import hardware_check

    rows = hardware_check("qube-servo-2", ["hardware"], ["swing-up"],
                          physics=("underact", "mujoco"), t_final=10.0)
    assert len(rows) == 2
    for r in rows:
        assert r["balanced"] and r["catch_time_s"] < 10.0, r
        assert r["peak_abs_volts"] <= 10.0 + 1e-9


def test_quansers_older_pendulum_damping_stops_the_qube_swing_up():
    """With the pendulum damping of Quanser's older parameter file (5e-4 N m s/rad, 500 times
    the identified value) the 0.05 N m of the QUBE's motor cannot pump the pendulum up: it is
    never caught. With the identified value it is caught (docs/model.md)."""
    import dataclasses

    from underact.analysis.hardware import realistic_loop

    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params()
    loop = realistic_loop("qube-servo-2")
    ctrl = make_controller("hardware", "qube-servo-2", nom)
    sw = swing_up_for(nom, u_max=entry.motor.stall)
    x0 = np.array([0.0, 0.0, math.pi, 0.0])
    catches = []
    for dp in (loop.true_plant.Dp, 5e-4):
        true = dataclasses.replace(loop.true_plant, Dp=dp)
        t = ua.simulate([true], ctrl, x0, sensor=loop.sensor, elements=(sw,) + loop.elements,
                        t_final=10.0, save_every=100)
        catches.append(t.to_pandas()["catch_time_s"].iloc[0])
    assert loop.true_plant.Dp == pytest.approx(1e-6)
    assert catches[0] < 10.0 and np.isnan(catches[1])
