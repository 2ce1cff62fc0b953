"""Where the engine's time goes, part by part: each compiled hook timed alone.

Times, in a tight compiled loop, the plant's right-hand side, the normal form, the
finite-time law with RBF networks of 1, 16 and 81 nodes and with the direct (non-separable)
81-node evaluation, the LQR and sliding-mode laws, the saturation element, one observer
update, and single libm calls for scale; then one full RK4 step of the generic kernel. One
RK4 step costs four right-hand sides (normal form + law + elements + plant) plus the
state updates and the observers.

    python benchmarks/profile_kernel.py
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

import underact as ua
from underact.controllers.files import make_controller
from underact.elements.saturation import Saturation
from underact.networks import RBFNetwork
from underact.observers.standard import ISE, ObserverContext
from underact.plants import RotaryPendulum

N = 1_000_000


def timed_ns(f, *args, n: int = N, repeats: int = 3) -> float:
    """ns per iteration of ``f(n, *args)`` (a compiled loop of n calls), best of ``repeats``
    after a warm-up (also used by profile_lanes.py and power_cost.py)."""
    f(10, *args)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(n, *args)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e9


def _make_loops(rhs, to_normal, law, apply, update):
    @njit
    def plant_loop(n, x, p):
        dx = np.empty(4)
        acc = 0.0
        for _ in range(n):
            x[0] += 1e-12  # defeat hoisting of the call out of the loop
            rhs(0.0, x, 0.01, 0.0, p, dx)
            acc += dx[1]
        return acc

    @njit
    def nf_loop(n, x, p):
        z = np.empty(4)
        acc = 0.0
        for _ in range(n):
            x[0] += 1e-12
            to_normal(x, p, z)
            acc += z[1]
        return acc

    @njit
    def law_loop(n, x, z, w, p, ns):
        dw = np.empty(w.size)
        s = np.empty(max(1, ns))
        acc = 0.0
        for _ in range(n):
            z[0] += 1e-12
            acc += law(0.0, x, z, w, p, dw, s)
        return acc

    @njit
    def elem_loop(n, x, p):
        c = np.empty(0)
        d = np.empty(0)
        acc = 0.0
        u = 0.0
        for _ in range(n):
            u += 1e-9
            v, f = apply(0.0, u, x, c, d, p, c)
            acc += v + f
        return acc

    @njit
    def obs_loop(n, X, p):
        acc = np.zeros(2)
        for _ in range(n):
            X[0] += 1e-12
            update(acc, p, 0.0, 1e-4, X, 0.01, 0.01, 0.0)
        return acc[0]

    return plant_loop, nf_loop, law_loop, elem_loop, obs_loop


@njit
def _libm(n):
    a = 0.0
    for i in range(n):
        x = 1.0 + i * 1e-9
        a += math.exp(-x) + math.log(x) + x**0.8823529411764706 + math.sin(x)
    return a


def main() -> None:
    entry = ua.plant_entry("qube-servo-2")
    nominal = entry.params()
    plant = RotaryPendulum(nominal)
    nf = plant.normal_form()
    base = ua.preset_design("tuned-nominal", entry)  # the fixed loop (a not adapted)
    x = np.array([0.1, 0.5, 0.05, 0.3])
    z = nf.to_normal(x)
    rows = []
    ft = {label: ua.FiniteTimeController(base.with_(rbf=RBFNetwork.grid(4, levels=lv)), nominal)
          for label, lv in (("1 node", (0.0,)), ("16 nodes", (-1.0, 1.0)),
                            ("81 nodes (default)", (-1.0, 0.0, 1.0)))}
    grid = base.rbf
    ft["81 nodes, direct exp per node"] = ua.FiniteTimeController(base.with_(rbf=RBFNetwork(
        centers=grid.centers, sigma=grid.sigma, input_scale=grid.input_scale)), nominal)
    sat = Saturation(1.0)
    ise = ISE()
    ctx = ObserverContext(dt=1e-4, t_final=10.0, state_names=plant.state_names,
                          position_indices=plant.position_indices)
    first = next(iter(ft.values()))
    loops = _make_loops(plant.hooks["rhs"], nf.hooks["to_normal"], type(first).hooks["law"],
                        sat.hooks["apply"], ise.hooks["update"])
    plant_loop, nf_loop, law_loop, elem_loop, obs_loop = loops
    rows.append(("plant right-hand side (rotary pendulum)", timed_ns(plant_loop, x.copy(),
                                                                   plant.packed())))
    rows.append(("normal form z = T(x)", timed_ns(nf_loop, x.copy(), nf.packed())))
    for label, c in ft.items():
        rows.append((f"finite-time law, RBF {label}",
                     timed_ns(law_loop, x, z.copy(), np.ones(c.n_states), c.packed(),
                            c.scratch_size())))
    for name in ("lqr", "sliding-mode"):
        c = make_controller(name, "qube-servo-2", nominal)
        loop = _make_loops(plant.hooks["rhs"], nf.hooks["to_normal"], type(c).hooks["law"],
                           sat.hooks["apply"], ise.hooks["update"])[2]
        rows.append((f"{name} law", timed_ns(loop, x, z.copy(), np.zeros(0), c.packed(), 0)))
    rows.append(("saturation element", timed_ns(elem_loop, x, sat.packed(dt=1e-4))))
    rows.append(("ISE observer update", timed_ns(obs_loop, np.concatenate([x, np.ones(82)]),
                                               ise.packed(ctx))))
    rows.append(("exp + log + pow + sin (one each, libm)", timed_ns(lambda n: _libm(n))))
    ctrl = ua.FiniteTimeController(base, nominal)
    ua.simulate(nominal, ctrl, [0.0, 0.0, 0.2, 0.0], t_final=0.01)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        ua.simulate(nominal, ctrl, [0.0, 0.0, 0.2, 0.0], t_final=2.0)
        best = min(best, time.perf_counter() - t0)
    rows.append(("full RK4 step, 86 states (one thread)", best / 2e4 * 1e9))
    print(f"{'part':46s} ns per call")
    for label, ns in rows:
        print(f"{label:46s} {ns:8.1f}")


if __name__ == "__main__":
    main()
