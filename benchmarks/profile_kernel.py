"""Where the engine's time goes: cost of one closed-loop right-hand side, by component.

Times the compiled right-hand side (``closed_loop_rhs``) in a tight compiled loop for
the plant alone, the finite-time law with RBF networks of 1, 16 and 81 nodes, the direct
(non-separable) evaluation of 81 nodes, and single libm calls for scale; then one full
RK4 step of ``run_segment``. One RK4 step costs four right-hand sides plus the state
updates, so an 86-state run needs about 4x the 81-node figure per step.

    python benchmarks/profile_kernel.py
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

import underact as ua
from underact.networks import RBFNetwork
from underact.simulation import kernels as K
from underact.simulation.engine import pack_controllers

N = 2_000_000


@njit
def _loop(n, X, pp, kind, cp, scale, q, bp, centers, levels, inv_scale, is2):
    dX = np.empty(X.size)
    feat = np.empty(centers.shape[0] + 1)
    gbuf = np.empty(4 * levels.size + 2 * levels.size * levels.size)
    acc = 0.0
    for _ in range(n):
        X[0] += 1e-12  # defeat hoisting of the whole call out of the loop
        u, _, _ = K.closed_loop_rhs(0.0, X, dX, pp, 0.0, 2.0, kind, cp, scale, q, bp, centers,
                                    levels, inv_scale, is2, feat, gbuf)
        acc += u + dX[1]
    return acc


@njit
def _libm(n):
    a = 0.0
    for i in range(n):
        x = 1.0 + i * 1e-9
        a += math.exp(-x) + math.log(x) + x**0.8823529411764706 + math.sin(x)
    return a


def _time_rhs(ctrl, nominal) -> float:
    kind, CP, SCALE, Q, BP, centers, levels, IS, IS2 = pack_controllers([ctrl])
    n_w = 0 if ctrl is None else ctrl.n_states
    X = np.concatenate([[0.1, 0.5, 0.05, 0.3], np.full(n_w, 1.0)])
    args = (nominal.as_array(), kind, CP[0], SCALE[0], Q[0], BP[0], centers, levels, IS[0],
            IS2[0])
    _loop(10, X.copy(), *args)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        _loop(N, X.copy(), *args)
        best = min(best, time.perf_counter() - t0)
    return best / N * 1e9


def main() -> None:
    nominal = ua.plant_params("qube-servo-2")
    base = ua.preset_design("tuned")
    rows = [("plant only (u = 0)", None)]
    for label, levels in (("finite-time, RBF 1 node", (0.0,)),
                          ("finite-time, RBF 16 nodes", (-1.0, 1.0)),
                          ("finite-time, RBF 81 nodes (default)", (-1.0, 0.0, 1.0))):
        rows.append((label, ua.FiniteTimeController(base.with_(rbf=RBFNetwork.grid(
            4, levels=levels)), nominal)))
    grid = base.rbf
    direct = RBFNetwork(centers=grid.centers, sigma=grid.sigma, input_scale=grid.input_scale)
    rows.append(("finite-time, 81 nodes, direct exp per node",
                 ua.FiniteTimeController(base.with_(rbf=direct), nominal)))
    print(f"{'right-hand side':46s} ns per call")
    for label, ctrl in rows:
        print(f"{label:46s} {_time_rhs(ctrl, nominal):8.1f}")
    _libm(10)
    t0 = time.perf_counter()
    _libm(N)
    print(f"{'exp + log + pow + sin (one each, libm)':46s} {(time.perf_counter() - t0) / N * 1e9:8.1f}")
    ctrl = ua.FiniteTimeController(base, nominal)
    from underact.simulation import simulate_batch

    x0 = np.tile([0.0, 0.0, 0.2, 0.0], (2, 1))
    simulate_batch(nominal, ctrl, x0, t_final=0.01)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        simulate_batch(nominal, ctrl, x0[:1], t_final=2.0)
        best = min(best, time.perf_counter() - t0)
    print(f"{'full RK4 step, 86 states (one thread)':46s} {best / 2e4 * 1e9:8.1f}")


if __name__ == "__main__":
    main()
