"""The lab sensors: encoder reading, Tustin velocity filter, noise; the sampled loop."""

import math

import numpy as np
import pytest
from scipy import signal

import underact as ua
from underact.controllers.files import make_controller
from underact.elements.zero_order_hold import ZeroOrderHold
from underact.errors import ConfigError
from underact.sensors.lab import LabSensors, _measure, normal_draw, tustin_velocity_coefficients


def test_tustin_coefficients_match_scipys_bilinear_transform():
    A, T = 50.0, 2e-3
    num, den, _ = signal.cont2discrete(([A, 0.0], [1.0, A]), T, method="bilinear")
    num, den = np.ravel(num), np.ravel(den)
    a, b = tustin_velocity_coefficients(A, T)
    # v_k - a v_{k-1} = b (r_k - r_{k-1}): den = [1, -a], num = [b, -b]
    np.testing.assert_allclose(den / den[0], [1.0, -a], rtol=1e-13)
    np.testing.assert_allclose(num / den[0], [b, -b], rtol=1e-13)


def measure_sequence(sensor, xs, dt):
    """Drive the compiled measure hook over states xs (one per step): the readings."""
    p = sensor.packed(dt=dt, n_states=4)
    d = sensor.initial_discrete(n_states=4)
    out = []
    for k, x in enumerate(xs):
        _measure(k, k * dt, np.asarray(x, float), d, p)
        out.append(d[:4].copy())
    return np.array(out)


def test_encoder_reads_floor_counts_and_the_filter_differentiates_a_ramp():
    res = 2 * math.pi / 2048
    s = LabSensors(period=1e-3, resolution=(res, res), velocity_bandwidth=(50.0, 100.0))
    dt = 1e-4
    t = np.arange(0, 1.0, dt)
    q = 0.3 * t  # a ramp at 0.3 rad/s on both axes
    xs = np.stack([q, np.full_like(t, 0.3), -q, np.full_like(t, -0.3)], axis=1)
    y = measure_sequence(s, xs, dt)
    k = 5000  # a sample instant (every 10 steps): the reading is the floor of the counts
    assert y[k, 0] == pytest.approx(res * math.floor(q[k] / res), abs=1e-15)
    assert y[k, 2] == pytest.approx(res * math.floor(-q[k] / res), abs=1e-15)
    assert np.all(np.abs(y[:, 0] - q) <= res + 0.3 * 1e-3 + 1e-12)  # a count and a period
    # held between samples
    assert np.all(y[5001:5010] == y[5000])
    # the filter tracks the ramp's slope after its transient (time constant 1/50 s),
    # averaged over whole counts (each count step arrives as a kick)
    v = y[::10, 1]
    assert np.mean(v[-200:]) == pytest.approx(0.3, rel=0.02)
    assert np.mean(y[::10, 3][-200:]) == pytest.approx(-0.3, rel=0.02)


def test_noise_is_standard_normal_and_fixed_by_its_seed():
    z = np.array([normal_draw(7, k, 0) for k in range(20000)])
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1.0) < 0.02
    assert normal_draw(7, 123, 1) == normal_draw(7, 123, 1)
    assert normal_draw(7, 123, 1) != normal_draw(8, 123, 1)
    s = LabSensors(period=1e-4, noise_std=(1e-3, 2e-3), bias=(0.01, 0.0), seed=7,
                   velocity_bandwidth=(0.0, 0.0))
    y = measure_sequence(s, np.zeros((4000, 4)), 1e-4)
    assert np.std(y[:, 2]) == pytest.approx(2e-3, rel=0.05)
    assert np.mean(y[:, 0]) == pytest.approx(0.01, abs=1e-4)


def test_velocity_noise_is_added_after_the_filter():
    """The estimates carry std * n (channels 2, 3 of the seed's generator) on top of the clean
    filter, whose recursion runs on the readings alone: the same readings and, with the
    noise taken off, the same estimates as without it."""
    res = 2 * math.pi / 2048
    kw = {"period": 1e-3, "resolution": (res, res), "velocity_bandwidth": (50.0, 100.0),
          "seed": 5}
    clean = LabSensors(**kw)
    noisy = LabSensors(**kw, velocity_noise_std=(0.2, 0.5))
    dt = 1e-4
    t = np.arange(0, 0.5, dt)
    xs = np.stack([0.3 * np.sin(3 * t), 0.9 * np.cos(3 * t), 0.1 * t, np.full_like(t, 0.1)],
                  axis=1)
    a, b = measure_sequence(clean, xs, dt), measure_sequence(noisy, xs, dt)
    assert np.array_equal(a[:, [0, 2]], b[:, [0, 2]])  # the readings do not change
    for k in range(0, t.size, 10):  # every sample instant
        j = k // 10
        assert b[k, 1] == pytest.approx(a[k, 1] + 0.2 * normal_draw(5, j, 2), abs=1e-13)
        assert b[k, 3] == pytest.approx(a[k, 3] + 0.5 * normal_draw(5, j, 3), abs=1e-13)
    assert LabSensors.from_dict(noisy.to_dict()) == noisy
    old = {k: v for k, v in clean.to_dict().items() if k != "velocity_noise_std"}
    assert LabSensors.from_dict(old) == clean  # a configuration saved before the option


def test_exact_sensor_at_every_step_is_the_ideal_loop():
    """No quantization, true velocities, sampled at every step: the controller sees the
    state at the step's start instead of at each RK4 stage; with a hold on u at every
    step the loop equals the one with the hold alone."""
    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params()
    ctrl = make_controller("lqr", "qube-servo-2", nom)
    x0 = np.array([0.0, 0.0, 0.2, 0.0])
    dt = 1e-4
    a = ua.simulate([nom], ctrl, x0, elements=(ZeroOrderHold(dt),), t_final=2.0, dt=dt,
                    save_every=100).run(0)
    b = ua.simulate([nom], ctrl, x0, elements=(ZeroOrderHold(dt),), t_final=2.0, dt=dt,
                    save_every=100,
                    sensor=LabSensors(period=dt, velocity_bandwidth=(0.0, 0.0))).run(0)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-14)


def test_sampled_loop_converges_to_the_continuous_one_as_the_rate_grows():
    """LQR on the QUBE, exact sensors, hold at f_s: the largest state difference to the
    continuous loop over 3 s shrinks about in proportion to the sample period."""
    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params()
    ctrl = make_controller("lqr", "qube-servo-2", nom)
    x0 = np.array([0.0, 0.0, 0.2, 0.0])
    ref = ua.simulate([nom], ctrl, x0, t_final=3.0, save_every=10).run(0)
    errs = []
    for fs in (250, 1000, 5000):
        r = ua.simulate([nom], ctrl, x0, t_final=3.0, save_every=10,
                        sensor=LabSensors(1 / fs, velocity_bandwidth=(0.0, 0.0)),
                        elements=(ZeroOrderHold(1 / fs),)).run(0)
        errs.append(np.abs(r.x - ref.x).max())
    assert errs[0] > errs[1] > errs[2]
    assert errs[0] / errs[2] == pytest.approx(20, rel=0.3)  # first order in the period


def test_the_sensor_is_saved_and_replayed_with_the_run(tmp_path):
    from underact.scenarios import simulate_from_config

    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params()
    ctrl = make_controller("lqr", "qube-servo-2", nom)
    s = LabSensors(2e-3, resolution=entry.encoder_resolution, noise_std=(1e-4, 1e-4), seed=3)
    t = ua.simulate([nom], ctrl, np.array([0.0, 0.0, 0.1, 0.0]), sensor=s,
                    elements=(ZeroOrderHold(2e-3),), t_final=1.0, save_every=100)
    cfg = t.configs[0]
    assert cfg["sensor"]["kind"] == "lab-sensors" and cfg["sensor"]["seed"] == 3
    again = simulate_from_config(cfg)
    np.testing.assert_array_equal(again.x, t.run(0).x)


def test_bad_sensor_input_names_the_field():
    with pytest.raises(ConfigError, match="period"):
        LabSensors(period=0.0)
    with pytest.raises(ConfigError, match="resolution"):
        LabSensors(period=1e-3, resolution=(1e-3,))
    with pytest.raises(ConfigError, match="noise_std"):
        LabSensors(period=1e-3, noise_std=(-1.0, 0.0))
    with pytest.raises(ConfigError, match="sensor period"):
        LabSensors(period=1.5e-4).packed(dt=1e-4, n_states=4)
