r"""
Where RK4 leaves its stability interval
=======================================

Where RK4 at dt = 1e-4 leaves its stability interval on the tuned closed loop.

Computes the Jacobian of the closed loop (plant + controller + adaptive weights, 86 states)
by central differences of the numpy reference right-hand side at states along a run, and
prints its fastest eigenvalue times dt. Classical RK4 is stable on the negative real axis
down to lambda dt = -2.785; past that, round-off grows by \|R(lambda dt)\| per step (R the RK4
stability polynomial) until the state moves on. This is what amplifies round-off
differences between two implementations (docs/numerics.md). ::

    python examples/rk4_stiffness.py
"""

from __future__ import annotations

import os

import numpy as np

import underact as ua
from underact.controllers.files import make_controller
from underact.plants import RotaryPendulum

RK4_LIMIT = -2.785
# UNDERACT_EXAMPLE_QUICK=1 (the documentation's gallery): a probe every 10 ms, not every 2 ms
QUICK = os.environ.get("UNDERACT_EXAMPLE_QUICK") == "1"
PROBE_STEP = 0.01 if QUICK else 0.002


def rk4_gain(z: complex) -> float:
    return abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def main(dt: float = 1e-4) -> None:
    nominal = ua.plant_params("qube-servo-2")
    ctrl = make_controller("tuned", "qube-servo-2", nominal)
    entry = ua.plant_entry("qube-servo-2")
    for name in ("near-upright", "paper-1"):
        sc = entry.scenario(name)
        true = sc.true_params(nominal)
        model = RotaryPendulum(true)

        def f(X, model=model):
            x, th = X[:4], X[4:]
            return np.concatenate([model.dynamics(0, x, ctrl.control(0, x, th)),
                                   ctrl.state_derivative(0, x, th)])

        res = ua.simulate(true, ctrl, sc.x0, t_final=0.5, dt=dt, save_every=1).run(0)
        print(f"{name}: closed-loop eigenvalues along the run, every {PROBE_STEP * 1e3:g} ms to "
              f"0.5 s (dt = {dt:g})")
        probes = np.arange(0.0, 0.5 + 1e-9, PROBE_STEP)
        min_z, t_min, max_re, t_max, unstable = 0.0, 0.0, -np.inf, 0.0, []
        for t_probe in probes:
            i = int(round(t_probe / dt))
            X = np.concatenate([res.x[i], res.theta_hat[i]])
            J = np.empty((X.size, X.size))
            for j in range(X.size):
                h = 1e-7 * max(1.0, abs(X[j]))
                e = np.zeros(X.size)
                e[j] = h
                J[:, j] = (f(X + e) - f(X - e)) / (2 * h)
            ev = np.linalg.eigvals(J)
            z = ev * dt
            if z.real.min() < min_z:
                min_z, t_min = float(z.real.min()), float(t_probe)
            if ev.real.max() > max_re:
                max_re, t_max = float(ev.real.max()), float(t_probe)
            if any(rk4_gain(v) > 1 and v.real < 0 for v in z):
                unstable.append(float(t_probe))
        print(f"  most negative lambda dt: {min_z:.3f} at t = {t_min:.3f} s (RK4 limit {RK4_LIMIT})")
        print(f"  RK4 outside its stability region at {len(unstable)} of {len(probes)} probes"
              + (f", t in [{min(unstable):.3f}, {max(unstable):.3f}] s" if unstable else ""))
        print(f"  fastest growing mode of the loop itself: Re lambda = {max_re:.4g} 1/s at "
              f"t = {t_max:.3f} s")


if __name__ == "__main__":
    main()
