"""The stepper of the environments and software-in-the-loop runs on the lane path against its
scalar path: rows at their own steps, rows that start, end or sit out a call, a failing
row, a block whose rows differ in a loop bound; and which parts it may step in lanes."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

import underact as ua
from underact.disturbances.sine import SineDisturbance
from underact.elements.base import no_sample
from underact.elements.dc_motor import DCMotor
from underact.elements.external_input import ExternalInput
from underact.elements.zero_order_hold import ZeroOrderHold
from underact.errors import ConfigError
from underact.parts import Hooks, hook
from underact.registry import plant_for
from underact.simulation import lanes as L
from underact.simulation.loop import META_DIV_TIME, META_N_SAVED, META_STATUS, META_STEPS, META_U_PREV
from underact.simulation.stepper import ExternalStepper, reads_time

pytestmark = pytest.mark.engine_path  # .ci/run runs this module under every path the CPU has

LANE_PATHS = [pytest.param(w, id=f"lanes{w}") for w in L.lane_support().widths]
needs_lanes = pytest.mark.skipif(not L.lane_support().available,
                                 reason=f"no lane path here: {L.lane_support().reason}")
N, N_SUB, DT = 13, 20, 1e-4  # 13 rows: blocks with idle lanes on every width


def _qube_stepper(lanes, elements=()):
    entry = ua.plant_entry("qube-servo-2")
    plant = plant_for(entry.params())
    motor = [DCMotor(entry.motor, compensate_emf=False)] if "motor" in elements else []
    return plant, ExternalStepper(plant, [*motor, *(e for e in elements if e != "motor")], N,
                                  DT, lanes=lanes)


def _episode(eng, plant, seed: int):
    """Rows stepped over 60 calls with random inputs: some sit a call out, some start again
    (their own step back to 0), one fails in its first step after a restart; returns what
    each call left."""
    rng = np.random.default_rng(seed)
    k = np.zeros(N, np.int64)
    for i in range(N):
        eng.reset(i, rng.uniform(-0.2, 0.2, 4), plant.packed())
    seen = []
    for call in range(60):
        live = rng.random(N) > 0.2 if call else np.ones(N, bool)
        idx = np.flatnonzero(live)
        eng.step(idx, rng.uniform(-3.0, 3.0, idx.size), k[idx] * N_SUB, N_SUB)
        k[idx] += 1
        if call % 9 == 4:  # rows back to their first step
            for i in rng.choice([r for r in range(N) if r not in (5, 7)], 3, replace=False):
                eng.reset(int(i), rng.uniform(-0.2, 0.2, 4), plant.packed())
                k[i] = 0
        if call == 30:  # a row whose next step overflows (finite, but too fast)
            eng.reset(5, np.array([0.0, 1e300, 0.1, 1e300]), plant.packed())
            k[5] = 0
        if call == 40:  # the same later in a run: its failure at its own time
            eng.X[7] = [0.0, 1e300, 0.1, 1e300]
        seen.append((eng.X.copy(), eng.META.copy(), eng.out_t.copy()))
    return seen


@needs_lanes
@pytest.mark.parametrize("width", LANE_PATHS)
@pytest.mark.parametrize("elements", [pytest.param((), id="input"),
                                      pytest.param(("motor",), id="motor",
                                                   marks=pytest.mark.slow)])  # 2 kernels, 30 s
def test_the_lane_stepper_gives_the_scalar_steppers_rows(width, elements):
    plant, lanes = _qube_stepper(width, elements)
    _, scalar = _qube_stepper(1, elements)
    assert (lanes.width, scalar.width) == (width, 1)
    a, b = _episode(lanes, plant, 3), _episode(scalar, plant, 3)
    for (xa, ma, ta), (xb, mb, tb) in zip(a, b, strict=True):
        # libmvec's sine and cosine against libm's: round-off, over at most 0.12 s
        np.testing.assert_allclose(xa, xb, rtol=1e-9, atol=1e-12)
        for col in (META_STATUS, META_STEPS, META_N_SAVED, META_DIV_TIME):  # each row's own
            np.testing.assert_array_equal(ma[:, col], mb[:, col])
        np.testing.assert_allclose(ma[:, META_U_PREV], mb[:, META_U_PREV], rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(ta, tb)
    meta = a[-1][1]
    assert meta[5, META_STATUS] != 0 and meta[7, META_STATUS] != 0  # both failed ...
    assert meta[7, META_DIV_TIME] > meta[5, META_DIV_TIME] > 0  # ... each at its own time
    assert lanes.scalar_reruns == 0
    np.testing.assert_array_equal(a[-1][0][7, [1, 3]], [1e300, 1e300])  # the last good state


@hook
def _wobble_apply(t, u, x, c, d, p, dc):
    s = 0.0
    for _ in range(int(abs(x[0]) * 10.0) % 3):
        s += 1e-3
    return u + s, 0.0


@dataclass(frozen=True)
class _Wobble:
    """An element whose hook loops as many times as the plant's arm angle says (0-2): rows
    with different angles differ in the loop's bound."""

    hooks = Hooks("element", {"sample": no_sample, "apply": _wobble_apply})
    kind = "test-wobble"
    n_continuous = 0
    n_discrete = 0

    def packed(self, *, dt):
        return np.zeros(0)

    def initial_discrete(self):
        return np.zeros(0)


@needs_lanes
@pytest.mark.parametrize("width", LANE_PATHS)
def test_a_block_whose_rows_differ_in_a_loop_bound_steps_on_the_scalar_path(width):
    plant, lanes = _qube_stepper(width, (_Wobble(),))
    _, scalar = _qube_stepper(1, (_Wobble(),))
    for eng in (lanes, scalar):
        for i in range(N):
            eng.reset(i, np.array([0.1 * i, 0.0, 0.05, 0.0]), plant.packed())
        for r in range(3):
            eng.step(np.arange(N), np.full(N, 0.5), np.full(N, r * N_SUB), N_SUB)
    assert lanes.scalar_reruns == 3 * -(-N // lanes.block)  # every block, every call
    np.testing.assert_array_equal(lanes.X, scalar.X)  # the scalar path itself: bit for bit
    np.testing.assert_array_equal(lanes.META, scalar.META)


def test_which_parts_read_the_time():
    for name in ("qube-servo-2", "cart-pole", "inertia-wheel"):
        assert not reads_time(type(plant_for(ua.plant_params(name))).hooks), name
    assert not reads_time(ExternalInput.hooks) and not reads_time(DCMotor.hooks)
    assert not reads_time(_Wobble.hooks)
    assert reads_time(ZeroOrderHold.hooks)  # its sample reads k
    assert reads_time(SineDisturbance.hooks)  # its force reads t

    @hook
    def rhs(time, x, u, fd, p, dx):  # another name for t, passed on
        dx[0] = math.sin(time)

    assert reads_time(Hooks("plant", {"rhs": rhs}))


def test_a_part_that_reads_the_time_keeps_the_stepper_scalar():
    plant = plant_for(ua.plant_params("qube-servo-2"))
    hold = ZeroOrderHold(period=2e-4)
    assert ExternalStepper(plant, [hold], 64, DT).width == 1  # automatic: the scalar path
    if L.lane_support().available:
        with pytest.raises(ConfigError, match="lanes: .*reads the step or the time"):
            ExternalStepper(plant, [hold], 64, DT, lanes=L.lane_support().width)
    with pytest.raises(ConfigError, match="lanes: must be None"):
        ExternalStepper(plant, [], 64, DT, lanes=3)
