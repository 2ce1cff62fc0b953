"""The vectorizer on its own: small scalar hooks with the constructs the parts use (branches
on a varying condition, nested and with early returns, loops with uniform bounds, conditional
expressions, and/or, unary minus, squares, augmented assignment, a call of another hook), each
rewritten by :class:`LaneModule` and run on W lanes at once against the scalar hook run lane
by lane. A mistake in the rewriting shows here by name, not as a closed loop's drift."""

import math

import numba
import numpy as np
import pytest

from underact.parts import hook
from underact.simulation.lanes import lane_ops, lane_support
from underact.simulation.vectorize import LaneModule

WIDTHS = [pytest.param(w, id=f"lanes{w}") for w in lane_support().widths]
pytestmark = [pytest.mark.engine_path,
              pytest.mark.skipif(not WIDTHS, reason=f"no lane path here: "
                                                    f"{lane_support().reason}")]


@hook
def branches(x, y):
    if x < y:
        r = x * 2.0
    else:
        r = -y
    if r > 1.0:
        if x > 0.0:
            r = r - 1.0
        else:
            r += 0.5
    return r


@hook
def early_returns(x, y):
    if x > 1.0:
        return x * x
    if y < -0.5 and x < 0.0:
        return -1.0
    if x == y or y > 2.0:
        return 7.0
    return x + y


@hook
def loop_and_ifexp(x, y):
    acc = 0.0
    for k in range(4):
        acc += (x if k % 2 == 0 else y) * (k + 1)
        if acc > 3.0:
            acc = acc - x**2
    return acc if not (acc < 0.0) else -acc


@hook
def calls_another(x, y):
    return branches(y, x) + math.exp(-abs(x)) * early_returns(x, y)


@hook
def returns_in_a_loop(x, y):
    s = 0.0
    for k in range(5):
        s += x
        if s > y:
            return s + k
    return -s


HOOKS = [branches, early_returns, loop_and_ifexp, calls_another, returns_in_a_loop]


def _lane_runner(width, fn):
    ops = lane_ops(width)
    load, store, mbc = ops["load"], ops["mstore"], ops["mbc"]

    @numba.njit
    def run(x, y, out, nu):
        for r in range(x.shape[0]):
            store(out, r, fn(load(x, r), load(y, r), mbc(True), nu), True)
    return run


def _inputs(width):
    rng = np.random.default_rng(7)
    pts = np.concatenate([rng.uniform(-3, 3, size=(200, 2)),
                          [[1.0, 1.0], [0.0, 0.0], [-1.0, -0.6], [1.0, 2.5], [2.0, 2.0],
                           [-0.2, -0.2], [3.0, -3.0], [1.5, 1.5]]])
    n = (len(pts) // width) * width
    x = np.ascontiguousarray(pts[:n, 0].reshape(-1, width))
    y = np.ascontiguousarray(pts[:n, 1].reshape(-1, width))
    return x, y


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("h", HOOKS, ids=lambda h: h.__name__)
def test_the_lane_version_equals_the_scalar_hook_lane_by_lane(width, h):
    mod = LaneModule(width)
    name, ret = mod.function(h, ("v", "v"))
    assert ret == "v" and mod.fallbacks == []  # rewritten, not run lane by lane
    x, y = _inputs(width)
    out = np.full_like(x, np.nan)
    nu = np.zeros(1)
    _lane_runner(width, mod.globals[name])(x, y, out, nu)
    want = np.vectorize(h)(x, y)
    np.testing.assert_allclose(out, want, rtol=1e-15, atol=1e-15)
    assert nu[0] == 0.0  # every bound here is uniform


@pytest.mark.parametrize("width", WIDTHS)
def test_a_masked_call_leaves_the_inactive_lanes_alone(width):
    """Called under a mask, a branch assigns and returns only in the mask's lanes."""
    mod = LaneModule(width)
    name, _ = mod.function(early_returns, ("v", "v"))
    fn = mod.globals[name]
    ops = lane_ops(width)
    load, store, tomask = ops["load"], ops["mstore"], ops["tomask"]

    @numba.njit
    def run(x, y, m, out, nu):
        for r in range(x.shape[0]):
            store(out, r, fn(load(x, r), load(y, r), tomask(load(m, r)), nu), tomask(load(m, r)))
    x, y = _inputs(width)
    m = np.ascontiguousarray((np.arange(x.size).reshape(x.shape) % 3 != 0).astype(float))
    out = np.full_like(x, -99.0)
    run(x, y, m, out, np.zeros(1))
    want = np.where(m > 0, np.vectorize(early_returns)(x, y), -99.0)
    np.testing.assert_allclose(out, want, rtol=1e-15, atol=1e-15)


# --- loop bounds that differ between lanes, and the fallbacks ------------------------------------
@hook
def varying_bound(x, y):
    s = 0.0
    for k in range(int(y)):  # y differs between runs: the bound is the first lane's
        s += x * (k + 1)
    return s


@pytest.mark.parametrize("width", WIDTHS)
def test_a_loop_bound_that_differs_between_lanes_flags_the_block(width):
    """A bound read from a varying value takes the first lane's value: right when every
    lane agrees (the flag stays 0), flagged for the scalar path when one differs."""
    mod = LaneModule(width)
    name, _ = mod.function(varying_bound, ("v", "v"))
    run = _lane_runner(width, mod.globals[name])
    x = np.ascontiguousarray(np.linspace(-1.0, 1.0, 3 * width).reshape(3, width))
    same = np.full_like(x, 3.0)
    out, nu = np.full_like(x, np.nan), np.zeros(1)
    run(x, same, out, nu)
    assert nu[0] == 0.0
    np.testing.assert_allclose(out, np.vectorize(varying_bound)(x, same), rtol=1e-15)
    differ = same.copy()
    differ[1, width - 1] = 5.0  # one lane of one row wants two more iterations
    out, nu = np.full_like(x, np.nan), np.zeros(1)
    run(x, differ, out, nu)
    assert nu[0] != 0.0  # the block must run again on the scalar path
    np.testing.assert_allclose(out[0], np.vectorize(varying_bound)(x[0], differ[0]),
                               rtol=1e-15)  # rows whose lanes agree are right regardless


@hook
def while_varying(x, y):
    n = 0.0
    while x < y:  # a while on a varying condition: not rewritten
        x = x + 0.75
        n += 1.0
    return n


@hook
def bit_and(x, y):
    return float(int(abs(x) * 8.0) & 5) + y  # integer bit operations: not rewritten


@hook
def calls_while(x, y):
    return while_varying(x, y) * 2.0 - x


@hook
def calls_bits(x, y):
    return bit_and(x, y) + math.exp(-x * x)


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("callee, caller, construct", [
    (while_varying, calls_while, "while on a varying condition"),
    (bit_and, calls_bits, "operator BitAnd"),
], ids=["while", "bit-and"])
def test_each_fallback_runs_lane_by_lane_and_is_named(width, callee, caller, construct):
    """A hook the vectorizer cannot rewrite is refused by name on its own, and called from a
    vectorized hook it runs lane by lane on each run's column, with the scalar result."""
    from underact.simulation.vectorize import Unsupported

    with pytest.raises(Unsupported, match=construct):
        LaneModule(width).function(callee, ("v", "v"))
    mod = LaneModule(width)
    name, _ = mod.function(caller, ("v", "v"))
    assert len(mod.fallbacks) == 1 and construct in mod.fallbacks[0]
    assert callee.py_func.__name__ in mod.fallbacks[0]
    x, y = _inputs(width)
    out, nu = np.full_like(x, np.nan), np.zeros(1)
    _lane_runner(width, mod.globals[name])(x, y, out, nu)
    np.testing.assert_allclose(out, np.vectorize(caller)(x, y), rtol=1e-15, atol=1e-15)
    assert nu[0] == 0.0
