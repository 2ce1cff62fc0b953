"""A plant defined outside the package: the integrator chain z_i' = z_{i+1}, z_n' = u.

Its normal form is the identity (domain: everywhere). It lets the compiled finite-time law
run on a chain of any length n through the same generic kernel as the built-in plants.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from underact.parts import Hooks, hook
from underact.registry import register_params_type


@hook
def _rhs(t, x, u, fd, p, dx):
    n = x.shape[0]
    for i in range(n - 1):
        dx[i] = x[i + 1]
    dx[n - 1] = u + fd


@hook
def _in_domain(x, p):
    return True


@hook
def _to_normal(x, p, z):
    for i in range(x.shape[0]):
        z[i] = x[i]


@dataclass(frozen=True)
class ChainParams:
    n: int
    name: str = "chain"
    u_rated: float | None = 1.0

    def perturbed(self, **factors):
        return replace(self)


@dataclass(frozen=True)
class IdentityNormalForm:
    n: int
    hooks = Hooks("normal form", {"in_domain": _in_domain, "to_normal": _to_normal})

    def packed(self):
        return np.zeros(0)

    def to_normal(self, x):
        return np.asarray(x, float)

    def from_normal(self, z):
        return np.asarray(z, float)

    def normal_derivative(self, x, xdot):
        return np.asarray(xdot, float)

    def in_domain(self, x):
        return np.ones(np.shape(x)[:-1], dtype=bool)

    def check_domain(self, x, what="x"):
        return np.asarray(x, float)

    def domain_description(self):
        return "never"

    def to_dict(self):
        return {"kind": "identity", "n": self.n}


class IntegratorChain:
    hooks = Hooks("plant", {"rhs": _rhs})
    kind = "integrator-chain"
    input_unit = ""

    def __init__(self, params: ChainParams):
        self.params = params
        self.state_names = tuple(f"z{i + 1}" for i in range(params.n))
        self.state_units = ("",) * params.n

    @property
    def position_indices(self):
        return (0,)

    @property
    def n_states(self):
        return self.params.n

    @property
    def lqr_x_max(self):
        return (1.0,) * self.params.n

    def packed(self):
        return np.zeros(1)

    def dynamics(self, t, x, u, fd=0.0):
        x = np.asarray(x, float)
        dx = np.empty(np.broadcast_shapes(x.shape, np.shape(u) + (1,)))
        dx[..., :-1] = x[..., 1:]
        dx[..., -1] = u + fd
        return dx

    def linearize(self):
        n = self.params.n
        return np.diag(np.ones(n - 1), 1), np.eye(n)[:, -1:]

    def normal_form(self):
        return IdentityNormalForm(self.params.n)

    def to_dict(self):
        return {"kind": self.kind, "n": self.params.n}


register_params_type(ChainParams, IntegratorChain)
