"""Independent float64 numpy reference of the closed loop (for tests and cross-checks).

It uses :meth:`RotaryPendulum.dynamics`, :func:`to_normal` and
:class:`FiniteTimeLaw` (vectorised numpy), not the compiled kernels.
"""

from __future__ import annotations

import numpy as np

from ..controllers.finite_time import FiniteTimeController
from ..plants.rotary_pendulum import RotaryPendulum, RotaryPendulumParams

__all__ = ["rk4", "closed_loop_reference"]


def rk4(f, x0, dt: float, n_steps: int, t0: float = 0.0) -> np.ndarray:
    """Classical RK4 of x' = f(t, x); returns the states at every step, shape (n_steps+1, ...)."""
    x = np.asarray(x0, dtype=np.float64).copy()
    out = np.empty((n_steps + 1,) + x.shape)
    out[0] = x
    for k in range(n_steps):
        t = t0 + k * dt
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k + 1] = x
    return out


def closed_loop_reference(plant: RotaryPendulumParams, controller: FiniteTimeController | None,
                          x0, *, t_final: float, dt: float, disturbance=None,
                          X0=None):
    """(t, X) of the closed loop by numpy RK4; X = [x, Theta_hat] at every step.

    ``X0`` (optional) gives the whole initial state, adaptive weights included.
    """
    model = RotaryPendulum(plant)
    n = int(round(t_final / dt))
    amp = 0.0 if disturbance is None else disturbance.amplitude
    omega = 2.0 if disturbance is None else disturbance.omega

    def f(t, X):
        x = X[..., :4]
        th = X[..., 4:]
        fd = amp * np.sin(omega * t)
        if controller is None:
            return np.concatenate([model.dynamics(t, x, 0.0, fd), np.zeros_like(th)], axis=-1)
        u = controller.control(t, x, th)
        dth = controller.state_derivative(t, x, th)
        return np.concatenate([model.dynamics(t, x, u, fd), dth], axis=-1)

    if X0 is None:
        X0 = np.concatenate([np.asarray(x0, float),
                             np.zeros(0) if controller is None else controller.initial_state()])
    return np.arange(n + 1) * dt, rk4(f, X0, dt, n)
