"""Independent float64 numpy reference of the closed loop: the oracle of the compiled parts.

Written apart from the compiled hooks, in vectorised numpy: the finite-time law of
eq. (14), (51), (55) with the direct RBF of eq. (13), the sliding-mode and LQR laws, the
saturation and zero-order-hold elements, and a classical RK4 with the kernel's timing
(elements sample at step boundaries). It shares with the compiled side only the plant's
``dynamics`` (itself checked against the manipulator form and solve_ivp) and the design
constants a controller computes in Python (its gains, chain scaling, sign(phi_n)).
"""

from __future__ import annotations

import numpy as np

from ..controllers.finite_time import FiniteTimeController
from ..controllers.lqr import LQRController
from ..controllers.sliding_mode import SlidingModeController
from ..controllers.wrapped import unwrap
from ..elements.saturation import Saturation
from ..elements.zero_order_hold import ZeroOrderHold
from ..powers import apow, spow
from ..registry import plant_for

__all__ = ["rk4", "ReferenceFiniteTime", "reference_law", "closed_loop_reference"]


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


class ReferenceFiniteTime:
    """The finite-time law in numpy, from a design and its chain constants (any n).

    ``law(z, w) -> (u, w')`` on normal coordinates z (..., n) and weights w (..., M + 1).
    """

    def __init__(self, design, scale, phi_n_sign: float, g_beta: float, g_theta: float,
                 estimator: dict | None = None):
        self.estimator = estimator  # constants of the estimator of a, or None
        self.design = design
        self.n = design.n
        self.scale = np.asarray(scale, float)
        self.q = design.exponents
        self.beta = np.asarray(design.beta, float)
        self.sign = float(phi_n_sign)
        self.g_beta, self.g_theta = float(g_beta), float(g_theta)

    @classmethod
    def of(cls, ctrl: FiniteTimeController) -> ReferenceFiniteTime:
        """The reference of a built controller: its design, chain scaling, sign(phi_n) and
        gains, and the estimator's constants when it adapts a."""
        g = ctrl.gains
        est = None
        if ctrl.adapts_a:
            r0 = ctrl.design.a_estimator_prior
            est = {**ctrl.estimator_constants(), "a_nf": float(ctrl.normal_form.a),
                   "lam": float(ctrl.design.a_estimator), "m1": ctrl.design.rbf.n_weights,
                   "forget": float(ctrl.design.a_forgetting), "r0": r0,
                   "b0": r0 * (ctrl.design.a_factor - 1.0)}
        return cls(ctrl.design, g.scale, g.phi_n_sign, g.g_beta, g.g_theta, est)

    def estimate(self, z, w):
        """(z with a_hat, w' of the estimator's states) for a design that adapts a."""
        c = self.estimator
        z = np.asarray(z, float)
        E = np.asarray(w, float)[..., c["m1"]:]
        qu, qud = z[..., 2], z[..., 3]
        sn, cs = np.sin(qu), np.cos(qu)
        qad = z[..., 1] - c["a_nf"] * qud / cs
        F = E[..., :5]
        decay = E[..., 5]  # exp(-lam t): the filters' start is an unknown
        R = E[..., 6:22].reshape(E.shape[:-1] + (4, 4))
        b = E[..., 22:26]
        signals = np.stack([qud, cs * qad, sn * qud * qad, sn, sn * cs * qad**2], axis=-1)
        dF = c["lam"] * (signals - F)
        y = dF[..., 1] + F[..., 2]  # H[c q_a''] = lam (c q_a' - H[c q_a']) + H[s q_u' q_a']
        psi = np.stack([-dF[..., 0], F[..., 3], F[..., 4], c["lam"] * decay], axis=-1)
        r = y - psi[..., :3] @ np.array([c["a0"], c["g0"], c["k0"]]) + F[..., 0] * c["d0"]
        phi = psi * np.array([c["a0"], c["s_g"], c["s_k"], c["a0"]])
        dR = phi[..., :, None] * phi[..., None, :]
        db = phi * r[..., None]
        fg = c.get("forget", 0.0)
        if fg:  # forgetting towards the start: R -> prior I, b -> b(0)
            dR = dR - fg * (R - c["r0"] * np.eye(4))
            b_start = np.zeros(4)
            b_start[0] = c["b0"]
            db = db - fg * (b - b_start)
        delta = np.linalg.solve(R, b[..., None])[..., 0]
        a_hat = np.clip(c["a0"] * (1.0 + delta[..., 0]), c["a_lo"], c["a_hi"])
        zc = z.copy()
        zc[..., 0] = z[..., 0] + (a_hat - c["a_nf"]) * np.arctanh(sn)
        zc[..., 1] = z[..., 1] + (a_hat - c["a_nf"]) * qud / cs
        dE = np.concatenate([dF, -c["lam"] * decay[..., None], dR.reshape(dR.shape[:-2] + (16,)),
                             db], axis=-1)
        return zc, dE

    def errors(self, z) -> np.ndarray:
        """e_1..e_n of eq. (14): e_k = spow(w_k, 1/q_k) - spow(w_kd, 1/q_k), w_{k+1,d} =
        -beta_k spow(e_k, q_{k+1})."""
        w = np.asarray(z, float) * self.scale
        e = np.empty_like(w)
        e[..., 0] = w[..., 0]
        for k in range(1, self.n):
            w_d = -self.beta[k - 1] * spow(e[..., k - 1], self.q[k])
            e[..., k] = spow(w[..., k], 1.0 / self.q[k]) - spow(w_d, 1.0 / self.q[k])
        return e

    def law(self, z, w):
        """(u, w') of eq. (51) and (55) at normal coordinates z (..., n) and controller states
        w (..., m); for a design that adapts a, on z corrected by a_hat, with the estimator's
        derivatives after Theta_hat'."""
        d = self.design
        dE = None
        if self.estimator is not None:  # adapting a: the law runs on z of a_hat
            z, dE = self.estimate(z, w)
            w = np.asarray(w, float)[..., :self.estimator["m1"]]
        e_n = self.errors(z)[..., -1]
        feat = d.rbf.features(z)
        th = np.einsum("...i,...i->...", np.asarray(w, float), feat)
        u = -self.sign * (self.beta[-1] * self.g_beta + th * self.g_theta) * spow(e_n, self.q[-1])
        drive = apow(e_n, 2.0 * d.S) if d.adaptive_law == "abs-2s" else spow(e_n, self.q[-1])
        rate = feat * drive[..., None]
        if d.leak:
            rate = rate - d.leak * np.asarray(w, float)
        if dE is not None:
            return u, np.concatenate([d.gamma * rate, dE], axis=-1)
        return u, d.gamma * rate


def reference_law(ctrl):
    """``f(t, x, w) -> (u, w')`` in numpy for a built-in controller (unwrapped)."""
    if isinstance(ctrl, FiniteTimeController):
        ref = ReferenceFiniteTime.of(ctrl)
        nf = ctrl.normal_form
        return lambda t, x, w: ref.law(nf.to_normal(x), w)
    if isinstance(ctrl, LQRController):
        K = ctrl.K
        return lambda t, x, w: (-(np.asarray(x) @ K), np.zeros(np.shape(x)[:-1] + (0,)))
    if isinstance(ctrl, SlidingModeController):
        c, d, nf = ctrl.c, ctrl.design, ctrl.normal_form

        def sliding(t, x, w):
            ww = nf.to_normal(x) * ctrl.scale
            s = ww[..., :-1] @ c + ww[..., -1]
            v = ww[..., 1:] @ c + d.k * s + d.eta * np.clip(s / d.phi, -1.0, 1.0)
            return -ctrl.phi_n_sign * ctrl.gain * v, np.zeros(np.shape(x)[:-1] + (0,))

        return sliding
    raise TypeError(f"no numpy reference for {type(ctrl).__name__}")


def closed_loop_reference(plant, controller, x0, *, t_final: float, dt: float,
                          disturbance=None, X0=None, elements=()):
    """(t, X, u) of the closed loop by numpy RK4; X = [x, w] at every step.

    ``X0`` (optional) gives the whole initial state, the controller's included. Elements
    (saturation, zero-order hold) follow the controller's own (a ``Saturated`` wrapper).
    """
    model = plant_for(plant)
    nx = model.n_states
    n = int(round(t_final / dt))
    base, own = unwrap(controller) if controller is not None else (None, ())
    chain = tuple(own) + tuple(elements)
    law = reference_law(base) if base is not None else None
    held = {}

    def through_elements(k, u_cmd, sample):
        u, flag = u_cmd, 0.0
        for i, e in enumerate(chain):
            if isinstance(e, Saturation):
                if abs(u) > e.u_max:
                    flag = 1.0
                u = float(np.clip(u, -e.u_max, e.u_max))
            elif isinstance(e, ZeroOrderHold):
                if sample and k % e.steps_per_sample(dt) == 0:
                    held[i] = u
                u = held.get(i, 0.0)
            else:
                raise TypeError(f"no numpy reference for element {type(e).__name__}")
        return u, flag

    def f(k, t, X, sample):
        x, w = X[:nx], X[nx:]
        fd = 0.0 if disturbance is None else float(disturbance(t))
        if law is None:
            return np.concatenate([model.dynamics(t, x, 0.0, fd), np.zeros_like(w)]), 0.0
        u_cmd, dw = law(t, x, w)
        u, _ = through_elements(k, float(u_cmd), sample)
        return np.concatenate([model.dynamics(t, x, u, fd), dw]), u

    if X0 is None:
        X0 = np.concatenate([np.asarray(x0, float),
                             np.zeros(0) if base is None else base.initial_state()])
    X = np.asarray(X0, float).copy()
    out = np.empty((n + 1, X.size))
    us = np.empty(n + 1)
    out[0] = X
    k1, us[0] = f(0, 0.0, X, True)
    for k in range(n):
        t = k * dt
        k2, _ = f(k, t + dt / 2, X + dt / 2 * k1, False)
        k3, _ = f(k, t + dt / 2, X + dt / 2 * k2, False)
        k4, _ = f(k, t + dt, X + dt * k3, False)
        X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k + 1] = X
        k1, us[k + 1] = f(k + 1, t + dt, X, True)
    return np.arange(n + 1) * dt, out, us
