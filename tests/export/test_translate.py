"""The C translator against numba on hooks written for the purpose: each construct of the
table in underact.export.translate, compiled with the system's C compiler (every warning an
error) and called through ctypes on the same inputs as the numba hook. No engine path is
involved (a hook called once, outside any kernel)."""

import ctypes
import math
import shutil
import subprocess

import numpy as np
import pytest

from underact.export.translate import C_HELPERS, CModule, Unsupported
from underact.parts import hook, layout
from underact.sensors import lab

CC = shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")

_L = layout("Demo", ("a", "b", "c"))
_K = 3.5


@hook
def _pair(x, y):
    if x < y:
        return y, x
    return x, y


@hook
def _arith(a, b, i, j):
    # floor division and modulo towards minus infinity, on ints and on doubles
    r = i // j + (i % j) * 10
    r += a // b + a % b
    r += i / j  # true division of ints
    r += min(a, b) - max(a, b) * 2.0 + abs(a) + abs(i)
    r += a ** 2.5 if a > 0.0 else -a ** 2.0
    r += float(int(a * 3.7)) + _K
    r += math.exp(-abs(b)) + math.atanh(0.3) + math.floor(a) + math.pi
    hi, lo = _pair(a, b)
    return r + hi - 2.0 * lo


@hook
def _arrays(x, p, out):
    n = x.shape[0]
    s = 0.0
    for k in range(n - 1, -1, -1):
        s += x[k] * p[_L.b]
    view = out[1:n]
    for k in range(view.shape[0]):
        view[k] = x[k] * 2.0 + p[_L.c]
    out[0] = s
    k = 0
    while True:
        k += 1
        if k > 5:
            break
        if k % 2 == 0:
            continue
        out[0] += k
    return n if s > 0.0 or not n > 3 else -n


def _build(tmp_path, funcs, wrappers):
    mod = CModule("t")
    names = []
    for f, types in funcs:
        name, ret, written = mod.function(f, types)
        names.append((name, ret, written))
    src = ("#include <math.h>\n" + C_HELPERS + mod.defines_source() + "\n"
           + mod.source([n for n, _, _ in names]) + "\n" + wrappers(names))
    c = tmp_path / "t.c"
    c.write_text(src)
    so = tmp_path / "t.so"
    r = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2",
                        "-shared", "-fPIC", str(c), "-o", str(so), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr + src
    return ctypes.CDLL(str(so)), src, names


@needs_cc
def test_scalar_constructs_equal_numba(tmp_path):
    lib, src, names = _build(
        tmp_path, [(_arith, ("d", "d", "i", "i"))],
        lambda ns: f"double entry(double a, double b, int i, int j) {{ return {ns[0][0]}(a, b, i, j); }}\n")
    entry = lib.entry
    entry.restype = ctypes.c_double
    entry.argtypes = [ctypes.c_double, ctypes.c_double, ctypes.c_int, ctypes.c_int]
    # a tuple returned through pointers, unpacked at the call
    assert "double *out0" in src and "&hi, &lo" in src
    for a, b, i, j in [(1.3, 0.7, 7, 3), (-2.6, 0.9, -7, 3), (2.0, -3.0, 7, -3), (0.5, 0.5, -8, -3),
                       (-0.25, 4.0, 0, 5)]:
        want = _arith(a, b, i, j)
        got = entry(a, b, i, j)
        assert got == pytest.approx(want, rel=1e-14, abs=1e-14), (a, b, i, j)


@needs_cc
def test_arrays_views_loops_equal_numba(tmp_path):
    lib, src, names = _build(
        tmp_path, [(_arrays, ("a", "a", "a"))],
        lambda ns: (f"int entry(const double *x, int n, const double *p, double *out) "
                    f"{{ return {ns[0][0]}(x, n, p, 3, out, n); }}\n"))
    (name, ret, written), = names
    assert ret == "i" and written == (2,)  # out is written, x and p are const
    assert "const double *x" in src and "const double *p" in src and " double *out" in src
    assert "T_DEMO_B" in src and "#define T_DEMO_B 1" in src  # a layout index, named
    entry = lib.entry
    entry.restype = ctypes.c_int
    D = ctypes.POINTER(ctypes.c_double)
    entry.argtypes = [D, ctypes.c_int, D, D]
    p = np.array([0.0, -1.5, 0.25])
    for x in (np.array([1.0, 2.0, -3.0, 0.5, 4.0]), np.array([1.0, 2.0]), np.array([-1.0, 2.0, 3.0])):
        out_c, out_nb = np.zeros(x.size), np.zeros(x.size)
        got = entry(x.ctypes.data_as(D), x.size, p.ctypes.data_as(D), out_c.ctypes.data_as(D))
        want = _arrays(x, p, out_nb)
        assert got == want
        np.testing.assert_allclose(out_c, out_nb, rtol=1e-15)


@hook
def _bits(seed):
    return lab._splitmix(seed)  # the noise's integer bit operations


@hook
def _kw(x):
    return max(x, 1.0, key=None)


def _plain(x):
    return x


@hook
def _calls_plain(x):
    return _plain(x)


@hook
def _two_d(a):
    return a[0, 1]


@pytest.mark.parametrize("func,types,needle", [
    (_bits, ("i",), "numpy integer constant"),
    (_kw, ("d",), "keyword arguments"),
    (_calls_plain, ("d",), "which is not a hook"),
    (_two_d, ("a",), "2-D index"),
])
def test_unsupported_names_the_hook_and_construct(func, types, needle):
    with pytest.raises(Unsupported) as exc:
        CModule("t").function(func, types)
    msg = str(exc.value)
    assert needle in msg and "line" in msg
    assert (func.py_func.__name__ in msg) != (func is _bits)  # _bits fails in its callee
    if func is _bits:
        assert "_splitmix (lab.py line" in msg


def test_comments_and_docstring_come_along():
    mod = CModule("t")
    name, _, _ = mod.function(_arith, ("d", "d", "i", "i"))
    src = mod.source([name])
    assert "/* true division of ints */" in src
    assert "floor division and modulo towards minus infinity" in src
    assert "test_translate._arith" in src  # each function names its Python original
