"""Normal form of the rotary pendulum, eq. (7)-(9) with n = 4 (SPEC.md section 3).

With ``a = (J + m l^2)/(m l L)`` (nominal parameters) and ``c = cos(phi)``:

    z1 = theta + a artanh(sin phi)      (= x1 - int_0^{x3} b2/b4 ds, eq. 7)
    z2 = theta_dot + a phi_dot / c      (= x2 - (b2/b4) x4)
    z3 = phi,   z4 = phi_dot

so that (eq. 8) ``z1' = z2``, ``z2'`` is free of ``u`` on the nominal plant,
``z3' = z4`` and ``z4' = b4 u + f4``. The map is a diffeomorphism on |phi| < pi/2
only; outside it every function here raises :class:`NormalFormError`.

The controller computes z with its **nominal** parameters, never the plant's.
"""

from __future__ import annotations

import numba
import numpy as np

from ..errors import NormalFormError
from ..plants.rotary_pendulum import RotaryPendulum, RotaryPendulumParams

__all__ = ["to_normal", "from_normal", "normal_derivative", "chain_coefficients",
           "input_gain", "PHI_LIMIT", "normal_coordinates_sc"]

PHI_LIMIT = np.pi / 2  # |phi| < pi/2: where the normal form exists (SPEC.md section 3)


def _normal_coordinates_sc(th, thd, s, c, ph, phd, a):
    """z of eq. (7) from x, given s = sin(phi), c = cos(phi); shared by numpy and the kernels."""
    z1 = th + a * np.arctanh(s)
    z2 = thd + a * phd / c
    return z1, z2, ph, phd


def _normal_coordinates(th, thd, ph, phd, a):
    """z of eq. (7) from x."""
    return _normal_coordinates_sc(th, thd, np.sin(ph), np.cos(ph), ph, phd, a)


normal_coordinates_sc = numba.njit(cache=True, inline="always")(_normal_coordinates_sc)


def _check_region(phi, what: str = "x") -> None:
    phi = np.asarray(phi)
    if not np.all(np.isfinite(phi)):
        raise NormalFormError(f"{what}: pendulum angle phi is not finite")
    bad = np.abs(phi) >= PHI_LIMIT
    if np.any(bad):
        worst = float(np.max(np.abs(phi)))
        raise NormalFormError(
            f"{what}: pendulum angle |phi| = {worst:.6g} rad is outside the region "
            f"|phi| < pi/2 = {PHI_LIMIT:.6g} rad where the normal form (eq. 7) exists")


def to_normal(x, params: RotaryPendulumParams) -> np.ndarray:
    """z = T(x) of eq. (7) with the given (nominal) parameters; x has shape (..., 4)."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape[-1:] != (4,):
        raise ValueError(f"x: expected shape (..., 4), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise NormalFormError("x: state contains nan or inf")
    _check_region(x[..., 2], "x")
    return np.stack(_normal_coordinates(x[..., 0], x[..., 1], x[..., 2], x[..., 3], params.a),
                    axis=-1)


def from_normal(z, params: RotaryPendulumParams) -> np.ndarray:
    """x = T^{-1}(z), the inverse of :func:`to_normal`."""
    z = np.asarray(z, dtype=np.float64)
    if z.shape[-1:] != (4,):
        raise ValueError(f"z: expected shape (..., 4), got {z.shape}")
    if not np.all(np.isfinite(z)):
        raise NormalFormError("z: contains nan or inf")
    _check_region(z[..., 2], "z")
    ph, phd = z[..., 2], z[..., 3]
    a = params.a
    th = z[..., 0] - a * np.arctanh(np.sin(ph))
    thd = z[..., 1] - a * phd / np.cos(ph)
    return np.stack([th, thd, ph, phd], axis=-1)


def normal_derivative(x, xdot, params: RotaryPendulumParams) -> np.ndarray:
    """z' = (dT/dx) x' (eq. 8), given the true x and x' and the nominal parameters."""
    x = np.asarray(x, dtype=np.float64)
    xdot = np.asarray(xdot, dtype=np.float64)
    _check_region(x[..., 2], "x")
    a = params.a
    s, c = np.sin(x[..., 2]), np.cos(x[..., 2])
    phd = x[..., 3]
    dz1 = xdot[..., 0] + a * xdot[..., 2] / c  # d/dt artanh(sin phi) = phi'/cos phi
    dz2 = xdot[..., 1] + a * xdot[..., 3] / c + a * phd * xdot[..., 2] * s / c**2
    return np.stack([dz1, dz2, xdot[..., 2], xdot[..., 3]], axis=-1)


def input_gain(params: RotaryPendulumParams, phi=0.0) -> np.ndarray:
    """phi_n = dz4'/du = b4(phi) (eq. 8-9) on the plant ``params``; negative near upright."""
    phi = np.asarray(phi, dtype=np.float64)
    x = np.zeros(phi.shape + (4,))
    x[..., 2] = phi
    return RotaryPendulum(params).input_gains(x)[1]


def chain_coefficients(params: RotaryPendulumParams, eps: float = 1e-6) -> np.ndarray:
    """a_i = d z_i' / d z_{i+1} at the origin (i = 1..n-1), by central differences.

    The linearised normal form is z_i' ~ a_i z_{i+1} (SPEC.md section 8); for the
    rotary pendulum a = [1, g/L, 1]. A negative a_i means the chain must be defined
    with flipped signs; it is reported as an error (SPEC.md section 3).
    """
    plant = RotaryPendulum(params)
    out = np.empty(3)
    for i in range(3):
        dz = np.zeros(4)
        dz[i + 1] = eps
        derivs = []
        for sgn in (+1.0, -1.0):
            x = from_normal(sgn * dz, params)
            derivs.append(normal_derivative(x, plant.dynamics(0.0, x, 0.0), params)[i])
        out[i] = (derivs[0] - derivs[1]) / (2 * eps)
    if np.any(out <= 0):
        raise NormalFormError(f"chain coefficients {out}: d z_i'/d z_(i+1) must be > 0 at the "
                              f"origin; define the chain with -z3, -z4 for this convention")
    return out
