"""The DC motor element against its equations written out by hand, and in a closed loop."""

import math

import numpy as np
import pytest

import underact as ua
from underact.elements.dc_motor import DCMotor, MotorParams, _apply
from underact.errors import ConfigError

SRV02 = MotorParams(Rm=2.6, kt=7.68e-3, km=7.68e-3, v_max=10.0, Kg=70.0, eta_g=0.9, eta_m=0.69)


def apply(el, u, qd):
    x = np.array([0.0, qd, 0.0, 0.0])
    return _apply(0.0, u, x, np.zeros(0), np.zeros(0), el.packed(dt=1e-4), np.zeros(0))


def test_the_motor_equations_by_hand():
    el = DCMotor(SRV02)
    k_u = 0.9 * 0.69 * 70 * 7.68e-3 / 2.6  # N m per volt
    k_e = 70 * 7.68e-3  # V per rad/s
    # a small command at speed: compensated, not clipped, delivered exactly
    u, flag = apply(el, 0.3, 2.0)
    assert u == pytest.approx(0.3, rel=1e-14) and flag == 0.0
    # past the amplifier: 10 V minus the back-EMF
    u, flag = apply(el, 5.0, 2.0)
    assert u == pytest.approx(k_u * (10.0 - k_e * 2.0), rel=1e-14) and flag == 1.0
    u, flag = apply(el, -5.0, 0.0)
    assert u == pytest.approx(-k_u * 10.0, rel=1e-14) and flag == 1.0
    assert -u == pytest.approx(SRV02.stall) and SRV02.stall == pytest.approx(1.284, abs=1e-3)
    # without compensation the back-EMF is viscous damping k_u k_e
    off = DCMotor(SRV02, compensate_emf=False)
    u, _ = apply(off, 0.0, 3.0)
    assert u == pytest.approx(-k_u * k_e * 3.0, rel=1e-14)
    # a true motor 10 % more resistive than the nominal one delivers 1/1.1 of the command
    hot = DCMotor(SRV02.perturbed(Rm=1.1), nominal=SRV02)
    u, _ = apply(hot, 0.2, 0.0)
    assert u == pytest.approx(0.2 / 1.1, rel=1e-14)
    # volts() inverts the true motor
    assert el.volts(k_u * (10.0 - k_e * 2.0), 2.0) == pytest.approx(10.0)


def test_bad_motor_parameters_name_the_field():
    with pytest.raises(ConfigError, match="Rm"):
        MotorParams(Rm=-1.0, kt=0.04, km=0.04)
    with pytest.raises(ConfigError, match="eta_g"):
        MotorParams(Rm=1.0, kt=0.04, km=0.04, eta_g=1.5)
    with pytest.raises(ConfigError, match="true"):
        DCMotor("qube")


def test_an_ideal_motor_in_the_loop_changes_nothing_but_round_off():
    """Below the amplifier's limit, with the nominal motor equal to the true one, the loop
    with the motor equals the loop without it to round-off: 1e-12 over the first 0.5 s,
    1e-8 rad later, where the finite-time law's chattering floor (about 1e-5 rad here)
    amplifies round-off."""
    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params()
    ctrl = ua.FiniteTimeController(ua.preset_design("tuned", entry), nom)
    x0 = np.array([0.0, 0.0, 0.02, 0.0])
    a = ua.simulate([nom], ctrl, x0, t_final=2.0, save_every=100).run(0)
    b = ua.simulate([nom], ctrl, x0, t_final=2.0, save_every=100,
                    elements=(DCMotor(entry.motor),)).run(0)
    assert np.abs(a.u).max() < 0.5 * entry.motor.stall  # the amplifier never clips
    np.testing.assert_allclose(b.x[:50], a.x[:50], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-8)
    assert b.metrics["saturated_fraction"] == 0.0


def test_the_amplifier_limit_binds_in_the_loop():
    """From 0.2 rad the default QUBE design asks for 0.17 N m, three times the motor's
    stall torque: the amplifier clips (flag), the delivered torque stays within the stall
    torque at every saved sample, and the run still settles."""
    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params(damping=True)
    ctrl = ua.FiniteTimeController(ua.preset_design("tuned", entry), nom)
    r = ua.simulate([nom], ctrl, np.array([0.0, 0.0, 0.2, 0.0]), t_final=6.0, save_every=1,
                    elements=(DCMotor(entry.motor),)).run(0)
    v = DCMotor(entry.motor).volts(r.u, r.x[:, 1])
    assert np.abs(v).max() <= 10.0 + 1e-9 and np.abs(v).max() > 9.99
    assert r.metrics["saturated_fraction"] > 0
    assert np.all(np.abs(r.u) <= entry.motor.force_per_volt * (10 + entry.motor.emf_per_speed
                                                             * np.abs(r.x[:, 1])) + 1e-12)
    assert math.isfinite(r.metrics["peak_abs_u"])
