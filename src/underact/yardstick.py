"""The yardstick: the benchmark's closed loop as plain numba, the way a user would write it.

This is the alternative to installing underact that a competent numba user writes in an
afternoon for the benchmark loop of :mod:`underact.bench` (the rotary pendulum of eq. (60),
(61), the normal form of eq. (7), the finite-time law of eq. (14) and (51) with the direct
RBF of eq. (13) and the adaptive law (55) in its |e_n|^{2S} reading, a not adapted): one
``@njit(parallel=True)`` function, a ``prange`` over the runs, classical RK4 in a loop,
``math.exp`` and ``**``, one Gaussian per node, no lanes, no hand tuning, no cache of the
compiled code. It must stay plain: it is what the engine is measured against. The design's
constants (chain scaling, exponents, gains) come from the controller in Python, as a user
would compute them once; everything per step is written out here.

A run stops, as the engine stops it, when its state is no longer finite or the pendulum
leaves |phi| < pi/2, where the normal form exists.

``underact bench`` times it beside the engine in the same process and prints the ratio;
``benchmarks/yardstick.py`` checks its trajectories against the engine's to round-off.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["yardstick_constants", "yardstick_batch"]


def yardstick_constants(ctrl) -> dict:
    """The design constants of a finite-time controller (a not adapted, no leak, the
    |e_n|^{2S} adaptive law) as plain arrays: what the plain loop takes."""
    d, g = ctrl.design, ctrl.gains
    if d.n != 4 or ctrl.adapts_a or d.leak or d.adaptive_law != "abs-2s":
        raise ValueError("yardstick: written for the benchmark's design only (chain length "
                         "n = 4, a not adapted, no leak, the abs-2s adaptive law)")
    rbf = d.rbf
    return {
        "a": float(ctrl.normal_form.a),
        "scale": np.asarray(g.scale, float),
        "q": np.asarray(g.q, float),  # q_1..q_{n+1}
        "beta": np.asarray(g.beta, float),
        "g_beta": float(g.g_beta), "g_theta": float(g.g_theta),
        "sign": float(g.phi_n_sign), "two_s": 2.0 * float(d.S), "gamma": float(d.gamma),
        "centers": rbf.centers_array(),
        "input_scale": np.asarray(rbf.input_scale, float),
        "sigma": float(rbf.sigma),
    }


@numba.njit(cache=False)
def _spow(x, p):
    if x > 0.0:
        return x**p
    if x < 0.0:
        return -((-x) ** p)
    return 0.0


@numba.njit(cache=False)
def _rhs(X, P, a, scale, q, beta, g_beta, g_theta, sign, two_s, gamma, centers, in_scale,
         sigma, z, zs, feat, out):
    m, l, J, L, I, g, Dr, Dp, K = P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8]
    th, thd, phi, phid = X[0], X[1], X[2], X[3]
    # normal coordinates, eq. (7)
    z[0] = th + a * math.atanh(math.sin(phi))
    z[1] = thd + a * phid / math.cos(phi)
    z[2] = phi
    z[3] = phid
    # errors of eq. (14) on the scaled chain w = scale * z
    e = z[0] * scale[0]
    for k in range(1, 4):
        e = _spow(z[k] * scale[k], 1.0 / q[k]) + beta[k - 1] ** (1.0 / q[k]) * e
    # RBF features, eq. (13), and Theta_hat^T varpi_bar
    M = centers.shape[0]
    for j in range(4):
        zs[j] = z[j] / in_scale[j]
    inv_s2 = 1.0 / (sigma * sigma)
    for i in range(M):
        d2 = 0.0
        for j in range(4):
            dd = zs[j] - centers[i, j]
            d2 += dd * dd
        feat[i] = math.exp(-d2 * inv_s2)
    feat[M] = 1.0
    thw = 0.0
    for i in range(M + 1):
        thw += X[4 + i] * feat[i]
    # the law, eq. (51), and the adaptive law, eq. (55) (|e_n|^{2S})
    u = -sign * (beta[3] * g_beta + thw * g_theta) * _spow(e, q[4])
    drive = abs(e) ** two_s
    for i in range(M + 1):
        out[4 + i] = gamma * feat[i] * drive
    # the plant, eq. (61)
    s = math.sin(phi)
    c = math.cos(phi)
    mlL = m * l * L
    Jp = J + m * l * l
    M11 = I + m * L * L + K * s * s
    M12 = mlL * c
    Pa = -2.0 * K * s * c * thd * phid + mlL * s * phid * phid - Dr * thd
    Qu = K * s * c * thd * thd + m * g * l * s - Dp * phid
    det = Jp * M11 - M12 * M12
    out[0] = thd
    out[1] = (Jp * (Pa + u) - M12 * Qu) / det
    out[2] = phid
    out[3] = (M11 * Qu - M12 * (Pa + u)) / det


@numba.njit(parallel=True, cache=False)
def _batch(X0, P, n_steps, dt, a, scale, q, beta, g_beta, g_theta, sign, two_s, gamma,
           centers, in_scale, sigma, X_out, steps_out):
    B, N = X0.shape
    for r in numba.prange(B):
        X = X0[r].copy()
        k1 = np.empty(N)
        k2 = np.empty(N)
        k3 = np.empty(N)
        k4 = np.empty(N)
        Y = np.empty(N)
        z = np.empty(4)  # work arrays, once per run
        zs = np.empty(4)
        feat = np.empty(centers.shape[0] + 1)
        done = n_steps
        for k in range(n_steps):
            _rhs(X, P[r], a, scale, q, beta, g_beta, g_theta, sign, two_s, gamma, centers,
                 in_scale, sigma, z, zs, feat, k1)
            for i in range(N):
                Y[i] = X[i] + 0.5 * dt * k1[i]
            _rhs(Y, P[r], a, scale, q, beta, g_beta, g_theta, sign, two_s, gamma, centers,
                 in_scale, sigma, z, zs, feat, k2)
            for i in range(N):
                Y[i] = X[i] + 0.5 * dt * k2[i]
            _rhs(Y, P[r], a, scale, q, beta, g_beta, g_theta, sign, two_s, gamma, centers,
                 in_scale, sigma, z, zs, feat, k3)
            for i in range(N):
                Y[i] = X[i] + dt * k3[i]
            _rhs(Y, P[r], a, scale, q, beta, g_beta, g_theta, sign, two_s, gamma, centers,
                 in_scale, sigma, z, zs, feat, k4)
            ok = True
            for i in range(N):
                Y[i] = X[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                if not math.isfinite(Y[i]):
                    ok = False
            if not ok or abs(Y[2]) >= math.pi / 2:
                done = k
                break
            for i in range(N):
                X[i] = Y[i]
        X_out[r] = X
        steps_out[r] = done


def yardstick_batch(plants, ctrl, x0, *, t_final: float, dt: float):
    """Run the plain loop on a batch: (final states X (B, 4 + M + 1), steps done (B,)).

    ``plants``: rotary-pendulum parameter sets (one per run); ``x0``: (B, 4) plant states;
    the weights start at zero. A run that stopped (not finite, or |phi| >= pi/2) holds its
    last good state and the number of steps it completed.
    """
    from .plants.rotary_pendulum import RotaryPendulumParams

    c = yardstick_constants(ctrl)
    bad = [type(p).__name__ for p in plants if not isinstance(p, RotaryPendulumParams)]
    if bad:
        raise ValueError(f"yardstick plants: its equations are the rotary pendulum's; got "
                         f"{bad[0]}")
    P = np.ascontiguousarray(np.stack([p.as_array() for p in plants]), dtype=np.float64)
    x0 = np.asarray(x0, float)
    B = len(plants)
    if x0.shape != (B, 4):
        raise ValueError(f"yardstick x0: expected shape ({B}, 4), one plant state per run, "
                         f"got {x0.shape}")
    X0 = np.zeros((B, 4 + c["centers"].shape[0] + 1))
    X0[:, :4] = x0
    X = np.empty_like(X0)
    steps = np.empty(B, dtype=np.int64)
    _batch(X0, P, int(round(t_final / dt)), float(dt), c["a"], c["scale"], c["q"], c["beta"],
           c["g_beta"], c["g_theta"], c["sign"], c["two_s"], c["gamma"],
           np.ascontiguousarray(c["centers"]), c["input_scale"], c["sigma"], X, steps)
    return X, steps
