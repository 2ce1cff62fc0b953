"""Actuator saturation: the plant receives clip(u, -u_max, u_max).

The controller's own state (Theta_hat) evolves by its own law, unaware of the clip. The
element reports flag = 1 while it clips, which the ``saturated_fraction`` observer integrates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..parts import Hooks, check_real, hook
from ..registry import register_kind
from .base import NoDiscreteState, no_sample

__all__ = ["Saturation"]


@hook
def _apply(t, u, x, c, d, p, dc):
    u_max = p[0]
    if u > u_max:
        return u_max, 1.0
    if u < -u_max:
        return -u_max, 1.0
    return u, 0.0


@register_kind
@dataclass(frozen=True)
class Saturation(NoDiscreteState):
    """|u| <= u_max at the plant's input (units of the plant's input)."""

    u_max: float
    hooks = Hooks("element", {"sample": no_sample, "apply": _apply})
    kind = "saturation"

    def __post_init__(self) -> None:
        object.__setattr__(self, "u_max", check_real("", "u_max", self.u_max, lo=0.0,
                                                     lo_open=True))

    def packed(self, *, dt: float) -> np.ndarray:
        """[u_max] for the ``apply`` hook (``dt`` is not used)."""
        return np.array([self.u_max])

    def to_dict(self) -> dict:
        """``kind`` and ``u_max``: what :meth:`from_dict` reads."""
        return {"kind": self.kind, "u_max": self.u_max}

    @classmethod
    def from_dict(cls, d: dict, nominal=None) -> Saturation:
        """The saturation of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(u_max=d["u_max"])
