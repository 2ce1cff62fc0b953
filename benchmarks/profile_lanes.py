"""Where the lane path's time goes, part by part: each lane function timed alone.

Builds the benchmark loop's lane kernel (qube-servo-2, tuned-nominal, 81 RBF nodes; the
widest lanes here), takes one block's real arrays from a short run, and times in a tight
compiled loop, per call on W runs at once: the whole right-hand side (normal form + law +
plant), the finite-time law alone (every lane live, and one lane retired: its masked stores
take the other path), the normal form (with its domain check), the plant's right-hand
side, one vector exp and pow, the sine and cosine of one angle (what the plant and the
normal form each compute of q_u); then one full RK4 step of the block. The same parts on
the scalar path: ``python benchmarks/profile_kernel.py``.

    python benchmarks/profile_lanes.py
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from profile_kernel import timed_ns  # this directory is on sys.path when run as a script

from underact.bench import _setup
from underact.simulation import kernel as K
from underact.simulation.lanes import BLOCK_VECTORS, lane_support
from underact.simulation.simulate import simulate

N = 200_000

_TIMERS = '''
@numba.njit(_nrt=False)
def t_rhs(n, X, dX, LAY, P, D, S, NU):
    m = V_mbc(True)
    acc = V_bc(0.0)
    for i in range(n):
        a, b, c, d = RHS(i, 0.001, X, dX, LAY, False, P, D, S, m, NU)
        acc = V_add(acc, a)
    return V_lane(acc, 0)


@numba.njit(_nrt=False)
def t_law(n, x, z, w, pc, dw, sc, NU):
    m = V_mbc(True)
    acc = V_bc(0.0)
    for i in range(n):
        acc = V_add(acc, LAW(0.001, x, z, w, pc, dw, sc, m, NU))
    return V_lane(acc, 0)


@numba.njit(_nrt=False)
def t_law_retired(n, x, z, w, pc, dw, sc, NU, live):
    m = V_gt(V_load(live, 0), 0.5)  # the last lane retired: a mask not all set
    acc = V_bc(0.0)
    for i in range(n):
        acc = V_add(acc, LAW(0.001, x, z, w, pc, dw, sc, m, NU))
    return V_lane(acc, 0)


@numba.njit(_nrt=False)
def t_nf(n, x, pnf, z, NU):
    m = V_mbc(True)
    for i in range(n):
        m = V_mand(m, IN_DOMAIN(x, pnf, m, NU))
        TO_NORMAL(x, pnf, z, m, NU)
    return V_any(m)


@numba.njit(_nrt=False)
def t_plant(n, x, pp, dx, NU):
    m = V_mbc(True)
    for i in range(n):
        PLANT(0.001, x, V_bc(0.1 + 1e-9 * i), V_bc(0.0), pp, dx, m, NU)
    return V_lane(V_load(dx, 1), 0)


@numba.njit(_nrt=False)
def t_math(n):
    a = V_bc(0.1)
    b = V_bc(0.2)
    for i in range(n):
        a = V_exp(V_mul(a, -0.5))
        b = V_pow(b, 0.9)
    return V_lane(V_add(a, b), 0)


@numba.njit(_nrt=False)
def t_trig(n):
    a = V_bc(0.1)
    for i in range(n):
        a = V_add(V_sin(a), V_mul(V_cos(a), 1e-3))
    return V_lane(a, 0)
'''


def _one(g, prefix, first_arg=None):
    """The lane module's one function named ``prefix<digest>`` (whose first argument is
    ``first_arg`` where two share the prefix: the kernel's rhs and the plant's)."""
    names = [k for k in g if k.startswith(prefix) and not k.endswith("LANE")
             and (first_arg is None
                  or getattr(g[k], "py_func", g[k]).__code__.co_varnames[0] == first_arg)]
    if len(names) != 1:
        raise SystemExit(f"profile_lanes: expected one lane function {prefix}*, got {names}")
    return g[names[0]]


def _timed(f, *args) -> float:
    return timed_ns(f, *args, n=N)


def main() -> int:
    import argparse

    support = lane_support()
    if not support.available:
        print(f"no lane path here: {support.reason}")
        return 1
    lanes = support.width
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vectors", type=int, default=BLOCK_VECTORS[lanes], choices=(1, 2),
                    help=f"vectors of {lanes} runs per block (the engine's: "
                         f"{BLOCK_VECTORS[lanes]})")
    vectors = ap.parse_args().vectors
    BLOCK_VECTORS[lanes] = vectors  # this process only: the kernel built below uses it
    W = lanes * vectors
    _, ctrl, plants, x0 = _setup(W, 0)
    captured = {}

    def capture(lk):
        def run(*args):
            captured["args"], captured["kernel"] = args, lk
            return lk.run_lanes(*args)
        return run

    K.LANE_RUNNER = capture
    try:
        simulate(plants, ctrl, x0, t_final=2e-4, dt=1e-4, lanes=lanes)
    finally:
        K.LANE_RUNNER = None
    lk = captured["kernel"]
    mod = sys.modules[f"underact_lanes_{lk.key}"]
    g = mod.__dict__
    g.update(RHS=_one(g, "rhs__", "k"), LAW=_one(g, "law__"), PLANT=_one(g, "rhs__", "t"),
             TO_NORMAL=_one(g, "to_normal__"), IN_DOMAIN=_one(g, "in_domain__"))
    exec(compile(_TIMERS, "<profile_lanes timers>", "exec"), g)
    XL, DL, ACCL, PL, LAY = captured["args"][:5]
    s = lk.slots
    X, P = XL[0].copy(), PL[0].copy()
    dX, NU = np.zeros_like(X), np.zeros(1)
    S_ = np.zeros((max(1, LAY[s.n_view]), W))

    def view(lo, hi, A):
        return A[(0 if lo is None else LAY[lo]):LAY[hi]]

    pp = view(None, s.p_plant, P)
    pnf, pc = view(s.p_dist, s.p_nf, P), view(s.p_nf, s.p_ctrl, P)
    z, sc = view(None, s.nz, S_), view(s.nz, s.n_scratch, S_)
    nx, nw = LAY[s.x_end], LAY[s.w_end]
    x, w, dw = X[:nx], X[nx:nw], dX[nx:nw]
    live = np.ones((1, W))
    live[0, -1] = 0.0
    rows = [("right-hand side (normal form + law + plant)",
             _timed(g["t_rhs"], X, dX, LAY, P, DL[0].copy(), S_, NU)),
            ("finite-time law, RBF 81 nodes", _timed(g["t_law"], x, z, w, pc, dw, sc, NU)),
            ("the same law, one lane retired", _timed(g["t_law_retired"], x, z, w, pc, dw,
                                                      sc, NU, live)),
            ("normal form z = T(x) and its domain", _timed(g["t_nf"], x, pnf, z, NU)),
            ("plant right-hand side (rotary pendulum)", _timed(g["t_plant"], x, pp, dX[:nx],
                                                               NU)),
            ("exp + pow (one each, libmvec)", _timed(g["t_math"])),
            ("sin + cos of one angle (libmvec)", _timed(g["t_trig"]))]
    # one full RK4 step of the block, observers and checks included
    args = list(captured["args"])
    OT, OX, OU = np.zeros((W, 3)), np.zeros((W, 3, XL.shape[1])), np.zeros((W, 3))
    META, NUa = np.zeros((W, 5)), np.zeros((1, 1))
    steps = 20_000
    best = math.inf
    for _ in range(3):
        Xr, Dr, Ar = XL[:1].copy(), DL[:1].copy(), ACCL[:1].copy()
        META[:] = 0
        t0 = time.perf_counter()
        lk.run_lanes(Xr, Dr, Ar, PL[:1], LAY, 0, steps, 1e-4, 10**9, OT, OX, OU, META, NUa,
                     W, 0, 1)
        best = min(best, time.perf_counter() - t0)
    rows.append((f"full RK4 step, {XL.shape[1]} states", best / steps * 1e9))
    del args
    print(f"lane path, {lanes} runs per vector ({support.isa}), {vectors} vector(s) per block "
          f"of {W} runs, one thread:")
    print(f"{'part':46s} {'ns per call':>12s} {'ns per run':>11s}")
    for name, ns in rows:
        print(f"{name:46s} {ns:12.1f} {ns / W:11.1f}")
    return 0


if __name__ == "__main__":
    import numba

    numba.set_num_threads(1)
    raise SystemExit(main())
