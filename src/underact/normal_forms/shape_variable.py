"""Normal form of eq. (7)-(9) for plants whose inertia depends on the unactuated angle only.

Two degrees of freedom, q = (q_a actuated, q_u unactuated, 0 = upright), with
``m_uu(q_u) / m_au(q_u) = a / cos(q_u)`` for a constant ``a``: the rotary pendulum
(``a = (J + m l^2)/(m l L)``, dimensionless) and the cart-pole (``a = (J + m l^2)/(m l)``,
a length). With c = cos(q_u), eq. (7) in closed form is

    z1 = q_a + a artanh(sin q_u)     (= q_a + int_0^{q_u} m_uu/m_au ds)
    z2 = q_a' + a q_u' / c
    z3 = q_u,   z4 = q_u'

so that (eq. 8) ``z1' = z2``, ``z2'`` is free of ``u`` on the nominal plant, ``z3' = z4``
and ``z4' = phi_n u + f4``. The map is a diffeomorphism on |q_u| < pi/2 only; outside it
every function here raises :class:`NormalFormError`, and the compiled ``in_domain`` hook
stops a run.

The controller computes z with its **nominal** parameters, never the plant's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ConfigError, NormalFormError
from ..parts import Hooks, hook, uniform
from .base import AngleDomain

__all__ = ["ShapeVariableNormalForm", "DOMAIN_LIMIT", "chain_coefficients", "input_gain",
           "input_gain_on_region", "normal_derivative"]

DOMAIN_LIMIT = math.pi / 2  # |q_u| < pi/2: where the normal form exists


def _normal_coordinates_sc(qa, qa_dot, s, c, qu, qu_dot, a):
    """z of eq. (7) given s = sin(q_u), c = cos(q_u): shared by numpy and the compiled hook."""
    z1 = qa + a * np.arctanh(s)
    z2 = qa_dot + a * qu_dot / c
    return z1, z2, qu, qu_dot


_normal_coordinates_nb = hook(_normal_coordinates_sc)


# packed layout: [a, index of q_a, index of q_u] (the velocities follow their angles)
@hook
def _in_domain(x, p):
    return abs(x[uniform(int(p[2]))]) < DOMAIN_LIMIT


@hook
def _to_normal(x, p, z):
    ia = uniform(int(p[1]))  # structural: the same in every run of a batch
    iu = uniform(int(p[2]))
    qu = x[iu]
    z1, z2, z3, z4 = _normal_coordinates_nb(x[ia], x[ia + 1], math.sin(qu), math.cos(qu), qu,
                                            x[iu + 1], p[0])
    z[0] = z1
    z[1] = z2
    z[2] = z3
    z[3] = z4


@dataclass(frozen=True)
class ShapeVariableNormalForm(AngleDomain):
    """z = T(x) of eq. (7) for ``m_uu/m_au = a / cos(q_u)``.

    Attributes
    ----------
    a : float
        The nominal ratio constant (units of q_a per rad).
    actuated, unactuated : int
        Indices of q_a and q_u in the plant state; each velocity follows its angle.
    angle_name : str
        The unactuated angle's name, for messages (``phi`` on the rotary pendulum).
    """

    a: float
    actuated: int = 0
    unactuated: int = 2
    angle_name: str = "q_u"
    hooks = Hooks("normal form", {"in_domain": _in_domain, "to_normal": _to_normal})
    n = 4
    domain_limit = DOMAIN_LIMIT

    def __post_init__(self) -> None:
        if not (math.isfinite(self.a) and self.a > 0):
            raise ConfigError(f"normal form a: must be finite and > 0, got {self.a!r}")
        if {self.actuated, self.unactuated} != {0, 2}:
            raise ConfigError("normal form: the state must be [q_a, q_a', q_u, q_u'] or "
                              "[q_u, q_u', q_a, q_a']")

    def with_a_factor(self, factor: float) -> ShapeVariableNormalForm:
        """The same map with ``a`` times ``factor`` (a robust design's choice of a)."""
        return replace(self, a=self.a * float(factor))

    def packed(self) -> np.ndarray:
        """[a, index of q_a, index of q_u] for the compiled hooks."""
        return np.array([self.a, self.actuated, self.unactuated], dtype=np.float64)

    def to_dict(self) -> dict:
        """``kind`` (``"shape-variable"``), ``a``, the two indices and the angle's name."""
        return {"kind": "shape-variable", "a": self.a, "actuated": self.actuated,
                "unactuated": self.unactuated, "angle_name": self.angle_name}

    def to_normal(self, x) -> np.ndarray:
        """z = T(x) of eq. (7); x has shape (..., 4)."""
        x = self.check_domain(x, "x")
        ia, iu = self.actuated, self.unactuated
        qu = x[..., iu]
        return np.stack(_normal_coordinates_sc(x[..., ia], x[..., ia + 1], np.sin(qu), np.cos(qu),
                                               qu, x[..., iu + 1], self.a), axis=-1)

    def from_normal(self, z) -> np.ndarray:
        """x = T^{-1}(z), the inverse of :meth:`to_normal`."""
        z = np.asarray(z, dtype=np.float64)
        if z.shape[-1:] != (4,):
            raise ValueError(f"z: expected shape (..., 4), got {z.shape}")
        if not np.all(np.isfinite(z)):
            raise NormalFormError("z: contains nan or inf")
        if np.any(np.abs(z[..., 2]) >= DOMAIN_LIMIT):
            raise NormalFormError(f"z: |z3| = {float(np.max(np.abs(z[..., 2]))):.6g} is outside "
                                  f"|z3| < pi/2 where the normal form exists")
        qu, qu_dot = z[..., 2], z[..., 3]
        x = np.empty(z.shape)
        ia, iu = self.actuated, self.unactuated
        x[..., ia] = z[..., 0] - self.a * np.arctanh(np.sin(qu))
        x[..., ia + 1] = z[..., 1] - self.a * qu_dot / np.cos(qu)
        x[..., iu] = qu
        x[..., iu + 1] = qu_dot
        return x

    def normal_derivative(self, x, xdot) -> np.ndarray:
        """z' = (dT/dx) x' (eq. 8), given the true x and x'."""
        x = self.check_domain(x, "x")
        xdot = np.asarray(xdot, dtype=np.float64)
        ia, iu = self.actuated, self.unactuated
        a = self.a
        s, c = np.sin(x[..., iu]), np.cos(x[..., iu])
        qu_dot = x[..., iu + 1]
        dz1 = xdot[..., ia] + a * xdot[..., iu] / c  # d/dt artanh(sin q) = q'/cos q
        dz2 = xdot[..., ia + 1] + a * xdot[..., iu + 1] / c + a * qu_dot * xdot[..., iu] * s / c**2
        return np.stack([dz1, dz2, xdot[..., iu], xdot[..., iu + 1]], axis=-1)


# --- generic design quantities, from a plant's dynamics and a normal form ----------------------
def normal_derivative(nf, x, xdot) -> np.ndarray:
    """z' of eq. (8) for any normal form (its Jacobian times x')."""
    return nf.normal_derivative(x, xdot)


def input_gain(plant, nf, x=None) -> np.ndarray:
    """phi_n = d z_n'/du (eq. 8-9) of ``plant`` seen through ``nf``, at states x (default 0)."""
    x = np.zeros(plant.n_states) if x is None else np.asarray(x, dtype=np.float64)
    zero = np.zeros(x.shape[:-1])
    d1 = nf.normal_derivative(x, plant.dynamics(0.0, x, zero + 1.0))
    d0 = nf.normal_derivative(x, plant.dynamics(0.0, x, zero))
    return d1[..., -1] - d0[..., -1]


def input_gain_on_region(plant, nf, qu_max: float, n: int = 201) -> tuple[float, float, float]:
    """(sign(phi_n), phi_min, phi_max) of the input gain over |q_u| <= qu_max (Assumption 2,
    Remark 3), the other states at 0; an error if phi_n changes sign or vanishes there.

    For the plants of this class phi_n depends on q_u alone (b4 = -m l L cos(q_u)/Delta on
    the rotary pendulum), so the grid covers the region.
    """
    if not (0 < qu_max < DOMAIN_LIMIT):
        raise ConfigError(f"qu_max: must lie in (0, pi/2), got {qu_max!r}")
    x = np.zeros((n, plant.n_states))
    x[:, nf.unactuated] = np.linspace(-qu_max, qu_max, n)
    g = np.asarray(input_gain(plant, nf, x), float)
    if not (np.all(g > 0) or np.all(g < 0)):
        raise NormalFormError(f"phi_n: changes sign or vanishes on |q_u| <= {qu_max:g} rad "
                              f"(min {g.min():.4g}, max {g.max():.4g}); Assumption 2 fails there")
    a = np.abs(g)
    return float(np.sign(g[0])), float(a.min()), float(a.max())


def chain_coefficients(plant, nf, eps: float = 1e-6) -> np.ndarray:
    """a_i = d z_i'/d z_{i+1} at the origin (i = 1..n-1), by central differences.

    The linearised normal form is z_i' ~ a_i z_{i+1}; for the rotary pendulum
    a = [1, g/L, 1] (the chain scaling of the repaired design). A non-positive a_i means the
    chain must be defined with flipped signs, and is reported as an error.
    """
    n = nf.n
    out = np.empty(n - 1)
    for i in range(n - 1):
        dz = np.zeros(n)
        dz[i + 1] = eps
        derivs = []
        for sgn in (+1.0, -1.0):
            x = nf.from_normal(sgn * dz)
            derivs.append(nf.normal_derivative(x, plant.dynamics(0.0, x, 0.0))[i])
        out[i] = (derivs[0] - derivs[1]) / (2 * eps)
    if np.any(out <= 0):
        raise NormalFormError(f"chain coefficients {out}: d z_i'/d z_(i+1) must be > 0 at the "
                              f"origin; define the chain with -z3, -z4 for this convention")
    return out
