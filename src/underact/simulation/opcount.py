"""Counting what the lane kernel computes: its generated code run as plain Python.

The lane kernel's source (:mod:`underact.simulation.kernel`, written by the vectorizer) is
ordinary Python calling ``V_*`` operations. Executed with numpy versions of those
operations that count themselves, it performs exactly the operations of the compiled
kernel, one by one (before LLVM's own simplifications: contraction of a multiply and an add
into one FMA is counted as two operations, the FLOPs of an FMA). ``underact bench`` uses the
count for the fraction of the machine's FP64 peak that the engine reaches.

::

    with count_operations() as c:
        simulate(plants[:8], ctrl, x0[:8], t_final=20 * dt, dt=dt)
    c.flops, c.math_calls  # per lane, summed over the run
"""

from __future__ import annotations

import math
from collections import Counter
from contextlib import contextmanager

import numpy as np

from . import kernel as K

__all__ = ["count_operations", "OpCount", "python_ops"]

_ARITH = {"add", "sub", "mul", "div", "neg", "sqrt", "min", "max"}


class OpCount:
    """Operations counted per lane (a vector op on W lanes counts W)."""

    def __init__(self):
        self.ops = Counter()
        self.block_steps = 0

    @property
    def flops(self) -> int:
        """Floating-point operations (add, sub, mul, div, neg, sqrt, min, max) per lane."""
        return sum(v for k, v in self.ops.items() if k in _ARITH)

    @property
    def math_calls(self) -> dict:
        """Calls of each math function (exp, pow, ...) per lane."""
        from .lanes import MATH_FUNCTIONS

        return {k: v for k, v in self.ops.items() if k in MATH_FUNCTIONS}


def python_ops(W: int, count: OpCount) -> dict:
    """numpy versions of the lane operations (``V_<name>``), counting into ``count``."""
    from .lanes import MATH_FUNCTIONS

    def bc(x):
        if isinstance(x, np.ndarray) and x.dtype == bool:
            return x.astype(np.float64)
        return _full(x, W, float)

    def mb(x):
        return _full(x, W, bool)

    def counted(name, f):
        def op(*args):
            count.ops[name] += W
            return f(*args)
        return op

    ops = {
        "bc": lambda x: bc(x).copy(), "mbc": lambda x: mb(x).copy(),
        "add": counted("add", lambda a, b: bc(a) + bc(b)),
        "sub": counted("sub", lambda a, b: bc(a) - bc(b)),
        "mul": counted("mul", lambda a, b: bc(a) * bc(b)),
        "div": counted("div", lambda a, b: _div(bc(a), bc(b))),
        "neg": counted("neg", lambda a: -bc(a)),
        "min": counted("min", lambda a, b: np.where(bc(b) < bc(a), bc(b), bc(a))),
        "max": counted("max", lambda a, b: np.where(bc(b) > bc(a), bc(b), bc(a))),
        "sqrt": counted("sqrt", lambda a: _quiet(np.sqrt, bc(a))),
        "abs": lambda a: np.abs(bc(a)), "floor": lambda a: np.floor(bc(a)),
        "ceil": lambda a: np.ceil(bc(a)), "trunc": lambda a: np.trunc(bc(a)),
        "lt": lambda a, b: bc(a) < bc(b), "le": lambda a, b: bc(a) <= bc(b),
        "gt": lambda a, b: bc(a) > bc(b), "ge": lambda a, b: bc(a) >= bc(b),
        "eq": lambda a, b: bc(a) == bc(b), "ne": lambda a, b: bc(a) != bc(b),
        "mnot": lambda a: ~mb(a), "mand": lambda a, b: mb(a) & mb(b),
        "mor": lambda a, b: mb(a) | mb(b), "mandnot": lambda a, b: mb(a) & ~mb(b),
        "isfinite": lambda a: np.isfinite(bc(a)),
        "select": lambda m, a, b: np.where(mb(m), bc(a), bc(b)),
        "mselect": lambda m, a, b: np.where(mb(m), mb(a), mb(b)),
        "tofloat": lambda m: mb(m).astype(np.float64), "tomask": lambda a: bc(a) != 0.0,
        "lane": lambda a, i: float(a[i]), "mlane": lambda m, i: bool(mb(m)[i]),
        "insert": _insert, "minsert": _insert,
        "any": lambda m: bool(np.any(mb(m))),
        "load": lambda arr, i: arr[int(i)].copy(),
        "mstore": _mstore,
        "loadi": _loadi, "mstorei": _mstorei,
        "rload": lambda r, *a: _rload(W, r, *a), "rload2": lambda r, *a: _rload(W, r, *a),
        "rstore": lambda r, *a: _rstore(W, r, *a), "rstore2": lambda r, *a: _rstore(W, r, *a),
        "uni": _uni,
        "floordiv": lambda a, b: np.floor(_div(bc(a), bc(b))),
        "mod": lambda a, b: bc(a) - np.floor(_div(bc(a), bc(b))) * bc(b),
    }
    for name in MATH_FUNCTIONS:
        f = getattr(np, {"atanh": "arctanh", "asinh": "arcsinh", "acosh": "arccosh",
                         "atan": "arctan", "asin": "arcsin", "acos": "arccos",
                         "atan2": "arctan2", "pow": "power"}.get(name, name), None)
        if f is None:
            f = np.vectorize(getattr(math, name))
        ops[name] = counted(name, lambda *a, f=f: _quiet(f, *(bc(x) for x in a)))
    return ops


def _quiet(f, *a):
    with np.errstate(all="ignore"):
        return f(*a)


def _div(a, b):
    with np.errstate(all="ignore"):
        return a / b


def _insert(v, i, x):
    v = v.copy()
    v[i] = x
    return v


def _full(x, n: int, typ):
    """x as a length-n array of lanes (a uniform x broadcast)."""
    return x if isinstance(x, np.ndarray) else np.full(n, typ(x))


def _mstore(arr, i, v, m):
    n = arr.shape[1]
    m = _full(m, n, bool)
    arr[int(i)][m] = _full(v, n, float)[m]


def _loadi(arr, idx, m):
    n = arr.shape[1]
    idx, out = _full(idx, n, float), np.zeros(n)
    for lane in np.flatnonzero(_full(m, n, bool)):
        out[lane] = arr[int(idx[lane]), lane]
    return out


def _mstorei(arr, idx, v, m):
    n = arr.shape[1]
    idx, v = _full(idx, n, float), _full(v, n, float)
    for lane in np.flatnonzero(_full(m, n, bool)):
        arr[int(idx[lane]), lane] = v[lane]


def _rload(n, r, *args):
    """r[l, i_l (, j_l)] in each lane l of the mask (the last argument), else 0."""
    *idx, m = args
    idx, out = [_full(i, n, float) for i in idx], np.zeros(n)
    for lane in np.flatnonzero(_full(m, n, bool)):
        out[lane] = r[(lane, *(int(i[lane]) for i in idx))]
    return out


def _rstore(n, r, *args):
    """r[l, i_l (, j_l)] := v_l in each lane l of the mask (the last argument)."""
    *idx, v, m = args
    idx, v = [_full(i, n, float) for i in idx], _full(v, n, float)
    for lane in np.flatnonzero(_full(m, n, bool)):
        r[(lane, *(int(i[lane]) for i in idx))] = v[lane]


def _uni(a, m, nu):
    n = len(m) if isinstance(m, np.ndarray) else len(a)
    a, act = _full(a, n, float), np.flatnonzero(_full(m, n, bool))
    first = act[0] if act.size else 0
    if act.size and np.any(a[act] != a[first]):
        nu[0] = 1.0
    return float(a[first])


class _Numba:
    """Stands in for numba in the Python execution: decorators that do nothing."""

    @staticmethod
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


def python_runner(lk, count: OpCount):
    """``run_lanes`` of a lane kernel executed as Python with counting operations."""
    ns = {f"V_{k}": v for k, v in python_ops(lk.width, count).items()}
    for name, obj in lk.globals.items():
        if name.startswith("G_"):  # scalar hooks called lane by lane: their Python source
            ns[name] = getattr(obj, "py_func", obj)
    ns.update({"math": math, "np": np, "numba": _Numba, "njit": _Numba.njit, "prange": range,
               "W": lk.width, "_FM": set()})
    code = lk.lane_source + "\n\n" + lk.body
    exec(compile(code, f"<lane kernel {lk.key} as Python>", "exec"), ns)

    def run(*args):
        count.block_steps += (args[-1] - args[-2]) * (args[6] - args[5])
        ns["run_lanes"](*args)
    return run


@contextmanager
def count_operations():
    """Within this block, lane kernels run as counting Python (slow: for a few steps)."""
    count = OpCount()
    prev = K.LANE_RUNNER
    K.LANE_RUNNER = lambda lk: python_runner(lk, count)
    try:
        yield count
    finally:
        K.LANE_RUNNER = prev
