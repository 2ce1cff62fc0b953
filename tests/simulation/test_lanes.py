"""The lane path (SIMD, W runs per vector) against the scalar path: same outcomes, every part.

The lane path is generated from the parts' scalar hooks by the vectorizer; these tests hold
it to the scalar path (``lanes=1``), which the rest of the suite checks against independent
references. Outside the closed loop's RK4-unstable windows (docs/numerics.md) the two agree to
1e-9; across them they agree in outcomes.
"""

import importlib

import numpy as np
import pytest

import underact as ua
from underact.controllers import LQRController, SlidingModeController
from underact.disturbances.pulses import GaussianPulses
from underact.disturbances.sine import SineDisturbance
from underact.elements.first_order_lag import FirstOrderLag
from underact.elements.saturation import Saturation
from underact.elements.zero_order_hold import ZeroOrderHold
from underact.errors import ConfigError
from underact.registry import random_plants
from underact.simulation import lanes as L
from underact.simulation.paths import CROSS_PATH, compare_across_paths

pytestmark = pytest.mark.engine_path  # .ci/run runs this module under every path the CPU has

needs_lanes = pytest.mark.skipif(not L.lane_support().available,
                                 reason=f"no lane path here: {L.lane_support().reason}")
W = L.lane_support().width if L.lane_support().available else 8
S = importlib.import_module("underact.simulation.simulate")  # the module, not the function

METRICS = ("peak_abs_u", "control_energy", "ise_theta", "ise_phi", "final_theta_hat_norm")


def _compare(a, b, cols, rtol=1e-9):
    da, db = a.to_pandas(), b.to_pandas()
    assert list(da["diverged"]) == list(db["diverged"])
    assert list(da["divergence_reason"].fillna("")) == list(db["divergence_reason"].fillna(""))
    for c in cols:
        x, y = da[c].to_numpy(float), db[c].to_numpy(float)
        assert np.array_equal(np.isnan(x), np.isnan(y)), c
        ok = ~np.isnan(y)
        np.testing.assert_allclose(x[ok], y[ok], rtol=rtol, atol=1e-300, err_msg=c)
    return da, db


@pytest.fixture(scope="module")
def bench_loop(qube, qube_entry):
    """The benchmark's loop: +-20 % plants, the paper-1 start, the tuned-nominal design."""
    ctrl = ua.FiniteTimeController(ua.preset_design("tuned-nominal", qube_entry), qube)
    plants = random_plants(qube, 2 * W + 3, spread=0.2, seed=3)  # a partly filled last block
    x0 = np.asarray(qube_entry.scenario("paper-1").x0, float)
    return plants, ctrl, x0


@needs_lanes
@pytest.mark.parametrize("start, horizon", [("paper-1", 0.09), ("near-upright", 0.2)])
def test_lanes_match_scalar_to_1e9_before_the_rk4_windows(bench_loop, qube_entry, start,
                                                            horizon):
    """On these +-20 % plants the first RK4-unstable window opens after 0.1 s from paper-1
    and after 0.25 s from near-upright: there the scalar path disagrees with itself, given
    x0 * (1 + 1e-15), by as much as with the lane path."""
    plants, ctrl, _ = bench_loop
    x0 = np.asarray(qube_entry.scenario(start).x0, float)
    kw = dict(t_final=horizon, dt=1e-4, save_every=50)
    a = ua.simulate(plants, ctrl, x0, lanes=W, **kw)
    b = ua.simulate(plants, ctrl, x0, lanes=1, **kw)
    assert a.info["lanes"] == W and b.info["lanes"] == 1
    _compare(a, b, METRICS)
    for i in range(len(plants)):  # the trajectories too, sample by sample
        ra, rb = a.run(i), b.run(i)
        np.testing.assert_allclose(ra.x, rb.x, rtol=1e-9, atol=1e-12)


@needs_lanes
def test_lanes_give_the_scalar_outcomes_over_the_whole_run(bench_loop):
    """Through RK4's unstable windows: the same outcomes, and times within what round-off
    alone does to the scalar path (x0 scaled by 1 + d for eight d of +-1e-15 to +-5e-15:
    the settling times of two of these runs move by up to 5 steps with d, so fewer draws
    under-estimate the spread), at least two steps; every metric within the documented
    cross-path tolerances."""
    plants, ctrl, x0 = bench_loop
    kw = dict(t_final=4.0, dt=1e-4)
    a = ua.simulate(plants, ctrl, x0, lanes=W, **kw)
    b = ua.simulate(plants, ctrl, x0, lanes=1, **kw)
    da, db = _compare(a, b, ("final_theta_hat_norm",), rtol=1e-3)
    assert list(da["settled"]) == list(db["settled"])
    assert da["settled"].sum() >= 3  # the comparison is about runs that settle
    tol = 2 * kw["dt"]
    for d in (1e-15, -1e-15, 2e-15, -2e-15, 3e-15, -3e-15, 5e-15, -5e-15):
        dc = ua.simulate(plants, ctrl, x0 * (1 + d), lanes=1, **kw).to_pandas()
        assert list(dc["settled"]) == list(db["settled"])
        for c in ("settling_time_s", "divergence_time_s"):
            diff = np.abs(dc[c] - db[c]).to_numpy()
            tol = max(tol, float(np.nanmax(diff, initial=0.0)))
    np.testing.assert_allclose(da["settling_time_s"], db["settling_time_s"], rtol=0, atol=tol)
    np.testing.assert_allclose(da["divergence_time_s"], db["divergence_time_s"], rtol=0,
                               atol=tol)
    assert tol <= CROSS_PATH["time_steps"] * kw["dt"]  # the documented bound covers it
    for i in range(len(plants)):
        verdict = compare_across_paths(a.row(i), b.row(i), kw["dt"])
        assert all(ok for ok, _ in verdict.values()), (i, verdict)


@needs_lanes
def test_a_run_alone_in_its_lanes_repeats_its_batch_row_bit_for_bit(bench_loop):
    plants, ctrl, x0 = bench_loop
    batch = ua.simulate(plants, ctrl, x0, t_final=1.0, dt=1e-4, lanes=W).to_pandas()
    i = W + 2  # a run in the second block, third lane
    alone = ua.simulate(plants[i], ctrl, x0, t_final=1.0, dt=1e-4, lanes=W).to_pandas()
    for c in METRICS + ("settling_time_s",):
        x, y = batch[c].iloc[i], alone[c].iloc[0]
        assert (np.isnan(x) and np.isnan(y)) or x == y, c


@pytest.mark.slow  # two kernels compiled afresh: about a minute
@pytest.mark.skipif(4 not in L.lane_support().widths, reason="no 4-wide (AVX2) vector math")
@pytest.mark.parametrize("combo", ["bench", "pendulum"])
def test_the_avx2_path_gives_the_same_bits_in_blocks_of_one_or_two_vectors(
        combo, monkeypatch, tmp_path, bench_loop, qube, qube_entry, tuned):
    """The AVX2 path runs blocks of two 4-wide vectors (L.BLOCK_VECTORS): every lane
    computes the same operations as in a block of one vector, so trajectories, inputs and
    metrics are equal bit for bit; the bench loop's 11 runs are blocks 8 + 3 against
    4 + 4 + 3, the pendulum combination (estimator of a, saturation, delayed hold, pulses)
    a half-filled block against a full one. Both kernels are compiled here, in a fresh
    cache: a kernel loaded from the cache may differ from a freshly compiled one in the last
    bits (docs/numerics.md), which the pendulum's hold amplifies."""
    monkeypatch.setenv("UNDERACT_CACHE_DIR", str(tmp_path))
    if combo == "bench":
        plants, ctrl, x0 = bench_loop
        kw = {}
    else:
        plants, ctrl, x0, kw = _pendulum_combo(qube, qube_entry, tuned)
    kw |= dict(t_final=0.6, dt=1e-4, save_every=10, lanes=4)
    out = {}
    for v in (1, 2):
        monkeypatch.setitem(L.BLOCK_VECTORS, 4, v)
        out[v] = ua.simulate(plants, ctrl, x0, **kw)
    assert out[1].info["lanes"] == out[2].info["lanes"] == 4
    assert out[1].info["lane_kernel"] != out[2].info["lane_kernel"]
    for i in range(len(plants)):
        a, b = out[1].run(i), out[2].run(i)
        assert np.array_equal(a.t, b.t) and np.array_equal(a.x, b.x), i
        assert np.array_equal(a.u, b.u), i
    da, db = out[1].to_pandas(), out[2].to_pandas()
    num = [c for c in da.columns if da[c].dtype.kind == "f"]
    assert len(num) > 5
    np.testing.assert_array_equal(da[num].to_numpy(), db[num].to_numpy())


def _pendulum_combo(qube, qube_entry, tuned):
    """The adaptive law with the estimator of a, a saturation, a delayed hold, pulses."""
    plants = random_plants(qube, W, spread=0.1, seed=5)
    rng = np.random.default_rng(1)
    x0 = np.column_stack([rng.uniform(-0.2, 0.2, W), np.zeros(W), rng.uniform(-0.2, 0.2, W),
                          np.zeros(W)])
    dist = [GaussianPulses(((0.002 * (i % 3), 0.05, 0.01),)) for i in range(W)]
    elements = (Saturation(0.3), ZeroOrderHold(2e-4, delay=1))
    return plants, tuned, x0, dict(elements=elements, disturbance=dist)


def _cart_combo():
    e = ua.plant_entry("cart-pole")
    nominal = e.params()
    plants = random_plants(nominal, W, spread=0.1, seed=2)
    ctrl = SlidingModeController(nominal)
    x0 = np.tile(np.asarray(e.scenario("near-upright").x0, float), (W, 1))
    x0[:, 2] *= np.linspace(0.5, 1.5, W)
    dist = [SineDisturbance(0.01 * i, 3.0) for i in range(W)]
    return plants, ctrl, x0, dict(elements=(FirstOrderLag(0.002),), disturbance=dist)


def _wheel_hardware_combo():
    """The realistic loop of a lab: noisy encoders (lane by lane), hold, DC motor."""
    from underact.analysis.hardware import realistic_loop

    loop = realistic_loop("qube-servo-2", rate=500.0, noise_std=(1e-3, 1e-3), seed=4)
    e = ua.plant_entry("qube-servo-2")
    ctrl = LQRController(e.params())
    x0 = np.tile(np.asarray(e.scenario("near-upright").x0, float), (W, 1))
    x0[:, 2] *= np.linspace(0.5, 1.5, W)
    sensors = [type(loop.sensor)(period=loop.sensor.period,
                                 resolution=loop.sensor.resolution,
                                 velocity_bandwidth=loop.sensor.velocity_bandwidth,
                                 noise_std=(1e-3, 1e-3), seed=i) for i in range(W)]
    return [loop.true_plant], ctrl, x0, dict(sensor=sensors, elements=loop.elements)


@needs_lanes
@pytest.mark.slow  # a kernel per path and combination, 15-26 s each: .ci/run, under every path
@pytest.mark.parametrize("combo", ["pendulum", "cart", "hardware"])
def test_every_part_runs_in_lanes_with_the_scalar_results(combo, qube, qube_entry, tuned):
    if combo == "pendulum":
        plants, ctrl, x0, kw = _pendulum_combo(qube, qube_entry, tuned)
    elif combo == "cart":
        plants, ctrl, x0, kw = _cart_combo()
    else:
        plants, ctrl, x0, kw = _wheel_hardware_combo()
    a = ua.simulate(plants, ctrl, x0, t_final=0.2, dt=1e-4, lanes=W, **kw)
    b = ua.simulate(plants, ctrl, x0, t_final=0.2, dt=1e-4, lanes=1, **kw)
    assert a.info["lanes"] == W and a.info["scalar_reruns"] == 0
    cols = [c for c in a.to_pandas().columns if c.startswith((
        "peak_abs_u", "control_energy", "ise_", "saturated_fraction", "residual_"))]
    _compare(a, b, cols)
    if combo == "hardware":  # the noise generator's integer hash runs lane by lane
        assert any("lab" in f for f in a.info["lane_fallbacks"])
    else:
        assert a.info["lane_fallbacks"] == []


class _PaddedPulses(GaussianPulses):
    """Pulses packed into a fixed number of slots: runs with different counts share a
    batch, and the hook's loop bound (the count) differs between lanes."""

    def packed(self) -> np.ndarray:
        p = super().packed()
        return np.concatenate([p, np.zeros(1 + 3 * 3 - p.size)])


@needs_lanes
def test_the_open_loop_runs_in_lanes(qube):
    """No controller: every input of the loop is the constant 0."""
    plants = random_plants(qube, W, spread=0.2, seed=4)
    x0 = [0.0, 0.0, 0.3, 0.0]
    a = ua.simulate(plants, None, x0, t_final=0.5, lanes=W, save_every=100)
    b = ua.simulate(plants, None, x0, t_final=0.5, lanes=1, save_every=100)
    assert a.info["lanes"] == W
    _compare(a, b, ("ise_theta", "ise_phi", "residual_phi"))
    for i in range(W):
        np.testing.assert_allclose(a.run(i).x, b.run(i).x, rtol=1e-9, atol=1e-12)


@needs_lanes
@pytest.mark.slow  # six kernels, 13-17 s: .ci/run, under every path
def test_kernels_built_one_after_another_keep_their_own_parts(qube, tuned):
    """Lane functions are shared between kernels in a process: a kernel built after another
    one was collected must not get the other's right-hand side or observers."""
    import gc

    e = ua.plant_entry("cart-pole")
    for plant, ctrl, x0 in ((qube, tuned, [0.0, 0.0, 0.1, 0.0]),
                            (e.params(), LQRController(e.params()), [0.0, 0.0, 0.1, 0.0]),
                            (qube, LQRController(qube), [0.0, 0.0, 0.1, 0.0])):
        gc.collect()
        plants = random_plants(plant, W, spread=0.1, seed=9)
        a = ua.simulate(plants, ctrl, x0, t_final=0.05, lanes=W)
        b = ua.simulate(plants, ctrl, x0, t_final=0.05, lanes=1)
        _compare(a, b, ("peak_abs_u", "control_energy"))


@needs_lanes
@pytest.mark.slow  # two kernels, 17 s: .ci/run, under every path
def test_a_block_whose_loop_bounds_differ_runs_on_the_scalar_path(qube, tuned):
    plants = random_plants(qube, W, spread=0.1, seed=8)
    dist = [_PaddedPulses(tuple((0.003, 0.02 * (k + 1), 0.01) for k in range(1 + i % 3)))
            for i in range(W)]
    x0 = np.array([0.0, 0.0, 0.1, 0.0])
    a = ua.simulate(plants, tuned, x0, disturbance=dist, t_final=0.1, lanes=W)
    b = ua.simulate(plants, tuned, x0, disturbance=dist, t_final=0.1, lanes=1)
    assert a.info["scalar_reruns"] == W
    da, db = a.to_pandas(), b.to_pandas()
    for c in METRICS:  # the rerun is the scalar path itself: bit for bit
        assert list(da[c]) == list(db[c])


def test_without_a_vector_library_the_scalar_path_runs_and_says_so_once(monkeypatch, qube, tuned):
    monkeypatch.setattr(L, "_SUPPORT", L.LaneSupport(1, "no libmvec in this test"))
    monkeypatch.setattr(S, "_SAID", set())
    plants = random_plants(qube, W, seed=1)
    x0 = np.array([0.0, 0.0, 0.1, 0.0])
    with pytest.warns(RuntimeWarning, match="scalar path.*no libmvec in this test"):
        t = ua.simulate(plants, tuned, x0, t_final=0.01)
    assert t.info["lanes"] == 1
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once, not again
        ua.simulate(plants, tuned, x0, t_final=0.01)
    with pytest.raises(ConfigError, match="lanes: 8 runs per vector is not available here"):
        ua.simulate(plants, tuned, x0, t_final=0.01, lanes=8)


def test_lanes_argument_is_checked(qube, tuned):
    for bad in (0, 3, 16, True, "8"):
        with pytest.raises(ConfigError, match="lanes: must be None"):
            ua.simulate(qube, tuned, [0.0, 0.0, 0.1, 0.0], t_final=0.01, lanes=bad)


@needs_lanes
def test_the_generated_code_run_as_python_gives_the_compiled_lanes(bench_loop):
    """The lane kernel's source executed with numpy operations (opcount.py) against the
    compiled intrinsics: two implementations of every V_ operation."""
    from underact.simulation.opcount import count_operations

    plants, ctrl, x0 = bench_loop
    kw = dict(t_final=10e-4, dt=1e-4, lanes=W, save_every=1)
    with count_operations() as c:
        a = ua.simulate(plants[:W], ctrl, x0, **kw)
    b = ua.simulate(plants[:W], ctrl, x0, **kw)
    for i in range(W):
        np.testing.assert_allclose(a.run(i).x, b.run(i).x, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(a.run(i).u, b.run(i).u, rtol=1e-13, atol=1e-15)
    assert c.block_steps == 10 and c.flops > 0
    # per run and step: the RBF's 3 x 4 Gaussians in each of the 4 evaluations, at least
    assert c.math_calls["exp"] / (W * 10) >= 48


@pytest.mark.slow  # run by .ci/run after the default tests
@pytest.mark.skipif(4 not in L.lane_support().widths, reason="no 4-wide (AVX2) vector math")
def test_four_lanes_give_the_scalar_results(bench_loop):
    """The AVX2 variants of libmvec (a machine without AVX-512 runs these)."""
    plants, ctrl, x0 = bench_loop
    kw = dict(t_final=0.09, dt=1e-4)
    a = ua.simulate(plants, ctrl, x0, lanes=4, **kw)
    b = ua.simulate(plants, ctrl, x0, lanes=1, **kw)
    assert a.info["lanes"] == 4
    _compare(a, b, METRICS)
