"""The lane operations on their own: each V_ intrinsic of ``simulation/lanes.py`` against
numpy's elementwise definition, lane by lane, on values where the definitions part (ties,
signed zeros, nan, inf), at every lane width this CPU runs. The closed-loop tests see an
operation only where a part uses it; a tie in ``le`` or a nan in ``ne`` shows here."""

import math

import numba
import numpy as np
import pytest

from underact.simulation.lanes import MATH_FUNCTIONS, _build_ops, lane_ops, lane_support


class Block(int):
    """Runs per block (an int, for the arrays' shapes) of ``vectors`` vectors of ``lanes``
    runs: every operation is checked on one vector and on the AVX2 path's block of two."""

    def __new__(cls, lanes: int, vectors: int):
        b = super().__new__(cls, lanes * vectors)
        b.lanes, b.vectors = lanes, vectors
        return b


def block_ops(b: Block) -> dict:
    return lane_ops(b.lanes, b.vectors)


WIDTHS = [pytest.param(Block(w, v), id=f"lanes{w}" + (f"x{v}" if v > 1 else ""))
          for w in lane_support().widths for v in (1, 2)]
pytestmark = [pytest.mark.engine_path,
              pytest.mark.skipif(not WIDTHS, reason=f"no lane path here: "
                                                    f"{lane_support().reason}")]
NAN, INF = math.nan, math.inf
# pairs (x, y) laid out lane by lane over several rows: ties, signs, zeros, nan, inf
PAIRS = [(1.0, 1.0), (2.0, 3.0), (3.0, 2.0), (-0.0, 0.0), (NAN, 1.0), (1.0, NAN), (INF, INF),
         (-INF, 5.0), (-3.5, -3.5), (0.25, -7.0), (NAN, NAN), (1e-300, 1e300), (-2.0, 0.5),
         (7.0, -0.0), (0.0, 0.0), (-1.5, -2.5)]


def rows(width):
    x = np.array([p[0] for p in PAIRS]).reshape(-1, width)
    y = np.array([p[1] for p in PAIRS]).reshape(-1, width)
    return np.ascontiguousarray(x), np.ascontiguousarray(y)


def run2(width, op, to_float=False):
    """op on the rows of x and y, stored lane by lane (masks as 1.0 / 0.0)."""
    ops = block_ops(width)
    load, store, tofloat = ops["load"], ops["mstore"], ops["tofloat"]
    if to_float:
        @numba.njit
        def k(x, y, out):
            for r in range(x.shape[0]):
                store(out, r, tofloat(op(load(x, r), load(y, r))), True)
    else:
        @numba.njit
        def k(x, y, out):
            for r in range(x.shape[0]):
                store(out, r, op(load(x, r), load(y, r)), True)
    x, y = rows(width)
    out = np.full_like(x, -123.0)
    k(x, y, out)
    return x, y, out


def run1(width, op, to_float=False):
    ops = block_ops(width)
    load, store, tofloat = ops["load"], ops["mstore"], ops["tofloat"]
    if to_float:
        @numba.njit
        def k(x, out):
            for r in range(x.shape[0]):
                store(out, r, tofloat(op(load(x, r))), True)
    else:
        @numba.njit
        def k(x, out):
            for r in range(x.shape[0]):
                store(out, r, op(load(x, r)), True)
    x, _ = rows(width)
    out = np.full_like(x, -123.0)
    k(x, out)
    return x, out


BINARY = {"add": np.add, "sub": np.subtract, "mul": np.multiply,
          "div": lambda x, y: np.divide(x, y, where=True),
          # Python's min(x, y) and max(x, y): y only where it compares strictly beyond x
          "min": lambda x, y: np.where(y < x, y, x), "max": lambda x, y: np.where(y > x, y, x)}
COMPARE = {"lt": np.less, "le": np.less_equal, "gt": np.greater, "ge": np.greater_equal,
           "eq": np.equal, "ne": np.not_equal}  # numpy's, as Python's: nan != nan is True
UNARY = {"neg": np.negative, "abs": np.abs, "sqrt": np.sqrt, "floor": np.floor,
         "ceil": np.ceil, "trunc": np.trunc}


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("name", list(BINARY))
def test_arithmetic(width, name):
    x, y, out = run2(width, block_ops(width)[name])
    with np.errstate(all="ignore"):
        want = BINARY[name](x, y)
    # fast-math 'arcp' may turn x / y into x * (1 / y): one rounding more
    np.testing.assert_allclose(out, want, rtol=2.3e-16 if name == "div" else 0, atol=0)


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("name", list(COMPARE))
def test_comparisons(width, name):
    x, y, out = run2(width, block_ops(width)[name], to_float=True)
    np.testing.assert_array_equal(out, COMPARE[name](x, y).astype(float))


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("name", list(UNARY))
def test_unary(width, name):
    x, out = run1(width, block_ops(width)[name])
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal(out, UNARY[name](x))


@pytest.mark.parametrize("width", WIDTHS)
def test_isfinite_and_truth(width):
    ops = block_ops(width)
    x, out = run1(width, ops["isfinite"], to_float=True)
    np.testing.assert_array_equal(out, np.isfinite(x).astype(float))
    x, out = run1(width, ops["tomask"], to_float=True)  # Python's bool(x): nan is true
    np.testing.assert_array_equal(out, (x != 0).astype(float))


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("name", sorted(MATH_FUNCTIONS))
def test_vector_math_against_numpy(width, name):
    """libmvec (or the lane-by-lane fallback) against numpy, within a few ulp; nan where
    numpy gives nan, the same infinities."""
    ref = {"pow": np.power, "atan2": np.arctan2, "hypot": np.hypot, "atanh": np.arctanh,
           "asinh": np.arcsinh, "acosh": np.arccosh, "atan": np.arctan, "asin": np.arcsin,
           "acos": np.arccos}.get(name, getattr(np, name, None))
    ops = block_ops(width)
    op, load, store = ops[name], ops["load"], ops["mstore"]
    xs = np.linspace(-0.95, 0.95, 4 * width).reshape(-1, width)
    if name in ("log", "log2", "log10", "acosh"):
        xs = np.abs(xs) * 10 + 1.0
    elif name in ("log1p", "pow"):  # pow of a positive base: its use in the law
        xs = np.abs(xs) + 0.05
    xs = np.ascontiguousarray(xs)
    ys = np.ascontiguousarray(np.linspace(-3.0, 3.0, xs.size).reshape(xs.shape))
    out = np.empty_like(xs)
    if MATH_FUNCTIONS[name] == 2:
        @numba.njit
        def k2(a, b, o):
            for r in range(a.shape[0]):
                store(o, r, op(load(a, r), load(b, r)), True)
        k2(xs, ys, out)
        want = ref(xs, ys)
    else:
        @numba.njit
        def k1(a, o):
            for r in range(a.shape[0]):
                store(o, r, op(load(a, r)), True)
        k1(xs, out)
        want = ref(xs)
    np.testing.assert_allclose(out, want, rtol=4e-15, atol=1e-300)


@pytest.mark.parametrize("width", WIDTHS)
def test_atanh_over_its_whole_domain(width):
    """atanh on the lanes (log1p of 2|x|/(1 - |x|) where libmvec has log1p) against numpy
    over (-1, 1), within 3 ulp of the value even next to -1 and 1 (where the normal form's
    artanh(sin q_u) goes as q_u nears pi/2) and for tiny x; atanh(+-1) = +-inf, nan outside
    [-1, 1] and for nan."""
    ops = block_ops(width)
    op, load, store = ops["atanh"], ops["load"], ops["mstore"]
    rng = np.random.default_rng(5)
    inner = np.concatenate([rng.uniform(-1, 1, 4000), 1 - np.logspace(-15, -1, 200),
                            -1 + np.logspace(-15, -1, 200), np.logspace(-300, -1, 200),
                            -np.logspace(-300, -1, 200)])
    edge = np.array([1.0, -1.0, 1.5, -2.0, NAN, 0.0, 1e-310, -1e-310])
    xs = np.concatenate([inner, edge])
    xs = np.ascontiguousarray(np.resize(xs, (-(-xs.size // width), width)))
    out = np.empty_like(xs)

    @numba.njit
    def k(a, o):
        for r in range(a.shape[0]):
            store(o, r, op(load(a, r)), True)
    k(xs, out)
    with np.errstate(all="ignore"):
        want = np.arctanh(xs)
    fin = np.isfinite(want)
    ulp = np.abs(out[fin] - want[fin]) / np.spacing(np.abs(want[fin]))
    assert ulp.max() <= 3.0
    np.testing.assert_array_equal(out[~fin], want[~fin])


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("way", ["blend", "masked"])
def test_masks_select_and_reductions(width, way):
    """mstore both ways on every path: the AVX2 path's blend and the AVX-512 path's masked
    store (on an AVX2 CPU LLVM lowers the latter to vmaskmovpd, so its branch runs here too)."""
    ops = _build_ops(width.lanes, width.vectors, way)
    load, store, tofloat, tomask = ops["load"], ops["mstore"], ops["tofloat"], ops["tomask"]
    mnot, mand, mor, mandnot = ops["mnot"], ops["mand"], ops["mor"], ops["mandnot"]
    select, vany, first = ops["select"], ops["any"], ops["first"]

    @numba.njit
    def k(a, b, x, y, out, red):
        for r in range(a.shape[0]):
            ma, mb = tomask(load(a, r)), tomask(load(b, r))
            store(out, 6 * r, tofloat(mnot(ma)), True)
            store(out, 6 * r + 1, tofloat(mand(ma, mb)), True)
            store(out, 6 * r + 2, tofloat(mor(ma, mb)), True)
            store(out, 6 * r + 3, tofloat(mandnot(ma, mb)), True)
            store(out, 6 * r + 4, select(ma, load(x, r), load(y, r)), True)
            store(out, 6 * r + 5, load(x, r), mb)  # a masked store leaves the other lanes
            red[r, 0] = vany(ma)
            red[r, 1] = first(ma)

    rng = np.random.default_rng(0)
    n = 2 ** width  # every mask pattern of a vector
    bits = (np.arange(n)[:, None] >> np.arange(width)[None, :]) & 1
    a = np.ascontiguousarray(bits.astype(float))
    b = np.ascontiguousarray(bits[rng.permutation(n)].astype(float))
    x = np.ascontiguousarray(rng.normal(size=(n, width)))
    y = np.ascontiguousarray(rng.normal(size=(n, width)))
    out = np.full((6 * n, width), -9.0)
    red = np.zeros((n, 2), np.int64)
    k(a, b, x, y, out, red)
    A, B = a > 0, b > 0
    o = out.reshape(n, 6, width)
    np.testing.assert_array_equal(o[:, 0], (~A).astype(float))
    np.testing.assert_array_equal(o[:, 1], (A & B).astype(float))
    np.testing.assert_array_equal(o[:, 2], (A | B).astype(float))
    np.testing.assert_array_equal(o[:, 3], (A & ~B).astype(float))
    np.testing.assert_array_equal(o[:, 4], np.where(A, x, y))
    np.testing.assert_array_equal(o[:, 5], np.where(B, x, -9.0))
    np.testing.assert_array_equal(red[:, 0], A.any(axis=1))
    np.testing.assert_array_equal(red[:, 1], np.where(A.any(axis=1), A.argmax(axis=1), 0))
