"""Normal form of eq. (7)-(9) for plants whose inertia matrix is constant (the actuated
coordinate is the shape variable): the inertia-wheel pendulum.

Two degrees of freedom, q = (q_a actuated, q_u unactuated, 0 = upright), with the constant
inertia matrix ``M = [[J_w, J_w], [J_w, J]]`` in (q_a, q_u) order (J_w: the wheel about
its axis; J: the whole pendulum about its pivot, wheel included) and the potential
``V = m g l cos(q_u)``. The pendulum's generalized momentum divided by J is a flat output,
and the chain follows by differentiating it (the paper's eq. 7 is replaced by this map;
its integral of m_uu/m_au does not exist here, because m_au = J_w is constant and the
inertia depends on no coordinate):

    z1 = q_u + r q_a,               r = J_w / J
    z2 = q_u' + r q_a'
    z3 = k sin(q_u),                k = m g l / J
    z4 = k cos(q_u) q_u'

so that on the nominal plant, without damping or disturbance, ``z1' = z2``, ``z2' = z3``
and ``z3' = z4`` exactly, and (eq. 8-9)

    z4' = phi_n u + f4,   phi_n = -m g l cos(q_u) / (J (J - J_w)) < 0,
    f4  = -k sin(q_u) q_u'^2 + k cos(q_u) m g l sin(q_u) / (J - J_w).

The map is a diffeomorphism on |q_u| < pi/2 (there cos(q_u) > 0 and arcsin inverts z3);
outside it every function here raises :class:`NormalFormError` and the compiled
``in_domain`` hook stops a run. The controller computes z with its **nominal** parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, NormalFormError
from ..parts import Hooks, hook, uniform
from .base import AngleDomain

__all__ = ["FlatOutputNormalForm"]

DOMAIN_LIMIT = math.pi / 2  # |q_u| < pi/2: where the normal form exists


# packed layout: [r, k, index of q_a, index of q_u] (the velocities follow their angles)
@hook
def _in_domain(x, p):
    return abs(x[uniform(int(p[3]))]) < DOMAIN_LIMIT


@hook
def _to_normal(x, p, z):
    r = p[0]
    k = p[1]
    ia = uniform(int(p[2]))  # structural: the same in every run of a batch
    iu = uniform(int(p[3]))
    qu = x[iu]
    qu_dot = x[iu + 1]
    z[0] = qu + r * x[ia]
    z[1] = qu_dot + r * x[ia + 1]
    z[2] = k * math.sin(qu)
    z[3] = k * math.cos(qu) * qu_dot


@dataclass(frozen=True)
class FlatOutputNormalForm(AngleDomain):
    """z = T(x) for a constant inertia matrix ``[[J_w, J_w], [J_w, J]]``.

    Attributes
    ----------
    r : float
        ``J_w / J``, the wheel's share of the pendulum's inertia (dimensionless).
    k : float
        ``m g l / J`` (1/s^2): z3 and z4 are the pendulum's angular acceleration due to
        gravity and its rate.
    actuated, unactuated : int
        Indices of q_a and q_u in the plant state; each velocity follows its angle.
    angle_name : str
        The unactuated angle's name, for messages.
    """

    r: float
    k: float
    actuated: int = 0
    unactuated: int = 2
    angle_name: str = "q_u"
    hooks = Hooks("normal form", {"in_domain": _in_domain, "to_normal": _to_normal})
    n = 4
    domain_limit = DOMAIN_LIMIT

    def __post_init__(self) -> None:
        if not (math.isfinite(self.r) and 0 < self.r < 1):
            raise ConfigError(f"normal form r = J_w/J: must lie in (0, 1), got {self.r!r}")
        if not (math.isfinite(self.k) and self.k > 0):
            raise ConfigError(f"normal form k = m g l/J: must be finite and > 0, got {self.k!r}")
        if {self.actuated, self.unactuated} != {0, 2}:
            raise ConfigError("normal form: the state must be [q_a, q_a', q_u, q_u'] or "
                              "[q_u, q_u', q_a, q_a']")

    def packed(self) -> np.ndarray:
        """[r, k, index of q_a, index of q_u] for the compiled hooks."""
        return np.array([self.r, self.k, self.actuated, self.unactuated], dtype=np.float64)

    def to_dict(self) -> dict:
        """``kind`` (``"flat-output"``), ``r``, ``k``, the two indices and the angle's name."""
        return {"kind": "flat-output", "r": self.r, "k": self.k, "actuated": self.actuated,
                "unactuated": self.unactuated, "angle_name": self.angle_name}

    def z_units(self, state_units) -> tuple:
        """Units of z given the state's: z1, z2 those of q_u and q_u'; z3 = k sin(q_u) and
        z4 = k cos(q_u) q_u' are an angular acceleration and its rate (rad/s^2, rad/s^3)."""
        if not state_units:
            return ("", "", "", "")
        iu = self.unactuated
        return (state_units[iu], state_units[iu + 1], "rad/s²", "rad/s³")

    def to_normal(self, x) -> np.ndarray:
        """z = T(x); x has shape (..., 4)."""
        x = self.check_domain(x, "x")
        ia, iu = self.actuated, self.unactuated
        qu, qu_dot = x[..., iu], x[..., iu + 1]
        return np.stack([qu + self.r * x[..., ia], qu_dot + self.r * x[..., ia + 1],
                         self.k * np.sin(qu), self.k * np.cos(qu) * qu_dot], axis=-1)

    def from_normal(self, z) -> np.ndarray:
        """x = T^{-1}(z), the inverse of :meth:`to_normal` (|z3| < k)."""
        z = np.asarray(z, dtype=np.float64)
        if z.shape[-1:] != (4,):
            raise ValueError(f"z: expected shape (..., 4), got {z.shape}")
        if not np.all(np.isfinite(z)):
            raise NormalFormError("z: contains nan or inf")
        if np.any(np.abs(z[..., 2]) >= self.k):
            raise NormalFormError(f"z: |z3| = {float(np.max(np.abs(z[..., 2]))):.6g} is outside "
                                  f"|z3| < k = {self.k:.6g} where the normal form exists")
        qu = np.arcsin(z[..., 2] / self.k)
        qu_dot = z[..., 3] / (self.k * np.cos(qu))
        x = np.empty(z.shape)
        ia, iu = self.actuated, self.unactuated
        x[..., ia] = (z[..., 0] - qu) / self.r
        x[..., ia + 1] = (z[..., 1] - qu_dot) / self.r
        x[..., iu] = qu
        x[..., iu + 1] = qu_dot
        return x

    def normal_derivative(self, x, xdot) -> np.ndarray:
        """z' = (dT/dx) x' (eq. 8), given the true x and x'."""
        x = self.check_domain(x, "x")
        xdot = np.asarray(xdot, dtype=np.float64)
        ia, iu = self.actuated, self.unactuated
        s, c = np.sin(x[..., iu]), np.cos(x[..., iu])
        qu_dot = x[..., iu + 1]
        dz1 = xdot[..., iu] + self.r * xdot[..., ia]
        dz2 = xdot[..., iu + 1] + self.r * xdot[..., ia + 1]
        dz3 = self.k * c * xdot[..., iu]
        dz4 = self.k * (c * xdot[..., iu + 1] - s * qu_dot * xdot[..., iu])
        return np.stack([dz1, dz2, dz3, dz4], axis=-1)
