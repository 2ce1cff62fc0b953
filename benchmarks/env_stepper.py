"""How close the environments' stepper is to the floor: the engine's loop against a
hand-written RK4 of the same plant, side by side in one run.

    python benchmarks/env_stepper.py [--envs 1024] [--steps 200]

Each integrates ``--envs`` rotary pendulums (qube-servo-2, nominal, input 0) over one control
period of the environments (20 RK4 substeps of 1e-4 s) per call, on numba's threads: the
stepper (:class:`underact.simulation.stepper.ExternalStepper`, the engine's generic run loop
over the plant's hook, as ``underact.envs`` runs it) on the scalar path and on the lane path
this CPU has (the default of an environment of at least one vector), and a plain ``prange``
loop with RK4 written out over the plant's own closed-form accelerations (eq. 61), with
nothing else: no finiteness checks, elements or meta row, scalar libm. Prints ms per call,
ns per environment and substep on one thread, and the ratios to the hand loop.
"""

import argparse
import math
import time

import numba
import numpy as np

from underact.envs.core import make_batch
from underact.plants.rotary_pendulum import pendulum_accelerations_sc as acc
from underact.simulation.lanes import lane_support

N_SUB, DT = 20, 1e-4


@numba.njit(parallel=True)
def hand_rk4(X, P, n, dt):
    for i in numba.prange(X.shape[0]):
        p = P[i]
        x0, x1, x2, x3 = X[i, 0], X[i, 1], X[i, 2], X[i, 3]
        for _ in range(n):
            a1, b1 = acc(x1, math.sin(x2), math.cos(x2), x3, 0.0, 0.0, p[0], p[1], p[2], p[3],
                         p[4], p[5], p[6], p[7], p[8])
            y1, y2, y3 = x1 + 0.5 * dt * a1, x2 + 0.5 * dt * x3, x3 + 0.5 * dt * b1
            a2, b2 = acc(y1, math.sin(y2), math.cos(y2), y3, 0.0, 0.0, p[0], p[1], p[2], p[3],
                         p[4], p[5], p[6], p[7], p[8])
            z1, z2, z3 = x1 + 0.5 * dt * a2, x2 + 0.5 * dt * y3, x3 + 0.5 * dt * b2
            a3, b3 = acc(z1, math.sin(z2), math.cos(z2), z3, 0.0, 0.0, p[0], p[1], p[2], p[3],
                         p[4], p[5], p[6], p[7], p[8])
            v1, v2, v3 = x1 + dt * a3, x2 + dt * z3, x3 + dt * b3
            a4, b4 = acc(v1, math.sin(v2), math.cos(v2), v3, 0.0, 0.0, p[0], p[1], p[2], p[3],
                         p[4], p[5], p[6], p[7], p[8])
            x0 += dt / 6 * (x1 + 2 * y1 + 2 * z1 + v1)
            x2 += dt / 6 * (x3 + 2 * y3 + 2 * z3 + v3)
            x1 += dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            x3 += dt / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
        X[i, 0], X[i, 1], X[i, 2], X[i, 3] = x0, x1, x2, x3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    n = args.envs
    paths = [1, *lane_support().widths[-1:]]  # scalar, and the widest lane path here
    engines = {}
    for w in paths:
        batch = make_batch(n, lanes=w)
        rng = np.random.default_rng(0)
        for i in range(n):
            batch.reset_one(i, rng, None)
        engines[w] = batch.engine
    idx, zero = np.arange(n), np.zeros(n)
    X0 = engines[1].X.copy()
    P = np.ascontiguousarray(engines[1].P[:, :engines[1].n_p])
    for eng in engines.values():
        eng.step(idx, zero, np.zeros(n, np.int64), N_SUB)  # compile
    hand_rk4(X0.copy(), P, N_SUB, DT)
    threads = numba.get_num_threads()
    rows = {}
    names = {1: "stepper, scalar", **{w: f"stepper, {w} lanes" for w in paths[1:]}}
    for name in [*names.values(), "hand RK4"]:
        X = X0.copy()
        eng = next((engines[w] for w, m in names.items() if m == name), None)
        if eng is not None:
            eng.X[:] = X0
        t0 = time.perf_counter()
        for r in range(args.steps):
            if eng is not None:
                eng.step(idx, zero, np.full(n, (r + 1) * N_SUB, np.int64), N_SUB)
            else:
                hand_rk4(X, P, N_SUB, DT)
        wall = (time.perf_counter() - t0) / args.steps
        rows[name] = wall
        print(f"{name:18s} {wall * 1e3:6.2f} ms per control period of {n} envs; "
              f"{wall / n / N_SUB * 1e9 * threads:5.0f} ns per env and substep on one of "
              f"{threads} threads; {n / wall:.3g} env-steps/s")
    for name in names.values():
        print(f"{name} / hand RK4: {rows[name] / rows['hand RK4']:.2f}x the time")


if __name__ == "__main__":
    main()
