"""Two things the vectorizer does for speed, each checked on small hooks against the scalar
hook run lane by lane: a sum over a loop split into four partial sums
(:mod:`underact.simulation.vectorize.reductions`), and a structural integer marked with
:func:`underact.parts.uniform`. The C translator reads ``uniform`` as the value itself."""

import ast
import inspect
import math
import shutil
import textwrap

import numpy as np
import pytest

from underact.parts import hook, uniform
from underact.simulation.lanes import lane_support
from underact.simulation.vectorize import LaneModule, Unsupported
from underact.simulation.vectorize.reductions import PARTS, split_reductions

from .test_vectorize import _inputs, _lane_runner

WIDTHS = [pytest.param(w, id=f"lanes{w}") for w in lane_support().widths]
lanes_only = pytest.mark.skipif(not WIDTHS, reason=f"no lane path here: "
                                                   f"{lane_support().reason}")


@hook
def sum_of_eleven(x, y):
    acc = 0.0
    for k in range(11):  # 11 = 2 * 4 + 3: the split loop and its remainder
        acc += (x - 0.3 * k) * (y + k)
    return acc


@hook
def minus_in_a_branch(x, y):
    acc = 1.0
    if x > 0.0:  # a varying branch: the partial sums run under its mask
        for k in range(1, 10):
            acc -= math.exp(-k * x * x) * y
    return acc


@hook
def short_sum(x, y):
    acc = x
    for k in range(3):  # fewer terms than partial sums
        acc += y * k + x
    return acc


@hook
def empty_ranges(x, y):
    acc = x
    for k in range(5, 2):  # hi < lo: no term, also after the split
        acc += y * k
    for k in range(3, 3):
        acc -= y * k
    for k in range(2, 9):  # lo > 0: 7 = 4 + 3 terms
        acc += y / k
    return acc


@hook
def two_statements(x, y):
    acc = 0.0
    for k in range(9):
        t = x * k  # not a plain sum: left as written
        acc += t * y
    return acc


@hook
def reads_its_sum(x, y):
    acc = 0.5
    for _ in range(9):
        acc += acc * x * 0.1 + y  # each term reads the sum: left as written
    return acc


def _split_source(h) -> str:
    fdef = ast.parse(textwrap.dedent(inspect.getsource(h.py_func))).body[0]
    return ast.unparse(split_reductions(fdef))


def test_only_plain_sums_are_split():
    """The rewrite (a syntax tree to a syntax tree, no lanes needed): a plain sum becomes
    PARTS partial sums and a remainder loop; a loop body of two statements or a term that
    reads the sum stays as written."""
    assert PARTS == 4
    for h in (sum_of_eleven, minus_in_a_branch, short_sum, empty_ranges):
        src = _split_source(h)
        assert "_r1_1" in src and "_r1_3" in src and ", 4)" in src, src
    for h in (two_statements, reads_its_sum):
        assert "_r1_" not in _split_source(h)


@lanes_only
@pytest.mark.engine_path
@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("h", [sum_of_eleven, minus_in_a_branch, short_sum, empty_ranges,
                               two_statements, reads_its_sum], ids=lambda h: h.__name__)
def test_a_split_sum_equals_the_scalar_sum(width, h):
    """The lane version of each hook against the scalar hook lane by lane: the same terms
    summed in another order, so equal to a few units in the last place (the loops left as
    written to the last unit: fast-math lets LLVM reorder them too)."""
    mod = LaneModule(width)
    name, _ = mod.function(h, ("v", "v"))
    assert mod.fallbacks == []
    x, y = _inputs(width)
    out, nu = np.full_like(x, np.nan), np.zeros(1)
    _lane_runner(width, mod.globals[name])(x, y, out, nu)
    want = np.vectorize(h)(x, y)
    split = h in (sum_of_eleven, minus_in_a_branch, short_sum, empty_ranges)
    np.testing.assert_allclose(out, want, rtol=1e-13 if split else 1e-15,
                               atol=1e-13 if split else 1e-15)
    assert ("_r1_1" in mod.source()) == split


@hook
def scaled_by_count(x, y):
    k = uniform(int(y))  # a count: one value per block of runs
    acc = 0.0
    for i in range(k):
        acc += x + i
    return acc + k


@lanes_only
@pytest.mark.engine_path
@pytest.mark.parametrize("width", WIDTHS)
def test_uniform_takes_the_first_lane_and_flags_a_block_that_differs(width):
    """uniform(int(y)) is one number for the block (so it can bound a loop): right where every
    lane agrees, and a block where one lane differs is flagged for the scalar path. On the
    scalar path it is the value itself."""
    assert scaled_by_count(0.5, 3.7) == pytest.approx(0.5 * 3 + (0 + 1 + 2) + 3)
    mod = LaneModule(width)
    name, _ = mod.function(scaled_by_count, ("v", "v"))
    assert mod.fallbacks == [] and "V_uni(V_trunc(" in mod.source()
    run = _lane_runner(width, mod.globals[name])
    x = np.ascontiguousarray(np.linspace(-1.0, 1.0, 2 * width).reshape(2, width))
    same = np.full_like(x, 4.2)
    out, nu = np.full_like(x, np.nan), np.zeros(1)
    run(x, same, out, nu)
    assert nu[0] == 0.0
    np.testing.assert_allclose(out, np.vectorize(scaled_by_count)(x, same), rtol=1e-14)
    differ = same.copy()
    differ[1, 0] = 6.0
    out, nu = np.full_like(x, np.nan), np.zeros(1)
    run(x, differ, out, nu)
    assert nu[0] != 0.0


@hook
def uniform_of_an_array(x, y):
    return uniform(y)


@lanes_only
@pytest.mark.engine_path
@pytest.mark.parametrize("width", WIDTHS)
def test_uniform_of_an_array_is_refused_by_name(width):
    with pytest.raises(Unsupported, match="uniform"):
        LaneModule(width).function(uniform_of_an_array, ("v", "a"))


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler (cc) on this machine")
def test_uniform_in_c_is_the_value_itself(tmp_path):
    from tests.export.test_translate import _build

    lib, src, names = _build(
        tmp_path, [(scaled_by_count, ("d", "d"))],
        lambda ns: f"double entry(double x, double y) {{ return {ns[0][0]}(x, y); }}\n")
    assert "uniform(" not in src  # the value itself, no call
    import ctypes

    lib.entry.restype = ctypes.c_double
    lib.entry.argtypes = [ctypes.c_double, ctypes.c_double]
    for x, y in ((0.5, 3.7), (-1.25, 5.0), (2.0, 0.2)):
        assert lib.entry(x, y) == pytest.approx(scaled_by_count(x, y), rel=1e-15)
