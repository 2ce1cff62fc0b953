"""The energy swing-up and catch: its hook, the controller resting while it is in charge,
and a swing-up from hanging on the realistic ROTPEN loop, on our plant and on MuJoCo."""

import math

import numpy as np
import pytest

import underact as ua
from tests.conftest import ENGINE_PATHS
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
    """From hanging, before the catch: the run goes on past the horizontal (the domain's edge
    |phi| = pi/2 on the circle), and the finite-time controller's state (Theta_hat, the
    estimator of a) is held at its start."""
    entry = ua.plant_entry("rotpen")
    nom = entry.params()
    ctrl = make_controller("tuned", "rotpen", nom)
    sw = swing_up_for(nom, u_max=entry.motor.stall)
    t = ua.simulate([nom], ctrl, np.array([0.0, 0.0, math.pi, 0.0]), elements=(sw,),
                    t_final=0.4, save_every=100)
    r = t.run(0)
    on_circle = np.abs((r.x[:, 2] + math.pi) % (2 * math.pi) - math.pi)
    assert not r.metrics["diverged"] and on_circle[-1] < math.pi / 2 < on_circle[0]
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


def test_quansers_older_pendulum_damping_stops_the_fixed_target_swing_up():
    """With the pendulum damping of Quanser's older parameter file (5e-4 N m s/rad, 500 times
    the identified value) the 0.05 N m of the QUBE's motor cannot pump the pendulum up to
    Quanser's fixed target: it is never caught. With the identified value it is caught; with
    the apex adaptation it is caught even at the older damping (docs/model.md)."""
    import dataclasses

    from underact.analysis.hardware import realistic_loop

    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params()
    loop = realistic_loop("qube-servo-2")
    ctrl = make_controller("hardware", "qube-servo-2", nom)
    x0 = np.array([0.0, 0.0, math.pi, 0.0])
    catches = []
    for adapt, dp in ((0.0, loop.true_plant.Dp), (0.0, 5e-4), (0.5, 5e-4)):
        sw = swing_up_for(nom, u_max=entry.motor.stall, adapt=adapt)
        true = dataclasses.replace(loop.true_plant, Dp=dp)
        t = ua.simulate([true], ctrl, x0, sensor=loop.sensor, elements=(sw,) + loop.elements,
                        t_final=10.0, save_every=100)
        catches.append(t.to_pandas()["catch_time_s"].iloc[0])
    assert loop.true_plant.Dp == pytest.approx(1e-6)
    assert catches[0] < 10.0 and np.isnan(catches[1]) and catches[2] < 10.0


def test_the_apex_adaptation_by_hand():
    """The target E_r rises by adapt m g l (1 - cos q) at an apex in the upper half while the
    swing-up is in charge, up to its cap; an apex below the horizontal, or none, leaves it."""
    mgl = 0.015
    sw = SwingUpCatch(J_p=1e-4, mgl=mgl, k_e=10.0, u_max=0.05, catch_in=0.3, catch_out=0.6,
                      adapt=0.5, adapt_cap=0.1)
    p, d, c = sw.packed(dt=1e-4), sw.initial_discrete(), np.zeros(0)

    def at(q, qd):
        _sample(0, 0.0, 0.0, np.array([0.0, 0.0, q, qd]), c, d, p)
        return sw.columns(d)["swing_up_target_mgl"]

    assert at(2.0, 1.0) == 0.0
    assert at(2.5, -1.0) == 0.0  # an apex below the horizontal: no change
    assert at(0.5, 1.0) == pytest.approx(0.5 * (1.0 - math.cos(0.5)))  # short of upright
    assert at(0.45, 1.0) == pytest.approx(0.5 * (1.0 - math.cos(0.5)))  # no apex
    assert at(1.0, -1.0) == pytest.approx(0.1)  # would be 0.29: the cap
    x = np.array([0.0, 0.0, 2.0, 1.0])
    e = sw.energy(x)
    u, _ = _apply(0.0, 0.0, x, c, d, p, c)  # the law pushes toward the adapted target
    assert u == pytest.approx(max(-0.05, min(0.05, 10.0 * (e - 0.1 * mgl)
                                             * math.copysign(1, math.cos(2.0)))))
    fixed = SwingUpCatch(J_p=1e-4, mgl=mgl, k_e=10.0, u_max=0.05)  # adapt 0: Quanser's law
    p0, d0 = fixed.packed(dt=1e-4), fixed.initial_discrete()
    for q, qd in ((0.5, 1.0), (0.6, -1.0), (0.5, 1.0)):
        _sample(0, 0.0, 0.0, np.array([0.0, 0.0, q, qd]), c, d0, p0)
    assert fixed.columns(d0)["swing_up_target_mgl"] == 0.0
    with pytest.raises(ConfigError, match="adapt"):
        SwingUpCatch(J_p=1e-4, mgl=mgl, k_e=10.0, u_max=0.05, adapt=-1.0)


def test_the_catch_takes_every_upright():
    """The element reads q_u on the circle: 2 pi - 0.2 and -2 pi + 0.25 are inside a catch
    region of 0.3 rad, 2 pi - 0.4 is not."""
    sw = SwingUpCatch(J_p=1e-4, mgl=0.015, k_e=10.0, u_max=0.05, catch_in=0.3, catch_out=0.6)
    c = np.zeros(0)
    for q, caught in ((2 * math.pi - 0.2, True), (-2 * math.pi + 0.25, True),
                      (2 * math.pi - 0.4, False), (4 * math.pi + 0.1, True)):
        p, d = sw.packed(dt=1e-4), sw.initial_discrete()
        _sample(0, 0.0, 0.0, np.array([0.0, 0.0, q, 0.0]), c, d, p)
        assert sw.columns(d)["balancing_at_end"] is caught, q


@pytest.mark.engine_path
@pytest.mark.parametrize("lanes", ENGINE_PATHS)
def test_a_pendulum_at_the_second_upright_is_balanced_there(lanes):
    """From rest 0.1 rad before the upright at 2 pi, with the swing-up gating: the controller
    sees q_u wrapped, so it balances the pendulum there, and the observers judge q_u on the
    circle (settled, residual < 1e-3) though x[2] ends at 2 pi (ideal loop, each engine path;
    the rig's sensor path below)."""
    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params()
    ctrl = make_controller("tuned", "qube-servo-2", nom)
    sw = swing_up_for(nom, u_max=entry.motor.stall)
    x0 = np.array([0.0, 0.0, 2 * math.pi - 0.1, 0.0])
    t = ua.simulate([nom] * 3, ctrl, x0, elements=(sw,), t_final=3.0, save_every=100,
                    lanes=lanes)
    df = t.to_pandas()
    for b in range(3):
        r = t.run(b)
        assert not r.metrics["diverged"]
        assert abs(r.x[-1, 2] - 2 * math.pi) < 1e-3 and abs(r.x[-1, 0]) < 1e-3
    assert df["settled"].all() and (df["residual_phi"] < 1e-3).all()
    assert (df["catch_time_s"] == 0.0).all()


@pytest.mark.slow  # a rig kernel and a MuJoCo run (in .ci/run)
@pytest.mark.engine_path  # one run: the scalar path
def test_the_rig_and_mujoco_balance_at_the_second_upright():
    """The same start on the QUBE's realistic loop (encoders, filters, hold, motor): the
    measured angle is wrapped for the controller too; ``balanced`` on our plant, and the
    MuJoCo loop does the same."""
    from underact.analysis.hardware import realistic_loop
    from underact.observers.rig import Balanced

    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params()
    loop = realistic_loop("qube-servo-2")
    ctrl = make_controller("hardware", "qube-servo-2", nom)
    sw = swing_up_for(nom, u_max=entry.motor.stall)
    x0 = np.array([0.0, 0.0, 2 * math.pi - 0.1, 0.0])
    t = ua.simulate([loop.true_plant], ctrl, x0, sensor=loop.sensor,
                    elements=(sw,) + loop.elements, observers=(Balanced(),), t_final=4.0,
                    save_every=100)
    r = t.run(0)
    assert bool(t.to_pandas()["balanced"].iloc[0]) and abs(r.x[-1, 2] - 2 * math.pi) < 0.05
    pytest.importorskip("mujoco")
    from underact.physics.mujoco import simulate_mujoco

    m = simulate_mujoco(loop.true_plant, x0, t_final=4.0, controller=ctrl, sensor=loop.sensor,
                        elements=(sw,) + loop.elements, observers=(Balanced(),),
                        save_every=100)
    assert m.metrics["balanced"] and abs(m.x[-1, 2] - 2 * math.pi) < 0.05


def test_the_arm_brake_by_hand():
    """An arm faster than arm_rate is braked (u = -sat(arm_brake q_a')) until it is slower
    than arm_rest; a lost catch with the arm moving brakes first; no apex adaptation while
    braking; without a brake the arm's speed changes nothing."""
    sw = SwingUpCatch(J_p=1e-4, mgl=0.015, k_e=10.0, u_max=0.05, catch_in=0.3, catch_out=0.6,
                      adapt=0.5, arm_rate=20.0, arm_rest=1.0, arm_brake=0.01)
    p, d, c = sw.packed(dt=1e-4), sw.initial_discrete(), np.zeros(0)

    def step(w, q=2.0, qd=1.0):
        x = np.array([0.0, w, q, qd])
        _sample(0, 0.0, 0.0, x, c, d, p)
        return _apply(0.0, 0.0, x, c, d, p, c)[0]

    x = np.array([0.0, 15.0, 2.0, 1.0])
    pump = max(-0.05, min(0.05, 10.0 * sw.energy(x) * math.copysign(1, math.cos(2.0))))
    assert step(15.0) == pytest.approx(pump)  # below arm_rate: the energy law
    assert step(25.0) == -0.05  # braking, saturated
    assert step(3.0) == pytest.approx(-0.03)  # still braking until below arm_rest
    assert step(-2.0) == pytest.approx(0.02)
    assert step(0.5, q=0.5, qd=-1.0) == pytest.approx(  # released; an apex: the target rises
        max(-0.05, min(0.05, 10.0 * (sw.energy([0, 0, 0.5, -1.0]) - 0.5 * 0.015 * (
            1 - math.cos(0.5))) * math.copysign(1, -math.cos(0.5)))))
    target = sw.columns(d)["swing_up_target_mgl"]
    step(30.0)  # braking again
    step(30.0, q=0.7, qd=1.0)  # an apex while braking: no adaptation
    assert sw.columns(d)["swing_up_target_mgl"] == target
    # a lost catch with the arm moving at 5 rad/s (< arm_rate): the brake first
    d = sw.initial_discrete()
    step(0.0, q=0.1, qd=0.0)
    assert sw.columns(d)["balancing_at_end"]
    assert step(5.0, q=0.7, qd=0.0) == -0.05
    d = sw.initial_discrete()
    step(0.0, q=0.1, qd=0.0)
    e = sw.energy([0.0, 0.5, 0.7, 2.0])  # at 0.5 rad/s (< arm_rest): the energy law
    assert step(0.5, q=0.7, qd=2.0) == pytest.approx(max(-0.05, min(0.05, 10.0 * e)))
    plain = SwingUpCatch(J_p=1e-4, mgl=0.015, k_e=10.0, u_max=0.05)  # no brake
    p0, d0 = plain.packed(dt=1e-4), plain.initial_discrete()
    x = np.array([0.0, 100.0, 2.0, 1.0])
    _sample(0, 0.0, 0.0, x, c, d0, p0)
    assert _apply(0.0, 0.0, x, c, d0, p0, c)[0] == pytest.approx(pump)
    with pytest.raises(ConfigError, match="arm_rate"):
        SwingUpCatch(J_p=1e-4, mgl=0.015, k_e=10.0, u_max=0.05, arm_rate=1.0, arm_rest=2.0)
    with pytest.raises(ConfigError, match="arm_brake"):
        SwingUpCatch(J_p=1e-4, mgl=0.015, k_e=10.0, u_max=0.05, arm_brake=-1.0)
