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


# --- per-run rows: what the run loop writes (its samples at an index of each run's own) ----------
@hook
def saves_per_run(x, out, meta, n):
    """Saves x[0] (k + 1) at a sample count of the run's own, every other step or while
    negative, and stops (a return inside the loop) once past the run's limit meta[1]."""
    n_saved = int(meta[0])
    for k in range(n):
        v = x[0] * (k + 1)
        if v > meta[1]:
            meta[2] = k
            meta[0] = n_saved
            return
        out[n_saved, 0] = v
        out[n_saved, 1] = -v if n_saved == 0 or out[n_saved - 1, 0] != v else 0.0
        if k % 2 == 0 or v < 0.0:
            n_saved += 1
    meta[0] = n_saved
    meta[2] = n


@pytest.mark.parametrize("width", WIDTHS)
def test_per_run_rows_are_written_at_each_runs_own_index(width):
    """A per-run row (kind R: a run's row of a table by run) is read and written at an index
    that differs between lanes, each lane in its own row; a run that returns inside the loop
    stops writing there. The lane version equals the scalar function run by run, including
    a block where every lane returns early (the loop then ends) and a partial last block."""
    mod = LaneModule(width)
    name, _ = mod.function(saves_per_run, ("a", "r", "r", "ui"))
    assert mod.fallbacks == []
    fn = mod.globals[name]
    ops = lane_ops(width)
    mbc, minsert = ops["mbc"], ops["minsert"]

    @numba.njit
    def run_lanes(XL, OUT, META, n, B, nu):
        for blk in range(XL.shape[0]):
            b0 = blk * width
            nb = min(width, B - b0)
            m = mbc(False)
            for lane in range(nb):
                m = minsert(m, lane, True)
            fn(XL[blk], OUT[b0:b0 + nb], META[b0:b0 + nb], n, m, nu)

    rng = np.random.default_rng(3)
    B, n = 3 * width + 1, 12  # a last block of one run
    x = rng.uniform(-1.0, 1.0, size=B)
    x[:width] = 5.0  # the first block: every run stops at once
    meta = np.zeros((B, 3))
    meta[:, 1] = rng.uniform(0.5, 6.0, size=B)
    want_out, want_meta = np.zeros((B, n + 1, 2)), meta.copy()
    for b in range(B):
        saves_per_run(x[b:b + 1], want_out[b], want_meta[b], n)
    n_blk = -(-B // width)
    XL = np.zeros((n_blk, 1, width))
    XL.reshape(n_blk, width)[:, :].flat[:B] = x
    out, got_meta, nu = np.zeros((B, n + 1, 2)), meta.copy(), np.zeros(1)
    run_lanes(XL, out, got_meta, n, B, nu)
    np.testing.assert_array_equal(got_meta, want_meta)
    np.testing.assert_array_equal(out, want_out)
    assert len(set(want_meta[:, 0])) > 2 and nu[0] == 0.0  # the indices did differ


@hook
def fills_work(x, w):
    w[0] = x[0] * 2.0  # outside any varying branch
    if x[0] > 0.0:
        w[1] = 1.0  # under one


@pytest.mark.parametrize("width", WIDTHS)
def test_a_work_array_is_stored_in_every_lane_outside_varying_branches(width):
    """Named as a work array, a lane array is stored in every lane outside a varying branch
    (even a lane the call's mask leaves out: nothing reads it there) and under the branch's
    mask inside one; not named, both stores keep to the mask."""
    ops = lane_ops(width)
    minsert, mbc = ops["minsert"], ops["mbc"]
    x = np.ascontiguousarray(np.linspace(-1.0, 1.0, width).reshape(1, width))
    for work, first_lane_written in (((), False), (("w",), True)):
        mod = LaneModule(width)
        name, _ = mod.function(fills_work, ("a", "a"), work=work)
        fn = mod.globals[name]

        @numba.njit
        def run(x, w, nu, fn=fn):
            m = mbc(True)
            m = minsert(m, 0, False)  # lane 0 is left out
            fn(x, w, m, nu)

        w = np.full((2, width), -7.0)
        run(x, w, np.zeros(1))
        assert bool(w[0, 0] == 2.0 * x[0, 0]) == first_lane_written
        np.testing.assert_array_equal(w[0, 1:], 2.0 * x[0, 1:])
        np.testing.assert_array_equal(w[1], np.where((x[0] > 0) & (np.arange(width) > 0),
                                                     1.0, -7.0))
