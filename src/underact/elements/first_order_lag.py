"""A first-order actuator response: the plant gets u with u' = (u_cmd - u) / tau.

The torque-response criterion of the DFKI double-pendulum benchmark's robustness test: a
motor that does not deliver a step of torque at once. Its continuous state (the delivered
u, starting at 0) is integrated with the plant by the same RK4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..parts import Hooks, check_real, hook
from ..registry import register_kind
from .base import NoDiscreteState, no_sample

__all__ = ["FirstOrderLag"]


@hook
def _apply(t, u, x, c, d, p, dc):
    dc[0] = (u - c[0]) * p[0]  # p[0] = 1 / tau
    return c[0], 0.0


@register_kind
@dataclass(frozen=True)
class FirstOrderLag(NoDiscreteState):
    """u' = (u_cmd - u) / tau at the plant's input (tau in s, > 0)."""

    tau: float
    hooks = Hooks("element", {"sample": no_sample, "apply": _apply})
    kind = "first-order-lag"
    n_continuous = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "tau", check_real("first-order-lag ", "tau", self.tau,
                                                   lo=0.0, lo_open=True))

    def packed(self, *, dt: float) -> np.ndarray:
        """[1 / tau]; a ConfigError when tau < dt / 2.5, where classical RK4 (stable for
        |dt / tau| < 2.785) would blow the lag up."""
        if dt / self.tau > 2.5:
            raise ConfigError(f"first-order-lag tau: must be >= dt / 2.5 = {dt / 2.5:g} s for "
                              f"the RK4 step dt = {dt:g} s, got {self.tau:g} s")
        return np.array([1.0 / self.tau])

    def to_dict(self) -> dict:
        """``kind`` and ``tau`` (s): what :meth:`from_dict` reads."""
        return {"kind": self.kind, "tau": self.tau}

    @classmethod
    def from_dict(cls, d: dict, nominal=None) -> FirstOrderLag:
        """The lag of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(tau=d["tau"])
