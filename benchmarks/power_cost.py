"""What spow_nb's power costs: |x|^p as one pow against exp(p log|x|), side by side in one run,
on the scalar path (libm, in a numba loop) and on the lane path (glibc's libmvec, W runs per
vector, where the CPU has it). Three independent powers per iteration, as the finite-time law
has (one per e_k of eq. 14). Prints ns per power and the ratio.

Then, on the lane path, the lanes' atanh (the normal form's artanh(sin q_u), eq. 7): libmvec's
own vector atanh against the lane operation V_atanh, log1p(2|x| / (1 - |x|)) / 2 on
libmvec's vector log1p (what the lanes use where libmvec has log1p).

    python benchmarks/power_cost.py
"""

from __future__ import annotations

import math

import numba
import numpy as np
from profile_kernel import timed_ns  # this directory is on sys.path when run as a script

from underact.parts import FASTMATH
from underact.simulation.lanes import lane_ops, lane_support

N = 200_000


def _best_ns(f, *args, per: int) -> float:
    """ns per call of a loop making ``per`` calls an iteration, best of five."""
    return timed_ns(f, *args, n=N, repeats=5) / per


@numba.njit(fastmath=FASTMATH)
def _scalar_pow(n, xs, ps):
    acc = 0.0
    for _ in range(n):
        for j in range(xs.size):
            acc += abs(xs[j] + acc * 1e-300) ** ps[j]
    return acc


@numba.njit(fastmath=FASTMATH)
def _scalar_explog(n, xs, ps):
    acc = 0.0
    for _ in range(n):
        for j in range(xs.size):
            acc += math.exp(ps[j] * math.log(abs(xs[j] + acc * 1e-300)))
    return acc


_LANES = '''
@numba.njit(fastmath=FASTMATH)
def lane_pow(n, p1, p2, p3):
    acc = V_bc(0.0)
    for _ in range(n):
        x = V_add(V_mul(acc, 1e-300), 0.37)
        acc = V_add(acc, V_add(V_pow(x, p1), V_add(V_pow(V_add(x, 0.1), p2),
                                                   V_pow(V_add(x, 0.2), p3))))
    return V_lane(acc, 0)


@numba.njit(fastmath=FASTMATH)
def lane_explog(n, p1, p2, p3):
    acc = V_bc(0.0)
    for _ in range(n):
        x = V_add(V_mul(acc, 1e-300), 0.37)
        acc = V_add(acc, V_add(V_exp(V_mul(p1, V_log(x))),
                               V_add(V_exp(V_mul(p2, V_log(V_add(x, 0.1)))),
                                     V_exp(V_mul(p3, V_log(V_add(x, 0.2)))))))
    return V_lane(acc, 0)
'''

_ATANH = '''
@numba.njit(fastmath=FASTMATH)
def lane_{f}(n, c):
    acc = V_bc(0.0)
    for _ in range(n):
        x = V_add(V_mul(acc, 1e-300), c)
        acc = V_add(acc, V_add(V_{f}(x), V_add(V_{f}(V_add(x, 0.01)), V_{f}(V_add(x, 0.02)))))
    return V_lane(acc, 0)
'''  # three independent atanh per iteration, for f = mvec_atanh (libmvec's) and atanh (ours)


def main() -> int:
    numba.set_num_threads(1)
    ps = np.array([1 / 0.857, 1 / 0.714, 1 / 0.571])
    xs = np.array([0.37, 0.47, 0.57])
    rows = [("scalar (libm)", _best_ns(_scalar_pow, xs, ps, per=3),
             _best_ns(_scalar_explog, xs, ps, per=3))]
    support = lane_support()
    if support.available:
        g = {f"V_{k}": v for k, v in lane_ops(support.width).items()}
        g.update(numba=numba, FASTMATH=FASTMATH)
        exec(compile(_LANES, "<power_cost lanes>", "exec"), g)
        rows.append((f"lanes ({support.width} runs, {support.isa}; ns per vector)",
                     _best_ns(g["lane_pow"], *ps, per=3),
                     _best_ns(g["lane_explog"], *ps, per=3)))
    else:
        print(f"no lane path here: {support.reason}")
    print(f"{'path':44s} {'pow (ns)':>9s} {'exp(p log) (ns)':>16s} {'ratio':>6s}")
    for name, a, b in rows:
        print(f"{name:44s} {a:9.1f} {b:16.1f} {b / a:6.2f}")
    if support.available and "log1p" in support.vector_math and "atanh" in support.vector_math:
        from underact.simulation import lanes as L  # libmvec's own atanh, beside V_atanh

        g["V_mvec_atanh"] = L._vector_math(L._Ctx(support.width), "atanh", 1)
        for f in ("mvec_atanh", "atanh"):
            exec(compile(_ATANH.format(f=f), f"<power_cost {f}>", "exec"), g)
        a, b = _best_ns(g["lane_mvec_atanh"], 0.3, per=3), _best_ns(g["lane_atanh"], 0.3, per=3)
        print(f"{'lanes: atanh (ns per vector)':44s} {'libmvec':>9s} {'log1p form':>16s}")
        print(f"{'':44s} {a:9.1f} {b:16.1f} {b / a:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
