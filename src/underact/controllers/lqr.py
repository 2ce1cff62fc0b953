"""LQR baseline: u = -K x on the nominal linearisation at upright (python-control's ``lqr``).

The weights follow Bryson's rule (Bryson & Ho, *Applied Optimal Control*, 1975):
Q = diag(1/x_max^2) with the plant type's ``lqr_x_max`` and R = 1/u_ref^2 with u_ref the
plant's rated input (``u_rated`` of its parameters: the stall torque of the motor). A plant
whose parameters name no rated input may give the input Bryson's rule should use instead
(``lqr_u_max``, a property of the plant that says what it is); otherwise u_ref or R must be
given.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..parts import Hooks, hook
from ..registry import ControllerEntry, register_controller, register_kind
from .base import ControllerBase

__all__ = ["LQRController"]


@hook
def _law(t, x, z, w, p, dw, scratch):
    u = 0.0
    for i in range(x.shape[0]):  # p = K
        u -= p[i] * x[i]
    return u


@hook
def _check(w, p):
    return 0


@register_kind
class LQRController(ControllerBase):
    """u = -K x with K = lqr(A, B, Q, R) on the nominal linearisation at upright."""

    hooks = Hooks("controller", {"law": _law, "check": _check})
    kind = "lqr"

    def __init__(self, nominal, *, Q=None, R=None, u_ref: float | None = None,
                 name: str = "lqr"):
        import control as ct

        super().__init__(nominal, name)
        plant = self.nominal_plant
        n = plant.n_states
        A, B = plant.linearize()
        if Q is None:
            self.Q = np.diag(1.0 / np.square(np.asarray(plant.lqr_x_max, float)))
        else:
            self.Q = np.asarray(Q, float)
        if R is None:
            if u_ref is None:
                u_ref = self.nominal.u_rated
            if u_ref is None:
                u_ref = getattr(plant, "lqr_u_max", None)
            if u_ref is None:
                raise ConfigError("u_ref: the plant's parameters give no rated input "
                                  "(u_rated); give u_ref or R for the LQR weights")
            if not (math.isfinite(u_ref) and u_ref > 0):
                raise ConfigError(f"u_ref: must be finite and > 0, got {u_ref!r}")
            self.R = np.array([[1.0 / u_ref**2]])
        else:
            self.R = np.atleast_2d(np.asarray(R, float))
        if self.Q.shape != (n, n) or self.R.shape != (1, 1):
            raise ConfigError(f"Q, R: expected a {n}x{n} Q and a 1x1 R")
        K, _, _ = ct.lqr(A, B, self.Q, self.R)
        self.A, self.B = A, B
        self.K = np.asarray(K, float).reshape(n)

    def packed(self) -> np.ndarray:
        """The gain K, shape (n,): the law is u = -K x."""
        return self.K.copy()

    def to_dict(self) -> dict:
        """``kind``, ``name``, the gain K and the weights Q and R (:meth:`from_dict`
        recomputes K from Q and R)."""
        return {"kind": self.kind, "name": self.name, "K": self.K.tolist(),
                "Q": self.Q.tolist(), "R": self.R.tolist()}

    @classmethod
    def from_dict(cls, d: dict, nominal) -> LQRController:
        """From :meth:`to_dict` (K is recomputed from Q and R); unknown fields are refused."""
        from ..errors import check_fields

        check_fields(d, what="lqr controller", allowed=("kind", "name", "K", "Q", "R"))
        return cls(nominal, Q=d.get("Q"), R=d.get("R"), name=d.get("name", "lqr"))


register_controller(ControllerEntry(
    "lqr", "LQR on the nominal linearisation, Bryson's-rule weights",
    lambda entry, nominal: LQRController(nominal)))
