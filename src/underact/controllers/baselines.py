"""Baseline controllers with the finite-time controller's interface and nominal knowledge.

* ``lqr``: LQR on the linearisation at upright (python-control's ``lqr``), Bryson's rule
  for the weights (Bryson & Ho, *Applied Optimal Control*, 1975): Q = diag(1/x_max^2),
  R = 1/u_ref^2 with x_max = (0.25 rad, 5 rad/s, 0.05 rad, 2 rad/s) and u_ref the motor's
  stall torque (PARAMETERS.md).
* ``backstepping``: the finite-time design with tau = 0 (q_k = 1): asymptotic adaptive
  backstepping, the natural baseline (SPEC.md section 8).
* ``sliding-mode``: sliding mode on the scaled normal form with a boundary layer
  (Slotine & Li, *Applied Nonlinear Control*, 1991, ch. 7): surface
  s = c0 w1 + c1 w2 + c2 w3 + w4 with s^3 + c2 s^2 + c1 s + c0 Hurwitz, and
  u = -sign(phi_n) (c0 w2 + c1 w3 + c2 w4 + k s + eta sat(s/Phi)) / (a1 a2 a3 phi_min).
  It knows what the finite-time controller knows: the nominal model for z, sign(phi_n)
  and phi_min.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..normal_forms.rotary_pendulum import chain_coefficients, input_gain, to_normal
from ..plants.rotary_pendulum import RotaryPendulum, RotaryPendulumParams

__all__ = ["LQRController", "SlidingModeController", "SlidingModeDesign", "Saturated",
           "BRYSON_X_MAX", "STALL_TORQUE"]

BRYSON_X_MAX = (0.25, 5.0, 0.05, 2.0)  # rad, rad/s, rad, rad/s
STALL_TORQUE = {"qube-servo-2": 0.05, "rotpen": 1.28}  # N m (PARAMETERS.md)


class LQRController:
    """u = -K x with K = lqr(A, B, Q, R) on the nominal linearisation at upright."""

    kind = "lqr"
    name = "lqr"

    def __init__(self, nominal: RotaryPendulumParams, *, Q=None, R=None, u_ref: float | None = None):
        import control as ct

        self.nominal = nominal
        A, B = RotaryPendulum(nominal).linearize()
        if u_ref is None:
            u_ref = STALL_TORQUE.get(nominal.name, nominal.mgl)
        if not (math.isfinite(u_ref) and u_ref > 0):
            raise ConfigError(f"u_ref: must be finite and > 0, got {u_ref!r}")
        self.Q = np.diag(1.0 / np.square(BRYSON_X_MAX)) if Q is None else np.asarray(Q, float)
        self.R = np.array([[1.0 / u_ref**2]]) if R is None else np.atleast_2d(np.asarray(R, float))
        if self.Q.shape != (4, 4) or self.R.shape != (1, 1):
            raise ConfigError("Q, R: expected a 4x4 Q and a 1x1 R")
        K, _, _ = ct.lqr(A, B, self.Q, self.R)
        self.A, self.B = A, B
        self.K = np.asarray(K, float).reshape(4)

    n_states = 0

    def initial_state(self) -> np.ndarray:
        return np.zeros(0)

    def control(self, t, x, state=None) -> np.ndarray:
        del t, state
        return -np.asarray(x, float) @ self.K

    def state_derivative(self, t, x, state=None) -> np.ndarray:
        del t
        return np.zeros(np.shape(x)[:-1] + (0,))

    def to_dict(self) -> dict:
        return {"kind": self.kind, "name": self.name, "K": self.K.tolist(),
                "Q": self.Q.tolist(), "R": self.R.tolist()}


@dataclass(frozen=True, slots=True)
class SlidingModeDesign:
    """Sliding surface poles (3, negative real parts), reaching gain k, switching gain eta,
    boundary layer Phi (in the scaled coordinates w)."""

    surface_poles: tuple = (-4.6, -11.4, -51.0)  # 1/s
    k: float = 125.0  # 1/s
    eta: float = 50.0  # units of w4' (rad/s^3 scaled)
    phi: float = 0.1  # boundary layer width in s
    name: str = "sliding-mode"

    def __post_init__(self) -> None:
        p = np.asarray(self.surface_poles, complex)
        if p.shape != (3,) or np.any(p.real >= 0):
            raise ConfigError(f"surface_poles: need 3 poles with negative real parts, got "
                              f"{self.surface_poles}")
        for f in ("k", "eta", "phi"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"sliding-mode {f}: must be finite and > 0, got {v!r}")

    def coefficients(self) -> np.ndarray:
        """(c0, c1, c2) of s^3 + c2 s^2 + c1 s + c0."""
        poly = np.poly(np.asarray(self.surface_poles, complex)).real
        return poly[::-1][:3]


class SlidingModeController:
    """Boundary-layer sliding mode on the scaled normal form (see module docstring)."""

    kind = "sliding-mode"

    def __init__(self, nominal: RotaryPendulumParams, design: SlidingModeDesign | None = None,
                 phi_min: float | None = None):
        self.nominal = nominal
        self.design = design or SlidingModeDesign()
        a = chain_coefficients(nominal)
        self.scale = np.concatenate([[1.0], np.cumprod(a)])
        b4 = float(input_gain(nominal, 0.0))
        self.phi_n_sign = float(np.sign(b4))
        self.phi_min = abs(b4) if phi_min is None else float(phi_min)
        self.gain = 1.0 / (float(np.prod(a)) * self.phi_min)
        self.c = self.design.coefficients()

    @property
    def name(self) -> str:
        return self.design.name

    n_states = 0

    def initial_state(self) -> np.ndarray:
        return np.zeros(0)

    def surface(self, x) -> np.ndarray:
        w = to_normal(x, self.nominal) * self.scale
        return self.c[0] * w[..., 0] + self.c[1] * w[..., 1] + self.c[2] * w[..., 2] + w[..., 3]

    def control(self, t, x, state=None) -> np.ndarray:
        del t, state
        w = to_normal(x, self.nominal) * self.scale
        c, d = self.c, self.design
        s = c[0] * w[..., 0] + c[1] * w[..., 1] + c[2] * w[..., 2] + w[..., 3]
        v = (c[0] * w[..., 1] + c[1] * w[..., 2] + c[2] * w[..., 3] + d.k * s
             + d.eta * np.clip(s / d.phi, -1.0, 1.0))
        return -self.phi_n_sign * self.gain * v

    def state_derivative(self, t, x, state=None) -> np.ndarray:
        del t
        return np.zeros(np.shape(x)[:-1] + (0,))

    def to_dict(self) -> dict:
        d = self.design
        return {"kind": self.kind, "name": d.name,
                "surface_poles": [complex(p).real if complex(p).imag == 0 else str(p)
                                  for p in d.surface_poles],
                "k": d.k, "eta": d.eta, "phi": d.phi, "phi_min": self.phi_min}


class Saturated:
    """Actuator saturation wrapped around any controller: the plant receives clip(u, ±u_max).

    The inner controller's state (Theta_hat) evolves by its own law, unaware of the clip.
    """

    def __init__(self, inner, u_max: float):
        if not (math.isfinite(u_max) and u_max > 0):
            raise ConfigError(f"u_max: must be finite and > 0, got {u_max!r}")
        self.inner = inner
        self.u_max = float(u_max)

    def __getattr__(self, item):
        return getattr(self.inner, item)

    def control(self, t, x, state=None):
        return np.clip(self.inner.control(t, x, state), -self.u_max, self.u_max)

    def to_dict(self) -> dict:
        return {**self.inner.to_dict(), "u_max": self.u_max}
